import os

import numpy as np
import pytest

from pbd_vs_fem.case import Case, Fracture, LeaderRegion, Lattice, Neighbours, Rule, Tracked
from pbd_vs_fem.geometry import Box, Polygon, Rectangle
from pbd_vs_fem.pbd import build_model, equilibrium, pe1, pe2, run, write_run
from pbd_vs_fem.pbd.rules import raw_weights

from pbd_helpers import tensile

BASE = dict(
    lattice=Lattice("centred_rectangular", a=1.0, b=1.5),
    rule=Rule("poisson", K=0.2),
    fracture=Fracture(1.5, s=1.0),
)


def _final(**change):
    kw = dict(BASE)
    kw.update(change)
    c = tensile(w=8.0, h=5.0, v=(0.3, 0.0), ramp=12, steps=25, **kw)
    return run(build_model(c), every=None).state.positions


@pytest.mark.parametrize(
    "change",
    [
        dict(rule=Rule("poisson", K=0.4)),
        dict(rule=Rule("barycentre")),
        dict(rule=Rule("distance_weighted")),
        dict(fracture=Fracture(1.5, s=0.6)),
        dict(fracture=Fracture(1.25, s=1.0)),
        dict(neighbours=Neighbours(k=5)),
        dict(neighbours=Neighbours(k=4)),
        dict(lattice=Lattice("centred_rectangular", a=1.0, b=1.3)),
    ],
)
def test_every_parameter_changes_the_result(change):
    a, b = _final(), _final(**change)
    assert a.shape != b.shape or np.abs(a - b).max() > 1e-6


def test_anchored_changes_the_result_for_an_asymmetric_neighbourhood():
    # For the lattice's own symmetric neighbourhoods literal and anchored
    # votes coincide (DESIGN.md); k = 5 is where they differ.
    k5 = Neighbours(k=5)
    a = _final(neighbours=k5)
    b = _final(neighbours=k5, rule=Rule("poisson", K=0.2, anchored=False))
    assert np.abs(a - b).max() > 1e-3
    assert np.abs(_final() - _final(rule=Rule("poisson", K=0.2, anchored=False))).max() < 1e-12


def test_second_shell_threshold_and_oblique_angle_change_the_result():
    def final(case):
        return run(build_model(case), every=None).state.positions

    nb = Neighbours(second_shell=True)
    a = final(tensile(neighbours=nb, fracture=Fracture(1.3, second_shell=2.0), v=(0.3, 0), steps=20))
    b = final(tensile(neighbours=nb, fracture=Fracture(1.3, second_shell=2.4), v=(0.3, 0), steps=20))
    assert np.abs(a - b).max() > 1e-6
    a = final(tensile(Lattice("oblique", b=1.2, angle=75.0)))
    b = final(tensile(Lattice("oblique", b=1.2, angle=70.0)))
    assert a.shape != b.shape or np.abs(a - b).max() > 1e-6


def _one_line(err):
    msg = str(err.value)
    assert "\n" not in msg and len(msg) > 10
    return msg


def test_bad_lattice_spacing_threshold_k_raise():
    with pytest.raises(ValueError, match="unknown lattice.kind 'kagome'; accepted"):
        Lattice("kagome")
    with pytest.raises(ValueError, match="lattice.a must be a positive number, got 0"):
        Lattice("square", a=0)
    with pytest.raises(ValueError, match="lattice.a must be a positive number, got -1"):
        Lattice("square", a=-1)
    with pytest.raises(ValueError, match="fracture.first_shell must be a positive number"):
        Fracture(0.0)
    with pytest.raises(ValueError, match="neighbours.k must be an integer >= 1, got 0"):
        Neighbours(k=0)
    with pytest.raises(ValueError, match="unknown rule.name 'centroid'"):
        Rule("centroid")
    with pytest.raises(ValueError) as err:
        build_model(tensile(neighbours=Neighbours(k=500)))
    assert "k = 500 is larger than available; accepted: 1..60" in _one_line(err)
    with pytest.raises(ValueError, match="unknown rule 'x'"):
        raw_weights("x", build_model(tensile()).neighbours, None)


def test_a_shape_with_no_site_and_an_empty_leader_region_raise():
    c = Case("empty", "d", Polygon(((0.2, 0.2), (0.8, 0.2), (0.5, 0.8))), leaders=(LeaderRegion("l", Box()),))
    with pytest.raises(ValueError) as err:
        build_model(c)
    assert "contains no site of the square lattice" in _one_line(err)
    c = Case("lost", "d", Rectangle(5, 5), leaders=(LeaderRegion("grip", Box(xmin=7)),))
    with pytest.raises(ValueError) as err:
        build_model(c)
    assert "leader region 'grip'" in _one_line(err) and "selects no body site" in str(err.value)


def test_non_finite_state_names_the_step_and_suggests_a_smaller_K():
    c = tensile(rule=Rule("poisson", K=1e308), v=(1.0, 0.0))
    with pytest.raises(ValueError) as err:
        run(build_model(c), every=None)
    msg = _one_line(err)
    assert "diverged" in msg and "at step 1 " in msg and "smaller rule.K" in msg
    from pbd_vs_fem.pbd import NumericalError

    assert isinstance(err.value, NumericalError)
    part = err.value.partial
    assert part.steps[0] == 0 and np.isfinite(part.positions).all()


def test_equilibrium_refuses_nonlinear_rules_and_fracture():
    with pytest.raises(ValueError, match="linear rule; got 'distance_weighted'"):
        equilibrium(build_model(tensile(rule=Rule("distance_weighted"))))
    with pytest.raises(ValueError, match="without fracture"):
        equilibrium(build_model(tensile(fracture=Fracture(2.0))))
    m = build_model(tensile())
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        equilibrium(m, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="unknown method"):
        equilibrium(m, method="cg")


def test_run_arguments_are_checked():
    m = build_model(tensile())
    for kw, text in [(dict(steps=-1), "steps"), (dict(every=0), "every"), (dict(tol=-1.0), "tol")]:
        with pytest.raises(ValueError, match=text):
            run(m, **kw)


def test_every_1_saves_every_step_from_the_reference_and_the_last():
    m = build_model(tensile(steps=7))
    tr = run(m, every=1)
    assert np.array_equal(tr.steps, np.arange(8))
    assert np.array_equal(tr.positions[0], m.reference)
    tr = run(m, every=3, save_steps=[5])
    assert np.array_equal(tr.steps, [0, 3, 5, 6, 7])
    assert np.array_equal(run(m, every=None).steps, [0, 7])
    # pe2 is the step-to-step move; pe1 the bond-length misfit
    tr = run(m, every=1)
    assert np.allclose(tr.pe2[4], pe2(tr.positions[3], tr.positions[4]))
    assert np.allclose(tr.pe1[4], pe1(m, tr.positions[4]))
    assert tr.pe1[4].max() > 0


def test_tolerance_stops_relaxation_after_the_leaders_stop():
    m = build_model(tensile(steps=100000, ramp=10))
    tr = run(m, every=None, tol=1e-6)
    assert tr.converged and 10 < tr.steps[-1] < 100000
    assert tr.pe2[-1].max() < 1e-6


@pytest.mark.vector_figures
def test_write_run_writes_the_contract(tmp_path):
    c = tensile(steps=12, saved_steps=(1, 6, 12), tracked=(Tracked("centre", 5, 3),), figure_field="pe2")
    m = build_model(c)
    tr = run(m, every=1)
    files = write_run(m, tr, tmp_path / "out")
    out = tmp_path / "out"
    assert out / "pbd.npz" in files
    with np.load(out / "pbd.npz") as z:
        N, S = m.n_sites, 13
        assert z["reference"].shape == (N, 2) and z["reference"].dtype == np.float64
        assert z["kind"].shape == (N,) and np.issubdtype(z["kind"].dtype, np.integer)
        assert set(np.unique(z["kind"])) == {0, 1, 2}
        assert np.array_equal(z["steps"], np.arange(S)) and np.issubdtype(z["steps"].dtype, np.integer)
        assert z["positions"].shape == (S, N, 2)
        assert z["pe1"].shape == (S, N) and z["pe2"].shape == (S, N)
        assert np.array_equal(z["positions"][0], z["reference"])
    for name in ("configuration.png", "tracked_x.png", "pbd.pvd", "configuration.pdf", "tracked_x.pdf"):
        assert (out / name).stat().st_size > 0
    vtus = sorted((out / "pbd_vtu").glob("*.vtu"))
    assert len(vtus) == S
    import meshio

    mesh = meshio.read(vtus[5])
    assert set(mesh.point_data) >= {"kind", "site_id", "leader_region", "PE1", "PE2", "displacement"}
    # ParaView's convention: reference points; Warp By Vector (displacement) gives step 5
    assert np.allclose(mesh.points[:, :2], m.reference) and np.all(mesh.points[:, 2] == 0)
    assert np.allclose(mesh.points[:, :2] + mesh.point_data["displacement"][:, :2], tr.positions[5])
    assert np.array_equal(mesh.point_data["kind"], m.kind)
    assert mesh.point_data["site_id"][m.tracked_indices[0]] == m.site_number(int(m.tracked_indices[0]))
    assert np.allclose(mesh.point_data["PE1"], tr.pe1[5]) and np.allclose(mesh.point_data["PE2"], tr.pe2[5])
    import xml.etree.ElementTree as ET

    sets = ET.parse(out / "pbd.pvd").getroot().findall("./Collection/DataSet")
    assert [int(d.get("timestep")) for d in sets] == list(tr.steps)  # the real step numbers as times
    assert all((out / d.get("file")).is_file() for d in sets)
    assert not [f for f in os.listdir(out) if f.startswith(".")]  # no temporaries left
