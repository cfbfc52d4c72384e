"""Neighbour lists: a thin layer over ``jax_md.partition`` (the runner, :mod:`isph_jax.run`, checks overflow).

The list is jax-md's dense format, ``idx`` of shape (N, K) padded with ``N``.  It holds
every pair closer than ``cutoff + skin`` when it was built; ``update`` rebuilds it (inside
jit, through ``lax.cond``) only when some particle has moved more than ``skin / 2`` since
the last build (Verlet skin).  If a rebuild finds more neighbours than the static
capacity K, jax-md sets a sticky overflow bit; the runner (:mod:`isph_jax.run`) checks it
after every scanned chunk, reallocates on the host and re-runs the chunk, so no pair is
ever silently dropped.

Coordinates are passed to jax-md relative to ``domain.lo`` (its cell list expects points
in ``[0, side)``).
"""
from __future__ import annotations

import dataclasses
import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import compilation
from .domain import Domain
from .jaxmd import partition

__all__ = ["Neighbors", "brute_force_pairs", "pair_set"]


@dataclasses.dataclass(frozen=True)
class Neighbors:
    """Builds and updates jax-md neighbour lists for one domain.

    Args (keyword-only):
      domain: the box.
      cutoff: interaction radius (the kernel support).
      skin: Verlet skin ``dr_threshold``; the list holds pairs within ``cutoff + skin``.
      capacity_multiplier: head room of the static capacity at allocation.
    """

    domain: Domain
    cutoff: float
    skin: float = 0.0
    capacity_multiplier: float = 1.25

    def __post_init__(self):
        if self.cutoff <= 0:
            raise ValueError(f"cutoff must be > 0, got {self.cutoff}")
        if self.skin < 0:
            raise ValueError(f"skin must be >= 0, got {self.skin}")

    @property
    def _box(self) -> np.ndarray:
        side = np.asarray([h - l for l, h in zip(self.domain.lo, self.domain.hi)], float)
        # a small margin on the walled axes so points on the upper face still hash into
        # a cell (a periodic axis keeps its period: the cells must tile it exactly)
        return np.where(self.domain.axes, side, side + 1e-6 * float(side.max()))

    @functools.cached_property
    def _fns(self):
        # one set of jax-md functions per builder: every list it makes carries the same
        # static update function, so compiled steps are reused across lists of one shape
        return partition.neighbor_list(
            self.domain.displacement,
            compilation.to_device(self._box),
            self.cutoff,
            dr_threshold=self.skin,
            capacity_multiplier=self.capacity_multiplier,
            format=partition.Dense,
        )

    def _rel(self, x):
        return x - jnp.asarray(self.domain.lo, dtype=x.dtype)

    def allocate(self, x, *, extra_capacity: int = 0) -> partition.NeighborList:
        """Allocate a list for positions ``x`` (N, d) on the host (not jit-able).

        The same list as jax-md's ``allocate`` (indices, capacities), made by one
        compiled rebuild: the cell capacity is counted on the host, the list is built
        at a generous width by jax-md's own (jit-compiled) update and cut to jax-md's
        capacity rule, ``int(occupancy x capacity_multiplier + extra_capacity)``.
        jax-md's eager ``allocate`` runs some 80 small XLA compilations instead
        (``benchmarks/RESULTS.md``, "Why the code is as it is"); it remains the
        fallback where the host count fell short."""
        xh = np.asarray(x)
        rel_h = xh - np.asarray(self.domain.lo, xh.dtype)  # _rel on the host
        rel = compilation.to_device(rel_h)
        nbrs = self._compiled_allocate(xh, rel_h, rel, extra_capacity)
        return self._fns.allocate(rel, extra_capacity=extra_capacity) if nbrs is None else nbrs

    def _compiled_allocate(self, xh, rel_h, rel, extra_capacity: int):
        n, dim = rel_h.shape
        cut = self.cutoff + self.skin  # jax-md's cell size and list radius
        box = self._box
        if n < 2 or not np.all(np.isfinite(rel_h)):
            return None
        use_cells = bool(np.all(cut < box / 3.0))
        if use_cells:
            # jax-md estimates the capacity in float32 on the grid its cell size gives
            # once more (floor(box / (box / cells))), which can be a cell fewer: the
            # same here, so the capacity, and with it the order of every row (a
            # particle's slot in its cell depends on it), is jax-md's
            b32 = box.astype(np.float32)
            size = b32 / np.floor(b32 / np.float32(cut))
            grid = np.floor(b32 / size)
            size = b32 / grid
            cell = np.mod((rel_h / size.astype(rel_h.dtype)).astype(np.int64),
                          grid.astype(np.int64))
            flat = np.ravel_multi_index(tuple(cell.T), tuple(grid.astype(np.int64)))
            c_cap = int(np.bincount(flat).max() * self.capacity_multiplier) + extra_capacity
            width = min(3**dim * c_cap, n - 1)
        else:
            c_cap, width = None, n - 1
        width = min(width, max(self.block_peak(xh), 1))
        ref = rel_h + np.asarray(0.5 * box, rel_h.dtype)
        template = partition.NeighborList(
            compilation.to_device(np.full((n, width), n, np.int32)), compilation.to_device(ref),
            partition.PartitionError(compilation.to_device(np.zeros((), np.uint8))), c_cap, width,
            partition.Dense, cut,
            partition.cell_list(compilation.to_device(box), cut, self.capacity_multiplier)
            if use_cells else None, self._fns.update)
        # the reference half a box away: the update rebuilds at once.  jax-md's dense
        # prune scatters int64 indices into its int32 list under x64, which JAX warns
        # will become an error; the values fit (they are < n), so the warning is not ours
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "scatter inputs have incompatible types",
                                    FutureWarning)
            built = _rebuild(template, rel)
        if bool(built.did_buffer_overflow):
            return None
        idx = np.asarray(built.idx)
        occupancy = int((idx < n).sum(axis=1).max())
        cap = min(int(occupancy * self.capacity_multiplier + extra_capacity),
                  3**dim * c_cap if use_cells else n, n - 1)
        if cap > width:
            return None
        return dataclasses.replace(built, idx=compilation.to_device(idx[:, :cap]),
                                   max_occupancy=cap)

    def update(self, nbrs: partition.NeighborList, x) -> partition.NeighborList:
        """Update ``nbrs`` for positions ``x`` (jit-able; rebuilds only past the skin).

        The same list as jax-md's ``nbrs.update`` (index for index, the same overflow
        bits), rebuilt by :meth:`rebuild` where jax-md uses a cell list for a dense list;
        otherwise (small boxes, or a jax-md without the names it reads: ``OWN_REBUILD``)
        by jax-md's own update."""
        rel = self._rel(x)
        if not OWN_REBUILD or nbrs.cell_list_fn is None or nbrs.format is not partition.Dense:
            return nbrs.update(rel)
        moved = jnp.any(self._dist_sq(rel, nbrs.reference_position) > self._threshold_sq)
        return lax.cond(moved, lambda n: self.rebuild(n, rel), lambda n: n, nbrs)

    @property
    def _threshold_sq(self):
        # jax-md's rebuild threshold, (dr_threshold / 2)^2, evaluated as jax-md does (in
        # float32) so that both rebuild on the same step
        return np.float32(np.float32(self.skin) / np.float32(2)) ** 2

    def _dist_sq(self, a, b):
        # jax-md's metric (its displacement maps single points): vmapped, as it maps it
        a, b = jnp.broadcast_arrays(a, b)
        d = jax.vmap(self.domain.displacement)(a.reshape(-1, a.shape[-1]), b.reshape(-1, b.shape[-1]))
        return jnp.sum(d**2, axis=-1).reshape(a.shape[:-1])

    def rebuild(self, nbrs: partition.NeighborList, rel) -> partition.NeighborList:
        """Rebuild a dense cell-list ``nbrs`` at positions ``rel`` (relative to ``lo``).

        jax-md's cell list and candidates (every particle of the 3^d cells around a
        particle's own, closer than ``cutoff + skin``, itself excluded, in jax-md's
        order), compacted into the list's K slots by one flat scatter of the candidates
        that fit, instead of jax-md's scatter of every candidate into a row as wide as
        the candidates and its second distance pass (the cost: ``benchmarks/RESULTS.md``,
        "Why the code is as it is"); a candidate's slot is the running count of kept
        candidates within its cell plus the totals of the cells before it (the running
        count over the whole row took more memory than the rest of a step: "Per step
        and scaling").  Overflow bits as jax-md's: the cell list's, and
        ``NEIGHBOR_LIST_OVERFLOW`` where a particle has more than K neighbours."""
        n, dim = rel.shape
        k_slots = nbrs.max_occupancy
        cl = nbrs.cell_list_fn.update(rel, nbrs.cell_list_capacity)
        err = nbrs.error.update(partition.PEC.CELL_LIST_OVERFLOW, cl.did_buffer_overflow)
        cap = cl.id_buffer.shape[dim]
        grid = cl.id_buffer.shape[:dim]
        shifts = jnp.asarray(np.moveaxis(np.indices((3,) * dim) - 1, 0, -1).reshape(-1, dim),
                             jnp.int32)
        cells = jnp.mod(cl.particle_cell_id[:, None, :] + shifts[None],
                        jnp.asarray(grid[::-1], jnp.int32))
        mult = np.cumprod([1] + [grid[dim - i] for i in range(1, dim)]).astype(np.int32)
        flat_cells = jnp.sum(cells * jnp.asarray(mult), axis=2).reshape(-1)
        cand = cl.id_buffer.reshape(-1, cap)[flat_cells].reshape(n, -1)
        pos = cl.position_buffer.reshape(-1, cap, dim)[flat_cells].reshape(n, cand.shape[1], dim)
        near = self._dist_sq(rel[:, None, :], pos) < (self.cutoff + self.skin) ** 2
        keep = near & (cand < n) & (cand != jnp.arange(n, dtype=cand.dtype)[:, None])
        # the running count of kept candidates along each row: a log-depth scan, which
        # XLA's CPU backend runs 2.7x faster than cumsum's reduce-window at these widths
        # (within each of the 3^d cells, then the cells' totals carried over: the scan's
        # levels are a cell wide, not the candidates' whole row)
        k3 = keep.astype(jnp.int32).reshape(n, -1, cap)
        within = lax.associative_scan(jnp.add, k3, axis=2)
        before = jnp.cumsum(within[:, :, -1], axis=1) - within[:, :, -1]
        count = (within + before[:, :, None]).reshape(n, -1)
        slot = jnp.where(keep & (count <= k_slots),
                         jnp.arange(n, dtype=jnp.int32)[:, None] * k_slots + count - 1, n * k_slots)
        idx = jnp.full((n * k_slots,), n, jnp.int32).at[slot.reshape(-1)].set(
            cand.reshape(-1).astype(jnp.int32), mode="drop").reshape(n, k_slots)
        err = err.update(partition.PEC.NEIGHBOR_LIST_OVERFLOW, jnp.max(count[:, -1]) > k_slots)
        return dataclasses.replace(nbrs, idx=idx, reference_position=rel, error=err)

    def grow(self, nbrs: partition.NeighborList, x_start, x_seen) -> partition.NeighborList:
        """After an overflow: a list built at ``x_start`` with room for the configuration
        ``x_seen`` and at least ``capacity_multiplier`` times the old capacity.

        Raises :class:`Clumped` where ``x_seen`` needs more than ``CLUMP_LIMIT`` times
        the neighbours of ``x_start``: an incompressible flow keeps its number density
        within tens of per cent, so that many is a blow-up (non-finite or clumped
        positions), and a list that large would make every later step slower (a
        Rayleigh-Taylor run past its stable step sat for more than 13 minutes in such
        steps, 5 GB in memory, instead of stopping)."""
        # first a host count of the particles per block of cells, before jax-md's cell
        # list: allocating for a collapsed configuration itself takes O(N^2) memory (a
        # rising bubble at four times its stable step grew past 4.6 GB in it)
        peak_seen, peak_start = self.block_peak(x_seen), self.block_peak(x_start)
        if peak_seen > CLUMP_LIMIT * peak_start:
            raise Clumped(peak_seen, peak_start, "particles in one 3^d block of cells")
        seen = self.allocate(x_seen).max_occupancy
        need = max(seen, int(np.ceil(nbrs.max_occupancy * self.capacity_multiplier)) + 1)
        base = self.allocate(x_start)
        if seen > CLUMP_LIMIT * base.max_occupancy:
            raise Clumped(seen, base.max_occupancy)
        if base.max_occupancy >= need:
            return base
        return self.allocate(x_start, extra_capacity=need - base.max_occupancy)

    def block_peak(self, x) -> int:
        """The most particles in any block of 3^d cells of side ``cutoff + skin`` (a cheap
        host bound on a particle's neighbours); non-finite positions count as all N in
        one block."""
        x = np.asarray(x, dtype=float)
        if not np.all(np.isfinite(x)):
            return np.iinfo(np.int64).max
        lo, side = np.asarray(self.domain.lo, float), np.asarray(self.domain.side, float)
        cells = np.maximum((side // (self.cutoff + self.skin)).astype(int), 1)
        c = np.clip(((x - lo) / side * cells).astype(int), 0, cells - 1)
        grid = np.zeros(cells + 2, dtype=np.int64)  # one empty cell of padding each side
        np.add.at(grid, tuple((c + 1).T), 1)
        block = np.zeros(cells, dtype=np.int64)
        for off in np.ndindex(*(3,) * len(cells)):
            block += grid[tuple(slice(o, o + n) for o, n in zip(off, cells))]
        return int(block.max())


CLUMP_LIMIT = 4

# the jax-md names :meth:`Neighbors.rebuild` reads; a release without them falls back to
# jax-md's own update (the same list, slower)
OWN_REBUILD = (hasattr(partition, "PEC") and hasattr(partition, "CellList")
               and {"position_buffer", "id_buffer", "particle_cell_id", "did_buffer_overflow"}
               <= {f.name for f in dataclasses.fields(partition.CellList)})


@compilation.jit
def _rebuild(nbrs, x):
    return nbrs.update(x)


class Clumped(Exception):
    """A configuration with more than ``CLUMP_LIMIT`` times the neighbours of the start."""

    def __init__(self, seen: int, start: int, what: str = "neighbour slots needed"):
        super().__init__(f"{seen} {what} against {start} at the chunk's start")
        self.seen, self.start = seen, start


def pair_set(nbrs_idx, n: int, x=None, domain: Domain | None = None, cutoff=None):
    """The set of ordered pairs ``(i, j)`` in a dense index array, optionally only those
    closer than ``cutoff`` (host helper for tests and diagnostics)."""
    idx = np.asarray(nbrs_idx)
    i, k = np.nonzero(idx < n)
    j = idx[i, k]
    if cutoff is not None:
        d = np.asarray(domain.pair_displacement(jnp.asarray(x), jnp.asarray(idx)))[i, k]
        keep = np.linalg.norm(d, axis=-1) < cutoff
        i, j = i[keep], j[keep]
    return set(zip(i.tolist(), j.tolist()))


def brute_force_pairs(x, domain: Domain, cutoff: float):
    """All ordered pairs ``i != j`` closer than ``cutoff``, by an O(N^2) scan (host)."""
    x = np.asarray(x, dtype=np.float64)
    d = x[:, None, :] - x[None, :, :]
    if domain.periodic:
        side = np.asarray(domain.side, dtype=np.float64)
        d = d - side * np.round(d / side)
    r = np.linalg.norm(d, axis=-1)
    np.fill_diagonal(r, np.inf)
    i, j = np.nonzero(r < cutoff)
    return set(zip(i.tolist(), j.tolist()))
