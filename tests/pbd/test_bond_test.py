"""The fracture test of a run (`BondTest`), which measures only the bonds
near their threshold while the sites move little: the same bonds break at
the same steps as `newly_broken` measuring every bond."""

import numpy as np
import pytest

from pbd_vs_fem.case import Fracture
from pbd_vs_fem.pbd import Bonds, build_model
from pbd_vs_fem.pbd.engine import Engine
from pbd_vs_fem.pbd.fracture import BondTest, newly_broken

from pbd_helpers import tensile

THRESHOLD = {"euclidean": 1.5, "squared": 2.25, "manhattan": 1.5}


@pytest.mark.parametrize("distance", ["euclidean", "squared", "manhattan"])
def test_the_same_bonds_break_at_the_same_steps_as_when_every_bond_is_measured(distance):
    m = build_model(tensile(w=10.0, h=6.0))
    nbh = m.neighbours
    thr = np.full(nbh.nnz, THRESHOLD[distance])
    thr[nbh.rows == 0] = np.inf  # a bond that never breaks (an unbreakable leader bond)
    test = BondTest(nbh, thr, distance)
    rng = np.random.default_rng(3)
    u = np.zeros((m.n_sites, 2))
    broken = np.zeros(nbh.nnz, bool)
    drift = 30  # a site that drifts 0.06 a step: its bonds reach the threshold slowly, between full measures
    breaks = []
    for t in range(1, 121):
        u += 1e-3 * rng.standard_normal(u.shape)
        u[drift, 0] += 0.06
        if t in (35, 80):  # a jump: bonds far from their threshold break at once
            u[rng.integers(m.n_sites), 1] += 2.0
        expect = newly_broken(nbh, u, broken, thr, distance)
        got = test(np.ascontiguousarray(u.T).T, broken)
        assert np.array_equal(got, expect), t
        if got.any():
            breaks.append(t)
        broken |= got
    assert breaks and {35, 80} <= set(breaks) and set(breaks) - {35, 80}  # the drifting bond broke on its own
    # most steps measured the noted bonds only
    assert test.measured_all < 60


def test_a_fracture_run_is_the_same_as_with_every_bond_measured_each_step(monkeypatch):
    c = tensile(w=12.0, h=6.0, v=(0.2, 0.0), ramp=12, steps=80, fracture=Fracture(1.3))
    m = build_model(c)

    def advance(eng):
        u, out = np.zeros((2, m.n_sites)), np.zeros((2, m.n_sites))
        bonds, seen = Bonds.of(m), []
        for t in range(1, c.steps + 1):
            eng.advance(u, out, t, bonds)
            seen.append(out.copy())
            u, out = out, u
        return np.array(seen), bonds.steps()

    fast = Engine(m, backend="scipy")
    plain = Engine(m, backend="scipy")
    plain.bond_test = lambda u, broken: newly_broken(m.neighbours, u, broken, plain.threshold, plain.distance)
    (xa, ba), (xb, bb) = advance(fast), advance(plain)
    assert (ba >= 0).any() and np.array_equal(ba, bb)
    assert np.array_equal(xa, xb)
    assert fast.bond_test.measured_all < c.steps
