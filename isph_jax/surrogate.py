"""Derivative surrogates for the two non-smooth operations of a step: the maximum in
Xu's ``alpha = V_max dt`` (4.2) and the clip of the Φ limiter (5.3).

Each function returns the exact value (a run is unchanged to the bit) and, under
``jax.jvp`` / ``jax.grad``, the derivative of a smooth stand-in of relative width
``width``: a soft maximum (log-sum-exp) for :func:`max_with_soft_derivative`, a soft
clip (the difference of two softplus ramps) for :func:`clip_with_soft_derivative`.
The exact derivatives are one-hot (the one particle that holds the maximum) and a
step (inside or outside the neighbours' range); the stand-ins spread them over the
values within about ``width`` of the switch, so the derivative of a whole run does not
jump when the maximum moves to another particle or a value crosses the limiter's
bound.  ``width = 0`` is not allowed here: the callers use the plain ``jnp.max`` /
``jnp.clip`` then.  What they approximate, and what they do not change (the growth
of the sensitivities over a whole run), is measured in ``benchmarks/RESULTS.md``
("Smoothed V_max and limiter").
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

__all__ = ["max_with_soft_derivative", "clip_with_soft_derivative"]


@functools.partial(jax.custom_jvp, nondiff_argnums=(1,))
def max_with_soft_derivative(q, width: float):
    """``max(q)`` over a 1-D array of values ``q >= 0``; its tangent is that of the
    soft maximum ``Q + tau log sum exp((q_i - Q) / tau)`` with ``tau = width * Q``
    (``Q = max q``): ``dQ = sum_i w_i dq_i`` with ``w = softmax((q - Q) / tau)``, the
    values within a fraction ``width`` of the maximum sharing it (``width -> 0``: the
    exact one-hot derivative)."""
    return jnp.max(q)


@max_with_soft_derivative.defjvp
def _max_jvp(width, primals, tangents):
    (q,), (dq,) = primals, tangents
    top = jnp.max(q)
    tau = jnp.maximum(width * top, jnp.finfo(q.dtype).tiny)
    w = jax.nn.softmax((q - top) / tau)
    return top, jnp.sum(w * dq)


@functools.partial(jax.custom_jvp, nondiff_argnums=(3,))
def clip_with_soft_derivative(f, lo, hi, width: float):
    """``clip(f, lo, hi)`` elementwise; its tangent is that of the soft clip
    ``f - eps softplus((f - hi) / eps) + eps softplus((lo - f) / eps)`` with
    ``eps = width (hi - lo)``: ``(1 - a - b) df + a dlo + b dhi`` with
    ``a = sigmoid((lo - f) / eps)``, ``b = sigmoid((f - hi) / eps)`` (``width -> 0``: the
    clip's own derivative).  Where ``hi = lo`` the exact derivative is kept."""
    return jnp.clip(f, lo, hi)


@clip_with_soft_derivative.defjvp
def _clip_jvp(width, primals, tangents):
    (f, lo, hi), (df, dlo, dhi) = primals, tangents
    out = jnp.clip(f, lo, hi)
    span = hi - lo
    wide = span > 0
    eps = jnp.where(wide, width * span, 1.0)
    a = jnp.where(wide, jax.nn.sigmoid((lo - f) / eps), (f < lo).astype(f.dtype))
    b = jnp.where(wide, jax.nn.sigmoid((f - hi) / eps), (f > hi).astype(f.dtype))
    return out, (1.0 - a - b) * df + a * dlo + b * dhi
