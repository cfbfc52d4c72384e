"""Particle shifting (Xu, Stansby & Laurence 2009; paper §4) and the Taylor corrections
that follow it: (4.3) for carried fields and the paper's own (5.3) for Φ (§5)."""
from __future__ import annotations

import jax.numpy as jnp

from ..domain import Domain
from ..operators import correction_matrix, gradient
from ..state import State
from ..walls import BoxWalls


def xu_displacement(state: State, *, c: float, dt: float):
    """Xu shift (4.1)–(4.2): ``dx_i = C alpha X_i`` with ``alpha = V_max dt``,
    ``X_i = sum_j (xbar_i^2 / r_ij^2) n_ij``, ``n_ij = x_ij / r_ij``,
    ``xbar_i = (1/M_i) sum_j r_ij`` over the ``M_i`` neighbours inside the kernel
    support (wall particles included).  Zero for wall particles.  Returns (N, d)."""
    p = state.pairs
    m = p.mask.astype(state.x.dtype)
    count = jnp.maximum(jnp.sum(m, axis=1), 1.0)
    xbar = jnp.sum(m * p.r, axis=1) / count
    x_vec = xbar[:, None] ** 2 * jnp.einsum("nk,nkd->nd", m / p.r**3, p.xij)
    speed = jnp.sqrt(jnp.sum(state.v**2, axis=1))
    v_max = jnp.max(jnp.where(state.fluid, speed, 0.0))
    return jnp.where(state.fluid[:, None], c * v_max * dt * x_vec, 0.0)


def shift_xu(*, c: float, dt: float, domain: Domain, walls: BoxWalls | None = None):
    """Shift fluid particles by the Xu displacement; store it in ``state.shift``.

    Needs ``state.pairs`` of the current positions (a ``refresh_neighbors`` stage before
    it).  With ``walls``, the wall-normal component is removed near a wall (SPEC §4).
    """

    def stage(state: State) -> State:
        dxs = xu_displacement(state, c=c, dt=dt)
        if walls is not None:
            dxs = walls.constrain_shift(state.x, dxs)
        return state.replace(x=domain.shift(state.x, dxs), shift=dxs)

    return stage


def taylor_correct(field: str, *, renormalise: bool = True):
    """First-order Taylor correction of a carried field after a shift (4.3):
    ``f_i' = f_i + dx_i . grad(f)_i``, with the gradient (2.6) at the pre-shift positions
    (``state.pairs``) and ``dx_i = state.shift``.  ``renormalise`` applies the
    kernel-gradient correction (exact for linear fields, SPEC §1).  Wall values stay.

    ``field``: the name of a State field of shape (N,) or (N, m)."""

    def stage(state: State) -> State:
        f = getattr(state, field)
        corr = correction_matrix(state.pairs, volume=state.volume) if renormalise else None
        g = gradient(f, state.pairs, volume=state.volume, correction=corr)
        df = jnp.einsum("n...d,nd->n...", g, state.shift)
        fluid = state.fluid.reshape((-1,) + (1,) * (f.ndim - 1))
        return state.replace(**{field: jnp.where(fluid, f + df, f)})

    return stage


def correct_phi(*, renormalise: bool = True):
    """The paper's interface correction (5.3): ``Phi_i' = Phi_i + dx_i . grad(Phi)_i``
    after every shift; the phase is then ``sign(Phi')`` (``Phi < 0``: phase 1)."""
    return taylor_correct("phi", renormalise=renormalise)
