"""The thumbnails of the reproduction matrix: each run at the paper's
figure steps, sites coloured by kind.

A thumbnail is one set of axes holding every step's panel, each panel its
sites fitted into its own cell (equal aspect, as a panel of its own would
autoscale) and drawn by one scatter a kind for all panels: a set of axes
per panel cost more than the sites drawn.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...figures import headless, save_whole, thumbnail_dpi
from ...pbd.plots import COLOURS

#: Figure layout as a share of its size (left, bottom, right, top) and the
#: gap between panels as a share of a cell.
FRAME_BOX = (0.01, 0.01, 0.99, 0.9)
GAP = {False: 0.05, True: 0.25}  # panels side by side, panels stacked (a title between)
#: matplotlib's autoscale margin on each side of the data, as a share of its span.
MARGIN = 0.05
TITLE_PAD = 1.0 / 72  # inches: a point


def panel_cells(n: int, stacked: bool, size) -> list[tuple[float, float, float, float]]:
    """(x0, y0, w, h) in inches of each of `n` panels of a figure of
    `size` (w, h) inches: side by side, or `stacked` from the top down."""
    W, H = size
    l, b, r, t = FRAME_BOX
    x0, y0, w, h = l * W, b * H, (r - l) * W, (t - b) * H
    if stacked:
        ch = h / (n + (n - 1) * GAP[True])
        return [(x0, y0 + h - ch - i * ch * (1 + GAP[True]), w, ch) for i in range(n)]
    cw = w / (n + (n - 1) * GAP[False])
    return [(x0 + i * cw * (1 + GAP[False]), y0, cw, h) for i in range(n)]


def fit_to_cell(x: np.ndarray, cell) -> tuple[np.ndarray, tuple[float, float]]:
    """Positions `x` (N, 2) scaled (equal aspect, `MARGIN` around) and
    centred into `cell` (x0, y0, w, h), and the top centre of the box they
    fill (where the panel's title goes)."""
    x0, y0, w, h = cell
    ok = np.isfinite(x).all(axis=1)
    lo, hi = (x[ok].min(axis=0), x[ok].max(axis=0)) if ok.any() else (np.zeros(2), np.ones(2))
    span = np.maximum(hi - lo, 1e-12) * (1 + 2 * MARGIN)
    scale = min(w / span[0], h / span[1])
    centre = 0.5 * (lo + hi)
    fitted = (x - centre) * scale + (x0 + 0.5 * w, y0 + 0.5 * h)
    return fitted, (x0 + 0.5 * w, y0 + 0.5 * h + 0.5 * span[1] * scale)


def thumbnail(run, path: Path) -> Path:
    """A small PNG of `run` (a reproduction `Run`) at the paper's figure steps."""
    plt = headless().pyplot
    steps = [s for s in run.case.saved_steps if s in run.positions] or [run.last]
    ref = np.asarray(run.model.reference)
    stacked = np.ptp(ref[:, 0]) / max(np.ptp(ref[:, 1]), 1e-12) > 3
    n = len(steps)
    size = (2.6, 0.45 * n) if stacked else (0.9 * n, 0.95)
    fig = plt.figure(figsize=size)
    ax = fig.add_axes((0, 0, 1, 1), xlim=(0, size[0]), ylim=(0, size[1]))  # data units: inches
    cells = panel_cells(n, stacked, size)
    fitted = [fit_to_cell(run.positions[s], cell) for s, cell in zip(steps, cells)]
    for s, (_, (tx, ty)) in zip(steps, fitted):
        ax.text(tx, ty + TITLE_PAD, str(s), fontsize=5, ha="center", va="bottom")
    # one scatter a kind, every panel's sites in it (one colour a collection: Agg stamps its marker, crisp)
    kind = np.asarray(run.model.kind)
    for k, colour in COLOURS.items():
        xy = np.concatenate([x[kind == k] for x, _ in fitted])
        ax.scatter(xy[:, 0], xy[:, 1], s=0.15 if stacked else 0.4, c=colour, linewidths=0)
    ax.set_axis_off()
    return save_whole(fig, path, dpi=thumbnail_dpi(fig))
