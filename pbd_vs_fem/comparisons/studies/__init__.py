"""Studies: one case solved by both engines and compared (`compare`), the
calibration sweep, the refinement, relaxation, cost and clamp studies."""
