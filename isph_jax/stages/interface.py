"""Two-phase material stage: per-particle density and viscosity from the phase
``sign(Phi)`` (paper §5).  Runs after the Φ correction so a particle that the
correction moved across the interface takes the other fluid's properties."""
from __future__ import annotations

import jax.numpy as jnp

from ..state import State
from .chain import Stage, remakeable


@remakeable
def assign_materials(*, rho: tuple, mu: tuple, name: str = "materials") -> Stage:
    """``rho_i, mu_i = (rho[0], mu[0])`` where ``Phi_i < 0`` (phase 1), else index 1.
    Wall particles keep their phase from their (fixed) Φ as well."""

    def apply(s: State, carry, links):
        one = s.phi < 0
        dt = s.x.dtype
        return s.replace(rho=jnp.where(one, rho[0], rho[1]).astype(dt),
                         mu=jnp.where(one, mu[0], mu[1]).astype(dt)), carry

    return Stage(name=name, apply=apply)
