import numpy as np
import pytest

from pbd_vs_fem.case import Case, Fracture, LeaderRegion, Lattice, Neighbours, Program, Rule
from pbd_vs_fem.geometry import ASTMD638, Box, Rectangle
from pbd_vs_fem.pbd import State, build_model, equilibrium, initial_state, run, step
from pbd_vs_fem.pbd.rules import bond_lengths

from pbd_helpers import tensile


def test_bonds_break_the_first_step_they_exceed_the_threshold_and_never_heal():
    # pull to 4 units, then push the leaders back to the start: nothing heals
    table = ((8, 4.0, 0.0), (16, 0.0, 0.0))
    c = Case(
        "heal", "d", Rectangle(8, 4), Lattice("square"), fracture=Fracture(1.5),
        leaders=(LeaderRegion("left", Box(xmax=0)), LeaderRegion("right", Box(xmin=8), Program(table=table))),
        steps=30,
    )
    m = build_model(c)
    nbh = m.neighbours
    s = initial_state(m)
    first_break = np.full(nbh.nnz, -1)
    for t in range(1, 31):
        # the intermediate configuration of step t, computed independently
        xi = s.positions.copy()
        lead = m.leaders_at(t)
        xi[: m.n_body][lead] = m.reference[: m.n_body][lead] + c.leader_displacements(t)[m.leader_region[: m.n_body][lead]]
        over = bond_lengths(nbh, xi - m.reference) > 1.5
        new = step(m, s)
        assert np.all(new.broken >= s.broken)  # never heals
        fresh = new.broken & ~s.broken
        exp = over & ~s.broken
        exp[nbh.partner[exp & (nbh.partner >= 0)]] = True
        assert np.array_equal(fresh, exp)
        first_break[fresh] = t
        s = new
    assert s.broken.any() and not s.broken.all()
    # both ends of every broken bond
    p = nbh.partner
    assert np.all(s.broken[p[s.broken & (p >= 0)]])
    tr = run(m, every=1)
    assert np.all(np.diff(tr.broken) >= 0) and tr.broken[-1] > 0
    assert np.array_equal(tr.state.broken, s.broken)


def _detach(s):
    # pulled on the right only: the leader column tears off and leaves a free piece
    return Case(
        "detach", "d", Rectangle(8, 4), Lattice("square"), fracture=Fracture(1.6, s=s),
        leaders=(LeaderRegion("right", Box(xmin=8), Program((0.25, 0.05), 40)),),
        steps=4000, relax_tol=1e-13,
    )


def test_with_s_1_a_detached_piece_returns_to_the_lattice_shape():
    m = build_model(_detach(1.0))
    tr = run(m, every=1)
    assert tr.converged
    fol = m.follower
    # the piece was deformed before it let go ...
    pe1_max = tr.pe1.max(axis=1)
    assert pe1_max.max() > 0.1
    # ... and every bond of it that is intact ends at its reference length
    u = tr.state.positions[fol] - m.reference[fol]
    assert np.abs(u - u.mean(axis=0)).max() < 1e-9
    assert np.abs(u.mean(axis=0)).max() > 0.01  # it is a translated copy, not the reference


def test_s_other_than_1_changes_the_detached_shape():
    m = build_model(_detach(0.8))
    tr = run(m, every=None)
    fol = m.follower
    u = tr.state.positions[fol] - m.reference[fol]
    assert np.abs(u - u.mean(axis=0)).max() > 1e-3


def _small_astm():
    s = ASTMD638("I", scale=8 / 19)
    left, right = s.grips()
    return s, left, right


@pytest.mark.parametrize(
    "kind, nb, rule",
    [
        ("square", Neighbours(), Rule()),
        ("hexagonal", Neighbours(), Rule()),
        ("centred_rectangular", Neighbours(k=5), Rule()),
        ("square", Neighbours(second_shell=True), Rule("poisson", K=0.2)),
        ("square", Neighbours(), Rule(anchored=False)),
    ],
)
@pytest.mark.parametrize("method", ["lu", "iterative"])
def test_equilibrium_equals_relaxation_to_a_tight_tolerance(kind, nb, rule, method):
    s, left, right = _small_astm()
    c = Case(
        "eq", "d", s, Lattice(kind), neighbours=nb, rule=rule,
        leaders=(LeaderRegion("left", left), LeaderRegion("right", right, Program((0.5, 0.1), 6))),
        steps=60000,
    )
    m = build_model(c)
    x = equilibrium(m, method=method)
    tr = run(m, every=None, tol=1e-13, progress=False)
    assert tr.converged
    assert np.abs(tr.state.positions - x).max() < 1e-9
    # the fixed point really is one: a step leaves it where it is
    s1 = step(m, State(c.steps, x, np.zeros(m.neighbours.nnz, bool)))
    assert np.abs(s1.positions - x).max() < 1e-11


def test_equilibrium_takes_given_leader_displacements_and_releases():
    c = tensile()
    m = build_model(c)
    x1 = equilibrium(m, [[0.0, 0.0], [1.0, 0.0]])
    x2 = equilibrium(m, [[0.0, 0.0], [2.0, 0.0]])
    assert np.abs((x2 - m.reference) - 2 * (x1 - m.reference)).max() < 1e-12


def test_category_change_turns_leaders_into_followers():
    c = Case(
        "release", "d", Rectangle(8, 4), Lattice("square"),
        leaders=(
            LeaderRegion("left", Box(xmax=0)),
            LeaderRegion("right", Box(xmin=8), Program((0.2, 0.0), 10), release_step=11),
        ),
        steps=3000, relax_tol=1e-13,
    )
    m = build_model(c)
    assert m.leaders_at(10)[m.leader_region[: m.n_body] == 1].all()
    assert not m.leaders_at(11)[m.leader_region[: m.n_body] == 1].any()
    tr = run(m, every=1, steps=12)
    right = np.flatnonzero(m.leader_region == 1)
    assert np.allclose(tr.positions[10, right, 0], m.reference[right, 0] + 2.0)
    assert np.all(tr.positions[11, right, 0] < m.reference[right, 0] + 2.0)
    # once released, the whole body relaxes back to the clamp
    tr = run(m, every=None)
    assert np.abs(tr.state.positions - m.reference).max() < 1e-9
    assert np.abs(equilibrium(m) - m.reference).max() < 1e-12


def test_astm_fixed_point_is_mirror_symmetric_when_the_lattice_is():
    # scale 2: L0 = 330 and W0 = 38 are whole spacings, so the body, the grips
    # and the frame are mirror symmetric, and so is the fixed point.
    s = ASTMD638("I", scale=2.0)
    left, right = s.grips()
    d = 50.0
    c = Case(
        "astm", "d", s, Lattice("square"),
        leaders=(LeaderRegion("left", left), LeaderRegion("right", right, Program((2.5, 0), 20))),
        steps=20,
    )
    m = build_model(c)
    u = equilibrium(m)[: m.n_body] - m.reference[: m.n_body]
    x0 = m.reference[: m.n_body]
    L0, W0 = s.dim("L0"), s.dim("W0")
    key = {tuple(np.round(p, 6)): i for i, p in enumerate(x0)}
    mx = np.array([key[(round(L0 - p[0], 6), round(p[1], 6))] for p in x0])
    my = np.array([key[(round(p[0], 6), round(W0 - p[1], 6))] for p in x0])
    assert np.abs(u[:, 0] - (d - u[mx, 0])).max() < 1e-9 * d
    assert np.abs(u[:, 1] - u[mx, 1]).max() < 1e-9 * d
    assert np.abs(u[:, 1] + u[my, 1]).max() < 1e-9 * d
    assert np.abs(u[:, 0] - u[my, 0]).max() < 1e-9 * d


def test_fictitious_points_sit_at_s_times_the_lattice_bond_from_the_site():
    from pbd_vs_fem.pbd.fracture import fictitious_points, thresholds

    c = tensile(w=6.0, h=3.0, fracture=Fracture(1.2, s=0.5), neighbours=Neighbours(second_shell=True))
    m = build_model(c)
    thr = thresholds(m)
    assert set(thr[m.neighbours.shell == 1]) == {1.2} and set(thr[m.neighbours.shell == 2]) == {1.2}
    rng = np.random.default_rng(0)
    prev = m.reference + rng.standard_normal(m.reference.shape)
    broken = np.zeros(m.neighbours.nnz, bool)
    broken[[0, 5, 9]] = True
    f = fictitious_points(m, prev, broken)
    nbh = m.neighbours
    for row, b in zip(f, [0, 5, 9]):
        j, k = nbh.rows[b], nbh.indices[b]
        assert np.allclose(row, prev[j] + 0.5 * (m.reference[k] - m.reference[j]))
