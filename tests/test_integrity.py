"""Output that is whole or absent, and guards before work (issue 11).

Each test reproduces one fault: concurrent runs into one directory, a
re-run with fewer files, a kill during writing, a full disk, Ctrl-C on a
relaxation, unsafe paths, the memory guard, nonsense values, unreadable
files. Every refusal is exit status 2 and one line.
"""

import errno
import os
import signal
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from pbd_vs_fem.cli import main
from pbd_vs_fem.io import MARKER

ROOT = Path(__file__).resolve().parents[1]

SMALL = """
name = "{name}"
steps = {steps}
[shape]
kind = "rectangle"
width = {width}
height = {height}
[rule]
name = "{rule}"
K = {K}
[[leaders]]
region = {{xmax = 0.5}}
[[leaders]]
region = {{xmin = {right}}}
velocity = [{v}, 0]
ramp_steps = 5
"""


def case_file(tmp_path, fname="c.toml", name="small", steps=20, width=10, height=4, rule="barycentre", K=0, v=0.05,
              extra="", prefix=b"", encoding="utf-8"):
    p = tmp_path / fname
    text = SMALL.format(name=name, steps=steps, width=width, height=height, rule=rule, K=K, right=width - 0.5, v=v)
    p.write_bytes(prefix + (text + extra).encode(encoding))
    return p


def _one_error(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0] and "[Errno" not in err[0]
    return err[0]


def _cli(*args, env=None, **kw):
    env = dict(os.environ, PYTHONPATH=str(ROOT), **(env or {}))
    return subprocess.Popen([sys.executable, "-m", "pbd_vs_fem.cli", *map(str, args)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _series(out: Path):
    """(npz steps, pvd times, pvd files, vtu files on disk) of a run directory."""
    with np.load(out / "pbd.npz") as z:
        steps = z["steps"].tolist()
    root = ET.parse(out / "pbd.pvd").getroot()
    sets = root.findall("./Collection/DataSet")
    return (steps, [float(d.get("timestep")) for d in sets], sorted(d.get("file") for d in sets),
            sorted(p.relative_to(out).as_posix() for p in (out / "pbd_vtu").glob("*.vtu")))


# ------------------------------------------------------- whole or absent ---
def test_a_rerun_with_fewer_steps_leaves_no_file_of_the_earlier_run(tmp_path):
    out = tmp_path / "o"
    assert main(["run", "shear_square", "--out", str(out), "--every", "1", "--steps", "6"]) == 0
    assert len(_series(out)[3]) == 7
    (out / "configuration.png").unlink()  # the next run writes it again, whole
    assert main(["run", "shear_square", "--out", str(out), "--every", "3", "--steps", "6", "--no-figures"]) == 0
    steps, times, files, on_disk = _series(out)
    assert steps == [0, 2, 3, 6] and times == [0.0, 2.0, 3.0, 6.0]  # step 2 is the figure's
    assert files == on_disk  # no VTU of the earlier run left behind
    assert not (out / "configuration.png").exists() and not (out / "tracked_x.png").exists()
    assert not list(tmp_path.glob(".*"))  # no temporary, no lock left beside it


def test_a_directory_this_program_did_not_write_is_refused_untouched(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    assert main(["run", "shear_square", "--out", str(out), "--steps", "2"]) == 2
    line = _one_error(capsys)
    assert str(out) in line and "did not write" in line
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_an_output_directory_held_by_another_process_is_refused_in_one_line(tmp_path):
    from pbd_vs_fem.io import lock_directory

    out = tmp_path / "busy"
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys, time
            sys.path.insert(0, {str(ROOT)!r})
            from pbd_vs_fem.io import _lock
            from pathlib import Path
            with _lock(Path({str(tmp_path)!r}), "busy", Path({str(out)!r})):
                print("held", flush=True)
                time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        p = _cli("run", "shear_square", "--out", out, "--steps", "2")
        _, err = p.communicate(timeout=120)
        assert p.returncode == 2
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "being written by another run" in lines[0] and str(out) in lines[0]
        assert not out.exists()
    finally:
        holder.kill()
        holder.wait()
    with lock_directory(tmp_path / "free"):  # the lock goes with the process that held it
        pass


HOLDER = """
import sys, time
from pathlib import Path
sys.path.insert(0, {root!r})
import pbd_vs_fem.pbd.output as o
real = o.write_npz
def write_at_the_barrier(*a, **k):
    # the lock is held from here until the run's directory is swapped in
    Path({held!r}).touch()
    t0 = time.monotonic()
    while not Path({go!r}).exists():
        if time.monotonic() - t0 > 600:
            raise SystemExit("no go")
        time.sleep(0.01)
    return real(*a, **k)
o.write_npz = write_at_the_barrier
from pbd_vs_fem.cli import main
sys.exit(main(["run", "shear_square", "--out", {out!r}, "--every", "1", "--steps", "30", "--no-figures"]))
"""


def test_two_concurrent_runs_into_one_directory_never_mix_their_files(tmp_path):
    # Ordered by construction, not by timing: run a stops, holding the
    # directory's lock, until run b has tried the same directory and exited.
    out, held, go = tmp_path / "both", tmp_path / "held", tmp_path / "go"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    a = subprocess.Popen([sys.executable, "-c", HOLDER.format(root=str(ROOT), held=str(held), go=str(go), out=str(out))],
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        while not held.exists():
            assert a.poll() is None, a.communicate()
            assert time.monotonic() - t0 < 600, "run a never reached its writing"
            time.sleep(0.01)
        b = _cli("run", "shear_square", "--out", out, "--every", "5", "--steps", "30", "--no-figures")
        _, err_b = b.communicate(timeout=600)
        assert b.returncode == 2, (b.returncode, err_b)
        lines = err_b.strip().splitlines()
        assert len(lines) == 1 and "being written by another run" in lines[0] and str(out) in lines[0], err_b
        assert not out.exists()  # b wrote nothing, not even a start
    finally:
        go.touch()
        _, err_a = a.communicate(timeout=600)
    assert a.returncode == 0, err_a
    steps, times, files, on_disk = _series(out)
    assert steps == list(range(31))  # run a's, whole
    assert times == [float(s) for s in steps] and files == on_disk and len(files) == len(steps)
    # once a is done, b's run replaces the directory whole
    assert main(["run", "shear_square", "--out", str(out), "--every", "5", "--steps", "30", "--no-figures"]) == 0
    steps, times, files, on_disk = _series(out)
    assert steps == [0, 2, 5, 10, 15, 20, 25, 30]
    assert times == [float(s) for s in steps] and files == on_disk and len(files) == len(steps)


KILLER = """
import os, signal, sys
sys.path.insert(0, {root!r})
import pbd_vs_fem.pbd.output as o
real = o.write_npz
def write_then_die(*a, **k):
    real(*a, **k)
    os.kill(os.getpid(), signal.SIGKILL)  # a kill after the new pbd.npz, before the rest
o.write_npz = write_then_die
from pbd_vs_fem.cli import main
main(["run", "shear_square", "--out", {out!r}, "--every", "2", "--steps", "4", "--no-figures"])
"""


def test_a_kill_during_writing_leaves_the_old_directory_intact(tmp_path):
    out = tmp_path / "o"
    # figures are not this test's subject (the subprocess would write them as PNG and PDF)
    assert main(["run", "shear_square", "--out", str(out), "--every", "1", "--steps", "3", "--no-figures"]) == 0
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    p = subprocess.run([sys.executable, "-c", KILLER.format(root=str(ROOT), out=str(out))], timeout=300)
    assert p.returncode == -signal.SIGKILL
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before
    # the killed run's temporary is cleared by the next run into the same place
    assert main(["run", "shear_square", "--out", str(out), "--every", "2", "--steps", "4", "--no-figures"]) == 0
    assert _series(out)[0] == [0, 2, 4]  # step 2 is also the figure's
    assert not list(tmp_path.glob(".*"))


def _no_space(path, *a, **k):
    raise OSError(errno.ENOSPC, "No space left on device", str(path))


def test_a_full_disk_leaves_nothing_that_looks_complete_and_says_what_to_do(tmp_path, capsys, monkeypatch):
    import meshio

    out = tmp_path / "full"
    monkeypatch.setattr(meshio, "write", _no_space)  # the disk fills while the VTU series is written
    # (a full disk among the figures is the compare test's below)
    assert main(["run", "shear_square", "--out", str(out), "--steps", "3", "--no-figures"]) == 2
    line = _one_error(capsys)
    assert "no space left on device" in line and "free space" in line and str(out) in line
    assert ".part" not in line  # the final name, not the hidden temporary's
    assert not out.exists() and not list(tmp_path.iterdir())


def test_a_full_disk_during_compare_leaves_no_metrics(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem import figures

    out = tmp_path / "cmp"
    real = figures.save

    def save(fig, path, **kw):  # the disk fills at the lag curve, in the painter's job and then here
        return _no_space(path) if Path(path).name == "lag_curve.png" else real(fig, path, **kw)

    monkeypatch.setattr(figures, "save", save)
    monkeypatch.setenv("PBD_VS_FEM_PAINTERS", "1")  # the painter's job fails first, then the redraw here
    assert main(["compare", "shear_square", "--out", str(out), "--h", "4", "--order", "1"]) == 2
    line = _one_error(capsys)
    assert "no space left" in line and "lag_curve.png" in line
    assert not out.exists()


def test_ctrl_c_keeps_the_finished_steps_and_says_so(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.pbd import engine

    real = engine.Engine.advance

    def advance(self, u, out, t, disp=None):
        if t == 37:
            raise KeyboardInterrupt
        return real(self, u, out, t, disp)

    monkeypatch.setattr(engine.Engine, "advance", advance)
    out = tmp_path / "o"
    assert main(["run", "shear_square", "--out", str(out), "--every", "10", "--steps", "500"]) == 130
    line = capsys.readouterr().err.strip()
    assert line.count("\n") == 0 and "interrupted" in line and "steps 0..36 kept" in line and str(out) in line
    with np.load(out / "pbd.npz") as z:
        assert z["steps"].tolist() == [0, 2, 10, 20, 30, 36]  # step 2 is the figure's, 36 the state reached
        assert np.isfinite(z["positions"]).all()


# ---------------------------------------------------------- unsafe paths ---
@pytest.mark.parametrize("name", ["", "../escape", "a/b", ".hidden", " padded"])
def test_a_case_name_that_is_not_a_directory_name_is_refused(name, tmp_path, capsys):
    p = case_file(tmp_path, name=name)
    assert main(["compare", str(p)]) == 2
    assert "case name" in _one_error(capsys)
    assert not (tmp_path.parent / "escape").exists()


def test_an_empty_out_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "shear_square", "--out", ""]) == 2
    assert "--out" in _one_error(capsys)
    assert not list(tmp_path.iterdir())


def test_compare_refuses_an_out_that_is_a_file_before_computing(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.comparisons.outputs import comparison

    f = tmp_path / "file"
    f.write_text("x")
    monkeypatch.setattr(comparison, "compare_case", lambda *a, **k: pytest.fail("computed before checking --out"))
    assert main(["compare", "shear_square", "--out", str(f)]) == 2
    line = _one_error(capsys)
    assert str(f) in line and "is a file" in line


# ----------------------------------------------------------- memory guard ---
def test_the_memory_guard_refuses_before_building_the_model(tmp_path, capsys, monkeypatch):
    import pbd_vs_fem.pbd

    monkeypatch.setattr(pbd_vs_fem.pbd, "build_model", lambda case: pytest.fail("model built before the memory check"))
    p = case_file(tmp_path, width=100_000, height=10_000)  # 1e9 sites
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    line = _one_error(capsys)
    assert "1e+09 sites" in line and "above the limit" in line and "--max-memory" in line


def test_the_memory_limit_can_be_set_by_option_and_environment(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.catalogue import CASES
    from pbd_vs_fem.pbd.memory import estimate_case_bytes, format_bytes

    need = estimate_case_bytes(CASES["shear_square"], 100, 1)
    assert main(["run", "shear_square", "--out", str(tmp_path / "o"), "--steps", "100", "--every", "1",
                 "--max-memory", "100k"]) == 2
    line = _one_error(capsys)
    assert format_bytes(need) in line and "100 kB (--max-memory)" in line
    monkeypatch.setenv("PBD_VS_FEM_MAX_MEMORY", "50k")
    assert main(["run", "shear_square", "--out", str(tmp_path / "o"), "--steps", "100", "--every", "1"]) == 2
    assert "PBD_VS_FEM_MAX_MEMORY" in _one_error(capsys)
    assert main(["run", "shear_square", "--out", str(tmp_path / "o"), "--steps", "100", "--every", "1",
                 "--max-memory", "1G", "--no-figures"]) == 0  # the option wins over the environment


def test_the_estimate_counts_saved_steps_and_sites():
    from dataclasses import replace

    from pbd_vs_fem.catalogue import CASES
    from pbd_vs_fem.pbd import build_model
    from pbd_vs_fem.pbd.memory import SAVED_SITE, estimate_case_bytes, estimate_sites

    case = CASES["astm_square"]
    n = build_model(case).n_sites
    assert n <= estimate_sites(case) <= 1.5 * n  # an upper bound, not a wild one
    e = estimate_sites(case)
    one, many = estimate_case_bytes(case, 1000, 1000), estimate_case_bytes(case, 1000, 1)
    assert many - one == 999 * estimate_sites(case) * SAVED_SITE
    finer = replace(case, lattice=replace(case.lattice, a=0.5))
    assert 3.5 * e <= estimate_sites(finer) <= 4 * e  # sites scale with 1 / a^2


# --------------------------------------------------------------- nonsense ---
def test_a_tracked_point_far_outside_the_body_is_refused(tmp_path, capsys):
    p = case_file(tmp_path, extra='[[tracked]]\nlabel = "off"\nx = 50\ny = 2\n')
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    line = _one_error(capsys)
    assert "'off'" in line and "nearest body site" in line
    p = case_file(tmp_path, extra='[[tracked]]\nlabel = "on"\nx = 5.3\ny = 2.4\n')
    assert main(["run", str(p), "--out", str(tmp_path / "o"), "--no-figures"]) == 0


def test_a_negative_poisson_K_is_refused(tmp_path, capsys):
    p = case_file(tmp_path, rule="poisson", K=-5)
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "rule.K must be >= 0" in _one_error(capsys)


@pytest.mark.parametrize("kw", [dict(rule="poisson", K=1e300), dict(v=1e300), dict(v=1e200)])
def test_every_blow_up_is_one_line_and_no_figure_code_runs(kw, tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.pbd import plots

    monkeypatch.setattr(plots, "write_figures", lambda *a: pytest.fail("figures drawn from a blown-up state"))
    p = case_file(tmp_path, **kw)
    out = tmp_path / "o"
    # --allow-inversion: past the inversion bound, to the divergence guard
    assert main(["run", str(p), "--out", str(out), "--allow-inversion"]) == 2
    line = _one_error(capsys)
    assert any(w in line for w in ("diverged", "non-finite", "overflow")) and "accepted" in line and "Singular" not in line
    if out.exists():  # the finished steps, whole, and finite
        with np.load(out / "pbd.npz") as z:
            assert np.isfinite(z["positions"]).all()
            assert np.abs(z["positions"]).max() < 1e6


def test_a_blown_up_fixed_point_is_one_line(tmp_path, capsys):
    p = case_file(tmp_path, rule="poisson", K=1e300)
    out = tmp_path / "o"
    assert main(["run", str(p), "--out", str(out), "--equilibrium", "--allow-inversion"]) == 2
    line = _one_error(capsys)
    assert "smaller rule.K" in line
    assert not out.exists()


def test_a_poisson_K_beyond_the_inversion_bound_is_refused_before_work(tmp_path, capsys):
    from pbd_vs_fem.casefile import load_case
    from pbd_vs_fem.pbd import build_model
    from pbd_vs_fem.pbd.inversion import poisson_k_bound

    bound = poisson_k_bound(build_model(load_case(case_file(tmp_path, rule="poisson", K=1)))).K
    out = tmp_path / "o"
    for K in (1.01 * bound, 50):
        p = case_file(tmp_path, rule="poisson", K=K)
        for cmd in ("run", "compare"):
            assert main([cmd, str(p), "--out", str(out)]) == 2
            line = _one_error(capsys)
            assert f"rule.K = {K:g} is beyond {bound:.4g}" in line and "inside out" in line, line
            assert "--allow-inversion" in line
            assert not out.exists()
    p = case_file(tmp_path, rule="poisson", K=0.99 * bound)
    assert main(["run", str(p), "--out", str(out), "--no-figures"]) == 0
    capsys.readouterr()
    p = case_file(tmp_path, rule="poisson", K=1.01 * bound)
    assert main(["run", str(p), "--out", str(out), "--no-figures", "--allow-inversion"]) == 0
    assert "note: rule.K = " in capsys.readouterr().out
    # a catalogue case named runs as the paper ran it, beyond its bound, with the note
    assert main(["run", "astm_square_poisson", "--out", str(out), "--no-figures", "--steps", "2"]) == 0
    printed = capsys.readouterr().out
    assert "note: rule.K = 0.0003 is beyond 0.000142" in printed and "inside out" in printed


def test_equilibrium_with_every_is_refused(tmp_path, capsys):
    assert main(["run", "astm_square", "--out", str(tmp_path / "o"), "--equilibrium", "--every", "5"]) == 2
    assert "--every" in _one_error(capsys)


# ------------------------------------------------------------------ files ---
def test_a_byte_order_mark_is_accepted(tmp_path):
    p = case_file(tmp_path, prefix=b"\xef\xbb\xbf")
    assert main(["run", str(p), "--out", str(tmp_path / "o"), "--no-figures"]) == 0


def test_a_file_that_is_not_utf8_names_the_file(tmp_path, capsys):
    p = case_file(tmp_path, name="caf\u00e9", encoding="latin-1")
    assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 2
    line = _one_error(capsys)
    assert str(p) in line and "UTF-8" in line


@pytest.mark.parametrize("command", ["run", "compare"])
def test_nu_one_half_in_plane_strain_is_refused_at_load_naming_file_and_key(command, tmp_path, capsys):
    p = case_file(tmp_path, extra='[fem]\nnu = 0.5\nplane = "strain"\n')
    assert main([command, str(p), "--out", str(tmp_path / "o")]) == 2
    line = _one_error(capsys)
    assert str(p) in line and "fem.nu" in line and "strain" in line
    assert not (tmp_path / "o").exists()


def test_a_bad_number_in_the_calibration_table_names_file_row_and_column(tmp_path):
    from pbd_vs_fem.comparisons.studies.calibration import read_rows, rows_to_csv

    p = tmp_path / "calibration.csv"
    rows = [{"lattice": "square", "neighbourhood": "cn", "k": 4, "rule": "barycentre", "K": 0.0, "load": l,
             "nu_fit": 0.1, "status": "ok", "specimen": "s"} for l in ("tension_x", "tension_y")]
    text = rows_to_csv(rows).splitlines()
    text[2] = text[2].replace("0.1", "zero point one")
    p.write_text("\n".join(text) + "\n")
    with pytest.raises(ValueError, match=r"calibration.csv, row 3, column 'nu_fit': 'zero point one' is not a number"):
        read_rows(p)


def test_resume_with_another_specimen_is_refused_and_the_same_one_resumes(tmp_path):
    from pbd_vs_fem.comparisons.studies.calibration import LOADS, Config, Specimen, calibrate, rows_to_csv

    config = Config("square", "cn", "barycentre")
    quick = Specimen(12.0, 12.0)
    rows = [{"specimen": quick.label, "a": 1.0, "lattice": "square", "neighbourhood": "cn", "k": 4, "second_shell": False,
             "rule": "barycentre", "K": 0.0, "load": l, "nu_fit": 0.25, "status": "ok"} for l in LOADS]
    (tmp_path / "calibration.csv").write_text(rows_to_csv(rows))
    import re

    with pytest.raises(ValueError, match=re.escape(f"rows of another specimen ({quick.label}); accepted: an empty "
                                                   f"directory or one calibrated on {Specimen().label}")):
        calibrate(tmp_path, configs=[config], jobs=1, progress=False)
    res = calibrate(tmp_path, quick=True, configs=[config], jobs=1, progress=False)
    assert res.computed == 0 and res.skipped == 1 and [r["nu_fit"] for r in res.rows] == [0.25] * 3


def _children(pid):
    import psutil

    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def _sigterm_when(p, ready, timeout=240):
    """SIGTERM to `p` once `ready()` returns its processes of interest (or
    the timeout passes); returns them and `p`'s stderr (`p` killed if it
    does not end)."""
    try:
        deadline = time.monotonic() + timeout
        procs = []
        while time.monotonic() < deadline and p.poll() is None and not procs:
            procs = ready()
            time.sleep(0.005)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    return procs, err


def test_sigterm_of_calibrate_stops_its_workers_and_writes_the_summary(tmp_path):
    import psutil

    out = tmp_path / "cal"
    p = _cli("calibrate", "--quick", "--jobs", "2", "--out", out)
    # once a configuration is written, with the pool's workers running
    workers, err = _sigterm_when(p, lambda: _children(p.pid) if (out / "calibration.csv").exists() else [])
    assert (out / "calibration.csv").exists(), "no configuration finished in time"
    assert workers
    assert p.returncode == 143
    lines = err.strip().splitlines()
    assert "calibration interrupted" in lines[-1] and "resume" in lines[-1]
    assert not [l for l in lines if "Traceback" in l]
    assert (out / "calibration.md").exists()
    gone, alive = psutil.wait_procs(workers, timeout=60)
    assert not alive, [w.pid for w in alive]


def test_sigterm_of_compare_stops_its_painter_and_leaves_nothing(tmp_path):
    """SIGTERM while the painter's figures are being drawn: status 143, one
    line, what was written kept in the (new) output directory marked partial
    (tests/test_interrupts.py), and the painter and its jobs gone."""
    import psutil

    out = tmp_path / "cmp"
    p = _cli("compare", "astm_square", "--out", out, env={"PBD_VS_FEM_PAINTERS": "1"})
    # while a figure is drawn: the painter and a job it forked
    painters, err = _sigterm_when(p, lambda: c if len(c := _children(p.pid)) >= 2 else [])
    assert len(painters) >= 2, "no figure job seen"
    assert p.returncode == 143
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "terminated" in lines[0]
    if out.exists():  # the figures drawn before the signal
        assert f"kept in {out}, marked partial" in lines[0] and (out / "PARTIAL.txt").is_file()
    assert [p.name for p in tmp_path.iterdir()] in ([], ["cmp"])  # no staging directory or lock left
    gone, alive = psutil.wait_procs(painters, timeout=60)
    assert not alive, [w.pid for w in alive]


# ------------------------------------------------ how long, and progress ---
def test_help_states_defaults_and_durations(capsys):
    from pbd_vs_fem.io import DEFAULT_SAVES, default_every

    assert main(["run", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert f"about {DEFAULT_SAVES} saved steps, K = ceil(steps / {DEFAULT_SAVES})" in text
    assert default_every(2650) == 11 and default_every(100) == 1  # what the help says
    assert main(["calibrate", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "Expected duration" in text and "minutes" in text and "resumes" in text
    assert main(["report", "--help"]) == 0
    assert "minutes" in capsys.readouterr().out


def test_compare_says_what_it_is_doing_at_each_stage():
    from pbd_vs_fem.catalogue import CASES
    from pbd_vs_fem.comparisons.studies.compare import compare_case

    lines = []
    compare_case(CASES["shear_square"].with_fem(h=4.0, order=1), lag=False, say=lines.append)
    assert [l.split("] ", 1)[1].split()[0] for l in lines] == ["PBD", "FEM", "ν_fit"]
    assert all(l.startswith("[") and " s] " in l for l in lines)  # with the elapsed time
