"""isph-jax: a differentiable, vectorised Incompressible SPH engine in JAX.

A flow is a :class:`Case` (box, phases, fields, solver options); building it gives a
:class:`Setup` (particles, a chain of stages, a time step) that :func:`simulate`,
:func:`run_scene`, :func:`scene_function` and the CLI run.  Registered scenes are cases
too, by name (``run_scene("tgv", nx=50)``).
"""
__version__ = "0.2.0"

from . import sdf  # noqa: E402
from .api import build_scene, run_scene  # noqa: E402
from .case import Box, Case, NoSlip, Phase, Solid, settings, with_settings  # noqa: E402
from .differentiable import (ensemble, fit, neighbor_overflow, rollout,  # noqa: E402
                             scene_function, smoothed_phase_volume)
from .options import (CG, ISPH, Explicit, Implicit, Jacobi, Numerics, Prescribed,  # noqa: E402
                      TaylorPhi, TwoLevel, Xu)
from .params import ParameterError  # noqa: E402
from .run import RunResult, SimulationError, simulate  # noqa: E402
from .setup import Setup, build  # noqa: E402
from .stages import Chain, Stage, chain, named_chain, stage  # noqa: E402
from .state import State  # noqa: E402

__all__ = [
    "__version__", "sdf",
    "Case", "Box", "NoSlip", "Phase", "Solid", "settings", "with_settings",
    "ISPH", "Prescribed", "Xu", "TaylorPhi", "CG", "Jacobi", "TwoLevel", "Explicit",
    "Implicit", "Numerics",
    "Setup", "build", "build_scene", "run_scene", "simulate", "RunResult", "SimulationError",
    "ParameterError", "State", "Stage", "Chain", "chain", "named_chain", "stage",
    "scene_function", "rollout", "ensemble", "fit", "neighbor_overflow",
    "smoothed_phase_volume",
]
