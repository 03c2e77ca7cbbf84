"""The exact equilibrium against the paper's long relaxations (astm_square).

The paper ran astm_square for 150 loading and 2500 relaxation steps (and
then to 10 000) and found a final shape that is not symmetric, which it
could not explain. The exact fixed point of the Jacobi step answers the
question: this module measures how far the saved steps are from it, and
how asymmetric each state is (about the specimen's vertical and horizontal
mid-lines, with the rigid offset the imposed motion adds), and estimates
the relaxation's slowest decay rate from the distances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...case import Case
from ...pbd.model import FOLLOWER
from ..measures.fields import follower_field, follower_history, mirror_map
from ..measures.metrics import displacement_error
from .solve import solve_both

#: The relaxation steps of the paper's dog-bone figures (150 loading and 2500 relaxation steps, then
#: 10 000), set beside the exact fixed point.
PAPER_STEPS = (2650, 10_000)
#: Jacobi steps of the relaxation study, and of its quick version (which ends at the last paper step).
RELAX_STEPS, QUICK_RELAX_STEPS = 100_000, PAPER_STEPS[-1]


@dataclass(frozen=True)
class StateSymmetry:
    """One state: its distance from the fixed point and its asymmetry,
    all RMS over the followers divided by the largest leader displacement."""

    label: str
    step: int
    distance_rms: float
    distance_max: float
    asymmetry_lr: float
    asymmetry_ud: float
    error_fem_rms: float


def _rms(a) -> float:
    a = np.asarray(a)
    n = np.hypot(a[:, 0], a[:, 1])
    n = n[np.isfinite(n)]
    return float(np.sqrt(np.mean(n * n))) if len(n) else float("nan")


def mirror_offset(case: Case) -> tuple[float, float]:
    """Rigid offset of the left-right mirror for a case with two leader
    regions at the two ends (the left one first or last)."""
    d = case.leader_displacements(case.steps)
    if len(d) != 2:
        raise ValueError(f"left-right symmetry needs two leader regions, case {case.name!r} has {len(d)}")
    # a region unbounded to the right (xmax = inf) is the right one
    xs = [r.region.xmax if np.isfinite(r.region.xmax) else np.inf for r in case.leaders]
    left, right = (0, 1) if xs[0] <= xs[1] else (1, 0)
    return (float(d[right, 0] + d[left, 0]), float(d[right, 1] - d[left, 1]))


def symmetry_table(case: Case, model, trajectory, x_eq, u_fem, steps_of_interest) -> list[StateSymmetry]:
    """Rows for the saved steps of interest and the exact equilibrium."""
    ref, kind = np.asarray(model.reference), np.asarray(model.kind)
    scale = case.max_leader_displacement()
    x0, y0, x1, y1 = case.shape.bounds
    off = mirror_offset(case)
    ue = follower_field(ref, x_eq, kind)
    pts = ue.points
    m_lr = mirror_map(pts, axis=0, centre=0.5 * (x0 + x1))
    m_ud = mirror_map(pts, axis=1, centre=0.5 * (y0 + y1))

    def row(label, step, u):
        dist = u - ue.u
        lr = m_lr.defect(u, off)
        ud = m_ud.defect(u)
        n = np.hypot(dist[:, 0], dist[:, 1])
        return StateSymmetry(label, int(step), _rms(dist) / scale, float(n.max()) / scale, _rms(lr) / scale,
                             _rms(ud) / scale, displacement_error(u, u_fem, scale).rms)

    out = []
    steps = np.asarray(trajectory.steps)
    U = follower_history(ref, trajectory.positions, kind)
    for s in steps_of_interest:
        i = np.flatnonzero(steps == s)
        if len(i):
            out.append(row(f"step {s}", s, U[i[0]]))
    out.append(row("exact equilibrium", -1, ue.u))
    return out


def decay_rate(steps, distance) -> float:
    """Slowest-mode decay per step, from a log-linear fit of the distance
    over the last half of the relaxation (after loading)."""
    s, dd = np.asarray(steps, float), np.asarray(distance, float)
    m = (dd > 0) & np.isfinite(dd)
    s, dd = s[m], dd[m]
    if len(s) < 4:
        return float("nan")
    half = s >= s[0] + 0.5 * (s[-1] - s[0])
    if half.sum() < 2:
        return float("nan")
    slope = np.polyfit(s[half], np.log(dd[half]), 1)[0]
    return float(-slope)


def relaxation_run(case: Case, *, steps: int, every: int, extra=()):
    """Build the model, solve the fixed point and run `steps` Jacobi steps
    saving every `every` and the `extra` steps.

    Returns ``(model, x_eq, equilibrium_seconds, trajectory)``; the
    equilibrium time includes building the model.
    """
    s = solve_both(case, run=True, steps=steps, every=every, require_exact=True,
                   save_steps=sorted(set(int(s) for s in extra if 0 < s <= steps)))
    return s.pbd_model, s.x_eq, s.equilibrium_seconds, s.trajectory


def distance_to_fixed_point(case: Case, model, trajectory, x_eq) -> np.ndarray:
    """(S,) RMS distance of the followers from the fixed point `x_eq` at each
    saved step of `trajectory`, over the largest leader displacement."""
    f = np.asarray(model.kind) == FOLLOWER
    u = trajectory.positions[:, f] - x_eq[f]
    return np.sqrt(np.mean(np.sum(u * u, axis=2), axis=1)) / case.max_leader_displacement()
