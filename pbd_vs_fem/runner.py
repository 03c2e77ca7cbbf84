"""`pbd-vs-fem run`: a case's PBD model run and written to a directory."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from .case import Case

#: Default number of saved steps of a run (beside the figure's own steps):
#: enough for smooth time series of the tracked sites, small on disk.
DEFAULT_SAVES = 250


def default_every(steps: int) -> int:
    """Save every K-th step so that about `DEFAULT_SAVES` steps are kept."""
    return max(1, math.ceil(steps / DEFAULT_SAVES))


def run_case(
    case: Case,
    out,
    *,
    steps: int | None = None,
    every: int | None = None,
    equilibrium: bool = False,
    figures: bool = True,
    progress: bool | None = None,
) -> list[str]:
    """Run `case` and write `pbd.npz`, figures and a VTU series into `out`.

    Everything that can be refused (the case, the options) is checked before
    the directory is touched. If the state turns non-finite part-way, the
    steps completed before are written, then the error is raised.

    Returns the lines of a short summary.
    """
    from . import pbd

    model = pbd.build_model(case)
    n_steps = case.steps if steps is None else steps
    if equilibrium:
        t0 = time.perf_counter()
        x = pbd.equilibrium(model)
        seconds = time.perf_counter() - t0
        traj = pbd.Trajectory(
            steps=np.array([0, n_steps], dtype=np.int64),
            positions=np.stack([model.reference, x]),
            pe1=np.stack([np.zeros(model.n_sites), pbd.pe1(model, x)]),
            pe2=np.zeros((2, model.n_sites)),
            broken=np.zeros(2, dtype=np.int64),
            seconds=seconds,
            state=pbd.State(n_steps, x, np.zeros(model.neighbours.nnz, dtype=bool)),
            converged=True,
        )
        how = f"exact equilibrium (fixed point) in {seconds:.3f} s"
    else:
        every = default_every(n_steps) if every is None else every
        try:
            # overflow is caught as a NumericalError below, not warned about
            with np.errstate(over="ignore", invalid="ignore"):
                traj = pbd.run(model, steps=n_steps, every=every, save_steps=True, progress=progress)
        except pbd.NumericalError as err:
            kept = ""
            if err.partial is not None:
                # the arrays only: values near overflow cannot be drawn
                pbd.write_run(model, err.partial, out, figures=False)
                kept = f"; steps 0..{int(err.partial.steps[-1])} kept in {Path(out) / 'pbd.npz'}"
            raise pbd.NumericalError(f"case {case.name!r}: {err}{kept}", err.partial) from None
        how = f"{int(traj.steps[-1])} steps in {traj.seconds:.3f} s" + (
            " (stopped on the PE2 tolerance)" if traj.converged else ""
        )
    files = pbd.write_run(model, traj, out, figures=figures)
    n_lead = int(np.count_nonzero(model.kind == pbd.LEADER))
    n_fol = int(np.count_nonzero(model.kind == pbd.FOLLOWER))
    lines = [
        f"{case.name}: {model.n_sites} sites ({n_lead} leaders, {n_fol} followers, {model.n_frame} frame), {how}",
        f"  saved {len(traj.steps)} steps; final max PE1 {float(traj.pe1[-1].max()):.4g}, "
        f"broken bonds {int(traj.broken[-1])}",
        f"  wrote {len(files)} files into {Path(out)}",
    ]
    return lines
