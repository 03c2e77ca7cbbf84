"""The `pbd-vs-fem` command: the parser of every subcommand, and `main`,
where every error becomes one line and an exit status (0 success, 2 bad
input or a failure it names, 130 Ctrl-C, 143 SIGTERM)."""

from __future__ import annotations

import os
import signal
import sys
import threading

from .. import __version__
from ..io import describe_os_error, progress_to_stderr
from ..pbd.memory import format_bytes, memory_limit
from . import calibrate, cases, compare, fem, report, reproduce, run
from .common import Parser

SUBCOMMANDS = (cases, run, fem, compare, calibrate, report, reproduce)

DESCRIPTION = """\
A testbed that sets a lattice position-based-dynamics (PBD) model of 2D
solids, as the paper describes it, beside finite-element elasticity
(scikit-fem) on the same shapes under the same imposed displacements, and
measures how far apart they are and which continuum the lattice behaves
like."""

EXAMPLES = """\
examples:
  pbd-vs-fem cases                                  list the catalogue
  pbd-vs-fem compare astm_square --out out/astm     the main job: PBD against FEM
  pbd-vs-fem run shear_square --out out/shear       the PBD model alone
  pbd-vs-fem cases --show astm_square > mine.toml   a case file to edit

`pbd-vs-fem COMMAND --help` says what each command writes."""


def build_parser() -> Parser:
    p = Parser(prog="pbd-vs-fem", description=DESCRIPTION, epilog=EXAMPLES)
    p.add_argument("--version", action="version", version=f"pbd-vs-fem {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    for module in SUBCOMMANDS:
        module.add_parser(sub)
    return p


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is: finished work kept, one line, no traceback."""


def _terminate(signum, frame):
    raise Terminated("terminated")


def _error(lines) -> int:
    if sys.stderr is not None:
        for line in lines:
            print(f"pbd-vs-fem: error: {line}", file=sys.stderr)
    return 2


def _silence_stdout() -> None:
    """Send what is left of standard output to nowhere (a reader that has
    gone, a full device): the exit must not fail on it again."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):  # no file descriptor of its own (captured)
        pass


#: How an error of standard output is named (`_NamedStdout`).
STDOUT = "standard output"


class _NamedStdout:
    """Standard output whose write errors name it: a full device says
    'cannot write standard output', not a bare errno."""

    def __init__(self, stream):
        self._stream = stream

    def _named(self, call, *a):
        try:
            return call(*a)
        except OSError as e:
            raise OSError(e.errno, e.strerror, STDOUT) from None  # OSError(EPIPE) stays a BrokenPipeError

    def write(self, s):
        return self._named(self._stream.write, s)

    def flush(self):
        return self._named(self._stream.flush)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _out_of_memory(args) -> str:
    limit, source = memory_limit(getattr(args, "max_memory", None))
    return (f"out of memory: the command needed more than the machine could give (the guard's limit was "
            f"{format_bytes(limit)}, from {source}); accepted: a smaller case, fewer saved steps (--every) "
            "or a --max-memory within the memory this machine has")


def main(argv=None) -> int:
    """Run the command line; return the exit status."""
    if sys.stdout is None:  # started with standard output closed
        return _error(["standard output is closed; accepted: a terminal, a file or a pipe (e.g. > listing.txt)"])
    parser = build_parser()
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
    args = None
    stdout, sys.stdout = sys.stdout, _NamedStdout(sys.stdout)
    try:
        args = parser.parse_args(argv)
        with progress_to_stderr():
            status = args.func(args)
        sys.stdout.flush()  # a full device is said here, not after the exit
        return status
    except SystemExit as e:  # --help, --version
        return int(e.code or 0)
    except BrokenPipeError:  # output piped into e.g. `head`, which has closed
        _silence_stdout()
        return 0
    except MemoryError:
        return _error([_out_of_memory(args)])
    except (ValueError, OSError) as e:
        if isinstance(e, OSError) and e.filename == STDOUT:
            _silence_stdout()
            e = describe_os_error(e).replace("choose another --out", "send the output elsewhere")
        elif isinstance(e, OSError):
            e = describe_os_error(e, verb=None)
        return _error(str(e).splitlines() or [type(e).__name__])
    except KeyboardInterrupt as e:
        if sys.stderr is not None:  # and where what was done is kept (`io.output_directory`)
            kept = getattr(e, "kept", None)
            print(f"pbd-vs-fem: {str(e) or 'interrupted'}" + (f"; {kept}" if kept else ""), file=sys.stderr)
        return 143 if isinstance(e, Terminated) else 130
    finally:
        sys.stdout = stdout
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def console(argv=None):
    """The `pbd-vs-fem` command: `main`'s status is the process's."""
    sys.exit(main(argv))
