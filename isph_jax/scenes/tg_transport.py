"""``tg-transport``: particles in the steady Taylor–Green field (5.1), periodic unit
square, a disc of radius 0.4 at (0.5, 0.5), reversal after ``steps`` (SPEC scene 1)."""
from __future__ import annotations

import jax.numpy as jnp

from .reversal import ReversalCase, make_scene


def taylor_green_field(x, t):
    """(5.1): ``u = -cos(2 pi x) sin(2 pi y)``, ``v = sin(2 pi x) cos(2 pi y)``. (N,2)->(N,2)."""
    a, b = 2 * jnp.pi * x[:, 0], 2 * jnp.pi * x[:, 1]
    return jnp.stack([-jnp.cos(a) * jnp.sin(b), jnp.sin(a) * jnp.cos(b)], axis=1)


SCENE = make_scene(ReversalCase(
    name="tg-transport",
    doc="Taylor-Green transport with reversal (paper Fig. 2-4, 7), periodic",
    velocity=taylor_green_field,
    center=(0.5, 0.5),
    radius=0.4,
    periodic=True,
    steps=400,
    dt=0.00125,
    save_every=50,
))
