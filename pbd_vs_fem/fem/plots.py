"""Figures of FEM solutions."""

from __future__ import annotations

import numpy as np

from ..figures import colorbar, coordinate_labels, figure, headless


def plot_deformed(solution, ax=None, scale: float = 1.0, cmap: str = "viridis"):
    """Draw the deformed mesh coloured by |u| (P1 shading on the vertices).

    Returns the matplotlib Axes. `scale` magnifies the displacement.
    """
    if ax is None:
        _, ax = figure(figsize=(8, 4))
    m = solution.mesh
    uv = solution.vertex_displacement()
    x = m.p + scale * uv.T
    tri = headless().tri.Triangulation(x[0], x[1], m.t.T)
    mag = np.linalg.norm(uv, axis=1)
    pc = ax.tripcolor(tri, mag, shading="gouraud", cmap=cmap)
    ax.triplot(tri, color="k", lw=0.15, alpha=0.5)
    ax.set_aspect("equal")
    coordinate_labels(ax, "deformed")
    colorbar(ax.figure, pc, ax, "|u| (lattice units)")
    ax.set_title(f"{solution.model}, P{solution.order}, ν = {solution.nu:g}, plane {solution.plane}"
                 + (f", displacement x {scale:g}" if scale != 1 else ""))
    return ax
