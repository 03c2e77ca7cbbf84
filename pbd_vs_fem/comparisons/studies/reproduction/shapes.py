"""Shape measures: functions of a model and a configuration (or of a time
series) whose answers the tests fix by construction.

- `attached_followers`: followers still joined to a moving leader through
  intact bonds (connected components);
- `crack_front`: the spread (columns) and bulge (convex > 0, towards the
  pull) of the detached edge, from a quadratic fit;
- `peak_and_return`: a tracked site's peak displacement and how far it
  came back towards its initial position;
- `astm_asymmetry`: r = u_x(centre) / (pull / 2) (1: symmetric) and
  `thirds_strain`, the strain of the left, middle and right thirds;
- `neck_ratio` and `crossed_columns`: width at mid-length against the
  initial width, and columns whose sites changed order in y;
- `edge_departure`: the shear edge's largest distance from its chord;
- `first_break`: the step and place of the first broken bond, and
  `first_break_in_gauge`, whether it lies in the central (gauge) area;
- `follower_islands`: the followers' pieces (by intact bonds, or also
  parted by gaps), `pe1_asymmetry`: PE1 against its mirror image,
  `hesitation`: a time series' dwell at its peak, `closest_pair`: whether
  two particles share a spot.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ....case import Case
from ....pbd import FOLLOWER, LEADER, pe1

def moving_regions(case: Case) -> np.ndarray:
    """Indices of the leader regions whose program moves."""
    d = case.leader_displacements(case.loading_steps)
    return np.flatnonzero(np.hypot(d[:, 0], d[:, 1]) > 0)


def pieces(model, broken) -> np.ndarray:
    """Label (n_body,) of each body site's piece: connected components of
    the intact body-body bonds."""
    nb, nbh = model.n_body, model.neighbours
    rows, idx = np.asarray(nbh.rows, np.int64), np.asarray(nbh.indices, np.int64)
    ok = (idx < nb) & ~np.asarray(broken, bool)
    G = sp.csr_matrix((np.ones(int(ok.sum())), (rows[ok], idx[ok])), shape=(nb, nb))
    return connected_components(G, directed=False)[1]


def attached_sites(model, broken, regions=None) -> np.ndarray:
    """Followers (body indices) in a piece that holds a leader of a moving
    region (`regions`, default all moving ones)."""
    case = model.case
    regions = moving_regions(case) if regions is None else np.asarray(regions)
    lab = pieces(model, broken)
    lr = np.asarray(model.leader_region[: model.n_body])
    lead_labels = np.unique(lab[np.isin(lr, regions)])
    fol = np.asarray(model.kind[: model.n_body]) == FOLLOWER
    return np.flatnonzero(fol & np.isin(lab, lead_labels))


def attached_followers(model, broken, regions=None) -> int:
    """How many followers are still attached to a moving leader."""
    return int(len(attached_sites(model, broken, regions)))


def detached_sites(model, broken) -> np.ndarray:
    """Followers not attached to any moving leader."""
    fol = np.flatnonzero(np.asarray(model.kind[: model.n_body]) == FOLLOWER)
    return np.setdiff1d(fol, attached_sites(model, broken))


def _pull_axes(case: Case):
    d = case.leader_displacements(case.loading_steps)
    m = moving_regions(case)
    v = d[m[0]] if len(m) else np.array([1.0, 0.0])
    e = v / np.hypot(*v) if np.hypot(*v) > 0 else np.array([1.0, 0.0])
    return e, np.array([-e[1], e[0]])


def crack_front(model, positions, broken) -> tuple[float, float]:
    """Spread and bulge of the detached edge, in length units (the same for
    every lattice: the catalogue's lattice constant is 1).

    The detached edge is the set of followers not attached to a moving
    leader that lost a body-body bond. Along the pull direction e and the
    transverse t, the edge's current positions are fitted by a quadratic
    s(tau); bulge = s(mid) - (s(lo) + s(hi)) / 2 (> 0: the middle reaches
    further towards the pull, convex), spread = the range of the edge
    sites' reference s. Both nan where no body bond is broken.
    """
    nb, nbh = model.n_body, model.neighbours
    broken = np.asarray(broken, bool)
    bb = broken & (np.asarray(nbh.indices) < nb)
    if not bb.any():
        return float("nan"), float("nan")
    a = model.geometry.spacing
    lost = np.zeros(nb, bool)
    lost[np.asarray(nbh.rows)[bb]] = True
    edge = np.intersect1d(np.flatnonzero(lost), detached_sites(model, broken))
    if len(edge) < 3:
        return float("nan"), float("nan")
    e, t = _pull_axes(model.case)
    x = np.asarray(positions)[edge]
    s, tau = x @ e, x @ t
    s0 = np.asarray(model.reference)[edge] @ e
    # the piece's own edge: where a crack is ragged, keep the sites furthest towards the pull per row
    tau0 = np.round((np.asarray(model.reference)[edge] @ t) / (0.25 * a)).astype(np.int64)
    order = np.lexsort((-s0, tau0))
    first = np.ones(len(order), bool)
    first[1:] = tau0[order][1:] != tau0[order][:-1]
    sel = order[first]
    if len(sel) < 3:
        return float(np.ptp(s0)), float("nan")
    c = np.polyfit(tau[sel], s[sel], 2)
    lo, hi = tau[sel].min(), tau[sel].max()
    mid = 0.5 * (lo + hi)
    p = np.poly1d(c)
    bulge = p(mid) - 0.5 * (p(lo) + p(hi))
    return float(np.ptp(s0[sel])), float(bulge)


def peak_and_return(series, initial) -> tuple[float, int, float]:
    """Peak displacement of a tracked coordinate's time series (from
    `initial`), the index of the peak, and the return fraction
    (peak - final) / peak: 1 when it came back to its initial position,
    0 when it stayed at the peak."""
    u = np.asarray(series, float) - float(initial)
    i = int(np.argmax(np.abs(u)))
    peak = float(u[i])
    if peak == 0:
        return 0.0, i, float("nan")
    return peak, i, float((peak - u[-1]) / peak)


def reversals(series, start: int = 0, tol: float = 1e-6) -> int:
    """Changes of direction of a time series after index `start` (steps
    smaller than `tol` ignored): the 'complex movement before relaxation'."""
    d = np.diff(np.asarray(series, float)[start:])
    d = d[np.abs(d) > tol]
    return int(np.count_nonzero(np.sign(d[1:]) != np.sign(d[:-1])))


def _columns(model, sel):
    a = model.geometry.spacing
    x0 = np.asarray(model.reference)[sel, 0]
    return np.round(x0 / (0.25 * a)).astype(np.int64)


def _between_grips(model):
    """Followers, and the x-range between the two leader regions."""
    fol = np.flatnonzero(np.asarray(model.kind[: model.n_body]) == FOLLOWER)
    x0 = np.asarray(model.reference)[fol, 0]
    return fol, float(x0.min()), float(x0.max())


def astm_asymmetry(model, positions, pull: float) -> float:
    """r = u_x(centre) / (pull / 2): the mean u_x of the followers within
    one spacing of the mid-point between the grips, over half the pull.
    A relaxed symmetric bar gives 1; a bar strained only near the pulled
    grip gives less."""
    fol, xl, xr = _between_grips(model)
    a = model.geometry.spacing
    x0 = np.asarray(model.reference)[fol, 0]
    near = np.abs(x0 - 0.5 * (xl + xr)) <= a + 1e-9
    u = np.asarray(positions)[fol[near], 0] - x0[near]
    return float(u.mean() / (0.5 * pull))


def thirds_strain(model, positions) -> tuple[float, float, float]:
    """Mean strain u_x' of the left, middle and right thirds between the
    grips: the difference of the mean u_x of the columns nearest the
    thirds' ends over the distance between those columns."""
    fol, xl, xr = _between_grips(model)
    a = model.geometry.spacing
    x0 = np.asarray(model.reference)[fol, 0]
    u = np.asarray(positions)[fol, 0] - x0
    cuts = xl + (xr - xl) * np.arange(4) / 3.0
    ubar, xbar = [], []
    for c in cuts:
        near = np.abs(x0 - c) <= np.abs(x0 - c).min() + 1e-9  # the column nearest the cut
        ubar.append(u[near].mean())
        xbar.append(x0[near].mean())
    return tuple(float(v) for v in np.diff(ubar) / np.diff(xbar))


def neck_ratio(model, positions) -> float:
    """The narrowest neck: over the columns of followers (body sites of one
    reference x, leaders' columns left out), the smallest ratio of the
    column's current width (range of y) to its reference width."""
    nb = model.n_body
    ref = np.asarray(model.reference)[:nb]
    y = np.asarray(positions)[:nb, 1]
    col = _columns(model, np.arange(nb))
    lead_cols = np.unique(col[np.asarray(model.kind[:nb]) == LEADER])
    ok = ~np.isin(col, lead_cols)
    c, inv = np.unique(col[ok], return_inverse=True)
    lo0 = np.full(len(c), np.inf)
    hi0 = np.full(len(c), -np.inf)
    lo, hi = lo0.copy(), hi0.copy()
    np.minimum.at(lo0, inv, ref[ok, 1])
    np.maximum.at(hi0, inv, ref[ok, 1])
    np.minimum.at(lo, inv, y[ok])
    np.maximum.at(hi, inv, y[ok])
    w0 = hi0 - lo0
    good = w0 > 0
    return float(np.min((hi - lo)[good] / w0[good])) if good.any() else float("nan")


def axial_profile(model, positions, width: float = 5.0) -> np.ndarray:
    """Mean u_x of the body sites in bins `width` units long along x, from
    x = 0 (the point distribution along the bar; the same bins for every
    lattice on one specimen)."""
    nb = model.n_body
    ref = np.asarray(model.reference)[:nb]
    u = np.asarray(positions)[:nb, 0] - ref[:, 0]
    b = np.floor(np.maximum(ref[:, 0], 0.0) / width).astype(np.int64)
    n = np.bincount(b)
    return np.bincount(b, u) / np.maximum(n, 1)


def profile_distance(run_a, run_b, step: int) -> float:
    """RMS difference of two runs' axial profiles at `step` over the pull
    (two lattices on one specimen: the same bins)."""
    pa = axial_profile(run_a.model, run_a.at(step))
    pb = axial_profile(run_b.model, run_b.at(step))
    n = min(len(pa), len(pb))
    return float(np.sqrt(np.mean((pa[:n] - pb[:n]) ** 2)) / run_a.pull(step))


def crossed_columns(model, positions) -> int:
    """Columns (body sites of one reference x) in which some site passed
    another in y: the 'collapse of the points crossing the central line'."""
    nb = model.n_body
    col = _columns(model, np.arange(nb))
    ref = np.asarray(model.reference)[:nb]
    y = np.asarray(positions)[:nb, 1]
    order = np.lexsort((ref[:, 1], col))
    c, yy = col[order], y[order]
    same = c[1:] == c[:-1]
    bad = same & (np.diff(yy) < 0)
    return int(len(np.unique(c[1:][bad])))


def edge_departure(model, positions, side: str = "left") -> float:
    """The largest distance of a free edge (the body sites of the leftmost
    or rightmost column) from the straight line through its two end sites."""
    nb = model.n_body
    ref = np.asarray(model.reference)[:nb]
    a = model.geometry.spacing
    xe = ref[:, 0].min() if side == "left" else ref[:, 0].max()
    sel = np.flatnonzero(np.abs(ref[:, 0] - xe) <= 0.25 * a)
    sel = sel[np.argsort(ref[sel, 1])]
    p = np.asarray(positions)[sel]
    d = p[-1] - p[0]
    n = np.hypot(*d)
    if n == 0:
        return 0.0
    cross = (p[:, 0] - p[0, 0]) * d[1] - (p[:, 1] - p[0, 1]) * d[0]
    return float(np.abs(cross).max() / n)


def first_break(model, break_step) -> tuple[float, float]:
    """The step of the first broken bond (nan: none) and the mean height of
    those first bonds' mid-points relative to their column: -1 at the
    bottom edge, 0 on the centre line, +1 at the top edge."""
    bs = np.asarray(break_step)
    if not (bs >= 0).any():
        return float("nan"), float("nan")
    t = int(bs[bs >= 0].min())
    b = np.flatnonzero(bs == t)
    nbh = model.neighbours
    ref = np.asarray(model.reference)
    mid = 0.5 * (ref[np.asarray(nbh.rows)[b]] + ref[np.asarray(nbh.indices)[b]])
    body = ref[: model.n_body]
    a = model.geometry.spacing
    rel = []
    for m in mid:  # the first bonds are few
        col = np.abs(body[:, 0] - m[0]) <= a
        lo, hi = body[col, 1].min(), body[col, 1].max()
        rel.append((m[1] - 0.5 * (lo + hi)) / max(0.5 * (hi - lo), 1e-12))
    return float(t), float(np.mean(rel))


def first_break_in_gauge(model, break_step) -> float:
    """The share of the first broken bonds (those of the first step any
    bond broke) whose mid-points lie in the case's gauge section (nan: no
    bond broke): 0 where the specimen first breaks outside its central area."""
    bs = np.asarray(break_step)
    if not (bs >= 0).any():
        return float("nan")
    b = np.flatnonzero(bs == bs[bs >= 0].min())
    nbh, ref = model.neighbours, np.asarray(model.reference)
    mid = 0.5 * (ref[np.asarray(nbh.rows)[b]] + ref[np.asarray(nbh.indices)[b]])
    return float(np.mean(model.case.gauge.contains(mid)))


def crack_duration(break_step, model) -> float:
    """Steps from the first to the last body-body bond break (nan: none)."""
    bs = np.asarray(break_step)[np.asarray(model.neighbours.indices) < model.n_body]
    bs = bs[bs >= 0]
    return float(bs.max() - bs.min()) if len(bs) else float("nan")


def pe2_near_leaders(model, before, now) -> float:
    """Mean PE2 of the followers within two spacings of a moving leader
    over the mean PE2 of all followers (> 1: larger near the leaders)."""
    nb = model.n_body
    ref = np.asarray(model.reference)[:nb]
    fol = np.flatnonzero(np.asarray(model.kind[:nb]) == FOLLOWER)
    lead = np.flatnonzero(np.isin(np.asarray(model.leader_region[:nb]), moving_regions(model.case)))
    d, _ = cKDTree(ref[lead]).query(ref[fol])
    pe2 = np.hypot(*(np.asarray(now)[fol] - np.asarray(before)[fol]).T)
    near = d <= 2 * model.geometry.spacing + 1e-9
    m = pe2.mean()
    return float(pe2[near].mean() / m) if m > 0 and near.any() else float("nan")


def pe1_peak_place(model, positions, broken) -> float:
    """Where the largest PE1 of the followers lies along the pull, as a
    fraction of the body's length from the end away from the moving leaders
    (1: at the moving leaders)."""
    nb = model.n_body
    fol = np.flatnonzero(np.asarray(model.kind[:nb]) == FOLLOWER)
    e, _ = _pull_axes(model.case)
    s = np.asarray(model.reference)[:nb] @ e
    p = pe1(model, np.asarray(positions), np.asarray(broken, bool))[:nb]
    j = fol[int(np.argmax(p[fol]))]
    return float((s[j] - s.min()) / np.ptp(s))


def front_bulge(model, positions, pull: float, tol: float = 1e-3) -> float:
    """Convexity of the propagation front of the deformation, in length units:
    per row, the site furthest from the moving grip that moved more than
    `tol` of the pull; bulge of a quadratic fit of those (> 0: the middle
    is ahead)."""
    nb = model.n_body
    ref = np.asarray(model.reference)[:nb]
    a = model.geometry.spacing
    moved = np.hypot(*(np.asarray(positions)[:nb] - ref).T) > tol * pull
    fol = np.asarray(model.kind[:nb]) == FOLLOWER
    sel = np.flatnonzero(moved & fol)
    if len(sel) < 3:
        return float("nan")
    e, t = _pull_axes(model.case)
    s, tau = ref[sel] @ e, ref[sel] @ t
    row = np.round(tau / (0.25 * a)).astype(np.int64)
    order = np.lexsort((s, row))  # per row the smallest s: furthest from the pulled grip
    first = np.ones(len(order), bool)
    first[1:] = row[order][1:] != row[order][:-1]
    k = order[first]
    if len(k) < 3:
        return float("nan")
    p = np.poly1d(np.polyfit(tau[k], s[k], 2))
    lo, hi = tau[k].min(), tau[k].max()
    # ahead = further from the pulled grip = smaller s
    return float(0.5 * (p(lo) + p(hi)) - p(0.5 * (lo + hi)))



def thirds_spread(model, positions) -> float:
    """The spread of `thirds_strain` over its mean magnitude (0: equally spaced)."""
    e = np.asarray(thirds_strain(model, positions))
    m = np.abs(e).mean()
    return float(np.ptp(e) / m) if m > 0 else float("nan")


def follower_islands(model, broken, positions=None, stretch=None) -> int:
    """Islands of followers: connected components of the graph of the
    followers joined by their intact bonds (leaders and frame left out),
    Figs. 26-27's "the points cluster to create islands". With `stretch`,
    a bond also parts where its stretch (current over reference length, in
    `positions`) exceeds `stretch` times the followers' median stretch:
    islands seen in the current configuration, apart by gaps wider than
    the body's own elongation.""" 
    nb, nbh = model.n_body, model.neighbours
    rows, idx = np.asarray(nbh.rows, np.int64), np.asarray(nbh.indices, np.int64)
    kind = np.asarray(model.kind)
    ok = (idx < nb) & ~np.asarray(broken, bool)
    ok &= (kind[rows] == FOLLOWER) & (kind[np.minimum(idx, len(kind) - 1)] == FOLLOWER)
    if stretch is not None:
        ref, x = np.asarray(model.reference), np.asarray(positions)
        ratio = np.hypot(*(x[idx] - x[rows]).T) / np.hypot(*(ref[idx] - ref[rows]).T)
        ok &= ratio <= stretch * np.median(ratio[ok])
    fol = np.flatnonzero(kind[:nb] == FOLLOWER)
    pos = np.full(nb, -1, np.int64)
    pos[fol] = np.arange(len(fol))
    G = sp.csr_matrix((np.ones(int(ok.sum())), (pos[rows[ok]], pos[idx[ok]])), shape=(len(fol), len(fol)))
    return int(connected_components(G, directed=False)[0]) if len(fol) else 0


#: The symmetries `pe1_asymmetry` compares PE1 under, as maps of the
#: reference positions about the body's centre c.
SYMMETRIES = {
    "vertical axis": lambda r, c: np.c_[2 * c[0] - r[:, 0], r[:, 1]],
    "horizontal axis": lambda r, c: np.c_[r[:, 0], 2 * c[1] - r[:, 1]],
    "centre": lambda r, c: 2 * c - r,
}


def pe1_asymmetry(model, positions, broken, about: str = "vertical axis") -> float:
    """How far the followers' PE1 is from symmetric under the reflection
    (or half-turn) `about` the body's centre: sum |p - p'| / sum (p + p')
    over the followers whose image is a follower (0: symmetric; 1: the
    pseudo-energy all on one side). nan where no PE1 or no image."""
    if about not in SYMMETRIES:
        raise ValueError(f"symmetry {about!r}; accepted: {', '.join(SYMMETRIES)}")
    nb = model.n_body
    ref = np.asarray(model.reference)[:nb]
    fol = np.flatnonzero(np.asarray(model.kind[:nb]) == FOLLOWER)
    c = 0.5 * (ref.min(axis=0) + ref.max(axis=0))
    d, j = cKDTree(ref[fol]).query(SYMMETRIES[about](ref[fol], c))
    has = d <= 0.25 * model.geometry.spacing
    p = pe1(model, np.asarray(positions), np.asarray(broken, bool))[fol]
    a, b = p[has], p[j[has]]
    tot = float((a + b).sum())
    return float(np.abs(a - b).sum() / tot) if tot > 0 else float("nan")


def hesitation(series, initial) -> float:
    """Steps a time series dwells at its peak: the longest run of
    consecutive steps around the peak (from `initial`) that stay within
    half a mean rising step (peak / steps to the peak) of it, Fig. 11's
    "hesitation area close to the peak of the curve". A sharp peak gives
    1. nan where the series peaks at its last step (no peak within
    the run) or never moves."""
    u = np.asarray(series, float) - float(initial)
    k = int(np.argmax(np.abs(u)))
    if k == 0 or k == len(u) - 1 or u[k] == 0:
        return float("nan")
    near = np.abs(u - u[k]) < 0.5 * abs(u[k]) / k
    lo = k - int(np.argmin(near[k::-1])) if not near[: k + 1].all() else -1
    hi = k + int(np.argmin(near[k:])) if not near[k:].all() else len(u)
    return float(hi - lo - 1)


def closest_pair(model, positions) -> float:
    """The smallest distance between two body sites, in lattice spacings
    (0: two particles interpenetrate, on one spot)."""
    x = np.asarray(positions)[: model.n_body]
    d, _ = cKDTree(x).query(x, k=2)
    return float(d[:, 1].min() / model.geometry.spacing)
