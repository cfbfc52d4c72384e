"""Signed distance functions for regions and interfaces: ``f(x) (N, d) -> (N,)``,
negative inside (the paper's (5.2) for a circle).  Pure jnp, so they can be traced and
differentiated (a solid's normal is ``grad f``).

JAX is imported when a function is first evaluated, not when it is made.

Combinations (:func:`union`, :func:`intersection`, :func:`difference`, :func:`complement`)
are the usual min/max rules: exact outside the region for a union, a bound elsewhere
near corners, and always a correct sign, which is what a phase needs; the Φ
correction (5.3) only uses Φ near its zero level.
"""
from __future__ import annotations

from typing import Callable, Sequence

__all__ = ["circle", "rectangle", "half_plane", "above", "union", "intersection", "difference",
           "complement", "periodic_offset"]

SDF = Callable


def periodic_offset(x, center, period):
    """``x - center`` (N, d), wrapped to the minimum image where ``period`` (d,) is given
    (None entries: not periodic); the arithmetic of jax-md's periodic displacement."""
    import jax.numpy as jnp

    d = x - jnp.asarray(center, dtype=x.dtype)
    if period is None:
        return d
    per = jnp.asarray([p is not None for p in period])
    side = jnp.asarray([1.0 if p is None else p for p in period], dtype=x.dtype)
    return jnp.where(per, jnp.mod(d + side * 0.5, side) - 0.5 * side, d)


def circle(center: Sequence[float], radius: float, *, period=None) -> SDF:
    """``|x - c| - r`` (5.2), a disc (a ball in 3D); ``period``: the box's periods per
    axis (None for a walled one) for the minimum-image distance in a periodic box."""

    def f(x):
        import jax.numpy as jnp

        d = periodic_offset(x, center, period)
        return jnp.sqrt(jnp.sum(d * d, axis=-1)) - radius

    return f


def rectangle(lo: Sequence[float], hi: Sequence[float]) -> SDF:
    """The exact signed distance to the box ``[lo, hi]`` (a rectangle in 2D)."""

    def f(x):
        import jax.numpy as jnp

        lo_, hi_ = jnp.asarray(lo, x.dtype), jnp.asarray(hi, x.dtype)
        c, half = 0.5 * (lo_ + hi_), 0.5 * (hi_ - lo_)
        q = jnp.abs(x - c) - half
        outside = jnp.sqrt(jnp.sum(jnp.maximum(q, 0.0) ** 2, axis=-1))
        return outside + jnp.minimum(jnp.max(q, axis=-1), 0.0)

    return f


def half_plane(point: Sequence[float], normal: Sequence[float]) -> SDF:
    """The region on the side of the plane through ``point`` that ``normal`` points
    away from: ``f = (x - point) . n / |n|`` (negative inside).  E.g. the upper half of
    the unit square: ``half_plane((0, 0.5), (0, -1))``."""

    def f(x):
        import jax.numpy as jnp

        n = jnp.asarray(normal, x.dtype)
        return (x - jnp.asarray(point, x.dtype)) @ (n / jnp.linalg.norm(n))

    return f


def above(height: Callable, *, x_range: Sequence[float], samples: int = 512,
          chunk: int = 4096) -> SDF:
    """The region above the graph ``y = height(x)`` (2D), e.g. the Rayleigh–Taylor
    interface ``lambda x: 1 - 0.15 * jnp.sin(2 * pi * x)``: the distance to the graph,
    sampled as a polyline of ``samples`` segments over ``x_range`` (exact for the
    polyline, so within the graph's curvature times the segment length squared of the
    true distance), negative above it (the sign from ``y - height(x)``).  The particles
    are taken ``chunk`` at a time to bound the (chunk, samples) distance table."""
    if not callable(height):
        raise TypeError(f"sdf.above: height must be a function of x, got {height!r}")
    if len(x_range) != 2 or not x_range[1] > x_range[0]:
        raise ValueError(f"sdf.above: x_range must be (lo, hi) with hi > lo, got {x_range!r}")

    def f(x):
        import jax.numpy as jnp

        xs = jnp.linspace(x_range[0], x_range[1], samples + 1, dtype=x.dtype)
        a = jnp.stack([xs, height(xs)], axis=-1)  # (M + 1, 2) polyline vertices
        seg = a[1:] - a[:-1]
        seg2 = jnp.sum(seg * seg, axis=-1)

        def dist(xc):
            d = xc[:, None, :] - a[None, :-1]
            t = jnp.clip(jnp.sum(d * seg, -1) / seg2, 0.0, 1.0)
            e = d - t[..., None] * seg
            return jnp.sqrt(jnp.min(jnp.sum(e * e, axis=-1), axis=1))

        parts = [dist(x[i:i + chunk]) for i in range(0, x.shape[0], chunk)]
        unsigned = jnp.concatenate(parts) if len(parts) > 1 else parts[0]
        return jnp.where(x[:, 1] > height(x[:, 0]), -unsigned, unsigned)

    return f


def union(*fs: SDF) -> SDF:
    """Inside any of them: ``min_k f_k``."""
    def f(x):
        import jax.numpy as jnp

        return jnp.min(jnp.stack([g(x) for g in fs]), axis=0)
    return f


def intersection(*fs: SDF) -> SDF:
    """Inside all of them: ``max_k f_k``."""
    def f(x):
        import jax.numpy as jnp

        return jnp.max(jnp.stack([g(x) for g in fs]), axis=0)
    return f


def complement(f: SDF) -> SDF:
    """Outside ``f``: ``-f``."""
    return lambda x: -f(x)


def difference(a: SDF, b: SDF) -> SDF:
    """Inside ``a`` and outside ``b``: ``max(f_a, -f_b)``."""
    def f(x):
        import jax.numpy as jnp

        return jnp.maximum(a(x), -b(x))
    return f
