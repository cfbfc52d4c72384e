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
  depends on the block size more than on the resolution (``benchmarks/RESULTS.md``,
  "Why the code is as it is").

  Up to :data:`MAX_BLOCKS` blocks, ``E^{-1}`` is dense.  Beyond, the blocks keep their
  size and ``E^{-1}`` is replaced by a symmetric W-cycle over a hierarchy of Cartesian
  aggregates (each level 2 x 2 (x 2) blocks of the one below, its operator the
  Galerkin product, stored as a stencil over neighbouring blocks; damped Jacobi
  smoothing, the coarsest level of at most ``MAX_BLOCKS`` blocks dense), so the coarse
  space, and with it the iteration count, does not coarsen as the particles grow.

  With a free surface, rows decoupled from the rest (Dirichlet surface rows, dry walls)
  are in no block, and the blocks are refitted to the coupled rows' bounding box at
  each re-assembly (``benchmarks/RESULTS.md``, "Free surfaces").
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from . import compilation

__all__ = ["jacobi", "two_level", "galerkin", "CoarseGrid", "CoarseCorrection", "Level",
           "MAX_BLOCKS"]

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
    periodic: tuple[bool, ...] = ()

    @classmethod
    def over(cls, *, lo, hi, block: float, max_blocks: int | None = None,
             periodic=()) -> "CoarseGrid":
        """Blocks of edge about ``block`` covering ``[lo, hi]`` (tiling each axis
        exactly); with ``max_blocks``, the edge grows uniformly until there are no more
        than that.  ``periodic``: the periodic axes (blocks wrap there)."""
        if block <= 0:
            raise ValueError(f"block must be > 0, got {block}")
        side = np.asarray(hi, float) - np.asarray(lo, float)
        counts = np.maximum(1, np.ceil(side / block - 1e-9)).astype(int)
        while max_blocks is not None and counts.prod() > max_blocks:
            shrink = (max_blocks / counts.prod()) ** (1 / counts.size)
            counts = np.maximum(1, np.minimum(counts - 1, np.floor(counts * shrink))).astype(int)
        per = tuple(bool(p) for p in periodic) or (False,) * len(counts)
        return cls(lo=tuple(float(v) for v in lo), counts=tuple(int(c) for c in counts),
                   edges=tuple(float(e) for e in side / counts), periodic=per)

    @property
    def size(self) -> int:
        return int(np.prod(self.counts))

    def index(self, x, active=None, frame=None):
        """Block of each point: x (N, d) -> (N,) int32 in ``[0, size)`` (row-major);
        points outside the box are clamped into the edge blocks.  ``active`` (N,) bool:
        the others get ``size``, in no block (they take no coarse correction).
        ``frame``: ``(lo, edges, counts)`` arrays from :meth:`fit` in place of the
        grid's own (traced; ``prod(counts) <= size``)."""
        if frame is None:
            lo, edges = (jnp.asarray(v, dtype=x.dtype) for v in (self.lo, self.edges))
            counts = jnp.asarray(self.counts, jnp.int32)
        else:
            lo, edges, counts = frame
        cell = jnp.floor((x - lo) / edges).astype(jnp.int32)
        cell = jnp.clip(cell, 0, counts - 1)
        strides = jnp.concatenate([jnp.cumprod(counts[::-1])[:-1][::-1],
                                   jnp.ones((1,), jnp.int32)])
        block = jnp.sum(cell * strides, axis=1)
        return block if active is None else jnp.where(active, block, self.size)

    def fit(self, x, active, *, min_edge: float):
        """A frame for :meth:`index`: square blocks of edge at least ``min_edge`` over
        the bounding box of the ``active`` points, as many as fit in ``size``."""
        dim = x.shape[1]
        big = jnp.asarray(jnp.finfo(x.dtype).max, x.dtype)
        lo = jnp.min(jnp.where(active[:, None], x, big), axis=0)
        hi = jnp.max(jnp.where(active[:, None], x, -big), axis=0)
        side = jnp.maximum(hi - lo, min_edge) * (1.0 + 1e-9)
        e0 = jnp.maximum((jnp.prod(side) / self.size) ** (1.0 / dim), min_edge)
        factors = jnp.asarray([1.0 + 0.05 * k for k in range(21)], x.dtype)
        edge = e0 * factors  # (F,) the first whose blocks fit
        counts = jnp.ceil(side[None, :] / edge[:, None] - 1e-9).astype(jnp.int32)
        fits = jnp.prod(counts, axis=1) <= self.size
        k = jnp.where(jnp.any(fits), jnp.argmax(fits), len(factors) - 1)
        edge_k = jnp.where(jnp.any(fits), edge[k], jnp.max(side))
        counts_k = jnp.maximum(1, jnp.ceil(side / edge_k - 1e-9).astype(jnp.int32))
        return lo, jnp.full((dim,), edge_k, x.dtype), counts_k


def galerkin(*, diag, offdiag, cols, agg, n_coarse: int, rank_one=0.0):
    """The coarse operator ``E = Z^T A Z``, ``E_IJ = sum_{i in I, j in J} A_ij``.

    diag: (N,) ``d_i`` (without the rank-one term); offdiag: (N, K) ``a_ik``; cols:
    (N, K) ``j_ik``; agg: (N,) block of each particle (``n_coarse``: in none, the row
    and column left out); n_coarse: number of blocks (static); rank_one: ``rho1``.  One
    segment sum over the pair slots; empty blocks get a unit diagonal (they are never
    read).  Returns (n_c, n_c), symmetric positive definite for a symmetric positive
    semi-definite ``A`` with ``rank_one > 0`` pinning its constant null space."""
    n, nc = diag.shape[0], n_coarse
    inside = agg < nc
    both = inside[:, None] & inside[cols]
    flat_pairs = jnp.where(both, agg[:, None] * nc + agg[cols], nc * nc).ravel()
    e = jax.ops.segment_sum(offdiag.ravel(), flat_pairs, num_segments=nc * nc)
    e = e + jax.ops.segment_sum(diag, jnp.where(inside, agg * nc + agg, nc * nc),
                                num_segments=nc * nc)
    count = jax.ops.segment_sum(jnp.ones((n,), diag.dtype), agg, num_segments=nc)
    e = e.reshape(nc, nc) + rank_one * jnp.outer(count, count)
    return 0.5 * (e + e.T) + jnp.diag(count == 0).astype(diag.dtype)


@dataclasses.dataclass(frozen=True, eq=False)
class Level:
    """One stencil level of the coarse hierarchy (arrays of ``n`` blocks, ``S``
    neighbour offsets): ``(E z)_I = sum_s vals[I, s] z[nbr[I, s]] + rank_one counts_I
    (counts . z)`` (``nbr = n``: no neighbour, reads a zero); ``diag`` its diagonal
    (1 for an empty block); ``parent`` (n,) the block of the next level holding each."""

    nbr: jax.Array
    vals: jax.Array
    counts: jax.Array
    diag: jax.Array
    parent: jax.Array
    n_parent: int


@dataclasses.dataclass(frozen=True, eq=False)
class CoarseCorrection:
    """The coarse half of :func:`two_level`: the block layout and ``E^{-1}``.

    ``E`` is the Galerkin operator of one configuration (the scene's initial one),
    inverted once on the host, not every step: any symmetric positive definite
    ``E^{-1}`` keeps the preconditioner symmetric positive definite, and in these flows
    (incompressible, shifted towards uniform spacing) ``E`` moves little, and
    factorising it every step costs more than the iterations it saves
    (``benchmarks/RESULTS.md``, "Why the code is as it is").

    ``levels`` empty: ``inverse`` is ``E^{-1}`` on the blocks.  Otherwise ``levels[0]``
    is ``E`` itself as a stencil, each further level its aggregate, and ``inverse`` the
    dense inverse of the last one's aggregate; :meth:`solve` applies the W-cycle.

    ``refresh_every = k > 0`` (dense only): the solver re-assembles and re-inverts ``E``
    every ``k`` steps (:meth:`assemble`), for flows whose particles move into blocks
    that were empty (a free surface), where a fixed ``E`` becomes worse than none.
    ``follow > 0`` (a free surface): at each assembly the blocks are refitted to the
    bounding box of the active rows (:meth:`CoarseGrid.fit`, ``frame``), so that they
    cover the water, not the box's air."""

    grid: CoarseGrid
    inverse: jax.Array  # (n_c, n_c), or of the coarsest level
    levels: tuple = ()
    rank_one: float = 0.0
    refresh_every: int = 0
    follow: float = 0.0  # > 0: the blocks refitted to the active rows, edge >= follow
    frame: tuple | None = None  # (lo, edges, counts) of the last fit

    SMOOTHING = 2.0 / 3.0  # damped Jacobi (Gershgorin: E is diagonally dominant)


    @classmethod
    def of(cls, grid: CoarseGrid, *, x, diag, offdiag, cols, rank_one, active=None,
           follow: float = 0.0, max_dense: int = MAX_BLOCKS) -> "CoarseCorrection":
        """Assemble ``E`` at positions x (N, d) for the operator given as in
        :func:`galerkin` and invert it (float64 on the host, stored in x's dtype); with
        more than ``max_dense`` blocks, the stencil hierarchy down to at most that.
        ``active`` (N,) bool: the rows in the coarse space (:func:`two_level`);
        ``follow > 0`` (dense, with ``active``): the blocks fitted to the active rows
        (:meth:`CoarseGrid.fit`, edge at least ``follow``), refitted at each assembly."""
        if follow and active is None:
            raise ValueError("CoarseCorrection.of: follow needs the active rows")
        if grid.size <= max_dense:
            def assemble(x, diag, offdiag, cols, rank_one, active):
                frame = grid.fit(x, active, min_edge=follow) if follow else None
                return galerkin(diag=diag, offdiag=offdiag, cols=cols,
                                agg=grid.index(x, active, frame), n_coarse=grid.size,
                                rank_one=rank_one), frame

            e, frame = compilation.jit(assemble)(x, diag, offdiag, cols, rank_one, active)
            inv = np.linalg.inv(np.asarray(e, np.float64))
            return cls(grid=grid, inverse=compilation.to_device(0.5 * (inv + inv.T), x.dtype),
                       follow=float(follow), frame=frame)
        agg = np.asarray(compilation.jit(grid.index)(x))
        on = np.ones(agg.shape, bool) if active is None else np.asarray(active, bool)
        rho1 = float(rank_one)
        cols, offdiag = np.asarray(cols), np.asarray(offdiag, np.float64)
        counts = np.asarray(grid.counts)
        coords = np.stack(np.unravel_index(np.arange(grid.size), grid.counts), axis=1)
        # padded slots point anywhere, with weight 0; inactive rows are in no block
        keep = (offdiag != 0) & on[:, None] & on[cols]
        rows = np.broadcast_to(agg[:, None], cols.shape)[keep]
        delta = _wrap(coords[agg[cols[keep]]] - coords[rows], counts, grid.periodic)
        vals, reach = _stencil(rows, delta, offdiag[keep], grid.size, counts.size)
        centre = (vals.shape[1] - 1) // 2
        vals[:, centre] += np.bincount(agg[on], weights=np.asarray(diag, np.float64)[on],
                                       minlength=grid.size)
        weight = np.bincount(agg[on], minlength=grid.size).astype(np.float64)
        levels = []
        while counts.prod() > max_dense:
            nbr = _neighbours(coords, counts, grid.periodic, reach)
            factor = np.where(counts >= 4, 2, 1)
            if factor.max() == 1:
                break
            pc = coords // factor
            pcounts = -(-counts // factor)
            parent = np.ravel_multi_index(tuple(pc.T), tuple(pcounts))
            levels.append((nbr, vals, weight, parent, int(pcounts.prod())))
            # the aggregate: every entry (I, s) moves to (parent I, parent J - parent I)
            real = nbr < len(coords)
            i_blk = np.broadcast_to(np.arange(len(coords))[:, None], nbr.shape)[real]
            j_blk = nbr[real]
            pcoords = np.stack(np.unravel_index(np.arange(pcounts.prod()), tuple(pcounts)), 1)
            pdelta = _wrap(pc[j_blk] - pc[i_blk], pcounts, grid.periodic)
            vals, reach = _stencil(parent[i_blk], pdelta, vals[real], int(pcounts.prod()),
                                   counts.size)
            weight = np.bincount(parent, weights=weight, minlength=int(pcounts.prod()))
            coords, counts = pcoords, pcounts
        nbr = _neighbours(coords, counts, grid.periodic, reach)
        n = len(coords)
        dense = np.zeros((n, n))
        real = nbr < n
        np.add.at(dense, (np.broadcast_to(np.arange(n)[:, None], nbr.shape)[real], nbr[real]),
                  vals[real])
        dense += rho1 * np.outer(weight, weight) + np.diag(weight == 0)
        inv = np.linalg.inv(0.5 * (dense + dense.T))
        dt = x.dtype
        out = []
        for nbr_l, vals_l, w_l, parent_l, n_parent in levels:
            d = vals_l[:, (vals_l.shape[1] - 1) // 2] + rho1 * w_l**2
            out.append(Level(nbr=compilation.to_device(nbr_l, np.int32),
                             vals=compilation.to_device(vals_l, dt),
                             counts=compilation.to_device(w_l, dt),
                             diag=compilation.to_device(np.where(d > 0, d, 1.0), dt),
                             parent=compilation.to_device(parent_l, np.int32),
                             n_parent=n_parent))
        return cls(grid=grid, inverse=compilation.to_device(0.5 * (inv + inv.T), dt),
                   levels=tuple(out), rank_one=rho1)

    def assemble(self, *, x, diag, offdiag, cols, rank_one=0.0, active=None):
        """``(E^{-1}, frame)`` of the operator at positions ``x`` (traced: one dense
        Galerkin assembly and inverse, without derivative); ``active`` as in
        :func:`two_level`; ``frame`` the blocks refitted (``follow``), else None."""
        frame = (self.grid.fit(jax.lax.stop_gradient(x), active, min_edge=self.follow)
                 if self.follow else None)
        e = galerkin(diag=diag, offdiag=offdiag, cols=cols,
                     agg=self.grid.index(x, active, frame), n_coarse=self.grid.size,
                     rank_one=rank_one)
        inv = jnp.linalg.inv(jax.lax.stop_gradient(e))
        return 0.5 * (inv + inv.T), frame

    def solve(self, b):
        """``~E^{-1} b`` on the blocks: exact (dense) or the W-cycle (symmetric positive
        definite: damped Jacobi before and after two coarse corrections per level)."""
        return self._cycle(0, b)

    def _cycle(self, k: int, b):
        inv = jax.lax.stop_gradient(self.inverse)
        if k == len(self.levels):
            return inv @ b
        lv = self.levels[k]
        vals, counts, diag = (jax.lax.stop_gradient(a) for a in (lv.vals, lv.counts, lv.diag))

        def apply(z):
            zp = jnp.concatenate([z, jnp.zeros((1,), z.dtype)])
            return jnp.sum(vals * zp[lv.nbr], axis=1) + self.rank_one * counts * (counts @ z)

        z = self.SMOOTHING * b / diag
        for _ in range(2):  # W-cycle: two coarse corrections
            rc = jax.ops.segment_sum(b - apply(z), lv.parent, num_segments=lv.n_parent)
            z = z + self._cycle(k + 1, rc)[lv.parent]
        return z + self.SMOOTHING * (b - apply(z)) / diag


def _wrap(delta, counts, periodic):
    """Block offsets with the minimum image on the periodic axes."""
    per = np.asarray(periodic, bool) if len(periodic) else np.zeros(len(counts), bool)
    wrapped = (delta + counts // 2) % counts - counts // 2
    return np.where(per, wrapped, delta)


def _stencil(rows, delta, values, n: int, dim: int):
    """Sum ``values`` into an (n, (2r+1)^dim) stencil at block ``rows`` and offsets
    ``delta`` (M, dim); returns (stencil, r)."""
    reach = int(np.abs(delta).max()) if len(delta) else 0
    width = 2 * reach + 1
    s = np.ravel_multi_index(tuple((delta + reach).T), (width,) * dim)
    flat = np.bincount(rows * width**dim + s, weights=values, minlength=n * width**dim)
    return flat.reshape(n, width**dim), reach


def _neighbours(coords, counts, periodic, reach: int):
    """(n, (2r+1)^dim) the block at each stencil offset, ``n`` where there is none."""
    dim = len(counts)
    offsets = np.stack(np.unravel_index(np.arange((2 * reach + 1) ** dim),
                                        (2 * reach + 1,) * dim), axis=1) - reach
    per = np.asarray(periodic, bool) if len(periodic) else np.zeros(dim, bool)
    target = coords[:, None, :] + offsets[None]
    target = np.where(per, target % counts, target)
    inside = np.all((target >= 0) & (target < counts), axis=2)
    flat = np.ravel_multi_index(tuple(np.clip(target, 0, counts - 1).transpose(2, 0, 1)),
                                tuple(counts))
    return np.where(inside, flat, len(coords))


def two_level(diag, coarse: CoarseCorrection, x, active=None):
    """Additive two-level preconditioner ``z = D^{-1} r + Z E^{-1} Z^T r``.

    diag: (N,) the operator's diagonal; coarse: the blocks and ``E^{-1}``; x: (N, d)
    the positions that assign particles to blocks (``Z``); active: (N,) bool or None
    (all), the rows in the coarse space: rows decoupled from the rest (Dirichlet rows,
    left-out walls), which Jacobi solves exactly, are left out of the blocks so that a
    block's constant vanishes there as the error does (``E`` assembled with the same
    ``active``).  Linear, symmetric positive definite.  Cost per application: one
    scatter of N values into the blocks, one dense ``n_c x n_c`` product, one gather
    of N values."""
    agg = coarse.grid.index(x, active, coarse.frame)
    nc = coarse.grid.size
    d_inv = 1.0 / diag

    def apply(r):
        rc = jax.ops.segment_sum(r, agg, num_segments=nc)
        zc = coarse.solve(rc)
        if active is not None:
            zc = jnp.concatenate([zc, jnp.zeros((1,), zc.dtype)])
        return d_inv * r + zc[agg]

    return apply
