"""Gradients over whole runs (the frozen-stage modes, forward mode) and the growth of
sensitivities per stage, at reduced size (``benchmarks/gradient_growth.py`` and
``benchmarks/viscosity_fit.py``, ``shift_fit.py`` and ``shift_fit_whole.py`` run
them at full size)."""
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from isph_jax.metrics import kinetic_energy
from isph_jax.api import build_scene
from isph_jax import scene_function
from isph_jax.differentiable import Forward, Reverse, freeze_links, value_and_grad
from isph_jax.params import ParameterError
from isph_jax.stages import freeze

jax.config.update("jax_enable_x64", True)
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "benchmarks"))

NU = "phases.0.mu"
C = "solver.shifting.c"



def _shift_inputs():
    setup, _ = build_scene("tgv", nx=16, perturb=0.2, seed=3)
    step = setup.chain
    state, carries = setup.state, step.init(setup.state)
    for link in step.links:  # run up to the shift
        if link.name == "shift":
            return setup, link, state, carries
        state, carries[link.name] = link.apply(state, carries[link.name], carries)


@pytest.mark.slow
def test_freeze_keeps_values_and_gives_the_identity_jacobian():
    setup, shift, state, carries = _shift_inputs()
    frozen = freeze(shift)
    out, dxs = shift.apply(state, carries["shift"], carries)
    out_f, dxs_f = frozen.apply(state, carries["shift"], carries)
    # x + (x' - x) against x': round-off of positions of order 1
    np.testing.assert_allclose(out_f.x, out.x, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(dxs_f, dxs)
    tangent = jnp.asarray(np.random.default_rng(0).standard_normal(state.x.shape))
    refresh = setup.chain["neighbors"]  # the shift reads the pair geometry it leaves

    def move(f):
        def x_after(x):
            s, _ = refresh.apply(state.replace(x=x), carries["neighbors"], carries)
            return f.apply(s, carries["shift"], carries)[0].x
        return x_after
    _, t_plain = jax.jvp(move(shift), (state.x,), (tangent,))
    _, t_frozen = jax.jvp(move(frozen), (state.x,), (tangent,))
    np.testing.assert_allclose(t_frozen, tangent, rtol=0, atol=1e-14)  # the identity
    # the shift's own Jacobian is not the identity: the test can tell them apart
    assert float(jnp.max(jnp.abs(t_plain - tangent))) > 1e-3


@pytest.mark.slow
def test_frozen_shift_keeps_its_dependence_on_c():
    # d(frozen shift)/dC equals the plain shift's at fixed positions: the displacement is
    # linear in C, so both are dxs / C
    fn_plain, th = scene_function("tg-transport", wrt=(C,), nx=20, n_steps=1)
    fn_frozen, _ = scene_function("tg-transport", wrt=(C,), nx=20, n_steps=1,
                                  frozen=("shift",))
    x = lambda fn: (lambda c: fn({C: c})[0].x)  # noqa: E731
    _, d_plain = jax.jvp(x(fn_plain), (th[C],), (1.0,))
    _, d_frozen = jax.jvp(x(fn_frozen), (th[C],), (1.0,))
    assert float(jnp.max(jnp.abs(d_plain))) > 0
    np.testing.assert_allclose(d_frozen, d_plain, rtol=1e-9, atol=1e-14)


def test_frozen_names_are_checked_before_tracing():
    with pytest.raises(ParameterError, match="frozen: must be among the chain's links"):
        scene_function("tgv", wrt=(NU,), nx=16, n_steps=2, frozen=("shfit",))
    setup, _ = build_scene("tgv", nx=16)
    ch = freeze_links(setup.chain, ("neighbors",))
    assert ch.names == setup.chain.names  # the twice-used refresh stays one link


@pytest.mark.slow
def test_forward_mode_equals_reverse_mode():
    fn, th = scene_function("tgv", wrt=(NU,), nx=16, n_steps=10, cg_tol=1e-12)
    loss = lambda t: kinetic_energy(fn(t)[0])  # noqa: E731
    v_r, g_r = jax.jit(value_and_grad(loss))(th)
    v_f, g_f = jax.jit(value_and_grad(loss, adjoint=Forward()))(th)
    assert float(v_r) == pytest.approx(float(v_f), rel=1e-12)
    # the same derivative by two accumulation orders: round-off of the CG solves (1e-12)
    assert float(g_f[NU]) == pytest.approx(float(g_r[NU]), rel=1e-7)
    with pytest.raises(ParameterError, match="adjoint: must be Reverse"):
        value_and_grad(loss, adjoint="forward")


@pytest.mark.slow
def test_the_shift_carries_the_growth_of_sensitivities():
    # tgv nx = 20 at its defaults, 100 steps (t = 0.625): a random (x, v) tangent grows
    # by 1e3.4 with every stage differentiated (FTLE 12.6 per unit time, measured) and by
    # 1e0.97 with the shift frozen (3.6); the paper's plain ISPH over its 100 steps
    # (t = 1.25) 1e4.6 (8.5); at nx = 50 see benchmarks/RESULTS.md.  Bound: the frozen
    # shift's exponent below half the exact one.
    from gradient_growth import tangent_growth
    plain = tangent_growth("tgv", nx=20, n_steps=100)
    frozen = tangent_growth("tgv", nx=20, n_steps=100, frozen=("shift",))
    assert not plain["neighbor_overflow"] and not frozen["neighbor_overflow"]
    assert plain["ftle"] > 4.0
    assert frozen["ftle"] < 0.5 * plain["ftle"]


def test_ensemble_gradient_is_the_members_mean_with_its_standard_error():
    from isph_jax.differentiable import ensemble_value_and_grad
    # members J_k = (a - k)^2, k = 0, 1, 2: grads 2(a - k); mean 2(a - 1), sample std 2
    losses = [lambda th, k=k: (th["a"] - k) ** 2 for k in range(3)]
    for adjoint in (Reverse(), Forward()):
        j, g, se = ensemble_value_and_grad(losses, adjoint=adjoint)({"a": 0.5})
        np.testing.assert_allclose(j, (0.25 + 0.25 + 2.25) / 3)
        np.testing.assert_allclose(g["a"], 2 * (0.5 - 1))
        np.testing.assert_allclose(se["a"], 2 / np.sqrt(3))
    with pytest.raises(ParameterError, match="losses"):
        ensemble_value_and_grad(losses[:1])


@pytest.mark.slow
def test_reverse_pass_recomputes_steps_instead_of_storing_them():
    """rollout's per-step checkpoint (keeping the CG solutions and neighbour lists):
    the same gradient as a plain scan that stores every intermediate, in a fraction of
    its memory (tgv nx = 50: 0.16 GB against 4.5 GB over 50 steps)."""
    import contextlib

    from gradient_cost import _stored_intermediates  # benchmarks/: the plain scan

    out = {}
    for label, context in (("checkpointed", contextlib.nullcontext),
                           ("plain", _stored_intermediates)):
        with context():
            fn, th = scene_function("tgv", wrt=(NU,), nx=16, n_steps=10, cg_tol=1e-12)
            vg = jax.jit(jax.value_and_grad(lambda t: kinetic_energy(fn(t)[0])))
            temp = vg.lower(th).compile().memory_analysis().temp_size_in_bytes
            out[label] = (vg(th)[1][NU], temp)
    # the same derivative to round-off (a tight CG: 1e-12)
    np.testing.assert_allclose(out["checkpointed"][0], out["plain"][0], rtol=1e-8)
    # at nx = 16 over 10 steps the stored pair arrays are most of the plain program's
    # temporaries: measured 9.1 MB against 97 MB (10.7x); 3x leaves room for other XLA
    # versions' buffer assignment
    assert out["checkpointed"][1] * 3 < out["plain"][1], out


@pytest.mark.slow
def test_a_gradient_window_restarts_the_sensitivities_and_keeps_the_values():
    """``Reverse(window=W)``: each observation is differentiated through at most the W
    steps before it, the values are the plain run's.  The observation after the first
    window of a 2W-step run has the gradient of a W-step run (same start, same steps);
    the final state's is that of its last W steps alone, so it differs from the whole
    run's."""
    obs = lambda s: {"ke": kinetic_energy(s)}  # noqa: E731
    kw = dict(wrt=(NU,), nx=16, cg_tol=1e-12, observe=obs)
    fns = {"window": scene_function("tgv", n_steps=10, adjoint=Reverse(window=5), **kw),
           "whole": scene_function("tgv", n_steps=10, **kw),
           "short": scene_function("tgv", n_steps=5, **kw)}
    ke, dke = {}, {}
    for k, (fn, th) in fns.items():  # forward mode: the whole history's derivative at once
        tangent = {NU: jnp.ones_like(th[NU])}
        ke[k], dke[k] = (np.asarray(a) for a in jax.jit(
            lambda t, fn=fn: jax.jvp(lambda u: fn(u)[1]["ke"], (t,), (tangent,)))(th))
    np.testing.assert_array_equal(ke["window"], ke["whole"])
    assert dke["window"][4] == pytest.approx(dke["short"][4], rel=1e-10)
    # the last window's own share: the same sign, a smaller magnitude (KE falls with nu
    # over every window; measured 0.51 of the whole run's at nx = 16)
    assert 0 < dke["window"][9] / dke["whole"][9] < 0.9
    # reverse mode windows the same way
    fw, th = fns["window"]
    g = jax.jit(jax.grad(lambda t: fw(t)[1]["ke"][9]))(th)[NU]
    assert float(g) == pytest.approx(float(dke["window"][9]), rel=1e-7)
    with pytest.raises(ParameterError, match=r"Reverse.window: must be in \[1, n_steps=10\]"):
        scene_function("tgv", n_steps=10, adjoint=Reverse(window=11), **kw)


def test_soft_surrogates_keep_the_value_and_spread_the_derivative():
    from isph_jax.surrogate import clip_with_soft_derivative, max_with_soft_derivative
    q = jnp.asarray([1.0, 0.99, 0.5, 0.0])
    dq = jnp.asarray([1.0, 2.0, 3.0, 4.0])
    v, d = jax.jvp(lambda a: max_with_soft_derivative(a, 0.05), (q,), (dq,))
    assert float(v) == 1.0
    w = jax.nn.softmax((q - 1.0) / 0.05)  # the soft maximum's weights, tau = width * max
    assert float(d) == pytest.approx(float(jnp.sum(w * dq)), rel=1e-14)
    assert 1.0 < float(d) < 2.0  # shared by the two values within the width
    _, d0 = jax.jvp(lambda a: max_with_soft_derivative(a, 1e-6), (q,), (dq,))
    assert float(d0) == pytest.approx(1.0, abs=1e-12)  # width -> 0: the one-hot derivative
    g = jax.grad(lambda a: max_with_soft_derivative(a, 0.05))(q)  # reverse mode transposes it
    np.testing.assert_allclose(g, w, rtol=1e-14)

    lo, hi = jnp.zeros(3), jnp.ones(3)
    f = jnp.asarray([0.5, -3.0, 1.0])  # inside, far below, on the upper bound
    out, t = jax.jvp(lambda a, b, c: clip_with_soft_derivative(a, b, c, 0.05),
                     (f, lo, hi), (jnp.ones(3), 2 * jnp.ones(3), 3 * jnp.ones(3)))
    np.testing.assert_array_equal(out, jnp.clip(f, lo, hi))
    # inside: df; far below: dlo; on the bound: half of df and half of dhi; the inside
    # value sits 10 widths from either bound, so sigmoid(-10) = 4.5e-5 of each leaks in
    np.testing.assert_allclose(t, [1.0, 2.0, 2.0], atol=2e-4)


@pytest.mark.slow
def test_smoothed_runs_are_the_same_runs_with_a_nearby_derivative():
    """``smooth=("v_max", "limiter")`` changes no value of a run, and over a short
    horizon its derivative stays near the exact one (the exact agrees with finite
    differences to 1e-9 here)."""
    obj = lambda s: jnp.sum(jnp.where(s.fluid, s.phi**2, 0.0))  # noqa: E731
    kw = dict(wrt=(C,), nx=20, n_steps=40)
    runs = {m: scene_function("tg-transport", smooth=m, **kw) for m in
            ((), ("v_max",), ("v_max", "limiter"))}
    vals, ders = {}, {}
    for m, (fn, th) in runs.items():
        vals[m], ders[m] = (float(a) for a in jax.jit(
            lambda c, fn=fn: jax.jvp(lambda u: obj(fn({C: u})[0]), (c,), (1.0,)))(th[C]))
    assert len(set(vals.values())) == 1  # bit for bit
    exact = ders[()]
    for m in runs:
        if m:  # measured over 40 steps: 2.1e-5 (V_max), 5.7e-2 (both); a surrogate
            # differs from the one-hot / step derivative only where a value sits within
            # the width (0.05) of a switch.  Bounds: it acts (not the exact derivative
            # to round-off) and stays within 10 % (a 2x margin on the limiter's share)
            rel = abs(ders[m] - exact) / abs(exact)
            assert 1e-9 < rel < 0.1, (m, rel)
    fn, th = runs[("v_max", "limiter")]  # reverse mode takes the same surrogate
    g = jax.jit(jax.grad(lambda t: obj(fn(t)[0])))(th)[C]
    assert float(g) == pytest.approx(ders[("v_max", "limiter")], rel=1e-8)


def test_smoothing_is_checked_against_the_case_before_tracing():
    with pytest.raises(ParameterError, match="smooth: 'limiter' needs the Phi limiter"):
        scene_function("tgv", wrt=(NU,), nx=16, n_steps=2, smooth=("limiter",))
    with pytest.raises(ParameterError, match="smooth: must be among"):
        scene_function("tgv", wrt=(NU,), nx=16, n_steps=2, smooth=("vmax",))
    with pytest.raises(ParameterError, match=r"smooth_width: must be a number in \(0, 1\]"):
        scene_function("tgv", wrt=(NU,), nx=16, n_steps=2, smooth=("v_max",), smooth_width=0)
    with pytest.raises(ParameterError, match="smooth: 'v_max' needs Xu shifting"):
        scene_function("tgv", wrt=(NU,), nx=16, n_steps=2, smooth="v_max", shifting="fickian")
