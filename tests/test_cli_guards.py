"""The command line's guards: one meaningful line on every error path, help
that teaches, output directories claimed before any work (symbolic links
followed, dangling ones named), `reproduce` staged like the others."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from pbd_vs_fem.cli import main
from pbd_vs_fem.io import MARKER, describe_os_error

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "notched_strip.toml"
SUBCOMMANDS = ("cases", "run", "fem", "compare", "calibrate", "report", "reproduce")


def _env():
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "pbd_vs_fem.cli", *map(str, args)], env=_env(), capture_output=True,
                          text=True, timeout=300, **kw)


def _one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1, lines
    assert "Traceback" not in lines[0] and "?" not in lines[0].split(":")[2:3]
    return lines[0]


# ------------------------------------------------------ every mistake at once ---
def test_the_guides_bad_case_file_prints_both_its_mistakes(tmp_path, capsys):
    """docs/guide.md: a misspelt lattice kind and a leader region beyond the
    body, said together (the site checks run on the case as read, the
    lattice at its defaults), each once."""
    bad = tmp_path / "bad.toml"
    text = EXAMPLE.read_text()
    bad.write_text(text.replace('kind = "hexagonal"', 'kind = "hexagnal"').replace("xmin = 39.0", "xmin = 45.0"))
    assert main(["run", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2, err
    assert err[0] == (f"pbd-vs-fem: error: {bad}: lattice.kind = 'hexagnal': expected square | rectangular | "
                      "centred_rectangular | oblique | hexagonal | honeycomb")
    assert err[1].startswith(f"pbd-vs-fem: error: {bad}: leaders[1].region: leader region 'right clamp' (")
    assert "selects no body site" in err[1]
    assert not (tmp_path / "out").exists()
    # exactly the two lines docs/guide.md shows (there the file is bad.toml)
    guide = (ROOT / "docs" / "guide.md").read_text().splitlines()
    shown = [line for line in guide if line.startswith("pbd-vs-fem: error: bad.toml: ")]
    assert shown == [line.replace(str(bad), "bad.toml") for line in err]


def test_a_site_check_under_a_key_in_error_is_not_said_twice(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(EXAMPLE.read_text().replace("xmin = 39.0", "xmin = 45.0").replace("ramp_steps = 20",
                                                                                        "ramp_steps = -3"))
    assert main(["run", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "leaders[1].ramp_steps" in err[0], err  # the leader was not read: no site check of it


def test_a_good_case_file_still_runs_its_site_checks(tmp_path, capsys):
    bad = tmp_path / "far.toml"
    bad.write_text(EXAMPLE.read_text().replace("xmin = 39.0", "xmin = 45.0"))
    assert main(["run", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert "leaders[1].region" in _one_line(capsys.readouterr().err)


# ----------------------------------------------------------------- help ---
def test_the_top_level_help_describes_and_gives_examples(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "position-based-dynamics" in out and "examples:" in out
    assert "pbd-vs-fem compare astm_square --out" in out
    assert all(c in out for c in SUBCOMMANDS)


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_every_subcommands_help_has_a_description_an_example_and_its_files(name, capsys):
    assert main([name, "--help"]) == 0
    out = capsys.readouterr().out
    usage, _, rest = out.partition("\n\n")
    description = rest.split("\n\n", 1)[0]
    assert len(description.split()) >= 15, description  # a paragraph, not a title
    assert f"example:\n  pbd-vs-fem {name} " in out
    if name == "cases":
        assert "Writes no file." in out.replace("\n", " ")
    else:
        assert "writes:\n  DIR/" in out


def test_reproduce_help_lists_every_reading_quoted():
    from pbd_vs_fem.comparisons.studies.reproduction import READINGS, parse_reading

    r = _cli("reproduce", "--help")
    assert r.returncode == 0
    for name in READINGS:
        assert f"  {name!r}" in r.stdout
        assert parse_reading(name)[0] == name
    assert "'frame static'" in r.stdout and "quoted" in r.stdout


def test_nus_range_is_the_planes(tmp_path, capsys):
    assert main(["fem", "shear_square", "--out", str(tmp_path / "o"), "--nu", "0.6", "--plane", "strain"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "--nu = 0.6" in line and "(-1, 0.5)" in line and "--plane strain" in line
    assert main(["fem", "shear_square", "--out", str(tmp_path / "o"), "--nu", "1.2"]) == 2
    assert "(-1, 1)" in _one_line(capsys.readouterr().err)
    assert main(["fem", "--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "in (-1, 1) with plane stress, in (-1, 0.5) with plane strain" in out
    assert not (tmp_path / "o").exists()


def test_a_mesh_size_beyond_half_the_body_is_refused_naming_the_bound(tmp_path, capsys):
    from pbd_vs_fem.catalogue import get_case

    x0, y0, x1, y1 = get_case("shear_square").shape.bounds
    most = 0.5 * min(x1 - x0, y1 - y0)
    assert main(["fem", "shear_square", "--out", str(tmp_path / "o"), "--h", str(1.01 * most)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "--h" in line and f"up to {most:g}" in line
    assert not (tmp_path / "o").exists()


def test_a_coarse_mesh_is_accepted_with_a_note_and_a_fine_one_without(tmp_path, capsys):
    """astm_square is 30 across: --h 10 puts 3 elements there, --h 7.5 four."""
    assert main(["fem", "astm_square", "--out", str(tmp_path / "o"), "--h", "10", "--order", "1"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1] == ("  note: h = 10 puts about 3.0 elements across the body's 30: a coarse mesh, whose numbers are "
                       "far from converged; h <= 7.5 gives 4 or more")
    assert main(["fem", "astm_square", "--out", str(tmp_path / "o"), "--h", "7.5", "--order", "1"]) == 0
    assert "note" not in capsys.readouterr().out
    from pbd_vs_fem.catalogue import CASES
    from pbd_vs_fem.cli.common import coarse_mesh_note

    assert [n for n, c in CASES.items() if coarse_mesh_note(c)] == []  # the catalogue's own meshes are fine


def test_equilibrium_of_a_case_without_a_fixed_point_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem import pbd

    monkeypatch.setattr(pbd, "build_model", lambda *a, **k: pytest.fail("the model was built"))
    assert main(["run", "tensile_square_fracture", "--equilibrium", "--out", str(tmp_path / "o")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "--equilibrium" in line and "fracture" in line and "without --equilibrium" in line
    assert "run(" not in line  # no Python call suggested to a command-line user


# -------------------------------------------------- one line, no traceback ---
def test_a_closed_standard_output_is_one_line():
    r = subprocess.run([sys.executable, "-m", "pbd_vs_fem.cli", "cases"], env=_env(), stdout=subprocess.DEVNULL,
                       stderr=subprocess.PIPE, text=True, timeout=120, preexec_fn=lambda: os.close(1))
    assert r.returncode == 2
    assert "standard output is closed" in _one_line(r.stderr)


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_a_full_standard_output_is_one_line_naming_it():
    with open("/dev/full", "w") as full:
        r = subprocess.run([sys.executable, "-m", "pbd_vs_fem.cli", "cases"], env=_env(), stdout=full,
                           stderr=subprocess.PIPE, text=True, timeout=120)
    assert r.returncode == 2
    assert _one_line(r.stderr) == ("pbd-vs-fem: error: cannot write standard output: no space left on device; "
                                   "free space on that device or send the output elsewhere")


def test_an_os_error_without_a_file_names_none():
    import errno

    e = OSError(errno.ENOSPC, "No space left on device")
    assert describe_os_error(e) == "cannot write: no space left on device; free space on that device or choose another --out"
    assert describe_os_error(e, "out/run") .startswith("cannot write out/run: no space left")


@pytest.mark.parametrize("size", ["1e400", "inf", "nan", "1e30T", "-1G", "lots"])
def test_an_absurd_memory_size_is_one_line(size, tmp_path, capsys):
    assert main(["run", "shear_square", "--out", str(tmp_path / "o"), f"--max-memory={size}"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "--max-memory" in line and repr(size) in line


def test_memory_exhausted_past_an_overridden_guard_is_one_line_naming_the_limit(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem import pbd

    def exhausted(*a, **k):
        raise MemoryError()

    monkeypatch.setattr(pbd, "build_model", exhausted)
    assert main(["run", "shear_square", "--out", str(tmp_path / "o"), "--max-memory", "1T"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "out of memory" in line and "1 TB, from --max-memory" in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("exc, status", [(KeyboardInterrupt(), 130), (KeyboardInterrupt(""), 130)])
def test_an_interrupt_without_a_message_says_interrupted(exc, status, tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.cli import cases

    def interrupted(args):
        raise exc

    monkeypatch.setattr(cases, "command", interrupted)
    assert main(["cases"]) == status
    assert capsys.readouterr().err == "pbd-vs-fem: interrupted\n"


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc")
def test_an_unwritable_out_names_the_directory_not_its_lock_file(capsys):
    assert main(["run", "shear_square", "--out", "/proc/pbd-vs-fem-nowhere", "--steps", "2"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "/proc/pbd-vs-fem-nowhere" in line and ".lock" not in line


@pytest.mark.parametrize("content", [b"\xff\xfe\x00garbage\x81", b"not,a,calibration\n1,2,3\n"])
def test_a_garbage_calibration_table_is_one_line_naming_it_before_any_work(content, tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.comparisons.outputs import report

    (tmp_path / "cal").mkdir()
    (tmp_path / "cal" / "calibration.csv").write_bytes(content)
    monkeypatch.setattr(report, "report_cli", lambda *a, **k: pytest.fail("the report started"))
    assert main(["report", "--out", str(tmp_path / "r"), "--calibration", str(tmp_path / "cal")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert str(tmp_path / "cal" / "calibration.csv") in line and "not a calibration table" in line


# --------------------------------------------------- output directories ---
def test_a_symlinked_out_is_followed_and_stays_a_link(tmp_path, capsys):
    target = tmp_path / "target"
    target.mkdir()
    link = tmp_path / "link"
    link.symlink_to(target)
    for _ in range(2):  # the second run replaces the first, through the link
        assert main(["run", "shear_square", "--out", str(link), "--steps", "3", "--no-figures"]) == 0
        assert link.is_symlink() and Path(os.readlink(link)) == target
        assert (target / "pbd.npz").is_file() and (target / MARKER).is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "target"]  # no hidden .part left


def test_a_dangling_link_is_named_as_such(tmp_path, capsys):
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "gone")
    assert main(["run", "shear_square", "--out", str(link), "--steps", "3"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "symbolic link" in line and str(tmp_path / "gone") in line and "does not exist" in line
    assert link.is_symlink() and not (tmp_path / "gone").exists()


HOLD = """
import sys, time
from pathlib import Path
from pbd_vs_fem.io import claim_output
with claim_output(sys.argv[1]):
    Path(sys.argv[2]).touch()
    while not Path(sys.argv[3]).exists():
        time.sleep(0.01)
"""


@pytest.fixture
def held(tmp_path):
    """An output directory whose lock another process holds."""
    out, ready, go = tmp_path / "held", tmp_path / "ready", tmp_path / "go"
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(out), str(ready), str(go)], env=_env())
    try:
        while not ready.exists():
            assert p.poll() is None
        yield out
    finally:
        go.touch()
        p.wait(timeout=60)


@pytest.mark.parametrize("command", [["run", "shear_square"], ["fem", "shear_square"], ["compare", "shear_square"],
                                     ["report", "--quick"], ["reproduce", "--quick"]])
def test_a_held_directory_is_refused_before_any_work(command, held, capsys, monkeypatch):
    from pbd_vs_fem import fem, pbd
    from pbd_vs_fem.comparisons.outputs import comparison, report, reproduction_command as reproduction

    def started(*a, **k):
        pytest.fail("the work started")

    monkeypatch.setattr(pbd, "build_model", started)
    monkeypatch.setattr(fem, "cli_run", started)
    monkeypatch.setattr(comparison, "compare_case_cli", started)
    monkeypatch.setattr(report, "report_cli", started)
    monkeypatch.setattr(reproduction, "reproduce_cli", started)
    assert main([*command, "--out", str(held)]) == 2
    assert "being written by another run" in _one_line(capsys.readouterr().err)


def test_reproduce_writes_its_directory_whole_or_leaves_the_old_one(tmp_path, capsys, monkeypatch):
    from pbd_vs_fem.comparisons.outputs import reproduction_command as reproduction

    out = tmp_path / "r"

    def study(into, **kw):
        (Path(into) / "reproduction.csv").write_text(f"rows of {kw['readings']}\n")
        if kw["readings"] == [("frame static", {"frame.rule": "static"})]:
            raise KeyboardInterrupt()
        return f"reproduce: wrote {Path(into) / 'reproduction.csv'}, .md and .html"

    monkeypatch.setattr(reproduction, "reproduce_cli", study)
    assert main(["reproduce", "--out", str(out), "--readings", "default"]) == 0
    assert capsys.readouterr().out == f"reproduce: wrote {out / 'reproduction.csv'}, .md and .html\n"
    assert (out / MARKER).is_file()
    first = (out / "reproduction.csv").read_text()
    assert main(["reproduce", "--out", str(out), "--readings", "frame static"]) == 130
    assert (out / "reproduction.csv").read_text() == first  # the finished output, as it was
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r", "r.partial"]  # tests/test_interrupts.py
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("not ours")
    assert main(["reproduce", "--out", str(tmp_path / "mine"), "--readings", "default"]) == 2
    assert "did not write" in capsys.readouterr().err
    assert main(["reproduce", "--out", "", "--readings", "default"]) == 2


@pytest.mark.parametrize("plane", ["stress", "strain"])
def test_the_nu_range_the_help_states_is_the_one_the_fem_settings_accept(plane):
    from pbd_vs_fem.case import PLANES, FEMSettings
    from pbd_vs_fem.cli.common import NU_RANGE

    assert set(NU_RANGE) == set(PLANES)
    lo, hi = NU_RANGE[plane]
    for nu in (lo + 1e-9, 0.5 * (lo + hi), hi - 1e-9):
        FEMSettings(nu=nu, plane=plane)
    for nu in (lo, hi):
        with pytest.raises(ValueError):
            FEMSettings(nu=nu, plane=plane)


@pytest.mark.parametrize("gauge, says", [("xmin = 500.0\nxmax = 600.0", "holds 0 follower sites"),
                                         ("xmin = 8.0\nxmax = 8.0", "on one line")])
def test_a_gauge_section_the_fit_cannot_use_is_refused_before_any_work(gauge, says, tmp_path, capsys, monkeypatch):
    from pbd_vs_fem import pbd

    text = EXAMPLE.read_text()
    assert "[gauge]\nxmin = 8.0\nxmax = 16.0" in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[gauge]\nxmin = 8.0\nxmax = 16.0", "[gauge]\n" + gauge))
    monkeypatch.setattr(pbd, "build_model", lambda *a, **k: pytest.fail("the work started"))
    assert main(["compare", str(bad), "--out", str(tmp_path / "c")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert f"{bad}: gauge: the gauge section" in line and says in line and "accepted:" in line
    assert not (tmp_path / "c").exists()
