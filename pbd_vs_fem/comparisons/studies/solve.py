"""One case solved by both engines: the step every study starts from.

`solve_both` builds the PBD model, finds the state to compare (the exact
fixed point where the rule has one, otherwise the last step of the run),
runs the relaxation when asked (the lag curve, the relaxation and cost
studies), takes the followers' field and sets up the FEM field at their
reference positions (no FEM solve happens until the field is evaluated),
on the case itself or with its clamp lines moved (`continuum.clamp_case`).
The comparison, the calibration sweep, the relaxation study and the cost
study all start here; the baselines through the comparison. Its PBD half,
`solve_pbd`, also runs the report's paper-like figures.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields
from typing import Optional

import numpy as np

from ...case import Case
from ..measures import engines
from ..measures.continuum import clamp_case
from ..measures.fields import SiteField, follower_field, follower_mask


@dataclass(frozen=True, eq=False)
class SolvedPBD:
    """The PBD half of `Solved`: a case solved by the PBD engine.

    `pbd_model` the PBD model; `reference` (N, 2) and `kind` (N,) its sites;
    `exact` whether `x_eq` (N, 2) is the exact fixed point (else None);
    `trajectory` the run when one was asked for or needed (else None);
    `positions` (N, 2) the state compared: `x_eq`, or the run's last step.
    `build_seconds` builds the model, `equilibrium_seconds` the build plus
    the direct solve (NaN without one).
    """

    case: Case
    pbd_model: object
    reference: np.ndarray
    kind: np.ndarray
    exact: bool
    x_eq: Optional[np.ndarray]
    trajectory: object
    positions: np.ndarray
    build_seconds: float
    equilibrium_seconds: float

    @property
    def pbd_seconds(self) -> float:
        """Time to the compared PBD state: build and direct solve, or build and run."""
        if self.exact:
            return self.equilibrium_seconds
        return self.build_seconds + float(self.trajectory.seconds)


@dataclass(frozen=True, eq=False)
class Solved(SolvedPBD):
    """A case solved by both engines: the `SolvedPBD` fields, and
    `sites` the followers' reference positions and displacement there;
    `fem_case` the case the FEM side solves (the case, or its clamped
    variant); `field` the FEM field at the followers (`case.fem` settings).
    """

    sites: SiteField
    fem_case: Case
    field: engines.FEMField


def solve_pbd(case: Case, *, run: bool = False, steps: Optional[int] = None, every: Optional[int] = 1,
              save_steps=False, require_exact: bool = False, fixed_point: bool = True) -> SolvedPBD:
    """The PBD half of `solve_both` (same parameters). `fixed_point=False`
    only runs the steps (the paper's figures): no exact solve, no
    comparison, so a case without followers is not refused."""
    P = engines.pbd()
    exact = fixed_point and engines.has_exact_equilibrium(case)
    if require_exact and not exact:
        raise ValueError(f"case {case.name!r} has no exact equilibrium (rule {case.rule.name!r}, "
                         f"fracture {case.fracture is not None}); accepted: a linear rule without fracture")
    t0 = time.perf_counter()
    pbd_model = P.build_model(case)
    build_seconds = time.perf_counter() - t0
    kind = np.asarray(pbd_model.kind)
    reference = np.asarray(pbd_model.reference, dtype=float)
    if fixed_point and not follower_mask(kind).any():
        raise ValueError(f"case {case.name!r} has no follower sites to compare; accepted: a case whose leaders leave followers")
    x_eq, eq_seconds = None, float("nan")
    if exact:
        t0 = time.perf_counter()
        x_eq = np.asarray(P.equilibrium(pbd_model), dtype=float)
        eq_seconds = build_seconds + time.perf_counter() - t0
    trajectory = None
    if run or not exact:
        trajectory = P.run(pbd_model, steps=steps, every=every, progress=False, save_steps=save_steps)
    positions = x_eq if exact else np.asarray(trajectory.positions[-1], dtype=float)
    return SolvedPBD(case, pbd_model, reference, kind, exact, x_eq, trajectory, positions, build_seconds, eq_seconds)


def solve_both(case: Case, *, run: bool = False, steps: Optional[int] = None, every: Optional[int] = 1,
               save_steps=False, require_exact: bool = False, clamp: Optional[str] = None) -> Solved:
    """Solve `case` by both engines; see the module docstring.

    Parameters
    ----------
    run : also run the Jacobi steps (always done when the case has no
        exact equilibrium: the run's last step is then the state compared)
    steps, every, save_steps : of the run (`pbd.run`); steps default to the case's
    require_exact : refuse (ValueError) a case without an exact equilibrium
    clamp : None (the FEM Dirichlet data are the leader boxes as written) or
        a `continuum.clamp_case` convention ("box", "sites", "half")

    A case whose leaders leave no follower has nothing to compare: ValueError.
    """
    p = solve_pbd(case, run=run, steps=steps, every=every, save_steps=save_steps, require_exact=require_exact)
    sites = follower_field(p.reference, p.positions, p.kind)
    if clamp is None:
        fem_case = case
    else:
        fem_case = clamp_case(p.pbd_model, clamp)
    half = {f.name: getattr(p, f.name) for f in fields(SolvedPBD)}
    return Solved(**half, sites=sites, fem_case=fem_case, field=engines.FEMField(fem_case, sites.points))
