"""The documented example runs and gives the numbers the guide quotes."""

import json
from pathlib import Path

import pytest

from pbd_vs_fem.cli import main

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "notched_strip.toml"


def test_guide_example_compares_as_documented(tmp_path, monkeypatch):
    from functools import partial

    from pbd_vs_fem.comparisons.outputs import comparison

    # the guide's numbers, not its figures (`compare`'s figures have their
    # own tests in tests/comparisons/test_cli.py)
    monkeypatch.setattr(comparison, "write_comparison", partial(comparison.write_comparison, figures=False))
    monkeypatch.setenv("PBD_VS_FEM_PAINTERS", "0")  # no figures at all: none drawn by painters either
    out = tmp_path / "cmp"
    assert main(["compare", str(EXAMPLE), "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    # exact: the barycentre u_y is harmonic with zero clamp data
    assert m["nu_gauge_pbd"] == 0.0
    # the guide's table (FEM mesh and PBD equilibrium are deterministic;
    # 1e-2 relative leaves room for the direct solvers' round-off only
    # many times over)
    assert m["error_rms"] == pytest.approx(0.174, rel=1e-2)
    # nu_fit is not converged in h at h = 0.8 (Triangle -0.301, gmsh -0.286;
    # at h = 0.4: -0.267 and -0.262): 0.01 bounds round-off, not the mesher
    assert m["nu_fit"] == pytest.approx(-0.30, abs=0.01)
    assert m["error_rms_at_fit"] == pytest.approx(0.167, rel=1e-2)
    # the guide's split: almost all of it is model form, not lattice
    assert m["error_rms_lattice"] == pytest.approx(0.0149, rel=1e-2)
    assert m["error_rms_model"] == pytest.approx(0.162, rel=1e-2)
    # and the guide's table quotes what the command prints, digit for digit
    guide = (EXAMPLE.parents[1] / "guide.md").read_text()
    quoted = {
        "error_rms": "error RMS / d (FEM at ν = 0.3)", "nu_gauge_fem": "ν_gauge FEM", "nu_fit": "ν_fit",
        "error_rms_at_fit": "error RMS at ν_fit / d",
        "error_rms_lattice": "lattice error RMS / d (PBD vs its continuum limit)",
        "error_rms_model": "model-form error RMS / d (continuum limit vs FEM at ν_fit)",
    }
    for key, label in quoted.items():
        row = next(line for line in guide.splitlines() if line.startswith(f"| {label} |"))
        shown = row.split("|")[2].split()[0].replace("−", "-")
        assert shown == comparison.format_value(m[key]), (key, shown)
