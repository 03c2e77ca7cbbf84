"""`pbd-vs-fem calibrate`: lattice x neighbourhood x rule x load swept into a table."""

from __future__ import annotations

from ..io import progress_wanted, resumable_directory
from .common import describe, load_case, out_dir, positive_int, work


def add_parser(sub) -> None:
    k = sub.add_parser("calibrate", help="sweep lattice x neighbourhood x rule x load into a calibration table",
                       **describe(
        "Sweep lattice x neighbourhood x rule x load into a calibration table: for each configuration the "
        "effective stiffness (C11, C22, C12, C66, C16, C26), the bulk Poisson ratio, nu_fit and how far the rule "
        "is from any isotropic continuum. Expected duration: one to a few minutes -- the full sweep "
        "(108 configurations x 3 loads, stencil columns, roller grips at 0/30/45/90 degrees at a and a/2, rigid "
        "rotation and nu_fit at a/2 included) took 80 s with two worker processes on an otherwise idle 2-core "
        "machine, 326 s on one shared with other work (load average 5 to 8.5); --quick (4 configurations on a "
        "12 x 12 specimen) takes seconds. Interrupted (Ctrl-C, SIGTERM), it keeps the finished rows, marks the "
        "directory partial (PARTIAL.txt) and the same command resumes.",
        "pbd-vs-fem calibrate --out out/calibration --quick",
        "DIR/calibration.csv   one row per configuration and load\n"
        "DIR/calibration.md    the same table for reading"))
    k.add_argument("--out", required=True, type=out_dir, metavar="DIR", help="output directory")
    k.add_argument("--quick", action="store_true", help="a tiny sweep (for trying the command)")
    k.add_argument("--case", help="specimen to calibrate on: a catalogue name or .toml file (default: the standard specimen)")
    k.add_argument("--jobs", type=positive_int("--jobs"), help="worker processes (default: all cores)")
    k.add_argument("--scheduler", metavar="ADDRESS", help="run the sweep on a Dask distributed cluster at ADDRESS")
    k.set_defaults(func=command)


def command(args) -> int:
    calibrate_cli = work().calibration.calibrate_cli
    base = load_case(args.case, compares=True) if args.case else None
    with resumable_directory(args.out):  # the lock before the work; an interrupt marks the table partial
        print(calibrate_cli(args.out, quick=args.quick, base_case=base, jobs=args.jobs, scheduler=args.scheduler,
                            progress=progress_wanted()))
    return 0
