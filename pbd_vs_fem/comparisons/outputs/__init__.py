"""Outputs: the comparison's files and figures, the report, the published
numbers and the regression baselines."""
