"""A turned lattice (`Lattice.rotation`): the same material turned, the
calibration's tension at 0, 30, 45 and 90 degrees to the lattice, the
roller rows without an equilibrium flagged, and the strain a rigid
rotation of the leaders leaves."""

import math

import numpy as np
import pytest

from pbd_vs_fem.case import Lattice, Neighbours, Rule
from pbd_vs_fem.casefile import case_from_dict, case_to_dict
from pbd_vs_fem.comparisons.measures import stencil as st
from pbd_vs_fem.comparisons.studies import calibration as cal
from pbd_vs_fem.comparisons.studies import roller
from pbd_vs_fem.pbd import build_model, equilibrium, run
from pbd_vs_fem.pbd import lattice as lat

SMALL = cal.Specimen(12.0, 12.0)


def _R(deg):
    t = math.radians(deg)
    return np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])


def voigt_to_tensor(C):
    C11, C22, C12, C66, C16, C26 = C
    T = np.zeros((2, 2, 2, 2))
    v = {(0, 0): 0, (1, 1): 1, (0, 1): 2, (1, 0): 2}
    M = np.array([[C11, C12, C16], [C12, C22, C26], [C16, C26, C66]])
    for i in range(2):
        for j in range(2):
            for k in range(2):
                for m in range(2):
                    T[i, j, k, m] = M[v[i, j], v[k, m]]
    return T


def rotate_voigt(C, deg):
    R = _R(deg)
    T = np.einsum("ai,bj,ck,dl,ijkl->abcd", R, R, R, R, voigt_to_tensor(C))
    return np.array([T[0, 0, 0, 0], T[1, 1, 1, 1], T[0, 0, 1, 1], T[0, 1, 0, 1], T[0, 0, 0, 1], T[1, 1, 0, 1]])


@pytest.mark.parametrize("kind", ["square", "oblique", "honeycomb"])
def test_rotation_turns_vectors_and_basis_and_keeps_the_neighbour_offsets(kind):
    g0, g = lat.geometry(Lattice(kind)), lat.geometry(Lattice(kind, rotation=30.0))
    sites = lat.window(g0, (-3, -3, 3, 3))
    assert np.allclose(lat.positions(g, sites), lat.positions(g0, sites) @ _R(30.0).T, atol=1e-12)
    o0, o = lat.neighbour_offsets(g0, 5, True), lat.neighbour_offsets(g, 5, True)
    for a, b in zip(o0.first + o0.second, o.first + o.second):
        assert np.array_equal(a, b)
    # rotation 0 is the lattice as before, field for field
    z = lat.geometry(Lattice(kind, rotation=0.0))
    assert z.rotation == 0.0 and np.array_equal(z.a1, g0.a1) and np.array_equal(z.basis, g0.basis)


def test_rotation_is_a_case_file_key_and_bad_values_are_refused():
    case = roller.roller_case(cal.Config("square", "cn", "barycentre"), SMALL, angle=30.0)
    d = case_to_dict(case)
    assert d["lattice"]["rotation"] == -30.0
    assert case_from_dict(d).lattice == case.lattice
    assert "rotation" not in case_to_dict(roller.roller_case(cal.Config("square", "cn", "barycentre"), SMALL))["lattice"]
    with pytest.raises(ValueError, match="lattice.rotation"):
        Lattice("square", rotation=math.inf)
    d["lattice"]["rotation"] = "thirty"
    with pytest.raises(ValueError, match="rotation"):
        case_from_dict(d)


@pytest.mark.parametrize("kind", ["square", "hexagonal"])
@pytest.mark.parametrize("deg", [30.0, 45.0])
def test_turned_elastic_lattices_keep_their_isotropic_tensor_and_decoupled_components(kind, deg):
    b = st.bulk_tensor(build_model(st.probe_case(Lattice(kind, rotation=deg))))
    assert [b.C[k] for k in st.VOIGT] == pytest.approx([1, 1, -1, 1, 0, 0], abs=1e-9)
    assert b.elastic_distance < 1e-9 and b.nu_bulk == pytest.approx(-1.0)
    # componentwise rule: no x-y block at any orientation (the roller ν that follows is 0)
    assert np.abs(b.D[0, 1]).max() < 1e-12 and np.abs(b.D[1, 0]).max() < 1e-12


@pytest.mark.parametrize("kind", ["rectangular", "oblique", "centred_rectangular"])
@pytest.mark.parametrize("deg", [30.0, 45.0, 90.0])
def test_turned_anisotropic_lattice_gives_its_tensor_turned(kind, deg):
    b0 = st.bulk_tensor(build_model(st.probe_case(Lattice(kind))))
    b = st.bulk_tensor(build_model(st.probe_case(Lattice(kind, rotation=deg))))
    C0 = np.array([b0.C[k] for k in st.VOIGT])
    Ct = rotate_voigt(C0, deg)
    C = np.array([b.C[k] for k in st.VOIGT])
    assert C == pytest.approx(Ct / max(Ct[0], Ct[1]), abs=1e-9)
    # the fit's norm does not turn with the lattice: the distance is the same
    assert b.elastic_distance == pytest.approx(b0.elastic_distance, rel=1e-9)


def test_rectangular_distance_is_the_closed_form_at_every_angle():
    for deg in (0.0, 30.0, 45.0):
        b = st.bulk_tensor(build_model(st.probe_case(Lattice("rectangular", b=1.5, rotation=deg))))
        assert b.elastic_distance == pytest.approx(abs(1.5**2 - 1) / (2 * math.sqrt(1 + 1.5**4)), rel=1e-9)


@pytest.mark.parametrize("kind", ["square", "rectangular", "hexagonal"])
def test_componentwise_roller_nu_is_zero_at_every_angle(kind):
    cfg = cal.Config(kind, "cn", "barycentre")
    for ang in cal.ROLLER_ANGLES[1:-1]:
        nu, why = roller.roller_result(cfg, SMALL, axis=0, angle=ang)
        assert why == "ok" and abs(nu) < 1e-9, (ang, nu, why)


def test_poisson_roller_nu_on_the_rectangular_lattice_follows_its_x_diffusivity():
    # the coupling K da u_x is fixed in the specimen's frame; turning the
    # rectangular lattice changes D_yy of the y equation, which is what
    # spreads the coupling's source: ν_roller changes with the angle, the
    # square lattice's (isotropic D) much less
    rect = [roller.roller_nu(cal.Config("rectangular", "cn", "poisson", 0.01), SMALL, axis=0, angle=t) for t in (0, 45)]
    sq = [roller.roller_nu(cal.Config("square", "cn", "poisson", 0.01), SMALL, axis=0, angle=t) for t in (0, 45)]
    assert abs(rect[1] / rect[0] - 1) > 0.3
    assert abs(sq[1] / sq[0] - 1) < 0.1


def test_unreached_components_are_the_closed_sets_of_the_votes():
    # square k = 3 keeps the votes from +x, +y and -x: u_y of a row reads only
    # its own row and the row above, so only the pinned bottom row reaches the
    # pin; u_x reaches the grips from everywhere
    cfg = cal.Config("square", "cn-1", "barycentre")
    m = build_model(roller.roller_case(cfg, SMALL, axis=0))
    gone = roller.unreached(m)
    row0 = np.isclose(m.reference[: m.n_body, 1], 0.0)
    assert not gone[:, 0].any()
    assert np.array_equal(gone[:, 1], ~row0 & (m.leader_region[: m.n_body] != 0))
    assert not roller.unreached(build_model(roller.roller_case(cal.Config("hexagonal", "cn-1", "barycentre"), SMALL))).any()


def test_roller_rows_without_an_equilibrium_say_why():
    # k = CN - 1 on the square lattice: u_y reaches no pinned site; with the
    # Poisson source the system is inconsistent and the Jacobi steps drift
    cfg = cal.Config("square", "cn-1", "poisson", 0.01)
    nu, why = roller.roller_result(cfg, SMALL, axis=0)
    assert math.isnan(nu) and why.startswith("no equilibrium") and "k = 3" in why
    m = build_model(roller.roller_case(cfg, SMALL, axis=0))
    uy = [np.abs(run(m, steps=s, every=None, progress=False).positions[-1][:, 1] - m.reference[:, 1]).max()
          for s in (400, 800)]
    assert uy[1] > 1.5 * uy[0] > 0
    # without a source the same sites stay at rest: a number, with the note
    nu, why = roller.roller_result(cal.Config("square", "cn-1", "barycentre"), SMALL, axis=0)
    assert nu == 0.0 and why.startswith("ok: u_y of") and "stays at rest" in why
    x = run(m := build_model(roller.roller_case(cal.Config("square", "cn-1", "barycentre"), SMALL, axis=0)),
            steps=300, every=None, progress=False).positions[-1]
    assert np.abs(x[:, 1] - m.reference[:, 1]).max() == 0.0
    # pulled along y the same rule carries the gauge rigidly: ν undefined, said so
    nu, why = roller.roller_result(cal.Config("square", "cn-1", "barycentre"), SMALL, axis=1)
    assert math.isnan(nu) and why.startswith("ν_gauge undefined")
    # honeycomb k = 2 along x: the square k = 3 case again (u_y reaches only the pin, no source), at rest
    nu, why = roller.roller_result(cal.Config("honeycomb", "cn-1", "barycentre"), SMALL, axis=0)
    assert nu == 0.0 and why.startswith("ok: u_y of")
    # turned by 30 degrees its chains cut off sites that reach no leader in either component
    nu, why = roller.roller_result(cal.Config("honeycomb", "cn-1", "barycentre"), SMALL, axis=0, angle=30)
    assert math.isnan(nu) and why.startswith("singular: ") and "connected to no leader" in why
    nu, why = roller.roller_result(cal.Config("square", "cn", "distance_weighted"), SMALL, axis=0)
    assert math.isnan(nu) and why.startswith("no exact equilibrium")


#: Roller rows of every kind of reason: a unique equilibrium, unreached components at rest (and
#: ν_gauge undefined), unreached components a source drives, parts cut off from every leader.
ROLLER_ROWS = (("square", "cn", "barycentre", 0.0, {}), ("square", "cn-1", "barycentre", 0.0, {"axis": 0}),
               ("square", "cn-1", "barycentre", 0.0, {"axis": 1}), ("square", "cn-1", "poisson", 0.01, {"axis": 0}),
               ("honeycomb", "cn-1", "barycentre", 0.0, {"axis": 0}),
               ("honeycomb", "cn-1", "barycentre", 0.0, {"axis": 0, "angle": 30}),
               ("hexagonal", "cn", "poisson", 0.01, {"axis": 1}))


@pytest.mark.parametrize("lattice, nb, rule, K, kw", ROLLER_ROWS)
def test_a_roller_row_says_the_same_under_every_solver(lattice, nb, rule, K, kw):
    """Why a row is empty is read from the votes' graph before any solve:
    the engine's sparse LU, its multigrid and its preconditioned iteration
    give the same status and, where there is one, the same ν."""
    model = build_model(roller.roller_case(cal.Config(lattice, nb, rule, K), SMALL, **kw))
    out = {}
    for method in ("lu", "amg", "iterative"):
        x, why = roller.solved_equilibrium(model, method=method)
        out[method] = (why, None if x is None else x)
    whys = {why for why, _ in out.values()}
    assert len(whys) == 1, out
    xs = [x for _, x in out.values() if x is not None]
    for x in xs[1:]:
        assert np.abs(x - xs[0]).max() <= 1e-8 * max(np.abs(xs[0] - model.reference).max(), 1.0)


def test_unreached_components_rest_where_the_jacobi_steps_leave_them():
    # the state solved with the unreached components at rest is the Jacobi steps' limit from rest
    for lattice, nb in (("square", "cn-1"), ("honeycomb", "cn-1")):
        m = build_model(roller.roller_case(cal.Config(lattice, nb, "barycentre"), SMALL, axis=1))
        x, why = roller.solved_equilibrium(m)
        assert why.startswith("ok: u_x of")
        steps = [np.abs(run(m, steps=s, every=None, progress=False).positions[-1] - x).max() for s in (1000, 4000)]
        assert steps[1] < 0.1 * steps[0] or steps[1] < 1e-9 * np.abs(x - m.reference).max()


def test_config_columns_name_every_empty_roller_column():
    out = cal.config_columns(cal.Config("square", "cn-1", "barycentre"), SMALL)
    empty = sorted(k for k, v in out.items() if k.startswith("nu_roller") and isinstance(v, float) and math.isnan(v))
    assert empty == ["nu_roller_90", "nu_roller_90_half"]
    assert "nu_roller_90, nu_roller_90_half: ν_gauge undefined" in out["roller_status"]
    assert out["roller_status"].startswith("nu_roller, nu_roller_column: ok: u_y of")
    ok = cal.config_columns(cal.Config("square", "cn", "barycentre"), SMALL)
    assert ok["roller_status"] == "ok"
    assert all(abs(ok[k]) < 1e-9 for k in ("nu_roller_30", "nu_roller_45", "nu_roller_30_half", "nu_roller_45_half"))


def test_rigid_rotation_strains_pbd_not_fem():
    cfg = cal.Config("square", "cn", "barycentre")
    out = cal.rotation_columns(cfg, SMALL)
    # linear FEM is objective to first order: no strain at a small angle,
    # (1 - cos) times a fixed field at a finite one
    assert out["rotation_strain_small_fem"] < 1e-9
    assert out["rotation_strain_30_fem"] > 1e-2
    # the barycentre lattice is not: strain of the order of the angle itself
    assert out["rotation_strain_small"] > 0.5
    m = build_model(roller.rotation_case(cfg, SMALL))
    ref = m.reference[: m.n_body]
    corners = np.array([ref[m.leader_region[: m.n_body] == k][0] for k in range(4)])
    s = [roller.bond_strain(m, equilibrium(m, roller.corner_rotation(corners, t, False)), True) for t in (1e-4, 2e-4)]
    assert s[1] / s[0] == pytest.approx(2.0, rel=1e-9) and s[0] / 1e-4 == pytest.approx(out["rotation_strain_small"])
    # the corner leaders move rigidly: their linearised strain is exactly 0
    x = equilibrium(m, roller.corner_rotation(corners, 1e-3, False))
    d = np.array([(x - m.reference)[m.leader_region == k][0] for k in range(4)])
    assert np.allclose(d, roller.corner_rotation(corners, 1e-3, False), atol=1e-15)
