"""Preconditioners for the matrix-free CG of :mod:`isph_jax.linalg` (the solve of (3.3)).

A preconditioner is a function ``z = M^{-1} r`` (N,) -> (N,), symmetric positive
definite, built once per step and applied at every CG iteration.  The operator is given
in the dense-slot form of the neighbour list::

    (A p)_i = d_i p_i + sum_k a_ik p_{j_ik} + rho1 * sum_l p_l

``d`` (N,) the diagonal, ``a`` (N, K) the off-diagonal weights at columns ``j`` (N, K)
(zero in padded slots), ``rho1`` an optional rank-one term (the mean-pressure pin).

* :func:`jacobi`: ``M = diag(A)``.  CG iterations grow like the particles per side
  (the condition number of a Laplacian grows like ``(L / dx)^2``).
* :func:`two_level`: Jacobi plus a coarse-grid correction on Cartesian blocks of
  particles (additive two-level Schwarz with piecewise-constant aggregation):
  ``M^{-1} = D^{-1} + Z E^{-1} Z^T`` with ``Z`` (N, n_c) the block indicator and
  ``E = Z^T A Z`` the Galerkin coarse operator (:func:`galerkin`), assembled from the
  pair weights and inverted once (:class:`CoarseCorrection`).  The coarse space
  removes the smooth error modes that make Jacobi-CG slow, so the iteration count
  depends on the block size more than on the resolution.  Measured on the tgv at
  nx = 50 (a mid-run configuration, tolerance 1e-6, warm start, ``E`` of that
  configuration): Jacobi 99 iterations; blocks of 2 / 4 / 8 dx: 16 / 23 / 35.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from . import compilation

__all__ = ["jacobi", "two_level", "galerkin", "CoarseGrid", "CoarseCorrection", "MAX_BLOCKS"]

# Cap on coarse blocks: the coarse product costs n_c^2 per CG iteration (1e6 multiply-adds
# at 1024, small against the matrix-free product at the resolutions where the cap binds,
# > 16k particles at 4 dx blocks) and the one-off host inverse n_c^3.
MAX_BLOCKS = 1024


def jacobi(diag):
    """``z = r / diag``; diag: (N,) positive."""
    return lambda r: r / diag


@dataclasses.dataclass(frozen=True)
class CoarseGrid:
    """The Cartesian blocks of :func:`two_level`: ``counts`` blocks per dimension of
    edges ``edges`` from the corner ``lo`` (static, hashable)."""

    lo: tuple[float, ...]
    counts: tuple[int, ...]
    edges: tuple[float, ...]

    @classmethod
    def over(cls, *, lo, hi, block: float, max_blocks: int = MAX_BLOCKS) -> "CoarseGrid":
        """Blocks of edge about ``block`` covering ``[lo, hi]``; if that gives more than
        ``max_blocks`` blocks the edge grows uniformly until it does not (this bounds
        the dense coarse inverse)."""
        if block <= 0:
            raise ValueError(f"block must be > 0, got {block}")
        side = np.asarray(hi, float) - np.asarray(lo, float)
        counts = np.maximum(1, np.ceil(side / block - 1e-9)).astype(int)
        while counts.prod() > max_blocks:
            shrink = (max_blocks / counts.prod()) ** (1 / counts.size)
            counts = np.maximum(1, np.minimum(counts - 1, np.floor(counts * shrink))).astype(int)
        return cls(lo=tuple(float(v) for v in lo), counts=tuple(int(c) for c in counts),
                   edges=tuple(float(e) for e in side / counts))

    @property
    def size(self) -> int:
        return int(np.prod(self.counts))

    def index(self, x):
        """Block of each point: x (N, d) -> (N,) int32 in ``[0, size)`` (row-major);
        points outside the box are clamped into the edge blocks."""
        lo = jnp.asarray(self.lo, dtype=x.dtype)
        cell = jnp.floor((x - lo) / jnp.asarray(self.edges, dtype=x.dtype)).astype(jnp.int32)
        cell = jnp.clip(cell, 0, jnp.asarray(self.counts, jnp.int32) - 1)
        strides = np.cumprod((1,) + tuple(self.counts[::-1]))[:-1][::-1]
        return jnp.sum(cell * jnp.asarray(strides, jnp.int32), axis=1)


def galerkin(*, diag, offdiag, cols, agg, n_coarse: int, rank_one=0.0):
    """The coarse operator ``E = Z^T A Z``, ``E_IJ = sum_{i in I, j in J} A_ij``.

    diag: (N,) ``d_i`` (without the rank-one term); offdiag: (N, K) ``a_ik``; cols:
    (N, K) ``j_ik``; agg: (N,) block of each particle; n_coarse: number of blocks
    (static); rank_one: ``rho1``.  One segment sum over the pair slots; empty blocks get
    a unit diagonal (they are never read).  Returns (n_c, n_c), symmetric positive
    definite for a symmetric positive semi-definite ``A`` with ``rank_one > 0`` pinning
    its constant null space."""
    n, nc = diag.shape[0], n_coarse
    flat_pairs = (agg[:, None] * nc + agg[cols]).ravel()
    e = jax.ops.segment_sum(offdiag.ravel(), flat_pairs, num_segments=nc * nc)
    e = e + jax.ops.segment_sum(diag, agg * nc + agg, num_segments=nc * nc)
    count = jax.ops.segment_sum(jnp.ones((n,), diag.dtype), agg, num_segments=nc)
    e = e.reshape(nc, nc) + rank_one * jnp.outer(count, count)
    return 0.5 * (e + e.T) + jnp.diag(count == 0).astype(diag.dtype)


@dataclasses.dataclass(frozen=True, eq=False)
class CoarseCorrection:
    """The coarse half of :func:`two_level`: the block layout and ``E^{-1}``.

    ``E`` is the Galerkin operator of one configuration (the scene's initial one),
    inverted once on the host, not every step: any symmetric positive definite
    ``E^{-1}`` keeps the preconditioner symmetric positive definite, and in these flows
    (incompressible, shifted towards uniform spacing) ``E`` moves little.  Measured on
    the tgv at nx = 50 after 150 steps: ``|E(t) - E(0)| / |E(t)| = 0.12``, 21 CG
    iterations with ``E(t)``, 23 with ``E(0)`` (Jacobi alone: 90); the cavity at nx = 50
    after 400 steps: 28 / 29 (Jacobi 190).  Factorising ``E`` inside every step cost
    more than the iterations it saved (3 ms at n_c = 169 against 0.2 ms per iteration)."""

    grid: CoarseGrid
    inverse: jax.Array  # (n_c, n_c)

    @classmethod
    def of(cls, grid: CoarseGrid, *, x, diag, offdiag, cols, rank_one) -> "CoarseCorrection":
        """Assemble ``E`` at positions x (N, d) for the operator given as in
        :func:`galerkin` and invert it (float64 on the host, stored in x's dtype)."""
        def assemble(x, diag, offdiag, cols, rank_one):
            return galerkin(diag=diag, offdiag=offdiag, cols=cols, agg=grid.index(x),
                            n_coarse=grid.size, rank_one=rank_one)

        e = compilation.jit(assemble)(x, diag, offdiag, cols, rank_one)  # one program
        inv = np.linalg.inv(np.asarray(e, np.float64))
        return cls(grid=grid, inverse=compilation.to_device(0.5 * (inv + inv.T), x.dtype))


def two_level(diag, coarse: CoarseCorrection, x):
    """Additive two-level preconditioner ``z = D^{-1} r + Z E^{-1} Z^T r``.

    diag: (N,) the operator's diagonal; coarse: the blocks and ``E^{-1}``; x: (N, d)
    the positions that assign particles to blocks (``Z``).  Linear, symmetric positive
    definite.  Cost per application: one scatter of N values into the blocks, one
    dense ``n_c x n_c`` product, one gather of N values."""
    agg = coarse.grid.index(x)
    nc = coarse.grid.size
    d_inv = 1.0 / diag
    e_inv = jax.lax.stop_gradient(coarse.inverse)

    def apply(r):
        rc = jax.ops.segment_sum(r, agg, num_segments=nc)
        return d_inv * r + (e_inv @ rc)[agg]

    return apply
