"""Studies: compare, calibration, refinement, reproduction."""
