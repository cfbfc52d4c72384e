"""Neighbour refresh stage: update the jax-md list and cache the pair geometry."""
from __future__ import annotations

import jax.numpy as jnp

from ..kernels import Kernel
from ..neighbors import Neighbors
from ..operators import pair_geometry
from ..state import State


def refresh_neighbors(*, neighbors: Neighbors, kernel: Kernel):
    """Update ``state.nbrs`` for the current positions (rebuilding only past the Verlet
    skin), count rebuilds in ``state.rebuilds``, and cache :class:`~isph_jax.state.Pairs` in
    ``state.pairs`` for the stages that follow."""

    def stage(state: State) -> State:
        nbrs = neighbors.update(state.nbrs, state.x)
        rebuilt = jnp.any(nbrs.reference_position != state.nbrs.reference_position)
        count = jnp.asarray(0, jnp.int32) if state.rebuilds is None else state.rebuilds
        pairs = pair_geometry(state.x, nbrs.idx, domain=neighbors.domain, kernel=kernel)
        return state.replace(nbrs=nbrs, pairs=pairs, rebuilds=count + rebuilt.astype(jnp.int32))

    return stage
