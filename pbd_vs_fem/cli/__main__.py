"""``python -m pbd_vs_fem.cli``: the `pbd-vs-fem` command."""

from .command import console

console()
