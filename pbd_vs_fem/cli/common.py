"""What the subcommands share: the parser, the argument types, the case
resolution (schema and site checks, every mistake at once) and the FEM
options."""

from __future__ import annotations

import argparse
import math
import textwrap
from pathlib import Path

from ..case import FEM_MODELS, PLANES
from ..casefile import CaseFileError, is_case_file, resolve_case
from ..catalogue import CASES
from ..pbd.memory import check_run_memory, parse_bytes
from ..pbd.model import site_errors


class UsageError(ValueError):
    """Bad command-line input."""


def work():
    """The module of what the computing subcommands call (`cli/work.py`:
    the FEM package, the studies, their outputs), imported on a command's
    first call: `cases`, `run` and every --help start without it (0.19 s of
    CPU of 0.74, measured)."""
    from . import work  # lazy: scikit-fem and the studies, 0.19 s of CPU at start-up, only for the commands that use them

    return work


class Parser(argparse.ArgumentParser):
    """One line and status 2 on bad input, no usage dump; descriptions and
    examples kept as written. `epilog_source`, where set, makes the epilog
    when help is shown (a list that costs an import to make)."""

    epilog_source = None

    def __init__(self, *args, **kw):
        kw.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kw)

    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")

    def format_help(self):
        if self.epilog_source is not None:
            self.epilog = self.epilog_source()
        return super().format_help()


#: What the help of a command writing a whole directory says of an interrupt
#: (`io.output_directory`).
KEPT_ON_INTERRUPT = ("Interrupted (Ctrl-C, SIGTERM), it keeps what it had written: in DIR, or beside it in\n"
                     "DIR.partial where DIR holds a finished output, which stays as it was (marked PARTIAL.txt).")


def describe(what: str, example: str, writes: str | None = None) -> dict:
    """The `description` and `epilog` of a subcommand: what it does, the
    files it writes, an example."""
    text = textwrap.fill(what, 79)
    if writes:
        text += "\n\nwrites:\n" + textwrap.indent(writes.strip("\n"), "  ")
    return {"description": text, "epilog": "example:\n  " + example}


# ---------------------------------------------------------- argument types ---
def _checked(name, convert, ok, accepted: str):
    """An argparse type: `convert` the text, then refuse a value not `ok`,
    saying `name` must be `accepted`."""
    def conv(s):
        try:
            v = convert(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be {accepted}, got {s!r}") from None
        if not ok(v):
            raise argparse.ArgumentTypeError(f"{name} must be {accepted}, got {v}")
        return v

    return conv


def positive_int(name):
    return _checked(name, int, lambda v: v >= 1, "an integer >= 1")


def nonneg_int(name):
    return _checked(name, int, lambda v: v >= 0, "an integer >= 0")


def positive_float(name):
    return _checked(name, float, lambda v: v > 0 and math.isfinite(v), "a number > 0")


#: The Poisson ratios a 2D isotropic material accepts, by plane (`PLANES`):
#: plane stress in (-1, 1), plane strain in (-1, 0.5) (docs/model.md), as
#: `FEMSettings` checks them.
NU_RANGE = {"stress": (-1.0, 1.0), "strain": (-1.0, 0.5)}


def nu(s):
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--nu must be a number in (-1, 1), got {s!r}") from None
    lo, hi = NU_RANGE["stress"]
    if not lo < v < hi:
        raise argparse.ArgumentTypeError(f"--nu must be in (-1, 1) (plane stress; (-1, 0.5) with plane strain), got {v}")
    return v


def out_dir(s: str) -> Path:
    if not s.strip():
        raise argparse.ArgumentTypeError("--out must name a directory, got ''")
    return Path(s)


def memory(s: str) -> int:
    try:
        v = parse_bytes(s)
    except (ValueError, OverflowError):
        v = None
    if v is None or not math.isfinite(v) or v >= 1 << 62:
        raise argparse.ArgumentTypeError(f"--max-memory must be a size such as 512M, 8G or 1T (below 4 EB), got {s!r}")
    return v


# ---------------------------------------------------------------- the case ---
def is_catalogue_name(spec: str) -> bool:
    """A catalogue case, named: run as the paper ran it (its Poisson K may
    fold the body, which the summary notes); a case file is the user's."""
    return spec in CASES and not is_case_file(spec)


def _site_lines(case, source: str, max_memory=None, gauge: bool = False) -> list[tuple[str, str]]:
    """(key, line) of each problem only the lattice sites reveal (the gauge
    section's too with `gauge`, for a command that compares). The memory
    guard comes first: the sites alone may not fit."""
    try:
        check_run_memory(case, max_bytes=max_memory, n_saved=0)  # the model alone, before it is built
    except ValueError as e:
        return [("", f"{source}: {e}")]
    return [(key, f"{source}: {key}: {msg}") for key, msg in site_errors(case, gauge).items()]


def check_sites(case, source: str, max_memory=None, gauge: bool = False) -> None:
    """Refuse a case whose lattice does not fit its shape or leader
    regions (`pbd.model.site_errors`; with `gauge` its gauge section too),
    with `CaseFileError`."""
    lines = _site_lines(case, source, max_memory, gauge)
    if lines:
        raise CaseFileError([line for _, line in lines])


def load_case(spec: str, max_memory=None, compares: bool = False):
    """A catalogue case by name, or a case file read with every mistake
    reported at once: the schema's, and the site checks' on the case as
    read (each table in error at its defaults, `CaseFileError.stand_in`),
    except those under a key already in error; `compares`: the gauge
    section's check too (a command that compares PBD with FEM)."""
    if not is_case_file(spec):
        return resolve_case(spec)
    try:
        case = resolve_case(spec)
    except CaseFileError as e:
        if e.stand_in is None:
            raise
        more = [line for key, line in _site_lines(e.stand_in, spec, max_memory, compares)
                if key and key not in e.keys and key.split(".", 1)[0] not in e.keys]
        raise CaseFileError(e.errors + more) from None
    check_sites(case, spec, max_memory, compares)
    return case


# ------------------------------------------------------------ FEM options ---
def add_fem_options(p) -> None:
    p.add_argument("--model", choices=FEM_MODELS, help="FEM material model (default: the case's)")
    p.add_argument("--nu", type=nu, help="Poisson ratio of the FEM material (default: the case's): in (-1, 1) "
                                         "with plane stress, in (-1, 0.5) with plane strain")
    p.add_argument("--order", type=int, choices=(1, 2), help="FEM element order (default: the case's)")
    p.add_argument("--h", type=positive_float("--h"), help="FEM mesh size in lattice units, at most half the body's "
                                                           "smaller extent (default: the case's)")
    p.add_argument("--plane", choices=PLANES, help="plane stress or plane strain (default: the case's)")


#: Fewer elements than this across the body's smaller extent make the
#: summary of `fem` and `compare` say the mesh is coarse.
COARSE_ELEMENTS = 4


def coarse_mesh_note(case) -> str | None:
    """A note where the case's FEM mesh size puts fewer than
    `COARSE_ELEMENTS` elements across the body (accepted, since the field
    is still defined, but not silently), else None."""
    x0, y0, x1, y1 = case.shape.bounds
    across = min(x1 - x0, y1 - y0)
    if case.fem.h * COARSE_ELEMENTS <= across:
        return None
    return (f"note: h = {case.fem.h:g} puts about {across / case.fem.h:.1f} elements across the body's {across:g}: "
            f"a coarse mesh, whose numbers are far from converged; h <= {across / COARSE_ELEMENTS:g} gives "
            f"{COARSE_ELEMENTS} or more")


def with_fem_options(case, args):
    """The case with the command line's FEM settings (the only place they
    are applied; `FEMSettings` checks them); a ν that the plane refuses is
    named by the flags it came from."""
    plane = args.plane or case.fem.plane
    nu_ = args.nu if args.nu is not None else case.fem.nu
    lo, hi = NU_RANGE[plane]
    if (args.nu is not None or args.plane is not None) and not lo < nu_ < hi:
        came = "--nu" if args.nu is not None else "the case's fem.nu"
        how = "--plane strain" if args.plane is not None else "the case's plane strain"
        raise UsageError(f"{came} = {nu_:g} is outside ({lo:g}, {hi:g}), the range with {how}; "
                         "accepted: a smaller --nu, or --plane stress")
    if args.h is not None:
        x0, y0, x1, y1 = case.shape.bounds
        most = 0.5 * min(x1 - x0, y1 - y0)
        if args.h > most:
            raise UsageError(f"--h = {args.h:g} is more than half the body's smaller extent ({2 * most:g}): a mesh of "
                             f"a few elements across, which resolves no field; accepted: --h up to {most:g}")
    return case.with_fem(**{k: getattr(args, k) for k in ("model", "nu", "order", "h", "plane")})
