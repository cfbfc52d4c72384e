"""The viscous predictor (3.2), explicit or implicit (SPEC §1 Morris term (2.7)).

Explicit: ``v* = v^n + dt (visc(v^n) + g)``; stable for ``dt <= 0.125 h^2 / nu_max``.
Implicit, the theta method: ``v* - theta dt visc(v*) = v^n + (1 - theta) dt visc(v^n)
+ dt g`` (``theta = 1``: backward Euler, first order; ``theta = 1/2``: Crank–Nicolson,
second order in dt), a symmetric positive definite system once each row is scaled by
the particle mass, solved by a second matrix-free CG.  It lifts the viscous limit,
which at a viscosity ratio of 200 is what makes the two-phase cavity affordable, and
at low Re or high resolution (where ``0.125 h^2 / nu`` falls below ``0.25 h / U``) cuts
the step count; whether the longer step pays depends on the first-order time error of
the rest of the projection step (README: it does not for tgv at Re = 100).
"""
from __future__ import annotations

import jax.numpy as jnp

from ..linalg import solve_spd
from ..operators import ETA2, viscous_morris
from ..state import State


def viscous_predict(*, dt: float, h: float, gravity=None, harmonic: bool = False):
    """Explicit ``v* = v^n + dt (visc(v^n) + g)`` (3.2), Morris term on the pairs of
    ``x*``; ``harmonic`` selects the harmonic viscosity mean (SPEC §1).  Fluid only."""

    def stage(s: State) -> State:
        acc = viscous_morris(s.v, s.pairs, volume=s.volume, rho=s.rho, mu=s.mu, h=h,
                             harmonic=harmonic)
        if gravity is not None:
            acc = acc + jnp.asarray(gravity, dtype=acc.dtype)
        return s.replace(v=jnp.where(s.fluid[:, None], s.v + dt * acc, s.v))

    return stage


def implicit_viscous_predict(*, dt: float, h: float, gravity=None, harmonic: bool = False,
                             theta: float = 1.0, tol: float = 1e-8, maxiter: int = 1000):
    """Theta-method viscous step ``(I - theta dt visc) v* = v^n + (1 - theta) dt visc(v^n)
    + dt g`` on fluid particles (``theta`` in (0, 1]: 1 backward Euler, 1/2 Crank–Nicolson).

    With ``k_ij = -V_j mu_ij (x_ij . grad W_ij) / (rho_i (r^2 + eta^2)) >= 0`` (the Morris
    weights, ``mu_ij`` arithmetic or harmonic), fluid row ``i`` reads
    ``v_i + dt sum_j k_ij (v_i - v_j) = v_i^n + dt g``; wall neighbours have known
    (prescribed) velocities and move to the right-hand side.  Multiplying row i by
    ``m_i = rho_i V_i`` makes the operator symmetric positive definite, so CG applies
    (``dt`` above stands for ``theta dt``; the explicit part ``(1 - theta) dt visc(v^n)``
    uses the same weights, wall neighbours included);
    both velocity components are solved together (block-diagonal system), warm-started
    from ``v^n``; its iteration count goes to ``state.visc_iters``."""
    if not 0.0 < theta <= 1.0:
        raise ValueError(f"theta must be in (0, 1], got {theta}")
    a = theta * dt  # the implicit share of the step

    def stage(s: State) -> State:
        p = s.pairs
        fluid = s.fluid
        mui, muj = s.mu[:, None], s.mu[p.j]
        mu_ij = 4.0 * mui * muj / (mui + muj) if harmonic else mui + muj
        xdw = jnp.sum(p.xij * p.gw, axis=-1)
        k = -s.volume[p.j] * mu_ij * xdw / (s.rho[:, None] * (p.r**2 + ETA2 * h**2))
        k = jnp.where(p.mask & fluid[:, None], k, 0.0)
        fluid_j = fluid[p.j]
        k_ff = jnp.where(fluid_j, k, 0.0)
        k_sum = jnp.sum(k, axis=1)
        mass = s.rho * s.volume
        rhs = s.v if gravity is None else s.v + dt * jnp.asarray(gravity, dtype=s.v.dtype)
        if theta < 1.0:  # explicit share: (1 - theta) dt sum_j k_ij (v_j - v_i)
            rhs = rhs + (dt - a) * jnp.einsum("nk,nkd->nd", k, s.v[p.j] - s.v[:, None, :])
        wall_v = jnp.where(fluid_j[..., None], 0.0, s.v[p.j])
        rhs = rhs + a * jnp.einsum("nk,nkd->nd", k, wall_v)
        rhs = jnp.where(fluid[:, None], mass[:, None] * rhs, s.v)

        def matvec(v):
            av = v * (1.0 + a * k_sum)[:, None] - a * jnp.einsum("nk,nkd->nd", k_ff, v[p.j])
            return jnp.where(fluid[:, None], mass[:, None] * av, v)

        diag = jnp.where(fluid, mass * (1.0 + a * k_sum), 1.0)
        v, info = solve_spd(matvec, rhs, x0=s.v, tol=tol, maxiter=maxiter,
                            precond=lambda r: r / diag[:, None])
        return s.replace(v=jnp.where(fluid[:, None], v, s.v), visc_iters=info.iterations)

    return stage


__all__ = ["viscous_predict", "implicit_viscous_predict"]
