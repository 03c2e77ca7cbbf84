"""Figures like the paper's: configurations with a pseudo-energy contour,
and time series of tracked sites."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..figures import RC, UNIT, colorbar, coordinate_labels, figure, is_wide, legend_outside, save, saved_files
from .engine import Trajectory
from .model import FOLLOWER, FRAME, LEADER, PBDModel
from .rules import lookup

#: The paper's colours: leaders red, followers blue, frame yellow.
COLOURS = {LEADER: "red", FOLLOWER: "blue", FRAME: "gold"}


#: Colour-bar labels of the pseudo-energies (lengths in lattice units).
FIELD_LABELS = {"pe1": "PE1 (lattice units²)", "pe2": "PE2 (lattice units)"}


def _save(fig, path: Path) -> list[Path]:
    return saved_files(save(fig, path))


def _pyplot():
    """matplotlib.pyplot, drawing off screen unless a backend was chosen."""
    import matplotlib  # lazy: matplotlib's start-up (~0.3 s), paid only by a command that draws

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt  # lazy: as above

    return plt


def _tri():
    import matplotlib.tri as mtri  # lazy: matplotlib's start-up (~0.3 s), paid only by a command that draws

    return mtri


def _triangulation(model: PBDModel):
    """Delaunay triangles of the body in the reference configuration (the
    lattice's own triangles), without those spanning a concave notch."""
    mtri = _tri()
    xb = model.reference[: model.n_body]
    tri = mtri.Triangulation(xb[:, 0], xb[:, 1])
    longest = _longest_edge(xb[tri.triangles])
    # The lattice's own triangles are the vast majority; the few longer ones
    # bridge notches of the shape (fillets, concave polygons).
    return tri.triangles[longest <= 1.01 * np.quantile(longest, 0.9)]


def _longest_edge(p: np.ndarray) -> np.ndarray:
    e = np.stack([p[:, 0] - p[:, 1], p[:, 1] - p[:, 2], p[:, 2] - p[:, 0]], axis=1)
    return np.hypot(e[..., 0], e[..., 1]).max(axis=1)


def crack_mask(model: PBDModel, triangles: np.ndarray, broken) -> np.ndarray:
    """Triangles (M,) that a crack opens: those with an edge that is a
    broken bond (of either shell), from the broken-bond state `broken`
    (nnz,) -- not from edge lengths, so a stretched lattice diagonal that
    is no bond never draws a crack."""
    triangles = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if broken is None or not np.any(broken) or not len(triangles):
        return np.zeros(len(triangles), bool)
    nbh = model.neighbours
    N = model.n_sites
    b = np.flatnonzero(broken)
    r, i = np.asarray(nbh.rows, np.int64)[b], np.asarray(nbh.indices, np.int64)[b]
    kb = np.unique(np.minimum(r, i) * N + np.maximum(r, i))
    out = np.zeros(len(triangles), bool)
    for p, q in ((0, 1), (1, 2), (2, 0)):
        a, c = triangles[:, p], triangles[:, q]
        out |= np.isin(np.minimum(a, c) * N + np.maximum(a, c), kb)
    return out


def configuration_axes(ax, model: PBDModel, positions: np.ndarray, field: np.ndarray, label: str, triangles=None,
                       broken=None):
    """Draw one configuration on `ax`: the field contoured over the body's
    reference triangles carried to the current positions (triangles with a
    broken bond, `broken` (nnz,), left out, so cracks stay open), then the
    sites coloured by category."""
    mtri = _tri()
    nb = model.n_body
    xb = positions[:nb]
    cs = None
    if triangles is None:
        try:
            triangles = _triangulation(model)
        except (ValueError, RuntimeError):
            triangles = np.zeros((0, 3), dtype=int)  # collinear bodies have no triangles
    if len(triangles):
        tri = mtri.Triangulation(xb[:, 0], xb[:, 1], triangles)
        mask = crack_mask(model, triangles, broken)
        if mask.any():
            tri.set_mask(mask)
        if np.ptp(field[:nb]) > 0:
            try:
                cs = ax.tricontourf(tri, field[:nb], levels=12, cmap="viridis", alpha=0.8)
            except (ValueError, RuntimeError):
                cs = None
    size = max(1.0, min(12.0, 4000.0 / max(model.n_sites, 1)))
    for k, colour in COLOURS.items():
        sel = model.kind == k
        ax.scatter(positions[sel, 0], positions[sel, 1], s=size, c=colour, linewidths=0)
    ax.set_aspect("equal")
    ax.set_title(label, fontsize=9)
    coordinate_labels(ax, "deformed", compact=is_wide(model.reference[:nb]))
    return cs


def configuration_figure(model: PBDModel, traj: Trajectory, steps, field_name: str):
    """One panel per requested step present in `traj`, with `field_name`
    ('pe1' or 'pe2') as contour."""
    plt = _pyplot()
    have = {int(t): i for i, t in enumerate(traj.steps)}
    steps = [t for t in steps if t in have] or [int(traj.steps[-1])]
    n = len(steps)
    # wide specimens (ASTM bars) stack one panel per row; decided on the
    # specimen's own shape, not on how far fractured pieces drift apart
    body = model.reference[: model.n_body]
    aspect = np.ptp(body[:, 0]) / max(np.ptp(body[:, 1]), 1e-12)
    ncol = 1 if aspect > 3 else min(n, 3)
    nrow = (n + ncol - 1) // ncol
    w = 12.0 if ncol == 1 else 4.5 * ncol
    # every panel on one scale (the deformation reads across them), sized
    # from the union of the drawn configurations; the compressed layout
    # closes the gaps between the equal-aspect panels and under the title
    drawn = [traj.positions[have[t]] for t in steps]
    lo = np.min([p.min(axis=0) for p in drawn], axis=0)
    hi = np.max([p.max(axis=0) for p in drawn], axis=0)
    span = np.maximum(hi - lo, 1e-12)
    if ncol == 1:
        # flat panels: a stretched bar is longer, not thinner; at least tall enough for a labelled colour bar: the y range
        # then widens about the body (equal aspect kept)
        panel = max((w - 1.6) * span[1] / span[0], 1.3)
        h = nrow * (panel + 0.55) + 0.8
        with plt.rc_context(RC):
            fig, axes = plt.subplots(nrow, ncol, figsize=(w, h), squeeze=False, sharex=True, layout="compressed")
    else:
        panel = float(np.clip((w / ncol - 1.5) * span[1] / span[0], 1.5, 4.5))
        h = nrow * (panel + 0.75) + 0.5
        with plt.rc_context(RC):
            fig, axes = plt.subplots(nrow, ncol, figsize=(w, h), squeeze=False, sharex=True, sharey=True,
                                     layout="compressed")
    values = getattr(traj, field_name)
    try:
        triangles = _triangulation(model)
    except (ValueError, RuntimeError):
        triangles = np.zeros((0, 3), dtype=int)
    for ax, t in zip(axes.ravel(), steps):
        i = have[t]
        broken = traj.broken_at(t) if getattr(traj, "break_step", None) is not None else None
        cs = configuration_axes(ax, model, traj.positions[i], values[i], f"step {t}, {field_name.upper()}", triangles,
                                broken)
        if cs is not None:
            cb = colorbar(fig, cs, ax, FIELD_LABELS.get(field_name, field_name.upper()),
                          shrink=1.0 if ncol == 1 else 0.8)
            if ncol == 1:
                cb.ax.locator_params(nbins=3)
    if ncol == 1:
        for ax in axes.ravel():
            ax.set_aspect("equal", adjustable="datalim")
        for ax in axes.ravel()[:-1]:
            ax.set_xlabel("")
    else:
        for i, ax in enumerate(axes.ravel()[:n]):
            if i + ncol < n:  # a drawn panel below carries the x label
                ax.set_xlabel("")
            else:  # the lowest panel of its column: its x ticks labelled
                ax.xaxis.set_tick_params(labelbottom=True)
            if i % ncol:
                ax.set_ylabel("")
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.suptitle(f"{model.case.name}: leaders red, followers blue, frame yellow", fontsize=10)
    return fig


def tracked_figure(model: PBDModel, traj: Trajectory):
    """x(t) or y(t) of the case's tracked sites: y for the Poisson rule
    (lateral contraction, as the paper plots it), x otherwise."""
    comp = 1 if lookup(model.case.rule).lateral else 0
    fig, ax = figure(figsize=(6.5, 3.4))
    for tr, idx in zip(model.case.tracked, model.tracked_indices):
        ax.plot(traj.steps, traj.positions[:, idx, comp], label=f"{tr.label} (site {model.site_number(int(idx))} here)")
    ax.set_xlabel("step")
    ax.set_ylabel(f"deformed {'xy'[comp]} ({UNIT})")
    legend_outside(ax)
    ax.set_title(f"{model.case.name}: {'xy'[comp]}(t) of tracked sites", fontsize=10)
    return fig, "xy"[comp]


def write_figures(model: PBDModel, traj: Trajectory, out_dir) -> list[Path]:
    """Write `configuration.png` (the case's figure steps) and, if the case
    tracks sites, `tracked_x.png` or `tracked_y.png`; each with a PDF beside it."""
    plt = _pyplot()
    out_dir = Path(out_dir)
    files = []
    case = model.case
    fig = configuration_figure(model, traj, case.saved_steps, case.figure_field)
    files += _save(fig, out_dir / "configuration.png")
    plt.close(fig)
    if case.tracked:
        fig, comp = tracked_figure(model, traj)
        files += _save(fig, out_dir / f"tracked_{comp}.png")
        plt.close(fig)
    return files
