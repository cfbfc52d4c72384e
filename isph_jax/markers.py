"""The exact interface of a prescribed-flow case, for figures: the zero level of a
region's signed distance as closed polylines, advected by the same RK4 in the same field
(no shifting), so it can be drawn over the particles at any saved step."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from . import compilation
from .domain import Domain
from .metrics import host_sdf
from .stages import advance_clock, advect_rk4, chain
from .state import State

__all__ = ["interface_markers", "advect_markers"]


def interface_markers(region, box, *, n: int = 1200) -> list[np.ndarray]:
    """The zero level of ``region`` on an ``n x n`` grid of the box (a
    :class:`~isph_jax.case.Box`): closed polylines (M, 2)."""
    from contourpy import contour_generator

    g = [np.linspace(l, h, n) for l, h in zip(box.lo, box.hi)]
    xx, yy = np.meshgrid(*g, indexing="xy")
    z = host_sdf(region, np.stack([xx.ravel(), yy.ravel()], 1)).reshape(xx.shape)
    return [np.asarray(line) for line in contour_generator(xx, yy, z).lines(0.0)]


def advect_markers(markers, setup, frame_steps) -> dict:
    """Marker polylines carried by the case's prescribed field (RK4, the run's time step,
    the same reversal), no shifting: ``{step: [polylines]}`` at each of ``frame_steps``."""
    solver, dt = setup.case.solver, setup.dt
    dom = Domain(setup.case.box.lo, setup.case.box.hi, periodic=setup.domain.periodic)
    step = chain(advect_rk4(velocity=solver.velocity, dt=dt, domain=dom,
                            t_reverse=solver.reverse_at), advance_clock(dt=dt))
    sizes = [len(m) for m in markers]
    x = np.concatenate(markers)
    dtype = setup.state.x.dtype
    ms = State(x=jnp.asarray(x, dtype), v=jnp.zeros(x.shape, dtype), phi=None,
               kind=jnp.zeros(len(x), jnp.int8), volume=jnp.zeros(len(x), dtype),
               t=jnp.asarray(0.0, dtype), step=jnp.asarray(0, jnp.int32), nbrs=None)
    run = compilation.jit(lambda s, n: jax.lax.fori_loop(
        0, n, lambda i, c: step.apply(c, step.init(c))[0], s))
    out, done = {0: markers}, 0
    for k in sorted(set(int(k) for k in frame_steps if k > 0)):
        ms = run(ms, k - done)
        done = k
        out[k] = np.split(np.asarray(ms.x), np.cumsum(sizes)[:-1])
    return out
