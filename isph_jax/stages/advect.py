"""Advection of particle paths in a prescribed velocity field (the paper's §5 transport
tests)."""
from __future__ import annotations

from typing import Callable

import jax.numpy as jnp

from ..domain import Domain
from ..state import State
from .chain import Stage


def advect_rk4(*, velocity: Callable, dt: float, domain: Domain,
               t_reverse: float | None = None, name: str = "advect") -> Stage:
    """Classical RK4 for ``dx/dt = s(n) u(x, t)`` on fluid particles; walls stay put.

    ``velocity(x, t)``: (N, d), () -> (N, d).  If ``t_reverse`` is given the field is
    reversed (``s = -1``) for every step that starts at or after ``t_reverse``; the sign
    is taken per step, so no RK4 sub-stage straddles the reversal.  The step start time
    is ``step * dt`` (exact, no accumulated round-off).  Sets ``state.v`` to the field at
    the new positions (used by shifting for ``V_max``).
    """

    def apply(state: State, carry, links):
        t0 = state.step * dt
        if t_reverse is None:
            sign = 1.0
        else:
            sign = jnp.where(t0 < t_reverse - 0.5 * dt, 1.0, -1.0)
        fluid = state.fluid[:, None]
        dtype = state.x.dtype

        def u(x, t):
            return jnp.where(fluid, sign * velocity(x, t), 0.0).astype(dtype)

        x0 = state.x
        k1 = u(x0, t0)
        k2 = u(domain.shift(x0, 0.5 * dt * k1), t0 + 0.5 * dt)
        k3 = u(domain.shift(x0, 0.5 * dt * k2), t0 + 0.5 * dt)
        k4 = u(domain.shift(x0, dt * k3), t0 + dt)
        x1 = domain.shift(x0, dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4))
        return state.replace(x=x1, v=u(x1, t0 + dt)), carry

    return Stage(name=name, apply=apply)
