"""The case API changed no result: the five shipped scenes, rebuilt on it, give the
metrics, final states and gradients that the code before it gave (commit 9bccad8),
at reduced size (``tests/data/pre_case_api_reference.json``, written by running these
same configurations there: ``run_scene(scene, figures=False, **params)``; the final-state
"fingerprint" is the sum, the sum of magnitudes and an index-weighted sum of each of
x, v, p, Φ).

To the bit: every final state, every gradient and every metric except one, because
the arithmetic of every stage is unchanged.  Within round-off: ``ke_rel_error`` of
``tgv``, whose kinetic energy is now the shared observation ``0.5 sum_i V_i |v_i|^2``
over fluid particles (summing the squared components) where the old scene summed the
squares of the speeds ``|v_i|`` (a square root and its square: 1e-15 relative).

The reference configurations land ``t_end`` on a whole number of stable steps: the
case API's time-step rule shortens the step so that a whole number of steps ends
exactly at ``t_end``, where the old cavity scenes rounded the step count instead
(the same ``dt`` whenever ``t_end / dt`` is a whole number, as at every default).
"""
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from isph_jax import run_scene, scene_function, smoothed_phase_volume

REF = json.load(open(os.path.join(os.path.dirname(__file__), "data",
                                  "pre_case_api_reference.json")))
CONFIGS = {
    "tg-transport/none": ("tg-transport", dict(nx=24, steps=30, dt=0.005, shifting="none")),
    "tg-transport/xu+phi": ("tg-transport", dict(nx=24, steps=30, dt=0.005)),
    "tg-transport/xu-classes": ("tg-transport", dict(nx=24, steps=30, dt=0.005,
                                                     phi_correction=False, shift_classes=3)),
    "single-vortex/xu+phi": ("single-vortex", dict(nx=24, steps=30, dt=0.004)),
    "tgv/default": ("tgv", dict(nx=16, t_end=0.125)),
    "tgv/options": ("tgv", dict(nx=16, t_end=0.125, shifting="none", viscous="crank-nicolson",
                                pressure_gradient="symmetric", preconditioner="jacobi",
                                perturb=0.2)),
    "tgv/velocity-correction": ("tgv", dict(nx=16, t_end=0.125, velocity_correction=True,
                                            shift_classes=2, dtype="float32")),
    "cavity/default": ("cavity", dict(nx=16, t_end=0.3125)),
    "two-phase-cavity/default": ("two-phase-cavity", dict(nx=16, t_end=0.1875)),
    "two-phase-cavity/options": ("two-phase-cavity",
                                 dict(nx=16, t_end=0.048828125, phi_correction=False,
                                      viscosity_mean="arithmetic", viscous="explicit")),
}
ROUND_OFF = {"tgv/default": {"ke_rel_error"}, "tgv/options": {"ke_rel_error"},
             "tgv/velocity-correction": {"ke_rel_error"}}


def fingerprint(state):
    out = {}
    for k in ("x", "v", "p", "phi"):
        a = getattr(state, k)
        if a is not None:
            a = np.asarray(a, np.float64)
            out[k] = [float(a.sum()), float(np.abs(a).sum()),
                      float((a * np.arange(a.size).reshape(a.shape)).sum())]
    return out


@pytest.mark.parametrize("key", list(CONFIGS))
def test_scene_reproduces_the_pre_case_api_run(key):
    scene, prm = CONFIGS[key]
    state, m = run_scene(scene, figures=False, **prm)
    assert fingerprint(state) == REF["state"][key]  # the final state, to the bit
    for name, want in REF["metrics"][key].items():
        if name in ROUND_OFF.get(key, ()):
            assert m[name] == pytest.approx(want, rel=1e-12, abs=1e-15), name
        else:
            assert m[name] == want, (name, m[name], want)


def _ke(s):
    return 0.5 * jnp.sum(jnp.where(s.fluid, s.volume * jnp.sum(s.v**2, axis=1), 0.0))


def test_gradients_reproduce_the_pre_case_api_ones():
    # the old names "nu", "shift_c", "lid_speed" are now setting paths; the old lid speed
    # scaled the lid's velocity (1, 0), so its derivative is the first component's
    got = {}
    fn, th = scene_function("tgv", wrt=("phases.0.mu",), nx=16, n_steps=5, cg_tol=1e-10)
    v, g = jax.jit(jax.value_and_grad(lambda t: _ke(fn(t)[0])))(th)
    got["tgv/dKE/dnu"] = [float(v), float(g["phases.0.mu"])]
    fn, th = scene_function("tg-transport", wrt=("solver.shifting.c",), nx=20, n_steps=10)
    v, g = jax.jit(jax.value_and_grad(lambda t: smoothed_phase_volume(fn(t)[0], eps=0.05)))(th)
    got["tg-transport/dV/dC"] = [float(v), float(g["solver.shifting.c"])]
    fn, th = scene_function("cavity", wrt=("box.walls.top.velocity",), nx=12, n_steps=5,
                            cg_tol=1e-10)
    v, g = jax.jit(jax.value_and_grad(lambda t: _ke(fn(t)[0])))(th)
    got["cavity/dKE/dlid"] = [float(v), float(np.asarray(g["box.walls.top.velocity"])[0])]
    assert got == REF["gradients"]
