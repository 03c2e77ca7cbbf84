"""The thumbnails' layout: panels that do not overlap, each step's sites
fitted into its own cell at equal aspect."""

import numpy as np
import pytest

from pbd_vs_fem.comparisons.outputs.reproduction_figures import FRAME_BOX, fit_to_cell, panel_cells


@pytest.mark.parametrize("stacked", [False, True])
def test_panel_cells_tile_the_frame_without_overlap(stacked):
    size = (2.6, 1.8) if stacked else (3.6, 0.95)
    cells = panel_cells(4, stacked, size)
    l, b, r, t = FRAME_BOX
    for (x0, y0, w, h), nxt in zip(cells, cells[1:] + [None]):
        assert l * size[0] - 1e-12 <= x0 and x0 + w <= r * size[0] + 1e-12
        assert b * size[1] - 1e-12 <= y0 and y0 + h <= t * size[1] + 1e-12
        if nxt is not None:  # the next panel lies to the right, or below
            assert (nxt[0] >= x0 + w) if not stacked else (nxt[1] + nxt[3] <= y0)


def test_sites_fill_their_cell_at_equal_aspect_and_centred():
    rng = np.random.default_rng(0)
    x = rng.uniform((10.0, -2.0), (40.0, 3.0), (200, 2))  # 30 wide, 5 high
    x[7] = np.nan  # a site that went non-finite is left out of the fit
    cell = (1.0, 0.5, 0.8, 0.6)
    fitted, (tx, ty) = fit_to_cell(x, cell)
    ok = np.isfinite(fitted).all(axis=1)
    assert ok.sum() == 199
    lo, hi = fitted[ok].min(axis=0), fitted[ok].max(axis=0)
    assert lo[0] >= 1.0 and hi[0] <= 1.8 and lo[1] >= 0.5 and hi[1] <= 1.1
    span, span0 = hi - lo, np.ptp(x[ok], axis=0)
    assert span[0] / span[1] == pytest.approx(span0[0] / span0[1])  # equal aspect
    assert span[0] == pytest.approx(0.8 / 1.1)  # the width fills the cell, less the margins
    assert tx == pytest.approx(1.4) and ty == pytest.approx(0.8 + 0.5 * span[1] * 1.1)
