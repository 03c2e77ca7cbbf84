"""Cracks are drawn from the broken-bond state, not from edge lengths."""

import numpy as np

from pbd_vs_fem.catalogue import get_case
from pbd_vs_fem.pbd import build_model, run
from pbd_vs_fem.pbd.plots import _longest_edge, _triangulation, configuration_figure, crack_mask


def _masks(fig):
    return [t.mask for ax in fig.axes for c in ax.collections if (t := getattr(c, "_triangulation", None)) is not None]


def test_no_broken_bond_draws_no_crack():
    """shear_square_fracture at the paper's 2.5 breaks no bond; its stretched
    lattice diagonals (no bonds) used to be drawn as white crack stripes."""
    m = build_model(get_case("shear_square_fracture"))
    tr = run(m, every=None, save_steps=True, progress=False)
    assert tr.state.broken.sum() == 0
    tri = _triangulation(m)
    x = tr.positions[-1]
    assert (_longest_edge(x[: m.n_body][tri]) > 2.5).any()  # what the old drawing masked
    assert not crack_mask(m, tri, tr.broken_at(114)).any()
    import matplotlib.pyplot as plt

    fig = configuration_figure(m, tr, (114,), "pe1")
    assert all(mk is None or not np.any(mk) for mk in _masks(fig))
    plt.close(fig)


def test_the_crack_opens_exactly_the_triangles_with_a_broken_bond():
    m = build_model(get_case("tensile_square_fracture"))
    tr = run(m, steps=40, every=None, save_steps=(36, 38, 40), progress=False)
    tri = _triangulation(m)
    first = int(tr.break_step[tr.break_step >= 0].min())
    assert not crack_mask(m, tri, tr.broken_at(first - 1)).any()  # not broken yet
    broken = tr.broken_at(40)
    assert broken.any()
    mask = crack_mask(m, tri, broken)
    nbh = m.neighbours
    N = m.n_sites
    keys = {min(a, b) * N + max(a, b) for a, b in zip(nbh.rows[broken], nbh.indices[broken])}
    expect = [any(min(t[p], t[q]) * N + max(t[p], t[q]) in keys for p, q in ((0, 1), (1, 2), (2, 0))) for t in tri]
    assert np.array_equal(mask, expect) and mask.sum() > 0
