"""Fused step kernels (numba) of the Jacobi step.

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
"""

from __future__ import annotations

import dataclasses
import math
import os
import types

import numba
import numpy as np
from numba import njit, prange
from llvmlite import ir as llvmir
from numba import types as nbtypes
from numba.core import cgutils
from numba.core.extending import intrinsic
from numba.np.unsafe.ndarray import to_fixed_tuple

from ... import case as _case
from ...rule_kinds import lookup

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
# stepper); its kernel (`_make_run`, one per (degree, period) in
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
    the other phase too (`_make_run`): it starts only where they are sites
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
    period-2 run (`_make_run`). Not a select: LLVM turns a select between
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


def _make_run(D, P=1):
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

    @njit(cache=True, nogil=True, inline="always")
    def uniform_run(j0, j1, off, u, out, lead, src, has_src, K, da, coupled):
        # step_uniform's rows j0 <= j < j1
        w = 1.0 / D
        u0 = u[0]
        u1 = u[1]
        o0 = out[0]
        o1 = out[1]
        s0 = src[0]
        s1 = src[1]
        b0 = np.uint64(j0)
        ta, tb = offsets(off)
        if has_src or coupled:
            for i in range(j1 - j0):
                j = b0 + np.uint64(i)
                m = phase(i)
                if has_src:
                    sx = s0[j]
                    sy = s1[j]
                else:
                    sx = 0.0
                    sy = 0.0
                for q in range(D):
                    ka = j + ta[q]
                    kb = j + tb[q]
                    sx += w * _at(u0, ka, kb, m)
                    sy += w * _at(u1, ka, kb, m)
                if coupled:
                    sy += (K * da[j]) * sx
                o0[j] = sx
                o1[j] = sy
        else:
            for i in range(j1 - j0):
                j = b0 + np.uint64(i)
                m = phase(i)
                sx = 0.0
                sy = 0.0
                for q in range(D):
                    ka = j + ta[q]
                    kb = j + tb[q]
                    sx += w * _at(u0, ka, kb, m)
                    sy += w * _at(u1, ka, kb, m)
                o0[j] = sx
                o1[j] = sy
        _lead_rows(j0, j1, u, out, lead)

    @njit(cache=True, nogil=True, inline="always", error_model="numpy")
    def distance_run(j0, j1, off, rf, u, out, lead, lam):
        # step_distance's rows j0 <= j < j1; False where a row's neighbours
        # all sit on it (the caller then redoes the rows on the CSR path,
        # which votes uniformly there)
        u0 = u[0]
        u1 = u[1]
        o0 = out[0]
        o1 = out[1]
        b0 = np.uint64(j0)
        ta, tb = offsets(off)
        ok = True
        if lam == 0.0:
            for i in range(j1 - j0):
                j = b0 + np.uint64(i)
                m = phase(i)
                ujx = u0[j]
                ujy = u1[j]
                rjx = rx(rf, j)
                rjy = ry(rf, j)
                rs = 0.0
                ax = 0.0
                ay = 0.0
                for q in range(D):
                    ka = j + ta[q]
                    kb = j + tb[q]
                    ukx = _at(u0, ka, kb, m)
                    uky = _at(u1, ka, kb, m)
                    d = _norm(_pick(m, rx(rf, ka), rx(rf, kb)) - rjx + ukx - ujx,
                              _pick(m, ry(rf, ka), ry(rf, kb)) - rjy + uky - ujy)
                    rs += d
                    ax += d * ukx
                    ay += d * uky
                ok &= rs > 0.0
                inv = 1.0 / rs
                o0[j] = ax * inv
                o1[j] = ay * inv
        else:
            for i in range(j1 - j0):
                j = b0 + np.uint64(i)
                m = phase(i)
                ujx = u0[j]
                ujy = u1[j]
                rjx = rx(rf, j)
                rjy = ry(rf, j)
                rs = 0.0
                ax = 0.0
                ay = 0.0
                ex_s = 0.0
                ey_s = 0.0
                for q in range(D):
                    ka = j + ta[q]
                    kb = j + tb[q]
                    ukx = _at(u0, ka, kb, m)
                    uky = _at(u1, ka, kb, m)
                    ex = _pick(m, rx(rf, ka), rx(rf, kb)) - rjx
                    ey = _pick(m, ry(rf, ka), ry(rf, kb)) - rjy
                    d = _norm(ex + ukx - ujx, ey + uky - ujy)
                    rs += d
                    ax += d * ukx
                    ay += d * uky
                    ex_s += d * ex
                    ey_s += d * ey
                ok &= rs > 0.0
                inv = 1.0 / rs
                o0[j] = ax * inv + ex_s * inv
                o1[j] = ay * inv + ey_s * inv
        _lead_rows(j0, j1, u, out, lead)
        return ok

    @njit(cache=True, nogil=True, inline="always", error_model="numpy")
    def fracture_run(j0, j1, off, ev, dev, q0, broken, t1, t2, l1, rf, u, out, lead, dist, K, da, coupled):
        # `_fracture_rows` of an anchored rule on rows j0 <= j < j1, bonds
        # q0 <= q < q0 + (j1 - j0) D, where none of these bonds is broken
        # and the short-bond test proves every one intact (so none breaks
        # now, and the usual row's arithmetic is the whole rule); False
        # (`out` partly written) otherwise: the caller then runs
        # `_fracture_rows` on these rows. Without distance weights the
        # test takes the run's reference bond vectors `ev` (`run_vectors`:
        # x's then y's, in `off`'s order), which no row's bond vector
        # x0_k - x0_j leaves by more than `dev` (a margin of 2 dev), so
        # it reads no reference position
        anyb = False
        bq = np.uint64(q0)  # unsigned: no wraparound test, a vector OR (0.79 -> 0.02 ns a flag)
        for i in range((j1 - j0) * D):
            anyb |= broken[bq + np.uint64(i)]
        if anyb:
            return False
        u0 = u[0]
        u1 = u[1]
        o0 = out[0]
        o1 = out[1]
        tmax = max(t1, t2)
        tmin = min(t1, t2)
        w = 1.0 / D
        b0 = np.uint64(j0)
        ta, tb = offsets(off)
        ok = True
        if not dist:
            ea, eb = offsets(ev[0:P * D])
            fa, fb = offsets(ev[P * D:2 * P * D])
            tdev = tmin - 2.0 * dev
            for i in range(j1 - j0):
                j = b0 + np.uint64(i)
                m = phase(i)
                ujx = u0[j]
                ujy = u1[j]
                c = tdev - 3e-9 * (tmax + l1 + abs(ujx) + abs(ujy))
                c2 = c * c * (1.0 - 1e-12) if c > 0.0 else -1.0
                ax = 0.0
                ay = 0.0
                for q in range(D):
                    ka = j + ta[q]
                    kb = j + tb[q]
                    ukx = _at(u0, ka, kb, m)
                    uky = _at(u1, ka, kb, m)
                    gx = _pick(m, ea[q], eb[q]) + ukx - ujx
                    gy = _pick(m, fa[q], fb[q]) + uky - ujy
                    ok &= gx * gx + gy * gy < c2
                    ax += w * ukx
                    ay += w * uky
                if coupled:
                    ay += (K * da[j]) * ax
                o0[j] = ax
                o1[j] = ay
        else:
            for i in range(j1 - j0):
                j = b0 + np.uint64(i)
                m = phase(i)
                ujx = u0[j]
                ujy = u1[j]
                rjx = rx(rf, j)
                rjy = ry(rf, j)
                c = tmin - 3e-9 * (tmax + l1 + abs(ujx) + abs(ujy))
                c2 = c * c * (1.0 - 1e-12) if c > 0.0 else -1.0
                rs = 0.0
                for q in range(D):
                    ka = j + ta[q]
                    kb = j + tb[q]
                    gx = _pick(m, rx(rf, ka), rx(rf, kb)) - rjx + _at(u0, ka, kb, m) - ujx
                    gy = _pick(m, ry(rf, ka), ry(rf, kb)) - rjy + _at(u1, ka, kb, m) - ujy
                    s2 = gx * gx + gy * gy
                    ok &= s2 < c2
                    rs += math.sqrt(s2)
                # the general path of `_fracture_rows` with no bond
                # broken and anchored votes: weights d / rs, the source
                # terms all 0
                ok &= rs > 0.0
                sx = 0.0
                sy = 0.0
                for q in range(D):
                    ka = j + ta[q]
                    kb = j + tb[q]
                    ukx = _at(u0, ka, kb, m)
                    uky = _at(u1, ka, kb, m)
                    wq = _norm(_pick(m, rx(rf, ka), rx(rf, kb)) - rjx + ukx - ujx,
                               _pick(m, ry(rf, ka), ry(rf, kb)) - rjy + uky - ujy) / rs
                    sx += wq * ukx
                    sy += wq * uky
                sx += 0.0 * ujx
                sy += 0.0 * ujy
                if coupled:
                    sy += (K * da[j]) * sx
                o0[j] = sx
                o1[j] = sy
        _lead_rows(j0, j1, u, out, lead)
        return ok

    return uniform_run, distance_run, fracture_run


_uniform_run4, _distance_run4, _fracture_run4 = _make_run(4)
_uniform_run6, _distance_run6, _fracture_run6 = _make_run(6)
# honeycomb: a column's rows alternate between two patterns
_uniform_run3p2, _distance_run3p2, _fracture_run3p2 = _make_run(3, 2)


@njit(cache=True, nogil=True, inline="always")
def _uniform_rows(j0, j1, indptr, indices, u, out, lead, src, has_src, K, da, coupled):
    """step_uniform's rows j0 <= j < j1 on the CSR path."""
    for j in range(j0, j1):
        if lead[j]:
            out[0, j] = u[0, j]
            out[1, j] = u[1, j]
            continue
        a = indptr[j]
        b = indptr[j + 1]
        w = 1.0 / (b - a)
        if has_src:
            sx = src[0, j]
            sy = src[1, j]
        else:
            sx = 0.0
            sy = 0.0
        for q in range(a, b):
            k = indices[q]
            sx += w * u[0, k]
            sy += w * u[1, k]
        if coupled:
            sy += (K * da[j]) * sx
        out[0, j] = sx
        out[1, j] = sy


@njit(cache=True, nogil=True, error_model="numpy")
def _uniform_segments(s0, s1, seg, spat, sper, roff, indptr, indices, u, out, lead, src, K, da):
    """Segments s0 <= s < s1 of `step_uniform` (compiled once, called by the
    parallel kernel and its serial twin alike: the run kernels inlined into
    a parallel loop cost its first compilation seconds more)."""
    nb = indptr.shape[0] - 1
    has_src = src.shape[1] == nb
    coupled = K != 0.0
    for s in range(s0, s1):
        j0 = seg[s]
        j1 = seg[s + 1]
        p = spat[s]
        per = sper[s]
        d = np.int64(indptr[j0 + 1] - indptr[j0])
        if p >= 0 and d == 4 and per == 1:
            _uniform_run4(j0, j1, roff[p:p + 4], u, out, lead, src, has_src, K, da, coupled)
        elif p >= 0 and d == 6 and per == 1:
            _uniform_run6(j0, j1, roff[p:p + 6], u, out, lead, src, has_src, K, da, coupled)
        elif p >= 0 and d == 3 and per == 2:
            _uniform_run3p2(j0, j1, roff[p:p + 6], u, out, lead, src, has_src, K, da, coupled)
        else:
            _uniform_rows(j0, j1, indptr, indices, u, out, lead, src, has_src, K, da, coupled)


#: Ranges of segments the step kernels hand out (prange: a contiguous share
#: of them to each thread, as a prange over the segments would); one call
#: of the segment function each.
_SPANS = 64


@njit(inline="always", cache=True)
def _spans(ns):
    """Ranges of segments for `ns` segments: at most `_SPANS`."""
    return max(1, min(_SPANS, ns))


@njit(**_opts)
def step_uniform(seg, spat, sper, roff, indptr, indices, u, out, lead, src, K, da, fptr, fidx, fdat):
    """Barycentre and Poisson rules without fracture: the mean of the votes,
    plus the source term `src` (2, n_body) of literal votes (a (2, 0) array
    when anchored), then y += K da x (K = 0: barycentre). Segments
    (`find_runs`) in parallel: runs on their degree's run kernel, the
    other rows on the CSR path."""
    nb = indptr.shape[0] - 1
    ns = seg.shape[0] - 1
    nw = _spans(ns)
    for w in prange(nw):
        _uniform_segments(w * ns // nw, (w + 1) * ns // nw, seg, spat, sper, roff, indptr, indices, u, out, lead, src, K,
                          da)
    _frame_pass(nb, out, fptr, fidx, fdat)


@njit(cache=True, nogil=True, inline="always")
def _distance_rows(j0, j1, indptr, indices, ref, u, out, lead, lam):
    """step_distance's rows j0 <= j < j1 on the CSR path."""
    for j in range(j0, j1):
        if lead[j]:
            out[0, j] = u[0, j]
            out[1, j] = u[1, j]
            continue
        a = indptr[j]
        b = indptr[j + 1]
        ujx = u[0, j]
        ujy = u[1, j]
        rs = 0.0
        ax = 0.0
        ay = 0.0
        ex_s = 0.0
        ey_s = 0.0
        if lam == 0.0:
            # anchored: the weighted bond vectors are not needed (two
            # accumulators fewer; at 1e6 sites, load 8, this put the kernel
            # level with bench_pbd's plain one: 30.7 / 29.6 ms square,
            # 50.7 / 53.8 ms hexagonal)
            for q in range(a, b):
                k = indices[q]
                d = _norm(ref[k, 0] - ref[j, 0] + u[0, k] - ujx, ref[k, 1] - ref[j, 1] + u[1, k] - ujy)
                rs += d
                ax += d * u[0, k]
                ay += d * u[1, k]
        else:
            for q in range(a, b):
                k = indices[q]
                ex = ref[k, 0] - ref[j, 0]
                ey = ref[k, 1] - ref[j, 1]
                d = _norm(ex + u[0, k] - ujx, ey + u[1, k] - ujy)
                rs += d
                ax += d * u[0, k]
                ay += d * u[1, k]
                ex_s += d * ex
                ey_s += d * ey
        if rs > 0.0:
            inv = 1.0 / rs
            ox = ax * inv
            oy = ay * inv
            if lam != 0.0:
                ox += ex_s * inv
                oy += ey_s * inv
        else:
            w = 1.0 / (b - a)
            ox = 0.0
            oy = 0.0
            if lam != 0.0:
                for q in range(a, b):
                    k = indices[q]
                    ox += (lam * w) * (ref[k, 0] - ref[j, 0])
                    oy += (lam * w) * (ref[k, 1] - ref[j, 1])
            for q in range(a, b):
                k = indices[q]
                ox += w * u[0, k]
                oy += w * u[1, k]
        out[0, j] = ox
        out[1, j] = oy


@njit(cache=True, nogil=True, error_model="numpy")
def _distance_segments(s0, s1, seg, spat, sper, roff, indptr, indices, ref, rt, r2, u, out, lead, lam):
    """Segments s0 <= s < s1 of `step_distance` (as `_uniform_segments`)."""
    for s in range(s0, s1):
        j0 = seg[s]
        j1 = seg[s + 1]
        p = spat[s]
        per = sper[s]
        d = np.int64(indptr[j0 + 1] - indptr[j0])
        ok = False
        if p >= 0 and d == 4 and per == 1:
            ok = _distance_run4(j0, j1, roff[p:p + 4], rt, u, out, lead, lam)
        elif p >= 0 and d == 6 and per == 1:
            ok = _distance_run6(j0, j1, roff[p:p + 6], rt, u, out, lead, lam)
        elif p >= 0 and d == 3 and per == 2:
            ok = _distance_run3p2(j0, j1, roff[p:p + 6], r2, u, out, lead, lam)
        if not ok:
            _distance_rows(j0, j1, indptr, indices, ref, u, out, lead, lam)


@njit(**_opts)
def step_distance(seg, spat, sper, roff, indptr, indices, ref, rt, r2, u, out, lead, lam, fptr, fidx, fdat):
    """Distance-weighted rule without fracture: votes weighted by the
    current bond length |x_k - x_j| of the intermediate configuration;
    `lam` 0 anchored, 1 literal. A site whose neighbours all sit on it
    votes uniformly. `rt` the reference positions `ref` (N, 2) seen flat
    (2 N,) (the run kernels of period 1), `r2` the same (2, N) (those of
    period 2; (2, 0) where there are none); segments as in `step_uniform`."""
    nb = indptr.shape[0] - 1
    ns = seg.shape[0] - 1
    nw = _spans(ns)
    for w in prange(nw):
        _distance_segments(w * ns // nw, (w + 1) * ns // nw, seg, spat, sper, roff, indptr, indices, ref, rt, r2, u,
                           out, lead, lam)
    _frame_pass(nb, out, fptr, fidx, fdat)


@njit(cache=True, nogil=True, inline="always")
def _fracture_rows(j0, j1, indptr, indices, partner, shell, t1, t2, ref, u, out, lead, broken, lam, s, dist, K, da, l1,
                   bstep, t):
    """Rows j0 <= j < j1 of `step_fracture`; returns the number of their
    bonds broken now. One call per block of rows, not per row: a call
    between jitted functions increments and decrements every array
    argument's reference count, which per row cost the serial kernel
    three times its work.

    `l1` bounds |ex| + |ey| over every bond (`bond_l1_bound`); an infinite
    `l1` turns the short-bond test below off (every bond then takes the
    full check: the tests hold the two to the same bonds and positions)."""
    coupled = K != 0.0
    tmax = max(t1, t2)
    tmin = min(t1, t2)
    total = 0
    for j in range(j0, j1):
        a = indptr[j]
        b = indptr[j + 1]
        ujx = u[0, j]
        ujy = u[1, j]
        rjx = ref[j, 0]
        rjy = ref[j, 1]
        # A bond shorter than `c` is intact, its reverse bond too, whatever
        # its shell: the full check below would break it only where
        # d > thr - slack, and slack (the reverse bond's rounding margin)
        # is at most 1e-9 (2.5 tmax + 2 l1 + 2 |u_j|_1) on a bond with
        # d <= tmax (|u_k|_1 <= |u_j|_1 + |e|_1 + sqrt(2) d); 3e-9 leaves
        # room for the rounding of these sums. Such a bond needs neither its
        # square root (barycentre rules), its shell nor its reverse bond:
        # the usual bond, read as 4 + 1 bytes and the positions.
        c = tmin - 3e-9 * (tmax + l1 + abs(ujx) + abs(ujy))
        # c^2, shrunk by far more than its rounding: s2 < c2 gives
        # sqrt(s2) < c (the square root is monotone and correctly rounded)
        c2 = c * c * (1.0 - 1e-12) if c > 0.0 else -1.0
        rs = 0.0
        cnt = 0
        intact = 0
        # the plain mean of the intact votes, summed as the bonds are checked: the
        # whole rule for an anchored row with no broken bond (the usual row)
        w = 1.0 / (b - a)
        ax = 0.0
        ay = 0.0
        for q in range(a, b):
            k = indices[q]
            ukx = u[0, k]
            uky = u[1, k]
            if not broken[q]:
                ex = ref[k, 0] - rjx
                ey = ref[k, 1] - rjy
                gx = ex + ukx - ujx
                gy = ey + uky - ujy
                s2 = gx * gx + gy * gy
                if s2 < c2:
                    intact += 1
                    ax += w * ukx
                    ay += w * uky
                    if dist:
                        rs += math.sqrt(s2)
                    continue
                d = math.sqrt(s2)  # = _norm(gx, gy)
                thr = t1 if shell[q] == 1 else t2
                hit = d > thr
                p = partner[q]
                if not hit and p >= 0:
                    thr_p = t1 if t1 == t2 else (t1 if shell[p] == 1 else t2)
                    # the reverse bond's length differs from d by rounding only:
                    # compute it where that could decide
                    slack = 1e-9 * (thr_p + abs(ex) + abs(ey) + abs(ukx) + abs(uky) + abs(ujx) + abs(ujy))
                    if d > thr_p - slack:
                        hit = _norm(-ex + ujx - ukx, -ey + ujy - uky) > thr_p
                if hit:
                    broken[q] = True
                    bstep[q] = t
                    cnt += 1
                else:
                    intact += 1
                    ax += w * ukx
                    ay += w * uky
                    if dist:
                        rs += d
            if broken[q] and dist:
                rs += abs(s) * _norm(ref[k, 0] - ref[j, 0], ref[k, 1] - ref[j, 1])
        if not lead[j] and not dist and lam == 0.0 and intact == np.int64(b - a):
            if coupled:
                ay += (K * da[j]) * ax
            out[0, j] = ax
            out[1, j] = ay
            total += cnt
            continue
        if lead[j]:
            out[0, j] = ujx
            out[1, j] = ujy
        else:
            deg = b - a
            uniform = (not dist) or not (rs > 0.0)
            if uniform:
                rs = float(deg)
            # the source (literal votes, fictitious points), then the votes
            sx = 0.0
            sy = 0.0
            wdiag = 0.0
            for q in range(a, b):
                k = indices[q]
                ex = ref[k, 0] - ref[j, 0]
                ey = ref[k, 1] - ref[j, 1]
                if uniform:
                    raw = 1.0
                elif broken[q]:
                    raw = abs(s) * _norm(ex, ey)
                else:
                    raw = _norm(ex + u[0, k] - ujx, ey + u[1, k] - ujy)
                w = raw / rs
                if broken[q]:
                    c = (s - 1.0 + lam) * w
                    wdiag += w
                else:
                    c = lam * w
                sx += c * ex
                sy += c * ey
            for q in range(a, b):
                if broken[q]:
                    continue
                k = indices[q]
                if uniform:
                    w = 1.0 / rs
                else:
                    ex = ref[k, 0] - ref[j, 0]
                    ey = ref[k, 1] - ref[j, 1]
                    w = _norm(ex + u[0, k] - ujx, ey + u[1, k] - ujy) / rs
                sx += w * u[0, k]
                sy += w * u[1, k]
            sx += wdiag * ujx
            sy += wdiag * ujy
            if coupled:
                sy += (K * da[j]) * sx
            out[0, j] = sx
            out[1, j] = sy
        total += cnt
    return total


#: Rows per chunk of a run in `step_fracture`: a chunk with a bond broken
#: or near its threshold is taken again in sub-chunks of `_SUB_CHUNK` rows,
#: and a sub-chunk with one goes whole to `_fracture_rows` (a crack across
#: every lattice row, as where a clamp pulls a body apart, then leaves
#: `_SUB_CHUNK` rows of each such chunk on that path, not all of it).
_CHUNK = 256
_SUB_CHUNK = 32


@njit(cache=True, nogil=True)
def run_vectors(seg, spat, sper, roff, indptr, indices, ref):
    """The reference bond vectors of each run (`find_runs`) and how far its
    rows' own stray from them: (rvec (2 len(roff),) float64, for the run
    whose offsets sit at roff[p:p + P d], period P, degree d: rvec[2 p +
    r d + q] = x0_k - x0_j of bond q of its row j = seg + r (r < P), and
    rvec[2 p + P d + r d + q] its y0_k - y0_j; sdev (n_seg,) float64, the
    largest |x0_k - x0_j - rvec[...]| or |y0_k - y0_j - rvec[...]| over the
    run's rows and bonds (on a lattice, whose rows repeat their bond
    vectors to a few ulps of the coordinates; 0 for CSR segments)). The
    fracture run kernel tests bond lengths with these (`_make_run`)."""
    ns = spat.shape[0]
    rvec = np.zeros(2 * roff.shape[0])
    sdev = np.zeros(ns)
    for sg in range(ns):
        p = spat[sg]
        if p < 0:
            continue
        P = sper[sg]
        j0 = seg[sg]
        j1 = seg[sg + 1]
        d = np.int64(indptr[j0 + 1]) - np.int64(indptr[j0])
        for r in range(P):
            j = j0 + r
            a = np.int64(indptr[j])
            for q in range(d):
                k = np.int64(indices[a + q])
                rvec[2 * p + r * d + q] = ref[k, 0] - ref[j, 0]
                rvec[2 * p + P * d + r * d + q] = ref[k, 1] - ref[j, 1]
        m = 0.0
        for j in range(j0, j1):
            r = (j - j0) % P
            a = np.int64(indptr[j])
            for q in range(d):
                k = np.int64(indices[a + q])
                m = max(m, abs(ref[k, 0] - ref[j, 0] - rvec[2 * p + r * d + q]),
                        abs(ref[k, 1] - ref[j, 1] - rvec[2 * p + P * d + r * d + q]))
        sdev[sg] = m
    return rvec, sdev


@njit(cache=True, nogil=True, error_model="numpy")
def _fracture_unit(s0, s1, seg, spat, sper, roff, rvec, sdev, rt, r2, indptr, indices, partner, shell, t1, t2, ref, u, out,
                   lead, broken, lam, s, dist, K, da, l1, bstep, t):
    """Segments s0 <= i < s1 of `step_fracture`; returns the number of
    their bonds broken now, and of their rows `_fracture_rows` took."""
    coupled = K != 0.0
    total = 0
    exact = 0
    for sg in range(s0, s1):
        j0 = seg[sg]
        j1 = seg[sg + 1]
        p = spat[sg]
        run = p >= 0 and lam == 0.0
        d = np.int64(indptr[j0 + 1] - indptr[j0])
        c0 = j0
        fine = j0  # rows c0 < fine: a chunk that failed, retried in sub-chunks
        while c0 < j1:
            if not run:
                c1 = j1
            elif c0 < fine:
                c1 = min(fine, c0 + _SUB_CHUNK)
            else:
                c1 = min(j1, c0 + _CHUNK)
            ok = False
            if run:
                q0 = np.int64(indptr[c0])
                per = sper[sg]
                ev = rvec[2 * p:2 * p + 2 * per * d]
                dev = sdev[sg]
                if d == 4 and per == 1:
                    ok = _fracture_run4(c0, c1, roff[p:p + 4], ev, dev, q0, broken, t1, t2, l1, rt, u, out, lead, dist, K, da,
                                        coupled)
                elif d == 6 and per == 1:
                    ok = _fracture_run6(c0, c1, roff[p:p + 6], ev, dev, q0, broken, t1, t2, l1, rt, u, out, lead, dist, K, da,
                                        coupled)
                elif d == 3 and per == 2:
                    ok = _fracture_run3p2(c0, c1, roff[p:p + 6], ev, dev, q0, broken, t1, t2, l1, r2, u, out, lead, dist, K,
                                          da, coupled)
            if not ok:
                if run and c0 >= fine and c1 - c0 > _SUB_CHUNK:
                    fine = c1
                    continue
                total += _fracture_rows(c0, c1, indptr, indices, partner, shell, t1, t2, ref, u, out, lead, broken, lam,
                                        s, dist, K, da, l1, bstep, t)
                exact += c1 - c0
            c0 = c1
    return total, exact


@njit(**_opts)
def step_fracture(
    seg, spat, sper, roff, rvec, sdev, units, rt, r2, indptr, indices, partner, shell, t1, t2, ref, u, out, lead, broken,
    lam, s, dist, K, da, fptr, fidx, fdat, l1, bstep, t, exact_rows,
):
    """Any linear or distance-weighted rule with fracture.

    Per body site j, in one pass: every intact bond j-k whose length in the
    intermediate configuration, or its reverse bond's, exceeds its shell's
    threshold (t1 first shell, t2 second) breaks now (`broken` updated in
    place; the reverse bond is decided identically in k's row, so no row
    writes another's bond); then the follower takes its rule's mean of the
    votes, a broken neighbour replaced by the fictitious point
    x_j(t-1) + s e_jk (weight |s| |e_jk| under distance weights).
    `dist` selects distance weights; K couples y to x (Poisson); `l1`
    bounds |x0_k - x0_j|_1 over every bond (`bond_l1_bound`); a bond
    broken now gets step `t` in `bstep` (nnz,) int32 (the engine's break
    steps: no pass over every bond afterwards).
    Segments (`find_runs`) grouped into units (`segment_units`): a run's
    rows take its run kernel in chunks of `_CHUNK` rows (a chunk that
    fails, again in sub-chunks of `_SUB_CHUNK`) wherever none of their
    bonds is broken or near its threshold (anchored rules), every other row
    `_fracture_rows`, so the same bonds break at the same step.
    Returns the number of bonds (directed) broken at this step;
    exact_rows[0] (int64) is set to the number of rows `_fracture_rows`
    took (the CSR rows and the run chunks that failed).
    """
    nb = indptr.shape[0] - 1
    nu = units.shape[0] - 1
    nw = _workers(nu)
    taken = np.zeros(nw, dtype=np.int64)
    newly = np.zeros(nw, dtype=np.int64)
    exact = np.zeros(nw, dtype=np.int64)
    for w in prange(nw):
        for i in range(nw):
            r = (w + i) % nw
            r0 = r * nu // nw
            r1 = (r + 1) * nu // nw
            while True:
                c = r0 + _fetch_add(taken, r, 1)
                if c >= r1:
                    break
                nw_, ne_ = _fracture_unit(
                    units[c], units[c + 1], seg, spat, sper, roff, rvec, sdev, rt, r2, indptr, indices, partner, shell, t1, t2, ref, u,
                    out, lead, broken, lam, s, dist, K, da, l1, bstep, t,
                )
                newly[w] += nw_
                exact[w] += ne_
    _frame_pass(nb, out, fptr, fidx, fdat)
    exact_rows[0] = exact.sum()
    return newly.sum()


@njit(**_opts)
def bond_l1_bound(indptr, indices, ref):
    """max over bonds of |x0_k - x0_j| + |y0_k - y0_j| (`ref` (N, 2))."""
    m = 0.0
    for j in prange(indptr.shape[0] - 1):
        for q in range(indptr[j], indptr[j + 1]):
            k = indices[q]
            m = max(m, abs(ref[k, 0] - ref[j, 0]) + abs(ref[k, 1] - ref[j, 1]))
    return m


@njit(**_opts)
def pe1(indptr, indices, x, ref, broken, out):
    """PE1 (written into `out` (N,)): per body site the sum over intact
    bonds of (|x_k - x_j| - |x0_k - x0_j|)^2; `x` (N, 2) positions, `ref`
    (N, 2) the reference ones; frame sites get 0. `broken` may be a (0,)
    array (no fracture)."""
    nb = indptr.shape[0] - 1
    has_broken = broken.shape[0] > 0
    for j in prange(out.shape[0]):
        if j >= nb:
            out[j] = 0.0
            continue
        acc = 0.0
        for q in range(indptr[j], indptr[j + 1]):
            if has_broken and broken[q]:
                r = 0.0
            else:
                k = indices[q]
                length = math.hypot(ref[k, 0] - ref[j, 0], ref[k, 1] - ref[j, 1])
                r = (math.hypot(x[k, 0] - x[j, 0], x[k, 1] - x[j, 1]) - length) ** 2
            acc += r
        out[j] = acc


@njit(**_opts)
def pe2(u_prev, u, out):
    """PE2 (written into `out` (N,)): |u_j(t) - u_j(t-1)| from (2, N)
    displacements."""
    for j in prange(u.shape[1]):
        out[j] = math.hypot(u[0, j] - u_prev[0, j], u[1, j] - u_prev[1, j])


@njit(**_opts)
def max_pe2(u_prev, u):
    """max_j |u_j(t) - u_j(t-1)| (the relaxation's stopping measure)."""
    m = 0.0
    for j in prange(u.shape[1]):
        dx = u[0, j] - u_prev[0, j]
        dy = u[1, j] - u_prev[1, j]
        m = max(m, dx * dx + dy * dy)
    return math.sqrt(m)


@njit(**_opts)
def step_elastic(bptr, bcol, blk, src, u, out, lead, fptr, fidx, fdat):
    """The elastic rule's damped block-Jacobi step (`elastic.step_operator`)
    without fracture or roller grips: follower j's [u_x; u_y] =
    src_j + sum over its blocks (the site itself and its triangulation
    neighbours, columns ascending) of blk (2, 2) @ u_k; the x products and
    the y products are summed apart, then added to the source in the
    order of scipy's CSR product of the stacked operator (the same to
    rounding); `src` (2, n_body), (2, 0) when zero."""
    nb = bptr.shape[0] - 1
    has_src = src.shape[1] == nb
    for j in prange(nb):
        if lead[j]:
            out[0, j] = u[0, j]
            out[1, j] = u[1, j]
            continue
        a = bptr[j]
        b = bptr[j + 1]
        if has_src:
            sx = src[0, j]
            sy = src[1, j]
        else:
            sx = 0.0
            sy = 0.0
        # four independent sums (x and y products apart), one pass: the
        # chains of dependent additions, not the bytes, bound this loop
        xx = 0.0
        xy = 0.0
        yx = 0.0
        yy = 0.0
        for q in range(a, b):
            k = bcol[q]
            ukx = u[0, k]
            uky = u[1, k]
            xx += blk[q, 0, 0] * ukx
            yx += blk[q, 1, 0] * ukx
            xy += blk[q, 0, 1] * uky
            yy += blk[q, 1, 1] * uky
        out[0, j] = (sx + xx) + xy
        out[1, j] = (sy + yx) + yy
    _frame_pass(nb, out, fptr, fidx, fdat)


@njit(**_opts)
def step_elastic_classes(bptr, bcol, cls, cptr, cblk, src, u, out, lead, fptr, fidx, fdat):
    """`step_elastic` with the blocks of each row read from its class:
    row j's blocks are cblk[cptr[cls[j]] + (q - bptr[j])] (`block_classes`),
    the same values in the same order, so the same result bit for bit,
    reading 4 bytes a row where `step_elastic` reads 32 a block."""
    nb = bptr.shape[0] - 1
    has_src = src.shape[1] == nb
    for j in prange(nb):
        if lead[j]:
            out[0, j] = u[0, j]
            out[1, j] = u[1, j]
            continue
        a = bptr[j]
        b = bptr[j + 1]
        base = cptr[cls[j]]
        if has_src:
            sx = src[0, j]
            sy = src[1, j]
        else:
            sx = 0.0
            sy = 0.0
        xx = 0.0
        xy = 0.0
        yx = 0.0
        yy = 0.0
        for q in range(b - a):
            k = bcol[a + q]
            ukx = u[0, k]
            uky = u[1, k]
            c = base + q
            xx += cblk[c, 0, 0] * ukx
            yx += cblk[c, 1, 0] * ukx
            xy += cblk[c, 0, 1] * uky
            yy += cblk[c, 1, 1] * uky
        out[0, j] = (sx + xx) + xy
        out[1, j] = (sy + yx) + yy
    _frame_pass(nb, out, fptr, fidx, fdat)


#: `ElasticStepper` reads blocks by class where the rows hold at most this
#: share of distinct block rows (a uniform lattice and material: a few
#: dozen classes, the boundary's and the interior's, whatever the size).
CLASS_SHARE = 0.25


def block_classes(bptr, blk):
    """Rows of identical blocks (the same count, the same values bit for
    bit, in order): (cls (n_rows,) int32, cptr (n_classes + 1,), cblk
    (cptr[-1], 2, 2)), row j's blocks equal to cblk[cptr[cls[j]]:
    cptr[cls[j] + 1]]. Rows are grouped by a hash of their bytes, then every
    row is compared with its class's first row word for word; a row that
    differs (a hash collision) gets a class of its own. None where the
    classes would be more than `CLASS_SHARE` of the rows."""
    bptr = np.asarray(bptr, dtype=np.int64)
    n = len(bptr) - 1
    if n == 0:
        return None
    deg = np.diff(bptr)
    words = np.ascontiguousarray(blk).reshape(len(blk), 4).view(np.uint64)
    # hash: sum over the row's words of word * an odd multiplier per
    # position (arithmetic mod 2^64), the degree mixed in
    mult = np.random.default_rng(12345).integers(1, 2**63, size=(max(int(deg.max()), 1), 4), dtype=np.uint64)
    mult |= np.uint64(1)
    h = _row_hashes(bptr, words, mult)
    _, first, cls = np.unique(h, return_index=True, return_inverse=True)
    cls = cls.reshape(-1).astype(np.int64)
    rep = first[cls]
    # every row against its representative, word for word
    ok = _same_rows(bptr, words, rep)
    bad = np.flatnonzero(~ok)
    if len(bad):  # hash collisions: a class of their own each
        cls[bad] = len(first) + np.arange(len(bad))
        first = np.concatenate([first, bad])
    nc = len(first)
    if nc > CLASS_SHARE * n:
        return None
    cdeg = deg[first]
    cptr = np.zeros(nc + 1, dtype=np.int64)
    np.cumsum(cdeg, out=cptr[1:])
    src_q = np.repeat(bptr[first], cdeg) + (np.arange(cptr[-1]) - np.repeat(cptr[:-1], cdeg))
    return cls.astype(np.int32), cptr, np.ascontiguousarray(blk[src_q])


@njit(cache=True, nogil=True)
def _row_hashes(bptr, words, mult):
    """`block_classes`' hash of each row: the sum (mod 2^64) of its words
    times the multipliers of their positions, times a constant, plus the
    row's degree."""
    n = bptr.shape[0] - 1
    h = np.empty(n, np.uint64)
    for j in range(n):
        acc = np.uint64(0)
        for q in range(bptr[j], bptr[j + 1]):
            p = q - bptr[j]
            for w in range(4):
                acc += words[q, w] * mult[p, w]
        h[j] = acc * np.uint64(0x9E3779B97F4A7C15) + np.uint64(bptr[j + 1] - bptr[j])
    return h


@njit(cache=True, nogil=True)
def _same_rows(bptr, words, rep):
    """Whether each row j holds the same blocks as row rep[j], word for word."""
    n = bptr.shape[0] - 1
    ok = np.ones(n, np.bool_)
    for j in range(n):
        r = rep[j]
        d = bptr[j + 1] - bptr[j]
        if bptr[r + 1] - bptr[r] != d:
            ok[j] = False
            continue
        for p in range(d):
            for w in range(4):
                if words[bptr[j] + p, w] != words[bptr[r] + p, w]:
                    ok[j] = False
    return ok


def elastic_blocks(A, n_body: int, n_sites: int):
    """The stacked step operator A (2 n_body, 2 N) of `elastic.step_operator`
    as per-row 2 x 2 blocks: (bptr (n_body + 1,), bcol (nnzb,), blk
    (nnzb, 2, 2)), the columns of each row ascending. A structural zero of
    one component is a zero entry of its block."""
    A = A.tocsr()
    fast = _blocks_of_canonical(A, n_body, n_sites)
    return fast if fast is not None else _blocks_general(A, n_body, n_sites)


def _blocks_general(A, n_body: int, n_sites: int):
    """`elastic_blocks` of any layout (a sort of the block coordinates)."""
    A = A.tocoo()
    j, a = A.row % n_body, A.row // n_body
    k, q = A.col % n_sites, A.col // n_sites
    key = j.astype(np.int64) * n_sites + k
    uk, inv = np.unique(key, return_inverse=True)
    blk = np.zeros((len(uk), 2, 2))
    np.add.at(blk, (inv, a, q), A.data)
    rows = uk // n_sites
    bptr = np.zeros(n_body + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n_body), out=bptr[1:])
    return bptr, (uk % n_sites).astype(np.int32 if n_sites < 2**31 - 1 else np.int64), blk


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


def _twin(dispatcher, globs):
    """`dispatcher`'s Python function compiled serially, its calls to other
    kernels resolved in `globs` (their serial twins). The twin has its own
    qualified name, so numba's on-disk cache keeps the two apart (its index
    key holds the bytecode, not the compile flags)."""
    py = dispatcher.py_func
    fn = types.FunctionType(py.__code__, globs, py.__name__ + "_serial", py.__defaults__, py.__closure__)
    fn.__qualname__ = py.__qualname__ + "_serial"
    fn.__doc__ = py.__doc__
    fn.__module__ = py.__module__
    extra = {k: v for k, v in dispatcher.targetoptions.items() if k == "error_model"}
    return njit(cache=True, nogil=True, **extra)(fn)


_serial_globals = dict(globals())
_frame_pass_serial = _twin(_frame_pass, _serial_globals)
_serial_globals["_frame_pass"] = _frame_pass_serial
_serial_globals["_workers"] = _one_worker
_serial_globals["_spans"] = _one_worker
#: name -> serial twin of every kernel above
SERIAL = {
    name: _twin(globals()[name], _serial_globals)
    for name in ("step_uniform", "step_distance", "step_fracture", "step_elastic", "step_elastic_classes", "pe1", "pe2", "max_pe2",
                 "bond_l1_bound")
}
SERIAL["_frame_pass"] = _frame_pass_serial


def variant(name: str, n_sites: int):
    """Kernel `name`, parallel from `PARALLEL_MIN_SITES` sites on, else its serial twin."""
    return globals()[name] if n_sites >= PARALLEL_MIN_SITES else SERIAL[name]


# ---------------------------------------------------------------------------
# Dispatch

#: Fields of the case's dataclasses the kernels implement. A field added
#: later (a new reading, a rule parameter) is fine at its default value;
#: any other value sends the case to the scipy path.
_KNOWN = {
    "Case": {
        "name", "description", "shape", "lattice", "neighbours", "rule", "leaders", "fracture", "steps",
        "saved_steps", "tracked", "figure_field", "gauge", "relax_tol", "fem",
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
        # `ElasticStepper`: any nu, plane, damping; no fracture, no roller grip
        parts = [case, case.neighbours, *case.leaders]
        return case.fracture is None and all(_at_defaults(p) for p in parts)
    parts = [case, case.rule, case.neighbours, *case.leaders]
    if case.fracture is not None:
        parts.append(case.fracture)
    if not all(_at_defaults(p) for p in parts):
        return False
    return (kind.weights, case.fracture is not None) in KERNELS


def _unsigned(a: np.ndarray) -> np.ndarray:
    """Index array `a` (int32 or int64, no negative entry) seen as unsigned
    (a view, no copy). Indexing with an unsigned integer spares numba the
    wraparound of negative indices: 5 instructions a bond instead of 13 in
    the barycentre loop (and LLVM unrolls it), the kernels' main cost."""
    a = np.ascontiguousarray(a)
    return a.view(np.uint32 if a.dtype.itemsize == 4 else np.uint64)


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
        # (`_make_run`), else (2, 0)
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
        self.no_src = np.zeros((2, 0))
        self.src = self.no_src
        if self.lam != 0.0 and not kind.reads_configuration and case.fracture is None:
            # literal votes' constant source, summed in bond order as rules.fill does
            deg = np.diff(nbh.indptr).astype(float)
            w = (self.lam / deg)[nbh.rows]
            src = np.empty((2, self.nb))
            src[0] = np.bincount(nbh.rows, w * nbh.vector[:, 0], minlength=self.nb)
            src[1] = np.bincount(nbh.rows, w * nbh.vector[:, 1], minlength=self.nb)
            self.src = src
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
        self._uniform = variant("step_uniform", n)
        self._distance = variant("step_distance", n)
        self._fracture = variant("step_fracture", n)
        self.call = getattr(self, KERNELS[(kind.weights, f is not None)])

    def set_frame(self, F) -> None:
        """Step 3 from frame operator `F` (CSR) from now on."""
        self.fptr, self.fidx, self.fdat = _unsigned(F.indptr), _unsigned(F.indices), F.data

    def uniform(self, u, out, lead, t=0):
        self._uniform(self.seg, self.spat, self.sper, self.roff, self.indptr, self.indices, u, out, lead, self.src, self.K, self.da,
                      self.fptr, self.fidx, self.fdat)
        return 0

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
#: it: uniform votes (barycentre, and the Poisson rule's coupling after
#: them), distance weights; with fracture, the one kernel of both.
KERNELS = {
    ("uniform", False): "uniform",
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


def _blocks_of_canonical(A, n_body: int, n_sites: int):
    """`elastic_blocks` without a sort, where A has the layout
    `elastic.step_operator` builds: rows sorted, every block stored whole,
    so that row j lists its x columns k then the same k + N, and row
    n_body + j the same columns. None where A is not so."""
    if not A.has_sorted_indices or A.shape[0] != 2 * n_body:
        return None
    ok, bptr, col, blk = _canonical_blocks(A.indptr, A.indices, A.data, n_body, n_sites)
    if not ok:
        return None
    return bptr, col.astype(np.int32 if n_sites < 2**31 - 1 else np.int64), blk


@njit(cache=True, nogil=True)
def _canonical_blocks(indptr, indices, data, nb, N):
    """(ok, bptr, bcol, blk) of `_blocks_of_canonical`, one pass; ok False
    (and empty arrays) where a row is not laid out so."""
    bptr = np.zeros(nb + 1, np.int64)
    none = (False, bptr, np.empty(0, np.int64), np.empty((0, 2, 2)))
    for j in range(nb):
        cx = indptr[j + 1] - indptr[j]
        if cx != indptr[nb + j + 1] - indptr[nb + j] or cx % 2:
            return none
        bptr[j + 1] = bptr[j] + cx // 2
    bcol = np.empty(bptr[nb], np.int64)
    blk = np.empty((bptr[nb], 2, 2))
    for j in range(nb):
        m = bptr[j + 1] - bptr[j]
        px = indptr[j]
        py = indptr[nb + j]
        for ell in range(m):
            c = indices[px + ell]
            if c >= N or indices[px + m + ell] != c + N or indices[py + ell] != c or indices[py + m + ell] != c + N:
                return none
            q = bptr[j] + ell
            bcol[q] = c
            blk[q, 0, 0] = data[px + ell]
            blk[q, 0, 1] = data[px + m + ell]
            blk[q, 1, 0] = data[py + ell]
            blk[q, 1, 1] = data[py + m + ell]
    return True, bptr, bcol, blk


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
