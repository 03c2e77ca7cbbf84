"""What each comparison figure shows, as plain arrays and strings.

`plots` draws a figure from this data and nothing else, so a figure can be
drawn by a process that has imported matplotlib but neither engine
(`pbd_vs_fem.fast.painters`), and the numbers a figure shows can be tested
without drawing it. Each ``*_data(comp)`` takes a `compare.Comparison`
(or the state at ν that `compare_case` hands to its `at_nu` hook) and
returns a dict; `FIGURES` pairs each file with its data and its drawing
function (by name: this module imports no matplotlib).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ... import figures
from ...fast.painters import resolve
from ...pbd.model import FOLLOWER, FRAME, LEADER


def overlay_data(comp) -> dict:
    """The PBD configuration compared (sites by kind) and the FEM mesh
    deformed at the case's ν, with the close-up window at the middle of the
    gauge section."""
    sol = comp.fem
    p = np.asarray(sol.mesh.p, dtype=float)
    t = np.asarray(sol.mesh.t)
    uv = sol.displacement_at(p.T, outside="nearest")
    x = np.asarray(comp.positions, dtype=float)
    g = comp.case.gauge
    ref = np.asarray(comp.reference, dtype=float)
    xc0 = 0.5 * (max(g.xmin, ref[:, 0].min()) + min(g.xmax, ref[:, 0].max()))
    yc0 = 0.5 * (ref[:, 1].min() + ref[:, 1].max())
    near = np.argmin(np.hypot(ref[:, 0] - xc0, ref[:, 1] - yc0))
    cx, cy = x[near]
    hw = 0.5 * min(np.ptp(ref[:, 1]) * 1.3, np.ptp(x[:, 0]))
    window = (float(cx - 2 * hw), float(cx + 2 * hw), float(cy - hw), float(cy + hw))
    kinds = ((FRAME, "gold", "frame"), (LEADER, "red", "leaders"), (FOLLOWER, "tab:blue", "followers"))
    return {
        "mesh_x": p[0] + uv[:, 0],
        "mesh_y": p[1] + uv[:, 1],
        "triangles": t.T.copy(),
        "positions": x,
        "groups": [(x[np.asarray(comp.kind) == k], c, lab) for k, c, lab in kinds],
        "window": window,
        "title": (f"{comp.case.name}: PBD ({comp.metrics['pbd_state']}) over the deformed FEM mesh "
                  f"({comp.case.fem.model}, ν = {comp.case.fem.nu:g})"),
    }


def error_map_data(comp) -> dict:
    """|u_PBD − u_FEM| / d at the follower sites (reference positions)."""
    p = np.asarray(comp.sites.points, dtype=float)
    return {
        "points": p,
        "error": np.hypot(*(comp.sites.u - comp.u_fem).T) / comp.metrics["displacement_scale"],
        "title": (f"{comp.case.name}: displacement error at the follower sites, FEM at ν = {comp.case.fem.nu:g}\n"
                  f"RMS {comp.metrics['error_rms']:.3g}, max {comp.metrics['error_max']:.3g}"),
    }


def nu_curve_data(comp) -> dict:
    """The RMS error against ν around ν_fit."""
    f = comp.fit
    return {
        "nu": np.asarray(f.curve_nu, dtype=float),
        "error": np.asarray(f.curve_error, dtype=float),
        "nu_fit": float(f.nu),
        "error_at_fit": float(f.error_rms),
        "nu_case": float(comp.case.fem.nu),
        "title": f"{comp.case.name}: error against ν",
    }


def lag_data(comp) -> dict:
    """Each saved step's error against quasi-static FEM, its distance to
    the PBD equilibrium at the same load, and the leaders' displacement."""
    lc = comp.lag
    keep = lc.steps > 0
    return {
        "steps": np.asarray(lc.steps[keep]),
        "error": np.asarray(lc.error_rms[keep], dtype=float),
        "lag": np.asarray(lc.lag_rms[keep], dtype=float),
        "leader_displacement": np.asarray(lc.leader_displacement[keep], dtype=float),
        "end_error": float(lc.end_error_rms),
        "title": f"{comp.case.name}: lag of the relaxation behind the quasi-static state",
    }


_DRAW = "pbd_vs_fem.comparisons.outputs.plots:"

#: (file, data function, drawing function's "module:function" name), in
#: the order the files are listed.
FIGURES = (
    ("overlay.png", overlay_data, _DRAW + "draw_overlay"),
    ("error_map.png", error_map_data, _DRAW + "draw_error_map"),
    ("nu_fit_curve.png", nu_curve_data, _DRAW + "draw_nu_curve"),
    ("lag_curve.png", lag_data, _DRAW + "draw_lag"),
)



def has_figure(comp, name: str) -> bool:
    """Whether `comp` has what figure `name` shows (no run: no lag curve;
    the state at ν: no ν fit yet)."""
    if name == "lag_curve.png":
        return getattr(comp, "lag", None) is not None
    if name == "nu_fit_curve.png":
        return getattr(comp, "fit", None) is not None
    return True


def figure_jobs(comp, out, names=None):
    """``(name, draw, data, path)`` for each figure of `FIGURES` in `names`
    (default all) that `comp` has, `path` in directory `out`."""
    out = Path(out)
    return [(name, draw, make(comp), out / name) for name, make, draw in FIGURES
            if (names is None or name in names) and has_figure(comp, name)]


def submit(painters, comp, out, names=None) -> list[str]:
    """Send the figures of `comp` in `names` to `painters`
    (`pbd_vs_fem.fast.painters.Painters`); returns the names sent."""
    jobs = figure_jobs(comp, out, names)
    for _, draw, data, path in jobs:
        painters.submit(draw, data, path, dpi=figures.DPI)
    return [name for name, *_ in jobs]


def draw_here(comp, out) -> list[str]:
    """Draw and save the figures of `comp` in this process; returns the
    names drawn."""
    jobs = figure_jobs(comp, out)
    for _, draw, data, path in jobs:
        figures.save(resolve(draw)(data), path, dpi=figures.DPI)
    return [name for name, *_ in jobs]
