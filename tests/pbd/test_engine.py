import math

import numpy as np
import pytest

from pbd_vs_fem.case import (
    Frame,
    LATTICES, RULES, Case, Fracture, LeaderRegion, Lattice, Neighbours, Program, Rule,
)
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import State, build_model, equilibrium, initial_state, run, step
from pbd_vs_fem.pbd.rules import operator

from pbd_helpers import reference_step, tensile

NEIGHBOURHOODS = {"cn": Neighbours(), "k5": Neighbours(k=5), "2nd": Neighbours(second_shell=True)}


def _rule(name, anchored=True):
    return Rule(name, K=0.3 if name == "poisson" else 0.0, anchored=anchored)


@pytest.mark.parametrize("kind", LATTICES)
@pytest.mark.parametrize("nb", list(NEIGHBOURHOODS))
@pytest.mark.parametrize("rule", RULES)
def test_undeformed_lattice_stays_at_rest(kind, nb, rule):
    c = tensile(Lattice(kind), v=(0.0, 0.0), steps=6, neighbours=NEIGHBOURHOODS[nb], rule=_rule(rule))
    m = build_model(c)
    tr = run(m, every=1)
    # anchored votes: the reference is exactly a fixed point, bit for bit
    assert np.array_equal(tr.positions, np.broadcast_to(m.reference, tr.positions.shape))
    assert not tr.pe1.any() and not tr.pe2.any()


def test_literal_votes_keep_symmetric_neighbourhoods_at_rest_but_drift_for_k5():
    still = build_model(tensile(Lattice("hexagonal"), v=(0, 0), rule=Rule(anchored=False)))
    tr = run(still, steps=5)
    assert np.abs(tr.state.positions - still.reference).max() < 1e-12
    drift = build_model(tensile(Lattice("square"), v=(0, 0), rule=Rule(anchored=False), neighbours=Neighbours(k=5)))
    tr = run(drift, steps=5)
    assert np.abs(tr.state.positions - drift.reference).max() > 0.05


def _perturbed(m, seed, broken_frac=0.0):
    rng = np.random.default_rng(seed)
    x = m.reference + 0.2 * rng.standard_normal(m.reference.shape)
    broken = rng.random(m.neighbours.nnz) < broken_frac
    p = m.neighbours.partner
    broken[p[broken & (p >= 0)]] = True
    return x, broken


CONFIGS = [
    dict(lattice=Lattice("square"), rule=_rule("barycentre")),
    dict(lattice=Lattice("hexagonal"), rule=_rule("distance_weighted")),
    dict(lattice=Lattice("square"), rule=_rule("poisson"), neighbours=Neighbours(second_shell=True)),
    dict(lattice=Lattice("centred_rectangular"), rule=_rule("barycentre", False), neighbours=Neighbours(k=5)),
    dict(lattice=Lattice("honeycomb"), rule=_rule("distance_weighted", False), fracture=Fracture(1.1, s=0.7)),
    dict(lattice=Lattice("square"), rule=_rule("distance_weighted", False), neighbours=Neighbours(k=5)),
    dict(lattice=Lattice("oblique"), rule=_rule("poisson"), fracture=Fracture(1.3, s=1.0)),
    dict(
        lattice=Lattice("square"), rule=_rule("barycentre"), neighbours=Neighbours(second_shell=True),
        fracture=Fracture(1.2, second_shell=1.6, s=1.2),
    ),
    # the readings of the paper
    dict(
        lattice=Lattice("centred_rectangular"), rule=_rule("barycentre"), neighbours=Neighbours(k=5, tie="-x"),
        fracture=Fracture(1.1, fictitious="reference", distance="manhattan", leader_bonds=False),
    ),
    dict(lattice=Lattice("centred_rectangular"), rule=_rule("distance_weighted"), fracture=Fracture(1.0, distance="squared", s=0.8)),
    dict(lattice=Lattice("square"), rule=_rule("poisson"), frame=Frame("static"), fracture=Fracture(1.3, fictitious="reference")),
]


@pytest.mark.parametrize("cfg", range(len(CONFIGS)))
def test_step_matches_a_plain_per_site_transcription(cfg):
    c = tensile(w=6.0, h=4.0, **CONFIGS[cfg])
    m = build_model(c)
    x, broken = _perturbed(m, cfg, 0.1 if c.fracture else 0.0)
    for t in (1, 7):
        s1 = step(m, State(t - 1, x, broken))
        x2, b2 = reference_step(m, x, broken, t)
        assert np.array_equal(s1.broken, b2)
        assert np.abs(s1.positions - x2).max() < 1e-12
    # step is pure
    x_copy = x.copy()
    step(m, State(0, x, broken))
    assert np.array_equal(x, x_copy)


def test_run_equals_repeated_steps():
    c = tensile(rule=_rule("distance_weighted"), fracture=Fracture(1.4), steps=15)
    m = build_model(c)
    tr = run(m, every=1)
    s = initial_state(m)
    for t in range(1, 16):
        s = step(m, s)
        assert np.abs(tr.positions[t] - s.positions).max() < 1e-13
    assert np.array_equal(tr.state.broken, s.broken)


@pytest.mark.parametrize("kind", ["square", "hexagonal", "honeycomb", "centred_rectangular"])
@pytest.mark.parametrize("rule", ["barycentre", "distance_weighted"])
def test_rigid_translation_of_all_leaders_relaxes_to_a_rigid_translation(kind, rule):
    d = np.array([0.7, -0.4])
    c = Case(
        "rigid", "d", Rectangle(6, 4), Lattice(kind), rule=Rule(rule),
        leaders=(
            LeaderRegion("left", Box(xmax=0.1), Program(tuple(d / 10), 10)),
            LeaderRegion("right", Box(xmin=5.1), Program(tuple(d / 10), 10)),
        ),
        steps=5000,
    )
    m = build_model(c)
    tr = run(m, every=None, tol=1e-14)
    assert tr.converged
    assert np.abs(tr.state.positions - (m.reference + d)).max() < 1e-11
    if rule == "barycentre":
        assert np.abs(equilibrium(m) - (m.reference + d)).max() < 1e-12


def test_clamped_strip_square_lattice_pulled_in_x_is_exactly_linear():
    d, L = 2.0, 20.0
    c = Case(
        "strip", "d", Rectangle(L, 4), Lattice("square"),
        leaders=(LeaderRegion("left", Box(xmax=0)), LeaderRegion("right", Box(xmin=L), Program((d / 10, 0), 10))),
        steps=10,
    )
    m = build_model(c)
    x = equilibrium(m)
    u = x - m.reference
    x0 = m.reference[:, 0]
    body = slice(0, m.n_body)
    assert np.abs(u[body, 0] - d * x0[body] / L).max() < 1e-9 * d
    assert np.abs(u[:, 1]).max() < 1e-9 * d


@pytest.mark.parametrize("kind", ["square", "hexagonal"])
def test_clamped_strip_pulled_along_its_rows_is_exactly_linear(kind):
    # Hexagonal rows lie along x (every other one shifted by a/2), so the
    # clamps that are single rows of sites are the bottom and top rows: the
    # strip stands along y and is pulled in y.
    d = 3.0
    rows = 20
    H = rows * math.sqrt(3) / 2 if kind == "hexagonal" else float(rows)
    c = Case(
        "strip", "d", Rectangle(4, H + 1e-9), Lattice(kind),
        leaders=(
            LeaderRegion("bottom", Box(ymax=0.1)),
            LeaderRegion("top", Box(ymin=H - 0.1), Program((0, d / 10), 10)),
        ),
        steps=10,
    )
    m = build_model(c)
    u = equilibrium(m) - m.reference
    y0 = m.reference[: m.n_body, 1]
    assert np.abs(u[: m.n_body, 1] - d * y0 / H).max() < 1e-9 * d
    assert np.abs(u[:, 0]).max() < 1e-9 * d


@pytest.mark.parametrize(
    "kind, nb, layer",
    [
        ("square", Neighbours(), lambda x: x),
        ("square", Neighbours(second_shell=True), lambda x: np.ceil(x / 2)),
        ("hexagonal", Neighbours(), lambda x: np.ceil(x - 1e-9)),
    ],
)
def test_a_follower_k_layers_from_the_leaders_first_moves_at_step_k(kind, nb, layer):
    c = Case(
        "delay", "d", Rectangle(12, 4), Lattice(kind), neighbours=nb,
        leaders=(LeaderRegion("left", Box(xmax=0.1), Program((0.1, 0.05), 30)),),
        steps=14,
    )
    m = build_model(c)
    tr = run(m, every=1)
    moved = np.abs(tr.positions - m.reference).max(axis=2) > 0  # (S, N)
    first = np.where(moved.any(axis=0), moved.argmax(axis=0), 10**9)
    fol = m.follower
    x = m.reference[fol, 0]
    expect = layer(x).astype(int)
    reach = expect <= 14
    assert np.array_equal(first[fol][reach], expect[reach])
    assert np.all(first[fol][~reach] == 10**9)


def test_frame_moves_with_the_mean_of_its_assigned_sites():
    m = build_model(tensile(Lattice("hexagonal"), neighbours=Neighbours(second_shell=True)))
    x, _ = _perturbed(m, 3)
    s = step(m, State(4, x, np.zeros(m.neighbours.nnz, bool)))
    u = s.positions - m.reference
    F = m.frame_matrix.tocsr()
    several = 0
    for f in range(m.n_frame):
        cols = F.indices[F.indptr[f] : F.indptr[f + 1]]
        several += len(cols) > 1
        assert np.abs(u[m.n_body + f] - u[cols].mean(axis=0)).max() < 1e-14
    assert several > 10


def test_barycentre_on_the_triangular_lattice_is_the_p1_laplacian():
    c = tensile(Lattice("hexagonal", a=1.7), w=12.0, h=8.0)
    m = build_model(c)
    W, src = operator(m, "barycentre")
    assert not src.any()
    # P1 stiffness on the triangulated lattice: triangles (n1, n2), (n1+1, n2), (n1, n2+1) and
    # (n1+1, n2), (n1+1, n2+1), (n1, n2+1) over all sites (body and frame).
    key = {tuple(s[:2]): i for i, s in enumerate(m.sites)}
    tris = []
    for (n1, n2), i in key.items():
        for tri in (((n1, n2), (n1 + 1, n2), (n1, n2 + 1)), ((n1 + 1, n2), (n1 + 1, n2 + 1), (n1, n2 + 1))):
            if all(t in key for t in tri):
                tris.append([key[t] for t in tri])
    tris = np.array(tris)
    N = m.n_sites
    K = np.zeros((N, N))
    for t in tris:
        p = m.reference[t]
        B = np.array([[1, *p[0]], [1, *p[1]], [1, *p[2]]])
        G = np.linalg.inv(B)[1:]  # gradients of the three hat functions (2, 3)
        area = 0.5 * abs(np.linalg.det(B))
        K[np.ix_(t, t)] += area * G.T @ G
    Wd = W.toarray()
    interior = [j for j in range(m.n_body) if np.isclose(K[j, j], 2 * math.sqrt(3))]
    assert len(interior) > 0.5 * m.n_body
    for j in interior:
        assert np.abs(K[j] / K[j, j] - (np.eye(N)[j] - Wd[j])).max() < 1e-14


def test_run_saves_every_kth_step_the_extra_steps_and_the_last_from_a_later_start():
    """The stepping loop's schedule: from a state at step 3, 8 more steps,
    every 3rd saved plus the asked-for 5 and the last; the start is kept."""
    m = build_model(tensile(Lattice("square"), steps=20))
    first = run(m, steps=3, every=None, progress=False)
    tr = run(m, steps=8, every=3, save_steps=(5,), state=first.state, progress=False)
    assert tr.steps.tolist() == [3, 5, 6, 9, 11]
    whole = run(m, steps=11, every=1, progress=False)
    assert np.allclose(tr.positions[-1], whole.positions[-1], atol=1e-12, rtol=0)
    assert np.allclose(tr.positions[1], whole.positions[5], atol=1e-12, rtol=0)


@pytest.mark.parametrize("backend", ["scipy", "numba"])
def test_a_run_without_pe1_saves_the_same_steps_positions_and_pe2(backend):
    """`run(pe1=False)`: PE1 left NaN at every saved step; the saved steps,
    positions, PE2, the stopping test's outcome and the final state as
    with PE1 recorded."""
    m = build_model(tensile(w=12.0, h=8.0, steps=40))
    a = run(m, steps=40, every=3, tol=1e-3, progress=False, backend=backend)
    b = run(m, steps=40, every=3, tol=1e-3, progress=False, backend=backend, pe1=False)
    assert np.isfinite(a.pe1).all() and np.isnan(b.pe1).all()
    for f in ("steps", "positions", "pe2", "broken"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    assert a.converged == b.converged
    assert np.array_equal(a.state.positions, b.state.positions)


# --------------------------------------------------- the state a step maps ---
def _fracture_run(backend):
    """tensile_hexagonal_fracture's 60 steps, every step saved (bonds
    break at steps 24-42)."""
    from pbd_vs_fem.catalogue import CASES

    m = build_model(CASES["tensile_hexagonal_fracture"])
    return m, run(m, steps=60, every=1, backend=backend, progress=False)


@pytest.mark.parametrize("backend", ["scipy", "numba"])
def test_a_step_maps_its_state_to_the_next_and_leaves_it_untouched(backend):
    """`step` from a state in the middle of the fracture, twice: the same
    new state both times, the old one untouched, and the bonds it breaks
    those the run broke at that step, with that break step."""
    m, full = _fracture_run(backend)
    t = int(np.flatnonzero(np.diff(full.broken) > 0)[1])  # the step before bonds break
    broken_t = full.broken_at(t)
    s = State(t, full.positions[t].copy(), broken_t.copy(), np.where(broken_t, full.break_step, -1).astype(np.int32))
    before = (s.positions.copy(), s.broken.copy(), s.break_step.copy())
    a, b = step(m, s, backend), step(m, s, backend)
    for x, y in zip(before, (s.positions, s.broken, s.break_step)):
        assert np.array_equal(x, y)
    assert a.t == t + 1 and np.array_equal(a.positions, b.positions) and np.array_equal(a.broken, b.broken)
    # (from positions, not the run's displacements: the same to rounding)
    assert np.allclose(a.positions, full.positions[t + 1], atol=1e-12, rtol=0)
    assert np.array_equal(a.broken, full.broken_at(t + 1)) and a.broken.sum() > s.broken.sum()
    assert np.array_equal(a.break_step, np.where(a.broken, full.break_step, -1))
    assert (a.break_step[a.broken & ~s.broken] == t + 1).all()


@pytest.mark.parametrize("backend", ["scipy", "numba"])
def test_one_engine_steps_two_runs_in_turn_as_their_own_engines_do(backend):
    """The engine keeps no run's bonds: two runs of the fracture case, one
    some steps ahead of the other, stepped in turn by one engine (its
    operator follows the bonds each step is given) land where each lands
    with an engine of its own, bit for bit."""
    from pbd_vs_fem.pbd import Bonds, Engine
    from pbd_vs_fem.pbd.engine import _disp

    m, full = _fracture_run(backend)

    def start(t0):
        return [t0, _disp(m, full.positions[t0]), Bonds.of(m, State(t0, full.positions[t0], full.broken_at(t0)))]

    def advance(eng, r):
        t, u, bonds = r
        out = np.empty_like(u)
        eng.advance(u, out, t + 1, bonds)
        r[0], r[1] = t + 1, out

    together, alone = [start(20), start(30)], [start(20), start(30)]
    eng = Engine(m, backend=backend)
    for _ in range(10):
        for r in together:
            advance(eng, r)
    for r in alone:
        own = Engine(m, backend=backend)
        for _ in range(10):
            advance(own, r)
    for (t, u, bonds), (t1, u1, bonds1) in zip(together, alone):
        assert t == t1 and np.array_equal(u, u1)
        assert np.array_equal(bonds.broken, bonds1.broken) and np.array_equal(bonds.break_step, bonds1.break_step)
        assert np.array_equal(bonds.broken, full.broken_at(t))
    assert together[0][2].broken.sum() < together[1][2].broken.sum()  # the two broken sets differ


def test_a_run_continued_from_its_state_keeps_the_steps_its_bonds_broke_at():
    m, full = _fracture_run("scipy")
    first = run(m, steps=30, every=10, progress=False)
    assert first.state.broken.any() and np.array_equal(first.state.break_step, first.break_step)
    rest = run(m, steps=30, every=10, state=first.state, progress=False)
    assert np.allclose(rest.positions[-1], full.positions[-1], atol=1e-12, rtol=0)
    assert np.array_equal(rest.break_step, full.break_step)
    assert (first.break_step >= 0).sum() < (rest.break_step >= 0).sum()


def test_the_fused_kernels_refuse_bonds_broken_on_one_side():
    pytest.importorskip("numba")
    from pbd_vs_fem.pbd import Bonds, Engine

    m = build_model(tensile(Lattice("square"), fracture=Fracture(1.5)))
    eng = Engine(m, backend="numba")
    assert eng.kernel is not None
    bonds = Bonds.of(m)
    bonds.broken[0] = True  # its reverse intact
    u = np.zeros((2, m.n_sites))
    with pytest.raises(ValueError, match="reverse pairs"):
        eng.advance(u, np.empty_like(u), 1, bonds)
