"""Wall stages: the velocity wall particles show the fluid, and the confinement
safeguard (geometry in :mod:`isph_jax.walls`)."""
from __future__ import annotations

import jax.numpy as jnp

from ..state import State
from ..walls import BoxWalls, WallMotion
from .chain import Stage, remakeable


@remakeable
def confine(*, walls: BoxWalls, margin: float = 0.25, name: str = "confine") -> Stage:
    """A fluid particle that ended a step closer than ``margin * dx`` to a walled face
    (or beyond it) is put back at that distance and loses its outward normal velocity.
    A safeguard that makes "fluid never crosses a box wall" hold by construction.  It is
    not a wall model: where the pressure does not hold fluid off a wall, particles
    collect on the plane ``margin * dx`` from it (seen in the two-phase cavity)."""
    axes = walls.axes

    def apply(s: State, carry, links):
        inf = jnp.inf
        lo = jnp.asarray([l + margin * walls.dx if w else -inf for l, w in zip(walls.lo, axes)],
                         s.x.dtype)
        hi = jnp.asarray([h - margin * walls.dx if w else inf for h, w in zip(walls.hi, axes)],
                         s.x.dtype)
        f = s.fluid[:, None]
        below, above = s.x < lo, s.x > hi
        x = jnp.where(f, jnp.clip(s.x, lo, hi), s.x)
        v = jnp.where(f & ((below & (s.v < 0)) | (above & (s.v > 0))), 0.0, s.v)
        return s.replace(x=x, v=v), carry

    return Stage(name=name, apply=apply)


@remakeable
def wall_velocity(*, motion: WallMotion, dt: float, name: str = "wall_velocity") -> Stage:
    """Wall particles take ``v_w = 2 v_prescribed - v~_w`` with ``v~_w`` the Shepard
    average of the fluid velocities around them (Adami, Hu & Adams 2012), so the
    no-slip, no-penetration condition holds on the wall surface rather than at the wall
    particles; fluid particles are untouched.  Components that ``motion.mirror`` marks 0
    (the tangential ones of a free-slip wall) copy ``v~_w`` instead: no shear stress,
    no flow through the wall.  The prescription is taken at the end of
    the step, ``t^{n+1}``.  Needs ``state.pairs``."""

    def apply(s: State, carry, links):
        prescribed = motion.at(s.t + dt, s.v.dtype) if motion.depends_on_time else motion.steady
        p = s.pairs
        w = jnp.where(p.mask & s.fluid[p.j], p.w, 0.0)
        wsum = jnp.sum(w, axis=1)
        vt = jnp.einsum("nk,nkd->nd", w, s.v[p.j]) / jnp.where(wsum > 0, wsum, 1.0)[:, None]
        mirrored = 2.0 * prescribed - vt
        if motion.mirror is not None:
            mirrored = jnp.where(jnp.asarray(motion.mirror) > 0, mirrored, vt)
        vw = jnp.where((wsum > 0)[:, None], mirrored, prescribed)
        return s.replace(v=jnp.where(s.fluid[:, None], s.v, vw.astype(s.v.dtype))), carry

    return Stage(name=name, apply=apply)
