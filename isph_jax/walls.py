"""Walls made of fixed particles around an axis-aligned fluid box (SPEC §2, boundaries).

Wall particles are ordinary particles with ``kind = WALL``: they sit on the continuation
of the fluid lattice, ``layers`` deep (enough to fill the kernel support), so pair sums
near a wall see a full neighbourhood.  This module also keeps shifting from pushing
fluid through a wall (:meth:`BoxWalls.constrain_shift`).
"""
from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

__all__ = ["BoxWalls", "lattice"]


def lattice(lo, hi, dx):
    """Cell-centred lattice points in the box ``[lo, hi]`` with spacing ``dx``: (M, d)."""
    axes = [np.arange(l + 0.5 * dx, h - 0.25 * dx, dx) for l, h in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(lo))


@dataclasses.dataclass(frozen=True)
class BoxWalls:
    """Solid walls on every face of the fluid box ``[lo, hi]``.

    ``band``: fluid particles closer than this to a face have the face-normal component
    of their shift removed (SPEC §4), defaults to one particle spacing.
    """

    lo: tuple[float, ...]
    hi: tuple[float, ...]
    dx: float
    layers: int

    @classmethod
    def for_kernel(cls, lo, hi, *, dx: float, support: float) -> "BoxWalls":
        return cls(tuple(lo), tuple(hi), dx, int(math.ceil(support / dx - 1e-9)))

    @property
    def outer_lo(self):
        return tuple(l - self.layers * self.dx for l in self.lo)

    @property
    def outer_hi(self):
        return tuple(h + self.layers * self.dx for h in self.hi)

    def particles(self) -> np.ndarray:
        """Wall particle positions (M, d): the outer lattice minus the fluid box."""
        pts = lattice(self.outer_lo, self.outer_hi, self.dx)
        inside = np.all((pts > np.asarray(self.lo)) & (pts < np.asarray(self.hi)), axis=1)
        return pts[~inside]

    def constrain_shift(self, x, dxs, band=None):
        """Remove the wall-normal component of shifts ``dxs`` (N, d) of particles within
        ``band`` of a face. x: (N, d)."""
        band = self.dx if band is None else band
        lo = jnp.asarray(self.lo, dtype=x.dtype)
        hi = jnp.asarray(self.hi, dtype=x.dtype)
        near = (x - lo < band) | (hi - x < band)
        return jnp.where(near, 0.0, dxs)


def confine(*, walls: "BoxWalls", margin: float = 0.25):
    """Stage: a fluid particle that ended a step closer than ``margin * dx`` to a wall face
    (or beyond it) is put back at that distance and loses its outward normal velocity.
    A safeguard that makes "fluid never crosses a wall" hold by construction.  It is not
    a wall model: where the pressure does not hold fluid off a wall, particles collect on
    the plane ``margin * dx`` from it (seen in the two-phase cavity, see the README)."""
    import jax.numpy as jnp

    def stage(s):
        lo = jnp.asarray(walls.lo, s.x.dtype) + margin * walls.dx
        hi = jnp.asarray(walls.hi, s.x.dtype) - margin * walls.dx
        f = s.fluid[:, None]
        below, above = s.x < lo, s.x > hi
        x = jnp.where(f, jnp.clip(s.x, lo, hi), s.x)
        v = jnp.where(f & ((below & (s.v < 0)) | (above & (s.v > 0))), 0.0, s.v)
        return s.replace(x=x, v=v)

    return stage


def extrapolated_wall_velocity(*, prescribed):
    """Stage: wall particles take ``v_w = 2 v_prescribed - v~_w`` with ``v~_w`` the
    Shepard average of the fluid velocities around them (Adami, Hu & Adams 2012), so the
    no-slip, no-penetration condition holds on the wall surface rather than at the wall
    particles; fluid particles are untouched.  ``prescribed``: (N, d) array (zero rows
    for fluid).  Needs ``state.pairs``."""
    import jax.numpy as jnp  # local: this module is otherwise numpy-only

    def stage(s):
        p = s.pairs
        w = jnp.where(p.mask & s.fluid[p.j], p.w, 0.0)
        wsum = jnp.sum(w, axis=1)
        vt = jnp.einsum("nk,nkd->nd", w, s.v[p.j]) / jnp.where(wsum > 0, wsum, 1.0)[:, None]
        vw = jnp.where((wsum > 0)[:, None], 2.0 * prescribed - vt, prescribed)
        return s.replace(v=jnp.where(s.fluid[:, None], s.v, vw.astype(s.v.dtype)))

    return stage
