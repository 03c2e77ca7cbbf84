"""The `pbd-vs-fem` command line, on top of everything else.

Thin by design, as meshio's: one module per subcommand (`cases`, `run`,
`fem`, `compare`, `calibrate`, `report`, `reproduce`), each with its
parser and its `command`; `common` holds the argument types, the case
resolution and the FEM options; `command` holds `main(argv=None)`, the
only place errors become exit statuses (0 on success, 2 on bad input:
one line per problem, no traceback, nothing half-written in the output
directory).
"""

from .command import build_parser, console, main

__all__ = ["build_parser", "console", "main"]
