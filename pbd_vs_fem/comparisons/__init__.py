"""The comparison layer: PBD against FEM on the same case.

The only package that sees both engines. `compare_case` compares one case;
`calibration` sweeps lattice x neighbourhood x rule x load into the table
of effective constitutive parameters; `report` writes the HTML and Markdown
report. The `*_cli` functions are what `pbd-vs-fem` calls.
"""

_COMPARE = ("Comparison", "compare_case", "compare_case_cli", "write_comparison")


def __getattr__(name):
    # the comparison's modules load on first use: a figure-drawing process
    # imports `comparisons.plots` without the engines they bring
    if name in _COMPARE:
        from . import compare

        return getattr(compare, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def calibrate_cli(out, *, quick=False, base_case=None, jobs=None, scheduler=None) -> str:
    """`pbd-vs-fem calibrate`; see `calibration.calibrate_cli`."""
    from .calibration import calibrate_cli as _c

    return _c(out, quick=quick, base_case=base_case, jobs=jobs, scheduler=scheduler)


def report_cli(out, *, quick=False, calibration_dir=None, cases=None) -> str:
    """`pbd-vs-fem report`; see `report.report_cli`."""
    from .report import report_cli as _r

    return _r(out, quick=quick, calibration_dir=calibration_dir, cases=cases)


__all__ = ["Comparison", "compare_case", "compare_case_cli", "write_comparison", "calibrate_cli", "report_cli"]
