"""`fracture.frame_operator`: where bonds break, a frame site that follows
several body sites keeps following only those still together with its
anchor. Checked against the rule as the docstring states it, written out
site by site (an independent reference), on lattices whose frame sites
follow several body sites, with random cracks."""

import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components
import scipy.sparse as sp

from pbd_vs_fem.case import Lattice
from pbd_vs_fem.pbd import build_model
from pbd_vs_fem.pbd import fracture

from pbd_helpers import tensile


def _reference(model, broken):
    """The frame operator (dense) by the docstring's rule, row by row."""
    nb, nbh = model.n_body, model.neighbours
    F = model.frame_matrix.tocsr()
    rows = np.repeat(np.arange(nb), np.diff(nbh.indptr))
    idx = np.asarray(nbh.indices)
    body = (idx < nb) & ~broken
    G = sp.coo_matrix((np.ones(body.sum()), (rows[body], idx[body])), shape=(nb, nb))
    _, label = connected_components(G, directed=False)
    bonds = {(int(r), int(k)): bool(b) for r, k, b in zip(rows, idx, broken)}
    out = np.zeros(F.shape)
    for f in range(F.shape[0]):
        J = [int(j) for j in F.indices[F.indptr[f]:F.indptr[f + 1]]]
        if len(J) == 1:
            out[f, J[0]] = 1.0
            continue
        site = nb + f
        # intact bonds from each assigned site's piece to the frame site
        score = {j: sum(1 for (r, k), b in bonds.items() if k == site and not b and label[r] == label[j]) for j in J}
        a = min(J, key=lambda j: (-score[j], j))
        keep = [j for j in J if j == a or ((a, j) in bonds and not bonds[(a, j)])
                or ((a, j) not in bonds and label[j] == label[a])]
        for j in keep:
            out[f, j] = 1.0 / len(keep)
    return out


@pytest.mark.parametrize("kind", ["centred_rectangular", "hexagonal", "square"])
@pytest.mark.parametrize("share", [0.02, 0.15, 0.5])
def test_frame_operator_follows_the_rule_site_by_site(kind, share):
    m = build_model(tensile(Lattice(kind), w=14.0, h=9.0))
    nbh = m.neighbours
    rng = np.random.default_rng(int(share * 100) + len(kind))
    broken = np.zeros(nbh.nnz, bool)
    pairs = np.flatnonzero(nbh.partner >= 0)
    pick = rng.choice(pairs, int(share * len(pairs)), replace=False)
    broken[pick] = True
    broken[nbh.partner[pick]] = True
    # and a crack cutting the body in two: every bond crossing x = 7.3
    x = m.reference[:, 0]
    rows = np.repeat(np.arange(m.n_body), np.diff(nbh.indptr))
    across = (np.minimum(x[rows], x[nbh.indices]) < 7.3) & (np.maximum(x[rows], x[nbh.indices]) > 7.3)
    broken |= across
    got = fracture.frame_operator(m, broken)
    want = _reference(m, broken)
    assert np.array_equal(got.toarray(), want)
    assert np.allclose(got.sum(axis=1), 1.0)
    if kind != "square":
        assert fracture.has_shared_frame(m)
        # some frame site dropped one of its body sites
        assert (np.diff(got.indptr) < np.diff(m.frame_matrix.tocsr().indptr)).any()
    # no bond broken: the model's own frame operator
    assert np.array_equal(fracture.frame_operator(m, np.zeros(nbh.nnz, bool)).toarray(), m.frame_matrix.toarray())
