"""The scipy step's product skips the rows of the sites leading in both
components (`Engine._follower_rows`): the step is the same, bit for bit,
as with the whole operator, for grips, roller grips, released grips and
the Poisson rule's lateral term."""

import dataclasses

import numpy as np
import pytest

from pbd_vs_fem.case import Rule
from pbd_vs_fem.catalogue import CASES
from pbd_vs_fem.pbd import Engine, build_model, run

from pbd_helpers import tensile


def _roller():
    c = tensile(steps=40)
    return dataclasses.replace(c, leaders=(dataclasses.replace(c.leaders[0], constrain="x"), c.leaders[1]))


def _released():
    c = tensile(steps=40)
    return dataclasses.replace(c, leaders=(c.leaders[0], dataclasses.replace(c.leaders[1], release_step=15)))


CASES_HERE = {
    "astm_square": lambda: dataclasses.replace(CASES["astm_square"], steps=170, saved_steps=()),
    "astm_square_poisson": lambda: dataclasses.replace(CASES["astm_square_poisson"], steps=170, saved_steps=()),
    "roller": _roller,
    "released": _released,
    "poisson_roller": lambda: dataclasses.replace(_roller(), rule=Rule("poisson")),
}


@pytest.mark.parametrize("name", list(CASES_HERE))
def test_skipping_the_leaders_rows_changes_no_bit(name, monkeypatch):
    m = build_model(CASES_HERE[name]())
    fast = run(m, steps=m.case.steps, every=1, backend="scipy", progress=False)
    eng = Engine(m, backend="scipy")
    assert eng.kernel is None
    lidx, lreg, _ = eng.leaders(1)
    Wf = eng._follower_rows(lidx, lreg)
    both = eng.cmask[lreg].all(axis=1)
    rows = np.diff(Wf.indptr)
    assert (rows[lidx[both]] == 0).all() and both.any()
    assert np.array_equal(rows[np.setdiff1d(np.arange(m.n_body), lidx[both])],
                          np.diff(eng.W.indptr)[np.setdiff1d(np.arange(m.n_body), lidx[both])])
    monkeypatch.setattr(Engine, "_follower_rows", lambda self, lidx, lreg: self.W)
    whole = run(m, steps=m.case.steps, every=1, backend="scipy", progress=False)
    assert np.array_equal(fast.positions, whole.positions)
    assert np.array_equal(fast.pe2, whole.pe2)
