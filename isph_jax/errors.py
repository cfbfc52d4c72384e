"""How a run stops: :class:`SimulationError` and its causes (JAX-free, so the command
line and the run folder can name them without importing the engine)."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .state import State

__all__ = ["SimulationError", "NonFiniteError", "BoundError", "SolverError",
           "NeighborListError", "RunInterrupted", "CAUSES"]


class SimulationError(RuntimeError):
    """A run went unstable or was stopped.  ``step``: the first bad step; ``quantity``:
    what failed; ``value``: its value there (or None); ``state`` / ``carry``: the last
    good state and the stages' carries (the start of the chunk that failed);
    ``particles``: indices of the particles involved (may be empty); ``positions``: their
    positions at the bad step (or the last good one); ``time``: the bad step's time.
    Subclasses name the cause: :class:`NonFiniteError`, :class:`BoundError`,
    :class:`SolverError`, :class:`NeighborListError`, :class:`RunInterrupted`."""

    def __init__(self, message: str, *, step: int, quantity: str, state: State | None = None,
                 carry=None, value=None, particles=(), positions=(), time=None):
        super().__init__(message)
        self.step = step
        self.quantity = quantity
        self.state = state
        self.carry = carry
        self.value = value
        self.particles = [int(i) for i in particles]
        self.positions = np.asarray(positions, np.float64).tolist()
        self.time = time


class NonFiniteError(SimulationError):
    """A field (positions, velocities, pressure, Φ) became NaN or infinite."""


class BoundError(SimulationError):
    """A case's bound (an ``ok_<quantity>`` observation, e.g. the fluid speed) failed."""


class SolverError(SimulationError):
    """A linear solve failed: its residual stayed far above the tolerance."""


class NeighborListError(SimulationError):
    """The neighbour list overflowed and could not be grown (repeatedly, or no memory)."""


class RunInterrupted(SimulationError):
    """The run was stopped by SIGINT or SIGTERM after finishing its current chunk."""


CAUSES = {"cg_residual": SolverError}  # observed guard -> the error it raises
