"""Fused step kernels (numba) of the Jacobi step: the steppers the engine
calls, and the table of what they cover.

Each kernel is one parallel pass over the body's rows that does steps 2
and 3 of `engine.Engine.advance` (followers, then frame) for one rule,
reading the intermediate configuration `u` (2, N) (leaders already moved)
and writing `out` (2, N); no array is allocated per step. Rows whose
neighbours sit at the same index offsets as the row before them (a
lattice column's, `find_runs`) take run kernels that read no neighbour
list and whose loops LLVM vectorises; the others take the CSR path. The
weights are computed in the pass (no operator data is read), the
reference bond vectors come from the reference positions
(``x0_k - x0_j``, bit for bit what `model.Neighbourhood.vector` stores;
a fracture run's bond test, which decides only which path a chunk of
rows takes, uses the run's own vectors, `run_vectors`, with their spread
as a margin), and the summation order is the scipy path's, so the two
backends agree to rounding (the tests hold them to 1e-12).

Adding a rule: write its kernel (same arguments as its neighbours here),
an `_Stepper` method that calls it, and one entry in `KERNELS`. A case
the table does not cover (a rule, a case option or an input this module
does not know) gets no stepper, and the engine keeps its scipy path.

The threading layer is chosen by measurement (benchmarks/bench_pbd.py
``--only threading``): on the shared, loaded 2-core machine numba's
``workqueue`` layer stepped 2-4x faster than OpenMP (whose threads spin
and yield badly under load; TBB is not installed); an explicit
``NUMBA_THREADING_LAYER`` wins.

Modules: `rows` (what the kernels share: threading, the frame pass, the
runs, the serial twins), `distance`, `fracture` (one step kernel each), `energies` (PE1, PE2), `elastic_step` (the elastic rule).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ... import case as _case
from ...rule_kinds import elastic_model, lookup
from . import neohookean_step  # noqa: F401  (the neo-Hookean rule's step, loaded with the kernels)
from .elastic_step import (  # noqa: F401  (read from here by the tests and benchmarks)
    _blocks_general,
    _blocks_of_canonical,
    block_classes,
    elastic_blocks,
)
from .energies import bond_l1_bound, max_pe2, pe1, pe2
from .fracture import run_vectors, step_fracture
from .rows import (  # noqa: F401
    _ROWS,
    PARALLEL_MIN_SITES,
    RUN_KINDS,
    RUN_MIN_ROWS,
    find_runs,
    segment_units,
    twin,
)
from .rows import unsigned as _unsigned
from .distance import step_distance
from .elastic_step import step_elastic, step_elastic_classes

#: name -> the parallel kernel
PARALLEL = {
    "step_distance": step_distance, "step_fracture": step_fracture,
    "step_elastic": step_elastic, "step_elastic_classes": step_elastic_classes,
    "pe1": pe1, "pe2": pe2, "max_pe2": max_pe2, "bond_l1_bound": bond_l1_bound,
}
#: name -> serial twin of every kernel (a parallel call starts numba's
#: thread pool, about 0.1-0.3 ms on the shared 2-core machine whatever the
#: size; a serial call costs a few microseconds: the steppers take the
#: serial twin below `PARALLEL_MIN_SITES` sites)
SERIAL = {name: twin(k) for name, k in PARALLEL.items()}


def variant(name: str, n_sites: int):
    """Kernel `name`, parallel from `PARALLEL_MIN_SITES` sites on, else its serial twin."""
    return PARALLEL[name] if n_sites >= PARALLEL_MIN_SITES else SERIAL[name]


# ---------------------------------------------------------------------------
# Dispatch

#: Fields of the case's dataclasses the kernels implement. A field added
#: later (a new reading, a rule parameter) is fine at its default value;
#: any other value sends the case to the scipy path.
_KNOWN = {
    "Case": {
        "name", "description", "shape", "lattice", "neighbours", "rule", "leaders", "fracture", "steps",
        "saved_steps", "tracked", "figure_field", "gauge", "relax_tol", "fem",
        "relaxation",  # applied around the step (pbd/chebyshev.py), not in it
    },
    "Rule": {"name", "K", "anchored"},
    "Fracture": {"first_shell", "second_shell", "s"},
    "LeaderRegion": {"name", "region", "program", "release_step"},
    "Neighbours": {"k", "second_shell"},
}


def _at_defaults(obj) -> bool:
    """Whether every field of dataclass `obj` outside `_KNOWN` holds its default."""
    known = _KNOWN.get(type(obj).__name__)
    if known is None:
        return False
    for f in dataclasses.fields(obj):
        if f.name in known:
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            return False
        if getattr(obj, f.name) != default:
            return False
    return True


def covers(case) -> bool:
    """Whether the kernels implement `case` (its rule, fracture and options)."""
    if not isinstance(case, _case.Case):
        return False
    kind = lookup(case.rule)
    if kind.weights == "stiffness":
        # `ElasticStepper`: any nu, plane, damping; no fracture, no roller grip;
        # the linear energy only (the neo-Hookean step is numpy's)
        parts = [case, case.neighbours, *case.leaders]
        linear = not elastic_model(case.rule).finite_strain
        return linear and case.fracture is None and all(_at_defaults(p) for p in parts)
    parts = [case, case.rule, case.neighbours, *case.leaders]
    if case.fracture is not None:
        parts.append(case.fracture)
    if not all(_at_defaults(p) for p in parts):
        return False
    return (kind.weights, case.fracture is not None) in KERNELS


class _Stepper:
    """The kernel arguments of one engine, prepared once."""

    def __init__(self, model, broken: np.ndarray, break_step: np.ndarray | None = None, runs: bool = True):
        case = model.case
        nbh = model.neighbours
        self.nb = model.n_body
        self.indptr = _unsigned(np.asarray(nbh.indptr, dtype=np.int64))
        self.indices = _unsigned(nbh.indices)
        self.ref = model.reference
        # segments of rows: runs (`find_runs`; none where `runs` is False:
        # every row then takes the CSR path) and the rows between them
        kinds = np.array(RUN_KINDS if runs else (), dtype=np.int64).reshape(-1, 2)
        self.seg, self.spat, self.sper, self.roff = find_runs(self.indptr, self.indices, self.nb, model.n_sites, kinds,
                                                              RUN_MIN_ROWS, _ROWS)
        self.units = segment_units(self.seg, _ROWS)
        # the reference positions seen flat, (2 N,) (a view: no copy)
        self.ref = np.ascontiguousarray(self.ref)
        self.rt = self.ref.reshape(-1)
        # and as (2, N), for the runs of period 2 of a rule that reads them
        # (`rows.run_helpers`), else (2, 0)
        kind = lookup(case.rule)
        reads = kind.reads_configuration or case.fracture is not None
        self.r2 = np.ascontiguousarray(self.ref.T) if reads and (self.sper == 2).any() else np.zeros((2, 0))
        self.set_frame(model.frame_matrix)
        self.lam = 0.0 if case.rule.anchored else 1.0
        self.K = case.poisson_K
        # da is read only where K != 0 (the Poisson rule): elsewhere an empty
        # array of its type, so the model never computes it
        self.da = model.da if self.K != 0.0 else np.zeros(0)
        self.broken = broken
        f = case.fracture
        if f is not None:
            self.partner = nbh.partner
            self.shell = nbh.shell
            self.t1 = float(f.first_shell)
            self.t2 = float(f.second_shell) if f.second_shell is not None else self.t1
            self.s = float(f.s)
            if break_step is None:
                break_step = np.full(nbh.nnz, -1, dtype=np.int32)
            self.break_step = break_step
            self.l1 = float(variant("bond_l1_bound", model.n_sites)(self.indptr, self.indices, self.ref))
            # rows the last step took through `_fracture_rows`
            self.exact_rows = np.zeros(1, np.int64)
            self.rvec, self.sdev = run_vectors(self.seg, self.spat, self.sper, self.roff, self.indptr, self.indices,
                                               self.ref)
        n = model.n_sites
        self._distance = variant("step_distance", n)
        self._fracture = variant("step_fracture", n)
        self.call = getattr(self, KERNELS[(kind.weights, f is not None)])

    def set_frame(self, F) -> None:
        """Step 3 from frame operator `F` (CSR) from now on."""
        self.fptr, self.fidx, self.fdat = _unsigned(F.indptr), _unsigned(F.indices), F.data

    def distance(self, u, out, lead, t=0):
        self._distance(self.seg, self.spat, self.sper, self.roff, self.indptr, self.indices, self.ref, self.rt, self.r2, u,
                       out, lead, self.lam, self.fptr, self.fidx, self.fdat)
        return 0

    def fracture(self, u, out, lead, t=0, dist=False):
        return int(
            self._fracture(
                self.seg, self.spat, self.sper, self.roff, self.rvec, self.sdev, self.units, self.rt, self.r2, self.indptr, self.indices, self.partner, self.shell, self.t1, self.t2, self.ref, u, out, lead,
                self.broken, self.lam, self.s, dist, self.K, self.da, self.fptr, self.fidx, self.fdat, self.l1,
                self.break_step, t, self.exact_rows,
            )
        )

    def fracture_distance(self, u, out, lead, t=0):
        return self.fracture(u, out, lead, t, True)


#: (the rule kind's weights, fracture?) -> the `_Stepper` method that runs
#: it: distance weights without fracture; any vote rule with fracture. The
#: uniform rules without fracture (barycentre, Poisson) have no kernel:
#: scipy's CSR product steps them as fast (paired, astm_square at a, a/4,
#: a/12: 7 285, 107 829, 950 953 sites, scipy / kernel medians 0.79, 0.63,
#: 1.01, loads 2.5-5.4 on 2 cores).
KERNELS = {
    ("distance", False): "distance",
    ("uniform", True): "fracture",
    ("distance", True): "fracture_distance",
}


def stepper(model, broken: np.ndarray, break_step: np.ndarray | None = None, runs: bool = True):
    """The fused step of `model` as ``f(u, out, lead, t=0) -> newly
    broken``, or None where the kernels do not cover the case (the engine
    then keeps its scipy path). `broken` (nnz,) bool is updated in place,
    and so is `break_step` (nnz,) int32, where given (fracture cases): t at
    each bond broken by the step into t.

    Bonds must break in reverse pairs (as every run of the engine makes
    them); a state with a broken bond whose reverse is intact is left to
    the scipy path. `runs` False: no run kernels (every row on the CSR
    path; the benchmark's "before").
    """
    if not covers(model.case):
        return None
    nbh = model.neighbours
    if model.case.fracture is not None:
        p = nbh.partner
        has = p >= 0
        if not np.array_equal(broken[has], broken[p[has]]):
            return None
    elif broken.any():
        return None
    if nbh.indices.dtype != np.int32 and nbh.indices.dtype != np.int64:
        return None
    if break_step is not None and (break_step.dtype != np.int32 or break_step.shape != broken.shape):
        raise ValueError(f"break_step must be an int32 array of shape {broken.shape}, got {break_step.dtype} {break_step.shape}")
    return _Stepper(model, broken, break_step, runs).call


def positions_pe1(model, x: np.ndarray, broken: np.ndarray | None, out: np.ndarray | None = None) -> np.ndarray:
    """PE1 (N,) of positions `x` (N, 2), as `energy.pe1` (written into `out` if given)."""
    nbh = model.neighbours
    out = np.empty(model.n_sites) if out is None else out
    b = broken if broken is not None and model.case.fracture is not None else np.zeros(0, dtype=bool)
    variant("pe1", model.n_sites)(_unsigned(np.asarray(nbh.indptr, dtype=np.int64)), _unsigned(nbh.indices), np.ascontiguousarray(x, dtype=np.float64),
        model.reference, b, out)
    return out


def displacement_pe2(u_prev: np.ndarray, u: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """PE2 (N,) between two (2, N) displacement arrays, as `energy.pe2` (into `out` if given)."""
    out = np.empty(u.shape[1]) if out is None else out
    variant("pe2", u.shape[1])(u_prev, u, out)
    return out


def displacement_max_pe2(u_prev: np.ndarray, u: np.ndarray) -> float:
    """max PE2 between two (2, N) displacement arrays (the relaxation's stop)."""
    return float(variant("max_pe2", u.shape[1])(u_prev, u))


class ElasticStepper:
    """The elastic rule's fused step around a step operator (no fracture,
    no roller grips): ``f(u, out, lead, t=0) -> 0``. Where the rows' blocks fall
    into few classes (`block_classes`: a uniform lattice and material) the
    step reads each row's class instead of its blocks."""

    def __init__(self, model, A, src):
        self.nb = model.n_body
        bptr, bcol, blk = elastic_blocks(A, model.n_body, model.n_sites)
        self.bptr, self.bcol = _unsigned(bptr), _unsigned(bcol)
        self.src = np.zeros((2, 0)) if src is None else np.ascontiguousarray(np.reshape(src, (2, self.nb)))
        F = model.frame_matrix
        self.fptr, self.fidx, self.fdat = _unsigned(F.indptr), _unsigned(F.indices), F.data
        classes = block_classes(bptr, blk)
        if classes is None:
            self.blk, self.classes = blk, None
            self.kernel = variant("step_elastic", model.n_sites)
        else:
            cls, cptr, cblk = classes
            self.blk, self.classes = None, (_unsigned(cls), _unsigned(cptr), cblk)
            self.kernel = variant("step_elastic_classes", model.n_sites)

    def __call__(self, u, out, lead, t=0):
        if self.classes is None:
            self.kernel(self.bptr, self.bcol, self.blk, self.src, u, out, lead, self.fptr, self.fidx, self.fdat)
        else:
            self.kernel(self.bptr, self.bcol, *self.classes, self.src, u, out, lead, self.fptr, self.fidx, self.fdat)
        return 0

