"""The calibration patterns are computed from the table's rows."""

import math

from pbd_vs_fem.comparisons.measures.patterns import patterns


def row(lattice, rule, load, nu, err, K=0.0, nb="cn", energy=4.0, aniso=0.0, status="ok"):
    return {"lattice": lattice, "neighbourhood": nb, "rule": rule, "K": K, "load": load, "nu_fit": nu,
            "error_rms_at_fit": err, "nu_gauge_pbd": nu, "energy_scale": energy, "anisotropy_nu": aniso,
            "anisotropy_energy": 0.0, "status": status}


def test_patterns_follow_the_numbers():
    rows = [
        row("square", "barycentre", "tension_x", 0.0, 1e-12),
        row("square", "barycentre", "tension_y", 0.01, 2e-3),
        row("square", "poisson", "tension_x", 0.3, 0.02, K=0.01, aniso=0.3),
        row("square", "poisson", "tension_y", 0.0, 1e-12, K=0.01, aniso=0.3),
        row("square", "barycentre", "shear", 0.99, 0.06, energy=0.001),
        row("hexagonal", "barycentre", "tension_x", math.nan, math.nan, status="failed: singular"),
    ]
    text = "\n".join(patterns(rows))
    assert "rules with ν_fit ≈ 0 in every tension row: barycentre" in text
    assert "rules that reach a positive ν_fit in some tension row: poisson K = 0.01" in text
    assert "1 of 6 rows failed" in text
    assert "smallest error left at ν_fit: 1.00e-12" in text
    assert "Δν = +0.300" in text
    # change the numbers, the sentences change
    rows[1]["nu_fit"] = 0.2
    text2 = "\n".join(patterns(rows))
    assert "rules with ν_fit ≈ 0 in every tension row: none" in text2
    assert "positive ν_fit in some tension row: barycentre, poisson K = 0.01" in text2


def test_each_rules_line_gives_its_range_and_median():
    rows = [row("square", "barycentre", "tension_x", 0.05, 1e-3), row("hexagonal", "barycentre", "tension_x", -0.02, 4e-3),
            row("oblique", "barycentre", "tension_y", 0.2, 2e-2), row("square", "barycentre", "shear", 0.9, 0.5)]
    line = next(s for s in patterns(rows) if s.startswith("barycentre: "))
    assert line == ("barycentre: ν_fit from -0.020 to 0.200 (median 0.050) over 3 tension rows; 1 within ±0.05 of 0, "
                    "1 above +0.05; error left at ν_fit from 1.00e-03 to 2.00e-02 (median 4.00e-03)")
