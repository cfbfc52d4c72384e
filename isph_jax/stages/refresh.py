"""Neighbour refresh stage: update the jax-md list and cache the pair geometry."""
from __future__ import annotations

import jax.numpy as jnp
from jax.ad_checkpoint import checkpoint_name

from ..kernels import Kernel
from ..neighbors import Neighbors
from ..operators import pair_geometry
from ..state import State
from .chain import Stage, remakeable


NEIGHBOR_LIST = "neighbor_list"


@remakeable
def refresh_neighbors(*, neighbors: Neighbors, kernel: Kernel, name: str = "neighbors") -> Stage:
    """Update ``state.nbrs`` for the current positions (rebuilding only past the Verlet
    skin) and cache :class:`~isph_jax.state.Pairs` in ``state.pairs`` for the stages that
    follow.  Carry: the number of rebuilds so far (int32), observed as ``rebuilds``.
    Use the same stage object wherever a chain refreshes, so the count is one."""

    def apply(state: State, count, links):
        nbrs = neighbors.update(state.nbrs, state.x)
        # named so a differentiable run's backward pass reuses the list instead of
        # rebuilding it (isph_jax.differentiable.rollout's checkpoint policy)
        nbrs = nbrs.set(idx=checkpoint_name(nbrs.idx, NEIGHBOR_LIST))
        rebuilt = jnp.any(nbrs.reference_position != state.nbrs.reference_position)
        pairs = pair_geometry(state.x, nbrs.idx, domain=neighbors.domain, kernel=kernel)
        return state.replace(nbrs=nbrs, pairs=pairs), count + rebuilt.astype(jnp.int32)

    return Stage(name=name, apply=apply, init=lambda s: jnp.asarray(0, jnp.int32),
                 observe=lambda count: {"rebuilds": count})
