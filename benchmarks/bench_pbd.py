"""Benchmark of the PBD engine (prints figures; asserts nothing but the
agreement of the implementations it times).

In one run:

- the memory-copy bandwidth, and from it the copy roofline of a step (the
  bytes a step must move / that bandwidth);
- ms/step at 1e5 and 1e6 sites for every lattice (square, hexagonal,
  honeycomb) x rule (barycentre, distance-weighted, Poisson, barycentre
  with fracture): the project's numba kernels, the same kernels with their
  run paths off (every row on the CSR path: the paired ratio new / old per
  round), its scipy reference, a
  plain numba kernel, and taichi CPU and warp CPU in the benchmark-only
  environment of benchmarks/peers/README.md, all in one process (that
  environment's), their batches taken in turn round by round, so that on a
  shared machine each sees the same load (the scipy path's after them, in
  rounds of its own: its allocations slowed the kernels timed beside it);
  every implementation's
  positions are checked against the project's to 1e-12; beside the copy
  roofline, the bytes the kernels move (`moves`) over the same bandwidth
  and the compute bound (the serial kernel on a cache-resident body:
  its ns per bond, scaled to the body and the threads); with
  ``--baseline REV`` (default `BASELINE`, the run kernels before their
  period-2 rows were vectorised), the package as it was at commit REV too,
  extracted by ``git archive`` and imported under another name
  (bench_equilibrium.py's `baseline_package`), in the same rounds: the
  paired ratio new / REV per round (its median) and whether the two give
  the same bits;
- numba's threading layers (workqueue, OpenMP, one thread) and the kernels'
  first-call compile time, cold and from the on-disk cache;
- ``compile``: the six step kernels' first steps (three rules, serial twin
  and parallel kernel) with numba's cache cold, the working tree and
  ``--baseline`` in turn, fresh processes;
- ``vector``: whether LLVM vectorised each run kernel (its packed and
  scalar arithmetic instructions in the assembly), the working tree and
  ``--baseline``;
- bytes per site: the model build's peak and a run's (tracemalloc), beside
  `pbd.memory.estimate_run_bytes`;
- `equilibrium` (AMG and LU) at 1e5, 1e6, 4e6 sites and the fitted exponent;
- astm_square: how far steps 2650 and 10000 are from the exact fixed point;
- ``gain``: each fast path's paired gain on the user's sizes (astm_square
  at a, a/4, a/12: the step kernels against scipy, the multigrid against
  pyamg), the numbers the project keeps or removes a fast path by.

Timings are the minimum of several rounds: the machine is shared with other
work, and the best round is the closest to what the hardware does unloaded.

Run: python benchmarks/bench_pbd.py [--quick] [--full] [--no-peers] [--only SECTION ...]
[--rows LATTICE:RULE ...] [--baseline REV|none]
(default: the issue's table of PBD rows at 1e6 sites, its steps the best of
25 rounds of 2 steps, and the small-body section; about three minutes;
``--rows`` keeps only those rows of the table, e.g. ``honeycomb:distance_weighted``).
"""

from __future__ import annotations

import os

# OpenBLAS threads spin against the machine's other work: on this shared
# 2-core machine they doubled the AMG solve (its Krylov dot products and
# norms); one BLAS thread unless the caller says otherwise.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import json
import math
import pickle
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from pbd_vs_fem.case import Case, Fracture, LeaderRegion, Lattice, Program, Rule
from pbd_vs_fem.geometry import ASTMD638, Box, Rectangle
from pbd_vs_fem.pbd import build_model, equilibrium, run
from pbd_vs_fem.pbd.engine import Engine, _disp
from pbd_vs_fem.pbd.memory import estimate_run_bytes

HERE = Path(__file__).resolve().parent
ROUNDS = 7
LATTICE_KINDS = ("square", "hexagonal", "honeycomb")
RULE_NAMES = ("barycentre", "distance_weighted", "poisson", "fracture")
#: the commit timed beside the working tree (`--baseline`): main with the
#: run kernels whose period-2 (honeycomb) rows looped over each phase with
#: a stride of 2, which LLVM left scalar
BASELINE = "e8c3534"
#: sites per unit area at spacing 1 (honeycomb: bond length 1)
DENSITY = {"square": 1.0, "hexagonal": 2 / math.sqrt(3), "honeycomb": 4 / (3 * math.sqrt(3))}


def best_per_call(call, reps: int, rounds: int) -> float:
    """Seconds per call of `call()`: the best of `rounds` batches of `reps` calls."""
    best = math.inf
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(reps):
            call()
        best = min(best, (time.perf_counter() - t) / reps)
    return best


def copy_bandwidth(nbytes: int = 256 * 2**20, reps: int = 5) -> float:
    """Bytes per second of np.copyto on a large array (read + write counted)."""
    a = np.ones(nbytes // 8)
    b = np.empty_like(a)
    np.copyto(b, a)
    best = math.inf
    for _ in range(ROUNDS):
        t = time.perf_counter()
        for _ in range(reps):
            np.copyto(b, a)
        best = min(best, (time.perf_counter() - t) / reps)
    return 2 * a.nbytes / best


def bench_case(n: int, kind: str, rule: str = "barycentre") -> Case:
    """A square body of about n sites, clamped left, pulled right at 0.1/step."""
    side = math.sqrt(n / DENSITY[kind])
    fr = Fracture(1.5) if rule == "fracture" else None
    r = Rule("barycentre") if rule == "fracture" else Rule(rule, K=0.2 if rule == "poisson" else 0.0)
    return Case(
        f"bench_{kind}", "benchmark", Rectangle(side, side), Lattice(kind), rule=r, fracture=fr,
        leaders=(
            LeaderRegion("left", Box(xmax=0.5)),
            LeaderRegion("right", Box(xmin=side - 1.0), Program((0.1, 0.0), 10**6)),
        ),
        steps=10**6,
    )


def with_rule(model, kind, rule):
    """The same sites under another rule (the model does not depend on it)."""
    c = bench_case(10, kind, rule)
    return dataclasses.replace(model, case=dataclasses.replace(model.case, rule=c.rule, fracture=c.fracture))


def must_move(model, rule: str) -> int:
    """Bytes a step cannot avoid: read u (2 x 8 B/site), write u (16), the
    neighbour list (8 B/row indptr, 4 B/bond indices), the leader mask
    (1 B/row); distance weights and fracture also read the reference
    positions (16 B/site), Poisson da (8 B/row), fracture the broken flags
    (1 B/bond). A fracture step that breaks nothing needs no bond's shell or
    reverse bond: the kernel reads them only for a bond within rounding of
    its threshold (they were counted here before, 9 B/bond more). The run
    kernels move less than this: they read no neighbour list, and the
    fracture runs without distance weights no reference position (`moves`)."""
    N, n = model.n_sites, model.n_body
    nnz = model.neighbours.nnz
    b = 32 * N + 9 * n + 4 * nnz
    if rule in ("distance_weighted", "fracture"):
        b += 16 * N
    if rule == "poisson":
        b += 8 * n
    if rule == "fracture":
        b += 1 * nnz
    return b


#: Steps after which implementations are compared (some rules amplify
#: rounding differences step after step: compare early, time long).
CHECK_STEPS = 20


def stepping(eng, model):
    """`eng.advance` as f(u, out, t, disp=None): the project's engine steps
    the bonds of a run from rest (`Bonds`, the step's input and output); an
    engine of an earlier commit (`base_engine`) or `PlainEngine` holds its own."""
    mod = sys.modules[type(eng).__module__]
    if not hasattr(mod, "Bonds"):
        return eng.advance
    bonds = mod.Bonds.of(model)
    return lambda u, out, t, disp=None: eng.advance(u, out, t, bonds, disp)


def time_engine(eng, model, reps: int, t0: int = 1, rounds: int | None = None, check: int | None = None):
    """Best ms/step of `eng` over `rounds` (ROUNDS) rounds of `reps` steps, and
    the displacements after `check` (CHECK_STEPS) steps from rest, for the
    agreement check."""
    rounds = ROUNDS if rounds is None else rounds
    check = CHECK_STEPS if check is None else check
    u = np.zeros((2, model.n_sites))
    out = np.empty_like(u)
    t = t0
    advance = stepping(eng, model)
    for _ in range(check):
        advance(u, out, t)
        u, out = out, u
        t += 1
    first = u.copy()
    best = math.inf
    for r in range(rounds):
        s = time.perf_counter()
        for _ in range(reps):
            advance(u, out, t)
            u, out = out, u
            t += 1
        best = min(best, (time.perf_counter() - s) / reps)
    return best * 1e3, first


# --- a plain numba kernel: the textbook version (weights read from a CSR data array)

def plain_numba():
    import numba
    from numba import njit, prange

    @njit(parallel=True)
    def followers(indptr, indices, data, ref, lead, u, out, dist):
        nb = indptr.shape[0] - 1
        for j in prange(nb):
            if lead[j]:
                out[0, j] = u[0, j]
                out[1, j] = u[1, j]
                continue
            sx = 0.0
            sy = 0.0
            if dist:
                rs = 0.0
                for q in range(indptr[j], indptr[j + 1]):
                    k = indices[q]
                    gx = ref[k, 0] - ref[j, 0] + u[0, k] - u[0, j]
                    gy = ref[k, 1] - ref[j, 1] + u[1, k] - u[1, j]
                    d = math.sqrt(gx * gx + gy * gy)
                    rs += d
                    sx += d * u[0, k]
                    sy += d * u[1, k]
                sx *= 1.0 / rs
                sy *= 1.0 / rs
            else:
                for q in range(indptr[j], indptr[j + 1]):
                    k = indices[q]
                    sx += data[q] * u[0, k]
                    sy += data[q] * u[1, k]
            out[0, j] = sx
            out[1, j] = sy

    @njit(parallel=True)
    def frame(nb, fptr, fidx, fdat, out):
        for i in prange(fptr.shape[0] - 1):
            sx = 0.0
            sy = 0.0
            for q in range(fptr[i], fptr[i + 1]):
                sx += fdat[q] * out[0, fidx[q]]
                sy += fdat[q] * out[1, fidx[q]]
            out[0, nb + i] = sx
            out[1, nb + i] = sy

    return numba, followers, frame


class PlainEngine:
    """`Engine.advance`'s interface around the plain numba kernel (barycentre
    and distance-weighted, anchored, no fracture)."""

    def __init__(self, model, rule, kern):
        self.model, self.eng = model, Engine(model, backend="scipy")
        nbh = model.neighbours
        self.indptr = np.asarray(nbh.indptr, np.int64)
        self.data = 1.0 / np.diff(nbh.indptr).astype(float)[nbh.rows]
        self.dist = rule == "distance_weighted"
        _, self.f, self.fr = kern
        F = model.frame_matrix

        self.F = (F.indptr, F.indices, F.data)

    def advance(self, u, out, t):
        eng = self.eng
        lidx, lreg, runs = eng.leaders(t)
        disp = eng._displacement(t)
        saved = u[:, lidx].copy()
        u[:, lidx] = disp[lreg].T
        lead = np.zeros(self.model.n_body, np.uint8)
        lead[lidx] = 1
        nbh = self.model.neighbours
        self.f(self.indptr, nbh.indices, self.data, self.model.reference, lead, u, out, self.dist)
        self.fr(self.model.n_body, *self.F, out)
        u[:, lidx] = saved


def peers_python() -> str | None:
    p = os.environ.get("PBD_PEERS_PYTHON", "/tmp/pbd-peers/bin/python")
    return p if Path(p).exists() else None


def peer_arrays(model, rule, u0, lead):
    """The step's arrays as the peers take them (peers/peer_kernels.py)."""
    nbh = model.neighbours
    F = model.frame_matrix
    return dict(
        indptr=np.asarray(nbh.indptr, np.int64), indices=np.asarray(nbh.indices, np.int32),
        ref=np.ascontiguousarray(model.reference), lead=lead, fptr=F.indptr.astype(np.int32),
        fidx=F.indices.astype(np.int32), fdat=F.data, u0=u0, rule=int(rule == "distance_weighted"),
        reps=1, rounds=1, check=1,
    )


def base_engine(rev: str, n: int, kind: str, rule: str):
    """The engine of the package at commit `rev` (`BASELINE`) on the
    benchmark body of `n` sites, `kind`, `rule`."""
    sys.path.insert(0, str(HERE))
    import importlib

    from bench_equilibrium import as_baseline, baseline_package

    base = baseline_package(rev)
    mb = base.build_model(as_baseline(bench_case(n, kind)))
    c = as_baseline(bench_case(10, kind, rule))
    mb = dataclasses.replace(mb, case=dataclasses.replace(mb.case, rule=c.rule, fracture=c.fracture))
    return importlib.import_module(base.__name__ + ".engine").Engine(mb)


def interleaved_row(kind: str, rule: str, n: int, rounds: int = ROUNDS, check: int = CHECK_STEPS,
                    peers: bool = False, baseline: str = "none") -> dict:
    """ms/step of every implementation of one lattice x rule at ~n sites,
    measured round by round in this process (each round times `reps` steps
    of each implementation in turn; the best round counts): the project's
    kernels through `Engine.advance`, the plain numba kernel, with
    `baseline` a commit's (`base_engine`), and with `peers` (in the peer
    environment) taichi and warp; then the scipy path, in rounds of its own.
    Under a shared machine's load, implementations timed one after the
    other see different loads; taken in turn, they see the same.

    Agreement: the project, scipy and plain numba after `check` steps from
    rest; the peers (fixed leaders) against the project's kernel stepped
    the same way from the same start."""
    m = with_rule(build_model(bench_case(n, kind)), kind, rule)
    reps = max(2, min(50, int(2e5 / m.n_sites)))  # short batches, many rounds: the best round is a quiet one
    impls = {"numba": Engine(m), "csr": csr_engine(m), "scipy": Engine(m, backend="scipy")}
    assert impls["numba"].kernel is not None
    linear = rule in ("barycentre", "distance_weighted")
    if linear:
        impls["plain"] = PlainEngine(m, rule, plain_numba())
    if baseline != "none":
        impls["base"] = base_engine(baseline, n, kind, rule)
        assert impls["base"].kernel is not None
    # from rest, `check` steps each: the agreement, then the timing state
    state = {}
    steps = {name: stepping(eng, m) for name, eng in impls.items()}
    for name, eng in impls.items():
        u = np.zeros((2, m.n_sites))
        out = np.empty_like(u)
        for t in range(1, check + 1):
            steps[name](u, out, t)
            u, out = out, u
        state[name] = [u, out, check + 1]
    ref = state["numba"][0]
    agree = max(float(np.abs(state[k][0] - ref).max()) for k in state)
    bitwise = bool(np.array_equal(state["csr"][0], ref))  # runs on / off: the same bits
    base_bits = bool(np.array_equal(state["base"][0], ref)) if "base" in state else None
    failed = {}
    if peers and linear:
        import importlib.util

        from pbd_vs_fem.pbd.fast import kernels

        spec = importlib.util.spec_from_file_location("peer_kernels", HERE / "peers" / "peer_kernels.py")
        pk = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(pk)
        lidx, lreg, _ = impls["numba"].leaders(1)
        lead = np.zeros(m.n_body, np.uint8)
        lead[lidx] = 1
        u0 = np.zeros((2, m.n_sites))
        u0[:, lidx] = np.array([0.3, 0.0])[:, None] * (lreg == 1)
        st = kernels.stepper(m, np.zeros(m.neighbours.nnz, bool))
        u, out = u0.copy(), np.empty_like(u0)
        for _ in range(check):
            st(u, out, lead)
            u, out = out, u
        mine = u
        for name, make in (("taichi", pk.taichi_step), ("warp", pk.warp_step)):
            try:
                step = make(peer_arrays(m, rule, u0, lead))
                u, out = u0.copy(), np.empty_like(u0)
                for _ in range(check):
                    step(u, out)
                    u, out = out, u
            except Exception as err:  # a peer that fails to build is reported, not fatal
                failed[name] = f"failed: {type(err).__name__}: {err}"[:200]
                continue
            agree = max(agree, float(np.abs(u - mine).max()))
            steps[name] = (lambda f: lambda u, out, t: f(u, out))(step)
            state[name] = [u, out, 1]
    best = {name: math.inf for name in steps}
    paired, paired_base = [], []
    # The scipy reference path is timed in rounds of its own, after the
    # others: its steps (40-190 ms at 1e6 sites) allocate and free hundreds
    # of MB, and a kernel batch timed right after one ran slower for it
    # (hexagonal fracture, 1e6 sites, best of 25 rounds: 2.6 ms in turn
    # with the CSR path alone, 4.0 ms with the scipy path in the rotation).
    alone = {"scipy": steps.pop("scipy")}
    for group in (steps, alone):
        _rounds(group, state, best, reps, rounds, paired, paired_base)
    res = {name: v * 1e3 for name, v in best.items()}
    bits = impls["numba"].kernel.__self__
    res.update(n_sites=m.n_sites, n_bonds=m.neighbours.nnz, must_move=must_move(m, rule), agree=agree,
               failed=failed, load=os.getloadavg()[0], moves=moves(m, rule, bits),
               run_share=run_share(bits), paired=float(np.median(paired)), bitwise=bitwise,
               paired_base=float(np.median(paired_base)) if paired_base else math.nan, base_bits=base_bits)
    return res


def _rounds(steps, state, best, reps, rounds, paired, paired_base):
    """`rounds` rounds of `reps` steps of each of `steps` in turn (`state`
    name -> [u, out, t], updated); the best seconds per step into `best`;
    the round's numba / csr (and numba / base) ratios into `paired`
    (`paired_base`) where the round has both."""
    for _ in range(rounds):
        this = {}
        for name, f in steps.items():
            u, out, t = state[name]
            s = time.perf_counter()
            for _ in range(reps):
                f(u, out, t)
                u, out = out, u
                t += 1
            this[name] = (time.perf_counter() - s) / reps
            best[name] = min(best[name], this[name])
            state[name] = [u, out, t]
        if "numba" in this and "csr" in this:
            paired.append(this["numba"] / this["csr"])
        if "numba" in this and "base" in this:
            paired_base.append(this["numba"] / this["base"])


def csr_engine(model):
    """The project's engine with the kernels' run paths off (every row on
    the CSR path, the kernels before the runs): the "before" of the
    paired ratio."""
    from pbd_vs_fem.pbd.fast import kernels

    eng = Engine(model)
    nnz = model.neighbours.nnz
    steps = np.full(nnz, -1, dtype=np.int32) if eng.fracture is not None else None
    eng.kernel = kernels.stepper(model, np.zeros(nnz, dtype=bool), steps, runs=False)
    return eng


def run_share(st) -> float:
    """The share of body rows the stepper `st` takes through its run kernels."""
    seg, spat = st.seg, st.spat
    return float(np.diff(seg)[spat >= 0].sum() / max(st.nb, 1))


def moves(model, rule: str, st) -> int:
    """Bytes the run kernels' step moves (an estimate, from the stepper's
    segments): u read and written (32 B/site; the rows' own and their
    neighbours' in the same streams), the leader mask (1 B/row); on the CSR
    rows the row pointers and the indices (8 B/row + 4 B/bond), none on a
    run's rows; distance weights the reference positions (16 B/site),
    fracture those of its CSR rows and their neighbours (a run's rows test
    their bonds against the run's bond vectors), Poisson da (8
    B/row), fracture the broken flags (1 B/bond); the frame pass as in
    `must_move` (its rows are counted there among the sites)."""
    N, n = model.n_sites, model.n_body
    nbh = model.neighbours
    deg = np.diff(np.asarray(nbh.indptr, np.int64))
    in_run = np.repeat(st.spat >= 0, np.diff(st.seg))
    csr_rows = int((~in_run).sum())
    csr_bonds = int(deg[~in_run].sum())
    b = 32 * N + 1 * n + 8 * csr_rows + 4 * csr_bonds
    if rule == "distance_weighted":
        b += 16 * N
    if rule == "fracture":
        # the run rows' bond test takes the run's bond vectors
        # (`kernels.run_vectors`): the CSR rows read x0 of the row and of
        # each neighbour
        b += 16 * (csr_rows + csr_bonds)
    if rule == "poisson":
        b += 8 * n
    if rule == "fracture":
        b += 1 * nbh.nnz
    return b


#: Sites of the cache-resident body of `compute_bound` (u, out, the
#: neighbour list and the reference positions: ~1.3 MB, inside a core's L2).
CACHE_SITES = 20_000


def compute_bound(kind: str, rule: str, n_bonds: int, rounds: int = 25) -> tuple[float, float]:
    """The step's compute bound at `n_bonds` bonds: the project's serial
    kernel on a cache-resident body (`CACHE_SITES` sites, no memory traffic
    to speak of), its best ns per bond, times `n_bonds`, over numba's
    thread count. Returns (ms, ns/bond). A step slower than its copy
    roofline but near this bound is limited by its instructions, not by
    memory."""
    import numba

    from pbd_vs_fem.pbd.fast import kernels

    m = with_rule(build_model(bench_case(CACHE_SITES, kind)), kind, rule)
    saved = kernels.PARALLEL_MIN_SITES
    kernels.PARALLEL_MIN_SITES = 10**12
    try:
        st = kernels.stepper(m, np.zeros(m.neighbours.nnz, bool))
    finally:
        kernels.PARALLEL_MIN_SITES = saved
    lead = np.zeros(m.n_body, np.uint8)
    u = np.random.default_rng(0).normal(scale=0.01, size=(2, m.n_sites))
    out = np.empty_like(u)
    st(u, out, lead)
    best = best_per_call(lambda: st(u, out, lead), 10, rounds)
    per_bond = best / m.neighbours.nnz
    return per_bond * n_bonds / numba.get_num_threads() * 1e3, per_bond * 1e9


def measure_row(kind, rule, n, rounds, check, py, baseline="none"):
    """`interleaved_row`, in the peer environment `py` when there is one
    (the peers then run in the same process as the project), else here."""
    if py is None:
        return interleaved_row(kind, rule, n, rounds, check, peers=False, baseline=baseline)
    r = subprocess.run([py, str(Path(__file__).resolve()), "--row", kind, rule, str(n), str(rounds), str(check),
                        "--baseline", baseline], capture_output=True, text=True, timeout=1800)
    line = [s for s in r.stdout.splitlines() if s.startswith("{")]
    if not line:
        res = interleaved_row(kind, rule, n, rounds, check, peers=False, baseline=baseline)
        res["failed"] = {"taichi": "peer process failed", "warp": r.stderr[-300:]}
        return res
    return json.loads(line[-1])


def bench_steps(bw, sizes, peers: bool, combos=None, rounds=None, check=None, baseline="none"):
    """ms/step rows; `combos` the (lattice, rule) pairs (default all)."""
    py = peers_python() if peers else None
    if peers and py is None:
        print("peers skipped: no benchmark environment (see benchmarks/peers/README.md)")
    rounds = ROUNDS if rounds is None else rounds
    check = CHECK_STEPS if check is None else check
    hdr = (f"{'lattice':10s} {'rule':17s} {'sites':>8s} {'numba':>8s} {'csr':>8s} {'n/csr':>6s} {'runs':>5s} "
           f"{'scipy':>8s} {'plain':>8s} {'taichi':>8s} "
           f"{'warp':>8s} {'roofl.':>7s} {'x roof':>6s} {'moved':>7s} {'cpu':>7s} {'x cpu':>6s} {'best':>6s}  agree  bits "
           f"{'base':>8s} {'n/base':>6s} bbits load")
    print(f"ms/step (min of {rounds} rounds, the implementations' batches taken in turn in one process, the scipy "
          "path's in rounds of its own after them); "
          "numba = the project's kernels, csr = the same with the run kernels off (every row on the CSR path), "
          "n/csr = median over rounds of the paired ratio numba / csr, runs = share of rows in runs; "
          "roofline = bytes the step must move (must_move) / copy bandwidth, moved = bytes the kernels move "
          "(`moves`) / copy bandwidth; cpu = compute bound (the serial kernel's ns/bond "
          f"on a cache-resident {CACHE_SITES}-site body x bonds / threads); bits = numba and csr bit for bit equal; "
          f"base = the package at commit {baseline} (none: not timed), n/base = median paired ratio numba / base, "
          "bbits = numba and base bit for bit equal")
    print(hdr)
    rows = []
    combos = [(k, r) for k in LATTICE_KINDS for r in RULE_NAMES] if combos is None else combos
    for n in sizes:
        for kind, rule in combos:
            r = measure_row(kind, rule, n, rounds, check, py, baseline)
            get = lambda k: r.get(k, math.nan)  # noqa: E731
            roof = r["must_move"] / bw * 1e3
            cpu, ns_bond = compute_bound(kind, rule, r["n_bonds"])
            peer = [get("plain"), get("taichi"), get("warp")]
            peer_best = np.nanmin(peer) if not all(math.isnan(v) for v in peer) else math.nan
            extra = f" {r['failed']}" if r.get("failed") else ""
            moved = r["moves"] / bw * 1e3
            print(
                f"{kind:10s} {rule:17s} {r['n_sites']:8d} {r['numba']:8.3f} {r['csr']:8.3f} {r['paired']:6.2f} "
                f"{r['run_share']:5.3f} {r['scipy']:8.3f} {get('plain'):8.3f} "
                f"{get('taichi'):8.3f} {get('warp'):8.3f} {roof:7.3f} {r['numba'] / roof:6.2f} {moved:7.3f} {cpu:7.3f} "
                f"{r['numba'] / cpu:6.2f} "
                f"{r['numba'] / peer_best if peer_best == peer_best else math.nan:6.2f}  {r['agree']:.1e} "
                f"{'yes' if r['bitwise'] else 'NO':>4s} {get('base'):8.3f} {r['paired_base']:6.2f} "
                f"{'-' if r['base_bits'] is None else 'yes' if r['base_bits'] else 'NO':>5s} {r['load']:.1f}{extra}",
                flush=True,
            )
            rows.append(dict(kind=kind, rule=rule, n=r["n_sites"], numba=r["numba"], csr=r["csr"], paired=r["paired"],
                             moved=moved, scipy=r["scipy"], roof=roof,
                             cpu=cpu, ns_bond=ns_bond,
                             plain=get("plain"), taichi=get("taichi"), warp=get("warp"), agree=r["agree"],
                             base=get("base"), paired_base=r["paired_base"]))
    print("best = numba / fastest of plain numba, taichi, warp (< 1: the project is ahead); "
          "x cpu near 1 with x roof above 1: the step is bound by its instructions, not by memory")
    return rows


# --- threading layers and compile time (each in a fresh process)

_CHILD = r"""
import json, os, pickle, sys, time
import numpy as np
t0 = time.perf_counter()
from pbd_vs_fem.pbd.fast import kernels
from pbd_vs_fem.pbd.engine import Bonds, Engine
imp = time.perf_counter() - t0
kernels.PARALLEL_MIN_SITES = int(sys.argv[3])  # 0: the parallel kernels at every size
res = {"import_s": imp}
models = pickle.load(open(sys.argv[1], "rb"))
for name, m in models:
    e = Engine(m, backend="numba")
    b = Bonds.of(m)
    u = np.zeros((2, m.n_sites)); out = np.empty_like(u)
    t = time.perf_counter(); e.advance(u, out, 1, b); res["first_" + name] = time.perf_counter() - t
    reps = max(5, min(2000, int(2e6 / m.n_sites)))
    best = 1e9
    for r in range(int(sys.argv[2])):
        t = time.perf_counter()
        for s in range(reps):
            e.advance(u, out, 2 + s, b); u, out = out, u
        best = min(best, (time.perf_counter() - t) / reps)
    res["ms_" + name] = best * 1e3
import numba
try:
    res["layer"] = numba.threading_layer()
except ValueError:  # no parallel kernel ran
    res["layer"] = "none started"
res["threads"] = numba.get_num_threads()
print(json.dumps(res))
"""


def _child(pkl, env_extra, rounds=ROUNDS, parallel_min=0):
    env = dict(os.environ, **env_extra)
    r = subprocess.run([sys.executable, "-c", _CHILD, pkl, str(rounds), str(parallel_min)], capture_output=True, text=True, env=env, timeout=1800)
    line = [s for s in r.stdout.splitlines() if s.startswith("{")]
    if not line:
        return {"error": r.stderr[-400:]}
    return json.loads(line[-1])


def bench_threading(sizes):
    models = [(f"{n:.0e}", build_model(bench_case(n, "square"))) for n in sizes]
    with tempfile.TemporaryDirectory() as d:
        pkl = str(Path(d) / "m.pkl")
        with open(pkl, "wb") as f:
            pickle.dump(models, f)
        print("numba threading layers, square barycentre, parallel kernels at every size, ms/step "
              "(min of %d rounds, fresh process each):" % ROUNDS)
        for label, env in (
            ("workqueue", {"NUMBA_THREADING_LAYER": "workqueue"}),
            ("omp", {"NUMBA_THREADING_LAYER": "omp"}),
            ("tbb", {"NUMBA_THREADING_LAYER": "tbb"}),
            ("one thread", {"NUMBA_THREADING_LAYER": "workqueue", "NUMBA_NUM_THREADS": "1"}),
        ):
            r = _child(pkl, env)
            if "error" in r:
                print(f"  {label:11s} unavailable: {r['error'].strip().splitlines()[-1][:120]}")
                continue
            cols = "  ".join(f"{k[3:]} sites {v:8.3f}" for k, v in r.items() if k.startswith("ms_"))
            print(f"  {label:11s} ({r['layer']}, {r['threads']} threads)  {cols}")
        # compile time: a cold cache, then the same cache again
        cache = str(Path(d) / "cache")
        small = [(n, build_model(bench_case(400, "square", rule))) for n, rule in
                 (("barycentre", "barycentre"), ("distance", "distance_weighted"), ("fracture", "fracture"))]
        with open(pkl, "wb") as f:
            pickle.dump(small, f)
        from pbd_vs_fem.pbd.fast import kernels

        cold = _child(pkl, {"NUMBA_CACHE_DIR": cache}, rounds=1, parallel_min=kernels.PARALLEL_MIN_SITES)
        warm = _child(pkl, {"NUMBA_CACHE_DIR": cache}, rounds=1, parallel_min=kernels.PARALLEL_MIN_SITES)
        for label, r in (("cold cache", cold), ("warm cache", warm)):
            if "error" in r:
                print(f"  compile ({label}) failed: {r['error'][-200:]}")
                continue
            firsts = "  ".join(f"{k[6:]} {v:.2f} s" for k, v in r.items() if k.startswith("first_"))
            print(f"  first step, {label}: {firsts} (import {r['import_s']:.2f} s)")


_COMPILE_CHILD = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
import bench_pbd as B
t0 = time.perf_counter()
if sys.argv[2] == "work":
    import importlib
    pkg = importlib.import_module("pbd_vs_fem.pbd")
    conv = lambda c: c
else:
    from bench_equilibrium import as_baseline, baseline_package
    pkg = baseline_package(sys.argv[2])
    conv = as_baseline
import importlib
kernels = importlib.import_module(pkg.__name__ + ".kernels")
Engine = importlib.import_module(pkg.__name__ + ".engine").Engine
res = {"import_s": time.perf_counter() - t0}
kernels.PARALLEL_MIN_SITES = 1000
import numpy as np
for rule in ("barycentre", "distance_weighted", "fracture"):
    for label, n in (("serial", 400), ("parallel", 2000)):
        m = pkg.build_model(conv(B.bench_case(n, "square", rule)))
        e = Engine(m, backend="numba")
        u = np.zeros((2, m.n_sites)); out = np.empty_like(u)
        t = time.perf_counter(); B.stepping(e, m)(u, out, 1); res[rule + " " + label] = time.perf_counter() - t
print(json.dumps(res))
"""


def bench_compile(baseline: str, rounds: int = 2):
    """The six step kernels' first steps (barycentre, distance-weighted,
    fracture; serial twin and parallel kernel) with numba's cache cold: a
    fresh process and an empty cache directory each time, the working tree
    and commit `baseline` in turn, `rounds` times; the minimum of each."""
    print(f"first step of each step kernel, numba cache cold (fresh process, empty NUMBA_CACHE_DIR; min of {rounds}, "
          "the working tree and the baseline in turn):")
    who = ["work"] + ([baseline] if baseline != "none" else [])
    best = {w: {} for w in who}
    for _ in range(rounds):
        for w in who:
            with tempfile.TemporaryDirectory() as d:
                env = dict(os.environ, NUMBA_CACHE_DIR=d)
                r = subprocess.run([sys.executable, "-c", _COMPILE_CHILD, str(HERE), w], capture_output=True, text=True,
                                   env=env, timeout=1800)
            line = [x for x in r.stdout.splitlines() if x.startswith("{")]
            if not line:
                print(f"  {w}: failed: {r.stderr[-300:]}")
                continue
            for k, v in json.loads(line[-1]).items():
                best[w][k] = min(best[w].get(k, math.inf), v)
    for w in who:
        if not best[w]:
            continue
        steps = {k: v for k, v in best[w].items() if k != "import_s"}
        label = "working tree" if w == "work" else f"commit {w}"
        print(f"  {label:16s} " + "  ".join(f"{k} {v:5.2f}" for k, v in steps.items())
              + f"  | six kernels {sum(steps.values()):5.1f} s (import {best[w]['import_s']:.2f} s)", flush=True)


_VECTOR_CHILD = r"""
import importlib, json, re, sys
import numpy as np
from numba import njit
from numba.core.errors import TypingError
sys.path.insert(0, sys.argv[1])
if sys.argv[2] == "work":
    # the run kernels live beside the step kernel they serve (pbd/fast/);
    # the uniform rules have none
    K = importlib.import_module("pbd_vs_fem.pbd.fast.kernels")
    for sub in ("distance", "fracture"):
        for k, v in vars(importlib.import_module("pbd_vs_fem.pbd.fast." + sub)).items():
            if k.startswith("_" + sub + "_run"):
                setattr(K, k, v)
else:
    from bench_equilibrium import baseline_package
    K = importlib.import_module(baseline_package(sys.argv[2]).__name__ + ".kernels")
res = {}
for D, P in K.RUN_KINDS:
    tag = f"{D}" if P == 1 else f"{D}p{P}"
    uni, dist, frac = (getattr(K, f"_{k}_run{tag}", None) for k in ("uniform", "distance", "fracture"))

    @njit(error_model="numpy")
    def d_uniform(off, rf, u, out, lead, src, da, broken):
        uni(0, 64, off, u, out, lead, src, False, 0.0, da, False)
        return True

    @njit(error_model="numpy")
    def d_distance(off, rf, u, out, lead, src, da, broken):
        return dist(0, 64, off, rf, u, out, lead, 0.0)

    if "ev" in frac.py_func.__code__.co_varnames[:frac.py_func.__code__.co_argcount]:
        # the run's reference bond vectors and their spread (`run_vectors`)
        @njit(error_model="numpy")
        def d_fracture(off, rf, u, out, lead, src, da, broken):
            return frac(0, 64, off, np.zeros(2 * off.shape[0]), 0.0, 0, broken, 1.5, 1.5, 3.0, rf, u, out, lead, False,
                        0.0, da, False)
    else:
        @njit(error_model="numpy")
        def d_fracture(off, rf, u, out, lead, src, da, broken):
            return frac(0, 64, off, 0, broken, 1.5, 1.5, 3.0, rf, u, out, lead, False, 0.0, da, False)

    off = np.arange(P * D, dtype=np.uint64)
    for name, f in (("uniform", d_uniform), ("distance", d_distance), ("fracture", d_fracture)):
        if name == "uniform" and uni is None:
            continue
        rest = (np.zeros((2, 200)), np.zeros((2, 200)), np.zeros(200, np.uint8), np.zeros((2, 0)), np.zeros(0),
                np.zeros(1000, np.bool_))
        try:  # the reference positions flat (2 N,), or by coordinate (2, N) (the working tree's period 2)
            f(off, np.zeros(400), *rest)
        except TypingError:
            f(off, np.zeros((2, 200)), *rest)
        asm = list(f.inspect_asm().values())[0]
        packed = len(re.findall(r"\tv(?:add|sub|mul|div|sqrt)pd\s[^\n]*%[yz]mm", asm))
        scalar = len(re.findall(r"\tv(?:add|sub|mul|div|sqrt)sd\s", asm))
        sqrt = len(re.findall(r"\tvsqrtpd\s[^\n]*%[yz]mm", asm))
        res[f"{name} {D}/{P}"] = [packed, scalar, sqrt]
print(json.dumps(res))
"""


def bench_vector(baseline: str):
    """Whether LLVM vectorised each run kernel (degree / period): its
    arithmetic instructions on 256/512-bit vectors (packed), on scalars,
    and its packed square roots, in the kernel compiled alone (a fresh
    process, no cache: numba gives the assembly of what it compiled), the
    working tree and commit `baseline`."""
    print("run kernels' assembly (compiled alone, fresh process): packed / scalar arithmetic instructions "
          "(add, sub, mul, div, sqrt), packed square roots; the distance-weighted and fracture kernels' "
          "anchored rows, the barycentre's without source term")
    for w in ["work"] + ([baseline] if baseline != "none" else []):
        with tempfile.TemporaryDirectory() as d:
            r = subprocess.run([sys.executable, "-c", _VECTOR_CHILD, str(HERE), w], capture_output=True, text=True,
                               env=dict(os.environ, NUMBA_CACHE_DIR=d), timeout=1800)
        line = [x for x in r.stdout.splitlines() if x.startswith("{")]
        label = "working tree" if w == "work" else f"commit {w}"
        if not line:
            print(f"  {label}: failed: {r.stderr[-300:]}")
            continue
        res = json.loads(line[-1])
        print(f"  {label:16s} " + "  ".join(f"{k} {v[0]}/{v[1]}/{v[2]}" for k, v in res.items()), flush=True)


# --- memory

def warm_kernels(kind="square", rules=("barycentre",)):
    """Load (compile or read from the cache) the serial and the parallel
    kernels outside any measurement."""
    from pbd_vs_fem.pbd.fast import kernels

    saved = kernels.PARALLEL_MIN_SITES
    try:
        for thr in (saved, 0):
            kernels.PARALLEL_MIN_SITES = thr
            for rule in rules:
                m = build_model(bench_case(100, kind, rule))
                run(m, steps=2, every=1, tol=1e-30, progress=False, backend="numba")
    finally:
        kernels.PARALLEL_MIN_SITES = saved


def bench_memory(n):
    print(f"memory (tracemalloc, numpy arrays), {n:.0e} sites: build peak, run peak (20 steps, 2 saved; model "
          "included), estimate; the barycentre rule, and the distance-weighted one (whose steppers of a body with "
          "runs of period 2, the honeycomb's, hold the reference positions by coordinate)")
    out = {}
    for kind in LATTICE_KINDS:
        for rule in ("barycentre", "distance_weighted"):
            warm_kernels(kind, (rule,))
            tracemalloc.start()
            m = build_model(bench_case(n, kind, rule))
            _, build_peak = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            run(m, steps=20, every=None, progress=False)
            _, run_peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            N, nnz = m.n_sites, m.neighbours.nnz
            peak = max(build_peak, run_peak)
            est = estimate_run_bytes(N, 2, nnz, kernels=True, distance=rule == "distance_weighted")
            out[f"{kind} {rule.replace('_', '-')}"] = (build_peak / N, run_peak / N, est / N)
            print(
                f"  {kind:10s} {rule:17s} {N:8d} sites, {nnz / N:.2f} bonds/site: build peak {build_peak / N:6.0f} "
                f"B/site, run peak {run_peak / N:6.0f} B/site; estimate {est / N:6.0f} B/site ({est / peak:.2f} of "
                "measured)",
                flush=True,
            )
            del m
    return out


# --- equilibrium

def bench_equilibrium(sizes, lu_sizes, rounds=ROUNDS):
    print("equilibrium, square barycentre, clamped left, right pulled (AMG: min of %d rounds at 1e5, 2 at 1e6, 1 above; LU one round):" % ROUNDS)
    ts = []
    lu_times = {}
    for n in sizes:
        m = build_model(bench_case(n, "square"))
        disp = np.array([[0.0, 0.0], [10.0, 3.0]])
        best = math.inf
        for _ in range(rounds if n <= 100_000 else 2 if n <= 1_000_000 and rounds > 1 else 1):
            t = time.perf_counter()
            x = equilibrium(m, disp, method="amg")
            best = min(best, time.perf_counter() - t)
        ts.append(best)
        line = f"  {m.n_body:8d} body sites: AMG {best:7.2f} s"
        if n in lu_sizes:
            t = time.perf_counter()
            xl = equilibrium(m, disp, method="lu")
            tl = time.perf_counter() - t
            lu_times[n] = tl
            line += f", LU {tl:7.2f} s (they differ by {np.abs(x - xl).max() / 10:.1e} of the leader displacement)"
        # the fixed point: one step from it moves it by
        e = Engine(m)
        u = _disp(m, x)
        out = np.empty_like(u)
        stepping(e, m)(u, out, 1, disp=disp)
        line += f"; one step from it moves it {np.abs(out - u).max():.1e}"
        print(line, flush=True)
        del m
    k = math.nan
    if len(sizes) > 1:
        k = np.polyfit(np.log(sizes), np.log(ts), 1)[0]
        print(f"  fitted exponent (AMG time ~ n^k): k = {k:.2f}")
    return dict(zip(sizes, ts)), lu_times, k


# --- astm_square: the fixed point and relaxation (the paper's unexplained asymmetry)

def astm_square(max_steps: int) -> None:
    shape = ASTMD638("I", scale=30 / 19)
    left, right = shape.grips()
    case = Case(
        "astm_square", "benchmark", shape, Lattice("square"),
        leaders=(LeaderRegion("left", left), LeaderRegion("right", right, Program((2.5, 0.0), 150))),
        steps=2650,
    )
    m = build_model(case)
    d = 375.0
    t_eq = math.inf
    for _ in range(ROUNDS):
        t0 = time.perf_counter()
        x_eq = equilibrium(m, method="lu")
        t_eq = min(t_eq, time.perf_counter() - t0)
    t0 = time.perf_counter()
    x_it = equilibrium(m, method="amg")
    t_it = time.perf_counter() - t0
    print(f"astm_square: {m.n_body} body + {m.n_frame} frame sites")
    print(f"  equilibrium: LU {t_eq * 1e3:.1f} ms, AMG {t_it * 1e3:.1f} ms (they differ by {np.abs(x_eq - x_it).max():.1e})")
    eng = Engine(m)
    advance = stepping(eng, m)
    u = _disp(m, x_eq)
    out = np.empty_like(u)
    advance(u, out, case.steps)
    err_eq = np.abs(out - u).max()
    print(f"  one Jacobi step from the LU fixed point moves it by {err_eq:.1e} (of d = {d})")

    ueq = _disp(m, x_eq)
    x0 = m.reference[: m.n_body]
    key = {(round(p[0], 6), round(p[1], 6)): i for i, p in enumerate(x0)}
    my = np.array([key[(round(p[0], 6), round(30.0 - p[1], 6))] for p in x0])
    xc = 0.5 * (x0[:, 0].min() + x0[:, 0].max())
    mx = np.array([key.get((round(2 * xc - p[0], 6), round(p[1], 6)), -1) for p in x0])
    ok = mx >= 0

    def asymmetry(uu):
        """Largest departure from the mirror x -> 2 xc - x (u_x + u_x' = d)."""
        ub = uu[:, : m.n_body]
        return np.abs(ub[0, ok] + ub[0, mx[ok]] - d).max()

    u = np.zeros((2, m.n_sites))
    out = np.empty_like(u)
    tol = max(1e-9 * d, 10 * err_eq)
    t0 = time.perf_counter()
    reached = None
    report = {}
    for t in range(1, max_steps + 1):
        advance(u, out, t)
        u, out = out, u
        if t in (150, 2650, 10000, 100000):
            report[t] = (np.abs(u - ueq).max(), asymmetry(u))
        if t > 150 and t % 100 == 0 and np.abs(u - ueq).max() < tol:
            reached = t
            break
    t_rel = time.perf_counter() - t0
    for t, (e, a) in report.items():
        print(f"  step {t:6d}: max |x - x_fixed| = {e:.3e} ({e / d:.1e} of d); mirror asymmetry {a:.3e}")
    if reached:
        print(
            f"  relaxation reaches {tol:.1e} of the fixed point at step {reached} in {t_rel:.1f} s "
            f"({t_rel / reached * 1e3:.3f} ms/step): equilibrium (LU) is {t_rel / t_eq:.0f}x faster"
        )
    else:
        e = np.abs(u - ueq).max()
        print(f"  relaxation: {max_steps} steps in {t_rel:.1f} s, still {e:.2e} away (tol {tol:.1e}); equilibrium is > {t_rel / t_eq:.0f}x faster")
    ub = ueq[:, : m.n_body]
    print(f"  fixed point y-mirror asymmetry (y -> 30 - y): u_x {np.abs(ub[0] - ub[0, my]).max():.1e}, u_y {np.abs(ub[1] + ub[1, my]).max():.1e}")
    print(
        f"  body sites x in [{x0[:, 0].min():g}, {x0[:, 0].max():g}] (shape length {shape.dim('L0'):.3f}); "
        f"left grip {np.unique(x0[m.leader_region[:m.n_body] == 0, 0]).size} columns, "
        f"right grip {np.unique(x0[m.leader_region[:m.n_body] == 1, 0]).size} columns"
    )
    print(f"  fixed point x-mirror asymmetry about x = {xc:g}: {asymmetry(ueq):.3f} ({asymmetry(ueq) / d:.1e} of d)")


# --- small bodies: the per-call floor and the serial / parallel / scipy crossover

def bench_small(sizes=(500, 5_000, 20_000, 100_000)):
    """ms/step of the serial twins, the parallel kernels and scipy on small
    square bodies (the sizes the catalogue runs), and the per-call floor:
    a kernel call on a 1-site body, no engine around it."""
    from pbd_vs_fem.pbd.fast import kernels

    warm_kernels("square", ("barycentre", "distance_weighted", "fracture"))
    one = build_model(Case("one", "floor", Rectangle(0.4, 0.4), Lattice("square"),
                           leaders=(LeaderRegion("all", Box(), Program((0.1, 0.0), 5)),), steps=5))
    floor = {}
    saved = kernels.PARALLEL_MIN_SITES
    try:
        for label, thr in (("serial", 10**12), ("parallel", 0)):
            kernels.PARALLEL_MIN_SITES = thr
            st = kernels.stepper(one, np.zeros(one.neighbours.nnz, bool))
            u = np.zeros((2, one.n_sites))
            out = np.empty_like(u)
            lead = np.zeros(one.n_body, np.uint8)
            floor[label] = best_per_call(lambda: st(u, out, lead), 2000, ROUNDS) * 1e6
        print(f"per-call floor (a 1-site body, the kernel alone, best of {ROUNDS} x 2000 calls): serial "
              f"{floor['serial']:.1f} us, parallel {floor['parallel']:.1f} us")
        print(f"small bodies, square lattice, ms/step through Engine.advance (min of {ROUNDS} rounds); "
              f"PARALLEL_MIN_SITES = {saved}; auto from {_engine().KERNEL_MIN_SITES} sites (distance weights, "
              "fracture; the uniform rules step on scipy)")
        print(f"  {'sites':>8s} {'rule':17s} {'serial':>8s} {'parallel':>8s} {'scipy':>8s}")
        for n in sizes:
            base = build_model(bench_case(n, "square"))
            reps = max(5, min(500, int(1e6 / base.n_sites)))
            for rule in ("barycentre", "distance_weighted", "fracture"):
                m = with_rule(base, "square", rule)
                res = {}
                for label, thr in (("serial", 10**12), ("parallel", 0)):
                    kernels.PARALLEL_MIN_SITES = thr
                    res[label], _ = time_engine(Engine(m, backend="numba"), m, reps, check=3)
                res["scipy"], _ = time_engine(Engine(m, backend="scipy"), m, reps, check=3)
                print(f"  {m.n_sites:8d} {rule:17s} {res['serial']:8.4f} {res['parallel']:8.4f} {res['scipy']:8.4f}",
                      flush=True)
    finally:
        kernels.PARALLEL_MIN_SITES = saved
    return floor


def _engine():
    from pbd_vs_fem.pbd import engine

    return engine


# --- the issue's table (PBD rows), in one run

TABLE_ROWS = (
    ("square", "barycentre"), ("square", "distance_weighted"),
    ("hexagonal", "barycentre"), ("hexagonal", "distance_weighted"),
    ("honeycomb", "barycentre"), ("square", "fracture"),
    # beyond the issue's table: the rows its aim covers too
    ("honeycomb", "distance_weighted"), ("square", "poisson"), ("hexagonal", "fracture"),
    ("honeycomb", "poisson"), ("honeycomb", "fracture"),
)


def bench_table(bw, n: int, peers: bool, eq_sizes, mem_n: int, combos=TABLE_ROWS, baseline="none"):
    """The PBD rows of issue 13's table at `n` sites, measured side by side
    in this run: steps (project, best peer, copy roofline, the package at
    commit `baseline`), the exact equilibrium (AMG, and its exponent over
    `eq_sizes`), peak bytes per site."""
    rows = bench_steps(bw, (n,), peers, combos=list(combos), rounds=25, check=5, baseline=baseline)
    eq, lu, k = bench_equilibrium(eq_sizes, (eq_sizes[0],), rounds=3)
    mem = bench_memory(mem_n)
    print()
    print(f"| work ({n:.0e} sites) | project | best peer here | copy roofline | project / roofline | "
          f"compute bound (ns/bond) | project / best peer | runs off (CSR path) | paired ratio | bytes moved / bw | "
          f"commit {baseline} | paired ratio to it |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        peers_t = {"plain numba": r["plain"], "taichi CPU": r["taichi"], "warp CPU": r["warp"]}
        peers_t = {k_: v for k_, v in peers_t.items() if v == v}
        if peers_t:
            best = min(peers_t, key=peers_t.get)
            pt = f"{best} {peers_t[best]:.1f} ms"
            ratio = f"{r['numba'] / peers_t[best]:.2f}"
        else:
            pt, ratio = "(no peer kernel for this rule)", "-"
        print(f"| PBD step, {r['kind']}, {r['rule'].replace('_', '-')} | {r['numba']:.1f} ms (scipy {r['scipy']:.1f}) "
              f"| {pt} | {r['roof']:.1f} ms | {r['numba'] / r['roof']:.2f} | {r['cpu']:.1f} ms ({r['ns_bond']:.2f}) "
              f"| {ratio} | {r['csr']:.1f} ms | {r['paired']:.2f} | {r['moved']:.1f} ms | {r['base']:.1f} ms "
              f"| {r['paired_base']:.2f} |")
    big = max(eq)
    print(f"| PBD exact equilibrium, {big:.0e} sites (square, barycentre) | AMG {eq[big]:.1f} s, n^{k:.2f} over "
          f"{', '.join(f'{x:.0e}' for x in eq)} | LU {lu[eq_sizes[0]]:.1f} s at {eq_sizes[0]:.0e} | O(n) | - | - | - | - | - | - | - | - |")
    worst = max(mem.values(), key=lambda v: max(v[0], v[1]))
    print("| peak memory, PBD (build and run, model included) | "
          + ", ".join(f"{k_} {max(v[0], v[1]):.0f}" for k_, v in mem.items())
          + f" B/site | - | - | - | - | - | - | - | - | - | - |")
    return rows, eq, mem


def bench_gain(refinements=(1, 4, 12), rounds=5):
    """The fast paths' gain on the user's sizes, paired: astm_square at a,
    a/4, a/12 (7 285, 107 829, 950 953 sites), each rule with a kernel (and
    the barycentre rule, which has none) stepped on backend 'numba' and
    'scipy' in alternated rounds; the scipy / kernel ratio of each round,
    its median (the rule the project keeps a fast path by: >= 1.3); then
    `equilibrium` 'amg' with the aggregation multigrid against pyamg's
    smoothed aggregation (PBD_VS_FEM_FAST=1 / 0) at a/4 and a/12."""
    from pbd_vs_fem.catalogue import get_case
    from pbd_vs_fem.pbd import fast

    base = get_case("astm_square")
    rules = (("barycentre", {}), ("distance_weighted", {"rule": Rule("distance_weighted")}),
             ("barycentre+fracture", {"fracture": Fracture(1.5)}))
    for d in refinements:
        for label, kw in rules:
            case = dataclasses.replace(base, lattice=dataclasses.replace(base.lattice, a=1.0 / d), **kw)
            m = build_model(case)
            steps = max(10, min(300, int(3e7 / m.n_sites)))
            res = {"numba": [], "scipy": []}
            last = {b: run(m, steps=20, tol=None, backend=b, pe1=False, progress=False) for b in res}  # compile, load
            for r in range(rounds):
                for b in (("numba", "scipy") if r % 2 == 0 else ("scipy", "numba")):
                    t = time.perf_counter()
                    run(m, steps=steps, tol=None, backend=b, pe1=False, progress=False)
                    res[b].append((time.perf_counter() - t) / steps * 1e3)
            ratios = sorted(q / k for q, k in zip(res["scipy"], res["numba"]))
            dev = np.abs(last["numba"].positions[-1] - last["scipy"].positions[-1]).max()
            print(f"{m.n_sites:>8} sites {label:<20} ms/step min kernel {min(res['numba']):.3f} scipy "
                  f"{min(res['scipy']):.3f}; scipy/kernel paired median {np.median(ratios):.2f} (min {ratios[0]:.2f}, "
                  f"max {ratios[-1]:.2f}); max|dx| {dev:.1e}; load {os.getloadavg()[0]:.1f}", flush=True)
    saved = os.environ.get(fast.ENV)
    try:
        for d in refinements[1:]:
            m = build_model(dataclasses.replace(base, lattice=dataclasses.replace(base.lattice, a=1.0 / d)))
            os.environ[fast.ENV] = "1"
            equilibrium(m, method="amg")  # compile, load
            res = {"1": [], "0": []}
            for r in range(3):
                for v in (("1", "0") if r % 2 == 0 else ("0", "1")):
                    os.environ[fast.ENV] = v
                    t = time.perf_counter()
                    equilibrium(m, method="amg")
                    res[v].append(time.perf_counter() - t)
            ratios = sorted(b / a for a, b in zip(res["1"], res["0"]))
            print(f"{m.n_body:>8} body sites equilibrium: multigrid min {min(res['1']):.2f} s, pyamg SA + CG min "
                  f"{min(res['0']):.2f} s; pyamg / multigrid paired median {np.median(ratios):.2f}; "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)
    finally:
        if saved is None:
            os.environ.pop(fast.ENV, None)
        else:
            os.environ[fast.ENV] = saved


SECTIONS = ("table", "small", "steps", "threading", "compile", "vector", "memory", "equilibrium", "astm", "gain")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="smaller sizes (1e5 steps, 1e4-1e5 equilibrium)")
    p.add_argument("--full", action="store_true",
                   help="every section at full size (threading, 1e5 and 1e6 steps of every lattice x rule, "
                        "equilibrium to 4e6 with LU to 1e6, astm relaxation; tens of minutes)")
    p.add_argument("--no-peers", action="store_true", help="skip taichi and warp")
    p.add_argument("--only", nargs="+", choices=SECTIONS, help="run only these sections")
    p.add_argument("--rows", nargs="+", metavar="LATTICE:RULE",
                   help="only these rows of the table (e.g. honeycomb:distance_weighted)")
    p.add_argument("--baseline", default=BASELINE,
                   help=f"commit timed beside the working tree in the step rows (default {BASELINE}; 'none': not timed)")
    p.add_argument("--row", nargs=5, metavar=("LATTICE", "RULE", "SITES", "ROUNDS", "CHECK"),
                   help="one row of the step table with the peers, as JSON (run in the peer environment)")
    a = p.parse_args(argv)
    if a.row:
        kind, rule, n, rounds, check = a.row
        print(json.dumps(interleaved_row(kind, rule, int(n), int(rounds), int(check), peers=True, baseline=a.baseline)))
        return
    combos = TABLE_ROWS
    if a.rows:
        combos = tuple(tuple(r.split(":", 1)) for r in a.rows)
        bad = [r for r in combos if len(r) != 2 or r[0] not in LATTICE_KINDS or r[1] not in RULE_NAMES]
        if bad:
            p.error(f"--rows takes LATTICE:RULE with LATTICE in {LATTICE_KINDS} and RULE in {RULE_NAMES}, got {bad}")
    only = set(a.only or (SECTIONS if a.full else ("table", "small")))
    t_start = time.perf_counter()
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start (shared machine); "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    bw = copy_bandwidth()
    print(f"memory-copy bandwidth (np.copyto, 256 MiB, best of {ROUNDS}): {bw / 1e9:.1f} GB/s")
    if "small" in only:
        bench_small((500, 5_000, 20_000) if a.quick else (500, 5_000, 20_000, 100_000))
    if "table" in only:
        if a.quick:
            bench_table(bw, 100_000, not a.no_peers, (25_000, 100_000), 100_000, combos, a.baseline)
        else:
            bench_table(bw, 1_000_000, not a.no_peers, (100_000, 1_000_000), 200_000, combos, a.baseline)
    if "threading" in only:
        bench_threading((10_000, 100_000) if a.quick else (10_000, 100_000, 1_000_000))
    if "compile" in only:
        bench_compile(a.baseline)
    if "vector" in only:
        bench_vector(a.baseline)
    if "steps" in only:
        bench_steps(bw, (10_000, 100_000) if a.quick else (100_000, 1_000_000), not a.no_peers,
                    combos=list(combos) if a.rows else None, baseline=a.baseline)
    if "memory" in only:
        bench_memory(100_000 if a.quick else 1_000_000)
    if "equilibrium" in only:
        if a.quick:
            bench_equilibrium((25_000, 100_000, 400_000), (25_000, 100_000))
        else:
            bench_equilibrium((100_000, 1_000_000, 4_000_000), (25_000, 100_000, 1_000_000))
    if "astm" in only:
        astm_square(20_000 if a.quick else 100_000)
    if "gain" in only:
        bench_gain((1, 4) if a.quick else (1, 4, 12))
    print(f"load average {os.getloadavg()[0]:.1f} at the end; {time.perf_counter() - t_start:.0f} s in all")


if __name__ == "__main__":
    main()
