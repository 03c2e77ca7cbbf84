"""`pbd-vs-fem compare`: a case's PBD model set beside FEM."""

from __future__ import annotations

import sys
from pathlib import Path

from ..fast import painters as fast_painters
from ..io import claim_output, progress_wanted
from .common import (KEPT_ON_INTERRUPT, add_fem_options, coarse_mesh_note, describe, is_catalogue_name, load_case,
                     out_dir, with_fem_options, work)
from .fem import fem_trouble
from .run import ALLOW_INVERSION


def add_parser(sub) -> None:
    m = sub.add_parser("compare", help="compare the PBD model of a case with FEM", **describe(
        "Run a case's PBD model to its relaxed state and the FEM on the same shape under the same leader "
        "displacement, interpolate the FEM field at the PBD sites and print the disagreement (RMS and max "
        "error), the effective Poisson ratio of each (nu_gauge) and the nu that best explains the PBD field "
        "(nu_fit).",
        "pbd-vs-fem compare astm_square --out out/astm",
        "DIR/metrics.json        every number of the table (docs/cli.md lists the keys)\n"
        "DIR/comparison.csv, comparison.md   the table\n"
        "DIR/overlay.png         the PBD sites over the FEM field\n"
        "DIR/error_map.png       |u_pbd - u_fem| at each site\n"
        "DIR/nu_fit_curve.png    the RMS error against the FEM's nu\n"
        "DIR/lag_curve.png       the error along the load history, where the PBD is stepped\n"
        + KEPT_ON_INTERRUPT))
    m.add_argument("case", help="a catalogue name (pbd-vs-fem cases) or a .toml case file")
    m.add_argument("--out", type=out_dir, metavar="DIR", help="output directory (default: out/CASE)")
    add_fem_options(m)
    m.add_argument("--allow-inversion", action="store_true", help=ALLOW_INVERSION)
    m.set_defaults(func=command)


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def command(args) -> int:
    # first: the painter imports matplotlib and warms up while this process
    # loads the case and the comparison modules (`work`: the studies and
    # scikit-fem, 0.19 s of CPU) and compares (pbd_vs_fem/fast/painters.py)
    painters = fast_painters.start(warm=("pbd_vs_fem.comparisons.outputs.plots",))
    try:
        compare_case_cli = work().comparison.compare_case_cli
        case = with_fem_options(load_case(args.case, compares=True), args)
        out = args.out if args.out is not None else Path("out") / case.name
        say = _say if progress_wanted() else None  # each stage, on a terminal
        if case.fem.model != "linear":  # Newton solves with load steps: say what is happening
            print(f"compare: {case.fem.model} FEM solves by Newton with load steps (about twice the linear compare's time); progress on stderr", file=sys.stderr)
            say = _say
        with claim_output(out), fem_trouble(case):  # the lock before the work
            print(compare_case_cli(case, out, say=say, painters=painters,
                                   allow_inversion=args.allow_inversion or is_catalogue_name(args.case)))
        note = coarse_mesh_note(case)
        if note is not None:
            print(note)
    except BaseException:
        if painters is not None:
            painters.cancel()
        raise
    return 0
