"""Typed PyTree state of a simulation: the physics, and the neighbourhood it is seen in.

``State`` is an immutable dataclass registered as a JAX PyTree; stages return new states
with :meth:`State.replace`.  Wall particles live in the same arrays as fluid ones,
marked by ``kind``, so every pair sum sees them without special cases.  Fields a case
does not need are ``None`` (an empty PyTree), so they cost nothing: a single-phase flow
has ``phi = None``; a prescribed-flow transport test has ``p = rho = mu = None``.

What a stage keeps for itself (the CG statistics, the shift's displacement, the
neighbour rebuild count, ...) is not here: it is the stage's own carry
(:mod:`isph_jax.stages.chain`).
"""
from __future__ import annotations

import dataclasses
from typing import Any

import jax

__all__ = ["State", "Pairs", "FLUID", "WALL", "pytree_dataclass", "phase_one"]

FLUID = 0
WALL = 1


def pytree_dataclass(cls):
    """Make ``cls`` a frozen dataclass whose fields are all PyTree children."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    return jax.tree_util.register_dataclass(cls, data_fields=names, meta_fields=[])


@pytree_dataclass
class Pairs:
    """Pair geometry of one neighbour configuration, computed once and shared.

    Shapes: N particles, K neighbour slots, d dimensions.
      j:    (N, K) int   neighbour index (padding clamped to a valid index)
      mask: (N, K) bool  real neighbour within the kernel support
      xij:  (N, K, d)    ``x_i - x_j`` (minimum image)
      r:    (N, K)       ``|x_ij|``
      w:    (N, K)       ``W(r_ij)`` (0 where masked)
      gw:   (N, K, d)    ``grad_i W_ij`` (0 where masked)
    """

    j: jax.Array
    mask: jax.Array
    xij: jax.Array
    r: jax.Array
    w: jax.Array
    gw: jax.Array


@pytree_dataclass
class State:
    """Particles and bookkeeping carried through the compiled time loop.

      x:      (N, d) positions
      v:      (N, d) velocities
      phi:    (N,) smooth signed distance to the interface (< 0 in phase 1), or None
      kind:   (N,) int   FLUID or WALL
      volume: (N,) particle volumes ``V = m / rho``
      t:      () time;  step: () int step counter
      nbrs:   the jax-md NeighborList (shared by every neighbour refresh of a chain; the
              runner grows it on overflow), or None where no stage needs neighbours
      pairs:  :class:`Pairs` of the positions at the last neighbour refresh of this step
              (a cache, cleared by the clock: never part of the scan carry)
      p:      (N,) pressure, or None
      rho, mu: (N,) density and dynamic viscosity (solver cases), or None
      surface: (N,) bool  on the free surface (free-surface cases,
              :mod:`isph_jax.stages.free_surface`), or None
    """

    x: jax.Array
    v: jax.Array
    phi: Any
    kind: jax.Array
    volume: jax.Array
    t: jax.Array
    step: jax.Array
    nbrs: Any
    pairs: Any = None
    p: Any = None
    rho: Any = None
    mu: Any = None
    surface: Any = None

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @property
    def fluid(self) -> jax.Array:
        """(N,) bool mask of fluid particles."""
        return self.kind == FLUID

    def replace(self, **changes) -> "State":
        return dataclasses.replace(self, **changes)


def phase_one(phi) -> jax.Array:
    """Phase indicator: True where ``phi < 0`` (paper §5: the phase is sign(Φ))."""
    return phi < 0

