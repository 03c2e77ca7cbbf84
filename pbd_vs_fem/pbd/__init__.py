"""The lattice position-based-dynamics engine (numpy + scipy.sparse; numba optional).

`build_model` turns a `Case` into sites and operators, `run` performs the
paper's Jacobi steps, `equilibrium` solves the relaxed state directly, and
`write_run` writes the `pbd.npz` contract, figures and a VTU series.

Modules: `lattice` (the six lattices, neighbour offsets, tie rule), `model`
(body, frame, leaders, Lagrangian neighbours), `rules` (the follower rules
as CSR operators), `fracture`, `energy` (PE1, PE2), `state` (the state a
step maps, the trajectory of a run), `engine` (the operator and the step),
`relaxation` (run), `fixed_point` (equilibrium), `fast` (the optional
compiled paths, numba; the scipy operators stay the reference),
`memory` (bytes a run needs), `output` and `plots`.

Conventions: body sites come first in x-major order (the paper's site
number j is index j - 1), frame sites after them; every lattice has a site
at the origin and rows along x (see `lattice` for each lattice's vectors).
"""

from .energy import pe1, pe2
from .engine import Engine, NumericalError, step
from .fixed_point import equilibrium
from .model import FOLLOWER, FRAME, LEADER, Neighbourhood, PBDModel, build_model
from .output import write_run
from .relaxation import run
from .state import Bonds, State, Trajectory, initial_state

__all__ = [
    "build_model", "PBDModel", "Neighbourhood", "LEADER", "FOLLOWER", "FRAME",
    "State", "Bonds", "Trajectory", "NumericalError", "Engine", "initial_state", "step", "run", "equilibrium",
    "pe1", "pe2", "write_run",
]

