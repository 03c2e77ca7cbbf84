"""NGSolve on the benchmark's problem, run in the peer environment (see
README.md here), never imported by the project. Prints one JSON line.

    python ngsolve_peer.py same MESH.npz    # assembly + solve on the project's mesh
    python ngsolve_peer.py netgen SPEC.json # netgen mesh (maxh = h 2^refine, refined
                                            # `refine` times) + assembly + solve

The problem: P1 (VectorH1, order 1) plane-stress linear elasticity, E = 1,
nu = 0.3, every DOF in the left grip box held, every DOF in the right grip
box moved by (d, 0); sparse Cholesky, TaskManager on (all cores).
"""

import json
import math
import resource
import sys
import time

import numpy as np


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def main():
    import ngsolve as ng
    import netgen.meshing as nm
    from netgen.geom2d import SplineGeometry

    mode, path = sys.argv[1], sys.argv[2]
    base = rss_mb()
    out = {}
    if mode == "same":
        z = np.load(path)
        p, t = z["p"], z["t"]
        spec = json.loads(str(z["spec"]))
        t0 = time.perf_counter()
        m = nm.Mesh(dim=2)
        pids = m.AddPoints(np.ascontiguousarray(np.column_stack([p.T, np.zeros(p.shape[1])])))
        fd = m.Add(nm.FaceDescriptor(bc=1, domin=1, surfnr=1))
        m.AddElements(dim=2, index=fd, data=np.ascontiguousarray(t.T.astype(np.int32)), base=0)
        mesh = ng.Mesh(m)
        out["import_s"] = time.perf_counter() - t0
    else:
        spec = json.loads(open(path).read())
        t0 = time.perf_counter()
        geo = SplineGeometry()
        pts = []
        for seg in spec["segments"]:
            pts.append(geo.AppendPoint(*seg["start"]))
            if seg["kind"] == "arc":
                pts.append(geo.AppendPoint(*seg["control"]))
        k = 0
        n = len(pts)
        for seg in spec["segments"]:
            if seg["kind"] == "line":
                geo.Append(["line", pts[k], pts[(k + 1) % n]])
                k += 1
            else:
                # a rational quadratic spline through the tangent intersection: the exact arc
                geo.Append(["spline3", pts[k], pts[k + 1], pts[(k + 2) % n]])
                k += 2
        refine = int(spec.get("refine", 0))
        ngmesh = geo.GenerateMesh(maxh=spec["h"] * 2**refine)
        for _ in range(refine):  # uniform refinement, new boundary vertices on the true arcs
            ngmesh.Refine()
        mesh = ng.Mesh(ngmesh)
        out["mesh_s"] = time.perf_counter() - t0
    out["vertices"] = mesh.nv
    with ng.TaskManager():
        t0 = time.perf_counter()
        fes = ng.VectorH1(mesh, order=1)
        u, v = fes.TnT()
        E, nu = 1.0, 0.3
        mu, lam = E / 2 / (1 + nu), E * nu / (1 - nu * nu)  # plane stress
        eps = lambda w: ng.Sym(ng.Grad(w))  # noqa: E731
        a = ng.BilinearForm(fes, symmetric=True)
        a += (2 * mu * ng.InnerProduct(eps(u), eps(v)) + lam * ng.Trace(eps(u)) * ng.Trace(eps(v))) * ng.dx
        a.Assemble()
        out["assembly_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        xy = np.array([v.point for v in mesh.vertices])
        gl, gr = spec["grip_left"], spec["grip_right"]
        held = xy[:, 0] <= gl + 1e-9
        pulled = xy[:, 0] >= gr - 1e-9
        nvx = mesh.nv
        free = ng.BitArray(fes.ndof)
        free.Set()
        gfu = ng.GridFunction(fes)
        vals = gfu.vec.FV().NumPy()
        for comp in range(2):
            for mask, value in ((held, 0.0), (pulled, spec["d"] if comp == 0 else 0.0)):
                for i in (comp * nvx + np.flatnonzero(mask)).tolist():
                    free.Clear(i)
                vals[comp * nvx + np.flatnonzero(mask)] = value
        out["dirichlet_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        r = gfu.vec.CreateVector()
        r.data = -a.mat * gfu.vec
        inv = a.mat.Inverse(free, inverse="sparsecholesky")
        gfu.vec.data += inv * r
        out["solve_s"] = time.perf_counter() - t0
        uv = gfu.vec.FV().NumPy()
        mid = int(np.argmin(np.hypot(xy[:, 0] - spec["probe"][0], xy[:, 1] - spec["probe"][1])))
        out["probe_u"] = [float(uv[mid]), float(uv[nvx + mid])]
        out["probe_xy"] = [float(xy[mid, 0]), float(xy[mid, 1])]
    out["ndof"] = fes.ndof
    with open("/proc/self/status") as f:  # VmHWM: not inherited from the parent at fork, unlike ru_maxrss
        out["peak_mb"] = next(int(line.split()[1]) for line in f if line.startswith("VmHWM")) / 1024
    out["base_mb"] = base
    print(json.dumps(out))


if __name__ == "__main__":
    main()
