"""Figures like the paper's: configurations with a pseudo-energy contour,
and time series of tracked sites."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..figures import (UNIT, colorbar, coordinate_labels, figure, fit_panels, headless, is_wide, legend_outside,
                       panel_grid, panel_labels_outer, save, saved_files, style)
from .engine import Trajectory
from .model import FOLLOWER, FRAME, LEADER, PBDModel
from .rules import lookup

#: The paper's colours: leaders red, followers blue, frame yellow.
COLOURS = {LEADER: "red", FOLLOWER: "blue", FRAME: "gold"}


#: Colour-bar labels of the pseudo-energies (lengths in lattice units).
FIELD_LABELS = {"pe1": "PE1 (lattice units²)", "pe2": "PE2 (lattice units)"}


def _save(fig, path: Path) -> list[Path]:
    return saved_files(save(fig, path))


def _triangulation(model: PBDModel):
    """Delaunay triangles of the body in the reference configuration (the
    lattice's own triangles), without those spanning a concave notch."""
    xb = model.reference[: model.n_body]
    tri = headless().tri.Triangulation(xb[:, 0], xb[:, 1])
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


#: The power of length each field is measured in (PE1: a sum of squared
#: length changes; PE2: a distance), so that its round-off is judged
#: against the pull raised to the same power.
FIELD_LENGTH_POWER = {"pe1": 2, "pe2": 1}

#: The id of the sites' markers among a panel's artists.
SITES = "sites"

#: The colour of a body whose field is uniform up to round-off.
NEUTRAL = "0.85"

#: What a panel's title adds where its field is uniform up to round-off.
ROUNDOFF_NOTE = ": uniform (round-off)"

#: How many colour bands a field is contoured in (at most; the levels are
#: rounded to readable values).
BANDS = 12


def roundoff_bound(values: np.ndarray, pull: float, power: int = 2) -> float:
    """The largest range of `values` that is round-off of a zero field.

    A pseudo-energy is computed from coordinates known to a relative
    precision eps (float64), so a field that is zero in exact arithmetic
    comes out as noise of order eps times its own scale; the scale is the
    field's largest magnitude or, for a field that is zero throughout, the
    pull (the largest leader displacement, to the field's power of length:
    pull² for PE1, pull for PE2). The factor 1e3 allows for the sum over a
    site's neighbours and the error a run accumulates over its steps; a
    field varying by less than this carries no pattern a colour could show.
    """
    v = np.asarray(values, dtype=float)
    big = float(np.max(np.abs(v))) if v.size else 0.0
    return 1e3 * np.finfo(float).eps * max(big, float(pull) ** power)


def colour_levels(values: np.ndarray, pull: float, power: int = 2):
    """The contour levels (one colour scale) of the field `values` (any
    shape), or None where its range is round-off (`roundoff_bound`)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size or np.ptp(v) <= roundoff_bound(v, pull, power):
        return None
    lo, hi = float(v.min()), float(v.max())
    levels = headless().ticker.MaxNLocator(BANDS).tick_values(lo, hi)
    # the rounded levels may miss the extremes by an ulp; a value beyond the
    # last level would be left uncoloured
    levels[0], levels[-1] = min(levels[0], lo), max(levels[-1], hi)
    return levels


def configuration_axes(ax, model: PBDModel, positions: np.ndarray, field: np.ndarray, label: str, triangles=None,
                       broken=None, *, levels):
    """Draw one configuration on `ax`: the field contoured at `levels` (the
    figure's one colour scale) over the body's reference triangles carried
    to the current positions (triangles with a broken bond, `broken` (nnz,),
    left out, so cracks stay open), then the sites coloured by category.
    `levels` None: the field is uniform up to round-off; the body is drawn
    in one neutral colour and the title says so. Returns the contour set
    (None where nothing was contoured)."""
    mpl = headless()
    nb = model.n_body
    xb = positions[:nb]
    cs = None
    if triangles is None:
        triangles = _body_triangles(model)
    if len(triangles):
        tri = mpl.tri.Triangulation(xb[:, 0], xb[:, 1], triangles)
        mask = crack_mask(model, triangles, broken)
        if mask.any():
            tri.set_mask(mask)
        if levels is None:
            ax.add_collection(mpl.collections.PolyCollection(xb[triangles[~mask]], facecolors=NEUTRAL, edgecolors="none"))
        else:
            try:
                cs = ax.tricontourf(tri, field[:nb], levels=levels, cmap="viridis", alpha=0.8)
            except (ValueError, RuntimeError):
                cs = None
    size = _largest_marker(model)
    for k, colour in COLOURS.items():
        sel = model.kind == k
        ax.scatter(positions[sel, 0], positions[sel, 1], s=size, c=colour, linewidths=0, gid=SITES)
    ax.set_aspect("equal")
    ax.set_title(label if levels is not None else label + ROUNDOFF_NOTE, fontsize=9)
    coordinate_labels(ax, "deformed", compact=is_wide(model.reference[:nb]))
    return cs


def _largest_marker(model: PBDModel) -> float:
    """The sites' marker area (pt²) on a panel of its own: smaller as the
    sites are more."""
    return max(1.0, min(12.0, 4000.0 / max(model.n_sites, 1)))


def _bond(model: PBDModel) -> float:
    """The typical bond length: the median of the first shell's."""
    nbh = model.neighbours
    length = np.asarray(nbh.length)[np.asarray(nbh.shell) == 1]
    return float(np.median(length)) if len(length) else 1.0


def _body_triangles(model: PBDModel) -> np.ndarray:
    try:
        return _triangulation(model)
    except (ValueError, RuntimeError):
        return np.zeros((0, 3), dtype=int)  # collinear bodies have no triangles


def drawn_box(model: PBDModel, configurations) -> tuple[np.ndarray, np.ndarray]:
    """The limits (lo, hi), each (2,), that hold every site of every
    configuration (M, N, 2) with a margin for the markers: half a bond
    length, and 2 % of the span along each axis, so that no site touches
    the frame."""
    x = np.asarray(configurations, dtype=float).reshape(-1, 2)
    lo, hi = x.min(axis=0), x.max(axis=0)
    pad = 0.5 * _bond(model) + 0.02 * (hi - lo)
    return lo - pad, hi + pad


def configuration_figure(model: PBDModel, traj: Trajectory, steps, field_name: str):
    """One panel per requested step present in `traj`, with `field_name`
    ('pe1' or 'pe2') as contour: every panel on one x and y scale fitted to
    the sites drawn (equal aspect) and one colour scale, with one colour bar
    for the figure (none for a field uniform up to round-off)."""
    if field_name not in FIELD_LENGTH_POWER:
        raise ValueError(f"field_name must be one of {sorted(FIELD_LENGTH_POWER)}, got {field_name!r}")
    have = {int(t): i for i, t in enumerate(traj.steps)}
    steps = [t for t in steps if t in have] or [int(traj.steps[-1])]
    rows = [have[t] for t in steps]
    lo, hi = drawn_box(model, traj.positions[rows])
    values = getattr(traj, field_name)
    pull, power = model.case.max_leader_displacement(), FIELD_LENGTH_POWER[field_name]
    levels = colour_levels(values[rows, : model.n_body], pull, power)
    fig, axes = panel_grid(len(steps), hi - lo, colour_bar=levels is not None)
    panels = list(axes.ravel()[: len(steps)])
    triangles = _body_triangles(model)
    cs = None
    with style():
        for ax, t, i in zip(panels, steps, rows):
            broken = traj.broken_at(t) if getattr(traj, "break_step", None) is not None else None
            label = f"step {t}, {field_name.upper()}"
            if levels is not None and colour_levels(values[i, : model.n_body], pull, power) is None:
                label += ROUNDOFF_NOTE  # one colour of the figure's scale: say that it is no pattern
            drawn = configuration_axes(ax, model, traj.positions[i], values[i], label, triangles, broken,
                                       levels=levels)
            cs = cs if cs is not None else drawn
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
        if cs is not None:  # one bar beside the whole grid, about a twelfth of a row wide
            colorbar(fig, cs, panels, FIELD_LABELS[field_name], shrink=1.0, aspect=max(10, 12 * axes.shape[0]))
        panel_labels_outer(axes, len(steps))
        fig.suptitle(f"{model.case.name}: leaders red, followers blue, frame yellow", fontsize=10)
        fit_panels(fig, panels)
    site_markers(fig, panels, model)
    return fig


#: A site's marker is this fraction of a bond long across (as drawn): the
#: colour of the field shows between the sites.
MARKER_FRACTION = 0.5


def site_markers(fig, panels, model: PBDModel) -> None:
    """Size the site markers of the laid-out `panels` from the drawn length
    of a bond (`MARKER_FRACTION` of it across), so that a small panel is not
    covered by its own markers; at least 0.1 pt² (a speck at print
    resolution), at most what `configuration_axes` draws alone."""
    bond, most = _bond(model), _largest_marker(model)
    for ax in panels:
        x0, x1 = ax.get_xlim()
        points_per_unit = ax.get_position().width * fig.get_figwidth() * 72.0 / max(x1 - x0, 1e-12)
        size = float(np.clip((MARKER_FRACTION * bond * points_per_unit) ** 2, 0.1, most))
        for art in ax.collections:
            if art.get_gid() == SITES:
                art.set_sizes([size])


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
    out_dir = Path(out_dir)
    files = []
    case = model.case
    fig = configuration_figure(model, traj, case.saved_steps, case.figure_field)
    files += _save(fig, out_dir / "configuration.png")  # closes the figure
    if case.tracked:
        fig, comp = tracked_figure(model, traj)
        files += _save(fig, out_dir / f"tracked_{comp}.png")
    return files
