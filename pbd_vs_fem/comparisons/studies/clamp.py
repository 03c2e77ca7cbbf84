"""Where the FEM clamp line should lie: the study behind `continuum.CLAMP`
(docs/model.md, "Where the FEM clamp line lies"; `benchmarks/clamp_study.py`)."""

from __future__ import annotations

import dataclasses

from ..measures.continuum import CLAMPS
from .compare import compare_case


def clamp_study(cases, clamps=CLAMPS, spacings=(1.0,), progress=None) -> list[dict]:
    """Where the FEM clamp line should lie: for each case, lattice spacing
    and convention, the comparison's ν_fit, the error left at it, and its
    split into lattice and model-form error (linear FEM, the case's mesh)."""
    rows = []
    for case in cases:
        for a in spacings:
            c = case if a == case.lattice.a else dataclasses.replace(case, lattice=dataclasses.replace(case.lattice, a=a))
            for cl in clamps:
                m = compare_case(c, clamp=cl, lag=False).metrics
                row = {"case": case.name, "a": a, "clamp": cl, "nu_fit": m["nu_fit"],
                       "error_rms_at_fit": m["error_rms_at_fit"], "error_rms_lattice": m["error_rms_lattice"],
                       "error_rms_model": m["error_rms_model"], "nu_gauge_pbd": m["nu_gauge_pbd"]}
                rows.append(row)
                if progress:
                    progress(row)
    return rows
