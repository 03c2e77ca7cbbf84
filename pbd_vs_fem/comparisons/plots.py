"""Figures of a comparison: overlay, error map, ν_fit curve, lag curve."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import matplotlib.tri as mtri
import numpy as np

from ..io import save_figure
from ..pbd.model import FOLLOWER, FRAME, LEADER

DPI = 110


def _headless() -> None:
    """Draw off screen, unless the caller chose a backend already (importing
    this module leaves the backend alone)."""
    matplotlib.use("Agg", force=False)


def _aspect_size(reference, width=9.0):
    ext = np.ptp(reference, axis=0)
    r = ext[1] / max(ext[0], 1e-12)
    return (width, max(2.2, min(width * r + 1.2, 9.0)))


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
    and a close-up at the middle of the gauge section."""
    _headless()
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
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 7), gridspec_kw={"height_ratios": [1, 1.2]})
    _overlay_axes(a1, comp, tri, x)
    a1.add_patch(plt.Rectangle((window[0], window[2]), window[1] - window[0], window[3] - window[2],
                               fill=False, ec="k", lw=0.8, zorder=3))
    a1.legend(loc="best", fontsize=7, markerscale=3, framealpha=0.8)
    a1.set_title(f"{comp.case.name}: PBD ({comp.metrics['pbd_state']}) over the deformed FEM mesh "
                 f"({comp.case.fem.model}, nu = {comp.case.fem.nu:g})", fontsize=9)
    _overlay_axes(a2, comp, tri, x, window)
    a2.set_title("close-up (boxed above)", fontsize=8)
    fig.tight_layout()
    return fig


def error_map_figure(comp):
    """|u_pbd − u_fem| / d over the body (reference positions)."""
    _headless()
    p = comp.sites.points
    e = np.hypot(*(comp.sites.u - comp.u_fem).T) / comp.metrics["displacement_scale"]
    fig, ax = plt.subplots(figsize=_aspect_size(p))
    sc = ax.scatter(p[:, 0], p[:, 1], c=e, s=6, cmap="viridis", lw=0)
    fig.colorbar(sc, ax=ax, shrink=0.8, label="|u_pbd - u_fem| / d")
    ax.set_aspect("equal")
    ax.set_title(f"{comp.case.name}: displacement error at the follower sites "
                 f"(RMS {comp.metrics['error_rms']:.3g}, max {comp.metrics['error_max']:.3g})", fontsize=9)
    return fig


def nu_curve_figure(comp):
    """The RMS error against ν around ν_fit."""
    _headless()
    f = comp.fit
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(f.curve_nu, f.curve_error, "o-", ms=3)
    ax.axvline(f.nu, color="tab:red", lw=1, label=f"nu_fit = {f.nu:.4f} (error {f.error_rms:.3g})")
    ax.axvline(comp.case.fem.nu, color="0.5", lw=1, ls="--", label=f"nu = {comp.case.fem.nu:g}")
    ax.set_xlabel("FEM Poisson ratio nu")
    ax.set_ylabel("RMS error / d")
    ax.set_title(f"{comp.case.name}: error against nu", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def lag_figure(comp):
    """Error of each saved step against quasi-static FEM, and distance to the
    PBD equilibrium at the same load."""
    _headless()
    lc = comp.lag
    fig, ax = plt.subplots(figsize=(7, 4))
    keep = lc.steps > 0
    s = lc.steps[keep]
    floor = 1e-6
    ax.plot(s, np.maximum(lc.error_rms[keep], floor), "-", label="RMS error vs quasi-static FEM")
    if np.isfinite(lc.lag_rms).any():
        ax.plot(s, np.maximum(lc.lag_rms[keep], floor), "--", label="RMS distance to the PBD equilibrium")
    ax.axhline(lc.end_error_rms, color="k", lw=0.8, ls="--", label=f"compared state vs FEM ({lc.end_error_rms:.3g})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("/ d")
    ax2 = ax.twinx()
    ax2.plot(s, lc.leader_displacement[keep], color="0.7", lw=0.8)
    ax2.set_ylabel("largest leader displacement", color="0.5")
    ax.set_title(f"{comp.case.name}: lag of the relaxation", fontsize=9)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return fig


FIGURES = (
    ("overlay.png", overlay_figure),
    ("error_map.png", error_map_figure),
    ("nu_fit_curve.png", nu_curve_figure),
    ("lag_curve.png", lag_figure),
)


def comparison_figures(comp, out) -> list[Path]:
    """Write the comparison figures to `out`; returns their paths."""
    out = Path(out)
    files = []
    for name, make in FIGURES:
        if make is lag_figure and comp.lag is None:
            continue
        files.append(save_figure(make(comp), out / name, dpi=DPI))
    return files
