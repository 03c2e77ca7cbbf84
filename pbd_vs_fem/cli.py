"""The `pbd-vs-fem` command line.

Thin by design: one function per subcommand, all work done by the library.
Exit status 0 on success, 2 on bad input (one line per problem, no
traceback, nothing half-written in the output directory).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import re
import sys
from pathlib import Path

from . import __version__


class UsageError(ValueError):
    """Bad command-line input."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, status 2, no usage dump
        raise UsageError(f"{self.prog}: {message}")


def _positive_int(name):
    def conv(s):
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= 1, got {s!r}") from None
        if v < 1:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= 1, got {v}")
        return v

    return conv


def _nonneg_int(name):
    def conv(s):
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= 0, got {s!r}") from None
        if v < 0:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= 0, got {v}")
        return v

    return conv


def _nu(s):
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--nu must be a number in (-1, 1), got {s!r}") from None
    if not -1 < v < 1:
        raise argparse.ArgumentTypeError(f"--nu must be in (-1, 1), got {v}")
    return v


def _positive_float(name):
    def conv(s):
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number > 0, got {s!r}") from None
        if not (v > 0 and math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"{name} must be a number > 0, got {v}")
        return v

    return conv


def _out_dir(s: str) -> Path:
    if not s.strip():
        raise argparse.ArgumentTypeError("--out must name a directory, got ''")
    return Path(s)


def _memory(s: str) -> int:
    from .pbd.memory import parse_bytes

    try:
        return parse_bytes(s)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"--max-memory: {e}") from None


_ALLOW_INVERSION = ("run a case file's Poisson K at or beyond the case's inversion bound (the K at which its relaxed "
                    "state turns a lattice triangle inside out; refused by default, docs/model.md); a catalogue "
                    "case named runs as the paper ran it, with a note")


def _is_catalogue_name(spec: str) -> bool:
    """A catalogue case, named: run as the paper ran it (its Poisson K may
    fold the body, which the summary notes); a case file is the user's."""
    from .catalogue import CASES

    return spec in CASES and not (spec.endswith(".toml") or Path(spec).is_file())


def _load(spec: str, max_memory=None):
    from .casefile import resolve_case

    return resolve_case(spec, max_memory=max_memory)


@contextlib.contextmanager
def _fem_trouble(case):
    """An FEM solve that cannot reach the load is an error naming the case,
    how far it got and what to change -- not a traceback."""
    from .fem import LoadError

    try:
        yield
    except LoadError as e:
        raise ValueError(
            f"case {case.name!r}: {e}; accepted: a smaller leader displacement, a finer mesh (--h) "
            "or --model linear"
        ) from None


def _fem_options(p):
    p.add_argument("--model", choices=("linear", "neo-hookean"), help="FEM material model (default: the case's)")
    p.add_argument("--nu", type=_nu, help="Poisson ratio of the FEM material, in (-1, 1) (default: the case's)")
    p.add_argument("--order", type=int, choices=(1, 2), help="FEM element order (default: the case's)")
    p.add_argument("--h", type=_positive_float("--h"), help="FEM mesh size in lattice units (default: the case's)")
    p.add_argument("--plane", choices=("stress", "strain"), help="plane stress or plane strain (default: the case's)")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="pbd-vs-fem", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"pbd-vs-fem {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    c = sub.add_parser("cases", help="list the catalogue's cases, or print one as a TOML case file")
    c.add_argument("--show", metavar="NAME", help="print the case NAME as TOML")
    c.set_defaults(func=cmd_cases)

    r = sub.add_parser("run", help="run the PBD model of a case")
    r.add_argument("case", help="a catalogue name or a .toml case file")
    r.add_argument("--out", required=True, type=_out_dir, help="output directory")
    r.add_argument("--every", type=_positive_int("--every"),
                   help="save every K-th step, beside step 0, the figure's steps and the last "
                        "(default: about 250 saved steps, K = ceil(steps / 250)); not with --equilibrium")
    r.add_argument("--steps", type=_nonneg_int("--steps"), help="number of steps (default: the case's)")
    r.add_argument("--equilibrium", action="store_true", help="solve the relaxed state directly instead of stepping")
    r.add_argument("--no-figures", action="store_true", help="write pbd.npz and the VTU series only")
    r.add_argument("--max-memory", type=_memory, metavar="SIZE",
                   help="refuse a run estimated to need more memory than SIZE, e.g. 8G (default: half the memory "
                        "available, or $PBD_VS_FEM_MAX_MEMORY)")
    r.add_argument("--allow-inversion", action="store_true", help=_ALLOW_INVERSION)
    r.set_defaults(func=cmd_run)

    f = sub.add_parser("fem", help="solve a case with finite elements")
    f.add_argument("case", help="a catalogue name or a .toml case file")
    f.add_argument("--out", required=True, type=_out_dir, help="output directory")
    _fem_options(f)
    f.set_defaults(func=cmd_fem)

    m = sub.add_parser("compare", help="compare the PBD model of a case with FEM")
    m.add_argument("case", help="a catalogue name or a .toml case file")
    m.add_argument("--out", type=_out_dir, help="output directory (default: out/CASE)")
    _fem_options(m)
    m.add_argument("--allow-inversion", action="store_true", help=_ALLOW_INVERSION)
    m.set_defaults(func=cmd_compare)

    k = sub.add_parser(
        "calibrate", help="sweep lattice x neighbourhood x rule x load into a calibration table",
        description="Sweep lattice x neighbourhood x rule x load into calibration.csv and calibration.md. "
                    "Expected duration: one to a few minutes -- the full sweep (108 configurations x 3 loads, "
                    "stencil columns, roller grips at 0/30/45/90 degrees at a and a/2, rigid rotation and nu_fit "
                    "at a/2 included) took 80 s with two worker processes on an otherwise idle 2-core machine, "
                    "326 s on one shared with other work (load average 5 to 8.5); --quick (4 "
                    "configurations on a 12 x 12 specimen) takes seconds. Interrupted (Ctrl-C, SIGTERM), it keeps "
                    "the finished rows; the same command resumes.")
    k.add_argument("--out", required=True, type=_out_dir, help="output directory")
    k.add_argument("--quick", action="store_true", help="a tiny sweep (for trying the command)")
    k.add_argument("--case", help="specimen to calibrate on: a catalogue name or .toml file (default: the standard specimen)")
    k.add_argument("--jobs", type=_positive_int("--jobs"), help="worker processes (default: all cores)")
    k.add_argument("--scheduler", metavar="ADDRESS", help="run the sweep on a Dask distributed cluster at ADDRESS")
    k.set_defaults(func=cmd_calibrate)

    e = sub.add_parser(
        "report", help="write the calibration report (HTML and Markdown)",
        description="Write report.html and report.md: the calibration sweep (see `calibrate --help` for its "
                    "duration; --calibration reuses a table), every catalogue case against FEM, the neo-Hookean "
                    "comparison (minutes) and a 100 000-step relaxation. Expect the sweep's time plus several "
                    "minutes; --quick takes under a minute.")
    e.add_argument("--out", required=True, type=_out_dir, help="output directory")
    e.add_argument("--quick", action="store_true", help="a small report (tiny sweep, few cases, figures as PNG only)")
    e.add_argument("--calibration", type=Path, help="reuse the calibration.csv in this directory")
    e.add_argument("--case", action="append", metavar="CASE", dest="cases",
                   help="compare this case (catalogue name or .toml file) in the report; repeat for more "
                        "(default: the whole catalogue)")
    e.set_defaults(func=cmd_report)

    q = sub.add_parser("reproduce", help="run the catalogue under each reading of the paper and tabulate its claims")
    q.add_argument("--out", required=True, type=Path, help="output directory")
    q.add_argument("--quick", action="store_true", help="the shear and tensile cases only, no ASTM pair search")
    q.add_argument("--readings", nargs="+", metavar="READING",
                   help="reading names (default: all) or key=value,... sets, e.g. frame.rule=static")
    q.add_argument("--jobs", type=_positive_int("--jobs"), help="worker processes (default: all cores)")
    q.set_defaults(func=cmd_reproduce)
    return p


# ----------------------------------------------------------- commands ---
def _first_sentence(text: str) -> str:
    # a sentence ends at ". " -- but not at the "Fig. 2" of a figure number
    s = re.split(r"(?<!\bFig)(?<!\bFigs)\.\s", text, maxsplit=1)[0].strip()
    return s if s.endswith(".") else s + "."


def cmd_cases(args) -> int:
    from .casefile import dumps
    from .catalogue import CASES, get_case

    if args.show:
        sys.stdout.write(dumps(get_case(args.show)))
        return 0
    width = max(map(len, CASES))
    for name, case in CASES.items():
        print(f"{name:<{width}}  {_first_sentence(case.description)}")
    return 0


def cmd_run(args) -> int:
    case = _load(args.case, args.max_memory)
    from .runner import run_case

    summary = run_case(
        case,
        args.out,
        steps=args.steps,
        every=args.every,
        equilibrium=args.equilibrium,
        figures=not args.no_figures,
        max_memory=args.max_memory,
        allow_inversion=args.allow_inversion or _is_catalogue_name(args.case),
    )
    for line in summary:
        print(line)
    return 0


def _with_fem_options(case, args):
    """The case with the command line's FEM settings (the only place they
    are applied; `FEMSettings` checks them)."""
    return case.with_fem(**{k: getattr(args, k) for k in ("model", "nu", "order", "h", "plane")})


def cmd_fem(args) -> int:
    case = _with_fem_options(_load(args.case), args)
    from .fem import cli_run

    with _fem_trouble(case):
        summary = cli_run(case, args.out)
    print(f"{case.name}: {case.fem.model} FEM, {summary['n_dofs']} DOFs, strain energy {summary['strain_energy']:.6g} "
          f"(E = 1), {summary['seconds']:.2f} s")
    for name, force in summary["reactions"].items():
        print(f"  reaction on {name}: ({force[0]:.6g}, {force[1]:.6g})")
    print(f"  wrote {', '.join(str(f) for f in summary['files'])}")
    return 0


def cmd_compare(args) -> int:
    from .fast import painters as _painters

    # first: the painter imports matplotlib and warms up while this process
    # loads the case and compares (pbd_vs_fem/painters.py); numpy, which
    # both need, is imported once, before the fork
    import numpy  # noqa: F401

    painters = _painters.start(warm=("pbd_vs_fem.comparisons.plots",))
    try:
        case = _with_fem_options(_load(args.case), args)
        from .comparisons import compare_case_cli

        out = args.out if args.out is not None else Path("out") / case.name
        with _fem_trouble(case):
            say = None
            if case.fem.model != "linear":  # minutes of Newton solves: say what is happening
                print(f"compare: {case.fem.model} FEM takes one to five minutes; progress on stderr", file=sys.stderr)

                def say(line):
                    print(line, file=sys.stderr, flush=True)
            print(compare_case_cli(case, out, say=say, painters=painters,
                                   allow_inversion=args.allow_inversion or _is_catalogue_name(args.case)))
    except BaseException:
        if painters is not None:
            painters.cancel()
        raise
    return 0


def cmd_calibrate(args) -> int:
    from .comparisons import calibrate_cli

    base = _load(args.case) if args.case else None
    print(calibrate_cli(args.out, quick=args.quick, base_case=base, jobs=args.jobs, scheduler=args.scheduler))
    return 0


def cmd_report(args) -> int:
    cases = [_load(c) for c in args.cases] if args.cases else None
    from .comparisons import report_cli

    print(report_cli(args.out, quick=args.quick, calibration_dir=args.calibration, cases=cases))
    return 0


def cmd_reproduce(args) -> int:
    from .comparisons.reproduction import parse_reading, reproduce_cli

    readings = [parse_reading(r) for r in args.readings] if args.readings else None
    print(reproduce_cli(args.out, quick=args.quick, readings=readings, jobs=args.jobs))
    return 0


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is: finished work kept, one line, no traceback."""


def _terminate(signum, frame):
    raise Terminated("terminated")


def main(argv=None) -> int:
    """Run the command line; return the exit status."""
    import signal
    import threading

    parser = build_parser()
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        args = parser.parse_args(argv)
        return args.func(args)
    except SystemExit as e:  # --help, --version
        return int(e.code or 0)
    except BrokenPipeError:  # output piped into e.g. `head`, which has closed
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (ValueError, OSError) as e:
        if isinstance(e, OSError):
            from .io import describe_os_error

            e = describe_os_error(e, verb=None)
        for line in str(e).splitlines() or [type(e).__name__]:
            print(f"pbd-vs-fem: error: {line}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        print(f"pbd-vs-fem: {e or 'interrupted'}", file=sys.stderr)
        return 143 if isinstance(e, Terminated) else 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def console(argv=None):
    """The `pbd-vs-fem` command: `main`'s status is the process's."""
    sys.exit(main(argv))


if __name__ == "__main__":  # pragma: no cover
    console()
