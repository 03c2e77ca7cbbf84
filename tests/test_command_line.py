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


def test_the_command_and_python_m_give_mains_status(tmp_path):
    """The installed command (`console`) and ``python -m`` end with the
    status `main` returns: its listing whole, status 0; a bad case name:
    status 2."""
    import subprocess
    import sys
    from pathlib import Path

    r = subprocess.run([sys.executable, "-m", "pbd_vs_fem.cli", "cases"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.splitlines()[0].startswith("shear_square")
    assert len(r.stdout.splitlines()) == len(CASES)
    r = subprocess.run([sys.executable, "-m", "pbd_vs_fem.cli", "run", "no_such_case", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no_such_case" in r.stderr
    scripts = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["pbd-vs-fem"] == "pbd_vs_fem.cli:console"
