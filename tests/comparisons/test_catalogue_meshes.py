"""The default mesher on every distinct mesh of the catalogue (the 24 of
benchmarks/mesh_quality_study.py: the leader boxes as written, as
compare_case clamps them, and on the union of lattice cells): a valid mesh
(no inverted, duplicate or unused element or vertex, conforming, the
shape's area), its constraints kept (the PSLG's vertices are its first
vertices, where they were, and every PSLG segment is a chain of its edges),
quality at least the bounds stated below, and at least gmsh's on all three
measures where gmsh is installed."""
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

import pbd_vs_fem.fem.mesh as M
from pbd_vs_fem.fem import meshers as MS
from pbd_vs_fem.fem import pslg as PS

_STUDY = Path(__file__).resolve().parents[2] / "benchmarks" / "mesh_quality_study.py"

pytestmark = pytest.mark.xdist_group("catalogue_meshes")

#: Quality bounds (min angle, 1 % quantile of the smallest angles, worst
#: 2 r_in / R_circ) per method, below the worst measured. Placed: 41.69 /
#: 41.69 / 0.757 (the oblique case's clamped boxes; a placed mesh below
#: `PLACED_GOOD_ANGLE`, the ASTM square lattice's cell union at 37.4, gives
#: way to the smoothed refinement). Smoothed: the smallest angle at least
#: Triangle's bound, or the PSLG's smallest input angle where that is
#: smaller (30 degrees on two honeycomb cell unions); 30.0 / 30.0 / 0.608
#: at worst.
BOUNDS = {"placed": (41.5, 41.5, 0.75), "smoothed": (MS.MIN_ANGLE, 30.0, 0.6)}


def _input_angle(V, S):
    """The smallest angle between two PSLG segments at a vertex (degrees)."""
    a = np.concatenate([S[:, 0], S[:, 1]])
    d = V[np.concatenate([S[:, 1], S[:, 0]])] - V[a]
    ang = np.arctan2(d[:, 1], d[:, 0])
    o = np.lexsort((ang, a))
    a, ang = a[o], ang[o]
    start = np.r_[True, a[1:] != a[:-1]]
    nxt = np.arange(len(a)) + 1
    last = np.flatnonzero(np.r_[start[1:], True])
    nxt[last] = np.flatnonzero(start)
    gap = (ang[nxt] - ang) % (2 * math.pi)
    single = np.bincount(np.cumsum(start) - 1)[np.cumsum(start) - 1] == 1
    return math.degrees(gap[~single & (gap > 1e-9)].min())


@pytest.fixture(scope="module")
def meshes():
    spec = importlib.util.spec_from_file_location("mesh_quality_study", _STUDY)
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    out = []
    for label, shape, boxes, h in study.distinct_meshes(("box", "compare")):
        lines = PS.cut_lines([b for _, b in boxes], shape.bounds) if boxes else []
        V, S, nb = PS.shape_pslg(shape, lines, h)
        info = {}
        p, t = M.triangulate(shape, lines, h, "triangle", info)
        out.append((label, shape, boxes, h, V, S, p, t, info["method"]))
    return out


def test_every_catalogue_mesh_is_valid_and_keeps_its_constraints(meshes):
    assert len(meshes) == 24
    assert {m[-1] for m in meshes} == {"placed", "smoothed"}
    for label, shape, boxes, h, V, S, p, t, method in meshes:
        # vertices: none twice, every one used; the PSLG's first, where they were
        assert len(np.unique(np.round(p / (1e-9 * h)), axis=0)) == len(p), label
        assert np.bincount(t.ravel(), minlength=len(p)).min() > 0, label
        np.testing.assert_array_equal(p[: len(V)], V, err_msg=label)
        # triangles: counter-clockwise, none twice, conforming, covering the shape
        x = p[t]
        det = (x[:, 1, 0] - x[:, 0, 0]) * (x[:, 2, 1] - x[:, 0, 1]) - (x[:, 1, 1] - x[:, 0, 1]) * (x[:, 2, 0] - x[:, 0, 0])
        assert det.min() > 0, label
        assert len(np.unique(np.sort(t, axis=1), axis=0)) == len(t), label
        M.facet_arrays(t.T, len(p))  # raises where a facet has three triangles
        assert 0.5 * det.sum() == pytest.approx(shape.area, rel=2e-3), label
        # every PSLG segment is the chain of the mesh vertices on it, each link an edge
        edges = set((np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1) @ [len(p), 1]).tolist())
        A, B = V[S[:, 0]], V[S[:, 1]]
        L = np.hypot(*(B - A).T)
        near = cKDTree(p).query_ball_point(0.5 * (A + B), 0.5 * L * (1 + 1e-9) + 1e-9 * h)
        for k, cand in enumerate(near):
            cand = np.asarray(cand)
            d = (B[k] - A[k]) / L[k]
            rel = p[cand] - A[k]
            on = np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]) < 1e-9 * h
            chain = cand[on][np.argsort(rel[on] @ d)]
            assert chain[0] == S[k, 0] and chain[-1] == S[k, 1], label
            links = np.sort(np.column_stack([chain[:-1], chain[1:]]), axis=1) @ [len(p), 1]
            assert all(e in edges for e in links.tolist()), (label, k)
        if method == "placed":  # no point added on a segment
            assert all(int(a) * len(p) + int(b) in edges for a, b in np.sort(S, axis=1)), label


def test_every_catalogue_mesh_meets_the_quality_bounds(meshes):
    for label, shape, boxes, h, V, S, p, t, method in meshes:
        q = M.angle_quality(p.T, t.T)
        lo_angle, lo_p1, lo_ratio = BOUNDS[method]
        if method == "smoothed":
            lo_angle = min(lo_angle, _input_angle(V, S)) - 1e-6
        assert q["min_angle"] >= lo_angle, (label, q)
        assert q["angle_p1"] >= lo_p1 - 1e-6, (label, q)
        assert q["radius_ratio"] >= lo_ratio, (label, q)
        if method == "smoothed":  # Triangle's area bound holds after the quality pass
            x = p[t]
            area = 0.5 * ((x[:, 1, 0] - x[:, 0, 0]) * (x[:, 2, 1] - x[:, 0, 1])
                          - (x[:, 1, 1] - x[:, 0, 1]) * (x[:, 2, 0] - x[:, 0, 0]))
            assert area.max() <= MS.AREA_FACTOR * math.sqrt(3) / 4 * h * h * (1 + 1e-9), label


def test_input_angle_of_known_pslgs():
    # a unit square and a 30-degree wedge
    V = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    S = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    assert _input_angle(V, S) == pytest.approx(90.0, abs=1e-12)
    W = np.array([[0, 0], [1, 0], [math.cos(math.pi / 6), math.sin(math.pi / 6)]])
    assert _input_angle(W, np.array([[0, 1], [1, 2], [2, 0]])) == pytest.approx(30.0, abs=1e-12)


def test_every_catalogue_mesh_at_least_gmsh(meshes):
    """The default mesher's minimum angle, 1 % quantile of the smallest
    angles and worst radius ratio are each at least gmsh's (Frontal-Delaunay,
    MeshSizeMax = h, the same boxes embedded) on every catalogue mesh."""
    pytest.importorskip("gmsh")
    worse = []
    for label, shape, boxes, h, V, S, p, t, method in meshes:
        lines = PS.cut_lines([b for _, b in boxes], shape.bounds) if boxes else []
        gp, gt = M.triangulate(shape, lines, h, "gmsh")
        ours, theirs = M.angle_quality(p.T, t.T), M.angle_quality(gp.T, gt.T)
        worse += [(label, k, ours[k], theirs[k]) for k in ours if ours[k] < theirs[k] - 1e-9]
    assert not worse
