"""`pbd-vs-fem run` end to end: contract files, equilibrium, numerical trouble."""

import numpy as np
import pytest

from pbd_vs_fem.catalogue import CASES
from pbd_vs_fem.cli import main
from pbd_vs_fem.pbd import build_model, equilibrium

BLOWUP = """
name = "blowup"
steps = 400
[shape]
kind = "rectangle"
width = 20
height = 10
[rule]
name = "poisson"
K = 1e306
[[leaders]]
region = {xmax = 0.5}
[[leaders]]
region = {xmin = 19.5}
velocity = [0.5, 0]
ramp_steps = 100
"""


def test_non_finite_state_stops_with_case_step_and_keeps_earlier_steps(tmp_path, capsys):
    p = tmp_path / "blowup.toml"
    p.write_text(BLOWUP)
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out), "--every", "1", "--allow-inversion"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "'blowup'" in err[0] and "diverged" in err[0] and "smaller rule.K" in err[0]
    step = int(err[0].split(") at step ")[1].split()[0])
    with np.load(out / "pbd.npz") as z:
        assert z["steps"][0] == 0 and z["steps"][-1] == step - 1
        assert np.isfinite(z["positions"]).all()
    assert not list(out.glob(".*part*"))  # no temporary left behind


def test_run_every_1_saves_every_step_from_the_reference(tmp_path):
    out = tmp_path / "o"
    # the figures of this command are test_catalogue.py's (shear_square draws them there)
    assert main(["run", "shear_square", "--out", str(out), "--every", "1", "--steps", "7", "--no-figures"]) == 0
    with np.load(out / "pbd.npz") as z:
        assert z["steps"].tolist() == list(range(8))
        N = len(z["reference"])
        assert z["kind"].shape == (N,) and set(np.unique(z["kind"])) == {0, 1, 2}
        assert z["positions"].shape == (8, N, 2)
        assert np.array_equal(z["positions"][0], z["reference"])
        assert z["pe1"].shape == z["pe2"].shape == (8, N)
    assert (out / "pbd.pvd").exists() and len(list((out / "pbd_vtu").glob("*.vtu"))) == 8


def test_run_equilibrium_writes_the_fixed_point(tmp_path):
    out = tmp_path / "eq"
    assert main(["run", "astm_square", "--out", str(out), "--equilibrium", "--no-figures"]) == 0
    model = build_model(CASES["astm_square"])
    with np.load(out / "pbd.npz") as z:
        assert z["steps"].tolist() == [0, 2650]
        assert np.array_equal(z["positions"][1], equilibrium(model))


def test_equilibrium_is_refused_for_fracture_cases(tmp_path, capsys):
    assert main(["run", "tensile_square_fracture", "--out", str(tmp_path / "x"), "--equilibrium"]) == 2
    assert "fracture" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_output_files_get_ordinary_permissions(tmp_path):
    import os
    import stat

    from pbd_vs_fem.io import write_text

    umask = os.umask(0)
    os.umask(umask)
    p = write_text(tmp_path / "a.txt", "x")
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask


def test_an_interrupted_write_leaves_the_old_file(tmp_path):
    from pbd_vs_fem.io import atomic_path, write_text

    p = write_text(tmp_path / "metrics.json", "old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(p) as tmp:
            tmp.write_text("half of the new")
            raise KeyboardInterrupt
    assert p.read_text() == "old"
    assert [f.name for f in tmp_path.iterdir()] == ["metrics.json"]


STRIP = """
name = "strip"
steps = 600
[shape]
kind = "rectangle"
width = 31
height = 4
[[leaders]]
region = {xmax = 0.5}
[[leaders]]
region = {xmin = 30.5}
velocity = [0.1, 0]
ramp_steps = 10
[relaxation]
method = "%s"
tol = 1e-6
"""


@pytest.mark.parametrize("method", ["jacobi", "chebyshev"])
def test_run_says_how_it_relaxed_and_what_its_stop_measured(tmp_path, capsys, method):
    import json

    p = tmp_path / "strip.toml"
    p.write_text(STRIP % method)
    out = tmp_path / "out"
    assert main(["run", str(p), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"relaxation {method}" in text and "distance to the fixed point" in text
    with np.load(out / "pbd.npz") as z:
        meta = json.loads(str(z["relaxation"]))
    assert meta["method"] == method and meta["measure"] == "distance" and meta["tol"] == 1e-6
    # Jacobi needs ~2 700 steps on this strip, Chebyshev ~200
    assert meta["stopped"] == (method == "chebyshev") and (meta["value"] < 1e-6) == meta["stopped"]
