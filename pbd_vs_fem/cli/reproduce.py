"""`pbd-vs-fem reproduce`: the catalogue under each reading of the paper, its claims tabulated."""

from __future__ import annotations

from .common import KEPT_ON_INTERRUPT, describe, out_dir, positive_int, work
from ..io import output_directory, progress_wanted

_QUOTING = ("A reading is a name or a key=value,... set; names with spaces are quoted:\n"
            "  pbd-vs-fem reproduce --out out/r --readings default 'frame static' frame.rule=static")


def reading_names() -> str:
    """The help's list of readings (the reproduction study's `READINGS`)."""
    return "readings:\n" + "\n".join(f"  {name!r:<40} {', '.join(f'{k}={v}' for k, v in d.items()) or '(the spec)'}"
                                     for name, d in work().reproduction.READINGS.items()) + "\n\n" + _QUOTING


def add_parser(sub) -> None:
    kw = describe(
        "Run the catalogue under each reading of the paper (a hypothesis about the paper's tool where its text "
        "can be read more than one way), evaluate each claim of its figures as a measure and a condition, and "
        "tabulate which readings reproduce which claims. The output directory is written whole, as `run` "
        "writes its own: an interrupted run leaves the earlier output as it was.",
        "pbd-vs-fem reproduce --out out/reproduction --quick",
        "DIR/reproduction.csv    one row per claim and reading (case, reading, figure, claim, measure, value, "
        "verdict),\n                        one per condition (condition, holds, premise, unstated)\n"
        "DIR/reproduction.md, reproduction.html   the verdict matrix\n"
        "DIR/thumbs/             a thumbnail per case and reading\n" + KEPT_ON_INTERRUPT)
    epilog = kw.pop("epilog")
    q = sub.add_parser("reproduce", help="run the catalogue under each reading of the paper and tabulate its claims",
                       **kw)
    q.epilog_source = lambda: reading_names() + "\n\n" + epilog
    q.add_argument("--out", required=True, type=out_dir, metavar="DIR", help="output directory")
    q.add_argument("--quick", action="store_true", help="the shear and tensile cases only, no ASTM pair search")
    q.add_argument("--readings", nargs="+", metavar="READING",
                   help="reading names (default: all; listed below, quoted where they hold a space) or "
                        "key=value,... sets, e.g. frame.rule=static")
    q.add_argument("--jobs", type=positive_int("--jobs"), help="worker processes (default: all cores)")
    q.add_argument("--scheduler", metavar="ADDRESS", help="run the matrix on a Dask distributed cluster at ADDRESS")
    q.set_defaults(func=command)


def command(args) -> int:
    study = work().reproduction_command
    readings = [study.parse_reading(r) for r in args.readings] if args.readings else None  # before any work
    with output_directory(args.out) as tmp:  # locked, staged and marked as run, compare and report are
        text = study.reproduce_cli(tmp, quick=args.quick, readings=readings, jobs=args.jobs,
                                   scheduler=args.scheduler, progress=progress_wanted())
    print(text.replace(str(tmp), str(args.out)))
    return 0
