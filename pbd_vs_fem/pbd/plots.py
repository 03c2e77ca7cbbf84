"""Figures like the paper's: configurations with a pseudo-energy contour,
and time series of tracked sites."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .engine import Trajectory
from .model import FOLLOWER, FRAME, LEADER, PBDModel

#: The paper's colours: leaders red, followers blue, frame yellow.
COLOURS = {LEADER: "red", FOLLOWER: "blue", FRAME: "gold"}


def _save(fig, path: Path) -> Path:
    from .output import _atomic_via

    _atomic_via(path, lambda tmp: fig.savefig(tmp, dpi=110, format=path.suffix[1:]))
    return path


def configuration_axes(ax, model: PBDModel, positions: np.ndarray, field: np.ndarray, label: str, norm=None):
    """Draw one configuration on `ax`: the field contoured over the body
    (triangles stretched past twice the longest bond left out, so cracks
    stay open), then the sites coloured by category."""
    import matplotlib.tri as mtri

    nb = model.n_body
    xb = positions[:nb]
    cs = None
    if nb >= 3:
        try:
            tri = mtri.Triangulation(xb[:, 0], xb[:, 1])
            p = xb[tri.triangles]
            edges = np.stack([p[:, 0] - p[:, 1], p[:, 1] - p[:, 2], p[:, 2] - p[:, 0]], axis=1)
            longest = np.hypot(edges[..., 0], edges[..., 1]).max(axis=1)
            bond = float(model.neighbours.length[model.neighbours.shell == 1].max())
            tri.set_mask(longest > 2.0 * bond)
            cs = ax.tricontourf(tri, field[:nb], levels=12, cmap="viridis", norm=norm, alpha=0.8)
        except (ValueError, RuntimeError):
            cs = None  # degenerate (collinear) bodies have no triangulation
    size = max(1.0, min(12.0, 4000.0 / max(model.n_sites, 1)))
    for k, colour in COLOURS.items():
        sel = model.kind == k
        ax.scatter(positions[sel, 0], positions[sel, 1], s=size, c=colour, linewidths=0)
    ax.set_aspect("equal")
    ax.set_title(label, fontsize=9)
    return cs


def configuration_figure(model: PBDModel, traj: Trajectory, steps, field_name: str):
    """One panel per requested step present in `traj`, with `field_name`
    ('pe1' or 'pe2') as contour."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    have = {int(t): i for i, t in enumerate(traj.steps)}
    steps = [t for t in steps if t in have] or [int(traj.steps[-1])]
    n = len(steps)
    ncol = min(n, 3)
    nrow = (n + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.5 * ncol, 3.6 * nrow), squeeze=False)
    values = getattr(traj, field_name)
    for ax, t in zip(axes.ravel(), steps):
        i = have[t]
        cs = configuration_axes(ax, model, traj.positions[i], values[i], f"step {t}, {field_name.upper()}")
        if cs is not None:
            fig.colorbar(cs, ax=ax, shrink=0.8)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.suptitle(f"{model.case.name}: leaders red, followers blue, frame yellow", fontsize=10)
    fig.tight_layout()
    return fig


def tracked_figure(model: PBDModel, traj: Trajectory):
    """x(t) or y(t) of the case's tracked sites: y for the Poisson rule
    (lateral contraction, as the paper plots it), x otherwise."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    comp = 1 if model.case.rule.name == "poisson" else 0
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for tr, idx in zip(model.case.tracked, model.tracked_indices):
        ax.plot(traj.steps, traj.positions[:, idx, comp], label=f"{tr.label} (j = {model.site_number(int(idx))})")
    ax.set_xlabel("step")
    ax.set_ylabel("xy"[comp])
    ax.legend(fontsize=8)
    ax.set_title(f"{model.case.name}: {'xy'[comp]}(t) of tracked sites", fontsize=10)
    fig.tight_layout()
    return fig, "xy"[comp]


def write_figures(model: PBDModel, traj: Trajectory, out_dir) -> list[Path]:
    """Write `configuration.png` (the case's figure steps) and, if the case
    tracks sites, `tracked_x.png` or `tracked_y.png`."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    files = []
    case = model.case
    fig = configuration_figure(model, traj, case.saved_steps, case.figure_field)
    files.append(_save(fig, out_dir / "configuration.png"))
    plt.close(fig)
    if case.tracked:
        fig, comp = tracked_figure(model, traj)
        files.append(_save(fig, out_dir / f"tracked_{comp}.png"))
        plt.close(fig)
    return files
