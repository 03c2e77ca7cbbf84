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


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during a run; the message says which steps were kept."""


def _finite_or_raise(case, model, traj, out):
    """A state whose pseudo-energies overflow (finite positions, absurd
    lengths) is a blow-up too: keep the steps before it, then raise."""
    from dataclasses import replace

    from . import pbd
    from .io import output_directory

    ok = np.isfinite(traj.pe1).all(axis=1) & np.isfinite(traj.pe2).all(axis=1)
    if ok.all():
        return traj
    i = int(np.argmin(ok))
    kept = ""
    if i > 0:
        partial = replace(traj, steps=traj.steps[:i], positions=traj.positions[:i], pe1=traj.pe1[:i],
                          pe2=traj.pe2[:i], broken=traj.broken[:i])
        with output_directory(out) as tmp:
            pbd.write_run(model, partial, tmp, figures=False)
        kept = f"; steps 0..{int(traj.steps[i - 1])} kept in {Path(out) / 'pbd.npz'}"
    raise pbd.NumericalError(
        f"case {case.name!r}: the pseudo-energies overflow by step {int(traj.steps[i])} (bond lengths beyond "
        f"floating point); accepted: smaller leader displacements{kept}"
    )


def run_case(
    case: Case,
    out,
    *,
    steps: int | None = None,
    every: int | None = None,
    equilibrium: bool = False,
    figures: bool = True,
    progress: bool | None = None,
    max_memory: int | None = None,
    allow_inversion: bool = False,
) -> list[str]:
    """Run `case` and write `pbd.npz`, figures and a VTU series into `out`.

    Everything that can be refused (the case, the options, the output path,
    the memory the run would need) is checked before any work. The
    directory is written whole (`io.output_directory`): it replaces an
    earlier output directory at `out` entirely, and a failure leaves the old
    one as it was. A Poisson K at or beyond the case's inversion bound
    (`pbd.inversion.check_poisson_k`) is refused unless `allow_inversion`
    (then the summary says so).
    If the state blows up part-way, or the run is
    interrupted (Ctrl-C), the steps completed before are written, then the
    error (`NumericalError`, `Interrupted`) is raised.

    Returns the lines of a short summary.
    """
    from . import pbd
    from .io import check_output_target, output_directory
    from .pbd.memory import check_run_memory

    if equilibrium and every is not None:
        raise ValueError("--every has no meaning with --equilibrium (it writes the reference and the fixed point "
                         "only); accepted: one of the two")
    check_output_target(out)
    n_steps = case.steps if steps is None else steps
    every = None if equilibrium else (default_every(n_steps) if every is None else every)
    check_run_memory(case, n_steps, every, max_bytes=max_memory, n_saved=2 if equilibrium else None)
    model = pbd.build_model(case)
    from .pbd.inversion import beyond_bound, check_poisson_k

    folds = None  # the note of a Poisson K beyond the bound, when allowed
    if allow_inversion:
        folds = beyond_bound(model)
    else:
        check_poisson_k(model)
    if equilibrium:
        from .pbd.engine import divergence_bound

        t0 = time.perf_counter()
        try:
            x = pbd.equilibrium(model)
        except (RuntimeError, np.linalg.LinAlgError, ArithmeticError) as e:
            raise pbd.NumericalError(f"case {case.name!r}: the fixed-point system cannot be solved ({e}); "
                                     "accepted: a smaller rule.K, or a run without --equilibrium") from None
        seconds = time.perf_counter() - t0
        m = float(np.abs(x - model.reference).max(initial=0.0))
        if not m <= divergence_bound(model):
            raise pbd.NumericalError(f"case {case.name!r}: the fixed point is not a usable state (a displacement of "
                                     f"{m:.3g}); accepted: a smaller rule.K")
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
        try:
            # overflow is caught as a NumericalError below, not warned about
            with np.errstate(over="ignore", invalid="ignore"):
                traj = pbd.run(model, steps=n_steps, every=every, save_steps=True, progress=progress)
        except (pbd.NumericalError, KeyboardInterrupt) as err:
            partial = getattr(err, "partial", None)
            kept = ""
            if partial is not None:
                # the arrays only: values near overflow cannot be drawn
                with output_directory(out) as tmp:
                    pbd.write_run(model, partial, tmp, figures=False)
                kept = f"steps 0..{int(partial.steps[-1])} kept in {Path(out) / 'pbd.npz'}"
            if isinstance(err, KeyboardInterrupt):
                raise Interrupted(f"case {case.name!r}: interrupted; " + (kept or "nothing written")) from None
            raise pbd.NumericalError(f"case {case.name!r}: {err}" + (f"; {kept}" if kept else ""), partial) from None
        traj = _finite_or_raise(case, model, traj, out)
        measured = traj.relaxation is not None and traj.relaxation["measure"] != "none"
        how = f"{int(traj.steps[-1])} steps in {traj.seconds:.3f} s" + (
            "" if not traj.converged else " (stopped on the distance to the fixed point)"
            if measured and traj.relaxation["stopped"] else " (stopped on the PE2 tolerance)"
        )
    with output_directory(out) as tmp:
        files = pbd.write_run(model, traj, tmp, figures=figures)
    n_lead = int(np.count_nonzero(model.kind == pbd.LEADER))
    n_fol = int(np.count_nonzero(model.kind == pbd.FOLLOWER))
    lines = [
        f"{case.name}: {model.n_sites} sites ({n_lead} leaders, {n_fol} followers, {model.n_frame} frame), {how}",
        f"  saved {len(traj.steps)} steps; final max PE1 {float(traj.pe1[-1].max()):.4g}, "
        f"broken bonds {int(traj.broken[-1])}",
        f"  wrote {len(files)} files into {Path(out)}",
    ]
    if traj.relaxation is not None:
        lines.insert(2, "  " + pbd.chebyshev.describe(traj.relaxation))
    if folds is not None:
        lines.append(f"  note: {folds}")
    return lines
