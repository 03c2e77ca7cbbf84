"""The `elastic` rule on the neo-Hookean energy (`rule.model = "neo-hookean"`):
the FEM's energy exactly, no strain under a rigid rotation of the leaders
(for the step's fixed point and the exact equilibrium), the linear rule to
second order at small pulls, the step's fixed point is the equilibrium,
inverted triangles refused."""

import dataclasses
import math

import numpy as np
import pytest

from pbd_vs_fem.case import Case, Fracture, LeaderRegion, Lattice, Program, Rule
from pbd_vs_fem.casefile import case_from_dict, case_to_dict
from pbd_vs_fem.fem import neohookean as fem_nh
from pbd_vs_fem.fem.material import neo_hookean_constants
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem import neohookean_energy as energy
from pbd_vs_fem.pbd import build_model, equilibrium, run, step
from pbd_vs_fem.pbd import elastic_neohookean as enh
from pbd_vs_fem.pbd import rules
from pbd_vs_fem.pbd.engine import State

from pbd_helpers import needs_numba

NEO = Rule("elastic", model="neo-hookean")
LATTICES = [Lattice("square"), Lattice("hexagonal")]
IDS = [lat.kind for lat in LATTICES]


def tensile(rule=NEO, lattice=Lattice("square"), L=8.0, H=4.0, d=(0.4, 0.0), steps=10) -> Case:
    return Case(
        "neo_test", "d", Rectangle(L, H), lattice, rule=rule, steps=steps,
        leaders=(LeaderRegion("left", Box(xmax=0.5)),
                 LeaderRegion("right", Box(xmin=L - 0.5), Program((d[0] / 10, d[1] / 10), 10))),
    )


# ------------------------------------------------------------- energy ---
@pytest.mark.parametrize("nu, plane", [(0.3, "stress"), (0.3, "strain"), (0.5, "stress"), (-0.4, "stress")])
def test_energy_stress_and_tangent_are_the_fems_neo_hookean_model(nu, plane):
    mat = energy.material(nu, plane)
    assert (mat.lam, mat.mu, mat.condense) == pytest.approx(neo_hookean_constants(1.0, nu, plane), rel=1e-15)
    fem = fem_nh.NeoHookean(*neo_hookean_constants(1.0, nu, plane))
    rng = np.random.default_rng(1)
    H = 0.4 * rng.normal(size=(2, 2, 200))
    H = H[:, :, energy.jacobian(H) > 0.05]
    for a, b in zip(energy.response(mat, H), fem_nh.response(fem, H)):
        assert np.abs(a - b).max() <= 1e-13 * max(1.0, np.abs(b).max())


def test_material_refuses_a_nu_without_a_parent():
    with pytest.raises(ValueError, match=r"nu = 0.5 is outside"):
        energy.material(0.5, "strain")


# ------------------------------------------------------------- inputs ---
def test_model_is_a_checked_elastic_parameter_and_round_trips_through_a_case_file():
    assert Rule("elastic").model == "linear" and NEO.model == "neo-hookean"
    assert rules.elastic_model(NEO).finite_strain and not rules.elastic_model(Rule("elastic")).finite_strain
    assert rules.elastic_model(Rule()) is None
    with pytest.raises(ValueError, match=r"unknown rule.model 'mooney'; accepted: linear, neo-hookean"):
        Rule("elastic", model="mooney")
    with pytest.raises(ValueError, match=r"rule.model = 'neo-hookean' is used only by rule 'elastic'"):
        Rule("barycentre", model="neo-hookean")
    c = tensile(Rule("elastic", model="neo-hookean", nu=0.4, plane="strain"))
    assert case_from_dict(case_to_dict(c)).rule == c.rule
    with pytest.raises(ValueError, match="nonlinear"):
        rules.lookup(NEO).stacked_operator(build_model(c))


def test_fracture_is_refused():
    m = build_model(dataclasses.replace(tensile(), fracture=Fracture(3.0)))
    with pytest.raises(ValueError, match="does not model fracture"):
        equilibrium(m)
    with pytest.raises(ValueError, match="does not model fracture"):
        run(m, steps=1, progress=False)


# -------------------------------------------------------------- rigid ---
def corner_case(lattice, L=4.0, H=2.0) -> tuple[Case, np.ndarray]:
    """Four single-site leaders at the body's extreme corners."""
    probe = build_model(Case("p", "p", Rectangle(L, H), lattice, leaders=(LeaderRegion("a", Box()),)))
    p = probe.reference[: probe.n_body]
    picks = [np.argmin(s * p[:, 0] + t * p[:, 1]) for s, t in ((1, 1), (-1, 1), (1, -1), (-1, -1))]
    e = 1e-6
    regs = tuple(LeaderRegion(f"c{i}", Box(p[j, 0] - e, p[j, 0] + e, p[j, 1] - e, p[j, 1] + e))
                 for i, j in enumerate(picks))
    return Case("rot", "r", Rectangle(L, H), lattice, rule=NEO, steps=1, leaders=regs), p[picks]


def _rotated(p, c, angle):
    R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    return c + (p - c) @ R.T


def max_green_strain(model, positions) -> float:
    tri = enh.triangles(model)
    ub = positions[: model.n_body] - model.reference[: model.n_body]
    return float(np.abs(energy.green_strain(enh.gradients(tri, ub))).max())


@pytest.mark.parametrize("lattice", LATTICES, ids=IDS)
@pytest.mark.parametrize("degrees", [30, 90])
def test_a_rigid_rotation_of_the_leaders_leaves_no_strain(lattice, degrees):
    case, corners = corner_case(lattice)
    m = build_model(case)
    c = np.array([2.0, 1.0])
    th = math.radians(degrees)
    # the exact equilibrium, by load stepping through the strained
    # intermediate loads (a fraction of R - I is no rotation)
    x = equilibrium(m, _rotated(corners, c, th) - corners)
    assert max_green_strain(m, x) <= 1e-10
    # the step: the rotated body is its fixed point, and a disturbed one
    # relaxes back to a rotation
    rot = m.reference.copy()
    rot[: m.n_body] = _rotated(m.reference[: m.n_body], c, th)
    mr = build_model(dataclasses.replace(case, leaders=tuple(
        LeaderRegion(r.name, r.region, Program(tuple(v), 1)) for r, v in zip(case.leaders, _rotated(corners, c, th) - corners))))
    s = step(mr, State(1, rot, np.zeros(mr.neighbours.nnz, bool)))
    assert np.abs(s.positions[: m.n_body] - rot[: m.n_body]).max() < 1e-12
    rng = np.random.default_rng(0)
    start = rot.copy()
    start[mr.follower] += 0.05 * rng.normal(size=(len(mr.follower), 2))
    assert max_green_strain(mr, start) > 1e-2
    tr = run(mr, steps=5000, every=None, tol=1e-14, progress=False,
             state=State(1, start, np.zeros(mr.neighbours.nnz, bool)))
    assert tr.converged and max_green_strain(mr, tr.positions[-1]) <= 1e-10


# ------------------------------------------------------ small strain ---
@pytest.mark.parametrize("lattice", LATTICES, ids=IDS)
def test_at_small_pulls_it_is_the_linear_rule_to_second_order(lattice):
    diffs = []
    for d in (0.2, 0.1, 0.05):
        lin = equilibrium(build_model(tensile(Rule("elastic"), lattice, d=(d, 0.5 * d))))
        neo = equilibrium(build_model(tensile(NEO, lattice, d=(d, 0.5 * d))))
        diffs.append(np.abs(neo - lin).max())
    ratios = np.array(diffs[:-1]) / np.array(diffs[1:])
    assert diffs[0] > 1e-4  # a finite-strain effect, not rounding
    assert np.all(np.abs(ratios - 4.0) < 0.3), ratios


# -------------------------------------------------- step, equilibrium ---
def test_the_steps_fixed_point_is_the_equilibrium_and_a_relaxation_reaches_it():
    m = build_model(tensile(L=5.0, H=2.0, d=(1.25, 0.4)))  # a 25 % pull, sheared
    x = equilibrium(m)
    # the exact equilibrium is a fixed point of the step
    s = step(m, State(m.case.steps, x, np.zeros(m.neighbours.nnz, bool)))
    assert np.abs(s.positions - x).max() < 1e-12
    # forces vanish at the followers and not at the leaders
    tri = enh.triangles(m)
    f = enh.forces(tri, enh.rule_material(m.case.rule), x[: m.n_body] - m.reference[: m.n_body])
    fol = np.zeros(m.n_body, dtype=bool)
    fol[m.follower] = True
    assert np.abs(f[fol]).max() < 1e-12 < np.abs(f[~fol]).max()
    # and the paper-style relaxation arrives there
    tr = run(m, steps=5000, every=None, tol=1e-13, progress=False)
    assert tr.converged and np.abs(tr.positions[-1] - x).max() < 1e-9
    lin = equilibrium(build_model(tensile(Rule("elastic"), L=5.0, H=2.0, d=(1.25, 0.4))))
    assert np.abs(lin - x).max() > 1e-2  # the neo-Hookean state is another one


def test_a_leader_that_jumps_through_its_followers_is_refused():
    m = build_model(tensile(d=(-40.0, 0.0), steps=1))  # the right grip jumps 4 units left in one step
    with pytest.raises(ValueError, match=r"inverts the triangles of \d+ follower\(s\) \(J <= 0\) at step 1"):
        run(m, steps=1, every=None, progress=False)


def test_energy_forces_and_tangent_are_consistent_derivatives():
    m = build_model(tensile(lattice=Lattice("hexagonal")))
    tri = enh.triangles(m)
    mat = enh.rule_material(m.case.rule)
    rng = np.random.default_rng(2)
    u = 0.05 * rng.normal(size=(m.n_body, 2))
    f = enh.forces(tri, mat, u)
    du = 1e-6 * rng.normal(size=u.shape)
    dE = enh.energy(tri, mat, u + du) - enh.energy(tri, mat, u - du)
    assert dE == pytest.approx(2 * (f * du).sum(), rel=1e-6)
    A = energy.response(mat, enh.gradients(tri, u))[2]
    df = enh.forces(tri, mat, u + du) - enh.forces(tri, mat, u - du)
    assert np.abs(df - 2 * enh._action(tri, A, du)).max() < 1e-9 * np.abs(df).max() + 1e-16


def test_every_parameter_of_the_rule_changes_what_it_reads():
    base = Rule("elastic", model="neo-hookean", nu=0.3, plane="stress", damping=0.6)
    x = equilibrium(build_model(tensile(base, d=(1.0, 0.0))))
    for other in (dataclasses.replace(base, nu=0.1), dataclasses.replace(base, plane="strain")):
        assert np.abs(equilibrium(build_model(tensile(other, d=(1.0, 0.0)))) - x).max() > 1e-3
    # the damping changes the step, not its fixed point
    runs = [run(build_model(tensile(dataclasses.replace(base, damping=om), d=(1.0, 0.0))), steps=12, every=None,
                progress=False).positions[-1] for om in (0.6, 0.3)]
    assert np.abs(runs[0] - runs[1]).max() > 1e-3


@pytest.mark.parametrize("nu, plane", [(0.3, "stress"), (0.3, "strain"), (0.5, "stress"), (-0.4, "stress")])
def test_a_sites_terms_are_the_energy_stress_and_tangent_contracted_with_its_gradient(nu, plane):
    # the step's closed form (no 2x2x2x2 tangent) against `response`:
    # vol W, vol P G and vol G A G at strains up to ~30 % and rotations
    mat = energy.material(nu, plane)
    rng = np.random.default_rng(4)
    M = 500
    H = 0.3 * rng.uniform(-1, 1, size=(2, 2, M))
    H = H[:, :, energy.jacobian(H) > 0.2]
    G = rng.normal(size=(2, H.shape[2]))
    vol = rng.uniform(0.1, 1.0, size=H.shape[2])
    W, P, A, _ = energy.response(mat, H)
    w, g, K = enh.site_terms(mat, H, G, vol)
    assert np.allclose(w, vol * W, rtol=1e-13, atol=0)
    assert np.abs(g - vol * np.einsum("iJm,Jm->im", P, G)).max() < 1e-13 * np.abs(g).max()
    ref = vol * np.einsum("Jm,iJkLm,Lm->ikm", G, A, G)
    assert np.abs(K - np.stack([ref[0, 0], ref[0, 1], ref[1, 1]])).max() < 1e-13 * np.abs(K).max()
    w2, g2, none = enh.site_terms(mat, H, G, vol, tangent=False)
    assert none is None and np.array_equal(w2, w) and np.array_equal(g2, g)


@needs_numba
@pytest.mark.parametrize("nu, plane", [(0.3, "stress"), (0.3, "strain"), (0.5, "stress"), (-0.4, "stress")])
def test_the_compiled_step_is_the_plain_one(nu, plane):
    # a sheared, pulled and jittered state: the Newton, its line search and
    # (plane stress) the out-of-plane stretch all have work; a roller grip
    # (x prescribed only) leaves one component of its sites to the step
    rule = Rule("elastic", model="neo-hookean", nu=nu, plane=plane)
    case = dataclasses.replace(tensile(rule, L=12.0, H=6.0), leaders=(
        LeaderRegion("left", Box(xmax=0.5), constrain="x"),
        LeaderRegion("right", Box(xmin=11.5), Program((0.04, 0.01), 10))))
    m = build_model(case)
    rng = np.random.default_rng(7)
    ref = m.reference[: m.n_body]
    u = np.zeros((2, m.n_sites))
    u[:, : m.n_body] = (ref @ np.array([[0.15, 0.1], [-0.05, -0.04]])).T + 0.04 * rng.normal(size=(2, m.n_body))
    plain, compiled = np.zeros_like(u), np.zeros_like(u)
    for t in (1, 10):
        enh.Stepper(m, compiled=False)(u, plain, t)
        enh.Stepper(m, compiled=True)(u, compiled, t)
        moved = np.abs(plain - u).max()
        assert moved > 1e-2
        assert np.abs(compiled - plain).max() <= 1e-12 * moved
