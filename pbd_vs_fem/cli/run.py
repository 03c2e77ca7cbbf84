"""`pbd-vs-fem run`: a case's PBD model run and written to a directory."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .. import pbd
from ..case import Case
from ..pbd import rules
from ..pbd.chebyshev import describe as describe_relaxation
from ..io import (claim_output, default_every, earlier_partial_note, output_directory, partial_output, progress_wanted,
                  stage)
from ..pbd.engine import divergence_bound
from ..pbd.inversion import beyond_bound, check_poisson_k
from ..pbd.memory import check_run_memory, estimate_sites
from .common import describe, is_catalogue_name, load_case, memory, nonneg_int, out_dir, positive_int

ALLOW_INVERSION = ("run a case file's Poisson K at or beyond the case's inversion bound (the K at which its relaxed "
                   "state turns a lattice triangle inside out; refused by default, docs/model.md); a catalogue "
                   "case named runs as the paper ran it, with a note")


#: From this many sites (estimated before the build) the model build, the
#: equilibrium solve, the stepping and the writing are announced
#: (`io.stage`): the equilibrium solve passes 2 s there (a square body,
#: benchmarks/bench_pbd.py's, at load 7-8: 5 x 10^4 sites 0.56 s, 2 x 10^5
#: 17.8 s; the build 0.13 and 0.48 s).
STAGE_SITES = 100_000


def write_partial(model, partial, out, why: str) -> str:
    """Write the steps of `partial` (arrays only: values near overflow
    cannot be drawn) as a partial result of a run into `out`
    (`io.partial_output`: in `out`, or beside a finished run there),
    marked partial in PARTIAL.txt, pbd.npz and the .pvd; returns the words
    that say where they are."""
    last = int(partial.steps[-1])
    why = f"{why}; steps 0..{last} kept"
    with partial_output(out, why) as (tmp, where):
        pbd.write_run(model, partial, tmp, figures=False, partial=why)
    kept = f"steps 0..{last} kept in {where / 'pbd.npz'}, marked partial"
    return kept + (f" (the finished run in {Path(out)} is kept)" if where != Path(out) else "")


def _finite_or_raise(case, model, traj, out):
    """A state whose pseudo-energies overflow (finite positions, absurd
    lengths) is a blow-up too: keep the steps before it, then raise."""
    ok = np.isfinite(traj.pe1).all(axis=1) & np.isfinite(traj.pe2).all(axis=1)
    if ok.all():
        return traj
    i = int(np.argmin(ok))
    kept = ""
    if i > 0:
        partial = replace(traj, steps=traj.steps[:i], positions=traj.positions[:i], pe1=traj.pe1[:i],
                          pe2=traj.pe2[:i], broken=traj.broken[:i])
        kept = "; " + write_partial(model, partial, out, f"the pseudo-energies overflow by step {int(traj.steps[i])}")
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
    max_memory: int | None = None,
    allow_inversion: bool = False,
) -> list[str]:
    """Run `case` and write `pbd.npz`, figures and a VTU series into `out`.

    Everything that can be refused (the case, the options, the output path,
    the memory the run would need) is checked, and the output directory's
    lock taken (`io.claim_output`), before any work. The
    directory is written whole (`io.output_directory`): it replaces an
    earlier output directory at `out` entirely, and a failure leaves the old
    one as it was. A Poisson K at or beyond the case's inversion bound
    (`pbd.inversion.check_poisson_k`) is refused unless `allow_inversion`
    (then the summary says so).
    If the state blows up part-way, or the run is interrupted (Ctrl-C,
    SIGTERM), the steps saved before, and for an interrupt the state the
    run had reached, are written as a partial run (`write_partial`: beside
    a finished run at `out`, which is kept), then the error
    (`NumericalError`, or the interrupt, saying what was kept) is raised.
    The step bar shows on a terminal only (`io.progress_wanted`).

    Returns the lines of a short summary.
    """
    if equilibrium and every is not None:
        raise ValueError("--every has no meaning with --equilibrium (it writes the reference and the fixed point "
                         "only); accepted: one of the two")
    with claim_output(out):
        return _run_claimed(case, out, steps=steps, every=every, equilibrium=equilibrium, figures=figures,
                            max_memory=max_memory, allow_inversion=allow_inversion)


def _run_claimed(case, out, *, steps, every, equilibrium, figures, max_memory, allow_inversion):
    """`run_case` once the output directory is claimed."""
    n_steps = case.steps if steps is None else steps
    every = None if equilibrium else (default_every(n_steps) if every is None else every)
    check_run_memory(case, n_steps, every, max_bytes=max_memory, n_saved=2 if equilibrium else None)
    large = estimate_sites(case) >= STAGE_SITES
    if large:
        stage(f"building the PBD model of {case.name} (about {estimate_sites(case):,} sites)")
    model = pbd.build_model(case)
    folds = None  # the note of a Poisson K beyond the bound, when allowed
    if allow_inversion:
        folds = beyond_bound(model)
    else:
        check_poisson_k(model)
    if equilibrium:
        t0 = time.perf_counter()
        if large:
            stage(f"solving the fixed point of {model.n_sites:,} sites")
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
                if large:
                    stage(f"stepping {model.n_sites:,} sites, {n_steps:,} steps")
                bar = None if progress_wanted() else False  # a terminal's
                traj = pbd.run(model, steps=n_steps, every=every, save_steps=True, progress=bar)
        except (pbd.NumericalError, KeyboardInterrupt) as err:
            partial = getattr(err, "partial", None)
            kept = ""
            if partial is not None:
                why = (str(err) or "interrupted") if isinstance(err, KeyboardInterrupt) else str(err)
                if isinstance(err, KeyboardInterrupt):
                    why += f" at step {int(partial.steps[-1])}"
                kept = write_partial(model, partial, out, why)
            if isinstance(err, KeyboardInterrupt):
                # the same kind (Ctrl-C or SIGTERM: the exit status says which), saying what was kept
                said = f"case {case.name!r}: {str(err) or 'interrupted'}; " + (kept or "nothing written")
                raise type(err)(said) from None
            raise pbd.NumericalError(f"case {case.name!r}: {err}" + (f"; {kept}" if kept else ""), partial) from None
        traj = _finite_or_raise(case, model, traj, out)
        measured = traj.relaxation is not None and traj.relaxation["measure"] != "max_pe2"
        how = f"{int(traj.steps[-1])} steps in {traj.seconds:.3f} s" + (
            "" if not traj.converged else " (stopped on the distance to the fixed point)"
            if measured else " (stopped on the PE2 tolerance)"
        )
    if large:
        stage(f"writing {len(traj.steps)} saved steps into {out}")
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
        lines.insert(2, "  " + describe_relaxation(traj.relaxation))
    if folds is not None:
        lines.append(f"  note: {folds}")
    if earlier_partial_note(out) is not None:
        lines.append(f"  {earlier_partial_note(out)}")
    return lines


# ------------------------------------------------------------ the command ---
def add_parser(sub) -> None:
    r = sub.add_parser("run", help="run the PBD model of a case", **describe(
        "Run the lattice PBD model of a case (a catalogue name or a .toml case file) step by step, or solve its "
        "relaxed state directly with --equilibrium, and write the trajectory, its figures and a VTU series.",
        "pbd-vs-fem run astm_square --out out/run --every 10",
        "DIR/pbd.npz             reference, kind (0 leader, 1 follower, 2 frame), steps, positions, pe1, pe2\n"
        "DIR/configuration.png   the saved steps over a PE1 contour (and .pdf)\n"
        "DIR/tracked_x.png       x(t) of the tracked sites, where the case has some\n"
        "DIR/pbd.pvd, pbd_vtu/   the series for ParaView\n"
        "Interrupted (Ctrl-C, SIGTERM) or blown up, it keeps the steps done (interrupted, also the state it had\n"
        "reached): in DIR, or beside it in DIR.partial where DIR holds a finished run, which stays as it was;\n"
        "marked partial by PARTIAL.txt, in pbd.npz (partial, partial_reason, stopped_at) and in pbd.pvd."))
    r.add_argument("case", help="a catalogue name (pbd-vs-fem cases) or a .toml case file")
    r.add_argument("--out", required=True, type=out_dir, metavar="DIR", help="output directory")
    r.add_argument("--every", type=positive_int("--every"),
                   help="save every K-th step, beside step 0, the figure's steps and the last "
                        "(default: about 250 saved steps, K = ceil(steps / 250)); not with --equilibrium")
    r.add_argument("--steps", type=nonneg_int("--steps"), help="number of steps (default: the case's)")
    r.add_argument("--equilibrium", action="store_true", help="solve the relaxed state directly instead of stepping")
    r.add_argument("--no-figures", action="store_true", help="write pbd.npz and the VTU series only")
    r.add_argument("--max-memory", type=memory, metavar="SIZE",
                   help="refuse a run estimated to need more memory than SIZE, e.g. 8G (default: half the memory "
                        "available, or $PBD_VS_FEM_MAX_MEMORY)")
    r.add_argument("--allow-inversion", action="store_true", help=ALLOW_INVERSION)
    r.set_defaults(func=command)


def check_equilibrium(case) -> None:
    """Refuse --equilibrium, before any work, for a case whose relaxed
    state is no fixed point of a linear system (the rule's registry says)."""
    why = None
    if not rules.lookup(case.rule).linear:
        linear = ", ".join(n for n in rules.names() if rules.lookup(n).linear)
        why = f"the rule {case.rule.name!r} is not linear (linear: {linear})"
    elif case.fracture is not None:
        why = "the case has fracture (bonds break along the path, so the relaxed state depends on it)"
    if why is not None:
        raise ValueError(f"case {case.name!r}: --equilibrium needs a relaxed state that is the fixed point of a "
                         f"linear system, and {why}; accepted: the run without --equilibrium (it steps, and stops "
                         "on the PE2 tolerance)")


def command(args) -> int:
    case = load_case(args.case, args.max_memory)
    if args.equilibrium:
        check_equilibrium(case)
    summary = run_case(
        case,
        args.out,
        steps=args.steps,
        every=args.every,
        equilibrium=args.equilibrium,
        figures=not args.no_figures,
        max_memory=args.max_memory,
        allow_inversion=args.allow_inversion or is_catalogue_name(args.case),
    )
    for line in summary:
        print(line)
    return 0
