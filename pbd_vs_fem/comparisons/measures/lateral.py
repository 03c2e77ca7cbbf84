"""Measures that see the lateral field: axial and lateral error each on its
own scale, the neck at mid-span, the nominal strain, the FEM's regime.

An error scaled by the pull is dominated by the axial motion, which every
rule gets right by construction; the lateral field, where the rules
differ, is a few percent of that scale. These measures put each component
on its own scale and say how far from small strain the comparison runs:

- `component_errors`: ``error_rms_axial`` = RMS over the followers of
  ``u_a,pbd - u_a,fem`` over the RMS of the FEM's ``u_a`` (a the loading
  axis), ``error_rms_lateral`` the same for the other component;
- `neck_ratio`: the width of the section through the gauge centre,
  deformed over reference (PBD from the body sites of the lattice column
  nearest that centre, FEM from the shape's boundary points on the same
  line; see `lateral_metrics`);
- `nominal_strain`: the relative motion of two leader regions over the
  reference gap between their sites (for astm_square 375 / 183);
- `fem_regime`: whether linear FEM is a small-strain model of the case or
  a linearisation of it (beyond `SMALL_STRAIN_LIMIT`).

Everything here is a function of arrays (the case's leader regions and
outline are read, never solved); the comparison (`compare`) supplies them.
"""

from __future__ import annotations

import numpy as np

from ...pbd.model import FRAME, LEADER

#: Nominal strain beyond which linear FEM is called a linearisation of the
#: case. The mid-span contraction of a clamped strip pulled by ε differs
#: between linear and neo-Hookean FEM by a fraction c·ε of itself, in
#: proportion to the strain: c = 0.54 at ν = 0.3, plane stress, on a 40 x 10
#: strip, the same to 2 % from ε = 0.005 to 0.2 (tests/comparisons/
#: test_lateral.py checks the proportion). Up to 0.05 that is under 3 % of
#: the lateral field, the range where strains count as small; beyond, the
#: linear model's lateral field is off by a fraction of order
#: the strain itself (a factor 2 on astm_square at ε ≈ 2), so linear FEM is
#: no reference for the lateral measures there.
SMALL_STRAIN_LIMIT = 0.05
#: A FEM component whose RMS is below this fraction of the FEM field's RMS
#: magnitude counts as zero: the error relative to it is undefined (None).
COMPONENT_FLOOR = 1e-8
#: Relative slack on the half spacing that selects the neck's column.
COLUMN_TOL = 1e-9


def _rms(v) -> float:
    v = np.asarray(v, dtype=float)
    return float(np.sqrt(np.mean(v * v))) if v.size else 0.0


def relative_rms(a, b, floor_scale: float = 0.0):
    """``RMS(a - b) / RMS(b)``, with the reason when it is undefined.

    Returns ``(value, None)``, or ``(None, reason)`` when ``RMS(b)`` is at
    most `COMPONENT_FLOOR` times `floor_scale` (the field's own size), so
    that a zero reference component is never divided by.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"components must both have shape (M,), got {a.shape} and {b.shape}")
    if len(a) == 0:
        raise ValueError("no sites to compare (the case has no follower sites)")
    ref = _rms(b)
    if not ref > COMPONENT_FLOOR * float(floor_scale):
        return None, f"the FEM's component is zero (RMS {ref:.3g}, below {COMPONENT_FLOOR:g} of the field's RMS {floor_scale:.3g})"
    return _rms(a - b) / ref, None


def component_errors(u_pbd, u_fem, axis: int = 0) -> dict:
    """The axial and lateral errors, each relative to the FEM's own component.

    `u_pbd`, `u_fem` (M, 2) on the same follower sites; `axis` the loading
    axis (0: x, 1: y), whose component is "axial", the other "lateral".
    Returns ``error_rms_axial`` and ``error_rms_lateral`` (RMS over the
    sites of the component's difference over the RMS of the FEM's
    component); a component the FEM leaves zero (e.g. a strip at ν = 0)
    gives None and an ``error_rms_axial_note`` / ``error_rms_lateral_note``
    saying so.
    """
    a, b = np.asarray(u_pbd, dtype=float), np.asarray(u_fem, dtype=float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"fields must both have shape (M, 2), got {a.shape} and {b.shape}")
    if axis not in (0, 1):
        raise ValueError(f"axis must be 0 (x) or 1 (y), got {axis!r}")
    size = _rms(np.hypot(b[:, 0], b[:, 1]))
    out = {}
    for name, c in (("axial", axis), ("lateral", 1 - axis)):
        value, why = relative_rms(a[:, c], b[:, c], size)
        out[f"error_rms_{name}"] = value
        if why is not None:
            out[f"error_rms_{name}_note"] = why
    return out


def mid_span_column(points, centre: float, axis: int = 0, spacing: float = 1.0) -> np.ndarray:
    """Indices of the sites within half a `spacing` of the line
    ``coordinate[axis] = centre``, ordered across it (first the lowest,
    last the highest): on the square lattice the one column nearest the
    line (both when two are equally near), on lattices whose columns are
    staggered (hexagonal, oblique) the sites of the rows' nearest ones."""
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) == 0:
        raise ValueError(f"points must have shape (N, 2) with N > 0, got {p.shape}")
    col = np.flatnonzero(np.abs(p[:, axis] - centre) <= 0.5 * spacing * (1.0 + COLUMN_TOL))
    return col[np.argsort(p[col, 1 - axis], kind="stable")]


def section_ends(outline, at: float, axis: int = 0) -> np.ndarray:
    """The lowest and highest points (2, 2) where the line
    ``coordinate[axis] = at`` meets a closed polygon `outline` (K, 2)."""
    q = np.asarray(outline, dtype=float)
    p0, p1 = q, np.roll(q, -1, axis=0)
    s0, s1 = p0[:, axis] - at, p1[:, axis] - at
    hits = [p0[s0 == 0], p1[s1 == 0]]
    cross = (s0 * s1 < 0)
    t = s0[cross] / (s0[cross] - s1[cross])
    hits.append(p0[cross] + t[:, None] * (p1[cross] - p0[cross]))
    h = np.concatenate(hits)
    if len(h) < 2:
        raise ValueError(f"the line {'xy'[axis]} = {at:g} does not cross the shape's outline")
    h[:, axis] = at
    other = h[:, 1 - axis]
    return np.stack([h[np.argmin(other)], h[np.argmax(other)]])


def neck_ratio(low, high, u_low, u_high, axis: int = 0) -> float:
    """Width of a section deformed over reference, across the loading axis.

    `low`, `high` the reference positions (2,) of the section's two ends
    (lowest and highest along the other axis), `u_low`, `u_high` their
    displacements: ``((high + u_high) - (low + u_low))[o] / (high - low)[o]``
    with o = 1 - axis. A uniform strain u = (e x, -ν e y) gives 1 - ν e; a
    rigid translation gives 1.
    """
    o = 1 - axis
    low, high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    width = high[o] - low[o]
    if not width > 0:
        raise ValueError(f"the section's ends {low} and {high} have no width across axis {'xy'[axis]}")
    return float((high[o] + u_high[o] - low[o] - u_low[o]) / width)


def leader_gap(points_a, points_b):
    """The reference gap between two sets of leader sites and the axis it
    lies along: the larger of ``min(b) - max(a)`` and ``min(a) - max(b)``
    over both axes; ``(None, None)`` where the sets overlap on both axes."""
    a, b = np.asarray(points_a, dtype=float), np.asarray(points_b, dtype=float)
    best, along = None, None
    for ax in (0, 1):
        g = max(b[:, ax].min() - a[:, ax].max(), a[:, ax].min() - b[:, ax].max())
        if g > 0 and (best is None or g > best):
            best, along = float(g), ax
    return best, along


def nominal_strain(region_points, displacements):
    """The nominal strain of the leader motion, with its gap, or the reason
    there is none.

    `region_points` the reference positions of each leader region's sites
    (a list of (n_r, 2) arrays), `displacements` (n_regions, 2) their
    displacements at the compared state. Of the pairs of regions whose
    sites are apart on some axis, the one whose relative displacement is
    largest defines it: ``|d_i - d_j| / gap``, the gap between their sites
    along that axis (`leader_gap`). For a tensile test that is the pull
    over the free length between the grips' sites, for a shear test the
    nominal shear. Returns ``(strain, gap, None)`` or ``(None, None, reason)``.
    """
    d = np.asarray(displacements, dtype=float).reshape(-1, 2)
    if len(region_points) != len(d):
        raise ValueError(f"{len(region_points)} leader regions but {len(d)} displacements")
    best = None
    for i in range(len(d)):
        for j in range(i + 1, len(d)):
            if len(region_points[i]) == 0 or len(region_points[j]) == 0:
                continue
            gap, _ = leader_gap(region_points[i], region_points[j])
            if gap is None:
                continue
            rel = float(np.hypot(*(d[i] - d[j])))
            if best is None or rel > best[0]:
                best = (rel, gap)
    if best is None:
        why = ("one leader region: no second region to stretch against" if len(d) < 2
               else "no two leader regions lie apart, so no gap to stretch over")
        return None, None, why
    return best[0] / best[1], best[1], None


def fem_regime(fem_model: str, strain, case_name: str) -> tuple[str, str]:
    """``(regime, sentence)``: "finite strain" for a nonlinear FEM model;
    for linear FEM "small strain" at a nominal strain up to
    `SMALL_STRAIN_LIMIT`, "linearisation" beyond (the sentence names the
    neo-Hookean run), "unknown" without a nominal strain."""
    if fem_model != "linear":
        return "finite strain", f"{fem_model} FEM: the finite-strain reference"
    if strain is None:
        return "unknown", "no nominal strain to judge the small-strain range by"
    if strain <= SMALL_STRAIN_LIMIT:
        return "small strain", f"nominal strain {strain:.3g} within the small-strain limit {SMALL_STRAIN_LIMIT:g}"
    return "linearisation", (
        f"linear FEM is a linearisation here (nominal strain {strain:.3g} > {SMALL_STRAIN_LIMIT:g}); "
        f"the finite-strain reference is `pbd-vs-fem compare {case_name} --model neo-hookean`"
    )


def lateral_metrics(case, reference, positions, kind, leader_region, u_pbd, u_fem, fem_at, d_final,
                    axis: int = 0) -> dict:
    """The metrics.json entries of this module for one comparison.

    `reference`, `positions` (N, 2), `kind` (N,) and `leader_region` (N,)
    the PBD configuration compared; `u_pbd`, `u_fem` (M, 2) the followers'
    fields; `fem_at(points)` the FEM displacement (K, 2) at points;
    `d_final` (n_regions, 2) the leader displacements compared at.

    The neck is taken on the section through the gauge centre along the
    loading axis (``case.gauge``; x = 130.26 on astm_square). PBD: of the
    body sites (leaders included, frame excluded) within half a spacing of
    that line (`mid_span_column`: the column x = 130 there), the lowest and
    the highest across the axis; their deformed distance across the axis
    over their reference one. FEM: the two points where the line meets the
    shape's outline (``case.shape.polygon()``), displaced by the FEM field
    there; their deformed distance over their reference one. The reference
    widths differ by the lattice's inset from the boundary (on astm_square
    20 against 20.53).
    """
    ref = np.asarray(reference, dtype=float)
    pos = np.asarray(positions, dtype=float)
    kind = np.asarray(kind)
    region = np.asarray(leader_region)
    out = component_errors(u_pbd, u_fem, axis)

    g = case.gauge
    centre = 0.5 * ((g.xmin + g.xmax) if axis == 0 else (g.ymin + g.ymax))
    body = np.flatnonzero(kind != FRAME)
    col = body[mid_span_column(ref[body], centre, axis, float(case.lattice.a))]
    out["neck_section"] = float(centre)
    if len(col) >= 2 and ref[col[-1], 1 - axis] > ref[col[0], 1 - axis]:
        lo, hi = col[0], col[-1]
        out["neck_ratio_pbd"] = neck_ratio(ref[lo], ref[hi], pos[lo] - ref[lo], pos[hi] - ref[hi], axis)
    else:
        out["neck_ratio_pbd"] = None
        out["neck_ratio_note"] = f"the column at the gauge centre holds {len(col)} site(s) at one height"
    ends = section_ends(case.shape.polygon(), centre, axis)
    u_ends = np.asarray(fem_at(ends), dtype=float)
    out["neck_ratio_fem"] = neck_ratio(ends[0], ends[1], u_ends[0], u_ends[1], axis)

    leaders = [ref[(kind == LEADER) & (region == r)] for r in range(len(case.leaders))]
    strain, gap, why = nominal_strain(leaders, d_final)
    out["nominal_strain"] = strain
    out["nominal_gap"] = gap
    if why is not None:
        out["nominal_strain_note"] = why
    out["fem_regime"], out["fem_regime_note"] = fem_regime(case.fem.model, strain, case.name)
    return out
