"""Peer implementations of the PBD step (taichi CPU, warp CPU), run in the
benchmark-only environment (see README.md here), never imported by the
project.

Usage: python peer_kernels.py IN.npz OUT.npz
IN holds the step's arrays (indptr, indices, ref, lead, fptr, fidx, fdat,
u0 (2, N), rule 0 barycentre / 1 distance-weighted, reps, rounds, check); OUT gets,
per peer, the displacements after `check` steps from u0 and the best
ms/step over `rounds` rounds. Prints one JSON line.

`taichi_step` and `warp_step` give the bare step functions: bench_pbd.py
imports them in this environment to time the peers in the same process as
the project's kernels, round by round (``bench_pbd.py --row``).
"""

import json
import sys
import time

import numpy as np


def _run(step, u0, reps, rounds, check):
    u = u0.copy()
    out = np.empty_like(u)
    step(u, out)  # compile
    u = u0.copy()
    for _ in range(check):
        step(u, out)
        u, out = out, u
    first = u.copy()
    best = np.inf
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(reps):
            step(u, out)
            u, out = out, u
        best = min(best, (time.perf_counter() - t) / reps)
    return first, best * 1e3


def taichi_peer(d):
    return _run(taichi_step(d), d["u0"], int(d["reps"]), int(d["rounds"]), int(d["check"]))


def warp_peer(d):
    return _run(warp_step(d), d["u0"], int(d["reps"]), int(d["rounds"]), int(d["check"]))


def taichi_step(d):
    """taichi's step(u, out) on the arrays of `d` (compiled on first call)."""
    import taichi as ti

    ti.init(arch=ti.cpu, default_fp=ti.f64, fast_math=False, log_level=ti.ERROR)
    nb = int(len(d["indptr"]) - 1)
    nf = int(len(d["fptr"]) - 1)
    dist = int(d["rule"]) == 1

    @ti.kernel
    def followers(indptr: ti.types.ndarray(), indices: ti.types.ndarray(), ref: ti.types.ndarray(),
                  lead: ti.types.ndarray(), u: ti.types.ndarray(), out: ti.types.ndarray(), dist: ti.i32):
        for j in range(nb):
            if lead[j] != 0:
                out[0, j] = u[0, j]
                out[1, j] = u[1, j]
            else:
                a = indptr[j]
                b = indptr[j + 1]
                sx = 0.0
                sy = 0.0
                if dist == 0:
                    w = 1.0 / (b - a)
                    for q in range(a, b):
                        k = indices[q]
                        sx += w * u[0, k]
                        sy += w * u[1, k]
                else:
                    rs = 0.0
                    for q in range(a, b):
                        k = indices[q]
                        gx = ref[k, 0] - ref[j, 0] + u[0, k] - u[0, j]
                        gy = ref[k, 1] - ref[j, 1] + u[1, k] - u[1, j]
                        dd = ti.sqrt(gx * gx + gy * gy)
                        rs += dd
                        sx += dd * u[0, k]
                        sy += dd * u[1, k]
                    inv = 1.0 / rs
                    sx *= inv
                    sy *= inv
                out[0, j] = sx
                out[1, j] = sy

    @ti.kernel
    def frame(fptr: ti.types.ndarray(), fidx: ti.types.ndarray(), fdat: ti.types.ndarray(), out: ti.types.ndarray()):
        for i in range(nf):
            sx = 0.0
            sy = 0.0
            for q in range(fptr[i], fptr[i + 1]):
                k = fidx[q]
                sx += fdat[q] * out[0, k]
                sy += fdat[q] * out[1, k]
            out[0, nb + i] = sx
            out[1, nb + i] = sy

    args = [np.ascontiguousarray(d[k]) for k in ("indptr", "indices", "ref", "lead")]
    fargs = [np.ascontiguousarray(d[k]) for k in ("fptr", "fidx", "fdat")]

    def step(u, out):
        followers(*args, u, out, int(dist))
        frame(*fargs, out)
        ti.sync()

    return step


def warp_step(d):
    """warp's step(u, out) on the arrays of `d` (compiled on first call)."""
    import warp as wp

    wp.config.quiet = True
    wp.init()
    nb = int(len(d["indptr"]) - 1)
    nf = int(len(d["fptr"]) - 1)

    @wp.kernel
    def followers(indptr: wp.array(dtype=wp.int64), indices: wp.array(dtype=wp.int32), ref: wp.array2d(dtype=wp.float64),
                  lead: wp.array(dtype=wp.uint8), u: wp.array2d(dtype=wp.float64), out: wp.array2d(dtype=wp.float64),
                  dist: int):
        j = wp.tid()
        if lead[j] != wp.uint8(0):
            out[0, j] = u[0, j]
            out[1, j] = u[1, j]
            return
        a = int(indptr[j])
        b = int(indptr[j + 1])
        sx = wp.float64(0.0)
        sy = wp.float64(0.0)
        if dist == 0:
            w = wp.float64(1.0) / wp.float64(b - a)
            for q in range(a, b):
                k = int(indices[q])
                sx += w * u[0, k]
                sy += w * u[1, k]
        else:
            rs = wp.float64(0.0)
            for q in range(a, b):
                k = int(indices[q])
                gx = ref[k, 0] - ref[j, 0] + u[0, k] - u[0, j]
                gy = ref[k, 1] - ref[j, 1] + u[1, k] - u[1, j]
                dd = wp.sqrt(gx * gx + gy * gy)
                rs += dd
                sx += dd * u[0, k]
                sy += dd * u[1, k]
            inv = wp.float64(1.0) / rs
            sx = sx * inv
            sy = sy * inv
        out[0, j] = sx
        out[1, j] = sy

    @wp.kernel
    def frame(fptr: wp.array(dtype=wp.int32), fidx: wp.array(dtype=wp.int32), fdat: wp.array(dtype=wp.float64),
              out: wp.array2d(dtype=wp.float64), nb: int):
        i = wp.tid()
        sx = wp.float64(0.0)
        sy = wp.float64(0.0)
        for q in range(int(fptr[i]), int(fptr[i + 1])):
            k = int(fidx[q])
            sx += fdat[q] * out[0, k]
            sy += fdat[q] * out[1, k]
        out[0, nb + i] = sx
        out[1, nb + i] = sy

    dev = "cpu"
    A = {k: wp.array(np.ascontiguousarray(d[k]), device=dev) for k in ("indptr", "indices", "ref", "lead", "fptr", "fidx", "fdat")}
    dist = int(d["rule"])

    def step(u, out):
        uu = wp.array(u, device=dev, copy=False)
        oo = wp.array(out, device=dev, copy=False)
        wp.launch(followers, dim=nb, inputs=[A["indptr"], A["indices"], A["ref"], A["lead"], uu, oo, dist], device=dev)
        if nf:
            wp.launch(frame, dim=nf, inputs=[A["fptr"], A["fidx"], A["fdat"], oo, nb], device=dev)
        wp.synchronize_device(dev)

    return step


def main():
    d = dict(np.load(sys.argv[1]))
    res, arrays = {}, {}
    for name, peer in (("taichi", taichi_peer), ("warp", warp_peer)):
        try:
            u, ms = peer(d)
            res[name] = ms
            arrays[name] = u
        except Exception as err:  # a peer that fails to build is reported, not fatal
            res[name] = f"failed: {type(err).__name__}: {err}"[:200]
    np.savez(sys.argv[2], **arrays)
    print(json.dumps(res))


if __name__ == "__main__":
    main()
