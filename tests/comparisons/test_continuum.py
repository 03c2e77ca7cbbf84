"""The continuum limit of the linear rules: manufactured solutions, and the
lattice's convergence to it."""

import math

import numpy as np
import pytest
import skfem

from pbd_vs_fem.comparisons.measures import continuum as ct

# an anisotropic operator with an off-diagonal part, and a coupling m_yx linear in y
OP = ct.ContinuumOperator(
    D=np.array([[[1.0, 0.3], [0.3, 0.6]], [[0.8, -0.2], [-0.2, 1.2]]]),
    m0=np.array([[0.0, 0.0], [0.5, 0.0]]),
    m1=np.array([[[0.0, 0.0], [0.0, 0.0]], [[0.0, -0.7], [0.0, 0.0]]]),
)


def _exact(x):
    # zero normal derivative on every edge of the unit square, per component
    return np.stack([np.cos(math.pi * x[0]) * np.cos(math.pi * x[1]),
                     np.cos(2 * math.pi * x[0]) * np.cos(math.pi * x[1])])


def _source(x):
    # f = -(div(D grad u) + m u)
    p = math.pi
    ux = _exact(x)
    c1, s1 = np.cos(p * x[0]), np.sin(p * x[0])
    cy, sy = np.cos(p * x[1]), np.sin(p * x[1])
    c2, s2 = np.cos(2 * p * x[0]), np.sin(2 * p * x[0])
    D0, D1 = OP.D
    # u_x = c1 cy: uxx = -p^2 c1 cy, uyy = -p^2 c1 cy, uxy = p^2 s1 sy
    Lx = D0[0, 0] * (-p * p * c1 * cy) + D0[1, 1] * (-p * p * c1 * cy) + 2 * D0[0, 1] * (p * p * s1 * sy)
    # u_y = c2 cy: uxx = -4p^2 c2 cy, uyy = -p^2 c2 cy, uxy = 2p^2 s2 sy
    Ly = D1[0, 0] * (-4 * p * p * c2 * cy) + D1[1, 1] * (-p * p * c2 * cy) + 2 * D1[0, 1] * (2 * p * p * s2 * sy)
    myx = OP.m0[1, 0] + OP.m1[1, 0, 0] * x[0] + OP.m1[1, 0, 1] * x[1]
    return np.stack([-Lx, -(Ly + myx * ux[0])])


def _solve(n, conormal=False):
    mesh = skfem.MeshTri.init_tensor(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1))
    sol = ct.solve(None, OP, mesh=mesh, source=_source, dirichlet=(lambda x: x[0] < 1e-12, _exact),
                   conormal=conormal)
    basis = sol.basis

    # L2 error against the exact field at quadrature points
    def l2(w):
        ex = _exact(w.x)
        return (w["ux"] - ex[0]) ** 2 + (w["uy"] - ex[1]) ** 2
    return math.sqrt(skfem.Functional(l2).assemble(basis, ux=basis.interpolate(sol.u[0]), uy=basis.interpolate(sol.u[1])))


def test_manufactured_solution_converges_at_third_order_with_the_tangential_edge_term():
    errs = [_solve(n) for n in (4, 8, 16)]
    orders = np.log2(np.array(errs[:-1]) / errs[1:])
    assert errs[-1] < 1e-3
    assert orders[-1] == pytest.approx(3.0, abs=0.3), (errs, orders)


def test_the_conormal_condition_is_another_problem():
    # n . D grad u = 0 is not the frame's d_n u = 0: where D_nt != 0 a solve
    # without the tangential edge term does not converge to the field
    assert _solve(8, conormal=True) > 30 * _solve(8)


# ------------------------------------------------ lattice against its limit ---
import dataclasses

from pbd_vs_fem.case import Case, LeaderRegion, Lattice, Program, Rule
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import build_model, equilibrium


def clamped_rectangle(a, rule=Rule()):
    return Case(name="clamped", description="clamped rectangle", shape=Rectangle(20.0, 10.0), steps=1,
                lattice=Lattice("square", a=a), rule=rule,
                leaders=(LeaderRegion("l", Box(xmax=0.0)),
                         LeaderRegion("r", Box(xmin=20.0), Program(velocity=(0.2, 0.1), ramp_steps=1))))


def test_barycentre_on_the_clamped_rectangle_is_its_continuum_limit_exactly():
    # clamped ends with constant displacements: the limit is linear in x per
    # component, and the lattice reproduces linear fields exactly
    m = build_model(clamped_rectangle(1.0))
    for domain in ct.DOMAINS:
        assert ct.lattice_error(m, equilibrium(m), h=2.0, domain=domain) < 1e-12


def test_poisson_lattice_error_shrinks_at_first_order_on_the_shape():
    # K = kappa a^2 keeps the continuum limit fixed as a -> 0 (D ~ a^2 / 4);
    # the frame puts the free edges' zero-derivative line half a spacing
    # beyond the edge rows: an O(a) perturbation of the domain
    errs = []
    for a in (1.0, 0.5, 0.25):
        m = build_model(clamped_rectangle(a, Rule("poisson", K=0.02 * a * a)))
        errs.append(ct.lattice_error(m, equilibrium(m), h=1.0, domain="shape"))
    orders = np.log2(np.array(errs[:-1]) / errs[1:])
    assert np.all(orders > 0.9) and np.all(orders < 1.3), (errs, orders)


def test_poisson_operator_is_read_from_the_stencil():
    m = build_model(clamped_rectangle(0.5, Rule("poisson", K=0.01)))
    op = ct.continuum_operator(m)
    assert np.allclose(op.D[0], 0.25 * 0.25 * np.eye(2)) and np.allclose(op.D[1], op.D[0])
    # m_yx = K da = -K (y - y_c) / h with y_c = 5, h = 5
    assert op.m0[1, 0] == pytest.approx(0.01) and op.m1[1, 0] == pytest.approx([0.0, -0.01 / 5])
    assert np.abs(op.m0[[0, 0, 1], [0, 1, 1]]).max() < 1e-14


def test_asymmetric_neighbourhood_has_no_continuum_limit_of_this_form():
    from pbd_vs_fem.case import Neighbours

    m = build_model(dataclasses.replace(clamped_rectangle(1.0), neighbours=Neighbours(k=3)))
    with pytest.raises(ValueError, match="first-order term"):
        ct.continuum_operator(m)


def test_compare_splits_its_error_through_the_continuum_limit():
    from pbd_vs_fem.comparisons.outputs.comparison import table_text
    from pbd_vs_fem.comparisons.studies.compare import compare_case

    case = dataclasses.replace(clamped_rectangle(1.0), fem=dataclasses.replace(clamped_rectangle(1.0).fem, h=2.0))
    m = compare_case(case, lag=False).metrics
    # the lattice is its continuum limit here, so the whole error is model form
    assert m["error_rms_lattice"] < 1e-12
    assert m["error_rms_model"] == pytest.approx(m["error_rms_at_fit"], rel=1e-9, abs=1e-12)
    assert "lattice error" in table_text(m) and "model-form error" in table_text(m)
    dw = compare_case(dataclasses.replace(case, rule=Rule("distance_weighted"), steps=200), lag=False).metrics
    assert dw["error_rms_lattice"] is None and "no linear continuum limit" in dw["continuum_note"]


def test_clamp_line_on_the_leader_sites_makes_the_clamped_rectangle_exact():
    # grips ending between lattice columns (as astm_square's do): the lattice
    # holds its outermost leader columns, so only the FEM clamped there
    # sees the same problem; under clamps and barycentre both are linear in x
    from pbd_vs_fem.comparisons.measures.continuum import CLAMP
    from pbd_vs_fem.comparisons.studies.compare import compare_case

    case = Case(name="grips", description="grips between columns", shape=Rectangle(30.0, 6.0), steps=1,
                leaders=(LeaderRegion("l", Box(xmax=4.4)),
                         LeaderRegion("r", Box(xmin=25.05), Program(velocity=(0.3, 0.0), ramp_steps=1))))
    case = dataclasses.replace(case, fem=dataclasses.replace(case.fem, h=2.0))
    assert CLAMP == "sites"
    m = build_model(case)
    moved = ct.clamp_case(m, "sites")
    assert moved.leaders[0].region.xmax == 4.0 and moved.leaders[1].region.xmin == 26.0
    assert ct.clamp_case(m, "half").leaders[0].region.xmax == 4.5
    sites = compare_case(case, lag=False).metrics
    box = compare_case(case, lag=False, clamp="box").metrics
    assert sites["error_rms_at_fit"] < 1e-10 and sites["error_rms_lattice"] < 1e-10
    assert box["error_rms_at_fit"] > 1e-2
    with pytest.raises(ValueError, match="clamp convention 'edge'"):
        ct.clamp_case(m, "edge")


# ------------------------------------------- the lattice's own domain ---
@pytest.mark.parametrize("kind", ["square", "hexagonal", "honeycomb", "oblique"])
def test_cells_domain_is_the_union_of_the_body_sites_cells(kind):
    from pbd_vs_fem.comparisons.measures.stencil import cell_area

    lat = Lattice(kind)
    case = dataclasses.replace(clamped_rectangle(1.0), shape=Rectangle(12.0, 7.0), lattice=lat,
                               leaders=(LeaderRegion("l", Box(xmax=0.5)),))
    m = build_model(case)
    dom = ct.cells_domain(m)
    # each body site stands for one cell of the infinite lattice
    assert dom.area == pytest.approx(m.n_body * cell_area(lat), rel=1e-9)
    ref = m.reference[: m.n_body]
    assert dom.contains(ref, tol=0.0).all()
    assert not dom.contains(m.reference[m.n_body:], tol=0.0).any()  # frame sites lie outside


def test_cells_domain_of_a_square_lattice_rectangle_is_the_rectangle_grown_by_half_a_spacing():
    m = build_model(clamped_rectangle(0.5))
    v = np.array(ct.cells_domain(m).vertices)
    assert len(v) == 4
    assert sorted(map(tuple, np.round(v, 12))) == [(-0.25, -0.25), (-0.25, 10.25), (20.25, -0.25), (20.25, 10.25)]
    with pytest.raises(ValueError, match="continuum domain 'edge'"):
        ct.domain_case(m, "sites", "edge")


def test_on_its_own_domain_the_poisson_lattice_error_shrinks_at_second_order():
    # the frame's copy u_f = u_j is the centred difference of d_n u = 0 half
    # a spacing beyond the edge row: on that line the O(a) domain error of
    # the shape (test_poisson_lattice_error_shrinks_at_first_order_on_the_shape) is gone
    errs = []
    for a in (1.0, 0.5):
        m = build_model(clamped_rectangle(a, Rule("poisson", K=0.02 * a * a)))
        errs.append(ct.lattice_error(m, equilibrium(m), h=0.5, clamp="sites", domain="cells"))
    order = math.log2(errs[0] / errs[1])
    assert 1.8 < order < 2.3, (errs, order)


def test_astm_square_lattice_error_converges_on_the_cells_domain_and_stalls_on_the_shape():
    # astm_square's shape at coarse spacings (a = 4, 2, 1 are the catalogue
    # specimen seen at 1/4, 1/2, 1 of its resolution): measured order about
    # 1 on the lattice's own domain (the fillets' staircase), while on the
    # shape the error does not shrink from a = 4 to 2: there it holds the
    # domain's offset, which is lattice error, not model form
    from pbd_vs_fem.catalogue import get_case

    case = get_case("astm_square")
    cells, shape = [], []
    for a in (4.0, 2.0, 1.0):
        c = dataclasses.replace(case, lattice=dataclasses.replace(case.lattice, a=a))
        m = build_model(c)
        x = equilibrium(m)
        cells.append(ct.lattice_error(m, x, h=2 * a, clamp="sites", domain="cells"))
        if a > 1:
            shape.append(ct.lattice_error(m, x, h=2 * a, clamp="sites", domain="shape"))
    orders = np.log2(np.array(cells[:-1]) / cells[1:])
    assert np.all(orders > 0.9) and np.all(orders < 1.5), (cells, orders)
    assert shape[1] > 0.95 * shape[0], shape


def test_the_model_form_part_is_the_same_at_every_spacing_on_the_shape():
    # posed on the shape (which does not move with a), the continuum limit
    # is one field, and so is elasticity at ν_fit -> a: the model-form part
    # is a site-sampled RMS of one difference field, the same at a and a/2
    # to the sampling (0.24 % measured between a = 2 and 1; on the cells
    # domain, which moves with a, it moved by 8 % from a = 1 to 1/2); the
    # lattice part is what refinement changes
    from pbd_vs_fem.catalogue import get_case
    from pbd_vs_fem.comparisons.studies.refinement import error_split_by_spacing

    assert ct.DOMAIN == "shape"
    case = get_case("astm_square")
    case = dataclasses.replace(case, lattice=dataclasses.replace(case.lattice, a=2.0)).with_fem(h=4.0)
    coarse, fine = error_split_by_spacing(case, levels=(1, 2))
    assert (coarse.a, fine.a) == (2.0, 1.0)
    assert fine.error_rms_model == pytest.approx(coarse.error_rms_model, rel=1e-2), (coarse, fine)
    assert coarse.error_rms_lattice > 2 * fine.error_rms_lattice, (coarse, fine)
    # and the split adds up: the residual lies between the parts' difference and sum
    for r in (coarse, fine):
        assert abs(r.error_rms_lattice - r.error_rms_model) <= r.error_rms_at_fit <= r.error_rms_lattice + r.error_rms_model


def test_the_reports_split_table_shows_one_model_form_error_at_every_spacing():
    from pbd_vs_fem.comparisons.studies.refinement import split_section

    class Doc:
        def __init__(self):
            self.tables = []

        def para(self, text):
            pass

        def table(self, head, rows):
            self.tables.append((head, rows))

    doc = Doc()
    split_section(doc, quick=True)
    (head, rows), = doc.tables
    assert head[-1] == "model-form error" and [r[0] for r in rows] == ["1", "0.5"]
    model = [float(r[-1]) for r in rows]
    assert model[1] == pytest.approx(model[0], rel=1e-2) and model[0] == pytest.approx(1.38e-3, rel=1e-2)
