import numpy as np
import pytest

from pbd_vs_fem.fem.mesh import mesh_shape
from pbd_vs_fem.fem.meshers import AREA_FACTOR, MIN_ANGLE
from pbd_vs_fem.geometry import ASTMD638, Box, Polygon, Rectangle

from fem_cases import distorted_square


def min_angle_brute(m):
    """Every angle of every triangle, from the dot products of its edges."""
    x = m.p[:, m.t]
    out = []
    for k in range(3):
        u, v = x[:, (k + 1) % 3] - x[:, k], x[:, (k + 2) % 3] - x[:, k]
        c = np.sum(u * v, axis=0) / np.linalg.norm(u, axis=0) / np.linalg.norm(v, axis=0)
        out.append(np.degrees(np.arccos(np.clip(c, -1, 1))))
    return float(np.min(out))


def _area(m):
    p, t = m.p, m.t
    a, b, c = p[:, t[0]], p[:, t[1]], p[:, t[2]]
    return 0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


@pytest.mark.parametrize("shape, h", [
    (Rectangle(20, 10), 1.0),
    (ASTMD638("I", scale=30 / 19), 2.0),
    (ASTMD638("IV", scale=2.0), 1.5),
    (ASTMD638("V", scale=4.0), 1.0),
    (Polygon(((0, 0), (48, 44), (48, 60), (0, 44))), 3.0),
])
def test_meshes_fit_the_shape(shape, h):
    sm = mesh_shape(shape, h)
    m = sm.mesh
    area = _area(m)
    assert np.all(area > 0)  # counter-clockwise, valid
    assert area.sum() == pytest.approx(shape.area, rel=2e-3)
    bnd = m.boundary_nodes()
    assert np.all(shape.contains(m.p[:, bnd].T, tol=1e-7))  # boundary vertices on the boundary
    edges = m.p[:, m.facets]
    length = np.linalg.norm(edges[:, 0] - edges[:, 1], axis=0)
    # the boundary is divided into pieces of at most h, every triangle is at
    # most AREA_FACTOR equilateral triangles of side h, no angle below MIN_ANGLE
    assert np.max(length[m.boundaries["boundary"]]) <= h * (1 + 1e-9)
    assert np.max(area) <= AREA_FACTOR * np.sqrt(3) / 4 * h * h * (1 + 1e-9)
    assert np.max(length) < 2 * h
    assert sm.min_angle == pytest.approx(min_angle_brute(m), abs=1e-9)
    assert sm.min_angle >= MIN_ANGLE - 1e-6


def test_mesh_size_controls_resolution():
    s = ASTMD638("I", scale=30 / 19)
    assert mesh_shape(s, 1.5).mesh.nelements > 3 * mesh_shape(s, 3.0).mesh.nelements


def test_mesh_conforms_to_and_tags_leader_regions():
    s = ASTMD638("I", scale=30 / 19)
    gl, gr = s.grips()
    m = mesh_shape(s, 2.5, {"left": gl, "right": gr}).mesh
    x = m.p[0, m.t]
    g = gl.xmax
    # no triangle straddles either grip line
    assert not np.any((x.min(axis=0) < g - 1e-9) & (x.max(axis=0) > g + 1e-9))
    assert not np.any((x.min(axis=0) < gr.xmin - 1e-9) & (x.max(axis=0) > gr.xmin + 1e-9))
    assert np.sum(_area(m)[m.subdomains["left"]]) == pytest.approx(g * s.dim("W0"), rel=1e-12)
    assert set(m.boundaries) == {"left", "right", "boundary"}


def test_interior_box_edges_are_embedded():
    box = Box(xmin=3.0, xmax=7.0, ymin=2.0, ymax=4.0)  # wholly inside
    m = mesh_shape(Rectangle(10, 6), 1.0, {"inner": box}).mesh
    assert np.sum(_area(m)[m.subdomains["inner"]]) == pytest.approx(8.0, rel=1e-12)


def test_distorted_square_keeps_boundary_straight():
    n, amp, L = 5, 0.3, 2.0
    m = distorted_square(n, amplitude=amp, L=L)
    ref = distorted_square(n, amplitude=0.0, L=L)  # the tensor mesh it distorts
    bnd = m.boundary_nodes()
    assert len(bnd) == 4 * n
    # the boundary vertices stay where the tensor mesh has them, on the edges
    np.testing.assert_array_equal(m.p[:, bnd], ref.p[:, bnd])
    b = m.p[:, bnd]
    assert np.all(np.isclose(b[0], 0) | np.isclose(b[0], L) | np.isclose(b[1], 0) | np.isclose(b[1], L))
    # the interior ones move, by at most amplitude * L / n per component
    move = np.abs(m.p[:, m.interior_nodes()] - ref.p[:, m.interior_nodes()])
    assert move.max() <= amp * L / n and move.min(axis=0).max() > 0.1 * amp * L / n
    # and no triangle inverts (the tensor mesh mixes orientations): the square stays whole
    assert np.all(np.sign(_area(m)) == np.sign(_area(ref)))
    assert np.abs(_area(m)).sum() == pytest.approx(L * L, rel=1e-12)


@pytest.mark.parametrize("h", [0, -1.0, float("nan"), "1", 1e-6])
def test_bad_mesh_size(h):
    with pytest.raises(ValueError, match="h"):
        mesh_shape(Rectangle(10, 5), h)


def test_facet_arrays_are_scikit_fems():
    """The facets built once with the tags equal scikit-fem's own construction."""
    import skfem

    s = ASTMD638("I", scale=30 / 19)
    gl, gr = s.grips()
    m = mesh_shape(s, 2.0, {"left": gl, "right": gr}).mesh
    ref = skfem.MeshTri(m.p, m.t, sort_t=False)
    for name in ("facets", "t2f", "f2t"):
        assert np.array_equal(getattr(m, name), getattr(ref, name)), name
    assert np.array_equal(m.boundaries["boundary"], ref.boundary_facets())


def test_arc_vertices_lie_on_the_arcs_and_fillets_are_divided_at_h():
    s = ASTMD638("I", scale=30 / 19)
    h = 1.0
    m = mesh_shape(s, h).mesh
    arcs = [seg for seg in s.boundary() if seg.kind == "arc"]
    bnd = m.p[:, m.boundary_nodes()].T
    for a in arcs:
        c = np.asarray(a.centre)
        r = np.hypot(*(np.asarray(a.start) - c))
        on = np.abs(np.hypot(*(bnd - c).T) - r) < 1e-9 * r
        # the arc's vertices, its ends included: ceil(length / h) + 1 of them
        sweep = abs(np.arctan2(*(np.asarray(a.end) - c)[::-1]) - np.arctan2(*(np.asarray(a.start) - c)[::-1]))
        sweep = min(sweep, 2 * np.pi - sweep)
        assert np.count_nonzero(on) >= np.ceil(r * sweep / h) + 1


def test_a_mesher_name_is_checked():
    with pytest.raises(ValueError, match="mesher 'tri'.*accepted: triangle, triangle-refine, gmsh"):
        mesh_shape(Rectangle(10, 5), 1.0, mesher="tri")


def test_gmsh_and_triangle_mesh_the_same_region():
    pytest.importorskip("gmsh")
    s = ASTMD638("IV", scale=2.0)
    gl, gr = s.grips()
    tri = mesh_shape(s, 2.0, {"l": gl, "r": gr}, mesher="triangle").mesh
    gm = mesh_shape(s, 2.0, {"l": gl, "r": gr}, mesher="gmsh").mesh
    for m in (tri, gm):
        assert _area(m).sum() == pytest.approx(s.area, rel=2e-3)
    # the grip region is the same (up to the arcs' chords) on both
    assert np.sum(_area(tri)[tri.subdomains["l"]]) == pytest.approx(np.sum(_area(gm)[gm.subdomains["l"]]), rel=1e-3)
    # AREA_FACTOR matches the vertex counts of the two meshers to about 10 %
    assert tri.nvertices == pytest.approx(gm.nvertices, rel=0.15)


@pytest.mark.parametrize("order", [1, 2])
def test_space_numbering_is_scikit_fems_vector_numbering(order):
    """The space derives its vector DOFs from the scalar basis (2 k + c):
    the same as scikit-fem's ElementVector basis, built lazily."""
    from pbd_vs_fem.fem.assembly import make_space

    s = ASTMD638("V", scale=4.0)
    space = make_space(mesh_shape(s, 2.0).mesh, order)
    assert "vector" not in space.__dict__
    elem = space.element_dofs.copy()
    loc = space.doflocs.copy()
    v = space.vector
    assert v.N == space.n_dofs
    assert np.array_equal(v.element_dofs, elem)
    assert np.array_equal(v.doflocs.T, loc)


def test_points_triangle_adds_on_arcs_lie_on_the_arcs():
    """Triangle may split boundary pieces to reach MIN_ANGLE; the points it
    adds on an arc's chord are moved onto the arc, so every boundary vertex
    lies on the shape's boundary, not merely near it."""
    import math

    import pbd_vs_fem.fem.mesh as M
    from pbd_vs_fem.fem import meshers as MS
    from pbd_vs_fem.fem import pslg as PS

    s = ASTMD638("IV", scale=2.0)
    gl, gr = s.grips()
    h = 1.5
    V, S, nb = PS.shape_pslg(s, PS.cut_lines([gl, gr], s.bounds), h)
    sm = mesh_shape(s, h, {"l": gl, "r": gr}, mesher="triangle-refine")
    assert sm.method == "refined"
    m = sm.mesh
    bnd = m.p[:, m.boundary_nodes()].T
    assert len(bnd) > nb  # Triangle did split boundary pieces here

    def distance(q):
        best = np.full(len(q), np.inf)
        for seg in s.boundary():
            a, b = np.asarray(seg.start, float), np.asarray(seg.end, float)
            if seg.kind == "line":
                t = np.clip(((q - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
                d = np.hypot(*(q - a - t[:, None] * (b - a)).T)
            else:
                c = np.asarray(seg.centre, float)
                r = math.hypot(*(a - c))
                ang = np.arctan2(q[:, 1] - c[1], q[:, 0] - c[0])
                a0, a1 = math.atan2(*(a - c)[::-1]), math.atan2(*(b - c)[::-1])
                span = (a1 - a0 + math.pi) % (2 * math.pi) - math.pi
                f = ((ang - a0 + math.pi) % (2 * math.pi) - math.pi) / span
                on = (f >= -1e-12) & (f <= 1 + 1e-12)
                d = np.where(on, np.abs(np.hypot(*(q - c).T) - r), np.inf)
            best = np.minimum(best, d)
        return best

    assert distance(bnd).max() <= 1e-9 * max(np.ptp(bnd, axis=0))
    assert sm.min_angle >= MS.MIN_ANGLE - 1e-6


def test_angle_quality_of_known_triangles_and_a_mesh():
    from pbd_vs_fem.fem.mesh import angle_quality

    eq = angle_quality(np.array([[0.0, 1.0, 0.5], [0.0, 0.0, np.sqrt(3) / 2]]), np.array([[0], [1], [2]]))
    assert eq["min_angle"] == pytest.approx(60.0, abs=1e-9) and eq["radius_ratio"] == pytest.approx(1.0, abs=1e-12)
    # right isosceles: 45 degrees, 2 r / R = 2 (sqrt 2 - 1); with the equilateral one the worst is taken
    p = np.array([[0.0, 1.0, 0.0, 3.0, 4.0, 3.5], [0.0, 0.0, 1.0, 0.0, 0.0, np.sqrt(3) / 2]])
    q = angle_quality(p, np.array([[0, 3], [1, 4], [2, 5]]))
    assert q["min_angle"] == pytest.approx(45.0, abs=1e-9)
    assert q["radius_ratio"] == pytest.approx(2 * (np.sqrt(2) - 1), abs=1e-12)
    assert 45.0 < q["angle_p1"] < 60.0  # the 1st percentile lies between the two triangles' values
    sm = mesh_shape(Rectangle(10.0, 4.0), 1.0)
    assert angle_quality(sm.mesh.p, sm.mesh.t)["min_angle"] == pytest.approx(sm.min_angle, abs=1e-9)
