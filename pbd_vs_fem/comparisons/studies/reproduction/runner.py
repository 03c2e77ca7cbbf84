"""`reproduce`: the catalogue run under each reading, every claim evaluated.

A run is keyed by the case and the part of the reading that changes its
model (`effective_reading`), so a reading that changes nothing for a case
reuses its run. Options that act only once a bond breaks (the fictitious
placement, unbreakable leader bonds) wait for the run without them and
reuse it where it broke nothing.
"""

from __future__ import annotations

import os
import resource
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

from ....catalogue import get_case
from .claims import CLAIMS, QUICK_CASES, claim_steps, references, run_length
from .pair import PAIR_VARIANTS, pair_jobs, pair_rows
from .readings import READINGS, apply_reading, effective_reading, parse_reading
from .runs import simulate
from .variants import VARIANTS, variant_cases
from .verdicts import Reproduction, verdicts_for
from .workers import run_jobs

#: Options that change nothing until a bond breaks.
INERT_UNBROKEN = {("fracture.fictitious", "reference"), ("fracture.leader_bonds", False)}
#: The pair's runs that are the catalogue's own: (pair variant, its reading's effective key).
PAIR_FROM_CATALOGUE = (("paper (default reading)", ()), ("frame static", (("frame.rule", "static"),)))
PAIR_CASES = (("dog", "astm_square"), ("rect", "astm_square_rectangle"))


def cpu_seconds() -> float:
    """User and system CPU time of this process and its finished children."""
    return sum(getattr(resource.getrusage(w), f) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
               for f in ("ru_utime", "ru_stime"))


def _without_inert(key):
    """A run key less the options that change nothing until a bond breaks."""
    n, eff = key
    return (n, tuple(kv for kv in eff if kv not in INERT_UNBROKEN))


def _task(job):
    """One run of `reproduce` (a top-level function: it runs in a worker),
    and its figure where `figure` draws one."""
    key, case0, rdict, figure, path = job
    case = apply_reading(case0, rdict)
    keep = set(case.saved_steps) | {s for s in claim_steps(case0.name) if s >= 0}
    run = simulate(case, run_length(case0), keep)
    return key, (run, figure(run, path) if figure is not None and path is not None else None)


@dataclass
class Plan:
    """The distinct runs of a reproduction: `cell` maps (reading, case) to
    a run key (case, effective reading), `jobs` each key to (case, reading
    dict), `waiting` a key with inert options to the run it may reuse."""

    cell: dict = field(default_factory=dict)
    jobs: dict = field(default_factory=dict)
    waiting: dict = field(default_factory=dict)


def parse_readings(readings) -> tuple[tuple[str, dict], ...]:
    """(name, dict) of each reading spec (`parse_reading`) or pair; default every reading of `READINGS`."""
    specs = list(READINGS) if readings is None else list(readings)
    rd = tuple(parse_reading(r) if isinstance(r, str) else (r[0], dict(r[1])) for r in specs)
    if len({n for n, _ in rd}) != len(rd):
        raise ValueError(f"readings named twice: {[n for n, _ in rd]}; accepted: each reading once")
    return rd


def plan_runs(rd, objs: dict) -> Plan:
    """The distinct runs that the cells (reading, case) need."""
    plan = Plan()
    for rname, rdict in rd:
        for n, case in objs.items():
            k = (n, effective_reading(case, rdict))
            plan.cell[(rname, n)] = k
            plan.jobs.setdefault(k, (n, rdict))
    for k in list(plan.jobs):
        base = _without_inert(k)
        if base != k:
            plan.waiting[k] = base
            plan.jobs.setdefault(base, (base[0], dict(base[1])))
    return plan


def _longest_first(keys, objs):
    # a fracture run costs about four times an elastic one of the same length
    return sorted(keys, key=lambda k: -run_length(objs[k[0]]) * (4 if objs[k[0]].fracture is not None else 1))


def _run_jobs_of(plan: Plan, keys, objs, figure, figure_dir):
    ids = {k: i for i, k in enumerate(plan.jobs)}

    def job(k):
        n, rdict = plan.jobs[k]
        path = None if figure_dir is None else Path(figure_dir) / f"{n}_{ids[k]:03d}.png"
        return _task, (k, objs[n], rdict, figure, path)

    return [job(k) for k in _longest_first(keys, objs)]


def _variant_jobs(objs, variants):
    """The runs of each variant (`VARIANTS`) under the default reading: its
    key (case, (("variant", name),)) and the job, for every case it changes."""
    out = []
    for name in variants:
        for n, case in variant_cases(VARIANTS[name], objs).items():
            out.append((_task, ((n, (("variant", name),)), case, {}, None, None)))
    return out


def variant_verdicts(done: dict, plan: Plan, names, variants) -> tuple:
    """(variant name, Verdict) of each claim under the default reading that
    reads a case the variant changes (its own or one it compares with)."""
    default = {n: done[plan.cell[("default", n)]][0] for n in names}
    out = []
    for vname in variants:
        changed = {n: done[(n, (("variant", vname),))][0] for n in names if (n, (("variant", vname),)) in done}
        if not changed:
            continue
        same = default | changed
        for n in names:
            reads = {n} | {c.versus for cl in CLAIMS.get(n, ()) for c in cl.every_condition() if c.versus}
            if reads & set(changed):
                out.extend((vname, v) for v in verdicts_for(n, "default", same))
    return tuple(out)


def run_catalogue(plan: Plan, objs, pair_study: bool, *, jobs, scheduler, progress, figure, figure_dir, variants=()):
    """The runs of `plan` ({key: (Run, figure path)}), of each variant in
    `variants` (keyed (case, (("variant", name),))) and of the ASTM pair
    ({(variant, "dog" | "rect"): Run}, the catalogue's own runs reused)."""
    reuse = {}
    if pair_study:
        for variant, eff in PAIR_FROM_CATALOGUE:
            for which, n in PAIR_CASES:
                if (n, eff) in plan.jobs:
                    reuse[(variant, which)] = (n, eff)
    extra = [j for j in pair_jobs(None) if j[1][0] not in reuse] if pair_study else []
    first = [k for k in plan.jobs if k not in plan.waiting]
    done = {}
    try:
        done.update(run_jobs(_run_jobs_of(plan, first, objs, figure, figure_dir) + _variant_jobs(objs, variants)
                             + extra, jobs, scheduler=scheduler, progress=progress))
        _fracture_readings(plan, objs, done, jobs=jobs, scheduler=scheduler, progress=progress, figure=figure,
                           figure_dir=figure_dir)
    except KeyboardInterrupt as err:  # hand on every run finished so far
        done.update(getattr(err, "partial", None) or {})
        err.partial = done
        raise
    pair = {k: done.pop(k) for k in list(done) if k[0] in PAIR_VARIANTS and k[1] in ("dog", "rect")}
    pair.update({pk: done[rk][0] for pk, rk in reuse.items()})
    return done, pair


def _fracture_readings(plan: Plan, objs, done: dict, *, jobs, scheduler, progress, figure, figure_dir) -> None:
    """The runs that wait on a reading about fracture: the same run as the
    default where that broke nothing, run anew where it did (into `done`)."""
    rest = []
    for k, base in plan.waiting.items():
        if done[base][0].break_step.max(initial=-1) >= 0:
            rest.append(k)
        else:
            done[k] = done[base]
    done.update(run_jobs(_run_jobs_of(plan, rest, objs, figure, figure_dir), jobs, scheduler=scheduler,
                         progress=progress, desc="reproduce (fracture readings)"))


def _verdicts(readings, names, plan: Plan, done: dict) -> tuple:
    """Every claim's verdict under each of `readings`, from the runs `done`."""
    out = []
    for rname, _ in readings:
        same = {n: done[plan.cell[(rname, n)]][0] for n in names}
        for n in names:
            out.extend(verdicts_for(n, rname, same))
    return tuple(out)


def reproduce(*, quick: bool = False, readings=None, cases=None, progress: bool = True, jobs: Optional[int] = None,
              scheduler: Optional[str] = None, pair_study: Optional[bool] = None,
              figure: Optional[Callable] = None, figure_dir=None, variants=None) -> Reproduction:
    """Run the catalogue under each reading and evaluate every claim.

    Parameters
    ----------
    readings : reading specs (`parse_reading`) or (name, dict) pairs;
        default every reading of `READINGS`
    cases : catalogue names (default: all, or `QUICK_CASES`); the cases
        their claims compare with are added
    jobs : worker processes (default: all cores; 1 runs here)
    scheduler : address of a Dask distributed scheduler to run on instead
    pair_study : run the ASTM pair search too (default: for the whole catalogue)
    figure, figure_dir : ``figure(run, path) -> path`` draws each run's
        figure into `figure_dir` (in the worker that ran it)
    variants : names of `VARIANTS` tried under the default reading
        (default: all, where the default reading is among `readings`)
    """
    t0, c0 = time.perf_counter(), cpu_seconds()
    rd = parse_readings(readings)
    names = references(list(cases) if cases is not None else list(QUICK_CASES if quick else CLAIMS))
    objs = {n: get_case(n) for n in names}
    plan = plan_runs(rd, objs)
    pair_study = (not quick and cases is None) if pair_study is None else pair_study
    variants = tuple(VARIANTS if variants is None else variants) if ("default", {}) in rd else ()
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise ValueError(f"unknown variants {unknown}; accepted: {', '.join(VARIANTS)}")
    try:
        done, pair_runs = run_catalogue(plan, objs, pair_study, jobs=jobs, scheduler=scheduler, progress=progress,
                                        figure=figure, figure_dir=figure_dir, variants=variants)
    except KeyboardInterrupt as err:  # the readings whose runs all finished, evaluated, go with the interrupt
        done = getattr(err, "partial", None) or {}
        finished = tuple((r, d) for r, d in rd if all(plan.cell[(r, n)] in done for n in names))
        err.partial = Reproduction(_verdicts(finished, names, plan, done), finished, tuple(names),
                                   {c: done[k][1] for c, k in plan.cell.items() if k in done and c[0] in dict(finished)},
                                   time.perf_counter() - t0, len({id(r) for r in done.values()}),
                                   cpu_seconds=cpu_seconds() - c0) if finished else None
        raise
    verdicts = _verdicts(rd, names, plan, done)
    figures = {cell: done[k][1] for cell, k in plan.cell.items()}
    varied = variant_verdicts(done, plan, names, variants)
    pair = tuple(pair_rows(pair_runs, list(PAIR_VARIANTS))) if pair_study else ()
    n = min(jobs or os.cpu_count() or 1, len(plan.jobs))
    where = (f"the Dask cluster at {scheduler}, whose CPU time is not counted" if scheduler
             else f"{n} worker processes" if n > 1 else "this process")
    return Reproduction(verdicts, rd, tuple(names), figures, time.perf_counter() - t0,
                        len({id(r) for r in done.values()}), pair, cpu_seconds() - c0, where, varied)
