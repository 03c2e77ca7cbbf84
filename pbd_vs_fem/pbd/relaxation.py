"""Relaxation runs: the case's Jacobi steps from the reference (or a given
state), the steps saved on a schedule, stopping on a tolerance of max PE2
once the leaders rest (`run`)."""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass

import numpy as np
from tqdm.auto import tqdm

from . import chebyshev, fast, rules
from .energy import pe1 as _pe1
from .energy import pe2 as _pe2
from .engine import Engine, NumericalError, _check_finite, _disp, divergence_bound
from .fixed_point import equilibrium
from .model import PBDModel
from .state import Bonds, State, Trajectory


def run(
    model: PBDModel,
    steps: int | None = None,
    every: int | None = 1,
    tol: float | None = None,
    progress: bool | None = None,
    save_steps=False,
    state: State | None = None,
    backend: str = "auto",
    pe1: bool = True,
) -> Trajectory:
    """Run the case's Jacobi steps and keep a trajectory.

    Parameters
    ----------
    steps : number of steps (default ``case.steps``)
    every : save every `every`-th step (step 0 and the last step always);
        None saves only those two
    tol : stop once max PE2 < tol after the leaders stopped (default
        ``case.relax_tol``; None runs all steps)
    progress : tqdm bar; None shows one if the run looks longer than ~3 s
    save_steps : True adds the case's ``saved_steps``; an iterable adds those
    state : start from this state (default the reference; its bonds are
        copied, never written)
    backend : 'auto' (default: 'numba' from `auto_kernel_min_sites` sites on),
        'numba' (fused kernels where they cover the case) or 'scipy'
    pe1 : False leaves the trajectory's PE1 NaN (not computed at the saved
        steps, for a caller that reads only positions); PE2 and the
        stopping test are the same
    """
    case = model.case
    steps, tol, extra = _options(case, steps, every, tol, save_steps)
    t0 = 0 if state is None else state.t
    eng = Engine(model, None if state is None else state.broken, backend)
    bonds = Bonds.of(model, state)
    # from the reference configuration: no copy of it held during the run
    u = np.zeros((2, model.n_sites)) if state is None else _disp(model, state.positions)
    state = None
    rec = _Saved(model.n_sites, _saved_bound(t0, t0 + steps, every, extra))
    record = _Recorder(model, rec, bonds, kernels=eng.kernel is not None, pe1=pe1)
    record(t0, u)
    start = time.perf_counter()
    schedule = _Schedule(first=t0, last=t0 + steps, every=every, extra=frozenset(extra), tol=tol, progress=progress)
    exact = rules.has_exact_equilibrium(case) and not bonds.broken.any()
    relaxer = chebyshev.Relaxer(model, t0, t0 + steps, (lambda: equilibrium(model)) if exact else None, tol)
    reached: dict = {}  # the state the stepping loop has reached, for an interrupt
    try:
        t, u, converged, prev = _relax(model, eng, bonds, u, schedule, record, relaxer, reached)
    except (NumericalError, KeyboardInterrupt) as err:
        # Ctrl-C, like a blow-up, keeps the steps saved so far on the
        # exception; Ctrl-C also the state the loop had reached
        current = reached.get("tu") if isinstance(err, KeyboardInterrupt) else None
        err.partial = _partial(rec, record, bonds, current, time.perf_counter() - start)
        raise
    seconds = time.perf_counter() - start
    if rec.steps[rec.n - 1] != t:
        record(t, u)
    relaxed = relaxer.report(t, u, prev, converged)
    u = prev = None  # the trajectory's arrays come without the displacements
    return _trajectory(rec, bonds, None, seconds, converged, relaxed)


def _options(case, steps, every, tol, save_steps) -> tuple:
    """`run`'s options checked, with the case's defaults: (steps, tol, the
    extra steps saved)."""
    steps = case.steps if steps is None else steps
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
        raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
    if every is not None and (isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1):
        raise ValueError(f"every must be an integer >= 1 or None, got {every!r}")
    tol = case.relax_tol if tol is None else tol
    if tol is not None and not (tol > 0 and math.isfinite(tol)):
        raise ValueError(f"tol must be a positive number, got {tol!r}")
    extra = set()
    if save_steps is True:
        extra = set(case.saved_steps)
    elif save_steps:
        extra = {int(s) for s in save_steps}
    return steps, tol, extra


class _Recorder:
    """Saves a step of a run into its `_Saved` rows: the positions, PE1
    and PE2 (by the fused kernels where the run steps with them) and the
    number of broken pairs of `bonds`."""

    def __init__(self, model: PBDModel, rec: "_Saved", bonds: Bonds, kernels: bool, pe1: bool):
        self.model, self.rec, self.bonds = model, rec, bonds
        self.kernels, self.pe1 = kernels, pe1

    def __call__(self, t: int, u: np.ndarray, prev: np.ndarray | None = None) -> None:
        """Save step t (displacements `u`; `prev` those at t-1 for PE2, None: zero)."""
        rec = self.rec
        i = rec.row()
        try:
            self._write(i, t, u, prev)
        except BaseException:  # Ctrl-C while saving: the row is not kept
            rec.n -= 1
            raise

    def _write(self, i, t, u, prev):
        model, rec, broken = self.model, self.rec, self.bonds.broken
        x = rec.positions[i]
        np.add(model.reference, u.T, out=x)
        rec.steps[i] = t
        if not self.pe1:
            rec.pe1[i] = np.nan
        elif not self.kernels:
            rec.pe1[i] = _pe1(model, x, broken)
        else:
            fast.load_kernels().positions_pe1(model, x, broken, out=rec.pe1[i])
        if prev is None:
            rec.pe2[i] = 0.0
        elif not self.kernels:
            rec.pe2[i] = _pe2(prev.T, u.T)
        else:
            fast.load_kernels().displacement_pe2(prev, u, out=rec.pe2[i])
        # (the pair ids are computed on first use: not where no bond breaks)
        rec.broken[i] = int(np.unique(model.neighbours.pair[broken]).size) if broken.any() else 0


def _trajectory(rec: "_Saved", bonds: Bonds, state: State | None, seconds: float, converged: bool = False,
                relaxed=None) -> Trajectory:
    """The run's `Trajectory` from its saved rows; `state` None: the final
    state is the last saved step (its positions the trajectory's last row,
    its bonds the run's: not copies, the run ends here)."""
    rec.trim()
    break_step = bonds.steps()
    if state is None:
        state = State(int(rec.steps[-1]), rec.positions[-1], bonds.broken, break_step)
    return Trajectory(
        steps=rec.steps,
        positions=rec.positions,
        pe1=rec.pe1,
        pe2=rec.pe2,
        broken=rec.broken,
        seconds=seconds,
        state=state,
        converged=converged,
        break_step=break_step,
        relaxation=relaxed,
    )


def _partial(rec: "_Saved", record: _Recorder, bonds: Bonds, current: tuple | None, seconds: float) -> Trajectory:
    """The trajectory an interrupted or blown-up run hands out: the steps
    saved so far and, on Ctrl-C, `current`, the step the loop had reached
    and its u (its PE2 NaN: the step before it is not kept). Bonds that a
    step in hand broke after it stay intact."""
    if current is not None and bonds.break_step is not None:
        later = bonds.break_step > current[0]
        bonds.broken[later], bonds.break_step[later] = False, -1
    if current is not None and current[0] > rec.steps[rec.n - 1]:
        with contextlib.suppress(KeyboardInterrupt):
            record(*current)
            rec.pe2[rec.n - 1] = np.nan
    steps = bonds.steps()
    last_saved = State(int(rec.steps[rec.n - 1]), rec.positions[rec.n - 1].copy(), bonds.broken.copy(), steps.copy())
    return _trajectory(rec, bonds, last_saved, seconds)


@dataclass(frozen=True)
class _Schedule:
    """What `run` asks of its stepping loop: the steps it takes
    (`first` + 1 .. `last`), the ones it saves (every `every`-th, those in
    `extra`, and `last`), when it stops early (max PE2 < `tol` once the
    leaders have stopped) and whether it shows a progress bar (None: if the
    run looks longer than ~3 s)."""

    first: int
    last: int
    every: int | None
    extra: frozenset
    tol: float | None
    progress: bool | None

    def saves(self, t: int) -> bool:
        return (self.every is not None and t % self.every == 0) or t in self.extra or t == self.last


def _saved_bound(t0: int, last: int, every: int | None, extra: set) -> int:
    """How many steps a run from t0 to last can save: step t0, the
    multiples of `every`, the `extra` steps, the last and a stop step."""
    n = 3 + (last // every - t0 // every if every is not None else 0)
    return n + sum(1 for s in extra if t0 < s <= last and (every is None or s % every))


class _Saved:
    """The saved steps of a run, written in place into arrays allocated for
    `bound` steps at most (no list of per-step arrays stacked at the end,
    which held every saved step twice). Capacity grows by a sixteenth (at
    least a row) up to the bound and is trimmed at the end, with
    ``ndarray.resize``: a realloc, which for large arrays remaps pages
    rather than copying them."""

    def __init__(self, n_sites: int, bound: int):
        self.bound = bound
        self.n = 0
        cap = min(bound, 2)
        self.steps = np.empty(cap, dtype=np.int64)
        self.positions = np.empty((cap, n_sites, 2))
        self.pe1 = np.empty((cap, n_sites))
        self.pe2 = np.empty((cap, n_sites))
        self.broken = np.empty(cap, dtype=np.int64)

    def _resize(self, cap: int) -> None:
        for name in ("steps", "positions", "pe1", "pe2", "broken"):
            a = getattr(self, name)
            a.resize((cap,) + a.shape[1:], refcheck=False)

    def row(self) -> int:
        """The index of the next saved step (capacity grown as needed)."""
        if self.n == len(self.steps):
            n = len(self.steps)
            self._resize(min(self.bound, n + max(1, n // 16)))
        self.n += 1
        return self.n - 1

    def trim(self) -> None:
        if self.n != len(self.steps):
            self._resize(self.n)


def _relax(model: PBDModel, eng: Engine, bonds: Bonds, u: np.ndarray, schedule: _Schedule, record, relaxer,
           reached: dict | None = None) -> tuple:
    """The stepping loop of `run`, from displacements `u` (2, N) and
    `bonds` at step ``schedule.first`` (the bonds a step breaks are written
    into `bonds`); `record(t, u, u_prev)` keeps a saved step;
    `relaxer` (`chebyshev.Relaxer`) turns each step after the leaders stop
    into its method's and may stop the run. Returns (last step, its u,
    converged, the u of the step before or None). The loop's state is t, u
    and the scratch arrays made here; `u` may be overwritten.
    `reached["tu"]`, where given, is the last step done and its u (not a
    copy), whenever the loop can be interrupted."""
    reached = {} if reached is None else reached
    case = model.case
    t0, last, tol, progress = schedule.first, schedule.last, schedule.tol, schedule.progress
    t = t0
    out = np.empty_like(u)
    # the scipy path's stopping measure needs a work array; the kernels do not
    diff = np.empty_like(u) if eng.kernel is None and tol is not None else None
    steps = last - t0
    loading = case.loading_steps
    check_every_step = rules.lookup(case.rule).lateral
    bar = None
    converged = False
    bound = divergence_bound(model)
    start = time.perf_counter()
    reached["tu"] = (t, u)
    while t < last:
        t += 1
        eng.advance(u, out, t, bonds)
        stop = relaxer.after_step(t, u, out)
        if check_every_step:
            _check_finite(model, out, t, bound)
        want = schedule.saves(t)
        if stop:
            pass
        elif tol is not None and t > loading and eng.kernel is not None:
            stop = fast.load_kernels().displacement_max_pe2(u, out) < tol
        elif tol is not None and t > loading:
            np.subtract(out, u, out=diff)
            np.square(diff, out=diff)
            stop = bool(np.sqrt((diff[0] + diff[1]).max(initial=0.0)) < tol)
        if want or stop:
            _check_finite(model, out, t, bound)
            record(t, out, u)
        u, out = out, u
        reached["tu"] = (t, u)  # (no interrupt is taken between these two lines: no call, no jump)
        if stop:
            converged = True
            break
        if bar is None and progress is not False:
            el = time.perf_counter() - start
            if progress or ((t - t0 >= 50 or el > 1.0) and el / (t - t0) * steps > 3.0):
                bar = tqdm(total=steps, initial=t - t0, desc=case.name, unit="step", leave=False)
        elif bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    _check_finite(model, u, t, bound)
    return t, u, converged, (out if t > t0 else None)
