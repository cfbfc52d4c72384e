"""How a run stops: :class:`SimulationError` and its causes (JAX-free, so the command
line and the run folder can name them without importing the engine)."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .options import ISPH

if TYPE_CHECKING:
    from .state import State

__all__ = ["SimulationError", "NonFiniteError", "BoundError", "SolverError",
           "NeighborListError", "RunInterrupted", "CAUSES", "failure_report", "suggestion"]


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


def suggestion(err: SimulationError, setup) -> str | None:
    """What a failure suggests for ``setup`` (a :class:`~isph_jax.setup.Setup`), where
    something is known: the stable step at the last good state, the CG's options."""
    from .timestep import stable_limit, viscous_nu_max  # a layer below; imports JAX

    case = setup.case
    if err.quantity in ("umax", "x", "v", "p", "phi") and err.state is not None:
        fluid = np.asarray(err.state.fluid)
        vmax = float(np.max(np.linalg.norm(np.asarray(err.state.v)[fluid], axis=1)))
        nu = viscous_nu_max(case)
        dt_max = stable_limit(case, h=setup.kernel.h, u_ref=max(vmax, setup.u_ref))
        vc = isinstance(case.solver, ISPH) and case.solver.velocity_correction
        return (f"the stability limit at the last good state (V_max = {vmax:.3g}"
                + ("" if nu is None else f", nu_max = {nu:.3g}") + f") is dt <= {dt_max:.3g}; "
                f"this run used dt = {setup.dt:.3g}: set a smaller dt (or cfl)"
                + ("; the velocity correction (4.3) narrows the stable steps: "
                   "velocity_correction=false widens them" if vc else ""))
    if err.quantity == "cg_residual":
        return ("the pressure solve stalled: raise cg_maxiter (CG.maxiter), use the two-level "
                "preconditioner, or look for a blow-up (umax in the history) just before")
    if err.quantity == "neighbor_list":
        return ("particles packed far closer than the lattice: a smaller time step, or "
                "shifting (Xu), keeps them apart")
    return None


def failure_report(err: SimulationError, setup, writer, *, checkpoint: str) -> dict:
    """What ``failure.json`` records of a run that stopped: the cause, step, time,
    quantity, particles, the last good step and frame (``writer``'s, if any), the
    checkpoint's file name (where the state was kept) and a suggestion."""
    return {"status": "interrupted" if isinstance(err, RunInterrupted) else "failed",
            "cause": type(err).__name__, "error": str(err), "step": err.step,
            "time": err.time, "quantity": err.quantity, "value": err.value,
            "particles": err.particles, "positions": err.positions,
            "last_good_step": None if err.state is None else int(err.state.step),
            "last_good_frame": None if writer is None or not writer.steps else writer.steps[-1],
            "checkpoint": checkpoint if err.state is not None else None,
            "suggestion": suggestion(err, setup)}
