"""Walls made of fixed particles (paper §3, last paragraph): layers around the box on its
walled axes, and solid regions of any shape.

Wall particles are ordinary particles with ``kind = WALL``: box walls sit on the
continuation of the fluid lattice, ``layers`` deep (enough to fill the kernel support),
so pair sums near a wall see a full neighbourhood.  Their velocity is the boundary
condition the fluid sees (a lid, a belt); the particles themselves stay in place, so a
moving wall is one that slides in its own surface.  This module also keeps shifting from
pushing fluid through a wall (:meth:`Boundaries.constrain_shift`); the stages that use
it are in :mod:`isph_jax.stages.boundary`.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["BoxWalls", "Boundaries", "WallMotion", "lattice", "wall_geometry"]


def lattice(lo, hi, dx):
    """Cell-centred lattice points in the box ``[lo, hi]`` with spacing ``dx``: (M, d)."""
    axes = [np.arange(l + 0.5 * dx, h - 0.25 * dx, dx) for l, h in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(lo))


@dataclasses.dataclass(frozen=True)
class BoxWalls:
    """Solid walls on the faces of the fluid box ``[lo, hi]`` along the ``walled`` axes
    (all of them by default; a periodic axis has none).

    ``layers`` lattice layers of wall particles lie beyond each walled face."""

    lo: tuple[float, ...]
    hi: tuple[float, ...]
    dx: float
    layers: int
    walled: tuple[bool, ...] | None = None

    @classmethod
    def for_kernel(cls, lo, hi, *, dx: float, support: float, walled=None) -> "BoxWalls":
        return cls(tuple(lo), tuple(hi), dx, int(math.ceil(support / dx - 1e-9)),
                   None if walled is None else tuple(bool(w) for w in walled))

    @property
    def axes(self) -> tuple[bool, ...]:
        return (True,) * len(self.lo) if self.walled is None else self.walled

    @property
    def outer_lo(self):
        return tuple(l - self.layers * self.dx if w else l for l, w in zip(self.lo, self.axes))

    @property
    def outer_hi(self):
        return tuple(h + self.layers * self.dx if w else h for h, w in zip(self.hi, self.axes))

    def particles(self) -> np.ndarray:
        """Wall particle positions (M, d): the outer lattice minus the fluid box."""
        pts = lattice(self.outer_lo, self.outer_hi, self.dx)
        inside = np.all((pts > np.asarray(self.lo)) & (pts < np.asarray(self.hi)), axis=1)
        return pts[~inside]

    def side_of(self, x) -> np.ndarray:
        """(M,) int: for each point outside the box, the face it lies beyond, numbered
        ``2 * axis + (0 for lo, 1 for hi)``; -1 for a point beyond two faces at once (a
        corner block) or none.  Host numpy."""
        x = np.asarray(x)
        below = x < np.asarray(self.lo)
        above = x > np.asarray(self.hi)
        beyond = np.concatenate([below[:, :, None], above[:, :, None]], axis=2).reshape(len(x), -1)
        one = beyond.sum(axis=1) == 1
        return np.where(one, np.argmax(beyond, axis=1), -1)

    def constrain_shift(self, x, dxs, band=None):
        """Remove the wall-normal component of shifts ``dxs`` (N, d) of particles within
        ``band`` (one spacing by default) of a walled face. x: (N, d)."""
        band = self.dx if band is None else band
        lo = jnp.asarray(self.lo, dtype=x.dtype)
        hi = jnp.asarray(self.hi, dtype=x.dtype)
        near = (x - lo < band) | (hi - x < band)
        if self.walled is not None:
            near = near & jnp.asarray(self.walled)
        return jnp.where(near, 0.0, dxs)


@dataclasses.dataclass(frozen=True, eq=False)
class Boundaries:
    """Everything that keeps fluid in: the box walls (or None) and solid regions, each
    a signed distance function ``sdf(x) (N, d) -> (N,)``, negative inside the solid."""

    box: BoxWalls | None
    solids: tuple[Callable, ...] = ()
    dx: float = 1.0

    def constrain_shift(self, x, dxs):
        """:meth:`BoxWalls.constrain_shift`, then, within one spacing of a solid's
        surface, the component along the solid's outward normal ``grad sdf`` removed."""
        if self.box is not None:
            dxs = self.box.constrain_shift(x, dxs)
        for sdf in self.solids:
            d = sdf(x)
            n = jax.vmap(jax.grad(lambda p: sdf(p[None])[0]))(x)
            n = n / jnp.maximum(jnp.linalg.norm(n, axis=1, keepdims=True), 1e-30)
            normal = jnp.sum(dxs * n, axis=1, keepdims=True)
            dxs = jnp.where((d < self.dx)[:, None], dxs - normal * n, dxs)
        return dxs


@dataclasses.dataclass(frozen=True, eq=False)
class WallMotion:
    """The prescribed velocity of every particle (zero for fluid rows) as a function
    of time: ``steady`` (N, d) plus, for each time-dependent wall, its rows ``mask``
    (N,) bool times its velocity ``fn(t) -> (d,)``.  ``mirror`` (N, d) float, or None
    for all ones: 1 where a wall particle's velocity component mirrors the fluid's
    (``2 u_w - v~``: no-slip, and the normal component of a free-slip wall), 0 where it
    copies it (``v~``: the tangential components of a free-slip wall).  ``depth`` (N,)
    and ``normal`` (N, d): each wall particle's distance to the wall surface and the unit
    normal from it into the fluid (:func:`wall_geometry`; zero for fluid rows).  ``rows``
    (M,) int, or None: the indices of every wall particle (the rows a wall-velocity stage
    computes; None: all rows)."""

    steady: jax.Array
    moving: Sequence[tuple[np.ndarray, Callable]] = ()
    mirror: np.ndarray | None = None
    depth: np.ndarray | None = None
    normal: np.ndarray | None = None
    rows: np.ndarray | None = None

    @property
    def depends_on_time(self) -> bool:
        return bool(self.moving)

    def at(self, t, dtype):
        """(N, d) prescribed velocities at time ``t``."""
        v = jnp.asarray(self.steady, dtype)
        for mask, fn in self.moving:
            v = jnp.where(jnp.asarray(mask)[:, None], jnp.asarray(fn(t), dtype), v)
        return v


def wall_geometry(x, wall_rows, box: BoxWalls | None, solids=()):
    """``(depth (N,), normal (N, d))`` of every wall particle on the host: its distance
    to the wall surface and the unit normal from the surface point nearest to it into
    the fluid.  ``wall_rows``: ``[(rows (N,) bool, ("box", side) | ("solid", i))]``; a
    box wall particle not in any (a corner block) takes the box's nearest point too.
    Fluid rows: 0."""
    x = np.asarray(x, np.float64)
    depth, normal = np.zeros(len(x)), np.zeros_like(x)
    solid_rows = np.zeros(len(x), bool)
    for rows, (kind, key) in wall_rows:
        if kind != "solid" or not rows.any():
            continue
        solid_rows |= rows
        sdf = solids[key]
        xr = jnp.asarray(x[rows])
        g = np.asarray(jax.vmap(jax.grad(lambda p: sdf(p[None])[0]))(xr))
        depth[rows] = -np.asarray(sdf(xr))
        normal[rows] = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-30)
    if box is not None:
        lo, hi = np.asarray(box.lo), np.asarray(box.hi)
        walled = np.asarray(box.axes)
        outside = np.any(walled & ((x < lo) | (x > hi)), axis=1) & ~solid_rows
        q = np.where(walled, np.clip(x, lo, hi), x)
        delta = (q - x)[outside]
        d = np.linalg.norm(delta, axis=1)
        depth[outside] = d
        normal[outside] = delta / np.maximum(d, 1e-30)[:, None]
    return depth, normal
