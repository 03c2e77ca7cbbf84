"""Figures of a comparison: overlay, error map, ν_fit curve, lag curve.

Each ``draw_*`` turns its `figure_data` dict into a figure and imports
neither engine, so a painter process (`pbd_vs_fem.fast.painters`) draws it
with nothing but numpy and matplotlib loaded; `figure_data.draw_here`
draws the same figures from a `Comparison` in this process.
"""

from __future__ import annotations

import numpy as np

from ...figures import UNIT, colorbar, coordinate_labels, figure, headless, is_wide, legend_outside


def _aspect_size(reference, width=9.0):
    ext = np.ptp(reference, axis=0)
    r = ext[1] / max(ext[0], 1e-12)
    return (width, max(2.6, min(width * 0.8 * r + 1.4, 9.0)))


def _overlay_axes(ax, d, tri, window=None, whole_mesh=False):
    if window is not None and not whole_mesh:
        # the close-up draws the triangles whose bounding boxes meet the
        # window (every edge it shows is one of theirs), not the whole mesh
        # clipped to it
        tx, ty = tri.x[tri.triangles], tri.y[tri.triangles]
        near = ((tx.max(axis=1) >= window[0]) & (tx.min(axis=1) <= window[1])
                & (ty.max(axis=1) >= window[2]) & (ty.min(axis=1) <= window[3]))
        tri = headless().tri.Triangulation(tri.x, tri.y, tri.triangles[near]) if near.any() else None
    if tri is not None:
        ax.triplot(tri, color="0.55", lw=0.35, zorder=1)
    for xk, c, lab in d["groups"]:
        m = np.ones(len(xk), dtype=bool)
        if window is not None:
            m &= (xk[:, 0] >= window[0]) & (xk[:, 0] <= window[1]) & (xk[:, 1] >= window[2]) & (xk[:, 1] <= window[3])
        if m.any():
            ax.scatter(xk[m, 0], xk[m, 1], s=5 if window is not None else 2, c=c, lw=0, label=lab, zorder=2)
    if window is not None:
        ax.set_xlim(window[0], window[1])
        ax.set_ylim(window[2], window[3])
    ax.set_aspect("equal")


def draw_overlay(d):
    """PBD sites (deformed) over the deformed FEM mesh at ν: the whole body,
    and a close-up at the middle of the gauge section (boxed in the first
    panel) unless that window would hold the whole body. Panel heights
    follow the body's aspect; the legend sits beside."""
    x = d["positions"]
    tri = headless().tri.Triangulation(d["mesh_x"], d["mesh_y"], d["triangles"])
    window = d["window"]
    ext = np.ptp(x, axis=0)
    r_top = ext[1] / max(ext[0], 1e-12)  # height / width of the whole body
    r_zoom = (window[3] - window[2]) / (window[1] - window[0])
    # no close-up where the window would hold the whole body anyway
    zoom = not (window[0] <= x[:, 0].min() and x[:, 0].max() <= window[1]
                and window[2] <= x[:, 1].min() and x[:, 1].max() <= window[3])
    # Both panels keep equal aspect; the "compressed" layout packs
    # fixed-aspect axes without the blank band a fixed panel height leaves
    # above a flat body. The figure's height follows the panels' heights at
    # its width (about 6 of the 8 inches go to the axes, the legend beside).
    width, axes_w = 8.0, 6.0
    h_top = max(axes_w * r_top, 0.25)
    h_zoom = axes_w * r_zoom if zoom else 0.0
    title = d["title"]
    if not zoom:
        fig, a1 = figure(figsize=(width, h_top + 1.2), layout="compressed")
        _overlay_axes(a1, d, tri)
        legend_outside(a1, markerscale=3)
        a1.set_title(title)
        coordinate_labels(a1, "deformed", compact=is_wide(x))
        return fig
    fig, (a1, a2) = figure(2, 1, figsize=(width, h_top + h_zoom + 1.9), layout="compressed",
                           gridspec_kw={"height_ratios": [h_top, h_zoom]})
    fig.get_layout_engine().set(h_pad=0.08)  # the top panel's x label clear of the close-up's title
    _overlay_axes(a1, d, tri)
    a1.add_patch(headless().pyplot.Rectangle((window[0], window[2]), window[1] - window[0], window[3] - window[2],
                               fill=False, ec="k", lw=0.8, zorder=3, label="close-up (below)"))
    legend_outside(a1, markerscale=3)
    a1.set_title(title)
    coordinate_labels(a1, "deformed", compact=is_wide(x))
    _overlay_axes(a2, d, tri, window)
    a2.set_title("close-up at the middle of the gauge section (boxed above)")
    coordinate_labels(a2, "deformed")
    return fig


def draw_error_map(d):
    """|u_pbd − u_fem| / d over the body (reference positions)."""
    p, e = d["points"], d["error"]
    wide = is_wide(p)
    w, h = _aspect_size(p, width=8.0)
    fig, ax = figure(figsize=(w, h + (0.9 if wide else 0.4)))
    sc = ax.scatter(p[:, 0], p[:, 1], c=e, s=max(1.0, min(8.0, 6000.0 / max(len(p), 1))), cmap="viridis", lw=0)
    colorbar(fig, sc, ax, "|u_PBD − u_FEM| / d  (d: largest leader displacement)",
             **({"location": "bottom", "shrink": 0.6} if wide else {}))
    ax.set_aspect("equal")
    coordinate_labels(ax, "reference", compact=wide)
    ax.set_title(d["title"])
    return fig


def draw_nu_curve(d):
    """The RMS error against ν around ν_fit."""
    fig, ax = figure(figsize=(6.5, 3.6))
    ax.plot(d["nu"], d["error"], "o-", ms=3, label="RMS error at ν")
    ax.axvline(d["nu_fit"], color="tab:red", lw=1, label=f"ν_fit = {d['nu_fit']:.4f} (error {d['error_at_fit']:.3g})")
    ax.axvline(d["nu_case"], color="0.5", lw=1, ls="--", label=f"case's ν = {d['nu_case']:g}")
    ax.set_xlabel("Poisson ratio ν of the FEM material")
    ax.set_ylabel("RMS |u_PBD − u_FEM| / d")
    ax.set_title(d["title"])
    legend_outside(ax, where="below")
    return fig


def draw_lag(d):
    """Error of each saved step against quasi-static FEM, and distance to the
    PBD equilibrium at the same load."""
    fig, ax = figure(figsize=(7, 4.2))
    s = d["steps"]
    floor = 1e-6
    ax.plot(s, np.maximum(d["error"], floor), "-", label="RMS error vs quasi-static FEM")
    if np.isfinite(d["lag"]).any():
        ax.plot(s, np.maximum(d["lag"], floor), "--", label="RMS distance to the PBD equilibrium")
    ax.axhline(d["end_error"], color="k", lw=0.8, ls=":", label=f"compared state vs FEM ({d['end_error']:.3g})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("RMS displacement difference / d")
    ax2 = ax.twinx()
    ax2.plot(s, d["leader_displacement"], color="0.6", lw=0.8, label="largest leader displacement (right axis)")
    ax2.set_ylabel(f"largest leader displacement ({UNIT})", color="0.4")
    ax.set_title(d["title"])
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    return fig
