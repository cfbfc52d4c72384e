"""Gradients through whole runs against central finite differences (float64), checkpointing,
and ensembles (vmap; sharding over two host devices in a subprocess)."""
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from isph_jax.metrics import kinetic_energy
from isph_jax import build_scene
import isph_jax as ij
from isph_jax import scene_function
from isph_jax.differentiable import (ensemble, neighbor_overflow, rollout,
                                     smoothed_phase_volume)
from isph_jax.params import ParameterError

jax.config.update("jax_enable_x64", True)



def central_difference(f, x, rel):
    h = rel * abs(x)
    return (f(x + h) - f(x - h)) / (2 * h)


@pytest.fixture(scope="module")
def tgv_fn():
    # cg_tol 1e-12: the finite difference differentiates the *approximate* CG solution;
    # at the default 1e-6 its solver error over the FD step (1e-4 relative) would swamp
    # the comparison.  20 steps = 20 pressure solves differentiated implicitly.
    fn, th0 = scene_function("tgv", wrt=("phases.0.mu",), nx=20, n_steps=20, cg_tol=1e-12)
    return fn, th0


@pytest.mark.slow
def test_grad_ke_wrt_viscosity_matches_finite_differences(tgv_fn):
    fn, th0 = tgv_fn
    loss = jax.jit(lambda th: kinetic_energy(fn(th)[0]))
    g = float(jax.jit(jax.grad(loss))(th0)["phases.0.mu"])
    fd = float(central_difference(lambda nu: loss({"phases.0.mu": nu}), th0["phases.0.mu"], 1e-4))
    # measured 6.6e-10; the bound is 1e-4
    assert abs(g - fd) / abs(fd) < 1e-4, (g, fd)
    assert g < 0  # more viscosity, less kinetic energy
    assert not neighbor_overflow(fn(th0)[0])


@pytest.mark.slow
def test_checkpointed_gradient_is_the_same(tgv_fn):
    fn, th0 = tgv_fn
    fn_ck, _ = scene_function("tgv", wrt=("phases.0.mu",), nx=20, n_steps=20, cg_tol=1e-12,
                              adjoint=ij.Reverse(checkpoint_every=5))
    g = jax.jit(jax.grad(lambda th: kinetic_energy(fn(th)[0])))(th0)["phases.0.mu"]
    g_ck = jax.jit(jax.grad(lambda th: kinetic_energy(fn_ck(th)[0])))(th0)["phases.0.mu"]
    assert abs(float(g - g_ck)) <= 1e-10 * abs(float(g))  # recomputation, same arithmetic
    with pytest.raises(ParameterError, match="Reverse.checkpoint_every: must divide"):
        scene_function("tgv", wrt=("phases.0.mu",), nx=20, n_steps=20,
                       adjoint=ij.Reverse(checkpoint_every=7))


def test_grad_smoothed_volume_wrt_shift_c_matches_finite_differences():
    fn, th0 = scene_function("tg-transport", wrt=("solver.shifting.c",), nx=30, n_steps=50)
    loss = jax.jit(lambda th: smoothed_phase_volume(fn(th)[0], eps=1.0 / 30))
    g = float(jax.jit(jax.grad(loss))(th0)["solver.shifting.c"])
    fd = float(central_difference(lambda c: loss({"solver.shifting.c": c}), th0["solver.shifting.c"], 1e-4))
    # measured 2e-9 at a 1e-4 step (limiter and max() are piecewise linear: a much
    # larger step, 1e-2, straddles a kink and differs by 10 %)
    assert abs(g - fd) / abs(fd) < 1e-4, (g, fd)


@pytest.mark.slow
def test_grad_wrt_initial_velocity_through_ten_solves():
    # directional derivative of KE after 10 ISPH steps along a perturbation of v0
    fn, th0 = scene_function("tgv", wrt=("phases.0.mu",), nx=16, n_steps=10, cg_tol=1e-12)
    setup, _ = build_scene("tgv", nx=16, cg_tol=1e-12)
    s0, step = setup.make(th0)
    rng = np.random.default_rng(0)
    # the lattice TGV has many particles tied at the maximum speed (Xu's alpha uses
    # V_max), a kink of max(); a small random base perturbation breaks the ties
    s0 = s0.replace(v=s0.v + 0.01 * jnp.asarray(rng.standard_normal(s0.v.shape)))
    dv = jnp.asarray(rng.standard_normal(s0.v.shape)) * 0.01

    def loss(eps):
        s, _ = rollout(step, s0.replace(v=s0.v + eps * dv), n_steps=10)
        return kinetic_energy(s)

    g = float(jax.jit(jax.grad(loss))(0.0))
    f = jax.jit(loss)
    fd = float((f(1e-4) - f(-1e-4)) / 2e-4)
    assert abs(g - fd) / abs(fd) < 1e-4, (g, fd)


@pytest.mark.slow
def test_grad_wrt_body_force_matches_finite_differences():
    # a uniform body force on the periodic vortex: d(mean u_x after 10 steps)/d g_x is
    # about the elapsed time (10 dt) plus what shifting and viscosity make of it
    fn, th0 = scene_function("tgv", wrt=("body_force",), nx=16, n_steps=10, cg_tol=1e-12)

    def mean_u(gx):
        s = fn({"body_force": jnp.asarray([gx, 0.0])})[0]
        return jnp.mean(s.v[:, 0])

    g = float(jax.jit(jax.grad(mean_u))(0.05))
    f = jax.jit(mean_u)
    fd = float((f(0.05 + 1e-5) - f(0.05 - 1e-5)) / 2e-5)
    assert abs(g - fd) / abs(fd) < 1e-4, (g, fd)
    dt = build_scene("tgv", nx=16)[0].dt
    assert abs(g / (10 * dt) - 1) < 0.05


def test_unknown_wrt_is_refused_before_tracing():
    with pytest.raises(ParameterError, match="wrt"):
        scene_function("tgv", wrt=("viscosity",), nx=16)


def test_vmapped_ensemble_equals_separate_runs(tgv_fn):
    fn, th0 = scene_function("tgv", wrt=("phases.0.mu",), nx=16, n_steps=5)
    nus = jnp.asarray([0.005, 0.01, 0.02, 0.04])
    batch = ensemble(lambda th: kinetic_energy(fn(th)[0]), devices=jax.devices()[:1])({"phases.0.mu": nus})
    single = [float(jax.jit(lambda th: kinetic_energy(fn(th)[0]))({"phases.0.mu": nu})) for nu in nus]
    np.testing.assert_allclose(np.asarray(batch), single, rtol=1e-10)
    assert np.all(np.diff(np.asarray(batch)) < 0)


@pytest.mark.slow
def test_sharded_ensemble_on_two_host_devices():
    code = textwrap.dedent("""
        import jax, jax.numpy as jnp, numpy as np
        jax.config.update("jax_enable_x64", True)
        from isph_jax import scene_function
        from isph_jax.differentiable import ensemble
        assert len(jax.devices()) == 2, jax.devices()
        fn, _ = scene_function("tgv", wrt=("phases.0.mu",), nx=16, n_steps=5)
        def energy(th):
            s = fn(th)[0]
            return 0.5 * jnp.sum(s.volume * jnp.sum(s.v**2, axis=1))
        nus = jnp.asarray([0.005, 0.01, 0.02, 0.04])
        out = ensemble(energy)({"phases.0.mu": nus})
        assert len(out.sharding.device_set) == 2, out.sharding
        ref = ensemble(energy, devices=jax.devices()[:1])({"phases.0.mu": nus})
        np.testing.assert_allclose(np.asarray(out), np.asarray(ref), rtol=1e-10)
        print("OK", out.sharding)
    """)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0 and "OK" in r.stdout, r.stderr[-3000:]
