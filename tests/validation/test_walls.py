"""Second-order walls and the lattice-normalised viscous term, at reduced size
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


def test_poiseuille_near_steady_state_second_order_walls_against_shepard():
    # nx = 16 to t = 4 (320 steps; the slowest mode is down to 2 %, the exact series
    # keeps it).  Measured: the scene's defaults 8.5e-5 of the peak, Shepard walls with
    # (2.7) as written 9.5e-3 (the first-order wall and the 0.6 % weak Morris term).
    # Bounds: 10x over the first, half the second.
    _, new = ij.run_scene("poiseuille", nx=16, t_end=4.0, figures=False)
    _, old = ij.run_scene("poiseuille", nx=16, t_end=4.0, figures=False,
                          wall_velocity="shepard", viscous_norm="paper")
    assert new["profile_l2_error"] < 1e-3
    assert old["profile_l2_error"] > 5e-3
    assert old["mean_flow_error"] > 0.01  # too fast: the walls felt too weakly


def test_the_series_starts_at_rest_and_ends_on_the_parabola():
    from isph_jax.scenes.poiseuille import exact_velocity

    y = np.linspace(0, 1, 11)
    np.testing.assert_allclose(exact_velocity(y, 0.0, nu=NU, g=G), 0.0, atol=1e-14)
    np.testing.assert_allclose(exact_velocity(y, 100.0, nu=NU, g=G),
                               G / (2 * NU) * y * (1 - y), atol=1e-6)
