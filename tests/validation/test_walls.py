"""Second-order walls and the normalised viscous term, at reduced size
(``benchmarks/walls.py`` runs Poiseuille flow at nx = 20, 40, 80)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

import isph_jax as ij  # noqa: E402
from isph_jax.kernels import QuinticSpline  # noqa: E402
from isph_jax.operators import ETA2, pair_geometry, viscous_morris  # noqa: E402
from isph_jax.paths import with_settings  # noqa: E402
from isph_jax.scenes import get_scene  # noqa: E402

NU, G = 0.1, 1.0


def _quadratic_state(**changes):
    """The poiseuille setup (nx = 20) with the fluid and the walls on the exact steady
    profile u = g y (1 - y) / (2 nu), and its pairs."""
    case = get_scene("poiseuille")(nx=20)
    setup = ij.build(with_settings(case, changes) if changes else case)
    s = setup.state
    y = s.x[:, 1]
    u = G / (2 * NU) * y * (1 - y)
    s = s.replace(v=jnp.stack([u, 0 * u], 1))
    nb = setup.neighbors.allocate(s.x)
    return setup, s.replace(pairs=pair_geometry(s.x, nb.idx, domain=setup.domain,
                                                 kernel=setup.kernel))


def test_the_morris_term_is_0_6_percent_weak_on_the_lattice_and_the_norm_fixes_it():
    lam = QuinticSpline(h=1.0, dim=2).laplacian_lattice_factor(1.0, ETA2)
    assert lam == pytest.approx(0.993963, abs=1e-6)  # eta^2 = 0.01 h^2 at h = dx
    assert QuinticSpline(h=1.0, dim=2).laplacian_lattice_factor(1.0, 0.0) == pytest.approx(
        1.0, abs=1e-3)  # without eta the lattice sum is the integral to 0.08 %
    setup, s = _quadratic_state()
    acc = viscous_morris(s.v, s.pairs, volume=s.volume, rho=s.rho, mu=s.mu, h=setup.kernel.h)
    inner = np.asarray(s.fluid) & (np.abs(np.asarray(s.x[:, 1]) - 0.5) < 0.3)
    # the exact Laplacian of the profile is -g / nu: (1/rho) div(mu grad u) = -g
    np.testing.assert_allclose(np.asarray(acc[:, 0])[inner], -G * lam, rtol=1e-10)


def test_the_sheared_factor_is_the_lattice_sum_averaged_over_sliding_rows():
    # the rows of a shear flow u(y) slide past each other along x: averaged over the
    # rows' offsets, the Morris term of y^2 / 2 is the sum along x made an integral.
    # Checked against 4000 random offsets of the six rows around a particle (its own
    # row stays put; the per-sample spread is 3e-4, so the mean is good to 1e-5: bound
    # 4e-5), and against the aligned lattice, 0.076 % stronger (the steady Poiseuille
    # flow's 0.075 % with the lattice constant, benchmarks/RESULTS.md, "Walls").
    kern = QuinticSpline(h=1.0, dim=2)
    sheared = kern.laplacian_lattice_factor(1.0, ETA2, sheared=True)
    rng = np.random.default_rng(7)
    offsets = rng.uniform(0.0, 1.0, (4000, 7))
    offsets[:, 3] = 0.0  # the particle's own row
    col = np.arange(-4, 5, dtype=float)
    px = (col[None, None, :] + offsets[:, :, None]).reshape(len(offsets), -1)
    py = np.broadcast_to(np.arange(-3, 4, dtype=float)[None, :, None], (len(offsets), 7, 9)
                         ).reshape(len(offsets), -1)
    r = np.hypot(px, py)
    keep = (r > 0) & (r < kern.support)
    rs = np.where(keep, r, 1.0)
    term = np.where(keep, -rs * np.asarray(kern.dw_dr(rs)) / (rs**2 + ETA2) * py**2, 0.0)
    assert np.mean(term.sum(axis=1)) == pytest.approx(sheared, abs=4e-5)
    assert kern.laplacian_lattice_factor(1.0, ETA2) / sheared == pytest.approx(1.000758,
                                                                               abs=2e-6)


def test_taylor_walls_extend_a_quadratic_profile_exactly():
    setup, s = _quadratic_state()  # the scene's defaults: wall_velocity = "taylor"
    out, _ = setup.chain["wall_velocity"].apply(s, None, None)
    wall = ~np.asarray(s.fluid)
    seen = np.asarray(jnp.sum(jnp.where(s.pairs.mask & s.fluid[s.pairs.j], s.pairs.w, 0.0),
                              axis=1)) > 0
    y = np.asarray(s.x[:, 1])
    exact = G / (2 * NU) * y * (1 - y)  # the profile continued into the wall
    got = np.asarray(out.v[:, 0])
    np.testing.assert_allclose(got[wall & seen], exact[wall & seen], atol=1e-12)
    # Adami's Shepard mirror 2 u_w - <u> is off by O(dx) there
    setup2, s2 = _quadratic_state(**{"solver.wall_velocity": "shepard"})
    old = np.asarray(setup2.chain["wall_velocity"].apply(s2, None, None)[0].v[:, 0])
    assert np.max(np.abs(old[wall & seen] - exact[wall & seen])) > 0.05


def test_poiseuille_start_up_converges_at_second_order():
    # nx = 10 and 20 (a section 1 long) to t = 1, the scene's defaults (Taylor walls,
    # the sheared norm, Crank-Nicolson).  Measured 2.85e-3 -> 7.2e-4 of the peak (ratio
    # 3.97; 3.95 from nx = 12 to 24); backward Euler with the same norm 5.13e-3 ->
    # 1.95e-3 (ratio 2.63: its first-order time error; with the lattice constant, the
    # scene's defaults before, 2.76).  Bounds: the ratio above 3.5 (the target
    # for second order), and backward Euler's below it.
    def error(nx, **kw):
        return ij.run_scene("poiseuille", nx=nx, t_end=1.0, length=1.0, figures=False,
                            **kw)[1]["profile_l2_error"]

    assert error(10) / error(20) > 3.5
    assert error(10, viscous="implicit") / error(20, viscous="implicit") < 3.5


def test_poiseuille_near_steady_state_second_order_walls_against_shepard():
    # nx = 16 to t = 4 (320 steps; the slowest mode is down to 2 %, the exact series
    # keeps it).  Measured: the scene's defaults 2.4e-4 of the peak, Shepard walls with
    # (2.7) as written 9.5e-3 (the first-order wall and the 0.6 % weak Morris term).
    # Bounds: 4x over the first, half the second.
    _, new = ij.run_scene("poiseuille", nx=16, t_end=4.0, figures=False)
    _, old = ij.run_scene("poiseuille", nx=16, t_end=4.0, figures=False,
                          wall_velocity="shepard", viscous_norm="paper", viscous="implicit")
    assert new["profile_l2_error"] < 1e-3
    assert old["profile_l2_error"] > 5e-3
    assert old["mean_flow_error"] > 0.01  # too fast: the walls felt too weakly


def test_the_series_starts_at_rest_and_ends_on_the_parabola():
    from isph_jax.scenes.poiseuille import exact_velocity

    y = np.linspace(0, 1, 11)
    np.testing.assert_allclose(exact_velocity(y, 0.0, nu=NU, g=G), 0.0, atol=1e-14)
    np.testing.assert_allclose(exact_velocity(y, 100.0, nu=NU, g=G),
                               G / (2 * NU) * y * (1 - y), atol=1e-6)
