"""The Taylor corrections after shifting (4.3)/(5.3) and the limiter on Φ's, and the
density-invariance source of the PPE."""
import jax.numpy as jnp
import numpy as np
import pytest

from isph_jax import build_scene
from isph_jax.kernels import QuinticSpline
from isph_jax.operators import pair_geometry
from isph_jax.params import ParameterError
from isph_jax.stages import correct_phi, shift_xu, sweep_classes
from isph_jax.stages.projection import pressure_project

from test_operators import PERIODIC, _setup


def _state(nx, phi, eps_rel=0.2, seed=0, shift=0.1):
    setup, _ = build_scene("tg-transport", nx=nx)
    x, pairs, vol, dx = _setup(nx, eps_rel, seed=seed)
    rng = np.random.default_rng(seed + 1)
    s = setup.state.replace(x=x, pairs=pairs, volume=vol, phi=phi(x))
    return s, jnp.asarray(shift * dx * rng.uniform(-1, 1, x.shape)), dx


def _correct(stage, s, shift):
    """One application of a Taylor-correction stage reading ``shift`` from the link
    named "shift", as it does in a chain."""
    return stage(s, links={"shift": shift})[0]


def test_limiter_is_inactive_on_a_smooth_field():
    # the corrected gradient is exact for a linear field, so the shifted value lies
    # between neighbour values and the limiter must not touch it
    s, shift, dx = _state(30, lambda x: 0.3 * x[:, 0] - 0.7 * x[:, 1])
    free = _correct(correct_phi(limit_radius=None), s, shift).phi
    lim = _correct(correct_phi(limit_radius=1.5 * dx), s, shift).phi
    # periodic wrap makes a linear field discontinuous at the seam: interior only
    inner = np.all((np.asarray(s.x) > 4 * dx) & (np.asarray(s.x) < 1 - 4 * dx), axis=1)
    assert float(jnp.max(jnp.abs(free - lim)[inner])) == 0.0
    # and the correction is (5.3) itself: Φ of a linear field moves by dx . grad Φ
    want = s.phi + shift @ jnp.asarray([0.3, -0.7])
    assert float(jnp.max(jnp.abs(free - want)[inner])) < 1e-12


def test_limiter_keeps_a_noisy_field_bounded():
    # particle-scale noise: the bare update (a forward-Euler centred advection step)
    # amplifies it; the limited one obeys a local maximum principle, so the field's
    # range can never grow.  Repeated corrections with fresh random shifts.
    rng = np.random.default_rng(3)
    s0, _, dx = _state(24, lambda x: 0.05 * jnp.asarray(rng.standard_normal(x.shape[0])))
    lo, hi = float(s0.phi.min()), float(s0.phi.max())
    free, lim = correct_phi(limit_radius=None), correct_phi(limit_radius=1.5 * dx)
    a, b = s0, s0
    for k in range(30):
        sh = jnp.asarray(0.3 * dx * rng.uniform(-1, 1, s0.x.shape))
        a = _correct(free, a, sh)
        b = _correct(lim, b, sh)
    assert float(b.phi.min()) >= lo and float(b.phi.max()) <= hi
    # the bare update's range grows (measured 0.167 -> 0.373 in these 30 steps)
    assert float(jnp.max(jnp.abs(a.phi))) > 1.5 * max(abs(lo), hi)


def test_density_source_pushes_particles_apart_where_packed():
    # a fluid at rest with a compressed patch: the divergence-only PPE sees no source
    # and leaves the pressure zero; the density-invariance source gives a pressure
    # maximum in the patch whose gradient points the velocity outwards.
    nx = 24
    dx = 1.0 / nx
    x, _, vol, _ = _setup(nx, 0.0)
    c = jnp.asarray([0.5, 0.5])
    d = x - c
    r = jnp.linalg.norm(d, axis=1, keepdims=True)
    x = c + d * jnp.where(r < 0.2, 0.85 + 0.75 * r, 1.0)  # squeeze the centre
    k = QuinticSpline(h=dx)
    setup, _ = build_scene("tgv", nx=nx)
    nbrs = setup.neighbors.allocate(x)
    s = setup.state.replace(x=x, v=jnp.zeros_like(x), nbrs=nbrs,
                            pairs=pair_geometry(x, nbrs.idx, domain=PERIODIC, kernel=k))
    kw = dict(dt=0.01, h=dx, w0=float(k.w(0.0)), n0=k.lattice_sum(dx))
    plain = pressure_project(**kw)(s)[0]
    assert float(jnp.max(jnp.abs(plain.v))) < 1e-9  # round-off of a zero source
    relaxed = pressure_project(density_relaxation=0.05, **kw)(s)[0]
    ring = (r[:, 0] > 0.08) & (r[:, 0] < 0.2)
    radial = jnp.sum(relaxed.v * d, axis=1)
    assert float(jnp.mean(jnp.where(ring, radial > 0, 0.0)) / jnp.mean(ring)) > 0.9
    assert float(relaxed.p[jnp.argmin(r[:, 0])]) > float(jnp.mean(relaxed.p)) 


def _shift_reference(x, j, mask, scale, rows_by_class):
    """Numpy reference of the class-by-class Xu sweep on the unit periodic square."""
    x = np.array(x)
    for rows in rows_by_class:
        d = x[rows][:, None, :] - x[np.minimum(j[rows], len(x) - 1)]
        d = np.mod(d + 0.5, 1.0) - 0.5
        r = np.sqrt(np.sum(d**2, axis=-1))
        m = mask[rows]
        xbar = np.sum(np.where(m, r, 0.0), axis=1) / np.sum(m, axis=1)
        s = np.sum(np.where(m, 1.0 / np.where(m, r, 1.0) ** 3, 0.0)[..., None] * d, axis=1)
        x[rows] = np.mod(x[rows] + scale * xbar[:, None] ** 2 * s, 1.0)
    return x


def test_shift_sweep_classes_match_a_sequential_reference():
    # a disordered periodic cloud: one class is the simultaneous shift; two classes move
    # the second half on the positions the first half left (the reference recomputes
    # every pair distance in numpy)
    s, _, dx = _state(20, lambda x: x[:, 0] * 0, eps_rel=0.3, shift=0.0)
    s = s.replace(v=jnp.ones_like(s.x) * jnp.asarray([0.6, -0.8]))  # V_max = 1
    c, dt = 0.04, 0.01
    dom = PERIODIC
    j, mask = np.asarray(s.pairs.j), np.asarray(s.pairs.mask)
    scale = c * 1.0 * dt
    n = s.x.shape[0]
    jacobi, jacobi_dx = shift_xu(c=c, dt=dt, domain=dom)(s)
    one, _ = shift_xu(c=c, dt=dt, domain=dom, classes=np.zeros(n, int))(s)
    np.testing.assert_allclose(np.asarray(one.x), np.asarray(jacobi.x), atol=1e-15)
    np.testing.assert_allclose(np.asarray(jacobi.x),
                               _shift_reference(s.x, j, mask, scale, [np.arange(n)]), atol=1e-14)
    cls = sweep_classes(n, 2, seed=5)
    assert abs(int(np.sum(cls == 0)) - int(np.sum(cls == 1))) <= 1 and sweep_classes(n, 1) is None
    two, two_dx = shift_xu(c=c, dt=dt, domain=dom, classes=cls)(s)
    halves = [np.flatnonzero(cls == 0), np.flatnonzero(cls == 1)]
    want = _shift_reference(s.x, j, mask, scale, halves)
    np.testing.assert_allclose(np.asarray(two.x), want, atol=1e-14)
    # the sweep differs from the simultaneous shift (the test can fail) ...
    assert float(jnp.max(jnp.abs(two.x - jacobi.x))) > 1e-3 * float(jnp.max(jnp.abs(jacobi_dx)))
    # ... and the stage's carry is each particle's own displacement
    np.testing.assert_allclose(np.asarray(dom.shift(s.x, two_dx)), np.asarray(two.x), atol=1e-15)


def test_shift_classes_is_validated_before_building():
    with pytest.raises(ParameterError, match="shift_classes"):
        build_scene("tgv", nx=16, shift_classes=0)
