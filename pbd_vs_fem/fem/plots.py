"""Figures of FEM solutions."""

from __future__ import annotations

import numpy as np

from ..figures import colorbar, coordinate_labels, figure


def plot_deformed(solution):
    """Draw the deformed mesh coloured by |u| (P1 shading on the vertices)
    on a new figure; returns the matplotlib Axes."""
    import matplotlib  # lazy: matplotlib's start-up (about 0.3 s) only where a figure is drawn

    matplotlib.use("Agg", force=False)
    from matplotlib.tri import Triangulation  # lazy: as above

    _, ax = figure(figsize=(8, 4))
    m = solution.mesh
    uv = solution.vertex_displacement()
    x = m.p + uv.T
    tri = Triangulation(x[0], x[1], m.t.T)
    mag = np.linalg.norm(uv, axis=1)
    pc = ax.tripcolor(tri, mag, shading="gouraud", cmap="viridis")
    ax.triplot(tri, color="k", lw=0.15, alpha=0.5)
    ax.set_aspect("equal")
    coordinate_labels(ax, "deformed")
    colorbar(ax.figure, pc, ax, "|u| (lattice units)")
    ax.set_title(f"{solution.model}, P{solution.order}, ν = {solution.nu:g}, plane {solution.plane}")
    return ax
