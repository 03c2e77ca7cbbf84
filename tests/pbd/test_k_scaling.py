"""rule.K_scaling (case.Rule, Case.poisson_K): "a2" reads the Poisson
coefficient as its value at spacing a = 1 and makes the rule use K a², the
remedy the calibration measured for the Poisson rule's 1/a² growth of ν at
fixed K (docs/model.md)."""

from dataclasses import replace

import numpy as np
import pytest

from pbd_vs_fem.case import Lattice, Rule
from pbd_vs_fem.casefile import case_from_dict, case_to_dict
from pbd_vs_fem.pbd import build_model, equilibrium, run

from pbd_helpers import tensile


def _case(a, K, scaling):
    return tensile(Lattice("square", a=a), w=8.0, h=4.0, v=(0.05, 0.0), ramp=5, steps=12,
                   rule=Rule("poisson", K=K, K_scaling=scaling))


def test_a2_uses_K_times_a_squared():
    assert _case(0.5, 0.04, "a2").poisson_K == pytest.approx(0.01, abs=0, rel=1e-15)
    assert _case(0.5, 0.04, "none").poisson_K == 0.04
    assert tensile(rule=Rule("barycentre")).poisson_K == 0.0


@pytest.mark.parametrize("backend", ["scipy", "numba"])
def test_a2_at_half_spacing_runs_the_rule_with_K_over_4_step_by_step(backend):
    scaled, plain = build_model(_case(0.5, 0.04, "a2")), build_model(_case(0.5, 0.01, "none"))
    a = run(scaled, steps=12, every=1, backend=backend, progress=False)
    b = run(plain, steps=12, every=1, backend=backend, progress=False)
    np.testing.assert_array_equal(a.positions, b.positions)
    # and differs from the unscaled K = 0.04: the coupling is really scaled
    c = run(build_model(_case(0.5, 0.04, "none")), steps=12, every=1, backend=backend, progress=False)
    assert np.abs(c.positions - a.positions).max() > 1e-6
    np.testing.assert_array_equal(equilibrium(scaled), equilibrium(plain))


def test_a2_at_unit_spacing_changes_nothing():
    a = equilibrium(build_model(_case(1.0, 0.03, "a2")))
    b = equilibrium(build_model(_case(1.0, 0.03, "none")))
    np.testing.assert_array_equal(a, b)


def test_bad_scaling_and_scaling_without_the_poisson_rule_are_refused():
    with pytest.raises(ValueError, match=r"rule.K_scaling.*'a3'.*none.*a2"):
        Rule("poisson", K=0.01, K_scaling="a3")
    with pytest.raises(ValueError, match=r"rule.K_scaling = 'a2' is used only by rule 'poisson'"):
        Rule("barycentre", K_scaling="a2")


def test_the_case_file_reads_and_writes_the_scaling():
    case = _case(0.5, 0.04, "a2")
    d = case_to_dict(case)
    assert d["rule"]["K_scaling"] == "a2"
    back = case_from_dict(d)
    assert back.rule == case.rule and back.poisson_K == case.poisson_K
    d["rule"]["K_scaling"] = "quadratic"
    with pytest.raises(ValueError, match=r"rule.K_scaling"):
        case_from_dict(d)


def test_a2_keeps_the_roller_poisson_ratio_as_the_spacing_halves():
    """The remedy measured: under roller grips the Poisson rule's ν_gauge at
    fixed K grows about 4x at a/2 (ν ∝ K/a²); with K_scaling = "a2" it stays
    within 10 % of its value at a (the quick specimen, square lattice)."""
    from pbd_vs_fem.comparisons.studies.calibration import QUICK_SIDE, Config, Specimen, roller_result

    cfg, sp = Config("square", "cn", "poisson", 0.01), Specimen(QUICK_SIDE, QUICK_SIDE)
    at_a, _ = roller_result(cfg, sp, axis=0)
    fixed, _ = roller_result(cfg, sp, axis=0, a=0.5)
    scaled, _ = roller_result(cfg, sp, axis=0, a=0.5, K_scaling="a2")
    assert at_a > 0 and 3.0 < fixed / at_a < 5.0
    assert abs(scaled / at_a - 1) < 0.1
