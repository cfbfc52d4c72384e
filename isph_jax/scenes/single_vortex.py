"""``single-vortex``: the Rider–Kothe single vortex (5.4) in a walled unit square, a disc
of radius 0.15 at (0.5, 0.75) (the paper's "1.5" is a typo, SPEC scene 2)."""
from __future__ import annotations

import jax.numpy as jnp

from .reversal import ReversalCase, make_scene


def single_vortex_field(x, t):
    """From ``Psi = sin^2(pi x) sin^2(pi y) / pi`` (5.4): ``u = dPsi/dy``,
    ``v = -dPsi/dx``. (N, 2) -> (N, 2)."""
    px, py = jnp.pi * x[:, 0], jnp.pi * x[:, 1]
    u = jnp.sin(px) ** 2 * jnp.sin(2 * py)
    v = -jnp.sin(2 * px) * jnp.sin(py) ** 2
    return jnp.stack([u, v], axis=1)


SCENE = make_scene(ReversalCase(
    name="single-vortex",
    doc="single vortex with reversal (paper Fig. 5-6), walls",
    velocity=single_vortex_field,
    center=(0.5, 0.75),
    radius=0.15,
    periodic=False,
    steps=1000,
    dt=0.001,
    save_every=100,
))
