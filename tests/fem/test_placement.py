"""The default mesher's point placement (fem.placement): the invariants of
its meshes on the catalogue's distinct meshes, its kernels against direct
computations, the fallback to Triangle's refinement, the patch test on it."""
import math

import numpy as np
import pytest

import pbd_vs_fem.fem.mesh as M
from pbd_vs_fem.fem import mesh_cache as MC
from pbd_vs_fem.fem import meshers as MS
from pbd_vs_fem.fem import pslg as PS
from pbd_vs_fem.fem import star_search as PK
from pbd_vs_fem.fem import placement as PL
from pbd_vs_fem.geometry import ASTMD638, Rectangle


def _distinct_meshes():
    from pbd_vs_fem import catalogue as C

    seen = {}
    for name in C.CASES:
        c = C.get_case(name)
        key = (repr(c.shape), tuple((r.name, repr(r.region)) for r in c.leaders), c.fem.h)
        seen.setdefault(key, name)
    return sorted(seen.values())


#: On these the placed mesh wins; the other two (a box side h/2 from the
#: boundary: the placed strip's triangles have 26.6 degrees) are the
#: refinement's, smoothed.
PLACED = {"astm_square", "astm_square_rectangle", "tensile_oblique_fracture"}
#: The smallest angle the placed meshes of the catalogue reach (measured
#: 44.8-44.9: the right-angled corners' 45; benchmarks/mesh_quality_study.py section 5).
PLACED_BOUND = 44.5


@pytest.fixture(scope="module", params=_distinct_meshes())
def catalogue_mesh(request):
    from pbd_vs_fem.catalogue import get_case

    c = get_case(request.param)
    boxes = tuple((r.name, r.region) for r in c.leaders)
    lines = PS.cut_lines([b for _, b in boxes], c.shape.bounds)
    V, S, nb = PS.shape_pslg(c.shape, lines, c.fem.h)
    info = {}
    p, t = M.triangulate(c.shape, lines, c.fem.h, "triangle", info)
    return request.param, c, (V, S, nb), p, t, info["method"]


def test_catalogue_meshes_keep_the_pslg_and_are_valid(catalogue_mesh):
    name, c, (V, S, nb), p, t, method = catalogue_mesh
    assert method == ("placed" if name in PLACED else "smoothed")
    # no two vertices at one place, every vertex used, counter-clockwise
    assert len(np.unique(np.round(p / (1e-9 * c.fem.h)), axis=0)) == len(p)
    assert np.bincount(t.ravel(), minlength=len(p)).min() > 0
    a, b, d = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    det = (b[:, 0] - a[:, 0]) * (d[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (d[:, 0] - a[:, 0])
    assert det.min() > 0
    assert 0.5 * det.sum() == pytest.approx(c.shape.area, rel=2e-3)
    edges = {tuple(sorted(e)) for k in range(3) for e in t[:, [k, (k + 1) % 3]].tolist()}
    if method == "placed":
        # the PSLG's vertices are the first vertices, where they were; every segment is an edge
        np.testing.assert_array_equal(p[: len(V)], V)
        assert all(tuple(sorted(s)) in edges for s in S.tolist())
        assert M.angle_quality(p.T, t.T)["min_angle"] >= PLACED_BOUND
    else:
        # the smoothed refinement keeps the PSLG's vertices first, where they were (it may split segments)
        np.testing.assert_array_equal(p[: len(V)], V)
        assert M.angle_quality(p.T, t.T)["min_angle"] >= MS.MIN_ANGLE - 1e-6


def test_placed_boundary_is_the_pslg_boundary():
    """Boundary facets of the placed mesh are the PSLG's boundary segments,
    exactly: on the dog-bone every boundary vertex is a PSLG vertex, on the arcs."""
    s = ASTMD638("I", scale=30 / 19)
    gl, gr = s.grips()
    lines = PS.cut_lines([gl, gr], s.bounds)
    V, S, nb = PS.shape_pslg(s, lines, 2.0)
    info = {}
    p, t = M.triangulate(s, lines, 2.0, "triangle", info)
    assert info["method"] == "placed"
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    u, n = np.unique(e, axis=0, return_counts=True)
    boundary = {tuple(x) for x in u[n == 1].tolist()}
    assert boundary == {tuple(x) for x in np.sort(S[:nb], axis=1).tolist()}


def test_lattice_distance_is_the_distance_to_the_segments():
    rng = np.random.default_rng(1)
    A = rng.uniform(0, 10, (7, 2))
    B = A + rng.uniform(-2, 2, (7, 2))
    o, u, hs = np.array([0.3, -0.2]), np.array([math.cos(0.3), math.sin(0.3)]), 0.7
    w, s = np.array([-u[1], u[0]]), hs * math.sqrt(3) / 2
    frame = np.array([*o, *u, *w, hs, s])
    i0, j0, ni, nj, R = -3, -4, 25, 30, 2.5
    d = PL.lattice_distance(frame, i0, j0, ni, nj, A, B, R)
    J, I = np.mgrid[j0:j0 + nj, i0:i0 + ni]
    X = o + ((I + 0.5 * (J % 2)) * hs).ravel()[:, None] * u + (J * s).ravel()[:, None] * w
    f = np.clip(np.einsum("pkc,kc->pk", X[:, None] - A, B - A) / ((B - A) ** 2).sum(1), 0, 1)
    ref = np.hypot(*(X[:, None] - A - f[..., None] * (B - A)).transpose(2, 0, 1)).min(1).reshape(nj, ni)
    near = ref < R - 1e-12
    np.testing.assert_allclose(d[near], ref[near], rtol=0, atol=1e-12)
    assert np.all(np.isinf(d[ref > R + 1e-12]))


def test_maxmin_search_never_lowers_a_star_and_never_inverts():
    """One point at a time, each move keeps every triangle counter-clockwise
    and the smallest angle of the moved point's triangles does not fall: so
    the mesh's smallest angle does not fall either."""
    rng = np.random.default_rng(0)
    n = 12
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n)), -1).reshape(-1, 2).astype(float)
    inner = (g.min(1) > 0) & (g.max(1) < n - 1)
    g[inner] += rng.uniform(-0.3, 0.3, (inner.sum(), 2))
    S = np.zeros((0, 2), np.int64)
    t = PL._triangulate(g, S)
    before = PL.smallest_sines(g, t)
    q = PK._maxmin_sweeps(g, t, inner, 2, 6)
    after = PL.smallest_sines(q, t)
    assert after.min() > 0 and after.min() >= before.min() - 1e-15
    np.testing.assert_array_equal(q[~inner], g[~inner])  # the fixed points stay
    assert np.abs(q - g).max() > 1e-3  # and the search did move points
    # one point alone: its triangles' smallest angle rises, the others' do not change
    for v in np.flatnonzero(inner)[:20]:
        only = np.zeros(len(g), bool)
        only[v] = True
        q1 = PK._maxmin_sweeps(g, t, only, 1, 6)
        a1 = PL.smallest_sines(q1, t)
        star = (t == v).any(1)
        assert a1[star].min() >= before[star].min() - 1e-15
        np.testing.assert_array_equal(a1[~star], before[~star])


def test_merge_close_makes_corner_points_one():
    x = np.array([[0.5, 0.866], [0.866, 0.5], [5.0, 5.0], [5.1, 5.0], [5.0, 5.1], [9.0, 9.0]])
    out = PL._merge_close(x, 0.65)
    # the isolated pair becomes its midpoint, the cluster of three loses its later points
    assert any(np.allclose(o, [0.683, 0.683]) for o in out)
    assert sum(np.hypot(*(out - [5.0, 5.0]).T) < 0.2) == 1 and len(out) == 3
    d = np.hypot(*(out[:, None] - out[None]).transpose(2, 0, 1))
    assert d[np.triu_indices(len(out), 1)].min() >= 0.65


def test_fallback_to_the_refinement(monkeypatch):
    """A placement that fails (an exception, a point lost, angles below the
    bounds) gives Triangle's refinement, recorded as the method."""
    s = Rectangle(10.0, 6.0)
    info = {}
    M.triangulate(s, [], 1.0, "triangle", info)
    assert info["method"] == "placed"

    def broken(*a, **k):
        raise RuntimeError("placement failed")

    monkeypatch.setattr(PL, "placed_triangles", broken)
    p, t = M.triangulate(s, [], 1.0, "triangle", info)
    assert info["method"] == "smoothed"
    assert M.angle_quality(p.T, t.T)["min_angle"] >= MS.MIN_ANGLE - 1e-6
    with pytest.raises(ValueError, match="placement could not mesh"):
        MS._triangle_triangles(s, [], 1.0, "placed")
    monkeypatch.undo()
    # a placed mesh below the bounds is refused: a sliver added to a good mesh
    p, t = M.triangulate(s, [], 1.0, "triangle", info)
    assert MS._placed_quality_ok(p, t)
    sliver = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.1]])
    p2 = np.concatenate([p, sliver + [20.0, 0.0]])
    t2 = np.concatenate([t, len(p) + np.array([[0, 1, 2]])])
    assert not MS._placed_quality_ok(p2, t2)
    assert not MS._placed_quality_ok(np.concatenate([p, [[30.0, 0.0]]]), t)  # an unused point
    assert not MS._placed_quality_ok(p, t[:, [0, 2, 1]])  # clockwise


def test_the_cache_key_follows_the_algorithm(monkeypatch):
    s, box = Rectangle(10, 6), ()
    a = MC.cache_key(s, 1.0, box, "triangle")
    assert a != MC.cache_key(s, 1.0, box, "triangle-refine")
    monkeypatch.setattr(PL, "ALGORITHM", PL.ALGORITHM + ("changed",))
    assert MC.cache_key(s, 1.0, box, "triangle") != a


def test_linear_patch_test_is_exact_on_a_placed_mesh():
    """An affine displacement on the boundary of a placed dog-bone mesh gives
    the affine field everywhere (P1 and P2), and its constant strain."""
    from pbd_vs_fem.fem.assembly import make_space
    from pbd_vs_fem.fem.linear import stiffness_parts, strain
    from pbd_vs_fem.fem.material import lame_parameters
    from pbd_vs_fem.fem.solvers import solve_dirichlet

    s = ASTMD638("V", scale=4.0)
    M._mesh_cached.cache_clear()
    sm = M.mesh_shape(s, 2.0, mesher="triangle")
    assert sm.method == "placed"
    G = np.array([[0.01, 0.03], [-0.02, 0.015]])
    for order in (1, 2):
        space = make_space(sm.mesh, order)
        lam, mu = lame_parameters(1.0, 0.3, "stress")
        K = stiffness_parts(space).combine(lam, mu)
        x = space.doflocs
        exact = (np.array([0.1, -0.2]) + x @ G.T)[np.arange(len(x)), np.arange(len(x)) % 2]
        fixed = space.vector.get_dofs().all()
        u = solve_dirichlet(K, np.zeros(space.n_dofs), fixed, exact[fixed])
        assert np.max(np.abs(u - exact)) < 1e-11
        eps = strain(space, u)
        assert np.max(np.abs(eps - (0.5 * (G + G.T))[:, :, None, None])) < 1e-12


def test_corner_points_on_the_bisectors():
    """A rectangle's four corners (legs 1 and 0.8 after the PSLG's division)
    get one point each, on the bisector at CORNER_R times the mean leg; a
    T-junction of a box side with the boundary gets one per 90-degree sector."""
    s = Rectangle(4.0, 1.6)
    V, S, nb = PS.shape_pslg(s, [], 1.0)
    c = PL._corner_points(s, V, S)
    r = PL.CORNER_R * 0.5 * (1.0 + 0.8) / math.sqrt(2)
    want = np.array([[r, r], [4 - r, r], [4 - r, 1.6 - r], [r, 1.6 - r]])
    assert len(c) == 4
    assert all(np.hypot(*(c - w).T).min() < 1e-12 for w in want)
    V, S, nb = PS.shape_pslg(s, [((2.0, -1.0), (2.0, 3.0))], 1.0)
    c = PL._corner_points(s, V, S)
    assert len(c) == 8 and np.count_nonzero(np.abs(np.abs(c[:, 0] - 2.0) - c[:, 0].min()) < 1e-9) == 4


def test_triangle_quality_modes():
    eq = (0.0, 0.0, 1.0, 0.0, 0.5, math.sqrt(3) / 2)
    right = (0.0, 0.0, 1.0, 0.0, 0.0, 1.0)
    for mode in (0, 1, 2):
        assert PK._tri_quality(*eq, mode) == pytest.approx(1.0, abs=1e-12)
        assert PK._tri_quality(*right[:2], *right[4:], *right[2:4], mode) == -1.0  # clockwise
    s45 = math.sin(math.radians(45)) / math.sin(math.radians(60))
    rr = 2 * (math.sqrt(2) - 1)
    assert PK._tri_quality(*right, 0) == pytest.approx(s45, abs=1e-12)
    assert PK._tri_quality(*right, 1) == pytest.approx(rr, abs=1e-12)
    assert PK._tri_quality(*right, 2) == pytest.approx(min(s45, rr), abs=1e-12)


def test_worst_is_angle_quality():
    sm = M.mesh_shape(ASTMD638("IV", scale=2.0), 1.5, mesher="triangle-refine")
    p, t = sm.mesh.p.T.copy(), sm.mesh.t.T.astype(np.int64)
    sine, ratio, cross = PL.worst(p, t)
    q = M.angle_quality(sm.mesh.p, sm.mesh.t)
    assert math.degrees(math.asin(sine)) == pytest.approx(q["min_angle"], abs=1e-9)
    assert ratio == pytest.approx(q["radius_ratio"], abs=1e-12)
    x = p[t]
    det = (x[:, 1, 0] - x[:, 0, 0]) * (x[:, 2, 1] - x[:, 0, 1]) - (x[:, 1, 1] - x[:, 0, 1]) * (x[:, 2, 0] - x[:, 0, 0])
    assert cross == pytest.approx(det.min(), rel=1e-12)


def test_inside_rows_is_the_polygon_test():
    """The lattice rows' even-odd test agrees with the shape's own test on
    every lattice point farther than 0.01 from the boundary's chords (a
    rotated lattice over the dog-bone; the arcs' sagittas are below 0.005)."""
    s = ASTMD638("IV", scale=2.0)
    V, S, nb = PS.shape_pslg(s, [], 1.0)
    o, u, hs = np.array([0.1, 0.2]), np.array([math.cos(0.4), math.sin(0.4)]), 1.3
    w, sp = np.array([-u[1], u[0]]), hs * math.sqrt(3) / 2
    frame = np.array([*o, *u, *w, hs, sp])
    i0, j0, ni, nj = -10, -90, 200, 130  # the dog-bone spans u in [0, 227], w in [-90, 35]
    got = PL.inside_rows(frame, i0, j0, ni, nj, V[S[:nb, 0]], V[S[:nb, 1]])
    J, I = np.mgrid[j0:j0 + nj, i0:i0 + ni]
    X = np.column_stack(PL._lattice_point(frame, I.ravel(), J.ravel()))
    d = PL.lattice_distance(frame, i0, j0, ni, nj, V[S[:nb, 0]], V[S[:nb, 1]], 0.01).ravel()
    clear = np.isinf(d)
    want = s.contains(X[clear], tol=0.0)
    assert got.sum() > 1000 and not got[0].any() and not got[-1].any() and not got[:, 0].any()
    np.testing.assert_array_equal(got.ravel()[clear], want)


def test_ratio_search_never_lowers_a_star_and_never_inverts():
    """The radius-ratio search, one point at a time: no triangle inverts, no
    star's smallest radius ratio falls and (floor 1: its own) no star's
    smallest angle falls; the mesh's worst of both therefore does not fall.
    With a floor below the stars' angles a star's angle may fall to the
    floor, not below. (Random points: there the ratio alone would lower the
    smallest angle of about one star in fifteen.)"""
    rng = np.random.default_rng(1)
    frame = np.array([[x, y] for x in np.linspace(-1, 11, 13) for y in (-1, 11)]
                     + [[x, y] for y in np.linspace(0, 10, 11) for x in (-1, 11)])
    g = np.concatenate([frame, rng.uniform(0, 10, (150, 2))])
    inner = np.arange(len(g)) >= len(frame)
    t = PL._triangulate(g, np.zeros((0, 2), np.int64))
    _, r0, _ = PL.worst(g, t)
    s_before = PL.smallest_sines(g, t)
    q = PK._ratio_sweeps(g, t, inner, 2, 6, 1.0)
    sine, r1, cross = PL.worst(q, t)
    assert cross > 0 and r1 > r0 and sine >= s_before.min() - 1e-15
    np.testing.assert_array_equal(q[~inner], g[~inner])
    fell = 0
    for v in np.flatnonzero(inner):
        only = np.zeros(len(g), bool)
        only[v] = True
        star = (t == v).any(1)
        s0 = s_before[star].min() / (math.sqrt(3) / 2)
        for floor in (1.0, 0.5):
            q1 = PK._ratio_sweeps(g, t, only, 1, 6, floor)
            x = q1[t[star]]
            cr = (x[:, 1, 0] - x[:, 0, 0]) * (x[:, 2, 1] - x[:, 0, 1]) - (x[:, 1, 1] - x[:, 0, 1]) * (x[:, 2, 0] - x[:, 0, 0])
            assert cr.min() > 0
            assert PL.worst(q1, t[star])[1] >= PL.worst(g, t[star])[1] - 1e-15
            s1 = PL.smallest_sines(q1, t[star]).min() / (math.sqrt(3) / 2)
            assert s1 >= min(s0, floor) - 1e-12
            fell += s1 < s0 - 1e-12
            np.testing.assert_array_equal(PL.smallest_sines(q1, t[~star]), s_before[~star])
    assert fell > 0  # the floor 0.5 lets some stars' angles fall: the floor is what holds them at 1


def test_quality_pass_keeps_the_subsegments_and_moves_only_free_points():
    """The fallback's quality pass over Triangle's refinement: the vertices
    on the (sub)segments stay where Triangle put them, every subsegment
    stays an edge, and the smallest angle and worst radius ratio do not
    fall (here both rise)."""
    import triangle

    s = Rectangle(10.0, 6.0)
    lines = [((4.5, -1.0), (4.5, 7.0))]
    V, S, nb = PS.shape_pslg(s, lines, 1.0)
    area = MS.AREA_FACTOR * math.sqrt(3.0) / 4.0
    out = triangle.triangulate({"vertices": V, "segments": S}, f"pq{MS.MIN_ANGLE:g}a{area:.17g}Q")
    p0, t0 = np.asarray(out["vertices"]), np.asarray(out["triangles"], np.int64)
    seg = np.asarray(out["segments"], np.int64)
    p, t = MS._refined_triangles(s, V, S, nb, 1.0, smoothed=True)
    assert len(p) == len(p0)
    on = np.zeros(len(p), bool)
    on[seg.ravel()] = True
    np.testing.assert_array_equal(p[on], p0[on])
    assert np.abs(p[~on] - p0[~on]).max() > 1e-2
    edges = {tuple(sorted(e)) for k in range(3) for e in t[:, [k, (k + 1) % 3]].tolist()}
    assert all(tuple(sorted(e)) in edges for e in seg.tolist())
    a0, r0, _ = PL.worst(p0, t0)
    a1, r1, c1 = PL.worst(p, t)
    assert c1 > 0 and a1 > a0 and r1 > r0


def test_linear_patch_test_is_exact_on_a_smoothed_mesh():
    """The patch test on the fallback's smoothed refinement (a box side h/2
    from the boundary makes the placement refuse): affine boundary values
    give the affine field exactly, P1 and P2."""
    from pbd_vs_fem.fem.assembly import make_space
    from pbd_vs_fem.fem.linear import stiffness_parts
    from pbd_vs_fem.fem.material import lame_parameters
    from pbd_vs_fem.fem.solvers import solve_dirichlet
    from pbd_vs_fem.geometry import Box

    M._mesh_cached.cache_clear()
    sm = M.mesh_shape(Rectangle(8.0, 5.0), 1.0, {"g": Box(xmax=0.5)}, mesher="triangle")
    assert sm.method == "smoothed"
    G = np.array([[0.02, -0.01], [0.03, 0.005]])
    for order in (1, 2):
        space = make_space(sm.mesh, order)
        lam, mu = lame_parameters(1.0, 0.3, "stress")
        K = stiffness_parts(space).combine(lam, mu)
        x = space.doflocs
        exact = (np.array([-0.1, 0.2]) + x @ G.T)[np.arange(len(x)), np.arange(len(x)) % 2]
        fixed = space.vector.get_dofs().all()
        u = solve_dirichlet(K, np.zeros(space.n_dofs), fixed, exact[fixed])
        assert np.max(np.abs(u - exact)) < 1e-11


@pytest.mark.parametrize("search", ["maxmin", "ratio"])
def test_compiled_star_search_moves_every_point_as_its_plain_twin(search):
    """`fem.fast.star_search` (numba) is `fem.star_search` compiled: on a
    perturbed grid both move every point to the same place."""
    fast = pytest.importorskip("pbd_vs_fem.fem.fast.star_search", reason="numba is the [fast] extra's")
    rng = np.random.default_rng(3)
    n = 9
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n)), -1).reshape(-1, 2).astype(float)
    inner = (g.min(1) > 0) & (g.max(1) < n - 1)
    g[inner] += rng.uniform(-0.3, 0.3, (inner.sum(), 2))
    t = PL._triangulate(g, np.zeros((0, 2), np.int64))
    if search == "maxmin":
        a, b = fast._maxmin_sweeps(g, t, inner, 2, 6, 0, 0.94), PK._maxmin_sweeps(g, t, inner, 2, 6, 0, 0.94)
    else:
        a, b = fast._ratio_sweeps(g, t, inner, 2, 6, 1.0, 0.9), PK._ratio_sweeps(g, t, inner, 2, 6, 1.0, 0.9)
    assert np.abs(a - g).max() > 1e-3
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
