"""Figures of FEM solutions."""

from __future__ import annotations

import numpy as np


def plot_deformed(solution, ax=None, scale: float = 1.0, cmap: str = "viridis"):
    """Draw the deformed mesh coloured by |u| (P1 shading on the vertices).

    Returns the matplotlib Axes. `scale` magnifies the displacement.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.tri import Triangulation

    if ax is None:
        _, ax = plt.subplots(figsize=(8, 4), layout="constrained")
    m = solution.mesh
    uv = solution.vertex_displacement()
    x = m.p + scale * uv.T
    tri = Triangulation(x[0], x[1], m.t.T)
    mag = np.linalg.norm(uv, axis=1)
    pc = ax.tripcolor(tri, mag, shading="gouraud", cmap=cmap)
    ax.triplot(tri, color="k", lw=0.15, alpha=0.5)
    ax.set_aspect("equal")
    ax.figure.colorbar(pc, ax=ax, label="|u|", shrink=0.8)
    ax.set_title(f"{solution.model}, P{solution.order}, nu = {solution.nu:g}, plane {solution.plane}")
    return ax
