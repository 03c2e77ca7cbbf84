"""Runs of a case for the claims: the positions at the steps the claims
read, the tracked sites at every step and each bond's break step."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ....case import Case
from ....pbd import Bonds, Engine, build_model
from ....pbd.engine import fixed_point_system

#: The step a claim reads "before fracture": the step just before the
#: run's own first break (each fracture run keeps it).
BEFORE_BREAK = "before break"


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

    def step(self, step) -> int:
        """`step` as a step of this run: a negative one counts from the end
        (-1: the last step run), as a Python index does; None is the last;
        `BEFORE_BREAK` the step before the first bond broke (ValueError
        where none did)."""
        if step is None:
            return self.last
        if step == BEFORE_BREAK:
            broke = self.break_step[self.break_step >= 0]
            if not len(broke):
                raise ValueError(f"no bond of case {self.case.name!r} broke: it has no step before its first break")
            return int(broke.min()) - 1
        s = int(step)
        return self.last + 1 + s if s < 0 else s

    def broken_at(self, step) -> np.ndarray:
        """(nnz,) bool: the bonds broken by `step` (negative: from the end)."""
        return (self.break_step >= 0) & (self.break_step <= self.step(step))

    def at(self, step) -> np.ndarray:
        """(N, 2) positions at `step` (negative: from the end)."""
        s = self.step(step)
        if s not in self.positions:
            raise ValueError(f"step {s} of case {self.case.name!r} was not kept; kept: {sorted(self.positions)}")
        return self.positions[s]

    def pull(self, step) -> float:
        """The largest leader displacement magnitude at `step` (negative: from the end)."""
        d = self.case.leader_displacements(self.step(step))
        return float(np.max(np.hypot(d[:, 0], d[:, 1])))


def simulate(case: Case, until: int, keep=()) -> Run:
    """Run `case` for `until` steps keeping the positions at `keep` (and
    the step before each, for PE2), the tracked sites at every step and
    each bond's break step; and the positions at the step before the first
    break (`BEFORE_BREAK`), whenever it comes."""
    model = build_model(case)
    eng = Engine(model)
    bonds = Bonds.of(model)
    ref = model.reference
    keepset = _kept_steps(keep, until)
    u = np.zeros((2, model.n_sites))
    out = np.empty_like(u)
    idx = np.asarray(model.tracked_indices, dtype=np.int64)
    tracked = np.empty((until + 1, len(idx), 2))
    tracked[0] = ref[idx]
    positions = {0: ref.copy()}
    finite = True
    unbroken = True
    t0 = time.perf_counter()
    with np.errstate(over="ignore", invalid="ignore"):
        for t in range(1, until + 1):
            newly = eng.advance(u, out, t, bonds)
            if newly and unbroken:
                unbroken = False
                positions.setdefault(t - 1, ref + u.T)  # u still holds step t - 1
            tracked[t] = ref[idx] + out[:, idx].T
            if t in keepset:
                x = ref + out.T
                finite &= bool(np.isfinite(x).all())
                positions[t] = x
            u, out = out, u
    return Run(case, model, positions, bonds.steps(), tracked, until, time.perf_counter() - t0, finite)



def _kept_steps(keep, until: int) -> set:
    """`keep` within 0..until, the last step, and the step before each (for PE2)."""
    keepset = {int(s) for s in keep if 0 <= s <= until} | {until}
    return keepset | {s - 1 for s in keepset if s > 0}


@dataclass(frozen=True)
class SweepSystem:
    """The Gauss-Seidel sweep of one case: the followers `fol` in sweep
    order, the leaders `lid`, the solve of (I - L) for the strictly lower
    part L of the followers' block, its upper part `Up`, the block `B` that
    reads the leaders and the follower source `c`."""

    fol: np.ndarray
    lid: np.ndarray
    lower: object
    Up: sp.csr_matrix
    B: sp.csr_matrix
    c: np.ndarray


def sweep_system(model, until: int, reverse: bool) -> SweepSystem:
    """The sweep of `model` with the leaders of step `until`, in site order
    (`reverse`: from the right), on the frame-eliminated fixed-point system."""
    Weff, c = fixed_point_system(model)
    lead = model.leaders_at(until)
    fol, lid = np.flatnonzero(~lead), np.flatnonzero(lead)
    if reverse:
        fol = fol[::-1]
    A = Weff[fol][:, fol].tocsr()
    Lo = sp.tril(A, -1, format="csc")
    lower = spla.splu((sp.identity(len(fol), format="csc") - Lo).tocsc(), permc_spec="NATURAL")
    return SweepSystem(fol, lid, lower, sp.triu(A, 0, format="csr"), Weff[fol][:, lid].tocsr(), c[fol])


def _leader_votes(case: Case, model, lid, B, until: int):
    """(ul, B ul) of each step 1..until, the product taken anew only where
    the leaders moved since the step before (the same array otherwise)."""
    disp = case.leader_displacements(np.arange(until + 1))  # the same numbers as step by step
    region = model.leader_region[lid]
    ul = bl = None
    for t in range(1, until + 1):
        if bl is None or not np.array_equal(disp[t], disp[t - 1]):
            ul = disp[t][region]
            bl = B @ ul
        yield ul, bl


def _body_displacements(model, sw: SweepSystem, uf, ul) -> np.ndarray:
    """(n_body, 2) displacements of the followers `uf` and the leaders `ul`."""
    ub = np.zeros((model.n_body, 2))
    ub[sw.fol], ub[sw.lid] = uf, ul
    return ub


def _tracked_reader(model, sw: SweepSystem, idx: np.ndarray):
    """``read(uf, ul, into)``: the tracked sites' positions `into` (n_tracked, 2)
    from the followers' and the leaders' displacements (no body array assembled)."""
    ref = model.reference[idx]
    where = np.full(model.n_body, -1, dtype=np.int64)
    where[sw.fol], where[sw.lid] = np.arange(len(sw.fol)), np.arange(len(sw.lid))
    is_f = np.isin(idx, sw.fol)
    tf, tl = np.flatnonzero(is_f), np.flatnonzero(~is_f)
    pf, pl = where[idx[tf]], where[idx[tl]]

    def read(uf, ul, into):
        into[tf] = ref[tf] + uf[pf]
        into[tl] = ref[tl] + ul[pl]

    return read


def _sites_at(model, ub: np.ndarray) -> np.ndarray:
    """(N, 2) positions: the body's displacements `ub`, the frame following them."""
    u = np.zeros((model.n_sites, 2))
    u[: model.n_body] = ub
    if model.n_frame:
        u[model.n_body:] = model.frame_matrix @ ub
    return model.reference + u


def simulate_gauss_seidel(case: Case, until: int, keep, reverse: bool = False) -> Run:
    """The relaxation with a Gauss-Seidel sweep instead of the Jacobi step:
    followers updated one after the other in site order (x-major, from the
    left; `reverse` from the right), each reading its neighbours' newest
    positions. Linear rules without fracture only: one triangular solve per
    step on the frame-eliminated fixed-point system."""
    model = build_model(case)
    sw = sweep_system(model, until, reverse)
    ref = model.reference
    idx = np.asarray(model.tracked_indices, dtype=np.int64)
    keepset = _kept_steps(keep, until)
    uf = np.zeros((len(sw.fol), 2))
    positions = {0: ref.copy()}
    tracked = np.empty((until + 1, len(idx), 2))
    tracked[0] = ref[idx]
    K = case.poisson_K
    lateral = K * model.da[sw.fol]
    read_tracked = _tracked_reader(model, sw, idx)
    t0 = time.perf_counter()
    for t, (ul, bl) in enumerate(_leader_votes(case, model, sw.lid, sw.B, until), start=1):
        uf = sw.lower.solve(np.asfortranarray(sw.Up @ uf + bl + sw.c))  # both components in one solve
        if K:
            uf[:, 1] += lateral * uf[:, 0]
        read_tracked(uf, ul, tracked[t])
        if t in keepset:
            positions[t] = _sites_at(model, _body_displacements(model, sw, uf, ul))
    return Run(case, model, positions, np.full(model.neighbours.nnz, -1), tracked, until, time.perf_counter() - t0)
