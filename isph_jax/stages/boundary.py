"""Wall stages: the velocity wall particles show the fluid, and the confinement
safeguard (geometry in :mod:`isph_jax.walls`)."""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..operators import correction_matrix, fluid_pairs, gradient, pair_sum, row_pairs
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
def wall_velocity(*, motion: WallMotion, dt: float, taylor: bool = False, gravity=None,
                  name: str = "wall_velocity") -> Stage:
    """Wall particles take ``v_w = 2 v_prescribed - v~_w`` with ``v~_w`` the Shepard
    average of the fluid velocities around them (Adami, Hu & Adams 2012), so the
    no-slip, no-penetration condition holds on the wall surface rather than at the wall
    particles; fluid particles are untouched.  Components that ``motion.mirror`` marks 0
    (the tangential ones of a free-slip wall) copy ``v~_w`` instead: no shear stress,
    no flow through the wall.  The prescription is taken at the end of the step,
    ``t^{n+1}``.

    ``taylor``: the fluid's profile along the wall normal ``n`` is taken as ``v(y) = v_w
    + a y + c y^2 / 2`` (``y`` the height above the wall surface): ``a`` from the Shepard
    means of ``v``, ``y`` and ``y^2`` over the fluid neighbours, the curvature ``c`` of the
    tangential components from the momentum balance at the wall, ``nu c = (grad p /
    rho - g)_t`` (``gravity``; ``grad p`` the renormalised (2.6) over the fluid
    neighbours),
    and the wall particle at depth ``d`` takes ``v(-d)``: exact for a quadratic profile
    (needs ``motion.depth`` and ``motion.normal``).  Needs ``state.pairs``."""
    if taylor and (motion.depth is None or motion.normal is None):
        raise ValueError("wall_velocity(taylor=True): the motion carries no wall geometry")
    if taylor:  # the mean fluid height is kept above half the first wall row's depth
        depth = np.asarray(motion.depth)
        floor = 0.5 * float(np.min(depth[depth > 0])) if (depth > 0).any() else 0.0

    rows = None if motion.rows is None else np.asarray(motion.rows)
    pick = (lambda a: a) if rows is None else (lambda a: None if a is None else a[rows])

    def apply(s: State, carry, links):
        prescribed = motion.at(s.t + dt, s.v.dtype) if motion.depends_on_time else motion.steady
        prescribed = pick(prescribed)
        p = s.pairs if rows is None else row_pairs(s.pairs, rows)
        w = jnp.where(p.mask & s.fluid[p.j], p.w, 0.0)
        wsum = jnp.sum(w, axis=1)
        vt = pair_sum(w, s.v[p.j]) / jnp.where(wsum > 0, wsum, 1.0)[:, None]
        mirrored = 2.0 * prescribed - vt if not taylor else _taylor(s, p, w, wsum, vt, prescribed)
        if motion.mirror is not None:
            mirrored = jnp.where(jnp.asarray(pick(motion.mirror)) > 0, mirrored, vt)
        vw = jnp.where((wsum > 0)[:, None], mirrored, prescribed).astype(s.v.dtype)
        if rows is not None:  # the wall rows only: every other row is fluid
            return s.replace(v=s.v.at[rows].set(vw)), carry
        return s.replace(v=jnp.where(s.fluid[:, None], s.v, vw)), carry

    def _taylor(s, p, w, wsum, vt, prescribed):
        inv = 1.0 / jnp.where(wsum > 0, wsum, 1.0)
        dtype = s.v.dtype
        n = jnp.asarray(pick(motion.normal), dtype)
        d = jnp.asarray(pick(motion.depth), dtype)
        # heights of the fluid neighbours above the wall point nearest to particle i
        y = -jnp.einsum("nkd,nd->nk", p.xij, n) - d[:, None]
        ybar = jnp.sum(w * y, axis=1) * inv
        y2bar = jnp.sum(w * y * y, axis=1) * inv
        nu = jnp.sum(w * (s.mu / s.rho)[p.j], axis=1) * inv
        rho = jnp.sum(w * s.rho[p.j], axis=1) * inv
        fp = fluid_pairs(p, s.fluid)  # the renormalised (2.6) over fluid neighbours
        grad_p = gradient(s.p, fp, volume=s.volume,
                          correction=correction_matrix(fp, volume=s.volume), rows=rows)
        force = grad_p / jnp.where(rho > 0, rho, 1.0)[:, None]
        if gravity is not None:
            force = force - jnp.asarray(gravity, dtype)
        force = force - jnp.sum(force * n, axis=1, keepdims=True) * n  # tangential part
        c = force / jnp.where(nu > 0, nu, 1.0)[:, None]
        h = jnp.maximum(ybar, floor)[:, None]
        a = (vt - prescribed - 0.5 * c * y2bar[:, None]) / h
        return prescribed - a * d[:, None] + 0.5 * c * (d * d)[:, None]

    return Stage(name=name, apply=apply)

