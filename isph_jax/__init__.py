"""isph-jax: a differentiable, vectorised Incompressible SPH engine in JAX."""
__version__ = "0.1.0"

from .api import build_scene, run_scene  # noqa: E402
from .run import SimulationError, simulate  # noqa: E402

__all__ = ["run_scene", "build_scene", "simulate", "SimulationError", "__version__"]
