"""The command line, in-process: listing, case files, bad input."""

import tomllib

import pytest

from pbd_vs_fem.casefile import case_from_dict
from pbd_vs_fem.catalogue import CASES
from pbd_vs_fem.cli import main


def test_cases_lists_every_case_with_one_line(capsys):
    assert main(["cases"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [l.split()[0] for l in lines] == list(CASES)
    assert all(len(l.split(None, 1)) == 2 for l in lines)
    # the figure number is part of the line, not where it is cut
    assert lines[0].split(None, 1)[1] == "Shear, square lattice, barycentre (Fig. 2)."


def test_cases_show_prints_a_loadable_case(capsys):
    assert main(["cases", "--show", "tensile_square_fracture"]) == 0
    text = capsys.readouterr().out
    assert case_from_dict(tomllib.loads(text)) == CASES["tensile_square_fracture"]


def _one_error(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


@pytest.mark.parametrize(
    "argv, words",
    [
        (["run", "no_such_case", "--out", "{out}"], ["no_such_case", "accepted"]),
        (["run", "shear_squar", "--out", "{out}"], ["did you mean 'shear_square'"]),
        (["run", "shear_square", "--out", "{out}", "--every", "0"], ["--every", "0"]),
        (["run", "shear_square", "--out", "{out}", "--steps", "-2"], ["--steps", "-2"]),
        (["run", "{missing}", "--out", "{out}"], ["cannot read case file"]),
        (["compare", "astm_square", "--out", "{out}", "--nu", "1.5"], ["--nu", "1.5"]),
        (["compare", "astm_square", "--out", "{out}", "--model", "hooke"], ["hooke", "linear", "neo-hookean"]),
        (["fem", "astm_square", "--out", "{out}", "--h", "0"], ["--h", "0"]),
        (["fem", "astm_square", "--out", "{out}", "--order", "3"], ["--order", "3"]),
        (["cases", "--show", "nope"], ["nope"]),
        (["frobnicate"], ["frobnicate"]),
    ],
)
def test_bad_input_is_one_line_status_2_and_writes_nothing(argv, words, tmp_path, capsys):
    out = tmp_path / "out"
    argv = [a.format(out=out, missing=tmp_path / "missing.toml") for a in argv]
    assert main(argv) == 2
    line = _one_error(capsys)
    for w in words:
        assert w in line, line
    assert not out.exists()


def test_invalid_case_file_reports_every_error(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text('name = "x"\nsteps = -1\n[shape]\nkind = "rectangle"\nwidth = 4\nheight = 0\n'
                 '[[leaders]]\nregion = {xmin = 3}\n[lattice]\nkind = "squar"\n')
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3
    assert all(str(p) in line for line in err)
    assert not out.exists()


CRUSH = """
name = "crush"
steps = 10
[shape]
kind = "rectangle"
width = 10
height = 4
[[leaders]]
region = {xmax = 0.5}
[[leaders]]
region = {xmin = 9.5}
velocity = [-1.5, 0.5]
ramp_steps = 10
[fem]
model = "neo-hookean"
"""


def test_fem_load_that_cannot_be_reached_is_one_line_naming_case_and_fraction(tmp_path, capsys):
    p = tmp_path / "crush.toml"
    p.write_text(CRUSH)
    out = tmp_path / "out"
    assert main(["fem", str(p), "--out", str(out)]) == 2
    line = _one_error(capsys)
    assert "'crush'" in line and "load fraction" in line and "--model linear" in line
    assert not out.exists()


def test_a_mesh_that_fails_is_a_clear_error(monkeypatch):
    import triangle

    from pbd_vs_fem.fem.mesh import mesh_shape
    from pbd_vs_fem.geometry import Rectangle

    def fail(tri, opts=""):
        raise RuntimeError("meshing failed")

    monkeypatch.setattr(triangle, "triangulate", fail)
    with pytest.raises(ValueError, match=r"Triangle could not mesh the shape with h = 0.777"):
        mesh_shape(Rectangle(3.0, 2.0), 0.777)


def test_the_command_ends_after_its_output_and_exit_handlers_with_its_status(tmp_path):
    """`cli.end` (how the `pbd-vs-fem` command ends: no module teardown):
    the status is the command's, buffered output reaches the pipe whole,
    and the exit handlers run; the installed command and ``python -m``
    both end through it."""
    import subprocess
    import sys

    mark = tmp_path / "handler-ran"
    code = ("import atexit, sys\n"
            f"atexit.register(lambda: open({str(mark)!r}, 'w').write('ok'))\n"
            "from pbd_vs_fem.cli import end\n"
            "sys.stdout.write('x' * 100000)\n"
            "print('last line', file=sys.stderr)\n"
            "end(3)\n"
            "raise SystemExit('not reached')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 3
    assert r.stdout == "x" * 100000 and r.stderr == "last line\n"
    assert mark.read_text() == "ok"
    # the command: its listing whole, status 0; a bad case name: status 2
    r = subprocess.run([sys.executable, "-m", "pbd_vs_fem.cli", "cases"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.splitlines()[0].startswith("shear_square")
    assert len(r.stdout.splitlines()) == len(CASES)
    r = subprocess.run([sys.executable, "-m", "pbd_vs_fem.cli", "run", "no_such_case", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no_such_case" in r.stderr
    from pathlib import Path

    scripts = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["pbd-vs-fem"] == "pbd_vs_fem.cli:console"


def test_quiet_blas_threads_sets_the_spin_once_and_leaves_a_users_value():
    from pbd_vs_fem.cli import BLAS_SPIN, quiet_blas_threads

    env = {}
    assert quiet_blas_threads(env) is True and env == {"OPENBLAS_THREAD_TIMEOUT": str(BLAS_SPIN)}
    env = {"OPENBLAS_THREAD_TIMEOUT": "28"}
    assert quiet_blas_threads(env) is False and env == {"OPENBLAS_THREAD_TIMEOUT": "28"}
    # the command does it before anything else
    import os
    import subprocess
    import sys

    code = ("from pbd_vs_fem import cli\n"
            "cli.main = lambda argv=None: print(__import__('os').environ.get('OPENBLAS_THREAD_TIMEOUT')) or 0\n"
            "cli.console()\n")
    clean = {k: v for k, v in os.environ.items() if k != "OPENBLAS_THREAD_TIMEOUT"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=clean)
    assert (r.returncode, r.stdout) == (0, f"{BLAS_SPIN}\n")


_WORKER_CPU = """
import os, sys, time
from pbd_vs_fem import cli
if sys.argv[1] == "quiet":
    cli.quiet_blas_threads()
import numpy, scipy.linalg  # numpy's OpenBLAS and SciPy's, each with its pool
time.sleep(0.3)
hz, me, workers, cpu = os.sysconf("SC_CLK_TCK"), str(os.getpid()), 0, 0.0
for t in os.listdir("/proc/self/task"):
    if t != me:
        stat = open(f"/proc/self/task/{t}/stat").read()
        fields = stat[stat.rindex(")") + 2:].split()
        workers += 1
        cpu += (int(fields[11]) + int(fields[12])) / hz
print(workers, cpu)
"""


@pytest.mark.skipif(not __import__("os").path.isdir("/proc/self/task"), reason="needs Linux's /proc")
def test_the_commands_blas_worker_threads_sleep_instead_of_spinning():
    """What `console` does first (`quiet_blas_threads`): the BLAS worker
    threads that numpy and SciPy start at import take no CPU time while
    idle; with OpenBLAS's own setting they spin (about 0.1 s a pool)."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_THREAD_TIMEOUT", "OPENBLAS_NUM_THREADS",
                                                               "OMP_NUM_THREADS", "GOTO_NUM_THREADS")}

    def workers(mode):
        r = subprocess.run([sys.executable, "-c", _WORKER_CPU, mode], capture_output=True, text=True, timeout=60,
                           env=env, check=True)
        n, cpu = r.stdout.split()
        return int(n), float(cpu)

    n, spun = workers("default")
    if n == 0:
        pytest.skip("this BLAS starts no worker threads here (one core, or not OpenBLAS)")
    quiet_n, quiet = workers("quiet")
    assert quiet_n == n  # the same threads, asleep
    assert quiet <= 0.02
    assert spun >= 0.04  # what the setting removes (OpenBLAS's default spin)
