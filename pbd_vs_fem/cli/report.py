"""`pbd-vs-fem report`: the calibration report, HTML and Markdown."""

from __future__ import annotations

from pathlib import Path

from ..io import claim_output, progress_wanted
from .common import KEPT_ON_INTERRUPT, describe, load_case, out_dir, work

def check_calibration(directory: Path) -> None:
    """Refuse, before any work, a --calibration directory whose
    calibration.csv is not a table `calibrate` wrote (missing, unreadable,
    not text, another header), naming the file."""
    path = Path(directory) / "calibration.csv"
    accepted = "accepted: a directory written by `pbd-vs-fem calibrate`"
    try:
        with open(path, encoding="utf-8") as f:
            header = f.readline()
    except FileNotFoundError:
        raise ValueError(f"--calibration {directory}: no calibration table at {path}; {accepted}") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"--calibration {directory}: {path} is not a calibration table (not UTF-8 text, "
                         f"byte {e.start}); {accepted}") from None
    except OSError as e:
        raise ValueError(f"--calibration {directory}: cannot read {path} ({(e.strerror or str(e)).lower()}); "
                         f"{accepted}") from None
    if "lattice" not in [c.strip() for c in header.split(",")]:  # the column every calibration table has
        raise ValueError(f"--calibration {directory}: {path} is not a calibration table (no 'lattice' column in "
                         f"its first line, {header[:60].rstrip()!r}); {accepted}")


def add_parser(sub) -> None:
    e = sub.add_parser("report", help="write the calibration report (HTML and Markdown)", **describe(
        "Write the calibration report: the calibration sweep (see `calibrate --help` for its duration; "
        "--calibration reuses a table), every catalogue case against FEM, the neo-Hookean comparison (minutes) "
        "and a 100 000-step relaxation. Expect the sweep's time plus several minutes; --quick takes under a "
        "minute.",
        "pbd-vs-fem report --out out/report --calibration out/calibration",
        "DIR/report.html, report.md   the report, its figures under DIR/figures\n"
        "DIR/calibration/             the sweep's table (unless --calibration)\n"
        "DIR/cases/CASE/              each case's comparison, as `compare` writes it\n"
        "DIR/reproduction/            the paper's claims under each reading\n" + KEPT_ON_INTERRUPT))
    e.add_argument("--out", required=True, type=out_dir, metavar="DIR", help="output directory")
    e.add_argument("--quick", action="store_true", help="a small report (tiny sweep, few cases, figures as PNG only)")
    e.add_argument("--calibration", type=Path, metavar="DIR", help="reuse the calibration.csv in this directory")
    e.add_argument("--case", action="append", metavar="CASE", dest="cases",
                   help="compare this case (catalogue name or .toml file) in the report; repeat for more "
                        "(default: the whole catalogue)")
    e.set_defaults(func=command)


def command(args) -> int:
    report_cli = work().report.report_cli
    if args.calibration is not None:
        check_calibration(args.calibration)
    cases = [load_case(c, compares=True) for c in args.cases] if args.cases else None
    with claim_output(args.out):  # the lock before the work
        print(report_cli(args.out, quick=args.quick, calibration_dir=args.calibration, cases=cases,
                         progress=progress_wanted()))
    return 0
