"""The simulation box: extent, periodic directions and the jax-md space.

Physics code never wraps coordinates itself: it asks the domain for ``displacement``
(``x_i - x_j`` with the minimum-image convention in periodic directions) and ``shift``
(move and wrap).  Walls are not part of the domain: they are particles
(:mod:`isph_jax.walls`), so every pair sum sees them without special cases.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from .jaxmd import space

__all__ = ["Domain"]


@dataclasses.dataclass(frozen=True)
class Domain:
    """An axis-aligned box ``[lo, hi]`` (per dimension) with periodic flags.

    ``periodic``: a bool for every direction, or one per direction.  All periodic is
    jax-md's ``space.periodic``, none is ``space.free`` (particles kept inside the box
    by wall particles); a mix (a channel, periodic along its walls) wraps only the
    periodic directions, with the same arithmetic as ``space.periodic`` there.
    ``lo``/``hi`` are tuples of floats of length ``dim``.
    """

    lo: tuple[float, ...]
    hi: tuple[float, ...]
    periodic: bool | tuple[bool, ...]

    def __post_init__(self):
        if len(self.lo) != len(self.hi):
            raise ValueError("lo and hi must have the same length")
        if any(h <= l for l, h in zip(self.lo, self.hi)):
            raise ValueError(f"domain needs hi > lo, got lo={self.lo} hi={self.hi}")
        if not isinstance(self.periodic, bool):
            per = tuple(bool(p) for p in self.periodic)
            if len(per) != len(self.lo):
                raise ValueError(f"periodic: one flag per dimension, got {self.periodic}")
            # all-equal tuples collapse to the bool, so equal domains compare equal
            object.__setattr__(self, "periodic", per[0] if len(set(per)) == 1 else per)

    @property
    def dim(self) -> int:
        return len(self.lo)

    @property
    def axes(self) -> tuple[bool, ...]:
        """The periodic flag of each direction."""
        return (self.periodic,) * self.dim if isinstance(self.periodic, bool) else self.periodic

    @property
    def any_periodic(self) -> bool:
        return any(self.axes)

    @property
    def side(self) -> jnp.ndarray:
        return jnp.asarray([h - l for l, h in zip(self.lo, self.hi)])

    def _wrap(self, d, side):
        """Minimum image of displacements ``d`` (..., d) in the periodic directions."""
        wrapped = jnp.mod(d + side * 0.5, side) - 0.5 * side
        if self.periodic is True:
            return wrapped
        return jnp.where(jnp.asarray(self.axes), wrapped, d)

    def _space(self):
        if self.periodic is True:
            return space.periodic(self.side)
        if self.periodic is False:
            return space.free()
        side, per = self.side, jnp.asarray(self.axes)

        def displacement(ra, rb, **kwargs):
            return self._wrap(ra - rb, side)

        def shift(r, dr, **kwargs):
            return jnp.where(per, jnp.mod(r + dr, side), r + dr)

        return displacement, shift

    def displacement(self, ra, rb, **kwargs):
        """``ra - rb`` for single points (d,) -> (d,); minimum image if periodic."""
        return self._space()[0](ra, rb, **kwargs)

    def shift(self, x, dx):
        """Move points ``x`` (N, d) by ``dx`` (N, d), wrapping in periodic directions.

        Works on coordinates relative to ``lo`` as jax-md expects, and back.
        """
        lo = jnp.asarray(self.lo, dtype=x.dtype)
        return (self._space()[1](x - lo, dx.astype(x.dtype)) + lo).astype(x.dtype)

    def pair_displacement(self, x, idx, rows=None):
        """Displacements ``x_i - x_j`` for a dense neighbour index array.

        x: (N, d), idx: (N, K) (padding index N allowed), or (M, K) with ``rows`` (M,)
        the particles ``i`` of its rows. Returns (N or M, K, d).  The minimum-image wrap
        is jax-md's ``periodic`` rule written on the whole array.
        """
        xj = x[jnp.minimum(idx, x.shape[0] - 1)]
        d = (x if rows is None else x[rows])[:, None, :] - xj
        if self.any_periodic:
            d = self._wrap(d, self.side.astype(x.dtype))
        return d

    def distance_to_exact(self, x, y):
        """Vectorised displacement of matching rows: (N, d), (N, d) -> (N, d)."""
        return jax.vmap(self.displacement)(x, y)
