"""jax-md neighbour lists: completeness, skin, and overflow handling."""
import jax.numpy as jnp
import numpy as np
import pytest

from isph_jax.domain import Domain
from isph_jax.neighbors import Neighbors, brute_force_pairs, pair_set
from isph_jax.run import simulate
from isph_jax.stages import advance_clock, advect_rk4, chain, refresh_neighbors
from isph_jax.kernels import QuinticSpline
from isph_jax.state import FLUID, State
from isph_jax.walls import BoxWalls, lattice


def test_allocation_matches_brute_force_periodic_and_walled():
    dx = 1 / 24
    rng = np.random.default_rng(0)
    x = lattice((0, 0), (1, 1), dx) + 0.3 * dx * rng.uniform(-1, 1, (576, 2))
    per = Domain((0.0, 0.0), (1.0, 1.0), periodic=True)
    nb = Neighbors(domain=per, cutoff=3 * dx, skin=0.5 * dx)
    xs = jnp.asarray(x % 1.0)
    nbrs = nb.allocate(xs)
    assert pair_set(nbrs.idx, 576, xs, per, 3 * dx) == brute_force_pairs(xs, per, 3 * dx)
    walls = BoxWalls.for_kernel((0, 0), (1, 1), dx=dx, support=3 * dx)
    xw = jnp.asarray(np.concatenate([x, walls.particles()]))
    dom = Domain(walls.outer_lo, walls.outer_hi, periodic=False)
    # wall particles sit on an exact lattice: a cutoff of 2.9 dx keeps every pair
    # distance away from the cutoff (at exactly r = 3 dx, r^2 < rc^2 is a rounding tie)
    rc = 2.9 * dx
    nbw = Neighbors(domain=dom, cutoff=rc).allocate(xw)
    n = xw.shape[0]
    assert pair_set(nbw.idx, n, xw, dom, rc) == brute_force_pairs(xw, dom, rc)


@pytest.mark.slow
def test_compression_overflow_is_reallocated_and_nothing_dropped():
    """Particles in a converging flow u = -a (x - 1/2): neighbour counts grow ~e^{2at}
    until the allocated capacity overflows; the runner must grow the list and re-run,
    and the final list must hold exactly the brute-force pairs."""
    nx = 20
    dx = 1.0 / nx
    domain = Domain((0.0, 0.0), (1.0, 1.0), periodic=False)
    k = QuinticSpline(h=dx)
    nb = Neighbors(domain=domain, cutoff=k.support, skin=0.3 * dx, capacity_multiplier=1.1)
    x = jnp.asarray(lattice((0, 0), (1, 1), dx))
    a, dt = 1.0, 0.01

    def field(p, t):
        return -a * (p - 0.5)

    step = chain(advect_rk4(velocity=field, dt=dt, domain=domain),
                 refresh_neighbors(neighbors=nb, kernel=k), advance_clock(dt=dt))
    nbrs0 = nb.allocate(x)
    n = x.shape[0]
    state = State(x=x, v=jnp.zeros_like(x), phi=None, kind=jnp.full(n, FLUID, jnp.int8),
                  volume=jnp.full(n, dx * dx), t=jnp.asarray(0.0), step=jnp.asarray(0),
                  nbrs=nbrs0)
    res = simulate(state, step, n_steps=60, neighbors=nb, save_every=10)
    # compressed by e^{-0.6} ~ 0.55 in each direction: ~3.3x the initial neighbour count
    assert res.reallocations >= 1
    assert res.state.nbrs.max_occupancy > nbrs0.max_occupancy
    assert not bool(res.state.nbrs.did_buffer_overflow)
    xf = res.state.x
    got = pair_set(res.state.nbrs.idx, n, xf, domain, k.support)
    assert got == brute_force_pairs(xf, domain, k.support)
    # rebuilds are counted and rarer than steps (Verlet skin)
    assert 0 < res.rebuilds < 60


def test_a_collapsed_configuration_is_a_clump_not_a_bigger_list():
    # a blow-up that puts every particle in one place would need a neighbourhood of all
    # N; growing to it made each later step O(N^2) (a Rayleigh-Taylor run sat > 13 min,
    # 5 GB).  Above CLUMP_LIMIT times the start's neighbours, grow refuses.
    from isph_jax.neighbors import CLUMP_LIMIT, Clumped

    dx = 1.0 / 40  # 12 x 12 cells: a 3 x 3 block holds about 100 of the 1600
    domain = Domain((0.0, 0.0), (1.0, 1.0), periodic=False)
    nb = Neighbors(domain=domain, cutoff=3 * dx, skin=0.3 * dx)
    x = jnp.asarray(lattice((0, 0), (1, 1), dx))
    nbrs = nb.allocate(x)
    grown = nb.grow(nbrs, x, 0.5 + 0.6 * (x - 0.5))  # compressed to 0.6: (1/0.6)^2 = 2.8x
    assert grown.max_occupancy > nbrs.max_occupancy
    with pytest.raises(Clumped) as err:
        nb.grow(nbrs, x, jnp.full_like(x, 0.5))
    assert err.value.seen > CLUMP_LIMIT * err.value.start
    # the refusal comes from a host count before any list is built for the collapse
    # (allocating one took O(N^2) memory), and non-finite positions are refused too
    assert "block of cells" in str(err.value)
    with pytest.raises(Clumped):
        nb.grow(nbrs, x, x * jnp.nan)


def _same_list(a, b) -> bool:
    import jax

    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(bool(jnp.all(u == v)) for u, v in zip(la, lb))


@pytest.mark.parametrize("dim,periodic,dtype", [(2, True, "float64"), (2, False, "float64"),
                                                (2, True, "float32"), (3, True, "float64")])
def test_update_is_jax_mds_update_index_for_index(dim, periodic, dtype):
    """``Neighbors.update`` rebuilds with its own compaction (``Neighbors.rebuild``); the
    list must be jax-md's ``nbrs.update`` leaf for leaf (indices in the same order,
    reference positions, error bits) whether the skin is exceeded or not, and set the
    same overflow bits when a compression needs more slots or more room per cell."""
    import jax

    from isph_jax import compilation

    nx = 12 if dim == 3 else 24
    dx = 1.0 / nx
    dom = Domain((0.0,) * dim, (1.0,) * dim, periodic=periodic)
    nb = Neighbors(domain=dom, cutoff=2.0 * dx, skin=0.5 * dx, capacity_multiplier=1.25)
    rng = np.random.default_rng(3)
    x0 = lattice((0.0,) * dim, (1.0,) * dim, dx) + 0.2 * dx * rng.uniform(-1, 1, (nx**dim, dim))
    x0 = jnp.asarray(np.clip(x0 % 1.0 if periodic else x0, 0.0, 1.0 - 1e-9), dtype)
    nbrs = nb.allocate(x0)
    from isph_jax import neighbors

    assert neighbors.OWN_REBUILD and nbrs.cell_list_fn is not None  # the path under test
    ours = compilation.jit(nb.update)
    theirs = compilation.jit(lambda n, x: n.update(nb._rel(x)))

    def moved(scale, squeeze=1.0):
        d = jnp.asarray(rng.normal(scale=scale * dx, size=x0.shape), dtype)
        x = 0.5 + squeeze * (x0 - 0.5) + d
        return jnp.clip(x % 1.0 if periodic else x, 0.0, 1.0 - 1e-9).astype(dtype)

    for x, rebuilt in ((moved(0.01), False), (moved(0.15), True), (moved(0.15), True)):
        a, b = ours(nbrs, x), theirs(nbrs, x)
        assert _same_list(a, b)
        assert bool(jnp.any(a.reference_position != nbrs.reference_position)) == rebuilt
        assert not bool(a.did_buffer_overflow)
    # squeezed to 60 %: more neighbours than slots, and more particles per cell
    x = moved(0.05, squeeze=0.6)
    a, b = ours(nbrs, x), theirs(nbrs, x)
    assert bool(a.did_buffer_overflow) and int(a.error.code) == int(b.error.code)
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)


def test_without_the_jax_md_names_the_update_is_jax_mds_own(monkeypatch):
    """A jax-md release without the names ``Neighbors.rebuild`` reads
    (``neighbors.OWN_REBUILD`` false) falls back to jax-md's own update: the same list."""
    from isph_jax import compilation, neighbors

    dx = 1.0 / 24
    dom = Domain((0.0, 0.0), (1.0, 1.0), periodic=True)
    nb = Neighbors(domain=dom, cutoff=2.0 * dx, skin=0.5 * dx)
    x0 = jnp.asarray(lattice((0.0, 0.0), (1.0, 1.0), dx) % 1.0)
    nbrs = nb.allocate(x0)
    x = (x0 + 0.3 * dx) % 1.0
    ours = compilation.jit(nb.update)(nbrs, x)
    monkeypatch.setattr(neighbors, "OWN_REBUILD", False)
    theirs = compilation.jit(lambda n, y: nb.update(n, y))(nbrs, x)
    assert _same_list(ours, theirs)
