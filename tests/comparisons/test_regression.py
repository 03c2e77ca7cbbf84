"""Regression of displacement agreement on catalogue cases.

The numbers live in tests/baselines/comparisons.json; the tolerances, and
why they are what they are, in `pbd_vs_fem.comparisons.outputs.baselines`.
Regenerate on purpose with ``python -m pbd_vs_fem.comparisons.outputs.baselines --write``.
"""

import json
from pathlib import Path

import pytest

from pbd_vs_fem.comparisons.outputs import baselines

# the baselines beside the tests, wherever the package itself is installed
BASE = json.loads((Path(__file__).resolve().parents[1] / "baselines" / "comparisons.json").read_text())


def test_every_baseline_case_is_stored():
    assert set(BASE) == set(baselines.BASELINE_CASES)


@pytest.mark.parametrize("name", baselines.BASELINE_CASES)
def test_displacement_agreement_matches_the_baseline(name):
    got = baselines.compute([name])
    diff = baselines.differences(got, {name: BASE[name]})
    assert not diff, "\n".join(diff)


def test_the_tolerance_check_can_fail():
    want = {"c": {"error_rms": 0.1, "nu_fit": 0.2, "nu_gauge_pbd": None, "error_rms_at_fit": 0.01,
                   "energy_ratio_mean": 4.0}}
    assert not baselines.differences(want, want)
    moved = {"c": dict(want["c"], nu_fit=0.2 + 5e-4)}
    assert baselines.differences(moved, want) == ["c.nu_fit: baseline 0.2, now 0.2005"]
    assert baselines.differences({"c": dict(want["c"], nu_gauge_pbd=0.0)}, want)


def test_the_energy_scale_is_part_of_the_baseline():
    assert "energy_ratio_mean" in baselines.KEYS
    assert all("energy_ratio_mean" in v for v in BASE.values())
    want = {"c": {"energy_ratio_mean": 4.0}}
    assert not baselines.differences({"c": {"energy_ratio_mean": 4.0 * (1 + 5e-4)}}, want)
    assert baselines.differences({"c": {"energy_ratio_mean": 4.0 * (1 + 2e-3)}}, want)
