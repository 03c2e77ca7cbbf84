"""The Chebyshev relaxation: its spectrum on a strip where it is known in
closed form, its schedule against the closed form, its fixed point and its
step count against Jacobi's, and the stopping measures."""

import dataclasses
import json
import math

import numpy as np
import pytest

from pbd_vs_fem import pbd
from pbd_vs_fem.case import Fracture, Relaxation, Rule
from pbd_vs_fem.casefile import CaseFileError, case_from_dict, case_to_dict
from pbd_vs_fem.catalogue import ASTM_SHAPE, get_case
from pbd_vs_fem.geometry import ASTMD638
from pbd_vs_fem.pbd import chebyshev

from pbd_helpers import tensile


def strip(n=30, h=4.0, relaxation=Relaxation(), steps=20000, **kw):
    """A square-lattice strip with n follower columns between two clamped
    leader columns, pulled by 1 over 10 steps."""
    return tensile(w=n + 1.0, h=h, v=(0.1, 0.0), ramp=10, steps=steps, relaxation=relaxation, **kw)


def test_strip_spectrum_is_the_closed_form():
    # barycentre, k = 4, the frame copying the edge rows (a reflecting
    # edge): M = (S_x + S_y) / 4, S_x the path of n sites between clamps
    # (eigenvalues 2 cos(pi k / (n + 1))), S_y the path of H rows with
    # reflecting ends (2 cos(pi m / H), m = 0..H-1). So lambda_max =
    # (1 + cos(pi / (n + 1))) / 2 and lambda_min = -(cos(pi / (n + 1)) +
    # cos(pi / H)) / 2.
    n, rows = 30, 5
    model = pbd.build_model(strip(n, h=rows - 1.0))
    spec = chebyshev.spectrum(chebyshev.follower_operator(model, model.case.steps))
    c = math.cos(math.pi / (n + 1))
    assert spec.n_free == 2 * n * rows
    assert spec.hi == pytest.approx((1 + c) / 2, abs=1e-12)
    lo = -(c + math.cos(math.pi / rows)) / 2
    assert spec.lo == pytest.approx(lo, abs=1e-3)
    assert lo - 5e-3 < spec.lo_bound <= lo  # the centring's low end: a little below
    assert spec.imag == pytest.approx(0.0, abs=1e-9)
    assert spec.rho == pytest.approx((1 + c) / 2, abs=1e-12)


def test_schedule_matches_its_closed_form():
    for rho in (0.3, 0.9, 0.99991429566768, 1 - 4.49e-6):
        k = np.arange(1, 3001)
        w = chebyshev.omegas(rho, len(k))
        assert w[0] == 1.0 and w[1] == pytest.approx(2 / (2 - rho**2), rel=1e-15)
        assert np.allclose(w, chebyshev.omega_closed_form(rho, k), rtol=1e-12, atol=0)
        # from omega(2) it falls to 2 / (1 + sqrt(1 - rho^2)), the optimal SOR factor
        assert (np.diff(w[1:]) <= 0).all() and w[-1] >= 2 / (1 + math.sqrt(1 - rho**2)) - 1e-12
    with pytest.raises(ValueError, match="rho"):
        chebyshev.omegas(1.0, 3)


def test_semi_iteration_runs_the_schedule():
    spec = chebyshev.Spectrum(-0.5, 0.9)
    semi = chebyshev.SemiIteration(spec, start=3)
    u, out = np.zeros((2, 4)), np.ones((2, 4))
    seen = []
    for t in range(1, 12):
        semi.combine(t, u, out)
        seen.append(semi.omega if t >= 3 else None)
    assert seen[:2] == [None, None]
    assert np.allclose(seen[2:], chebyshev.omegas(spec.rho_centred, 9), rtol=1e-15)


def _steps_to(case, tol):
    tr = pbd.run(pbd.build_model(dataclasses.replace(case, relaxation=dataclasses.replace(case.relaxation, tol=tol))),
                 every=None, progress=False)
    return tr


def test_chebyshev_arrives_at_jacobis_fixed_point_in_fewer_steps():
    n, tol = 30, 1e-8
    jac = _steps_to(strip(n), tol)
    che = _steps_to(strip(n, relaxation=Relaxation("chebyshev")), tol)
    assert jac.converged and che.converged
    assert jac.relaxation["measure"] == che.relaxation["measure"] == "distance"
    # both within tol of the fixed point, so within 2 tol of each other
    pull = 1.0
    fol = chebyshev.followers(pbd.build_model(strip(n)))
    d = jac.positions[-1][fol] - che.positions[-1][fol]
    assert math.sqrt((d**2).sum() / len(fol)) / pull < 2 * tol
    # the counts the spectrum predicts: Jacobi ~ log(tol / d0) / log(rho),
    # Chebyshev ~ log(tol / 2 d0) / log(r), r = rho_c / (1 + sqrt(1 - rho_c^2))
    spec = chebyshev.Spectrum(che.relaxation["lambda_min"], che.relaxation["lambda_max"])
    n_jac = int(jac.steps[-1]) - 10
    n_che = int(che.steps[-1]) - 10
    assert n_jac == pytest.approx(spec.steps_to(tol, accelerated=False), rel=0.25)
    assert n_che <= spec.steps_to(tol, accelerated=True)
    assert n_che < n_jac / 5


def test_the_loading_steps_are_the_papers():
    # the semi-iteration starts once the leaders stop (step 10): the steps
    # before are Jacobi's, bit for bit, and the delay holds it back further
    jac = pbd.run(pbd.build_model(strip(20, steps=40)), progress=False)
    che = pbd.run(pbd.build_model(strip(20, steps=40, relaxation=Relaxation("chebyshev", delay=5))), progress=False)
    assert che.relaxation["start"] == 16
    assert np.array_equal(jac.positions[:16], che.positions[:16])
    assert not np.array_equal(jac.positions[16], che.positions[16])


def test_bound_is_the_measure_where_no_fixed_point_is_computed():
    # a fracture threshold no bond reaches: the case has no computed fixed
    # point, so the run stops on the bound, and the bound holds
    tol = 1e-6
    case = strip(20, fracture=Fracture(first_shell=100.0), relaxation=Relaxation("chebyshev", tol=tol))
    tr = pbd.run(pbd.build_model(case), every=None, progress=False)
    assert tr.converged and tr.relaxation["measure"] == "bound"
    plain = pbd.build_model(strip(20))
    x_star = pbd.equilibrium(plain)
    fol = chebyshev.followers(plain)
    d = tr.positions[-1][fol] - x_star[fol]
    dist = math.sqrt((d**2).sum() / len(fol))
    assert dist <= tr.relaxation["value"] < tol
    # and it is no empty promise: the distance is within a few orders of it
    assert dist > 1e-3 * tr.relaxation["value"]


def test_residual_and_pe2_say_converged_when_the_state_is_not():
    # after 2000 Jacobi steps on a long strip the last step moves no site
    # by a hundredth of the distance still to go; the bound sees it (and,
    # the operator being symmetric and the error in its slowest mode, it
    # is nearly the distance itself)
    case = strip(60, steps=2000, relaxation=Relaxation(tol=1e-12))
    model = pbd.build_model(case)
    tr = pbd.run(model, every=None, progress=False)
    dist = tr.relaxation["value"]
    assert tr.relaxation["measure"] == "distance" and not tr.converged
    assert tr.pe2[-1].max() < 1e-2 * dist
    u = np.ascontiguousarray((tr.positions[-1] - model.reference).T)
    out = np.empty_like(u)
    pbd.Engine(model).advance(u.copy(), out, case.steps + 1, pbd.Bonds.of(model))
    spec = chebyshev.relaxation_spectrum(model, case.steps)
    free = chebyshev.free_components(model, case.steps)
    fol = chebyshev.followers(model)
    x_star = np.ascontiguousarray((pbd.equilibrium(model) - model.reference).T)
    after = chebyshev.distance(out, x_star, fol, 1.0)
    assert after < dist
    bound = chebyshev.residual_bound(u, out, free, spec, len(fol), 1.0)
    assert after <= bound < 1.01 * after


@pytest.mark.parametrize("rule", [Rule(), Rule("elastic", nu=0.3, plane="stress")])
def test_a_small_dog_bone_arrives_within_the_papers_budget(rule):
    # astm_square at a third of its size: Jacobi is still far from its
    # fixed point after the paper's 2650 steps, Chebyshev within 1e-3 of
    # the pull well before
    base = get_case("astm_square")
    small = ASTMD638("I", scale=ASTM_SHAPE.scale / 3)
    g = 0.5 * (small.dim("L0") - small.dim("D"))
    L0 = small.bounds[2]
    leaders = (
        dataclasses.replace(base.leaders[0], region=dataclasses.replace(base.leaders[0].region, xmax=g)),
        dataclasses.replace(base.leaders[1], region=dataclasses.replace(base.leaders[1].region, xmin=L0 - g)),
    )
    case = dataclasses.replace(base, shape=small, leaders=leaders, rule=rule, gauge=small.gauge(), tracked=(),
                               relaxation=Relaxation(tol=1e-3))
    jac = pbd.run(pbd.build_model(case), every=None, progress=False)
    che = pbd.run(pbd.build_model(dataclasses.replace(case, relaxation=Relaxation("chebyshev", tol=1e-3))),
                  every=None, progress=False)
    assert not jac.converged and jac.relaxation["value"] > 0.05
    assert che.converged and int(che.steps[-1]) <= 2650 and che.relaxation["value"] < 1e-3


def test_case_file_reads_and_writes_the_relaxation():
    d = case_to_dict(strip(10, relaxation=Relaxation("chebyshev", delay=3, tol=1e-4)))
    assert d["relaxation"] == {"method": "chebyshev", "delay": 3, "tol": 1e-4}
    assert case_from_dict(d).relaxation == Relaxation("chebyshev", delay=3, tol=1e-4)
    d["relaxation"] = {"method": "gauss-seidel"}
    with pytest.raises(CaseFileError, match="jacobi | chebyshev"):
        case_from_dict(d)
    d["relaxation"] = {"tol": 0.0}
    with pytest.raises(CaseFileError, match="relaxation.tol"):
        case_from_dict(d)
    with pytest.raises(ValueError, match="accepted: jacobi, chebyshev"):
        Relaxation("sor")


def test_the_npz_and_the_log_say_how_the_run_relaxed(tmp_path, caplog):
    case = strip(10, steps=200, relaxation=Relaxation("chebyshev", tol=1e-6))
    model = pbd.build_model(case)
    with caplog.at_level("INFO", logger="pbd_vs_fem.pbd.chebyshev"):
        tr = pbd.run(model, progress=False)
    assert "relaxation spectrum rho 0.979746" in caplog.text  # (1 + cos(pi / 11)) / 2
    path = pbd.write_run(model, tr, tmp_path, figures=False, vtu=False)[0]
    with np.load(path) as z:
        meta = json.loads(str(z["relaxation"]))
    assert meta["method"] == "chebyshev" and meta["measure"] == "distance" and meta["stopped"]
    assert meta["rho"] == pytest.approx((1 + math.cos(math.pi / 11)) / 2, abs=1e-12)


def test_one_sided_bonds_are_refused():
    # k = 5 on the square lattice: the fifth neighbour does not hold the bond
    # back, the step is not symmetric in any weighted norm and its spectrum
    # may leave the real axis, where the semi-iteration diverges
    from pbd_vs_fem.case import Neighbours

    case = strip(10, steps=30, relaxation=Relaxation("chebyshev"), neighbours=Neighbours(k=5))
    model = pbd.build_model(case)
    assert not chebyshev.mutual_bonds(model)
    assert chebyshev.mutual_bonds(pbd.build_model(strip(10)))
    with pytest.raises(ValueError, match="accepted: method = 'jacobi'"):
        pbd.run(model, progress=False)


def test_a_rule_without_a_fixed_operator_relaxes_on_its_reference_spectrum():
    # distance weights: no computed fixed point, so both runs stop on the
    # bound (from the reference weights' spectrum) and land together
    tol = 1e-6
    case = strip(30, rule=Rule("distance_weighted"), relaxation=Relaxation(tol=tol))
    jac = pbd.run(pbd.build_model(case), every=None, progress=False)
    che = pbd.run(pbd.build_model(dataclasses.replace(case, relaxation=Relaxation("chebyshev", tol=tol))),
                  every=None, progress=False)
    assert jac.relaxation["measure"] == che.relaxation["measure"] == "bound"
    assert jac.converged and che.converged and int(che.steps[-1]) < int(jac.steps[-1]) / 5
    assert "an estimate" in che.relaxation["spectrum_of"]
    fol = chebyshev.followers(pbd.build_model(case))
    d = jac.positions[-1][fol] - che.positions[-1][fol]
    assert math.sqrt((d**2).sum() / len(fol)) < 2 * tol


@pytest.mark.parametrize("rule", [Rule(), Rule("poisson", K=0.01), Rule("elastic", nu=0.3, plane="stress")],
                         ids=["barycentre", "poisson", "elastic"])
@pytest.mark.parametrize("grip", ["xy", "x"])
def test_every_linear_rule_and_grip_lands_on_its_fixed_point(rule, grip):
    # the free components include a roller grip's free one; the Poisson
    # rule's y reads x (a block-triangular step, real spectrum); the
    # elastic rule's 2x2 blocks couple the two
    tol = 1e-8
    case = strip(16, h=6.0, rule=rule, relaxation=Relaxation("chebyshev", tol=tol))
    right = dataclasses.replace(case.leaders[1], constrain=grip)
    case = dataclasses.replace(case, leaders=(case.leaders[0], right))
    model = pbd.build_model(case)
    tr = pbd.run(model, every=None, progress=False)
    assert tr.converged and tr.relaxation["measure"] == "distance"
    spec = chebyshev.Spectrum(tr.relaxation["lambda_min"], tr.relaxation["lambda_max"])
    assert int(tr.steps[-1]) - 10 <= spec.steps_to(tol, accelerated=True)
    fol = chebyshev.followers(model)
    d = tr.positions[-1][fol] - pbd.equilibrium(model)[fol]
    assert math.sqrt((d**2).sum() / len(fol)) < tol


def test_a_released_grip_holds_the_semi_iteration_back_until_it_is_a_follower():
    case = strip(12, steps=1000, relaxation=Relaxation("chebyshev", tol=1e-6))
    held = dataclasses.replace(case.leaders[1], release_step=25)
    case = dataclasses.replace(case, leaders=(case.leaders[0], held))
    model = pbd.build_model(case)
    tr = pbd.run(model, every=None, progress=False)
    assert chebyshev.last_change(case) == 25 and tr.relaxation["start"] == 26
    # the spectrum is that of the step with the released grip free
    assert tr.relaxation["n_free"] == 2 * int(np.count_nonzero(~model.leaders_at(25)[: model.n_body]))
    assert tr.converged


@pytest.mark.parametrize("rule", [Rule(), Rule("elastic", nu=0.3, plane="stress")], ids=["barycentre", "elastic"])
def test_the_fused_kernels_relax_as_the_sparse_products_do(rule):
    pytest.importorskip("numba")
    case = strip(16, h=6.0, steps=120, rule=rule, relaxation=Relaxation("chebyshev"))
    model = pbd.build_model(case)
    ref = pbd.run(model, every=None, progress=False, backend="scipy")
    fused = pbd.run(model, every=None, progress=False, backend="numba")
    assert np.allclose(fused.positions[-1], ref.positions[-1], rtol=0, atol=1e-10)
    assert fused.relaxation["value"] == pytest.approx(ref.relaxation["value"], rel=1e-6, abs=1e-12)


def test_the_runs_distance_is_the_plain_one():
    model = pbd.build_model(strip(8, relaxation=Relaxation("chebyshev", tol=1e-3)))
    relaxer = chebyshev.Relaxer(model, 0, model.case.steps, lambda: pbd.equilibrium(model))
    u = np.random.default_rng(1).standard_normal((2, model.n_sites))
    fol = chebyshev.followers(model)
    assert relaxer._distance(u) == pytest.approx(chebyshev.distance(u, relaxer.u_star, fol, relaxer.pull), rel=1e-13)


@pytest.mark.parametrize("fracture", [None, Fracture(first_shell=100.0)], ids=["distance", "bound"])
def test_a_run_that_ends_while_the_leaders_move_has_nothing_to_measure(fracture):
    case = strip(8, steps=10, fracture=fracture, relaxation=Relaxation("chebyshev", tol=1e-3))
    tr = pbd.run(pbd.build_model(case), every=None, progress=False)
    assert tr.relaxation["value"] is None and "rho" not in tr.relaxation and not tr.converged
    assert "n/a" in chebyshev.describe(tr.relaxation)
