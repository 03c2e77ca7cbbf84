"""The comparison layer: PBD against FEM on the same case.

The only package that sees both engines, in three floors, each importing
only from its own floor or below:

- `measures`: what is measured on one state (the follower field, errors,
  ν_gauge, the ν fit, the energy scale, the lag, the rule's continuum limit
  and stencil) and the one door into both engines (`measures.engines`);
- `studies`: what is solved and swept (`studies.compare.compare_case`, the
  calibration sweep, refinement, relaxation, cost, the clamp study);
- `outputs`: what is written (the comparison's files and figures, the
  report, the published numbers, the baselines).

The command line imports the module of each subcommand itself
(`outputs.comparison.compare_case_cli`, `studies.calibration.calibrate_cli`,
`outputs.report.report_cli`).
"""
