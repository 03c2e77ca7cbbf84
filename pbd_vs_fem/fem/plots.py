"""Figures of FEM solutions."""

from __future__ import annotations

import numpy as np

from ..figures import colorbar, coordinate_labels, figure, headless


def plot_deformed(solution):
    """Draw the deformed mesh coloured by |u| (P1 shading on the vertices)
    on a new figure; returns the matplotlib Axes."""
    _, ax = figure(figsize=(8, 4))
    m = solution.mesh
    uv = solution.vertex_displacement()
    x = m.p + uv.T
    tri = headless().tri.Triangulation(x[0], x[1], m.t.T)
    mag = np.linalg.norm(uv, axis=1)
    pc = ax.tripcolor(tri, mag, shading="gouraud", cmap="viridis")
    ax.triplot(tri, color="k", lw=0.15, alpha=0.5)
    ax.set_aspect("equal")
    coordinate_labels(ax, "deformed")
    colorbar(ax.figure, pc, ax, "|u| (lattice units)")
    ax.set_title(f"{solution.model}, P{solution.order}, ν = {solution.nu:g}, plane {solution.plane}")
    return ax
