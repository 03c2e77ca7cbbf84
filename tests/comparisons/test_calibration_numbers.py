"""The calibration table's numbers against what theory fixes.

Tension on the calibration specimen (a square of side S, leader bands of
depth BAND clamped) with the barycentre rule and k = CN: the fixed point is
a uniform strain between the innermost leader lines, with no lateral
motion, which is the nu = 0 continuum whenever the FEM clamps (every mesh
node inside a band) end on the same lines. Counting bonds as in
test_energy_scale gives, with n the number of lattice lines across the
load, L_pbd the length strained in the lattice and L_fem in the continuum,

    PE1 / W = 4 n s L_fem / (L_pbd S)   (s the bond length along the load).

L_pbd and L_fem are read off the two models (the innermost leader sites,
the innermost constrained FEM nodes), so the check holds whatever the clamp
convention. Square lattice (a = 1): both loads give 4 (1 + 1 / S), so the
anisotropy is exactly 0. Rectangular lattice (a = 1, b = 1.5): along x the
bands hold two columns each and PE1 / W = 4 a (S / b + 1) / S; along y each
band of depth 1 holds one row only (the rows are 1.5 apart), so the
lattice strains its whole height, and PE1 / W = 4 b (S / a + 1) L_fem / S^2:
with the FEM clamped where the leader rows end (continuum.CLAMP = "sites")
L_fem = S; clamped on the band boxes it would be S - 2 BAND. The x/y stiffness anisotropy E_x / E_y - 1 is their ratio minus one.
"""

import math

import numpy as np
import pytest

from pbd_vs_fem import pbd
from pbd_vs_fem.comparisons.measures import engines
from pbd_vs_fem.comparisons.measures.continuum import CLAMP
from pbd_vs_fem.comparisons.measures.fields import follower_field
from pbd_vs_fem.comparisons.studies import calibration as cal
from pbd_vs_fem.comparisons.studies import sweep
from pbd_vs_fem.comparisons.studies.solve import solve_both

S = 12.0


@pytest.fixture(scope="module")
def square_rows():
    return {r["load"]: r for r in cal.run_config(cal.Config("square", "cn", "barycentre"), cal.Specimen(S, S))}


@pytest.fixture(scope="module")
def rect_rows():
    return {r["load"]: r for r in cal.run_config(cal.Config("rectangular", "cn", "barycentre"), cal.Specimen(S, S))}


def test_square_lattice_energy_scale_and_zero_anisotropy(square_rows):
    for load in ("tension_x", "tension_y"):
        r = square_rows[load]
        assert r["status"] == "ok"
        assert r["nu_fit"] == pytest.approx(0.0, abs=1e-3)
        assert r["energy_scale"] == pytest.approx(4.0 * (1.0 + 1.0 / S), rel=1e-6)
    assert square_rows["shear"]["anisotropy_energy"] == pytest.approx(0.0, abs=1e-9)
    assert square_rows["shear"]["anisotropy_nu"] == pytest.approx(0.0, abs=1e-9)


def _clamped_lengths(case, axis):
    """(L_pbd, L_fem): the distance between the two leader regions' innermost
    sites, and between their innermost constrained FEM nodes, along `axis`."""
    model = pbd.build_model(case)
    ref, kind = np.asarray(model.reference), np.asarray(model.kind)
    lead = ref[kind == 0, axis]
    mid = 0.5 * S
    l_pbd = lead[lead > mid].min() - lead[lead < mid].max()
    # the FEM side of the calibration: Dirichlet data where continuum.CLAMP puts them
    fem_case = solve_both(case, clamp=CLAMP).fem_case
    sol = engines.fem_solve_case(fem_case, order=1, h=2.0)
    loc = sol.basis.doflocs.T[sol.fixed_dofs, axis]
    return l_pbd, loc[loc > mid].min() - loc[loc < mid].max()


def test_rectangular_lattice_energy_scales_and_anisotropy(rect_rows):
    a, b = 1.0, 1.5
    config, spec = cal.Config("rectangular", "cn", "barycentre"), cal.Specimen(S, S)
    lx_pbd, lx_fem = _clamped_lengths(cal.specimen_case(config, "tension_x", spec), 0)
    ly_pbd, ly_fem = _clamped_lengths(cal.specimen_case(config, "tension_y", spec), 1)
    assert lx_pbd == lx_fem and ly_pbd == S  # the leader bands hold whole columns, single rows
    ex = 4.0 * a * (S / b + 1.0) * lx_fem / (lx_pbd * S)
    ey = 4.0 * b * (S / a + 1.0) * ly_fem / (ly_pbd * S)
    assert rect_rows["tension_x"]["energy_scale"] == pytest.approx(ex, rel=1e-6)
    assert rect_rows["tension_y"]["energy_scale"] == pytest.approx(ey, rel=1e-6)
    assert abs(rect_rows["tension_y"]["nu_fit"]) < 1e-3
    for r in rect_rows.values():
        assert r["anisotropy_energy"] == pytest.approx(ex / ey - 1.0, rel=2e-3)
        assert r["anisotropy_energy"] < -0.4  # x is the soft direction of this lattice
        assert r["anisotropy_nu"] == pytest.approx(rect_rows["tension_x"]["nu_fit"] - rect_rows["tension_y"]["nu_fit"])


def _pbd_followers(case):
    model = pbd.build_model(case)
    return follower_field(model.reference, pbd.equilibrium(model), model.kind)


def test_errors_at_fixed_nu_are_at_that_nu(square_rows):
    """error_rms_nu0 and error_rms_nu03 are the errors against FEM at nu = 0
    and nu = 0.3: the fixed point is the nu = 0 field, so the first is 0 and
    the second is the distance between the two FEM fields."""
    case = cal.specimen_case(cal.Config("square", "cn", "barycentre"), "tension_x", cal.Specimen(S, S))
    sites = _pbd_followers(case)
    scale = case.max_leader_displacement()

    def fem(nu):
        return engines.fem_solve_case(case, nu=nu, order=sweep.FEM_ORDER, h=sweep.FEM_H).displacement_at(sites.points)

    def rms(u):
        return float(np.sqrt(np.mean(np.sum(u * u, axis=1)))) / scale

    r = square_rows["tension_x"]
    assert r["error_rms_nu0"] == pytest.approx(0.0, abs=1e-9)
    assert rms(sites.u - fem(0.0)) == pytest.approx(0.0, abs=1e-9)
    want = rms(fem(0.3) - fem(0.0))
    assert want > 0.05  # the two continua differ visibly
    assert r["error_rms_nu03"] == pytest.approx(want, rel=1e-9)
    assert r["error_rms_nu03"] == pytest.approx(rms(sites.u - fem(0.3)), rel=1e-9)


def test_nan_anisotropy_when_a_load_fails(monkeypatch):
    real = cal._one_load

    def failing(config, load, specimen):
        if load == "tension_y":
            raise ValueError("no sites")
        return real(config, load, specimen)

    monkeypatch.setattr(cal, "_one_load", failing)
    rows = cal.run_config(cal.Config("square", "cn", "barycentre"), cal.Specimen(S, S))
    assert rows[1]["status"].startswith("failed: no sites")
    assert all(math.isnan(r["anisotropy_nu"]) and math.isnan(r["anisotropy_energy"]) for r in rows)
