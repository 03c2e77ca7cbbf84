"""Reproducing the paper's figures: its claims as data, shape measures, and
the readings of the paper tried against all of them.

Every catalogue case states what the paper says its figure shows, as
`Claim` rows: the quoted sentence, the figure, the measures and the
condition on each that would reproduce it. A *reading* is a hypothesis
about the paper's tool (docs/model.md, "Readings of the paper"): a set of
case options applied to every case at once, never a per-case knob.
`reproduce` runs the catalogue under each reading, evaluates every claim
and writes ``reproduction.csv`` (case, reading, figure, claim, measure,
value, verdict), ``reproduction.md`` and ``reproduction.html``.

Shape measures (each a function of a model and a configuration, or of a
trajectory, with the answer fixed by construction in the tests):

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
- `first_break`: the step and place of the first broken bond.
"""

from __future__ import annotations

import dataclasses
import html
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..case import Case
from ..figures import thumbnail_dpi
from . import engines

#: Verdicts, best first.
VERDICTS = ("reproduced", "partly", "not")
#: Columns of reproduction.csv, in order.
CSV_COLUMNS = ("case", "reading", "figure", "claim", "measure", "value", "verdict")


# ------------------------------------------------------------ readings ---
#: The reading sets tried: the default and one alternative per option.
#: Keys are ``section.field`` of the case (`apply_reading`).
READINGS: dict[str, dict] = {
    "default": {},
    "frame static": {"frame.rule": "static"},
    "frame follows followers": {"frame.rule": "follower"},
    "fictitious reference": {"fracture.fictitious": "reference"},
    "distance squared": {"fracture.distance": "squared"},
    "distance manhattan": {"fracture.distance": "manhattan"},
    "tie -x": {"neighbours.tie": "-x"},
    "leader bonds kept": {"fracture.leader_bonds": False},
    "frame static + fictitious reference": {"frame.rule": "static", "fracture.fictitious": "reference"},
}
_READING_KEYS = {
    "frame.rule": ("frame", "rule"),
    "fracture.fictitious": ("fracture", "fictitious"),
    "fracture.distance": ("fracture", "distance"),
    "neighbours.tie": ("neighbours", "tie"),
    "fracture.leader_bonds": ("fracture", "leader_bonds"),
}


def parse_reading(spec: str) -> tuple[str, dict]:
    """A reading by name (`READINGS`) or as ``key=value,key=value`` with
    keys among `_READING_KEYS` (``true``/``false`` for leader_bonds)."""
    if spec in READINGS:
        return spec, dict(READINGS[spec])
    out = {}
    for part in spec.split(","):
        key, eq, value = part.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or key not in _READING_KEYS:
            raise ValueError(
                f"unknown reading {spec!r}; accepted: one of {', '.join(repr(r) for r in READINGS)} "
                f"or key=value pairs with keys {', '.join(_READING_KEYS)}"
            )
        if key == "fracture.leader_bonds":
            if value not in ("true", "false"):
                raise ValueError(f"reading {key} = {value!r}; accepted: true, false")
            value = value == "true"
        out[key] = value
    apply_reading(_PROBE, out)  # validates the values
    return spec, out


def apply_reading(case: Case, reading: dict) -> Case:
    """`case` under `reading` (a dict of `_READING_KEYS`); fracture options
    leave a case without fracture as it is."""
    for key in reading:
        if key not in _READING_KEYS:
            raise ValueError(f"unknown reading key {key!r}; accepted: {', '.join(_READING_KEYS)}")
    groups: dict[str, dict] = {}
    for key, value in reading.items():
        sec, fld = _READING_KEYS[key]
        groups.setdefault(sec, {})[fld] = value
    kw = {}
    for sec, fields in groups.items():
        cur = getattr(case, sec)
        if cur is None:
            continue  # no fracture: its readings do not apply
        kw[sec] = dataclasses.replace(cur, **fields)
    return dataclasses.replace(case, **kw) if kw else case


def effective_reading(case: Case, reading: dict) -> tuple:
    """The part of `reading` that changes `case`'s model (a hashable key):
    fracture options drop out without fracture, the tie rule where k cuts
    no shell, the frame rule where there is no frame site."""
    from ..pbd import lattice as lat

    keep = []
    for key, value in sorted(reading.items()):
        sec, fld = _READING_KEYS[key]
        cur = getattr(case, sec)
        if cur is None or getattr(cur, fld) == value:
            continue
        if key == "neighbours.tie":
            g = lat.geometry(case.lattice)
            a = lat.neighbour_offsets(g, case.k, case.neighbours.second_shell, case.neighbours.tie)
            b = lat.neighbour_offsets(g, case.k, case.neighbours.second_shell, value)
            same = all(
                {tuple(r) for r in x} == {tuple(r) for r in y}
                for xs, ys in ((a.first, b.first), (a.second, b.second)) for x, y in zip(xs, ys)
            )
            if same:
                continue
        keep.append((key, value))
    return tuple(keep)


# ------------------------------------------------------------- runs ---
@dataclass(frozen=True, eq=False)
class Run:
    """What the measures read of one case run under one reading.

    Attributes
    ----------
    case, model : the case (reading applied) and its PBD model
    positions : {step: (N, 2)} at the kept steps (each figure step and the
        step before it, claim steps, the last step)
    break_step : (nnz,) the step each bond broke at, -1 intact
    tracked : (T + 1, n_tracked, 2) positions of the case's tracked sites at every step
    last : the last step run
    seconds : wall time of the stepping
    finite : whether every kept state was finite
    """

    case: Case
    model: object
    positions: dict
    break_step: np.ndarray
    tracked: np.ndarray
    last: int
    seconds: float
    finite: bool = True

    def broken_at(self, step: int) -> np.ndarray:
        return (self.break_step >= 0) & (self.break_step <= int(step))

    def at(self, step: int) -> np.ndarray:
        s = self.last if step in (-1, None) else int(step)
        if s not in self.positions:
            raise ValueError(f"step {s} of case {self.case.name!r} was not kept; kept: {sorted(self.positions)}")
        return self.positions[s]

    def pull(self, step: int) -> float:
        """The largest leader displacement magnitude at `step`."""
        d = self.case.leader_displacements(self.last if step in (-1, None) else step)
        return float(np.max(np.hypot(d[:, 0], d[:, 1])))


def simulate(case: Case, until: int, keep=()) -> Run:
    """Run `case` for `until` steps keeping the positions at `keep` (and
    the step before each, for PE2), the tracked sites at every step and
    each bond's break step."""
    P = engines.pbd()
    model = P.build_model(case)
    eng = P.Engine(model)
    ref = model.reference
    keepset = {int(s) for s in keep if 0 <= s <= until} | {until}
    keepset |= {s - 1 for s in keepset if s > 0}
    u = np.zeros((2, model.n_sites))
    out = np.empty_like(u)
    idx = np.asarray(model.tracked_indices, dtype=np.int64)
    tracked = np.empty((until + 1, len(idx), 2))
    tracked[0] = ref[idx]
    positions = {0: ref.copy()}
    finite = True
    t0 = time.perf_counter()
    with np.errstate(over="ignore", invalid="ignore"):
        for t in range(1, until + 1):
            eng.advance(u, out, t)
            tracked[t] = ref[idx] + out[:, idx].T
            if t in keepset:
                x = ref + out.T
                finite &= bool(np.isfinite(x).all())
                positions[t] = x
            u, out = out, u
    return Run(case, model, positions, eng.break_step.copy(), tracked, until, time.perf_counter() - t0, finite)


# ---------------------------------------------------------- measures ---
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
    from ..pbd.model import FOLLOWER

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
    from ..pbd.model import FOLLOWER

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
    from ..pbd.model import FOLLOWER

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
    from ..pbd.model import LEADER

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


def crack_duration(break_step, model) -> float:
    """Steps from the first to the last body-body bond break (nan: none)."""
    bs = np.asarray(break_step)[np.asarray(model.neighbours.indices) < model.n_body]
    bs = bs[bs >= 0]
    return float(bs.max() - bs.min()) if len(bs) else float("nan")


def pe2_near_leaders(model, before, now) -> float:
    """Mean PE2 of the followers within two spacings of a moving leader
    over the mean PE2 of all followers (> 1: larger near the leaders)."""
    from ..pbd.model import FOLLOWER

    nb = model.n_body
    ref = np.asarray(model.reference)[:nb]
    fol = np.flatnonzero(np.asarray(model.kind[:nb]) == FOLLOWER)
    lead = np.flatnonzero(np.isin(np.asarray(model.leader_region[:nb]), moving_regions(model.case)))
    from scipy.spatial import cKDTree

    d, _ = cKDTree(ref[lead]).query(ref[fol])
    pe2 = np.hypot(*(np.asarray(now)[fol] - np.asarray(before)[fol]).T)
    near = d <= 2 * model.geometry.spacing + 1e-9
    m = pe2.mean()
    return float(pe2[near].mean() / m) if m > 0 and near.any() else float("nan")


def pe1_peak_place(model, positions, broken) -> float:
    """Where the largest PE1 of the followers lies along the pull, as a
    fraction of the body's length from the end away from the moving leaders
    (1: at the moving leaders)."""
    from ..pbd.energy import pe1
    from ..pbd.model import FOLLOWER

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
    from ..pbd.model import FOLLOWER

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


# -------------------------------------------------- measures by name ---
def _tracked_index(run: Run, label: str) -> int:
    labels = [t.label for t in run.case.tracked]
    if label not in labels:
        raise ValueError(f"case {run.case.name!r} tracks no site {label!r}; accepted: {', '.join(labels)}")
    return labels.index(label)


def _m_broken(run, step):
    """Broken body-body bonds (unordered pairs): the sample's own cracks,
    not bonds to the frame."""
    nbh = run.model.neighbours
    b = run.broken_at(step) & (np.asarray(nbh.indices) < run.model.n_body)
    return float(np.unique(nbh.pair[b]).size)


def _m_attached(run, step):
    return float(attached_followers(run.model, run.broken_at(step)))


def _m_attached_fraction(run, step):
    from ..pbd.model import FOLLOWER

    n = int(np.count_nonzero(np.asarray(run.model.kind) == FOLLOWER))
    return _m_attached(run, step) / n


def _m_attached_offset(run, step):
    """|y0 - y_c| of the attached followers, largest, in spacings (nan: none)."""
    s = attached_sites(run.model, run.broken_at(step))
    if not len(s):
        return float("nan")
    ref = np.asarray(run.model.reference)[: run.model.n_body]
    yc = 0.5 * (ref[:, 1].min() + ref[:, 1].max())
    return float(np.abs(ref[s, 1] - yc).max() / run.model.geometry.spacing)


def _m_detached_u(run, step):
    s = detached_sites(run.model, run.broken_at(step))
    if not len(s):
        return float("nan")
    x = run.at(step)
    u = np.hypot(*(x[s] - np.asarray(run.model.reference)[s]).T)
    return float(u.mean() / run.pull(step))


def _m_bulge(run, step):
    return crack_front(run.model, run.at(step), run.broken_at(step))[1]


def _m_spread(run, step):
    return crack_front(run.model, run.at(step), run.broken_at(step))[0]


def _comp(run):
    """The coordinate a tracked site's figure plots: y for the Poisson rule, x otherwise."""
    return 1 if run.case.rule.name == "poisson" else 0


def _m_return(run, step, label):
    i = _tracked_index(run, label)
    c = _comp(run)
    s = run.last if step in (-1, None) else step
    series = run.tracked[: s + 1, i, c]
    return peak_and_return(series, series[0])[2]


def _m_reversals(run, step, label):
    i = _tracked_index(run, label)
    c = _comp(run)
    s = run.last if step in (-1, None) else step
    series = run.tracked[: s + 1, i, c]
    _, k, _ = peak_and_return(series, series[0])
    return float(reversals(series, k, tol=1e-3 * run.model.geometry.spacing))


def _m_dy(run, step, label):
    i = _tracked_index(run, label)
    s = run.last if step in (-1, None) else step
    return float(run.tracked[s, i, 1] - run.tracked[0, i, 1])


def _m_excursion(run, step, label):
    i = _tracked_index(run, label)
    s = run.last if step in (-1, None) else step
    return float(np.abs(run.tracked[: s + 1, i, 1] - run.tracked[0, i, 1]).max())


def _m_first_move(run, step, label):
    i = _tracked_index(run, label)
    d = np.hypot(*(run.tracked[:, i] - run.tracked[0, i]).T)
    k = np.flatnonzero(d > 1e-12)
    return float(k[0]) if len(k) else float("nan")


def _m_tracked_cross(run, step, a, b):
    """1 if tracked site `a` (below) ends up above `b` at some step."""
    i, j = _tracked_index(run, a), _tracked_index(run, b)
    s = run.last if step in (-1, None) else step
    return float((run.tracked[: s + 1, i, 1] > run.tracked[: s + 1, j, 1]).any())


MEASURES: dict[str, Callable] = {
    "broken": _m_broken,
    "attached": _m_attached,
    "attached_fraction": _m_attached_fraction,
    "attached_offset": _m_attached_offset,
    "detached_u": _m_detached_u,
    "bulge": _m_bulge,
    "spread": _m_spread,
    "return": _m_return,
    "reversals": _m_reversals,
    "dy": _m_dy,
    "excursion": _m_excursion,
    "first_move": _m_first_move,
    "tracked_cross": _m_tracked_cross,
    "edge_departure": lambda run, step: edge_departure(run.model, run.at(step)) / run.pull(step),
    "pe2_near_leaders": lambda run, step: pe2_near_leaders(run.model, run.at(step - 1), run.at(step)),
    "pe1_peak_place": lambda run, step: pe1_peak_place(run.model, run.at(step), run.broken_at(step)),
    "r": lambda run, step: astm_asymmetry(run.model, run.at(step), run.pull(step)),
    "asym": lambda run, step: abs(astm_asymmetry(run.model, run.at(step), run.pull(step)) - 1.0),
    "thirds_spread": lambda run, step: _thirds_spread(run.model, run.at(step)),
    "neck": lambda run, step: neck_ratio(run.model, run.at(step)),
    "axial_profile": lambda run, step: float(np.abs(axial_profile(run.model, run.at(step))).mean() / run.pull(step)),
    "crossed_columns": lambda run, step: float(crossed_columns(run.model, run.at(step))),
    "front_bulge": lambda run, step: front_bulge(run.model, run.at(step), run.pull(step)),
    "first_break_step": lambda run, step: first_break(run.model, run.break_step)[0],
    "first_break_height": lambda run, step: first_break(run.model, run.break_step)[1],
    "crack_duration": lambda run, step: crack_duration(run.break_step, run.model),
}


def _thirds_spread(model, positions) -> float:
    e = np.asarray(thirds_strain(model, positions))
    m = np.abs(e).mean()
    return float(np.ptp(e) / m) if m > 0 else float("nan")


# ------------------------------------------------------------ claims ---
@dataclass(frozen=True)
class M:
    """A measure, named in `MEASURES`, at a step (-1: the run's last),
    with keyword arguments (a tracked site's label)."""

    name: str
    step: int = -1
    args: tuple = ()

    def label(self) -> str:
        a = ",".join(str(v) for _, v in self.args)
        at = "end" if self.step == -1 else str(self.step)
        return f"{self.name}({a})@{at}" if a else f"{self.name}@{at}"

    def of(self, run: Run) -> float:
        if not run.finite:
            return float("nan")
        try:
            return float(MEASURES[self.name](run, self.step, **dict(self.args)))
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            return float("nan")


@dataclass(frozen=True)
class Cond:
    """`measure` `op` `value`.

    With `change_from` (a step), the measure's relative change from that
    step is compared instead. With `versus` (a case name) the other case's
    same measure under the same reading, o, enters as `compare` says:
    "ratio" compares v with value * o, "relative" |v - o| / |o| with value,
    "difference" |v - o| with value.
    """

    measure: M
    op: str
    value: float = 0.0
    versus: Optional[str] = None
    change_from: Optional[int] = None
    compare: str = "ratio"
    premise: bool = False

    def text(self) -> str:
        lhs = self.measure.label()
        if self.change_from is not None:
            lhs = f"|change of {lhs} from step {self.change_from}| / |value|"
        if self.versus is None:
            return f"{lhs} {self.op} {self.value:g}"
        if self.compare == "ratio":
            rhs = self.versus if self.value == 1 else f"{self.value:g} × {self.versus}"
            return f"{lhs} {self.op} {rhs}"
        if self.compare == "profile":
            return f"RMS(axial u_x profile − {self.versus}'s)@{self.measure.step} / pull {self.op} {self.value:g}"
        if self.compare == "relative":
            return f"|{lhs} − {self.versus}'s| / |{self.versus}'s| {self.op} {self.value:g}"
        return f"|{lhs} − {self.versus}'s| {self.op} {self.value:g}"


_OPS = {
    "<": lambda a, b: a < b,
    ">": lambda a, b: a > b,
    ">=": lambda a, b: a >= b,
    "<=": lambda a, b: a <= b,
    "==": lambda a, b: a == b,
    "!=": lambda a, b: a != b,
    "|d|<": lambda a, b: abs(a) < b,
}


@dataclass(frozen=True)
class Claim:
    """What the paper says a figure shows: the quoted sentence, the figure
    and the conditions that reproduce it (all: reproduced, some: partly)."""

    figure: str
    quote: str
    conditions: tuple[Cond, ...]


def _c(name, op, value=0.0, step=-1, versus=None, change_from=None, compare="ratio", **args):
    # "some bond broke" is the premise of a claim about a crack
    premise = name == "broken"
    return Cond(M(name, step, tuple(sorted(args.items()))), op, value, versus, change_from, compare, premise)


#: The paper's claims, by catalogue case. Conditions read the words once
#: (e.g. "non linear": more than 2 % of the pull off straight; "small
#: convexity": a bulge over 0.1 length unit, a tenth of the lattice
#: constant; "pronounced": over 1).
CLAIMS: dict[str, tuple[Claim, ...]] = {
    "shear_square": (
        Claim("Fig. 2", "Lateral deformation are non linear",
              (_c("edge_departure", ">", 0.02, step=100),)),
        Claim("Fig. 2", "differences are larger close to the leaders",
              (_c("pe2_near_leaders", ">", 1.0, step=45),)),
    ),
    "shear_honeycomb": (
        Claim("Fig. 3", "A more marked lateral deformation curve can be seen if we use a honey comb lattice",
              (_c("edge_departure", ">", 1.0, step=100, versus="shear_square"),)),
        Claim("Fig. 3", "PE2 contour plot shows that differences between contiguous configurations are larger close to the leaders",
              (_c("pe2_near_leaders", ">", 1.0, step=45),)),
    ),
    "shear_square_poisson": (
        Claim("Figs. 4-6", "the y coordinate of points above this axis decrease, with shear, while below they are increased",
              (_c("dy", "<", 0.0, step=100, label="j=133"), _c("dy", ">", 0.0, step=100, label="j=4"))),
        Claim("Fig. 6", "Note the delay reaction time",
              (_c("first_move", ">", 1.0, label="j=133"),)),
    ),
    "shear_square_poisson_2g": (
        Claim("Fig. 8", "a smaller excursion of the Y coordinate can be evaluated than before",
              (_c("excursion", "<", 1.0, step=100, label="j=133", versus="shear_square_poisson"),)),
    ),
    "shear_square_fracture": (
        Claim("Fig. 9", "the leaders bring with them some of the followers",
              (_c("broken", ">", 0, step=114), _c("attached", ">=", 1, step=114),
               _c("attached_fraction", "<", 0.5, step=114))),
        Claim("Fig. 9", "After the fracture the particles return back to their equilibrium position",
              (_c("broken", ">", 0, step=114), _c("detached_u", "<", 0.1, step=114))),
    ),
    "tensile_square_fracture": (
        Claim("Figs. 10-11", "if no followers remain attached to the leaders they return to their initial position",
              (_c("broken", ">", 0, step=100), _c("attached", "==", 0, step=100),
               _c("return", ">", 0.9, label="j=109"))),
        Claim("Figs. 10, 18", "the small convexity of the fracture line (of the square lattice)",
              (_c("broken", ">", 0, step=100), _c("bulge", ">", 0.1, step=100))),
        Claim("Fig. 10", "before fracture ... Higher stress areas are close to the leaders",
              (_c("pe1_peak_place", ">", 0.75, step=36),)),
    ),
    "tensile_rect_centred_2g_fracture": (
        Claim("Fig. 12", "Only the central point remains attached to the leaders",
              (_c("broken", ">", 0, step=63), _c("attached", "==", 1, step=63),
               _c("attached_offset", "<=", 0.5, step=63))),
        Claim("Fig. 13", "after the fracture they return to the original position but there is a transient period",
              (_c("return", ">", 0.9, label="j=214"), _c("reversals", ">=", 1, label="j=214"))),
    ),
    "tensile_rect_centred_cn5_fracture": (
        Claim("Fig. 14", "much more fluid, allowing detachment of a larger number of particles, as we can see on the right side",
              (_c("broken", ">", 0, step=63),
               _c("attached", ">", 1.0, step=63, versus="tensile_rect_centred_2g_fracture"))),
    ),
    "tensile_hexagonal_fracture": (
        Claim("Fig. 15", "a different number of detached followers that remain close to the leaders",
              (_c("broken", ">", 0, step=80), _c("attached", ">=", 1, step=80),
               _c("attached", "!=", 1.0, step=80, versus="tensile_rect_centred_cn5_fracture"))),
    ),
    "tensile_oblique_fracture": (
        Claim("Fig. 17", "a fracture starting from the bottom where the attraction of the leaders is lower",
              (_c("broken", ">", 0, step=200), _c("first_break_height", "<", 0.0))),
        Claim("Fig. 17", "It seems to rip a piece of paper",
              (_c("broken", ">", 0), _c("crack_duration", ">=", 10))),
    ),
    "tensile_honeycomb_fracture": (
        Claim("Fig. 18", "a very brittle fracture, quite similar to the square lattice but without the small convexity",
              (_c("broken", ">", 0, step=54), _c("bulge", "|d|<", 0.1, step=54))),
    ),
    "tensile_honeycomb_2g_fracture": (
        Claim("Fig. 19", "the second gradient shows a very pronounced convexity",
              (_c("broken", ">", 0, step=54), _c("bulge", ">", 1.0, step=54),
               _c("bulge", ">", 1.0, step=54, versus="tensile_honeycomb_fracture"))),
    ),
    "astm_square": (
        Claim("Fig. 20", "the sample does not reach a symmetric final configuration ... 10000 time relaxation steps without modification",
              (_c("r", "<", 0.5, step=2500), _c("r", "<", 0.05, step=10150, change_from=2500))),
    ),
    "astm_square_rectangle": (
        Claim("Fig. 21", "if we use a rectangular shape sample it does (the points are equally spaced)",
              (_c("asym", "<", 0.05, step=2500), _c("thirds_spread", "<", 0.1, step=2500))),
    ),
    "astm_square_2g": (
        Claim("Fig. 22", "final configuration is more similar to a symmetric one, in second gradient case",
              (_c("asym", "<", 1.0, step=2500, versus="astm_square"),)),
    ),
    "astm_rect_centred": (
        Claim("Fig. 23", "little quantitative differences in point distribution ... during the classical elongation",
              (_c("axial_profile", "<", 0.05, step=160, versus="astm_square", compare="profile"),)),
        Claim("Fig. 23", "differences ... in the convexity of the propagation front of the deformation (Figure20 and Figure23)",
              (_c("front_bulge", ">", 0.5, step=40, versus="astm_square", compare="difference"),)),
    ),
    "astm_rect_centred_cn5": (
        Claim("Fig. 24", "little quantitative differences in point distribution ... during the classical elongation",
              (_c("axial_profile", "<", 0.05, step=160, versus="astm_square", compare="profile"),)),
    ),
    "astm_honeycomb": (
        Claim("Fig. 25", "little quantitative differences in point distribution ... during the classical elongation",
              (_c("axial_profile", "<", 0.05, step=160, versus="astm_square", compare="profile"),)),
    ),
    "astm_square_poisson": (
        Claim("Fig. 26", "it is possible to see lateral contraction",
              (_c("neck", "<", 0.98, step=2500),)),
    ),
    "astm_square_poisson_2g": (
        Claim("Fig. 27", "(lateral contraction, second gradient)",
              (_c("neck", "<", 0.98, step=2500),)),
    ),
    "astm_rect_centred_cn5_poisson": (
        Claim("Figs. 28-29", "the collapse of the points occurs crossing the central line ... The cross each other",
              (_c("crossed_columns", ">=", 1, step=160), _c("tracked_cross", "==", 1, step=2500, a="j=344", b="j=354"))),
    ),
    "astm_rect_centred_cn5_fracture": (
        Claim("Fig. 30", "the fracture occurs at the top of the profile and not in the central area",
              (_c("broken", ">", 0), _c("first_break_height", ">", 0.5))),
    ),
}
#: Claims of the text that no measure here encodes (said in the report).
NOT_ENCODED = (
    "Fig. 9: 'Pseudoenergy has symmetric behavior'",
    "Fig. 11: 'the hesitation area close to the peak of the curve'",
    "Fig. 26-27: 'the points cluster to create islands' (and its absence in second gradient)",
    "Fig. 28: 'We can obtain also auxetic behavior ... but not interpenetration'",
)


def claim_steps(name: str) -> set:
    """Every step the claims of case `name` read (-1: the last)."""
    out = set()
    for cl in CLAIMS.get(name, ()):
        for c in cl.conditions:
            out.add(c.measure.step)
            if c.change_from is not None:
                out.add(c.change_from)
    return out


def run_length(case: Case) -> int:
    steps = [s for s in claim_steps(case.name) if s >= 0]
    return max([case.steps] + steps)


def references(names) -> list[str]:
    """`names` and every case their claims compare with, in catalogue order."""
    from ..catalogue import CASES

    want = set(names)
    grow = True
    while grow:
        grow = False
        for n in list(want):
            for cl in CLAIMS.get(n, ()):
                for c in cl.conditions:
                    if c.versus and c.versus not in want:
                        want.add(c.versus)
                        grow = True
    return [n for n in CASES if n in want] + [n for n in names if n not in CASES]


@dataclass(frozen=True)
class Verdict:
    case: str
    reading: str
    claim: Claim
    values: tuple[float, ...]
    holds: tuple[bool, ...]

    @property
    def verdict(self) -> str:
        """All conditions hold: reproduced; a premise fails ("some bond
        broke" for a claim about a crack) or none holds: not; else partly."""
        n = sum(self.holds)
        if any(c.premise and not h for c, h in zip(self.claim.conditions, self.holds)):
            return "not"
        return "reproduced" if n == len(self.holds) else ("partly" if n else "not")


def _evaluate(cond: Cond, run: Run, runs_same_reading: dict) -> tuple[float, bool]:
    v = cond.measure.of(run)
    ref = cond.value
    if cond.change_from is not None:
        v0 = dataclasses.replace(cond.measure, step=cond.change_from).of(run)
        v = abs(v - v0) / abs(v0) if v0 else float("nan")
    if cond.versus is not None:
        other = runs_same_reading.get(cond.versus)
        o = cond.measure.of(other) if other is not None else float("nan")
        if cond.compare == "profile":
            v = profile_distance(run, other, cond.measure.step) if other is not None else float("nan")
        elif cond.compare == "relative":
            v = abs(v - o) / abs(o) if o else float("nan")
        elif cond.compare == "difference":
            v = abs(v - o)
        else:
            ref = cond.value * o
    if not (math.isfinite(v) and math.isfinite(ref)):
        return v, False
    return v, bool(_OPS[cond.op](v, ref))


def verdicts_for(name: str, reading: str, runs_same_reading: dict) -> list[Verdict]:
    run = runs_same_reading[name]
    out = []
    for cl in CLAIMS.get(name, ()):
        vals, holds = zip(*(_evaluate(c, run, runs_same_reading) for c in cl.conditions))
        out.append(Verdict(name, reading, cl, tuple(vals), tuple(holds)))
    return out


# ----------------------------------------------------------- command ---
#: Cases of ``reproduce --quick``: the shear and tensile families (the
#: ASTM relaxations are the long runs).
QUICK_CASES = (
    "shear_square", "shear_square_poisson", "shear_square_fracture",
    "tensile_square_fracture", "tensile_rect_centred_2g_fracture", "tensile_rect_centred_cn5_fracture",
    "tensile_oblique_fracture", "tensile_honeycomb_fracture", "tensile_honeycomb_2g_fracture",
)


#: Cases of the quick report's reproduction section.
QUICK_REPORT_CASES = ("tensile_square_fracture",)


@dataclass(frozen=True)
class Reproduction:
    """The outcome of `reproduce`: one `Verdict` per claim and reading."""

    verdicts: tuple[Verdict, ...]
    readings: tuple[tuple[str, dict], ...]
    cases: tuple[str, ...]
    thumbnails: dict
    seconds: float
    n_runs: int
    out: Optional[Path] = None
    pair: tuple = ()

    def counts(self, reading: str) -> dict:
        c = {v: 0 for v in VERDICTS}
        for v in self.verdicts:
            if v.reading == reading:
                c[v.verdict] += 1
        return c

    def cell(self, case: str, reading: str) -> str:
        vs = [v.verdict for v in self.verdicts if v.case == case and v.reading == reading]
        if not vs:
            return "–"
        if all(v == "reproduced" for v in vs):
            return "reproduced"
        if all(v == "not" for v in vs):
            return "not"
        return "partly"

    def best_reading(self) -> str:
        return max((r for r, _ in self.readings),
                   key=lambda r: (self.counts(r)["reproduced"], self.counts(r)["partly"], r == "default"))

    def never_reproduced(self) -> list[tuple[str, Claim]]:
        """Claims that no reading reproduces, in case order."""
        seen, out = {}, []
        for v in self.verdicts:
            seen.setdefault((v.case, v.claim), []).append(v.verdict)
        for (case, claim), vs in seen.items():
            if "reproduced" not in vs:
                out.append((case, claim))
        return out


def _cells_of(v: Verdict) -> str:
    return "; ".join(f"{c.text()}: {_num(x)}" for c, x in zip(v.claim.conditions, v.values))


def _num(x) -> str:
    if not math.isfinite(x):
        return "n/a"
    if x == int(x) and abs(x) < 1e6:
        return str(int(x))
    return f"{x:.3g}"


def thumbnail(run: Run, path: Path) -> Path:
    """A small PNG of the run at the paper's figure steps (sites by kind)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from ..io import save_figure
    from ..pbd.plots import COLOURS

    steps = [s for s in run.case.saved_steps if s in run.positions] or [run.last]
    ref = np.asarray(run.model.reference)
    aspect = np.ptp(ref[:, 0]) / max(np.ptp(ref[:, 1]), 1e-12)
    wide = aspect > 3
    n = len(steps)
    fig, axes = plt.subplots(n if wide else 1, 1 if wide else n,
                             figsize=(2.6, 0.45 * n) if wide else (0.9 * n, 0.95), squeeze=False)
    kind = np.asarray(run.model.kind)
    for ax, s in zip(axes.ravel(), steps):
        x = run.positions[s]
        for k, colour in COLOURS.items():
            sel = kind == k
            ax.scatter(x[sel, 0], x[sel, 1], s=0.15 if wide else 0.4, c=colour, linewidths=0)
        ax.set_aspect("equal")
        ax.set_axis_off()
        ax.set_title(str(s), fontsize=5, pad=1)
    fig.subplots_adjust(0.01, 0.01, 0.99, 0.9, 0.05, 0.25)
    return save_figure(fig, path, dpi=thumbnail_dpi(fig))


_INERT_UNBROKEN = {("fracture.fictitious", "reference"), ("fracture.leader_bonds", False)}


def _without_inert(key):
    """A run key less the options that change nothing until a bond breaks."""
    n, eff = key
    return (n, tuple(kv for kv in eff if kv not in _INERT_UNBROKEN))


def _task(job):
    """One run of `reproduce` (a top-level function: it runs in a worker)."""
    key, case0, rdict, thumb = job
    case = apply_reading(case0, rdict)
    keep = set(case.saved_steps) | {s for s in claim_steps(case0.name) if s >= 0}
    run = simulate(case, run_length(case0), keep)
    path = thumbnail(run, thumb) if thumb is not None else None
    return key, run, path


def _dispatch(job):
    return _pair_task(job[1]) if job[0] == "pair" else _task(job[1])


def _run_all(jobs_in, jobs, progress, desc):
    """Run the tagged jobs (("run", ...) for `_task`, ("pair", ...) for
    `_pair_task`) on `jobs` processes (1: here), with a bar."""
    import os

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(jobs_in), desc=desc, unit="run")
    results, thumbs = {}, {}
    jobs = min(jobs or os.cpu_count() or 1, len(jobs_in)) or 1
    if jobs == 1:
        done = map(_dispatch, jobs_in)
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        pool = ProcessPoolExecutor(jobs)
        futures = [pool.submit(_dispatch, j) for j in jobs_in]
        done = (f.result() for f in as_completed(futures))
    try:
        for key, run, path in done:
            results[key], thumbs[key] = run, path
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(key[0])
    finally:
        if jobs != 1:
            pool.shutdown(cancel_futures=True)
        if bar is not None:
            bar.close()
    return results, thumbs


def reproduce(out=None, *, quick: bool = False, readings=None, cases=None, progress: bool = True,
              thumbnails: bool = True, jobs: Optional[int] = None, pair_study: Optional[bool] = None) -> Reproduction:
    """Run the catalogue under each reading, evaluate every claim and (with
    `out`) write reproduction.csv, .md and .html there.

    Parameters
    ----------
    readings : reading specs (`parse_reading`) or (name, dict) pairs;
        default every reading of `READINGS`
    cases : catalogue names (default: all, or `QUICK_CASES`); the cases
        their claims compare with are added
    jobs : worker processes (default: all cores; 1 runs here)
    pair_study : run `astm_pair` too (default: for the whole catalogue)
    """
    from ..catalogue import get_case

    t0 = time.perf_counter()
    if readings is None:
        readings = list(READINGS)
    rd = tuple(parse_reading(r) if isinstance(r, str) else (r[0], dict(r[1])) for r in readings)
    if len({n for n, _ in rd}) != len(rd):
        raise ValueError(f"readings named twice: {[n for n, _ in rd]}; accepted: each reading once")
    base = list(cases) if cases is not None else list(QUICK_CASES if quick else CLAIMS)
    names = references(base)
    objs = {n: get_case(n) for n in names}
    tasks, keys = {}, {}
    for rname, rdict in rd:
        for n in names:
            k = (n, effective_reading(objs[n], rdict))
            keys[(rname, n)] = k
            tasks.setdefault(k, (n, rdict))
    ids = {k: i for i, k in enumerate(tasks)}
    thumb_dir = Path(out) / "thumbs" if (out is not None and thumbnails) else None

    def job(k):
        n, rdict = tasks[k]
        return (k, objs[n], rdict, None if thumb_dir is None else thumb_dir / f"{n}_{ids[k]:03d}.png")

    # Where no bond breaks, the fictitious placement and unbreakable leader
    # bonds change nothing: such runs wait for the run without those
    # options and reuse it when it broke no bond.
    later = {k: _without_inert(k) for k in tasks if _without_inert(k) != k}
    first = [k for k in tasks if k not in later]
    for base in set(later.values()) - set(tasks):
        tasks[base] = (base[0], dict(base[1]))
        ids[base] = len(ids)
        first.append(base)
    order = sorted(first, key=lambda k: -run_length(objs[k[0]]) * (4 if objs[k[0]].fracture is not None else 1))
    if pair_study is None:
        pair_study = not quick and cases is None
    reuse = {}
    if pair_study:  # the pair's default and static-frame runs are the catalogue's own
        for v, eff in (("paper (default reading)", ()), ("frame static", (("frame.rule", "static"),))):
            for which, n in (("dog", "astm_square"), ("rect", "astm_square_rectangle")):
                if (n, eff) in tasks:
                    reuse[(v, which)] = (n, eff)
        pair_jobs = [("pair", j) for j in _pair_jobs(None) if j[0] not in reuse]
    else:
        pair_jobs = []
    results, thumbs = _run_all([("run", job(k)) for k in order] + pair_jobs, jobs, progress, "reproduce")
    pair_runs = {k: results.pop(k) for k in list(results) if isinstance(k[0], str) and k[1] in ("dog", "rect")
                 and k[0] in PAIR_VARIANTS}
    pair_runs.update({pk: results[rk] for pk, rk in reuse.items()})
    rest = []
    for k, base in later.items():
        if not results[base].break_step.max(initial=-1) >= 0:
            results[k], thumbs[k] = results[base], thumbs[base]
        else:
            rest.append(k)
    if rest:
        more, more_t = _run_all([("run", job(k)) for k in rest], jobs, progress, "reproduce (fracture readings)")
        results.update(more)
        thumbs.update(more_t)
    verdicts = []
    for rname, _ in rd:
        same = {n: results[keys[(rname, n)]] for n in names}
        for n in names:
            verdicts.extend(verdicts_for(n, rname, same))
    thumbs_by_cell = {(r, n): thumbs.get(keys[(r, n)]) for r, _ in rd for n in names}
    pair = tuple(pair_rows(pair_runs, list(PAIR_VARIANTS))) if pair_study else ()
    res = Reproduction(tuple(verdicts), rd, tuple(names), thumbs_by_cell, time.perf_counter() - t0, len(results),
                       Path(out) if out is not None else None, pair)
    if out is not None:
        write_reproduction(res, out)
    return res


def csv_rows(res: Reproduction) -> list[tuple]:
    """Rows of reproduction.csv (`CSV_COLUMNS`), one per claim and reading."""
    rows = []
    for v in res.verdicts:
        rows.append((
            v.case, v.reading, v.claim.figure, v.claim.quote,
            "; ".join(c.text() for c in v.claim.conditions),
            "; ".join(_num(x) for x in v.values),
            v.verdict,
        ))
    return rows


def _summary_lines(res: Reproduction) -> list[str]:
    n = len({(v.case, v.claim) for v in res.verdicts})
    lines = []
    for r, _ in res.readings:
        c = res.counts(r)
        lines.append(f"{r}: {c['reproduced']} reproduced, {c['partly']} partly, {c['not']} not (of {n} claims)")
    return lines


def _reading_text(rdict: dict) -> str:
    return ", ".join(f"{k} = {v}" for k, v in rdict.items()) or "the defaults"


def markdown(res: Reproduction, base: Optional[Path] = None) -> str:
    """reproduction.md: counts, the matrix, and the claims no reading reproduces."""
    rnames = [r for r, _ in res.readings]
    n_claims = len({(v.case, v.claim) for v in res.verdicts})
    m = ["# Reproducing the paper's figures\n",
         f"{n_claims} claims of the paper over {len(res.cases)} cases, under {len(rnames)} readings "
         f"({res.n_runs} distinct runs, {res.seconds:.1f} s).\n", "## Verdicts per reading\n"]
    m += [f"- {line}" for line in _summary_lines(res)]
    m.append(f"\nThe reading that reproduces most: **{res.best_reading()}**.\n")
    m.append("Readings: " + "; ".join(f"*{r}*: {_reading_text(d)}" for r, d in res.readings) + ".\n")
    m.append("## Cases × readings\n")
    m.append("| case | " + " | ".join(rnames) + " |")
    m.append("|---|" + "---|" * len(rnames))
    for n in res.cases:
        if n not in CLAIMS:
            continue
        cells = []
        for r in rnames:
            vs = [v for v in res.verdicts if v.case == n and v.reading == r]
            nums = " / ".join(" ".join(_num(x) for x in v.values) for v in vs)
            img = res.thumbnails.get((r, n))
            pic = f" ![]({Path(img).relative_to(base).as_posix()})" if (img and base) else ""
            cells.append(f"{res.cell(n, r)} ({nums}){pic}")
        m.append(f"| {n} | " + " | ".join(cells) + " |")
    m.append("\n## Claims\n")
    for n in res.cases:
        for cl in CLAIMS.get(n, ()):
            m.append(f"- **{n}** ({cl.figure}) “{cl.quote}”: " + "; ".join(c.text() for c in cl.conditions))
    m.append("\n## Claims no reading reproduces\n")
    nev = res.never_reproduced()
    m += [f"- {n} ({cl.figure}): “{cl.quote}” — tried: {', '.join(rnames)}" for n, cl in nev] or ["- none"]
    m.append("\n## Claims of the text not encoded as measures\n")
    m += [f"- {s}" for s in NOT_ENCODED]
    if res.pair:
        head, body = pair_table(res.pair)
        m.append("\n## The ASTM pair (Figs. 20-21)\n")
        m.append("A stationary asymmetric dog-bone (r < 0.5 at step 2500, change < 5 % to step 10 150) together "
                 "with a symmetric, equally spaced rectangle (|r - 1| < 0.05, thirds within 10 %), searched over:\n")
        m.append("| " + " | ".join(head) + " |")
        m.append("|" + "---|" * len(head))
        m += ["| " + " | ".join(r) + " |" for r in body]
        both = [r.variant for r in res.pair if r.dog_reproduced and r.rect_reproduced]
        m.append("\nBoth figures at once: " + (", ".join(both) if both else "no variant tried") + ".")
    return "\n".join(m) + "\n"


_COLOUR = {"reproduced": "#c8f0c8", "partly": "#fff2b0", "not": "#f6c8c8", "–": "#eee"}


def html_page(res: Reproduction, base: Optional[Path] = None, standalone: bool = True) -> str:
    """reproduction.html (or, `standalone` False, the section the report embeds)."""
    rnames = [r for r, _ in res.readings]
    e = html.escape
    h = []
    if standalone:
        h.append("<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>Reproducing the paper's figures</title>"
                 "<style>body{font-family:sans-serif;margin:1em;color:#222}table{border-collapse:collapse;font-size:11px}"
                 "td,th{border:1px solid #bbb;padding:2px 4px;vertical-align:top}th{background:#eee}"
                 "td img{display:block;max-width:160px}</style></head><body>")
        h.append("<h1>Reproducing the paper's figures</h1>")
    n_claims = len({(v.case, v.claim) for v in res.verdicts})
    h.append(f"<p>{n_claims} claims of the paper over {len(res.cases)} cases, under {len(rnames)} readings "
             f"({res.n_runs} distinct runs, {res.seconds:.1f} s). The reading that reproduces most: "
             f"<b>{e(res.best_reading())}</b>.</p>")
    h.append("<ul>" + "".join(f"<li>{e(s)}</li>" for s in _summary_lines(res)) + "</ul>")
    h.append("<p>Readings: " + "; ".join(f"<i>{e(r)}</i>: {e(_reading_text(d))}" for r, d in res.readings) + ".</p>")
    h.append("<table><thead><tr><th>case</th>" + "".join(f"<th>{e(r)}</th>" for r in rnames) + "</tr></thead><tbody>")
    for n in res.cases:
        if n not in CLAIMS:
            continue
        row = [f"<th>{e(n)}</th>"]
        for r in rnames:
            cell = res.cell(n, r)
            vs = [v for v in res.verdicts if v.case == n and v.reading == r]
            txt = "<br>".join(f"{e(v.claim.figure)} {e(v.verdict)}: {e(_cells_of(v))}" for v in vs)
            img = res.thumbnails.get((r, n))
            pic = f"<img src='{e(Path(img).relative_to(base).as_posix())}' alt='{e(n)}'>" if (img and base) else ""
            row.append(f"<td style='background:{_COLOUR[cell]}'><b>{cell}</b><br>{pic}{txt}</td>")
        h.append("<tr>" + "".join(row) + "</tr>")
    h.append("</tbody></table>")
    h.append("<h3>Claims no reading reproduces</h3><ul>")
    nev = res.never_reproduced()
    h += [f"<li>{e(n)} ({e(cl.figure)}): “{e(cl.quote)}” ({e('; '.join(c.text() for c in cl.conditions))})</li>"
          for n, cl in nev] or ["<li>none</li>"]
    h.append("</ul><h3>Claims of the text not encoded as measures</h3><ul>")
    h += [f"<li>{e(s)}</li>" for s in NOT_ENCODED]
    h.append("</ul>")
    if res.pair:
        head, body = pair_table(res.pair)
        h.append("<h3>The ASTM pair (Figs. 20-21)</h3><table><thead><tr>" + "".join(f"<th>{e(c)}</th>" for c in head)
                 + "</tr></thead><tbody>" + "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in body)
                 + "</tbody></table>")
    if standalone:
        h.append("</body></html>")
    return "\n".join(h) + "\n"


def write_reproduction(res: Reproduction, out) -> list[Path]:
    """Write reproduction.csv, reproduction.md and reproduction.html (atomically)."""
    import csv
    import io

    from ..io import write_text

    out = Path(out)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    w.writerows(csv_rows(res))
    return [
        write_text(out / "reproduction.csv", buf.getvalue()),
        write_text(out / "reproduction.md", markdown(res, out)),
        write_text(out / "reproduction.html", html_page(res, out)),
    ]


def reproduce_cli(out, *, quick: bool = False, readings=None, jobs: Optional[int] = None) -> str:
    """`pbd-vs-fem reproduce`: run, write, and return a summary."""
    res = reproduce(out, quick=quick, readings=readings, jobs=jobs)
    lines = [f"reproduce: {len(res.cases)} cases × {len(res.readings)} readings, {res.n_runs} runs, "
             f"{res.seconds:.1f} s; best reading: {res.best_reading()}"]
    lines += ["  " + s for s in _summary_lines(res)]
    for r in res.pair:
        lines.append(f"  ASTM pair, {r.variant}: dog-bone r@2500 {r.r_dog:.3g} (change to 10150 {100 * r.change:.3g} %), "
                     f"rectangle r@2500 {r.r_rect:.3g}")
    lines.append(f"  wrote {Path(out) / 'reproduction.csv'}, .md and .html")
    return "\n".join(lines)


def report_section(doc, out: Path, *, quick: bool = False, progress: bool = True) -> Reproduction:
    """The report's reproduction section: counts per reading, the verdict
    matrix and the claims no reading reproduces (files under out/reproduction)."""
    if quick:  # the quick report: one fracture case, two readings
        res = reproduce(Path(out) / "reproduction", cases=QUICK_REPORT_CASES, readings=("default", "frame static"),
                        progress=progress, pair_study=False)
    else:
        res = reproduce(Path(out) / "reproduction", progress=progress)
    doc.heading("Reproducing the paper's figures")
    doc.para(f"Each claim of the paper as a measure and a condition, under {len(res.readings)} readings of the "
             f"paper's tool ({res.n_runs} runs, {res.seconds:.0f} s); best reading: {res.best_reading()}. "
             "Full matrix with thumbnails: reproduction/reproduction.html.")
    doc.bullets(_summary_lines(res))
    rnames = [r for r, _ in res.readings]
    doc.table(["case"] + rnames, [[n] + [res.cell(n, r) for r in rnames] for n in res.cases if n in CLAIMS])
    nev = res.never_reproduced()
    doc.para("Claims no reading reproduces: " + ("; ".join(f"{n} ({cl.figure}) “{cl.quote}”" for n, cl in nev) or "none") + ".")
    return res


def _probe_case():
    """A small case on which `parse_reading` validates a reading's values."""
    from ..case import Case, Fracture, LeaderRegion
    from ..geometry import Box, Rectangle

    return Case(name="probe", description="", shape=Rectangle(2.0, 2.0), leaders=(LeaderRegion("l", Box(xmax=0.5)),),
                fracture=Fracture(1.5))


_PROBE = _probe_case()


# ------------------------------------------------- the ASTM pair (20-21) ---
#: Step of the paper's Fig. 20-21 configuration, and the end of the
#: 10 000 relaxation steps it also waited.
PAIR_STEPS = (2500, 10150)


def _scaled_pair(factor: float):
    """astm_square and astm_square_rectangle with the grip width scaled by
    `factor` (30 units: the catalogue's)."""
    from ..catalogue import get_case
    from ..geometry import ASTMD638, Box, Rectangle

    dog0, rect0 = get_case("astm_square"), get_case("astm_square_rectangle")
    shape = ASTMD638("I", scale=factor * 30.0 / 19.0)
    g = 0.5 * (shape.dim("L0") - shape.dim("D"))
    L0, W0 = shape.dim("L0"), shape.dim("W0")
    out = []
    for base, sh in ((dog0, shape), (rect0, Rectangle(L0, W0))):
        lead = (dataclasses.replace(base.leaders[0], region=Box(xmax=g)),
                dataclasses.replace(base.leaders[1], region=Box(xmin=L0 - g)))
        out.append(dataclasses.replace(base, shape=sh, leaders=lead, gauge=shape.gauge(), tracked=(),
                                       saved_steps=tuple(s for s in base.saved_steps if s <= base.steps)))
    return tuple(out)


def _slow_pair(speed: float):
    from ..catalogue import get_case

    out = []
    for n in ("astm_square", "astm_square_rectangle"):
        c = get_case(n)
        lead = (c.leaders[0], dataclasses.replace(c.leaders[1], program=dataclasses.replace(
            c.leaders[1].program, velocity=(speed, 0.0))))
        out.append(dataclasses.replace(c, leaders=lead))
    return tuple(out)


#: The variants tried on the pair: a reading, a step order, a speed or a
#: specimen scale (name -> (reading dict, step order, pair factory)).
PAIR_VARIANTS = {
    "paper (default reading)": ({}, "jacobi", None),
    "frame static": ({"frame.rule": "static"}, "jacobi", None),
    "Gauss-Seidel, sweep from the held grip": ({}, "gs+", None),
    "Gauss-Seidel, sweep from the pulled grip": ({}, "gs-", None),
    "speed 0.25 (pull 37.5)": ({}, "jacobi", lambda: _slow_pair(0.25)),
    "scale 1/2 (grip width 15)": ({}, "jacobi", lambda: _scaled_pair(0.5)),
    "scale 2 (grip width 60)": ({}, "jacobi", lambda: _scaled_pair(2.0)),
}


def simulate_gauss_seidel(case: Case, until: int, keep, reverse: bool = False) -> Run:
    """The relaxation with a Gauss-Seidel sweep instead of the Jacobi step:
    followers updated one after the other in site order (x-major, from the
    left; `reverse` from the right), each reading its neighbours' newest
    positions. Linear rules without fracture only: one triangular solve per
    step on the frame-eliminated fixed-point system."""
    P = engines.pbd()
    import scipy.sparse.linalg as spla

    from ..pbd.engine import fixed_point_system

    model = P.build_model(case)
    Weff, c = fixed_point_system(model)
    nb = model.n_body
    lead = model.leaders_at(until)
    fol, lid = np.flatnonzero(~lead), np.flatnonzero(lead)
    if reverse:
        fol = fol[::-1]
    A = Weff[fol][:, fol].tocsr()
    Lo = sp.tril(A, -1, format="csc")
    Up = sp.triu(A, 0, format="csr")
    B = Weff[fol][:, lid].tocsr()
    lu = spla.splu((sp.identity(len(fol), format="csc") - Lo).tocsc(), permc_spec="NATURAL")
    ref = model.reference
    idx = np.asarray(model.tracked_indices, dtype=np.int64)
    keepset = {int(s) for s in keep if 0 <= s <= until} | {until}
    keepset |= {s - 1 for s in keepset if s > 0}
    uf = np.zeros((len(fol), 2))
    ub = np.zeros((nb, 2))
    positions = {0: ref.copy()}
    tracked = np.empty((until + 1, len(idx), 2))
    tracked[0] = ref[idx]
    K = case.poisson_K
    t0 = time.perf_counter()
    for t in range(1, until + 1):
        d = case.leader_displacements(t)
        ul = d[model.leader_region[lid]]
        rhs = Up @ uf + B @ ul + c[fol]
        uf = np.column_stack([lu.solve(rhs[:, 0]), lu.solve(rhs[:, 1])])
        if K:
            uf[:, 1] += K * model.da[fol] * uf[:, 0]
        ub[fol], ub[lid] = uf, ul
        tracked[t] = ref[idx] + ub[idx]
        if t in keepset:
            u = np.zeros((model.n_sites, 2))
            u[:nb] = ub
            if model.n_frame:
                u[nb:] = model.frame_matrix @ ub
            positions[t] = ref + u
    return Run(case, model, positions, np.full(model.neighbours.nnz, -1), tracked, until, time.perf_counter() - t0)


def _pair_task(job):
    key, case, order = job
    # the rectangle's claim reads step 2500 only; the dog-bone's also the end of 10 000 relaxation steps
    until = PAIR_STEPS[0] if key[1] == "rect" else PAIR_STEPS[-1]
    keep = {s for s in case.saved_steps if s <= until} | {s for s in PAIR_STEPS if s <= until}
    if order == "jacobi":
        run = simulate(case, until, keep)
    else:
        run = simulate_gauss_seidel(case, until, keep, reverse=order == "gs-")
    return key, run, None


@dataclass(frozen=True)
class PairRow:
    """One variant of the ASTM pair: the dog-bone's r at step 2500 and its
    relative change to step 10 150, the rectangle's r at 2500 and the
    spread of its thirds' strains."""

    variant: str
    r_dog: float
    r_dog_late: float
    r_rect: float
    thirds_rect: float

    @property
    def change(self) -> float:
        return abs(self.r_dog_late - self.r_dog) / abs(self.r_dog) if self.r_dog else float("nan")

    @property
    def dog_reproduced(self) -> bool:
        """Fig. 20: asymmetric (r < 0.5) and stationary (change < 5 %)."""
        return self.r_dog < 0.5 and self.change < 0.05

    @property
    def rect_reproduced(self) -> bool:
        """Fig. 21: symmetric (|r - 1| < 0.05), equally spaced (thirds within 10 %)."""
        return abs(self.r_rect - 1) < 0.05 and self.thirds_rect < 0.1


def _pair_jobs(variants):
    from ..catalogue import get_case

    names = list(PAIR_VARIANTS) if variants is None else list(variants)
    out = []
    for v in names:
        rdict, order, make = PAIR_VARIANTS[v]
        pair = make() if make is not None else (get_case("astm_square"), get_case("astm_square_rectangle"))
        for which, c in zip(("dog", "rect"), pair):
            out.append(((v, which), apply_reading(c, rdict), order))
    return out


def pair_rows(runs: dict, variants) -> list[PairRow]:
    """The rows of the pair search from its runs {(variant, "dog" | "rect"): Run}."""
    rows = []
    s0, s1 = PAIR_STEPS
    for v in variants:
        dog, rect = runs[(v, "dog")], runs[(v, "rect")]
        rows.append(PairRow(
            v,
            astm_asymmetry(dog.model, dog.at(s0), dog.pull(s0)),
            astm_asymmetry(dog.model, dog.at(s1), dog.pull(s1)),
            astm_asymmetry(rect.model, rect.at(s0), rect.pull(s0)),
            _thirds_spread(rect.model, rect.at(s0)),
        ))
    return rows


def astm_pair(variants=None, *, jobs: Optional[int] = None, progress: bool = True) -> list[PairRow]:
    """Search the variants of `PAIR_VARIANTS` for a stationary asymmetric
    dog-bone together with a symmetric rectangle (Figs. 20-21)."""
    names = list(PAIR_VARIANTS) if variants is None else list(variants)
    runs, _ = _run_all([("pair", j) for j in _pair_jobs(names)], jobs, progress, "ASTM pair")
    return pair_rows(runs, names)


def pair_table(rows) -> tuple[list[str], list[list[str]]]:
    head = ["variant", "dog-bone r@2500", "r@10150", "change", "rectangle r@2500", "rectangle thirds spread",
            "Fig. 20", "Fig. 21"]
    body = [[r.variant, f"{r.r_dog:.3g}", f"{r.r_dog_late:.3g}", f"{100 * r.change:.3g} %", f"{r.r_rect:.3g}",
             f"{r.thirds_rect:.3g}", "yes" if r.dog_reproduced else "no", "yes" if r.rect_reproduced else "no"]
            for r in rows]
    return head, body


# ------------------------------------------------------ README numbers ---
def readme_numbers(res: Optional[Reproduction] = None, wall_seconds: Optional[float] = None,
                   progress: bool = True) -> dict:
    """The README's reproduction numbers (`numbers` entries): claim counts
    of the default and the best reading, the claims no reading reproduces,
    the ASTM pair's r values, and the wall time of the whole `reproduce`
    (run here, into a temporary directory, unless `res` is given)."""
    import tempfile

    from .numbers import _entry

    if res is None:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            res = reproduce(tmp, progress=progress)
            wall_seconds = time.perf_counter() - t0
    n = len({(v.case, v.claim) for v in res.verdicts})
    c = f"`pbd-vs-fem reproduce`, {len(res.cases)} catalogue cases, {n} claims"
    d, best = res.counts("default"), res.best_reading()
    b = res.counts(best)
    out = {
        "repro.claims": _entry(n, "int", c + ": claims the paper makes about its figures, as measures and conditions"),
        "repro.readings": _entry(len(res.readings), "int", c + ": reading sets tried (the default included)"),
        "repro.default_reproduced": _entry(d["reproduced"], "int", c + ": claims reproduced under the default reading"),
        "repro.default_partly": _entry(d["partly"], "int", c + ": claims partly reproduced under the default reading"),
        "repro.default_not": _entry(d["not"], "int", c + ": claims not reproduced under the default reading"),
        "repro.best_reproduced": _entry(b["reproduced"], "int", c + f": claims reproduced under the best reading ({best})"),
        "repro.never": _entry(len(res.never_reproduced()), "int", c + ": claims no reading tried reproduces"),
    }
    if wall_seconds is not None:
        out["repro.wall_seconds"] = _entry(wall_seconds, "int", c + ": wall time of the whole command with the ASTM "
                                           "pair search and thumbnails, 2 worker processes, 2-core machine shared "
                                           "with other work")
    rows = {r.variant: r for r in res.pair}
    p = "ASTM pair, Jacobi from the reference, r = u_x(centre) / (pull / 2)"
    if "paper (default reading)" in rows and "frame static" in rows:
        r0, rs = rows["paper (default reading)"], rows["frame static"]
        out.update({
            "pair.r_dog": _entry(r0.r_dog, "sig:3", p + ": astm_square at step 2500, default reading"),
            "pair.r_rect": _entry(r0.r_rect, "sig:3", p + ": astm_square_rectangle at step 2500, default reading"),
            "pair.r_dog_late": _entry(r0.r_dog_late, "sig:3", p + ": astm_square at step 10 150 (10 000 relaxation steps)"),
            "pair.static_r_dog": _entry(rs.r_dog, "sci:1", p + ": astm_square at step 2500, frame static"),
            "pair.static_change_pct": _entry(rs.change, "pct:2", p + ": astm_square, frame static: |r(10 150) - r(2500)| / r(2500)"),
            "pair.static_r_rect": _entry(rs.r_rect, "sci:1", p + ": astm_square_rectangle at step 2500, frame static"),
        })
    return out
