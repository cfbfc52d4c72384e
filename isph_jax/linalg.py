"""Matrix-free conjugate gradients for the pressure Poisson equation (3.3).

The operator is never assembled: ``matvec`` is a pair sum over the neighbour list with
per-pair coefficients computed once per step.  CG runs in a ``lax.while_loop`` and stops
on the relative residual ``|b - A x| <= tol |b|`` or at ``maxiter``; it reports both
the iteration count and the final relative residual.  :func:`solve_spd` wraps it in
``lax.custom_linear_solve`` so reverse-mode gradients go through an adjoint solve
(implicit differentiation at the solution) instead of through the CG iterations.
"""
from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["CGInfo", "cg", "solve_spd"]


class CGInfo(NamedTuple):
    """iterations: () int; residual: () relative residual ``|b - A x| / |b|``."""

    iterations: jax.Array
    residual: jax.Array


def cg(matvec: Callable, b, *, x0=None, tol: float = 1e-6, maxiter: int = 500,
       precond: Callable | None = None):
    """Preconditioned CG for a symmetric positive (semi-)definite ``matvec``.

    b: (N,); x0: warm start (N,) or None; precond: ``z = M^{-1} r`` (e.g. Jacobi).
    Returns ``(x, CGInfo)``.  For a semi-definite operator ``b`` must lie in its range
    (e.g. zero mean for an all-Neumann Laplacian): the iterates then stay there.
    """
    precond = (lambda r: r) if precond is None else precond
    x = jnp.zeros_like(b) if x0 is None else x0
    bnorm = jnp.sqrt(jnp.vdot(b, b))
    bnorm = jnp.where(bnorm > 0, bnorm, 1.0)
    r = b - matvec(x)
    z = precond(r)
    p = z
    rz = jnp.vdot(r, z)

    def cond(c):
        k, _, r, _, _, _ = c
        return (k < maxiter) & (jnp.sqrt(jnp.vdot(r, r)) > tol * bnorm)

    def body(c):
        k, x, r, z, p, rz = c
        ap = matvec(p)
        pap = jnp.vdot(p, ap)
        alpha = jnp.where(pap != 0, rz / pap, 0.0)
        x = x + alpha * p
        r = r - alpha * ap
        z = precond(r)
        rz_new = jnp.vdot(r, z)
        beta = jnp.where(rz != 0, rz_new / rz, 0.0)
        return k + 1, x, r, z, z + beta * p, rz_new

    k, x, r, *_ = jax.lax.while_loop(cond, body, (jnp.asarray(0), x, r, z, p, rz))
    return x, CGInfo(iterations=k, residual=jnp.sqrt(jnp.vdot(r, r)) / bnorm)


def solve_spd(matvec: Callable, b, *, x0=None, tol=1e-6, maxiter=500, precond=None):
    """``x = A^{-1} b`` by :func:`cg`, differentiable implicitly: the backward pass
    solves the same symmetric system for the cotangent (``custom_linear_solve`` with
    ``symmetric=True``), so gradients cost one more solve, not an unrolled loop.
    The warm start ``x0`` is treated as a constant, and it is a guess for ``x`` only:
    the cotangent's solve starts from zero (from the previous pressure it took twice
    the iterations, 99 against 49 on ``tgv`` nx = 50).  Forward mode's tangent solve
    (``custom_linear_solve``'s JVP reuses ``solve``) still starts from ``x0``.
    Returns ``(x, CGInfo)``."""
    x0 = None if x0 is None else jax.lax.stop_gradient(x0)

    def solve(mv, rhs):
        return cg(mv, rhs, x0=x0, tol=tol, maxiter=maxiter, precond=precond)

    def transpose_solve(mv, rhs):
        return cg(mv, rhs, tol=tol, maxiter=maxiter, precond=precond)

    return jax.lax.custom_linear_solve(matvec, b, solve, transpose_solve=transpose_solve,
                                       symmetric=True, has_aux=True)
