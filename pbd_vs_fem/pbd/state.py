"""The evolving state of a run, held by its caller: the configuration
after a step (`State`), the bonds a step reads and breaks (`Bonds`), and
the saved steps of a run (`Trajectory`). Plain arrays: `engine.Engine`
maps a state to the next, `relaxation.run` keeps the trajectory."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import PBDModel


@dataclass(frozen=True, eq=False)
class State:
    """The configuration after step `t`.

    Attributes
    ----------
    t : int, the step number (0: the reference configuration)
    positions : (N, 2) site positions
    broken : (nnz,) bool, the broken bonds (all False without fracture)
    break_step : (nnz,) int32, the step each bond broke at (-1: intact), or
        None where not known (a run from this state then counts its broken
        bonds as broken at step 0)
    """

    t: int
    positions: np.ndarray
    broken: np.ndarray
    break_step: np.ndarray | None = None


def initial_state(model: PBDModel) -> State:
    """The reference configuration at step 0."""
    return State(0, model.reference.copy(), np.zeros(model.neighbours.nnz, dtype=bool))


@dataclass(frozen=True, eq=False)
class Bonds:
    """The bonds of a run as it goes, held by its caller: what
    `Engine.advance` reads and writes besides the displacements (the bonds
    a step breaks are set in place, for good). Only the steps write it: an
    engine knows the broken set by the object (a set changed by hand is a
    new `Bonds`, e.g. `Bonds.of` a `State`).

    Attributes
    ----------
    broken : (nnz,) bool, the broken bonds
    break_step : (nnz,) int32, the step each bond broke at (-1: intact; 0:
        broken before the first step known), or None where no bond can
        break (a case without fracture)
    """

    broken: np.ndarray
    break_step: np.ndarray | None = None

    @classmethod
    def of(cls, model: PBDModel, state: State | None = None) -> "Bonds":
        """The bonds of `state` (default: all intact), as new arrays (a run
        writes into them, never into the state's)."""
        nnz = model.neighbours.nnz
        broken = np.zeros(nnz, dtype=bool) if state is None else np.array(state.broken, dtype=bool)
        if broken.shape != (nnz,):
            raise ValueError(f"broken must have shape ({nnz},) (one flag per bond), got {broken.shape}")
        if model.case.fracture is None:
            return cls(broken)
        if state is not None and state.break_step is not None:
            steps = np.array(state.break_step, dtype=np.int32)
            if steps.shape != (nnz,):
                raise ValueError(f"break_step must have shape ({nnz},) (one step per bond), got {steps.shape}")
        else:
            steps = np.where(broken, 0, -1).astype(np.int32)
        return cls(broken, steps)

    def steps(self) -> np.ndarray:
        """(nnz,) int32, the step each bond broke at; where none is held (no
        bond can break), a new array: 0 at the broken bonds, -1 elsewhere."""
        if self.break_step is not None:
            return self.break_step
        return np.where(self.broken, 0, -1).astype(np.int32)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """The saved steps of a run.

    Attributes
    ----------
    steps : (S,) int, the saved step numbers (0 first, the last step last)
    positions : (S, N, 2)
    pe1, pe2 : (S, N) pseudo-energies at those steps
    broken : (S,) int, number of broken bonds (unordered pairs) at each
    seconds : float, wall time of the stepping
    state : the final `State` (its positions are a view of the last row of `positions`)
    converged : whether the run stopped on a tolerance (max PE2 or the
        distance to the fixed point, `relaxation`)
    break_step : (nnz,) int, the step each bond broke at (-1: intact), or None
    relaxation : how the run relaxed and what its stop measured
        (`chebyshev.Relaxer.report`), or None
    """

    steps: np.ndarray
    positions: np.ndarray
    pe1: np.ndarray
    pe2: np.ndarray
    broken: np.ndarray
    seconds: float
    state: State
    converged: bool = False
    break_step: np.ndarray | None = None
    relaxation: dict | None = None

    def broken_at(self, step: int) -> np.ndarray:
        """Bonds (nnz,) broken by the end of `step` (bonds break for good)."""
        if self.break_step is None:
            raise ValueError("this trajectory holds no break steps")
        return (self.break_step >= 0) & (self.break_step <= int(step))
