"""What the fused step kernels share (numba): the threading layer, the
frame pass, the runs of rows with one offset pattern and their helpers,
and the serial twins. How a kernel works, how a rule is added and why
the threading layer set here is numba's ``workqueue`` (measured; an
explicit ``NUMBA_THREADING_LAYER`` wins) is said once, in `kernels`."""

from __future__ import annotations

import math
import os
import types

import numba
import numpy as np
from llvmlite import ir as llvmir
from numba import njit, prange
from numba import types as nbtypes
from numba.core import cgutils
from numba.core.extending import intrinsic
from numba.np.unsafe.ndarray import to_fixed_tuple


#: The threading layer used unless NUMBA_THREADING_LAYER says otherwise.
THREADING_LAYER = "workqueue"
# only where neither the environment nor the program chose one
if "NUMBA_THREADING_LAYER" not in os.environ and numba.config.THREADING_LAYER == "default":
    numba.config.THREADING_LAYER = THREADING_LAYER

_opts = dict(parallel=True, cache=True, nogil=True)
# The functions holding run kernels (`_uniform_segments`,
# `_distance_segments`, `_fracture_unit`) take numpy's error model: a
# division by zero gives inf, with no test and exception branch per row,
# which would keep LLVM from vectorising the runs' loops (an inlined
# function takes its caller's model); no row of theirs divides by zero
# where its result is used.

#: Rows per block (unit, `segment_units`: whole segments of about this many
#: rows) of the fracture kernel, which hands its blocks to its
#: threads as they ask (`_WORKERS`), so that a thread that loses its core
#: for a while holds up only the block it is in; no segment of rows
#: (`find_runs`) is longer. Measured on the shared
#: machine (1e6 sites, square, load 4.8, 300 steps timed in pairs against
#: the kernel before, whose threads took halves of its blocks of 512 rows up
#: front): paired median 0.65 of its time. The same scheme on the
#: barycentre kernel measured the other way (paired medians 1.09-1.16, load
#: 4.5-5; its rows in blocks, taken statically, 1.01-1.14), so the other
#: kernels keep prange over their rows (half to each of two threads). Which
#: thread takes which block changes no row's arithmetic: parallel and
#: serial runs agree bit for bit. (`_fracture_unit` is called once per
#: block: each call increments and decrements every array argument's
#: reference count; what it calls is inlined.)
_ROWS = 4096


@intrinsic
def _fetch_add(typingctx, counter, index, value):
    """counter[index] += value, atomically (a relaxed fetch-and-add);
    returns the value before. `counter` int64, `index` and `value` int64."""
    sig = nbtypes.int64(counter, nbtypes.int64, nbtypes.int64)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [args[1]])
        return builder.atomic_rmw("add", ptr, args[2], "monotonic")

    return sig, codegen


#: Ranges of units of the fracture kernel, one worker each. prange hands each
#: thread a contiguous share of the workers (numba's workqueue layer: half
#: of them to each of two threads); worker w takes the blocks of its own
#: range in order, then those left in ranges w + 1, w + 2, ... (wrapping
#: around), one block at a time from a counter per range. A thread thus
#: runs through its own half of the rows in order, as a static split does
#: (the same locality), then helps with what the other has left. (The
#: thread count is not read inside the kernels: numba.get_num_threads there
#: would keep them out of the on-disk cache.)
_WORKERS = 64


@njit(inline="always", cache=True)
def _workers(nu):
    """Ranges (workers) for `nu` units: at most `_WORKERS`, at least one unit each."""
    return max(1, min(_WORKERS, nu))


@njit(inline="always", cache=True)
def _one_worker(nu):
    """`_workers` of the serial twins (which start no thread)."""
    return 1


@njit(inline="always", cache=True)
def _norm(x, y):
    # sqrt(x^2 + y^2), not hypot: libm's hypot (overflow-safe, not needed at
    # lattice scales) costs ~8x a square root here and does not vectorise;
    # the two differ by an ulp, well inside the backends' 1e-12
    return math.sqrt(x * x + y * y)


@njit(**_opts)
def _frame_pass(nb, out, fptr, fidx, fdat):
    """Step 3: frame site i takes the mean displacement of its assigned
    body sites (the frame matrix's row i)."""
    nf = fptr.shape[0] - 1
    for i in prange(nf):
        sx = 0.0
        sy = 0.0
        for q in range(fptr[i], fptr[i + 1]):
            k = fidx[q]
            sx += fdat[q] * out[0, k]
            sy += fdat[q] * out[1, k]
        out[0, nb + i] = sx
        out[1, nb + i] = sy



# ---------------------------------------------------------------------------
# Runs: rows whose neighbours sit at the same index offsets
#
# Body sites are numbered x-major (model.py), so inside a lattice column
# every row's neighbours k sit at the same offsets k - j as the row before
# it (square: +-1 in the column, +-column length beside it; honeycomb: as
# the row two before it, a column alternating between its basis' two
# sites). A run is a range of consecutive rows of one degree whose offset
# pattern repeats with a period of 1 (or 2) rows (`find_runs`, once per
# stepper); its kernel (`run_helpers` and the factories beside each step kernel, one per (degree, period) in
# `RUN_KINDS`) reads no neighbour list: u[c, j + o] over j is a
# unit-stride stream for each offset o, and LLVM vectorises the loop over
# the run's rows (the loop over the bonds, of constant length, unrolled
# inside it; 4 rows per AVX2 instruction, vector square roots). Each row
# keeps the scalar kernels' arithmetic in their order (no fastmath), so a
# run's rows are bit for bit the CSR path's. Rows outside runs (a column's
# ends, irregular neighbourhoods, degrees without a run kernel) take the
# CSR path.

#: Fewest consecutive rows of one pattern that make a run.
RUN_MIN_ROWS = 8
#: (degree, period) of the run kernels: square and rectangular 4,
#: hexagonal and centred rectangular 6, honeycomb 3 with a period of 2 (a
#: column's rows alternate between the two sites of its basis). Each kind
#: adds about a second to the kernels' first compilation (cached on disk
#: after it).
RUN_KINDS = ((4, 1), (6, 1), (3, 2))


@njit(inline="always", cache=True)
def _same_offsets(indptr, indices, j, e, d):
    """Whether rows j and e both have degree d and the same offsets k - row."""
    a = np.int64(indptr[j])
    a2 = np.int64(indptr[e])
    if np.int64(indptr[e + 1]) - a2 != d:
        return False
    for q in range(d):
        if np.int64(indices[a2 + q]) - e != np.int64(indices[a + q]) - j:
            return False
    return True


@njit(cache=True, nogil=True)
def find_runs(indptr, indices, nb, n_sites, kinds, min_rows, max_rows):
    """The body rows cut into segments: (seg (n_seg + 1,) int64, the
    segments' first rows and nb; spat (n_seg,) int64, where segment s is a
    run the position in `roff` of its offsets, -1 where its rows take the
    CSR path; sper (n_seg,) int64, the run's period P (0 for CSR rows);
    roff uint64, a run of degree d holds roff[spat[s]:spat[s] + P d], k - j
    mod 2^64 for rows j = seg[s] + r (mod P), r = 0 .. P - 1, in bond
    order).

    A run is at least `min_rows` consecutive rows of a (degree, period) in
    `kinds` (m, 2) int64 whose row j + P has row j's degree and offsets;
    period 1 is tried first; a run of period P holds a multiple of P rows.
    No segment holds more than `max_rows` rows (a multiple of every
    period). A run of period 2 reads, in each row, its bonds' candidates of
    the other phase too (`run_helpers`): it starts only where they are sites
    (j + the odd rows' offsets >= 0 in its first row) and ends where they
    still are (< `n_sites` in its last row). `kinds` empty: CSR segments
    only."""
    seg = np.empty(nb + 2, np.int64)
    spat = np.empty(nb + 1, np.int64)
    sper = np.empty(nb + 1, np.int64)
    roff = np.empty(np.int64(indptr[nb]) if nb > 0 else 0, np.uint64)
    ns = 0
    npo = 0
    csr_open = False
    j = 0
    while j < nb:
        a = np.int64(indptr[j])
        d = np.int64(indptr[j + 1]) - a
        e = j + 1
        period = 0
        for x in range(kinds.shape[0]):
            P = kinds[x, 1]
            if kinds[x, 0] != d or period != 0 or j + P > nb:
                continue
            # the first P rows set the pattern (each of degree d), then row e repeats row e - P
            ok = True
            for r in range(1, P):
                if np.int64(indptr[j + r + 1]) - np.int64(indptr[j + r]) != d:
                    ok = False
            if not ok:
                continue
            f = j + P
            while f < nb and f - j < max_rows and _same_offsets(indptr, indices, f - P, f, d):
                f += 1
            f = j + (f - j) // P * P
            if P == 2:
                a1 = np.int64(indptr[j + 1])
                for q in range(d):
                    # row j's candidate of its bond q in phase 1: k - 1, k row j + 1's neighbour
                    if np.int64(indices[a1 + q]) < 1:
                        f = j
                    # the last row's in phase 0: its own offset from row j
                    while f - j >= min_rows and np.int64(indices[a + q]) - j + f - 1 >= n_sites:
                        f -= P
            if f - j >= min_rows:
                period = P
                e = f
        if period > 0:
            seg[ns] = j
            spat[ns] = npo
            sper[ns] = period
            for r in range(period):
                ar = np.int64(indptr[j + r])
                for q in range(d):
                    roff[npo] = np.uint64(indices[ar + q]) - np.uint64(j + r)
                    npo += 1
            ns += 1
            csr_open = False
            j = e
            continue
        # row j takes the CSR path
        if not csr_open or j - seg[ns - 1] >= max_rows:
            seg[ns] = j
            spat[ns] = -1
            sper[ns] = 0
            ns += 1
            csr_open = True
        j += 1
    seg[ns] = nb
    return seg[: ns + 1].copy(), spat[:ns].copy(), sper[:ns].copy(), roff[:npo].copy()


@njit(cache=True, nogil=True)
def segment_units(seg, rows):
    """Segments grouped into units of about `rows` rows each (whole
    segments): (n_units + 1,) int64, unit i the segments
    units[i] <= s < units[i + 1]. The fracture kernel hands its threads
    units."""
    ns = seg.shape[0] - 1
    units = np.empty(ns + 1, np.int64)
    nu = 0
    units[0] = 0
    start = seg[0] if ns > 0 else 0
    for s in range(ns):
        if seg[s + 1] - start >= rows or s == ns - 1:
            nu += 1
            units[nu] = s + 1
            start = seg[s + 1]
    return units[: nu + 1].copy()


@njit(cache=True, nogil=True, inline="always")
def _lead_rows(j0, j1, u, out, lead):
    """Leaders among rows j0 <= j < j1 keep their position."""
    b0 = np.uint64(j0)
    for i in range(j1 - j0):
        j = b0 + np.uint64(i)
        if lead[j]:
            out[0, j] = u[0, j]
            out[1, j] = u[1, j]


@intrinsic
def _pick(typingctx, mask, a, b):
    """Float64 `a` where uint64 `mask` is 0, `b` where it is all ones, by
    bit operations on the two values: the two candidates of a bond of a
    period-2 run (`run_helpers`). Not a select: LLVM turns a select between
    two loads into one load from a selected address, whose index is then
    no longer affine in the row, and that loop stays scalar (it can bound
    neither that load nor its alias check); the bits are the chosen value's
    either way."""
    sig = nbtypes.float64(nbtypes.uint64, nbtypes.float64, nbtypes.float64)

    def codegen(context, builder, signature, args):
        m, x, y = args
        i64 = llvmir.IntType(64)
        xi = builder.bitcast(x, i64)
        yi = builder.bitcast(y, i64)
        r = builder.xor(xi, builder.and_(builder.xor(xi, yi), m))
        return builder.bitcast(r, llvmir.DoubleType())

    return sig, codegen


@njit(cache=True, nogil=True, inline="always")
def _at(a, ka, kb, m):
    """a[ka] where `m` is 0, a[kb] where it is all ones (both read)."""
    return _pick(m, a[ka], a[kb])



def run_helpers(D, P=1):
    """The run kernels of degree `D` and period `P` (closure constants:
    LLVM unrolls the loops over a row's bonds and vectorises the loop over
    the run's rows). Row j0 + i has the offsets off[r D:(r + 1) D], r =
    i mod P; (j1 - j0) a multiple of P. One unit-stride loop over the rows
    for either period: with P = 2 each bond q reads both candidates,
    u[c, j + off[q]] and u[c, j + off[D + q]] (two unit-stride streams), and
    keeps the row's own by its parity (`_pick`, bit for bit the value the
    row reads on the CSR path; `find_runs` keeps the other candidate inside
    the arrays); with P = 1 the two are one and `_pick` folds away (the
    same vector loop as before). The loop over each phase's rows with a
    stride of 2 that this replaces stayed scalar (benchmarks/bench_pbd.py
    times it, commit e8c3534, beside this one). Leaders are computed as
    followers, then overwritten by `_lead_rows` (a select per row inside
    the vector loop measured 1.6-2x its time). `rf` holds the reference
    positions: with P = 1 the model's (N, 2) seen flat (2 N,), x0_k =
    rf[2 k], y0_k = rf[2 k + 1] (unsigned indices: LLVM loads them as
    interleaved pairs, as fast as a (2, N) copy, which would hold 16 B/site
    more); with P = 2 such a copy, (2, N) (`_Stepper.r2`): the two
    candidates' interleaved pairs took 512-bit loads and two permutes each,
    and the copy's rows are plain unit-stride loads (the honeycomb's
    distance-weighted and fracture steps' compute bound, bench_pbd's "cpu"
    column, two runs each at load 2-4: 1.74-1.87 ns/bond reading the flat
    pairs, 1.57-1.59 with the copy; fracture 2.03-2.07, 1.57-1.63)."""
    zero = np.uint64(0)
    unit = np.uint64(1)
    two = np.uint64(2)

    if P == 1:
        @njit(cache=True, nogil=True, inline="always")
        def rx(rf, k):
            return rf[two * k]

        @njit(cache=True, nogil=True, inline="always")
        def ry(rf, k):
            return rf[two * k + unit]
    else:
        @njit(cache=True, nogil=True, inline="always")
        def rx(rf, k):
            return rf[0, k]

        @njit(cache=True, nogil=True, inline="always")
        def ry(rf, k):
            return rf[1, k]

    @njit(cache=True, nogil=True, inline="always")
    def offsets(off):
        # the two phases' offsets (period 1: the same twice)
        ta = to_fixed_tuple(off[0:D], D)
        return (ta, to_fixed_tuple(off[D:2 * D], D)) if P == 2 else (ta, ta)

    @njit(cache=True, nogil=True, inline="always")
    def phase(i):
        # row i of the run: 0 in phase 0, all ones in phase 1
        return zero - (np.uint64(i) & unit) if P == 2 else zero


    return zero, unit, two, rx, ry, offsets, phase



#: Ranges of segments the step kernels hand out (prange: a contiguous share
#: of them to each thread, as a prange over the segments would); one call
#: of the segment function each.
_SPANS = 64


@njit(inline="always", cache=True)
def _spans(ns):
    """Ranges of segments for `ns` segments: at most `_SPANS`."""
    return max(1, min(_SPANS, ns))



def unsigned(a: np.ndarray) -> np.ndarray:
    """Index array `a` (int32 or int64, no negative entry) seen as unsigned
    (a view, no copy). Indexing with an unsigned integer spares numba the
    wraparound of negative indices: 5 instructions a bond instead of 13 in
    the barycentre loop (and LLVM unrolls it), the kernels' main cost."""
    a = np.ascontiguousarray(a)
    return a.view(np.uint32 if a.dtype.itemsize == 4 else np.uint64)


# ---------------------------------------------------------------------------
# Serial twins: the same kernels compiled without `parallel`. A parallel
# call starts numba's thread pool (about 0.1-0.3 ms on the shared 2-core
# machine, whatever the size), a serial call costs a few microseconds: the
# steppers take the serial twin below `PARALLEL_MIN_SITES` sites
# (benchmarks/bench_pbd.py ``--only small`` measures the crossover).

#: From this many sites the steppers run the parallel kernels, below it the
#: serial twins. Measured on the shared 2-core machine at load 5 (ms/step,
#: parallel / serial, square lattice): 101 757 sites barycentre 0.64 / 0.60,
#: distance-weighted 1.72 / 1.66, fracture 2.95 / 2.91; 1 006 005 sites
#: 4.1 / 6.1, 24 / 18, 29 / 48 (two threads against three other loads; on
#: an idle machine the parallel side gains).
PARALLEL_MIN_SITES = 100_000


#: What a serial twin calls instead of the parallel helpers.
def _serial_replacements():
    return {"_frame_pass": _frame_pass_serial, "_workers": _one_worker, "_spans": _one_worker}


def twin(dispatcher, replace=None):
    """`dispatcher`'s Python function compiled serially, its calls to other
    kernels resolved in its module's globals with the parallel helpers
    replaced by their serial twins. The twin has its own qualified name, so
    numba's on-disk cache keeps the two apart (its index key holds the
    bytecode, not the compile flags)."""
    py = dispatcher.py_func
    globs = dict(py.__globals__)
    globs.update(_serial_replacements() if replace is None else replace)
    fn = types.FunctionType(py.__code__, globs, py.__name__ + "_serial", py.__defaults__, py.__closure__)
    fn.__qualname__ = py.__qualname__ + "_serial"
    fn.__doc__ = py.__doc__
    fn.__module__ = py.__module__
    extra = {k: v for k, v in dispatcher.targetoptions.items() if k == "error_model"}
    return njit(cache=True, nogil=True, **extra)(fn)


_frame_pass_serial = twin(_frame_pass, {})
