"""Figures of a comparison: overlay, error map, ν_fit curve, lag curve."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import matplotlib.tri as mtri
import numpy as np

from ..figures import DPI, UNIT, colorbar, coordinate_labels, figure, is_wide, legend_outside
from ..figures import save as save_figure
from ..figures import save_all
from ..pbd.model import FOLLOWER, FRAME, LEADER


def _aspect_size(reference, width=9.0):
    ext = np.ptp(reference, axis=0)
    r = ext[1] / max(ext[0], 1e-12)
    return (width, max(2.6, min(width * 0.8 * r + 1.4, 9.0)))


def _overlay_axes(ax, comp, tri, x, window=None):
    ax.triplot(tri, color="0.55", lw=0.35, zorder=1)
    for k, c, lab in ((FRAME, "gold", "frame"), (LEADER, "red", "leaders"), (FOLLOWER, "tab:blue", "followers")):
        m = comp.kind == k
        if window is not None:
            m &= (x[:, 0] >= window[0]) & (x[:, 0] <= window[1]) & (x[:, 1] >= window[2]) & (x[:, 1] <= window[3])
        if m.any():
            ax.scatter(x[m, 0], x[m, 1], s=5 if window is not None else 2, c=c, lw=0, label=lab, zorder=2)
    if window is not None:
        ax.set_xlim(window[0], window[1])
        ax.set_ylim(window[2], window[3])
    ax.set_aspect("equal")


def overlay_figure(comp):
    """PBD sites (deformed) over the deformed FEM mesh at ν: the whole body,
    and a close-up at the middle of the gauge section (boxed in the first
    panel) unless that window would hold the whole body. Panel heights
    follow the body's aspect; the legend sits beside."""
    sol = comp.fem
    p = np.asarray(sol.mesh.p, dtype=float)
    t = np.asarray(sol.mesh.t)
    uv = sol.displacement_at(p.T, outside="nearest")
    x = comp.positions
    tri = mtri.Triangulation(p[0] + uv[:, 0], p[1] + uv[:, 1], t.T)
    g = comp.case.gauge
    xb = comp.reference[:, 0]
    xc0 = 0.5 * (max(g.xmin, xb.min()) + min(g.xmax, xb.max()))
    yc0 = 0.5 * (comp.reference[:, 1].min() + comp.reference[:, 1].max())
    near = np.argmin(np.hypot(comp.reference[:, 0] - xc0, comp.reference[:, 1] - yc0))
    cx, cy = x[near]
    hw = 0.5 * min(np.ptp(comp.reference[:, 1]) * 1.3, np.ptp(x[:, 0]))
    window = (cx - 2 * hw, cx + 2 * hw, cy - hw, cy + hw)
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
    title = (f"{comp.case.name}: PBD ({comp.metrics['pbd_state']}) over the deformed FEM mesh "
             f"({comp.case.fem.model}, ν = {comp.case.fem.nu:g})")
    if not zoom:
        fig, a1 = figure(figsize=(width, h_top + 1.2), layout="compressed")
        _overlay_axes(a1, comp, tri, x)
        legend_outside(a1, markerscale=3)
        a1.set_title(title)
        coordinate_labels(a1, "deformed", compact=is_wide(x))
        return fig
    fig, (a1, a2) = figure(2, 1, figsize=(width, h_top + h_zoom + 1.9), layout="compressed",
                           gridspec_kw={"height_ratios": [h_top, h_zoom]})
    fig.get_layout_engine().set(h_pad=0.08)  # the top panel's x label clear of the close-up's title
    _overlay_axes(a1, comp, tri, x)
    a1.add_patch(plt.Rectangle((window[0], window[2]), window[1] - window[0], window[3] - window[2],
                               fill=False, ec="k", lw=0.8, zorder=3, label="close-up (below)"))
    legend_outside(a1, markerscale=3)
    a1.set_title(title)
    coordinate_labels(a1, "deformed", compact=is_wide(x))
    _overlay_axes(a2, comp, tri, x, window)
    a2.set_title("close-up at the middle of the gauge section (boxed above)")
    coordinate_labels(a2, "deformed")
    return fig


def error_map_figure(comp):
    """|u_pbd − u_fem| / d over the body (reference positions)."""
    p = comp.sites.points
    e = np.hypot(*(comp.sites.u - comp.u_fem).T) / comp.metrics["displacement_scale"]
    wide = is_wide(p)
    w, h = _aspect_size(p, width=8.0)
    fig, ax = figure(figsize=(w, h + (0.9 if wide else 0.4)))
    sc = ax.scatter(p[:, 0], p[:, 1], c=e, s=max(1.0, min(8.0, 6000.0 / max(len(p), 1))), cmap="viridis", lw=0)
    colorbar(fig, sc, ax, "|u_PBD − u_FEM| / d  (d: largest leader displacement)",
             **({"location": "bottom", "shrink": 0.6} if wide else {}))
    ax.set_aspect("equal")
    coordinate_labels(ax, "reference", compact=wide)
    ax.set_title(f"{comp.case.name}: displacement error at the follower sites, FEM at ν = {comp.case.fem.nu:g}\n"
                 f"RMS {comp.metrics['error_rms']:.3g}, max {comp.metrics['error_max']:.3g}")
    return fig


def nu_curve_figure(comp):
    """The RMS error against ν around ν_fit."""
    f = comp.fit
    fig, ax = figure(figsize=(6.5, 3.6))
    ax.plot(f.curve_nu, f.curve_error, "o-", ms=3, label="RMS error at ν")
    ax.axvline(f.nu, color="tab:red", lw=1, label=f"ν_fit = {f.nu:.4f} (error {f.error_rms:.3g})")
    ax.axvline(comp.case.fem.nu, color="0.5", lw=1, ls="--", label=f"case's ν = {comp.case.fem.nu:g}")
    ax.set_xlabel("Poisson ratio ν of the FEM material")
    ax.set_ylabel("RMS |u_PBD − u_FEM| / d")
    ax.set_title(f"{comp.case.name}: error against ν")
    legend_outside(ax, where="below")
    return fig


def lag_figure(comp):
    """Error of each saved step against quasi-static FEM, and distance to the
    PBD equilibrium at the same load."""
    lc = comp.lag
    fig, ax = figure(figsize=(7, 4.2))
    keep = lc.steps > 0
    s = lc.steps[keep]
    floor = 1e-6
    ax.plot(s, np.maximum(lc.error_rms[keep], floor), "-", label="RMS error vs quasi-static FEM")
    if np.isfinite(lc.lag_rms).any():
        ax.plot(s, np.maximum(lc.lag_rms[keep], floor), "--", label="RMS distance to the PBD equilibrium")
    ax.axhline(lc.end_error_rms, color="k", lw=0.8, ls=":", label=f"compared state vs FEM ({lc.end_error_rms:.3g})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("RMS displacement difference / d")
    ax2 = ax.twinx()
    ax2.plot(s, lc.leader_displacement[keep], color="0.6", lw=0.8, label="largest leader displacement (right axis)")
    ax2.set_ylabel(f"largest leader displacement ({UNIT})", color="0.4")
    ax.set_title(f"{comp.case.name}: lag of the relaxation behind the quasi-static state")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    return fig


FIGURES = (
    ("overlay.png", overlay_figure),
    ("error_map.png", error_map_figure),
    ("nu_fit_curve.png", nu_curve_figure),
    ("lag_curve.png", lag_figure),
)


#: The figures of the state at the case's ν and of the lag curve, which
#: need no ν fit: they can be drawn while the fit runs (`at_nu_figures`).
AT_NU = ("overlay.png", "error_map.png", "lag_curve.png")


def _saver(fig, path, **kw):
    # through this module's save_figure (a test replaces it)
    return save_figure(fig, path, **kw)


def _jobs(comp, out, names):
    return [((lambda make=make: make(comp)), out / name) for name, make in FIGURES
            if name in names and not (make is lag_figure and comp.lag is None)]


def at_nu_figures(state, out):
    """Start drawing the `AT_NU` figures of `state` (a `Comparison` whose
    fields the state at ν fills: sites, u_fem, reference, kind, positions,
    fem, lag, and metrics ``pbd_state``, ``displacement_scale``,
    ``error_rms``, ``error_max``) into `out` in a forked copy of this process; returns
    the `figures.Background` to hand to `comparison_figures`."""
    from ..figures import Background

    return Background(_jobs(state, Path(out), AT_NU), saver=_saver, dpi=DPI)


def comparison_figures(comp, out, background=None) -> list[Path]:
    """Write the comparison figures to `out`; returns their paths. With
    `background` (from `at_nu_figures`) its figures are the copy's: waited
    for, and drawn here only if it failed."""
    out = Path(out)
    names = [n for n, _ in FIGURES]
    early = {}
    if background is not None:
        early = dict(zip((p.name for _, p in background.jobs), background.finish()))
    rest = _jobs(comp, out, [n for n in names if n not in early])
    # independent figures, drawn two at a time where two cores allow
    drawn = dict(zip((p.name for _, p in rest), save_all(rest, saver=_saver, dpi=DPI)))
    drawn.update(early)
    files = []
    for name in names:
        if name in drawn:
            png = drawn[name]
            files += [png, png.with_suffix(".pdf")]
    return files
