"""The thumbnails of the reproduction matrix: each run at the paper's
figure steps, sites coloured by kind."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...figures import headless, save_whole, thumbnail_dpi
from ...pbd.plots import COLOURS


def thumbnail(run, path: Path) -> Path:
    """A small PNG of `run` (a reproduction `Run`) at the paper's figure steps."""
    plt = headless().pyplot
    steps = [s for s in run.case.saved_steps if s in run.positions] or [run.last]
    ref = np.asarray(run.model.reference)
    aspect = np.ptp(ref[:, 0]) / max(np.ptp(ref[:, 1]), 1e-12)
    wide = aspect > 3
    n = len(steps)
    fig, axes = plt.subplots(n if wide else 1, 1 if wide else n,
                             figsize=(2.6, 0.45 * n) if wide else (0.9 * n, 0.95), squeeze=False)
    kind = np.asarray(run.model.kind)
    for ax, s in zip(axes.ravel(), steps):
        x = run.positions[s]
        for k, colour in COLOURS.items():
            sel = kind == k
            ax.scatter(x[sel, 0], x[sel, 1], s=0.15 if wide else 0.4, c=colour, linewidths=0)
        ax.set_aspect("equal")
        ax.set_axis_off()
        ax.set_title(str(s), fontsize=5, pad=1)
    fig.subplots_adjust(0.01, 0.01, 0.99, 0.9, 0.05, 0.25)
    return save_whole(fig, path, dpi=thumbnail_dpi(fig))
