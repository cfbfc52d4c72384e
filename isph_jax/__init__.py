"""isph-jax: a differentiable, vectorised Incompressible SPH engine in JAX."""
__version__ = "0.1.0"
