"""Cost of PBD against FEM at equal accuracy.

The paper claims its PBD is cheaper than FE analysis. Cost only compares
at equal accuracy, and each method's accuracy is measured against its own
converged answer on the same case:

- PBD, the paper's way: Jacobi relaxation from the reference state; its
  error at step t is the RMS distance of the followers from the exact
  fixed point (the state infinitely many steps would reach). The exact
  fixed point itself, solved directly, is the other PBD option.
- FEM: the RMS distance, at the same follower sites, of the solution on a
  mesh of size h from a reference solution (P2 on a finer mesh).

Both errors are divided by the largest leader displacement. For each
tolerance the table gives the cheapest time each method needs to get
within it; the smallest tolerances are those the two models' own
disagreement makes relevant (the error left at ν_fit).

The relaxation itself has two methods (`[relaxation] method`): the
paper's Jacobi steps and their Chebyshev semi-iteration once the leaders
stop (`pbd.chebyshev`). `relaxation_steps` counts the steps each needs,
from the reference state (the loading steps included), to come within a
tolerance of the fixed point (RMS distance over the followers / pull,
measured every step against the computed fixed point); where a run does
not arrive within its step budget the count is extrapolated on the
slowest mode from the distance it left, n + log(tol / d_n) / log(rho),
and says so (an upper estimate: the faster modes left in d_n decay
faster than rho).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from ...case import Case, Relaxation
from ...pbd import chebyshev
from ..measures import engines
from ..measures.fields import follower_history
from .solve import solve_both


@dataclass(frozen=True)
class RelaxationCost:
    """Distance to the fixed point along a relaxation: `steps` (S,),
    `distance_rms` (S,) (/ d), `seconds_per_step`, `equilibrium_seconds`
    (build + direct solve)."""

    steps: np.ndarray
    distance_rms: np.ndarray
    seconds_per_step: float
    equilibrium_seconds: float

    def seconds_to(self, tol: float) -> float:
        """Time to first get within `tol` (NaN if the run never did)."""
        hit = np.flatnonzero(self.distance_rms <= tol)
        return float(self.steps[hit[0]] * self.seconds_per_step) if len(hit) else float("nan")

    def steps_to(self, tol: float) -> float:
        hit = np.flatnonzero(self.distance_rms <= tol)
        return float(self.steps[hit[0]]) if len(hit) else float("nan")


@dataclass(frozen=True)
class FEMCost:
    """FEM runs: `order` (R,), `h` (R,), `dofs` (R,), `seconds` (R,) (mesh,
    assembly, solve and evaluation at the sites), `error_rms` (R,) against
    the reference (P2 at `reference_h`)."""

    order: np.ndarray
    h: np.ndarray
    dofs: np.ndarray
    seconds: np.ndarray
    error_rms: np.ndarray
    reference_h: float

    def seconds_to(self, tol: float) -> tuple[float, str]:
        ok = np.flatnonzero(self.error_rms <= tol)
        if not len(ok):
            return float("nan"), "none"
        i = ok[np.argmin(self.seconds[ok])]
        return float(self.seconds[i]), f"P{int(self.order[i])} h = {self.h[i]:g}"


def relaxation_cost(case: Case, *, max_steps: int, every: int) -> RelaxationCost:
    """Run the case's PBD relaxation for `max_steps` and measure its
    distance to the exact equilibrium every `every` steps."""
    # the leaders stay at their final displacement from case.steps on
    s = solve_both(case, run=True, steps=max_steps, every=every, require_exact=True)
    tr = s.trajectory
    u = follower_history(s.reference, tr.positions, s.kind)
    dist = np.sqrt(np.mean(np.sum((u - s.sites.u) ** 2, axis=2), axis=1)) / case.max_leader_displacement()
    return RelaxationCost(np.asarray(tr.steps), dist, float(tr.seconds) / max(int(tr.steps[-1]), 1),
                          s.equilibrium_seconds)


def fem_cost(case: Case, points: np.ndarray, *, nu: float, runs=((1, 4.0), (1, 2.0), (1, 1.0), (2, 4.0), (2, 2.0), (2, 1.0)),
             reference_h: float = 0.5) -> FEMCost:
    """Time and error (against P2 at `reference_h`) of linear FEM runs
    ``(order, h)`` at `points`. Each time is one cold run (the FEM side's
    caches emptied first): meshing, assembly, factorisation, solve and
    evaluation."""
    d = case.leader_displacements(case.steps)
    scale = case.max_leader_displacement()
    ref = engines.fem_solve_case(case, model="linear", nu=nu, order=2, h=reference_h).displacement_at(points)
    rows = []
    for order, h in runs:
        engines.fem_clear_caches()
        t0 = time.perf_counter()
        sol = engines.fem_solve_case(case, model="linear", nu=nu, order=order, h=h, leader_displacements=d)
        u = sol.displacement_at(points)
        sec = time.perf_counter() - t0
        e = float(np.sqrt(np.mean(np.sum((u - ref) ** 2, axis=1))) / scale)
        rows.append((order, h, sol.n_dofs, sec, e))
    a = np.array(rows, dtype=float)
    return FEMCost(a[:, 0].astype(int), a[:, 1], a[:, 2].astype(int), a[:, 3], a[:, 4], reference_h)


def cost_table(relax: RelaxationCost, fem: FEMCost, tolerances) -> list[dict]:
    """Rows: tolerance, PBD relaxation steps and seconds, PBD direct seconds,
    cheapest FEM run and its seconds."""
    out = []
    for tol in tolerances:
        fs, which = fem.seconds_to(tol)
        out.append({
            "tolerance": float(tol),
            "pbd_relaxation_steps": relax.steps_to(tol),
            "pbd_relaxation_seconds": relax.seconds_to(tol),
            "pbd_equilibrium_seconds": relax.equilibrium_seconds,
            "fem_run": which,
            "fem_seconds": fs,
        })
    return out


@dataclass(frozen=True)
class RelaxationSteps:
    """Steps of one relaxation method to within `tol` of the fixed point.

    `steps` the count (from the reference state, loading included): the
    step the run stopped at where `measured`, else the slowest-mode
    extrapolation from `distance` after `run_steps`; `rho` the spectral
    radius that extrapolation uses (the method's: the plain step's, or the
    centred step's for Chebyshev; NaN where the run arrived and no
    spectrum was needed); `seconds` the run's wall time.
    """

    case: str
    method: str
    tol: float
    steps: float
    measured: bool
    run_steps: int
    distance: float
    rho: float
    seconds: float

    def describe(self) -> str:
        if self.measured:
            return f"{self.method}: {int(self.steps)} steps (measured)"
        return (f"{self.method}: about {self.steps:.3g} steps (extrapolated on the slowest mode, rho = 1 - "
                f"{1.0 - self.rho:.3g}, from the distance {self.distance:.3g} left after {self.run_steps} steps)")


def relaxation_steps(case: Case, method: str, tol: float, max_steps: int) -> RelaxationSteps:
    """Run `case` under relaxation `method` with `Relaxation.tol` = `tol`
    for at most `max_steps` steps and count the steps to within `tol` of
    the fixed point (see the module docstring)."""
    relaxed = dataclasses.replace(case, relaxation=Relaxation(method, tol=tol))
    model = engines.pbd().build_model(relaxed)
    t0 = time.perf_counter()
    tr = engines.pbd().run(model, steps=max_steps, every=None, progress=False)
    seconds = time.perf_counter() - t0
    rep = tr.relaxation
    n = int(tr.steps[-1])
    d = math.nan if rep["value"] is None else float(rep["value"])
    if rep["stopped"]:
        return RelaxationSteps(case.name, method, tol, float(n), True, n, d, float(rep.get("rho", math.nan)), seconds)
    spec = chebyshev.relaxation_spectrum(model, chebyshev.last_change(case) + 1)
    rho = spec.rho_centred if chebyshev.METHODS[method].accelerated else spec.rho
    steps = n + math.log(tol / d) / math.log(rho) if d > tol and 0 < rho < 1 else math.nan
    return RelaxationSteps(case.name, method, tol, steps, False, n, d, rho, seconds)


#: The cases, tolerance and step budgets of the relaxation step counts (the
#: report's, docs/numbers.json's): Jacobi gets 100 000 steps (the report's
#: relaxation), Chebyshev the case's own steps (the paper's 2650).
STEP_CASES = ("astm_square", "astm_square_elastic")
STEP_TOL = 1e-3
STEP_BUDGETS = {"jacobi": 100_000, "chebyshev": None}


def relaxation_step_table(cases, tol: float = STEP_TOL, budgets=None) -> list[RelaxationSteps]:
    """`relaxation_steps` of every case (`Case` objects) under every method
    of `budgets` (method -> step budget; None: the case's own steps)."""
    budgets = STEP_BUDGETS if budgets is None else budgets
    return [relaxation_steps(case, method, tol, case.steps if n is None else n)
            for case in cases for method, n in budgets.items()]
