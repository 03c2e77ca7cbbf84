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
    keepset = {int(s) for s in keep if 0 <= s <= until} | {until}
    keepset |= {s - 1 for s in keepset if s > 0}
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



def simulate_gauss_seidel(case: Case, until: int, keep, reverse: bool = False) -> Run:
    """The relaxation with a Gauss-Seidel sweep instead of the Jacobi step:
    followers updated one after the other in site order (x-major, from the
    left; `reverse` from the right), each reading its neighbours' newest
    positions. Linear rules without fracture only: one triangular solve per
    step on the frame-eliminated fixed-point system."""
    model = build_model(case)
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
    c_fol, lateral, region = c[fol], K * model.da[fol], model.leader_region[lid]
    t0 = time.perf_counter()
    for t in range(1, until + 1):
        ul = case.leader_displacements(t)[region]
        uf = lu.solve(np.asfortranarray(Up @ uf + B @ ul + c_fol))  # both components in one solve
        if K:
            uf[:, 1] += lateral * uf[:, 0]
        ub[fol], ub[lid] = uf, ul
        tracked[t] = ref[idx] + ub[idx]
        if t in keepset:
            u = np.zeros((model.n_sites, 2))
            u[:nb] = ub
            if model.n_frame:
                u[nb:] = model.frame_matrix @ ub
            positions[t] = ref + u
    return Run(case, model, positions, np.full(model.neighbours.nnz, -1), tracked, until, time.perf_counter() - t0)
