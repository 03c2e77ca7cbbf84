"""The `elastic` follower rule: the block-Jacobi step of the lattice's P1
stiffness. Exact properties: rigid motions, affine fields, uniaxial stress
between roller grips, the fixed point, the convergence condition, the bulk
tensor, fracture and the frame."""

import math

import numpy as np
import pytest
import scipy.sparse as sp

from pbd_vs_fem.case import Case, Fracture, LeaderRegion, Lattice, Program, Rule
from pbd_vs_fem.casefile import case_from_dict, case_to_dict
from pbd_vs_fem.comparisons.measures.metrics import nu_gauge
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import FOLLOWER, build_model, equilibrium, run, step
from pbd_vs_fem.pbd import elastic as el
from pbd_vs_fem.pbd import rules
from pbd_vs_fem.pbd import triangulation as tg
from pbd_vs_fem.pbd.engine import Bonds, Engine, State, _disp

from pbd_helpers import needs_numba

LATTICES = [Lattice("square"), Lattice("hexagonal"), Lattice("centred_rectangular", b=1.5)]
IDS = [lat.kind for lat in LATTICES]


def tensile(lattice=Lattice("square"), rule=Rule("elastic"), L=8.0, H=4.0, d=(0.4, 0.0), **kw) -> Case:
    return Case(
        "elastic_test", "d", Rectangle(L, H), lattice, rule=rule, steps=kw.pop("steps", 10),
        leaders=(LeaderRegion("left", Box(xmax=0.5)),
                 LeaderRegion("right", Box(xmin=L - 0.5), Program((d[0] / 10, d[1] / 10), 10))),
        **kw,
    )


# ------------------------------------------------------------- inputs ---
@pytest.mark.parametrize(
    "kw, msg",
    [
        (dict(nu=0.6), r"rule.nu = 0.6 is outside the accepted range -1 < nu <= 0.5 \(plane stress\)"),
        (dict(nu=-1.0), r"rule.nu = -1.0 is outside the accepted range -1 < nu <= 0.5"),
        (dict(nu=0.5, plane="strain"), r"rule.nu = 0.5 is outside the accepted range -1 < nu < 0.5 \(plane strain\)"),
        (dict(damping=2.0), r"rule.damping = 2.0 is outside the accepted range 0 < damping < 2"),
        (dict(damping=0.0), r"rule.damping = 0.0"),
        (dict(plane="membrane"), r"unknown rule.plane 'membrane'; accepted: stress, strain"),
        (dict(K=0.1), r"rule.K = 0.1 is used only by rule 'poisson'; got rule 'elastic'"),
        (dict(anchored=False), r"rule.anchored = False is used only by rule 'barycentre', 'distance_weighted', 'poisson'"),
    ],
)
def test_elastic_parameters_outside_their_range_are_refused(kw, msg):
    with pytest.raises(ValueError, match=msg):
        Rule("elastic", **kw)


def test_elastic_defaults_are_filled_and_other_rules_refuse_its_parameters():
    r = Rule("elastic")
    assert (r.nu, r.plane, r.damping) == (rules.ELASTIC_NU, "stress", rules.ELASTIC_DAMPING)
    assert Rule("elastic", nu=0.5).nu == 0.5  # plane stress admits the incompressible sheet
    with pytest.raises(ValueError, match=r"rule.nu = 0.3 is used only by rule 'elastic'; got rule 'barycentre'"):
        Rule("barycentre", nu=0.3)
    with pytest.raises(ValueError, match=r"rule.damping = 0.5 is used only by rule 'elastic'"):
        Rule("poisson", K=0.1, damping=0.5)


def test_case_file_round_trips_the_elastic_rule_and_names_a_bad_nu_in_one_line():
    c = tensile(rule=Rule("elastic", nu=0.45, plane="strain", damping=0.5))
    d = case_to_dict(c)
    assert d["rule"] == {"name": "elastic", "K": 0.0, "anchored": True, "nu": 0.45, "plane": "strain", "damping": 0.5, "K_scaling": "none", "model": "linear"}
    assert case_from_dict(d).rule == c.rule
    d["rule"]["nu"] = 0.7
    with pytest.raises(ValueError) as err:
        case_from_dict(d, "f.toml")
    assert str(err.value) == "f.toml: rule: rule.nu = 0.7 is outside the accepted range -1 < nu < 0.5 (plane strain)"
    assert "nu" not in case_to_dict(tensile(rule=Rule()))["rule"]


def test_registry_knows_what_each_rule_is():
    assert rules.names() == ("barycentre", "distance_weighted", "poisson", "elastic")
    e = rules.lookup("elastic")
    assert e.linear and e.coupled and e.exact_equilibrium and e.weights == "stiffness"
    assert rules.lookup(Rule("poisson", K=0.1)).coupled and not rules.lookup("barycentre").coupled
    assert not rules.lookup("distance_weighted").exact_equilibrium
    assert rules.has_exact_equilibrium(tensile()) and not rules.has_exact_equilibrium(tensile(fracture=Fracture(3.0)))
    with pytest.raises(ValueError, match="unknown rule 'x'; accepted: barycentre, distance_weighted, poisson, elastic"):
        rules.lookup("x")


@pytest.mark.parametrize("rule", [Rule(), Rule("poisson", K=0.05), Rule(anchored=False)])
def test_stacked_operator_of_the_componentwise_rules_is_their_step(rule):
    m = build_model(tensile(Lattice("hexagonal"), rule=rule))
    A, c = rules.lookup(rule).stacked_operator(m)
    rng = np.random.default_rng(0)
    u = rng.normal(size=(m.n_sites, 2)) * 0.01
    u[m.leader] = m.case.leader_displacements(1)[m.leader_region[m.leader]]
    nxt = step(m, State(0, m.reference + u, np.zeros(m.neighbours.nnz, bool))).positions - m.reference
    new = (A @ u.T.ravel() + c).reshape(2, m.n_body).T
    f = m.follower
    assert A.shape == (2 * m.n_body, 2 * m.n_sites)
    assert np.abs(new[f] - nxt[f]).max() < 1e-13


# ----------------------------------------------------------- rest, rigid ---
@pytest.mark.parametrize("lattice", LATTICES, ids=IDS)
def test_rest_state_is_at_rest_and_a_translation_is_reproduced_exactly(lattice):
    m = build_model(tensile(lattice, d=(0.0, 0.0)))
    tr = run(m, steps=5, every=None, progress=False)
    assert np.abs(tr.positions[-1] - m.reference).max() == 0.0
    d = np.array([0.3, -0.2])
    mt = build_model(Case("t", "t", Rectangle(8, 4), lattice, rule=Rule("elastic"), steps=1,
                          leaders=(LeaderRegion("left", Box(xmax=0.5), Program(tuple(d), 1)),
                                   LeaderRegion("right", Box(xmin=7.5), Program(tuple(d), 1)))))
    assert np.abs(equilibrium(mt) - (mt.reference + d)).max() < 1e-12
    # the whole lattice translated is a fixed point of the step
    s = step(mt, State(1, mt.reference + d, np.zeros(mt.neighbours.nnz, bool)))
    assert np.abs(s.positions - (mt.reference + d)).max() < 1e-13


def corner_case(lattice, L=8.0, H=4.0) -> tuple[Case, np.ndarray]:
    """Four single-site leaders at the body's extreme corners; returns the
    case and their reference positions."""
    probe = build_model(Case("p", "p", Rectangle(L, H), lattice, leaders=(LeaderRegion("a", Box()),)))
    p = probe.reference[: probe.n_body]
    picks = [np.argmin(s * p[:, 0] + t * p[:, 1]) for s, t in ((1, 1), (-1, 1), (1, -1), (-1, -1))]
    e = 1e-6
    regs = tuple(LeaderRegion(f"c{i}", Box(p[j, 0] - e, p[j, 0] + e, p[j, 1] - e, p[j, 1] + e))
                 for i, j in enumerate(picks))
    return Case("rot", "r", Rectangle(L, H), lattice, rule=Rule("elastic"), steps=1, leaders=regs), p[picks]


def _rotation(p, c, angle):
    R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    return (p - c) @ R.T - (p - c)


@pytest.mark.parametrize("lattice", LATTICES, ids=IDS)
def test_small_rotation_of_the_leaders_gives_no_strain_and_a_finite_one_is_second_order(lattice):
    case, corners = corner_case(lattice)
    m = build_model(case)
    c = np.array([4.0, 2.0])
    ref = m.reference[: m.n_body]
    # the linear rule is exact for the infinitesimal rotation u = theta (-y, x)
    th = 1e-3
    inf = th * np.stack([-(corners[:, 1] - c[1]), corners[:, 0] - c[0]], axis=1)
    u = equilibrium(m, inf)[: m.n_body] - ref
    assert np.abs(u - th * np.stack([-(ref[:, 1] - c[1]), ref[:, 0] - c[0]], axis=1)).max() < 1e-13
    # a finite rotation R - I of the leaders is the rotation's linear part
    # sin(theta) plus a contraction (cos(theta) - 1): the equilibrium leaves
    # the rigid rotation by (1 - cos theta) times one fixed, strained field
    dev = []
    for th in (0.2, 0.6):
        x = equilibrium(m, _rotation(corners, c, th))[: m.n_body]
        dev.append((x - ref - _rotation(ref, c, th)) / (1 - math.cos(th)))
    assert np.abs(dev[0] - dev[1]).max() < 1e-10
    assert np.abs(dev[0]).max() > 1e-2  # free edges relax the contraction: a strain, not a rigid motion


# -------------------------------------------------------------- affine ---
@pytest.mark.parametrize("lattice", LATTICES, ids=IDS)
def test_affine_field_on_the_boundary_is_reproduced_exactly_inside(lattice):
    probe = build_model(Case("p", "p", Rectangle(5, 3), lattice, leaders=(LeaderRegion("a", Box()),)))
    p = probe.reference[: probe.n_body]
    st = rules.elastic_stiffness(build_model(Case("p", "p", Rectangle(5, 3), lattice, rule=Rule("elastic"),
                                                  leaders=(LeaderRegion("a", Box()),))))
    # boundary sites: the weighted angles of their triangles sum to less than 2 pi
    t, w = st.triangulation.triangles, st.triangulation.weights
    ang = np.zeros(len(p))
    for i in range(3):
        u, v = p[t[:, (i + 1) % 3]] - p[t[:, i]], p[t[:, (i + 2) % 3]] - p[t[:, i]]
        cos = (u * v).sum(1) / np.hypot(*u.T) / np.hypot(*v.T)
        ang += np.bincount(t[:, i], w * np.arccos(np.clip(cos, -1, 1)), minlength=len(p))
    bnd = np.flatnonzero(ang < 2 * np.pi - 1e-9)
    eps = 1e-7
    regs = tuple(LeaderRegion(f"b{j}", Box(p[j, 0] - eps, p[j, 0] + eps, p[j, 1] - eps, p[j, 1] + eps)) for j in bnd)
    G = np.array([[0.02, -0.01], [0.015, -0.03]])
    b = np.array([0.1, -0.2])
    for nu, plane in ((0.3, "stress"), (-0.5, "strain"), (0.45, "strain")):
        m = build_model(Case("aff", "a", Rectangle(5, 3), lattice, rule=Rule("elastic", nu=nu, plane=plane),
                             steps=1, leaders=regs))
        assert (m.kind[: m.n_body] == FOLLOWER).sum() > 3
        ref = m.reference[: m.n_body]
        disp = ref[bnd] @ G.T + b
        x = equilibrium(m, disp)
        assert np.abs(x[: m.n_body] - ref - (ref @ G.T + b)).max() < 1e-12


@pytest.mark.parametrize("lattice", LATTICES, ids=IDS)
@pytest.mark.parametrize("nu", [-0.5, 0.0, 0.3, 0.45])
def test_roller_grip_tension_gives_nu_gauge_equal_to_nu(lattice, nu):
    L, H, D = 20.0, 8.0, 1.0
    case = Case("u", "u", Rectangle(L, H), lattice, rule=Rule("elastic", nu=nu), steps=1,
                leaders=(LeaderRegion("pin", Box(xmax=0, ymax=0)), LeaderRegion("left", Box(xmax=0), constrain="x"),
                         LeaderRegion("right", Box(xmin=L), Program((D, 0.0), 1), constrain="x")),
                gauge=Box(0.25 * L, 0.75 * L, 0.25 * H, 0.75 * H))
    m = build_model(case)
    u = equilibrium(m) - m.reference
    f = m.kind == FOLLOWER
    got = nu_gauge(m.reference[f], u[f], case.gauge)
    if lattice.kind == "square":
        # straight ends: uniaxial stress is the exact P1 solution
        assert got == pytest.approx(nu, abs=1e-12)
    else:
        # the ends zig-zag (rows shifted by a/2): exact up to the discretisation
        assert abs(got - nu) < 2e-3
    # the step's fixed point is the equilibrium, roller grips included
    s = step(m, State(1, m.reference + u, np.zeros(m.neighbours.nnz, bool)))
    assert np.abs(s.positions - m.reference - u)[: m.n_body].max() < 1e-12


def test_plane_strain_roller_tension_gives_the_in_plane_ratio():
    L, H, D, nu = 10.0, 4.0, 0.5, 0.3
    case = Case("u", "u", Rectangle(L, H), rule=Rule("elastic", nu=nu, plane="strain"), steps=1,
                leaders=(LeaderRegion("pin", Box(xmax=0, ymax=0)), LeaderRegion("left", Box(xmax=0), constrain="x"),
                         LeaderRegion("right", Box(xmin=L), Program((D, 0.0), 1), constrain="x")))
    m = build_model(case)
    u = equilibrium(m) - m.reference
    f = m.kind == FOLLOWER
    assert nu_gauge(m.reference[f], u[f], case.gauge) == pytest.approx(nu / (1 - nu), abs=1e-12)


# ------------------------------------------------- fixed point, relaxation ---
def test_equilibrium_is_the_p1_solution_and_the_damped_relaxation_reaches_it():
    m = build_model(tensile(Lattice("hexagonal"), rule=Rule("elastic", nu=0.45), steps=4000))
    x = equilibrium(m)
    K = rules.elastic_stiffness(m).matrix()
    nb = m.n_body
    u = (x - m.reference)[:nb].T.ravel()
    f = m.follower
    r = K @ u
    assert np.abs(np.concatenate([r[f], r[f + nb]])).max() < 1e-12 * np.abs(K).max()
    tr = run(m, every=None, tol=1e-13, progress=False)
    assert tr.converged and np.abs(tr.positions[-1] - x).max() < 1e-10


def test_plain_jacobi_diverges_where_lambda_max_exceeds_two_and_the_default_damping_converges():
    # hexagonal, nu = 0.45 plane strain: lambda_max(D^-1 K_ff) > 2
    case = tensile(Lattice("hexagonal"), rule=Rule("elastic", nu=0.45, plane="strain", damping=1.0), steps=400)
    m = build_model(case)
    lo, hi = el.jacobi_spectrum(rules.elastic_stiffness(m), m.follower)
    assert 2.0 < hi < 3.0 and 0 < lo < 1
    with pytest.raises(ValueError, match="non-finite"):
        run(m, every=None, progress=False, steps=3000)
    md = build_model(tensile(Lattice("hexagonal"), rule=Rule("elastic", nu=0.45, plane="strain"), steps=6000))
    tr = run(md, every=None, tol=1e-12, progress=False)
    assert tr.converged and np.abs(tr.positions[-1] - equilibrium(md)).max() < 1e-8


@pytest.mark.parametrize("lattice", LATTICES + [Lattice("rectangular"), Lattice("oblique"), Lattice("honeycomb")],
                         ids=IDS + ["rectangular", "oblique", "honeycomb"])
def test_jacobi_spectrum_is_below_three_so_the_default_damping_converges_everywhere(lattice):
    # lambda_max(D^-1 K) <= 3 for any P1 stiffness (three nodes per
    # triangle); the default damping keeps omega * lambda_max < 2
    for nu, plane in ((-0.95, "stress"), (0.5, "stress"), (0.49, "strain")):
        m = build_model(tensile(lattice, rule=Rule("elastic", nu=nu, plane=plane), L=6.5, H=4))
        lo, hi = el.jacobi_spectrum(rules.elastic_stiffness(m), m.follower)
        assert 0 < lo and hi < 3.0
        assert rules.ELASTIC_DAMPING * hi < 2.0


# ------------------------------------------------------------ structure ---
def test_square_cells_average_both_diagonals_so_the_stencil_has_the_cells_symmetry():
    m = build_model(tensile(L=6, H=6))
    st = rules.elastic_stiffness(m)
    tr = st.triangulation
    # 36 cells, each both diagonals: area sums to the body's
    p = m.reference
    t = tr.triangles
    a = 0.5 * np.abs((p[t[:, 1], 0] - p[t[:, 0], 0]) * (p[t[:, 2], 1] - p[t[:, 0], 1])
                     - (p[t[:, 2], 0] - p[t[:, 0], 0]) * (p[t[:, 1], 1] - p[t[:, 0], 1]))
    assert (a * tr.weights).sum() == pytest.approx(36.0, abs=1e-12)
    # an interior site's stencil: 8 neighbours, mirror-symmetric blocks
    j = int(np.argmin(np.hypot(p[: m.n_body, 0] - 3, p[: m.n_body, 1] - 3)))
    sel = st.rows == j
    e = p[st.cols[sel]] - p[j]
    assert sel.sum() == 8
    B = st.blocks[sel]
    for k, v in enumerate(e):
        mirror = np.flatnonzero(np.all(np.isclose(e, [-v[0], v[1]]), axis=1))[0]
        S = np.diag([-1.0, 1.0])
        assert np.allclose(S @ B[k] @ S, B[mirror], atol=1e-14)
    assert np.allclose(st.diag[j], np.diag([st.diag[j, 0, 0]] * 2), atol=1e-14)
    # and the same weighted triangles whatever order Qhull sees the sites in
    from scipy.spatial import Delaunay

    def tris(q):
        t = Delaunay(q).simplices
        t = t[tg._edges(q, t).max(1) <= math.sqrt(2) + 1e-9]
        t, w = tg._symmetrised(q, t, 1.0)
        return t, w

    q = p[: m.n_body]
    perm = np.random.default_rng(4).permutation(len(q))
    t1, w1 = tris(q)
    t2, w2 = tris(q[perm])
    canon = lambda t, w: sorted(zip(map(tuple, np.sort(t, axis=1)), np.round(w, 12)))
    assert canon(t1, w1) == canon(perm[t2], w2)


@pytest.mark.parametrize("lattice", LATTICES + [Lattice("rectangular"), Lattice("oblique")],
                         ids=IDS + ["rectangular", "oblique"])
@pytest.mark.parametrize("nu, plane", [(0.3, "stress"), (-0.5, "stress"), (0.45, "strain")])
def test_bulk_tensor_from_the_stencils_second_moments_is_isotropic_with_the_chosen_nu(lattice, nu, plane):
    # The long-wave limit of sum_k K_jk u(x0_k) is -A_site C_abcd n_b n_d:
    # the acoustic tensor A(n)_ac = -1/(2 A_site) sum_k K_jk[a, c] (e_k.n)^2
    # must be mu I + (lambda + mu) n n^T for every direction n.
    m = build_model(tensile(lattice, rule=Rule("elastic", nu=nu, plane=plane), L=10, H=10))
    st = rules.elastic_stiffness(m)
    p = m.reference
    j = int(np.argmin(np.hypot(p[: m.n_body, 0] - 5, p[: m.n_body, 1] - 5)))
    sel = st.rows == j
    e = p[st.cols[sel]] - p[j]
    g = m.geometry
    area = abs(g.a1[0] * g.a2[1] - g.a1[1] * g.a2[0]) / len(g.basis)
    lam, mu = el.lame(nu, plane)
    for ang in np.linspace(0, np.pi, 7):
        n = np.array([math.cos(ang), math.sin(ang)])
        Acou = -0.5 / area * np.einsum("kac,k->ac", st.blocks[sel], (e @ n) ** 2)
        assert np.allclose(Acou, mu * np.eye(2) + (lam + mu) * np.outer(n, n), atol=1e-12)
    # zeroth and first moments vanish: translations are free, no drift
    assert np.abs(st.blocks[sel].sum(0) + st.diag[j]).max() < 1e-12
    assert np.abs(np.einsum("kac,kb->acb", st.blocks[sel], e)).max() < 1e-12


@pytest.mark.parametrize("lattice", LATTICES, ids=IDS)
def test_frame_follows_for_drawing_but_does_not_influence_the_followers(lattice):
    m = build_model(tensile(lattice))
    A, _ = rules.lookup("elastic").stacked_operator(m)
    N, nb = m.n_sites, m.n_body
    frame_cols = np.concatenate([np.arange(nb, N), np.arange(nb, N) + N])
    assert m.n_frame > 0 and A[:, frame_cols].nnz == 0
    rng = np.random.default_rng(1)
    x = m.reference + rng.normal(size=(N, 2)) * 0.01
    y = x.copy()
    y[nb:] += 0.3
    a = step(m, State(3, x, np.zeros(m.neighbours.nnz, bool))).positions
    b = step(m, State(3, y, np.zeros(m.neighbours.nnz, bool))).positions
    assert np.array_equal(a, b)
    assert np.abs((a - m.reference)[nb:] - m.frame_matrix @ (a - m.reference)[:nb]).max() < 1e-15


# ------------------------------------------------------------- fracture ---
@pytest.mark.parametrize("n_broken", [1, 2])
def test_fracture_replaces_a_broken_neighbour_by_its_fictitious_point_in_the_balance(n_broken):
    # square lattice, k = 4: j's bonds to +x and +y. One broken bond replaces
    # that neighbour only; both broken, the crack has crossed the cell and
    # the diagonal j -> (+x, +y), no Lagrangian bond, is replaced too.
    s = 0.7
    m = build_model(tensile(fracture=Fracture(50.0, s=s), rule=Rule("elastic", damping=0.8)))
    eng = Engine(m)
    nbh = m.neighbours
    j = int(np.argmin(np.hypot(m.reference[: m.n_body, 0] - 4, m.reference[: m.n_body, 1] - 2)))
    bonds = np.arange(nbh.indptr[j], nbh.indptr[j + 1])[:n_broken]
    state = Bonds.of(m)
    state.broken[bonds] = True
    state.broken[nbh.partner[bonds]] = True
    rng = np.random.default_rng(2)
    u = np.ascontiguousarray(rng.normal(size=(2, m.n_sites)) * 0.01)
    out = np.empty_like(u)
    u[:, m.leader] = m.case.leader_displacements(4)[m.leader_region[m.leader]].T
    eng.advance(u.copy(), out, 4, state)
    # by hand: u_j <- u_j - omega D_j^-1 (D_j u_j + sum_k K_jk v_k), v_k the
    # fictitious point's displacement u_j + (s - 1) e_jk for a broken k
    st = rules.elastic_stiffness(m)
    broken_k = set(nbh.indices[bonds].tolist())
    if n_broken == 2:
        diag = np.flatnonzero(np.all(np.isclose(m.reference[: m.n_body] - m.reference[j], [1.0, 1.0]), axis=1))
        broken_k |= set(diag.tolist())
    f = st.diag[j] @ u[:, j]
    for k, B in zip(st.cols[st.rows == j], st.blocks[st.rows == j]):
        e = m.reference[k] - m.reference[j]
        v = u[:, j] + (s - 1) * e if k in broken_k else u[:, k]
        f = f + B @ v
    want = u[:, j] - 0.8 * np.linalg.solve(st.diag[j], f)
    assert np.abs(out[:, j] - want).max() < 1e-14


def test_a_strip_that_breaks_through_separates_into_two_rigid_halves():
    # square lattice: the bonds to the pulled leaders break (1.3 spacings);
    # the diagonals the crack crossed go with them, so the followers are
    # cut loose and relax to rest (elastic crack faces, s = 1)
    case = Case("crack", "c", Rectangle(8, 3), Lattice("square"), rule=Rule("elastic"), steps=3000,
                leaders=(LeaderRegion("left", Box(xmax=0.5)), LeaderRegion("right", Box(xmin=7.5), Program((0.2, 0), 10))),
                fracture=Fracture(1.3), relax_tol=1e-12)
    m = build_model(case)
    tr = run(m, every=None, progress=False)
    assert tr.broken[-1] == 4 and tr.converged
    u = tr.positions[-1][: m.n_body] - m.reference[: m.n_body]
    assert np.abs(u[m.follower]).max() < 1e-9
    assert np.abs(u[m.leader_region[: m.n_body] == 1] - [2.0, 0.0]).max() < 1e-12
    with pytest.raises(ValueError, match="without fracture"):
        equilibrium(m)


@pytest.mark.parametrize("lattice", LATTICES, ids=IDS)
def test_a_site_with_every_neighbour_fictitious_feels_no_force(lattice):
    # s = 1 puts every fictitious point at its lattice place around j's
    # previous position: the balance keeps j where it was
    m = build_model(tensile(lattice, fracture=Fracture(50.0)))
    broken = np.ones(m.neighbours.nnz, bool)
    eng = Engine(m, broken)
    rng = np.random.default_rng(3)
    u = np.ascontiguousarray(rng.normal(size=(2, m.n_sites)) * 0.05)
    out = np.empty_like(u)
    eng.advance(u.copy(), out, 4, Bonds.of(m, State(3, m.reference, broken)))
    f = m.follower
    assert np.abs(out[:, f] - u[:, f]).max() < 1e-14


@pytest.mark.parametrize("lattice", [Lattice("square"), Lattice("hexagonal"), Lattice("rectangular"), Lattice("oblique")],
                         ids=["square", "hexagonal", "rectangular", "oblique"])
def test_cell_triangulation_equals_the_symmetrised_delaunay_one(lattice):
    from pbd_vs_fem.geometry import ASTMD638

    c = Case("t", "t", ASTMD638("I", scale=6 / 19), lattice, rule=Rule("elastic"),
             leaders=(LeaderRegion("l", Box(xmax=3.0)),))
    m = build_model(c)
    canon = lambda tr: sorted(zip(map(tuple, np.sort(tr.triangles, axis=1)), np.round(tr.weights, 12)))
    a, b = tg.triangulate(m, "cells"), tg.triangulate(m, "delaunay")
    assert len(a.triangles) > 100 and canon(a) == canon(b)
    with pytest.raises(ValueError, match="needs a lattice without a basis"):
        tg.triangulate(build_model(tensile(Lattice("centred_rectangular"))), "cells")


@pytest.mark.parametrize("kind, plane, nu, lmax", [
    ("square", "stress", 0.3, 1.9961), ("square", "stress", 0.49, 2.0004), ("hexagonal", "stress", 0.45, 2.0853),
    ("hexagonal", "strain", 0.3, 2.0680), ("centred_rectangular", "stress", 0.3, 2.1054),
    ("oblique", "stress", 0.0, 2.0668), ("oblique", "strain", 0.49, 2.6618), ("honeycomb", "stress", 0.0, 2.1501),
])
def test_published_jacobi_spectrum(kind, plane, nu, lmax):
    # docs/model.md and `bench_elastic.py --spectrum`: 16 x 8 body, clamp bands 0.5
    L = 16.5 if kind == "honeycomb" else 16.0
    c = Case("s", "s", Rectangle(L, 8.0), Lattice(kind), rule=Rule("elastic", nu=nu, plane=plane),
             leaders=(LeaderRegion("l", Box(xmax=0.5)), LeaderRegion("r", Box(xmin=15.5))))
    m = build_model(c)
    lo, hi = el.jacobi_spectrum(rules.elastic_stiffness(m), m.follower)
    assert hi == pytest.approx(lmax, abs=1e-4)
    assert 0.0002 < lo < 0.007


def test_elastic_equilibrium_methods_agree():
    m = build_model(tensile(Lattice("hexagonal"), rule=Rule("elastic", nu=0.45), L=12, H=6))
    x = equilibrium(m, method="lu")
    assert np.abs(equilibrium(m, method="amg", rtol=1e-12) - x).max() < 1e-9
    assert np.abs(equilibrium(m, method="iterative", rtol=1e-12) - x).max() < 1e-9
    assert np.abs(equilibrium(m) - x).max() < 1e-12  # auto: PARDISO's Cholesky where MKL loads


def test_elastic_cholesky_is_superlu_where_mkl_has_no_positive_pivot(monkeypatch):
    from pbd_vs_fem.fast import pardiso
    from pbd_vs_fem.pbd import fixed_point as E

    if not pardiso.pardiso_available():
        pytest.skip("MKL PARDISO (pypardiso) not installed")
    m = build_model(tensile(Lattice("square"), rule=Rule("elastic", nu=0.3), L=10, H=5))
    x = equilibrium(m, method="lu")

    def refuse(*a, **k):
        raise pardiso.NotPositiveDefinite("a pivot")

    monkeypatch.setattr(pardiso, "Pardiso", refuse)
    calls = []
    real = E._lu_solver
    monkeypatch.setattr(E, "_lu_solver", lambda *a, **k: calls.append(1) or real(*a, **k))
    assert np.abs(equilibrium(m) - x).max() < 1e-12 and calls == [1]


@pytest.mark.parametrize("lattice", LATTICES, ids=IDS)
@pytest.mark.parametrize("nu, plane", [(0.3, "stress"), (-0.5, "stress"), (0.45, "strain")])
def test_calibration_bulk_tensor_of_the_elastic_rule_is_isotropic_elasticity_at_nu(lattice, nu, plane):
    from pbd_vs_fem.comparisons.measures import stencil

    m = build_model(stencil.probe_case(lattice, rule=Rule("elastic", nu=nu, plane=plane), side=10.0))
    bt = stencil.bulk_tensor(m)  # the calibration's analysis, through the registry's row scaling
    assert bt.elastic_distance < 1e-9 and bt.anisotropy < 1e-9 and not bt.flags
    lam, mu = el.lame(nu, plane)
    assert bt.nu_bulk == pytest.approx(lam / (lam + 2 * mu), abs=1e-9)
    S = rules.lookup("elastic").row_scaling(m)
    A, c = rules.lookup("elastic").stacked_operator(m)
    nb, N = m.n_body, m.n_sites
    body = np.r_[np.arange(nb), N + np.arange(nb)]
    K = rules.elastic_stiffness(m).matrix()
    f = np.r_[m.follower, nb + m.follower]
    # S (I - A) is the stiffness at the followers' rows (body columns; the frame's are 0)
    I = sp.csr_matrix((np.ones(2 * nb), (np.arange(2 * nb), body)), shape=(2 * nb, 2 * N))
    F = (S @ (I - A)).tocsr()
    assert abs(F[:, body][f] - K[f]).max() < 1e-12
    assert F[:, np.setdiff1d(np.arange(2 * N), body)].nnz == 0


# ---------------------------------------------------- compiled assembly ---
ASSEMBLY_LATTICES = [Lattice("square"), Lattice("hexagonal"), Lattice("oblique"), Lattice("honeycomb")]


def _astm_model(lattice):
    from pbd_vs_fem.geometry import ASTMD638

    return build_model(Case("t", "t", ASTMD638("I", scale=6 / 19), lattice, rule=Rule("elastic"),
                            leaders=(LeaderRegion("l", Box(xmax=3.0)),)))


@needs_numba
@pytest.mark.parametrize("lattice", ASSEMBLY_LATTICES, ids=[lat.kind for lat in ASSEMBLY_LATTICES])
def test_compiled_assembly_gives_the_same_pairs_edges_blocks_and_step_operator(lattice):
    m = _astm_model(lattice)
    a = el.stiffness(m, 0.3, "stress", compiled=False)
    b = el.stiffness(m, 0.3, "stress", compiled=True)
    assert len(a.rows) > 1000
    for f in ("rows", "cols", "edge"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    assert a.n_edges == b.n_edges
    scale = np.abs(a.diag).max()
    assert np.abs(a.diag - b.diag).max() < 1e-14 * scale and np.abs(a.blocks - b.blocks).max() < 1e-14 * scale
    rng = np.random.default_rng(1)
    broken = rng.random(a.n_edges) < 0.1
    vec = rng.normal(size=(len(a.rows), 2))
    roller = np.zeros((a.n_body, 2), bool)
    roller[:40, 0] = True
    roller[40:60] = True  # both components prescribed: the block stays whole
    for kw in (dict(), dict(omega=0.7), dict(edge_broken=broken), dict(edge_broken=broken, vector=vec, s=1.3),
               dict(prescribed=roller, edge_broken=broken, vector=vec, s=0.5)):
        A, ca = el.step_operator(a, m.n_sites, compiled=False, **kw)
        B, cb = el.step_operator(a, m.n_sites, compiled=True, **kw)
        A.sort_indices()
        assert np.array_equal(A.indptr, B.indptr) and np.array_equal(A.indices, B.indices), kw
        assert np.abs(A.data - B.data).max() < 1e-14 * np.abs(A.data).max(), kw
        assert (ca is None) == (cb is None), kw
        if ca is not None:
            assert np.abs(ca - cb).max() < 1e-14 * np.abs(ca).max(), kw
    with pytest.raises(ValueError, match="need the pair vectors"):
        el.step_operator(a, m.n_sites, compiled=True, edge_broken=broken, s=1.3)


@needs_numba
def test_compiled_assembly_has_the_energy_of_an_affine_field_and_the_step_fixes_it():
    # an affine field u = G x + b has the strain energy of its constant strain
    # over the body: u^T K u = A (lam tr(eps)^2 + 2 mu eps:eps), A the
    # triangles' weighted area (the material law, exactly); K u = 0 at sites
    # inside the body, so the compiled step leaves them in place
    m = _astm_model(Lattice("hexagonal"))
    st = el.stiffness(m, 0.25, "strain", compiled=True)
    ref = m.reference[: m.n_body]
    G = np.array([[0.02, -0.01], [0.015, -0.03]])
    u = ref @ G.T + [0.1, -0.2]
    K = st.matrix()
    U = np.concatenate([u[:, 0], u[:, 1]])
    f = K @ U
    lam, mu = el.lame(0.25, "strain")
    eps = 0.5 * (G + G.T)
    tri = st.triangulation
    x = ref[tri.triangles]
    d1, d2 = x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]
    area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) @ tri.weights
    energy = area * (lam * np.trace(eps) ** 2 + 2 * mu * (eps * eps).sum())
    assert abs(U @ f - energy) < 1e-12 * energy
    t = st.triangulation.triangles
    interior = np.bincount(t.ravel(), minlength=m.n_body) == 6  # a full hexagon of triangles
    assert interior.sum() > 100
    assert np.abs(np.concatenate([f[: m.n_body][interior], f[m.n_body:][interior]])).max() < 1e-13
    A, _ = el.step_operator(st, m.n_sites, compiled=True)
    W = np.zeros((m.n_sites, 2))
    W[: m.n_body] = u
    new = A @ np.concatenate([W[:, 0], W[:, 1]])
    assert np.abs(new[: m.n_body][interior] - u[interior, 0]).max() < 1e-13
    assert np.abs(new[m.n_body:][interior] - u[interior, 1]).max() < 1e-13


def test_cell_lookup_by_sorted_keys_equals_the_table_over_the_box(monkeypatch):
    m = _astm_model(Lattice("square"))
    table = tg._cells(m)
    monkeypatch.setattr(tg, "_DENSE_BOX", -10**12)  # every box too large for the table
    keys = tg._cells(m)
    assert len(table.triangles) > 100
    assert np.array_equal(table.triangles, keys.triangles) and np.array_equal(table.weights, keys.weights)


@needs_numba
def test_condensed_upper_triangle_is_the_sliced_stiffness_and_its_right_hand_side():
    from pbd_vs_fem.pbd.fast import elastic_assembly

    m = _astm_model(Lattice("hexagonal"))
    st = el.stiffness(m, 0.3, "stress")
    nb = st.n_body
    rng = np.random.default_rng(5)
    fixed = rng.random(2 * nb) < 0.2  # x alone, y alone and both held somewhere
    values = rng.normal(size=2 * nb)
    U, rhs, free = elastic_assembly.condensed_upper(st, fixed, values)
    K = st.matrix()
    pre = np.flatnonzero(fixed)
    ref = sp.triu(K[free][:, free], format="csr")
    ref.sort_indices()
    assert np.array_equal(free, np.flatnonzero(~fixed))
    assert np.array_equal(U.indptr, ref.indptr) and np.array_equal(U.indices, ref.indices)
    assert np.abs(U.data - ref.data).max() <= 1e-14 * np.abs(ref.data).max()
    b = -(K[free][:, pre] @ values[pre])
    assert np.abs(rhs - b).max() <= 1e-13 * np.abs(b).max()


@needs_numba
def test_elastic_equilibrium_on_the_compiled_system_is_the_sliced_one(monkeypatch):
    from pbd_vs_fem.fast import pardiso

    if not pardiso.pardiso_available():
        pytest.skip("MKL PARDISO (pypardiso) not installed")
    for case in (tensile(Lattice("hexagonal"), rule=Rule("elastic", nu=0.45), L=12, H=6),
                 Case("roller", "r", Rectangle(10, 4), Lattice("square"), rule=Rule("elastic", nu=0.3), steps=1,
                      leaders=(LeaderRegion("pin", Box(xmax=0, ymax=0)), LeaderRegion("left", Box(xmax=0), constrain="x"),
                               LeaderRegion("right", Box(xmin=10), Program((0.5, 0.0), 1), constrain="x")))):
        m = build_model(case)
        ref = equilibrium(m, method="lu")
        monkeypatch.setattr(el, "ASSEMBLY_MIN_SITES", 0)
        got = equilibrium(m)
        monkeypatch.setattr(el, "ASSEMBLY_MIN_SITES", 10**9)
        assert np.abs(got - ref).max() < 1e-12 and np.abs(equilibrium(m) - ref).max() < 1e-12


# ------------------------------------------------ reference assembly ---
def _reference_stiffness(m, nu, plane):
    """Dense K (stacked [x; y]) assembled triangle by triangle, as written:
    K_{ia,jb} = A w (lam g_ia g_jb + mu (delta_ab g_i.g_j + g_ib g_ja))."""
    nb = m.n_body
    tr = tg.triangulate(m)
    lam, mu = el.lame(nu, plane)
    p = m.reference[:nb]
    K = np.zeros((2 * nb, 2 * nb))
    for tri, w in zip(tr.triangles, tr.weights):
        x, y = p[tri, 0], p[tri, 1]
        a2 = (x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0])
        g = np.array([[y[1] - y[2], x[2] - x[1]], [y[2] - y[0], x[0] - x[2]], [y[0] - y[1], x[1] - x[0]]]) / a2
        for i in range(3):
            for j in range(3):
                for a in range(2):
                    for b in range(2):
                        k = lam * g[i, a] * g[j, b] + mu * ((a == b) * g[i] @ g[j] + g[i, b] * g[j, a])
                        K[tri[i] + a * nb, tri[j] + b * nb] += 0.5 * abs(a2) * w * k
    return K


@pytest.mark.parametrize("lattice", [Lattice("square"), Lattice("hexagonal"), Lattice("oblique"), Lattice("honeycomb")],
                         ids=["square", "hexagonal", "oblique", "honeycomb"])
def test_vectorised_stiffness_and_step_operator_are_the_triangle_by_triangle_assembly(lattice):
    m = build_model(tensile(lattice, rule=Rule("elastic", nu=0.3), L=7.0, H=4.0))
    nb, N = m.n_body, m.n_sites
    K = _reference_stiffness(m, 0.3, "stress")
    st = el.stiffness(m, 0.3, "stress", compiled=False)
    assert abs(st.matrix().toarray() - K).max() <= 1e-14 * abs(K).max()
    assert (st.matrix() != st.matrix().T).nnz == 0  # symmetric to the bit
    # the pairs: CSR order, one per nonzero off-diagonal block, edges by (lower, higher)
    assert (np.diff(st.rows) >= 0).all() and len(st.rows) == len(set(zip(st.rows, st.cols)))
    blocks = np.abs(K[:nb, :nb]) + np.abs(K[:nb, nb:]) + np.abs(K[nb:, :nb]) + np.abs(K[nb:, nb:])
    np.fill_diagonal(blocks, 0.0)
    assert set(zip(*np.nonzero(blocks))) <= set(zip(st.rows.tolist(), st.cols.tolist()))
    lo, hi = np.minimum(st.rows, st.cols), np.maximum(st.rows, st.cols)
    assert np.array_equal(np.unique(lo * nb + hi, return_inverse=True)[1].ravel(), st.edge)
    # the step: u <- u - omega P^-1 K u at every body site (frame columns zero)
    omega = 0.7
    A, c = el.step_operator(st, N, omega, compiled=False)
    D = np.zeros((2 * nb, 2 * nb))
    for j in range(nb):
        blk = K[np.ix_([j, j + nb], [j, j + nb])]
        D[np.ix_([j, j + nb], [j, j + nb])] = np.linalg.inv(blk)
    ref = np.eye(2 * nb) - omega * D @ K
    body = np.r_[np.arange(nb), N + np.arange(nb)]
    Ad = A.toarray()
    assert c is None and abs(Ad[:, body] - ref).max() <= 1e-13
    assert not Ad[:, np.setdiff1d(np.arange(2 * N), body)].any()
    # every block stored whole, columns ascending
    assert A.has_sorted_indices and all((np.diff(A.indices[A.indptr[r]:A.indptr[r + 1]]) > 0).all() for r in range(2 * nb))
