"""The kernels' runs (rows whose neighbours sit at the same index offsets,
a lattice column's, stepped without the neighbour list) against the scipy
step, their plain twin: on the lattices whose columns make runs of period
1 (square, hexagonal) and 2 (honeycomb), with leaders inside the runs, a
collapsed neighbourhood, bonds breaking inside the runs step after step,
runs longer than the fracture kernel's chunks with bonds broken before and
breaking now, on the lattice and on jittered reference positions. One step
or a trajectory of each backend, compared to 1e-12, the same bonds broken
at the same steps. How the kernels cut the rows into runs is theirs; what
they must give is the step."""

import dataclasses

import numpy as np
import pytest

pytest.importorskip("numba", reason="numba is not installed (the [fast] extra)")

from pbd_vs_fem.case import Fracture, LeaderRegion, Lattice, Rule
from pbd_vs_fem.geometry import Box
from pbd_vs_fem.pbd import Bonds, Engine, State, build_model, run

from pbd_helpers import tensile

TOL = 1e-12
KINDS = ["square", "hexagonal", "honeycomb"]


def _step_both(m, u, t=1, broken=None, disp=None):
    """One step into `t` from displacements `u` (2, N) on the numba and the
    scipy backend: ((out, broken, newly) numba, (...) scipy); the numba
    engine took a compiled step."""
    res = []
    for backend in ("numba", "scipy"):
        e = Engine(m, broken, backend=backend)
        if backend == "numba":
            assert e.kernel is not None
        out = np.full_like(u, np.nan)
        bonds = Bonds.of(m, None if broken is None else State(t - 1, m.reference, broken))
        newly = e.advance(u.copy(), out, t, bonds, disp=disp)
        res.append((out, bonds.broken.copy(), newly))
    return res


def _assert_same_step(res):
    (o1, b1, n1), (o2, b2, n2) = res
    assert np.isfinite(o1).all()
    assert np.abs(o1 - o2).max() <= TOL
    assert np.array_equal(b1, b2) and n1 == n2


def _banded(kind, rule, **kw):
    """A 26 x 22 body pulled on the right, with a band of leaders across its
    middle (leaders inside every column's run)."""
    c = tensile(Lattice(kind), w=26.0, h=22.0, rule=rule, **kw)
    band = LeaderRegion("band", Box(ymin=10.2, ymax=11.4))
    return dataclasses.replace(c, leaders=(*c.leaders, band))


@pytest.mark.parametrize("kind", KINDS)
def test_run_rows_step_as_scipy(kind):
    """Random displacements, leaders inside the runs: the distance-weighted
    step, anchored and literal, is scipy's; the leaders hold their values."""
    for rule in (Rule("distance_weighted"), Rule("distance_weighted", anchored=False)):
        m = build_model(_banded(kind, rule))
        u = np.random.default_rng(7).normal(scale=0.2, size=(2, m.n_sites))
        disp = np.array([[0.0, 0.0], [0.7, 0.1], [0.2, -0.3]])
        res = _step_both(m, u, 3, disp=disp)
        _assert_same_step(res)
        lead = m.leaders_at(3)
        band = np.flatnonzero(lead & (m.leader_region[: m.n_body] == 2))
        assert len(band) > 10
        assert np.array_equal(res[0][0][:, band], np.repeat(disp[2][:, None], len(band), axis=1))


def test_distance_rows_with_a_collapsed_neighbourhood_vote_uniformly_as_scipy():
    """Where every neighbour of a follower sits on it (zero weights), the
    step votes uniformly, as the scipy path does."""
    m = build_model(tensile(w=26.0, h=22.0, rule=Rule("distance_weighted")))
    nbh = m.neighbours
    j = int(np.argmin(np.abs(m.reference[: m.n_body] - [13.0, 11.0]).sum(axis=1)))
    u = np.random.default_rng(1).normal(scale=0.05, size=(2, m.n_sites))
    ks = nbh.indices[nbh.indptr[j]:nbh.indptr[j + 1]]
    # x_k = x_j for every neighbour k of j, exactly (integer reference positions)
    u[:, j] = 0.0
    u[:, ks] = (m.reference[j] - m.reference[ks]).T
    res = _step_both(m, u, 1, disp=np.zeros((2, 2)))
    _assert_same_step(res)
    assert np.allclose(res[0][0][:, j], u[:, ks].mean(axis=1), rtol=0, atol=1e-15)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("rule", [Rule("barycentre"), Rule("distance_weighted"), Rule("poisson", K=0.3)],
                         ids=["barycentre", "distance_weighted", "poisson"])
def test_fracture_inside_runs_breaks_the_same_bonds_at_the_same_steps(kind, rule):
    """A body pulled until bonds break in the middle of its columns (inside
    runs): the same bonds break at the same steps on both backends, the
    trajectories agree to 1e-12 at every step."""
    case = tensile(Lattice(kind), w=26.0, h=22.0, v=(0.6, 0.0), ramp=14, steps=14, rule=rule, fracture=Fracture(1.03))
    m = build_model(case)
    a = run(m, steps=14, every=1, backend="numba", progress=False)
    b = run(m, steps=14, every=1, backend="scipy", progress=False)
    assert np.abs(a.positions - b.positions).max() <= TOL
    assert np.array_equal(a.broken, b.broken) and np.array_equal(a.break_step, b.break_step)
    nbh = m.neighbours
    # bonds broke inside the columns (the runs: a column's rows away from its ends), not all of them
    y0 = m.reference[:, 1]
    inner = (np.minimum(y0[nbh.rows], y0[nbh.indices]) > 3.0) & (np.maximum(y0[nbh.rows], y0[nbh.indices]) < 19.0)
    assert (a.state.broken & inner).any()
    assert 0 < a.state.broken.sum() < 0.5 * nbh.nnz


def _tall(kind, rule, jitter=0.0):
    """A narrow tall body (its columns, the runs, longer than the fracture
    kernel's chunks of rows), the reference positions moved by up to
    `jitter` (the lattice's bond vectors then no longer repeat; kept
    read-only, as a built model's)."""
    m = build_model(tensile(Lattice(kind), w=12.0, h=700.0, rule=rule, fracture=Fracture(1.6)))
    if jitter:
        r = m.reference + np.random.default_rng(3).uniform(-jitter, jitter, m.reference.shape)
        r.setflags(write=False)
        m = dataclasses.replace(m, reference=r, neighbours=dataclasses.replace(m.neighbours, reference=r))
    return m


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("rule", [Rule("barycentre"), Rule("poisson", K=0.3), Rule("distance_weighted")],
                         ids=["barycentre", "poisson", "distance_weighted"])
def test_long_runs_with_broken_and_breaking_bonds_step_as_scipy(kind, rule):
    """Long runs with a few bonds broken beforehand and a few breaking now
    (random displacements past the threshold), on the lattice and on
    jittered reference positions; then the body stretched to the threshold
    along a bond (about half the bonds along it break): the step and the
    bonds it breaks are scipy's."""
    for jitter in (0.0, 0.02):
        m = _tall(kind, rule, jitter)
        nbh = m.neighbours
        rng = np.random.default_rng(11)
        broken = np.zeros(nbh.nnz, bool)
        pre = rng.choice(np.flatnonzero(nbh.partner >= 0), 6, replace=False)
        broken[pre] = True
        broken[nbh.partner[pre]] = True
        u = np.zeros((2, m.n_sites))
        far = rng.choice(m.n_body, 8, replace=False)
        u[:, far] = rng.normal(scale=0.9, size=(2, 8))
        u += rng.normal(scale=0.01, size=u.shape)
        res = _step_both(m, u, 1, broken=broken, disp=np.zeros((2, 2)))
        _assert_same_step(res)
        assert res[0][2] > 0
        e = nbh.vector[0] / np.hypot(*nbh.vector[0])
        v = 0.6 * np.outer(e, m.reference @ e) + rng.normal(scale=1e-3, size=u.shape)
        res = _step_both(m, v, 2, broken=broken, disp=np.zeros((2, 2)))
        _assert_same_step(res)
        assert res[0][2] > 0.05 * m.n_body
