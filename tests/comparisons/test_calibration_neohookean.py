"""The elastic rule on the neo-Hookean energy in the calibration sweep,
beside the linear elastic rule, and the stopping measure each row states.

At the sweep's strain (1 %) the neo-Hookean rule's tangent at F = I is the
linear rule's P1 stiffness exactly, so its ν and roller readings equal the
linear rule's up to O(strain): the neo-Hookean energy's second-order terms
move a reading by a multiple of the strain (measured: ν_fit, ν_gauge and
every roller ν lower by 0.14 to 0.24 x STRAIN on the square and hexagonal
lattices), and halving the strain halves the difference. Its bulk stencil
is its tangent's, the linear rule's; a 30° rigid rotation of its corner
leaders leaves no strain (the energy is frame-indifferent), where the
linear rule's leaves tens of percent."""

import dataclasses
import math

import numpy as np
import pytest

from pbd_vs_fem.comparisons.measures import engines
from pbd_vs_fem.comparisons.measures.continuum import CLAMP
from pbd_vs_fem.comparisons.measures.fields import follower_field
from pbd_vs_fem.comparisons.measures.metrics import nu_gauge
from pbd_vs_fem.comparisons.measures.patterns import patterns
from pbd_vs_fem.comparisons.studies import calibration as cal
from pbd_vs_fem.comparisons.studies import roller, sweep
from pbd_vs_fem.comparisons.studies.calibration_table import (
    calibration_markdown,
    finite_strain_row,
    read_rows,
    row_key,
    rows_to_csv,
)
from pbd_vs_fem.comparisons.studies.solve import solve_both
from pbd_vs_fem.comparisons.studies.sweep import STRAIN, Config, Specimen

SIDE = 12.0
SPECIMEN = Specimen(SIDE, SIDE)
#: The readings compared between the two energies (tension x rows; config columns).
READINGS = ("nu_fit", "nu_gauge_pbd", "nu_roller", "nu_roller_90", "nu_roller_half", "nu_roller_column",
            "nu_roller_2L", "nu_fit_half")


@pytest.fixture(scope="module")
def pair():
    """The tension-x row of the square lattice's elastic rule, linear and neo-Hookean."""
    return {m: cal.run_config(Config("square", "cn", "elastic", model=m), SPECIMEN)[0]
            for m in sweep.ELASTIC_MODELS}


def test_the_sweep_holds_both_energies_of_the_elastic_rule():
    full = sweep.sweep()
    elastic = [c for c in full if c.rule == "elastic"]
    assert sorted({(c.lattice, c.model) for c in elastic}) == sorted(
        (lat, m) for lat in sweep.LATTICE_PARAMS for m in sweep.ELASTIC_MODELS)
    assert {c.model for c in full if c.rule != "elastic"} == {None}
    assert [c.model for c in sweep.sweep(quick=True) if c.rule == "elastic"] == ["linear", "neo-hookean"]
    lin, neo = (Config("square", "cn", "elastic", model=m) for m in sweep.ELASTIC_MODELS)
    assert lin.key(SPECIMEN) != neo.key(SPECIMEN)  # two rows, resumed apart
    assert Config("square", "cn", "elastic") == lin  # the default energy, filled in
    assert neo.finite_strain and not lin.finite_strain and neo.small_strain() == lin
    with pytest.raises(ValueError, match="model"):
        Config("square", "cn", "barycentre", model="neo-hookean")


def test_at_the_sweeps_strain_its_readings_are_the_linear_rules_to_first_order(pair):
    lin, neo = pair["linear"], pair["neo-hookean"]
    assert lin["status"] == neo["status"] == "ok" and neo["roller_status"] == "ok"
    assert (lin["model"], neo["model"]) == ("linear", "neo-hookean")
    for key in READINGS:
        d = neo[key] - lin[key]
        # O(strain), and not nothing: the neo-Hookean balance is solved, not linearised
        assert 0.05 * STRAIN < abs(d) < 0.5 * STRAIN, (key, lin[key], neo[key])
    # its stencil is its tangent at F = I: the linear rule's P1 stiffness
    for key in ("C11", "C22", "C12", "C66", "nu_bulk"):
        assert neo[key] == pytest.approx(lin[key], abs=1e-12), key
    assert "small-strain tangent" in neo["bulk_flags"]


def test_the_difference_is_linear_in_the_strain():
    # roller grips on single-column ends, where the linear rule reads its ν exactly: the
    # neo-Hookean reading's distance from it halves with the pull
    dev = []
    for scale in (1.0, 0.5):
        case = roller.roller_case(Config("square", "cn", "elastic", model="neo-hookean"), SPECIMEN, axis=0,
                                  column=True)
        corner, held, moved = case.leaders
        prog = dataclasses.replace(moved.program, velocity=tuple(scale * v for v in moved.program.velocity))
        case = dataclasses.replace(case, leaders=(corner, held, dataclasses.replace(moved, program=prog)))
        model = engines.pbd().build_model(case)
        x, why = roller.solved_equilibrium(model)
        assert why == "ok", why
        f = follower_field(np.asarray(model.reference), x, np.asarray(model.kind))
        dev.append(nu_gauge(f.points, f.u, case.gauge, 0) - 0.3)
    assert dev[0] < 0 and dev[1] / dev[0] == pytest.approx(0.5, abs=0.05), dev


def test_a_rigid_rotation_leaves_no_strain_under_the_neo_hookean_rule(pair):
    assert pair["neo-hookean"]["rotation_strain_30"] < 1e-10
    assert pair["linear"]["rotation_strain_30"] > 0.1


def test_the_rows_say_their_energy_and_their_stopping_measure(tmp_path, pair):
    rows = list(pair.values())
    (tmp_path / "c.csv").write_text(rows_to_csv(rows), encoding="utf-8")
    back = read_rows(tmp_path / "c.csv")
    assert [r["model"] for r in back] == ["linear", "neo-hookean"]
    assert [finite_strain_row(r) for r in back] == [False, True]
    assert [row_key(r) for r in back] == [Config("square", "cn", "elastic", model=m).key(SPECIMEN)
                                          for m in sweep.ELASTIC_MODELS]
    assert all(r["stopping"].startswith("exact fixed point") for r in back)
    md = calibration_markdown(back, SPECIMEN)
    assert "neo-hookean" in md and "exact fixed point" in md


def test_a_relaxed_row_stops_on_the_bound_to_the_fixed_point():
    # the distance-weighted rule has no exact fixed point: its Jacobi steps stop once the bound
    # rho |dx| / (1 - lambda_max) on the RMS distance to the fixed point is below RELAX_TOL of the
    # pull, and the row says so
    cfg = Config("square", "cn", "distance_weighted")
    case = sweep.specimen_case(cfg, "tension_x", SPECIMEN)
    assert case.relax_tol is None and case.relaxation.tol == sweep.RELAX_TOL
    s = solve_both(case, clamp=CLAMP)
    rel = s.trajectory.relaxation
    assert s.trajectory.converged and rel["measure"] == "bound" and rel["value"] < sweep.RELAX_TOL
    text = cal.stopping(s)
    assert "bound to the fixed point" in text and "met" in text
    # the bound holds: the state is within it of the fixed point of more steps
    more = solve_both(dataclasses.replace(case, relaxation=dataclasses.replace(case.relaxation,
                                                                                tol=sweep.RELAX_TOL / 100)),
                      clamp=CLAMP)
    d = math.sqrt(np.mean(np.sum((s.sites.u - more.sites.u) ** 2, axis=1))) / case.max_leader_displacement()
    assert d < sweep.RELAX_TOL


def test_the_tables_patterns_keep_the_two_energies_apart(pair):
    text = patterns(list(pair.values()))
    assert any(s.startswith("elastic (neo-hookean): ν_fit") for s in text)
    assert any(s.startswith("elastic: ν_fit") and "over 1 tension rows" in s for s in text)
    rot = [s for s in text if "rigid rotation of four corner leaders by 30°" in s]
    assert len(rot) == 1 and "over 1 configurations" in rot[0]
