"""The PBD model of a case: sites, categories, Lagrangian neighbours, frame.

Site ordering (written down once): the body sites come first, in x-major
order (sorted by x, then y, both rounded), so the paper's 1-based site
number j is index j - 1; the frame sites follow, in the same order.
"""

from __future__ import annotations

import functools

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..case import Case
from ..geometry import BOUNDARY_TOL
from ..rule_kinds import da_form
from . import lattice as lat

#: Categories of the paper (fictitious points are never sites).
LEADER, FOLLOWER, FRAME = 0, 1, 2


def _readonly(*arrays):
    for a in arrays:
        a.flags.writeable = False


@dataclass(frozen=True, eq=False)
class Neighbourhood:
    """Lagrangian neighbour lists of the body sites, in CSR layout.

    Row i (a body site) holds its bonds ``indptr[i]:indptr[i+1]``: first
    shell then second shell, each sorted by (distance, polar angle).

    Attributes
    ----------
    indptr : (n_body + 1,) int
    indices : (nnz,) int32, the neighbour site of each bond (body or frame)
    rows : (nnz,) int32, the site owning each bond
    shell : (nnz,) int8, 1 or 2
    partner : (nnz,) the reverse bond k -> j, or -1 where k has no such bond
    pair : (nnz,) id of the unordered pair {j, k}; `n_pairs` ids in all
    reference : (N, 2) the sites' reference positions (the model's array)
    vector : (nnz, 2) reference bond vector x0_k - x0_j
    length : (nnz,) reference bond length

    `rows`, `pair` and `n_pairs` (derived from `indptr` and `partner`) and
    `vector` and `length` (24 B a bond, a third of the model) are computed
    from `reference` on first use and kept: the fused kernels compute them
    in their pass and never ask, so a large run on the kernels holds
    neither.
    """

    indptr: np.ndarray
    indices: np.ndarray
    shell: np.ndarray
    partner: np.ndarray
    reference: np.ndarray

    @functools.cached_property
    def rows(self) -> np.ndarray:
        r = np.repeat(np.arange(len(self.indptr) - 1, dtype=self.indices.dtype), np.diff(self.indptr))
        r.flags.writeable = False
        return r

    @functools.cached_property
    def _pairs(self) -> tuple[np.ndarray, int]:
        # pair id: numbered by the pair's first bond
        partner = self.partner
        bond = np.arange(len(partner), dtype=partner.dtype)
        canonical = np.where(partner >= 0, np.minimum(bond, partner), bond)
        ids = np.cumsum(canonical == bond, dtype=partner.dtype) - 1
        del bond
        pair = ids[canonical]
        pair.flags.writeable = False
        return pair, int(ids[-1]) + 1 if len(ids) else 0

    @property
    def pair(self) -> np.ndarray:
        return self._pairs[0]

    @property
    def n_pairs(self) -> int:
        return self._pairs[1]

    @functools.cached_property
    def vector(self) -> np.ndarray:
        v = self.reference[self.indices] - self.reference[self.rows]
        v.flags.writeable = False
        return v

    @functools.cached_property
    def length(self) -> np.ndarray:
        v = self.vector
        n = np.hypot(v[:, 0], v[:, 1])
        n.flags.writeable = False
        return n

    @property
    def nnz(self) -> int:
        return len(self.indices)

    def of(self, i: int) -> np.ndarray:
        """Neighbour site indices of body site `i`."""
        return self.indices[self.indptr[i] : self.indptr[i + 1]]


@dataclass(frozen=True, eq=False)
class PBDModel:
    """A case turned into sites and operators; built once, never mutated.

    Attributes
    ----------
    case : the `Case`
    geometry : the lattice's primitive vectors and basis
    reference : (N, 2) reference positions, body first then frame
    sites : (N, 3) integer lattice coordinates (n1, n2, basis), int32 (int64
        where a coordinate does not fit)
    kind : (N,) int8, 0 leader / 1 follower / 2 frame at step 0
    n_body, n_frame : counts; ``N = n_body + n_frame``
    body, frame : index arrays (int32 below 2**31 sites; computed on first use)
    leader, follower : index arrays of the body's leaders and followers at step 0 (as body)
    leader_region : (N,) int8 (int16, int32 for more regions), the leader
        region of each site, -1 for none
    neighbours : `Neighbourhood` of the body sites
    frame_matrix : (n_frame, n_body) CSR; frame displacement = this @ body displacement
        (all zero under the frame rule "static")
    da : (n_body,) the Poisson rule's da, by default -(y0 - y_c) / h (computed on first use)
    tracked_indices : (len(case.tracked),) body index of each tracked site
    """

    case: Case
    geometry: lat.Geometry
    reference: np.ndarray
    sites: np.ndarray
    kind: np.ndarray
    n_body: int
    n_frame: int
    leader_region: np.ndarray
    neighbours: Neighbourhood
    frame_matrix: sp.csr_matrix
    tracked_indices: np.ndarray

    def _index(self, a: np.ndarray) -> np.ndarray:
        a = a.astype(np.int32 if self.n_sites < 2**31 - 1 else np.int64, copy=False)
        _readonly(a)
        return a

    # the index arrays are derived from n_body, n_frame and kind on first use
    @functools.cached_property
    def body(self) -> np.ndarray:
        return self._index(np.arange(self.n_body))

    @functools.cached_property
    def frame(self) -> np.ndarray:
        return self._index(np.arange(self.n_body, self.n_sites))

    @functools.cached_property
    def leader(self) -> np.ndarray:
        return self._index(np.flatnonzero(self.kind == LEADER))

    @functools.cached_property
    def follower(self) -> np.ndarray:
        return self._index(np.flatnonzero(self.kind == FOLLOWER))

    @functools.cached_property
    def da(self) -> np.ndarray:
        """(n_body,) the Poisson rule's da about the body's mid-height y_c
        (h its half-height) in the rule's form (`rule_kinds.DA_FORMS`; by
        default -(y0 - y_c) / h), computed on first use: only the Poisson
        rule reads it."""
        y = self.reference[: self.n_body, 1]
        ymin, ymax = y.min(), y.max()
        h = 0.5 * (ymax - ymin)
        yc = 0.5 * (ymax + ymin)
        da = da_form(self.case.rule).profile(y - yc, h) if h > 0 else np.zeros(self.n_body)
        _readonly(da)
        return da

    @property
    def n_sites(self) -> int:
        return self.n_body + self.n_frame

    @property
    def n_regions(self) -> int:
        return len(self.case.leaders)

    def site_number(self, index: int) -> int:
        """The paper's 1-based number of body site `index`."""
        if not 0 <= index < self.n_body:
            raise ValueError(f"site index {index} is not a body site; accepted: 0..{self.n_body - 1}")
        return int(index) + 1

    def site_index(self, number: int) -> int:
        """Index of the body site with the paper's 1-based number."""
        if not 1 <= number <= self.n_body:
            raise ValueError(f"site number {number} does not exist; accepted: 1..{self.n_body}")
        return int(number) - 1

    def leaders_at(self, step: int) -> np.ndarray:
        """Boolean mask (n_body,) of the sites that lead at `step`
        (category change: a region leads before its release step)."""
        rel = np.array(
            [r.release_step is None or step < r.release_step for r in self.case.leaders], dtype=bool
        )
        lr = self.leader_region[: self.n_body]
        return (lr >= 0) & rel[np.maximum(lr, 0)]


def _xmajor(p: np.ndarray, scale: float) -> np.ndarray:
    q = np.round(p / (scale * 1e-7)).astype(np.int64)
    return np.lexsort((q[:, 1], q[:, 0]))


#: Body rows per block of the neighbour-list build.
_BUILD_BLOCK = 8_192


def _keys(sites: np.ndarray, lo: np.ndarray, span: np.ndarray, nb: int) -> np.ndarray:
    # column by column: one int64 column at a time, not an int64 copy of all three
    k = sites[:, 0].astype(np.int64)
    k -= lo[0]
    k *= span[1]
    k += sites[:, 1]
    k -= lo[1]
    k *= nb
    k += sites[:, 2]
    return k


def _body_sites(case: Case, g) -> tuple[np.ndarray, float]:
    """The lattice sites inside the shape, boundary included (x-major order),
    and the boundary tolerance used."""
    spacing = g.spacing
    cand = lat.window(g, case.shape.bounds)
    p = lat.positions(g, cand)
    tol = BOUNDARY_TOL * max(1.0, spacing)
    inside = case.shape.contains(p, tol) if len(p) else np.zeros(0, bool)
    body = cand[inside]
    return (body[_xmajor(lat.positions(g, body), spacing)] if len(body) else body), tol


def _no_site(case: Case) -> str:
    return (f"shape {case.shape!r} contains no site of the {case.lattice.kind} lattice "
            f"with a = {case.lattice.a}; accepted: a shape at least one spacing across")


def _leader_regions(case: Case, bref: np.ndarray, tol: float) -> tuple[np.ndarray, dict[int, str]]:
    """Each body site's leader region (-1: none; the first region in case
    order that holds it wins) and, per region index, why it selects no site."""
    region_of = np.full(len(bref), -1, dtype=np.int64)
    problems = {}
    for r, region in enumerate(case.leaders):
        sel = region.region.contains(bref, tol) & (region_of < 0)
        if not sel.any():
            problems[r] = (
                f"leader region {region.name!r} ({region.region}) selects no body site; "
                f"accepted: a box that holds at least one site of the body "
                f"(x in [{bref[:, 0].min():g}, {bref[:, 0].max():g}], y in [{bref[:, 1].min():g}, {bref[:, 1].max():g}])"
            )
        region_of[sel] = r
    return region_of, problems


def _tracked_sites(case: Case, bref: np.ndarray, spacing: float) -> tuple[np.ndarray, dict[int, str]]:
    """The body site nearest each tracked point and, per point index, why it is off the body."""
    idx = np.array(
        [int(np.argmin(np.hypot(bref[:, 0] - t.x, bref[:, 1] - t.y))) for t in case.tracked], dtype=np.int64
    )
    problems = {}
    for n, (t, i) in enumerate(zip(case.tracked, idx)):
        dist = float(np.hypot(bref[i, 0] - t.x, bref[i, 1] - t.y))
        if dist > spacing:  # a point off the body would be drawn under the user's label
            problems[n] = (
                f"tracked point {t.label!r} at ({t.x:g}, {t.y:g}) is {dist:.3g} from the nearest body site, more "
                f"than the lattice spacing {spacing:.3g}; accepted: a point on the body"
            )
    return idx, problems


def site_errors(case: Case, gauge: bool = False) -> dict[str, str]:
    """The problems of `case` that only its lattice sites reveal, keyed by
    the case-file key each belongs to (empty: none).

    ``neighbours.k`` (more neighbours than the lattice offers), ``shape``
    (no site inside it), ``leaders[i].region`` (a region that selects no
    body site), ``tracked[i]`` (a point off the body) and, with `gauge`
    (for a command that compares), ``gauge`` (a gauge section without three
    follower sites off one line, which the gauge Poisson ratio's fit needs). These are the
    checks `build_model` makes, without building the model.
    """
    errors = {}
    g = lat.geometry(case.lattice)
    try:
        lat.neighbour_offsets(g, case.k, case.neighbours.second_shell, case.neighbours.tie)
    except ValueError as e:
        errors["neighbours.k"] = str(e)
    body, tol = _body_sites(case, g)
    if len(body) == 0:
        errors["shape"] = _no_site(case)
        return errors
    bref = lat.positions(g, body)
    region_of, leader_problems = _leader_regions(case, bref, tol)
    errors.update({f"leaders[{r}].region": m for r, m in leader_problems.items()})
    errors.update({f"tracked[{n}]": m for n, m in _tracked_sites(case, bref, g.spacing)[1].items()})
    problem = _gauge_problem(case, bref[region_of < 0]) if gauge else None
    if problem:
        errors["gauge"] = problem
    return errors


def _gauge_problem(case: Case, followers: np.ndarray) -> str | None:
    """Why the gauge section cannot carry the gauge Poisson ratio's fit
    (it needs three follower sites there, not on one line), or None."""
    inside = followers[case.gauge.contains(followers)]
    spread = np.linalg.matrix_rank(inside - inside.mean(axis=0), tol=1e-9) if len(inside) else 0
    if len(inside) >= 3 and spread == 2:
        return None
    return (f"the gauge section {case.gauge} holds {len(inside)} follower sites"
            f"{' on one line' if len(inside) >= 3 else ''}; accepted: a box that holds at least 3 follower "
            f"sites not on one line (the body's followers lie in x in [{followers[:, 0].min():g}, "
            f"{followers[:, 0].max():g}], y in [{followers[:, 1].min():g}, {followers[:, 1].max():g}])")


def _basis_offsets(offs, nbasis: int):
    """Per basis site: the neighbour offsets (first shell then second), their
    shells (1, 2), and the slot of each offset's reverse in the target
    basis's list (-1 where it has none)."""
    per_basis = [np.concatenate([offs.first[b], offs.second[b]]) for b in range(nbasis)]
    shells = [
        np.concatenate([np.ones(len(offs.first[b]), np.int8), np.full(len(offs.second[b]), 2, np.int8)])
        for b in range(nbasis)
    ]
    slots = [{tuple(o): i for i, o in enumerate(pb.tolist())} for pb in per_basis]
    reverse = [
        np.array([slots[o[2]].get((-o[0], -o[1], b), -1) for o in per_basis[b].tolist()], dtype=np.int32)
        for b in range(nbasis)
    ]
    return per_basis, shells, reverse


def _frame_assignment(case: Case, body_kind: np.ndarray, bref: np.ndarray, fref: np.ndarray, spacing: float):
    """The frame operator (n_frame, n_body) CSR: each frame site follows the
    body site(s) nearest in the reference configuration (the mean of their
    displacements where several are equally near); under the frame rule
    "follower" the nearest followers (the paper's "assigned follower of its
    competence", never a leader), under "static" none (the frame is held)."""
    n_body, n_frame = len(bref), len(fref)
    if not n_frame:
        return sp.csr_matrix((0, n_body))
    if case.frame.rule == "static":
        return sp.csr_matrix((n_frame, n_body))
    pool = np.flatnonzero(body_kind == FOLLOWER) if case.frame.rule == "follower" else np.arange(n_body)
    if len(pool) == 0:
        pool = np.arange(n_body)
    tree = cKDTree(bref[pool])
    dmin, _ = tree.query(fref)
    near = tree.query_ball_point(fref, dmin * (1 + 1e-7) + 1e-9 * spacing)
    fr_cnt = np.array([len(n) for n in near])
    fr_cols = pool[np.concatenate([np.sort(np.asarray(n, dtype=np.int64)) for n in near])]
    fr_rows = np.repeat(np.arange(n_frame), fr_cnt)
    return sp.csr_matrix((1.0 / fr_cnt[fr_rows], (fr_rows, fr_cols)), shape=(n_frame, n_body))


def _bond_layout(per_basis, body: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The neighbour list's row pointers (n_body + 1,) and its arrays to be
    filled: the shell of each bond, its target site and its reverse bond."""
    counts = np.array([len(o) for o in per_basis])[body[:, 2]]
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    nnz = int(indptr[-1])
    shell = np.empty(nnz, dtype=np.int8)
    # The reverse bond k -> j sits at k's slot for the opposite offset (body
    # k only), found with the targets: -1 where k has no such bond.
    bond_dtype = np.int32 if nnz < 2**31 - 1 else np.int64
    partner = np.full(nnz, -1, dtype=bond_dtype)
    small = len(body) + nnz < 2**31 - 1
    indices = np.empty(nnz, dtype=np.int32 if small else np.int64)
    return indptr, shell, indices, partner


def _body_bonds(body: np.ndarray, per_basis, shells, reverse):
    """Every bond's target, matched against the body block by block of
    rows (the build's transient memory is then a block's, not every bond's
    lattice coordinates and search keys at once): a body target gets its
    index and its reverse bond now; a frame target is kept (they are few)
    as its bond position, search key and lattice coordinates, for
    `_frame_sites`.

    Returns indptr, indices, shell, partner and the frame bonds (pos, key,
    target)."""
    n_body, nbasis = len(body), len(per_basis)
    indptr, shell, indices, partner = _bond_layout(per_basis, body)
    allo = np.concatenate(per_basis)[:, :2] if nbasis else np.zeros((0, 2), np.int64)
    lo = np.minimum(body[:, :2].min(axis=0), body[:, :2].min(axis=0) + allo.min(axis=0))
    span = np.maximum(body[:, :2].max(axis=0), body[:, :2].max(axis=0) + allo.max(axis=0)) - lo + 1
    bkeys = _keys(body, lo, span, nbasis)
    border = np.argsort(bkeys)
    skeys = bkeys[border]
    del bkeys
    f_pos, f_key, f_target = [], [], []
    for b in range(nbasis):
        sel = np.flatnonzero(body[:, 2] == b)
        m = len(per_basis[b])
        for c0 in range(0, len(sel), _BUILD_BLOCK):
            ss = sel[c0 : c0 + _BUILD_BLOCK]
            pos = (indptr[ss][:, None] + np.arange(m)).ravel()
            t = body[ss][:, None, :].repeat(m, axis=1)
            t[:, :, :2] += per_basis[b][None, :, :2]
            t[:, :, 2] = per_basis[b][None, :, 2]
            t = t.reshape(-1, 3)
            shell[pos] = np.tile(shells[b], len(ss))
            tk = _keys(t, lo, span, nbasis)
            at = np.minimum(np.searchsorted(skeys, tk), n_body - 1)
            inb = skeys[at] == tk
            out = ~inb
            f_pos.append(pos[out])
            f_key.append(tk[out])
            f_target.append(t[out])
            del t, tk, out
            target = border[at[inb]]
            del at
            pin = pos[inb]
            del pos
            indices[pin] = target
            rev = np.tile(reverse[b], len(ss))[inb]
            has = rev >= 0
            partner[pin[has]] = indptr[target[has]] + rev[has]
            del target, rev, has, pin
    del skeys, border
    f_pos = np.concatenate(f_pos) if f_pos else np.zeros(0, np.int64)
    f_key = np.concatenate(f_key) if f_key else np.zeros(0, np.int64)
    f_target = np.concatenate(f_target) if f_target else np.zeros((0, 3), np.int64)
    return indptr, indices, shell, partner, (f_pos, f_key, f_target)


def _frame_sites(g, n_body: int, indices: np.ndarray, frame_bonds) -> tuple[np.ndarray, np.ndarray]:
    """The frame: the neighbour sites outside the body, one per distinct
    key, in x-major order after the body. Returns their lattice coordinates
    and the neighbour list with the frame bonds' targets filled in (its
    dtype the model's index dtype)."""
    f_pos, f_key, f_target = frame_bonds
    fkeys, finv = np.unique(f_key, return_inverse=True)
    first_idx = np.zeros(len(fkeys), dtype=np.int64)
    first_idx[finv[::-1]] = np.arange(len(f_key))[::-1]
    frame = f_target[first_idx]
    forder = _xmajor(lat.positions(g, frame), g.spacing) if len(frame) else np.zeros(0, np.int64)
    frame = frame[forder]
    rank = np.empty(len(forder), dtype=np.int64)
    rank[forder] = np.arange(len(forder))
    idx_dtype = np.int32 if n_body + len(frame) < 2**31 - 1 else np.int64
    indices[f_pos] = n_body + rank[finv]
    return frame, indices.astype(idx_dtype, copy=False)


def _compact_sites(sites: np.ndarray) -> np.ndarray:
    """The lattice coordinates as int32 where every one fits."""
    if len(sites) and -(2**31) < sites.min() and sites.max() < 2**31 - 1:
        return sites.astype(np.int32)
    return sites


def _categories(case: Case, bref: np.ndarray, n_sites: int, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Each site's category at step 0 (leader, follower, frame) and leader
    region (-1: none; the first region in case order that holds a body
    site wins). Raises for a region that selects no body site."""
    n_body = len(bref)
    nreg = len(case.leaders)
    reg_dtype = np.int8 if nreg < 2**7 - 1 else np.int16 if nreg < 2**15 - 1 else np.int32
    leader_region = np.full(n_sites, -1, dtype=reg_dtype)
    leader_region[:n_body], problems = _leader_regions(case, bref, tol)
    if problems:
        raise ValueError(next(iter(problems.values())))
    kind = np.full(n_sites, FRAME, dtype=np.int8)
    kind[:n_body] = np.where(leader_region[:n_body] >= 0, LEADER, FOLLOWER)
    return kind, leader_region


def build_model(case: Case) -> PBDModel:
    """Build the PBD model of `case` (sites, categories, neighbours, frame).

    Raises
    ------
    ValueError
        for an unknown lattice, a spacing <= 0, k < 1 or k too large, a shape
        containing no lattice site, or a leader region selecting no site.
    """
    if not isinstance(case, Case):
        raise ValueError(f"build_model needs a Case, got {type(case).__name__}")
    g = lat.geometry(case.lattice)
    offs = lat.neighbour_offsets(g, case.k, case.neighbours.second_shell, case.neighbours.tie)
    body, tol = _body_sites(case, g)
    if len(body) == 0:
        raise ValueError(_no_site(case))
    n_body = len(body)
    per_basis, shells, reverse = _basis_offsets(offs, len(g.basis))
    indptr, indices, shell, partner, frame_bonds = _body_bonds(body, per_basis, shells, reverse)
    frame, indices = _frame_sites(g, n_body, indices, frame_bonds)
    del frame_bonds
    n_frame = len(frame)
    sites = np.concatenate([body, frame])
    del body, frame
    reference = lat.positions(g, sites)
    sites = _compact_sites(sites)
    bref = reference[:n_body]
    kind, leader_region = _categories(case, bref, n_body + n_frame, tol)
    frame_matrix = _frame_assignment(case, kind[:n_body], bref, reference[n_body:], g.spacing)
    tracked, problems = _tracked_sites(case, bref, g.spacing)
    if problems:
        raise ValueError(next(iter(problems.values())))
    nbh = Neighbourhood(indptr=indptr, indices=indices, shell=shell, reference=reference, partner=partner)
    _readonly(reference, sites, kind, leader_region, tracked, indptr, indices, shell, partner)
    return PBDModel(
        case=case,
        geometry=g,
        reference=reference,
        sites=sites,
        kind=kind,
        n_body=n_body,
        n_frame=n_frame,
        leader_region=leader_region,
        neighbours=nbh,
        frame_matrix=frame_matrix,
        tracked_indices=tracked,
    )


def prescribed(case) -> np.ndarray:
    """(n_regions, 2) bool: which components each leader region prescribes
    ("xy" both; a roller grip "x" or "y" one)."""
    return np.array([r.components for r in case.leaders], dtype=bool).reshape(-1, 2)
