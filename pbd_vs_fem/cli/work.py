"""The work beneath the computing subcommands (`fem`, `compare`,
`calibrate`, `report`, `reproduce`): the FEM package, the studies and
their outputs, as modules (a command reads its function from them when it
runs).

`common.work` imports this module once the command line is parsed (for
`compare`, once its painter is forked: `cli/compare.py`), so that `cases`,
`run` and every --help start without scikit-fem and the studies."""

from .. import fem
from ..comparisons.outputs import comparison, report, reproduction_command
from ..comparisons.studies import calibration, reproduction

__all__ = ["calibration", "comparison", "fem", "report", "reproduction", "reproduction_command"]
