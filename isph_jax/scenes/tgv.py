"""``tgv``: the decaying Taylor–Green vortex, periodic unit square (SPEC §6, validation).

``u = -U e^{-8 pi^2 nu t} cos(2 pi x) sin(2 pi y)``, ``v = U e^{-8 pi^2 nu t} sin(2 pi x)
cos(2 pi y)``, ``p = -(rho U^2 / 4) e^{-16 pi^2 nu t} (cos 4 pi x + cos 4 pi y)``, with
``U = 1``, ``rho = 1``, ``nu = 1 / Re``.  Single phase: no Φ.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .. import plots
from ..domain import Domain
from ..kernels import make_kernel
from ..neighbors import Neighbors
from ..params import Param
from ..run import RunResult
from ..state import FLUID, State
from ..walls import lattice
from .base import Scene, Setup
from .flow import (cg_metrics, isph_chain, solver_counters, solver_params, stability_guards,
                   stable_dt, viscous_nu)


def exact_velocity(x, t, nu):
    """Analytic TGV velocity at positions x (N, 2), time t."""
    a, b = 2 * jnp.pi * x[:, 0], 2 * jnp.pi * x[:, 1]
    decay = jnp.exp(-8 * jnp.pi**2 * nu * t)
    return decay * jnp.stack([-jnp.cos(a) * jnp.sin(b), jnp.sin(a) * jnp.cos(b)], axis=1)


def exact_pressure(x, t, nu):
    a, b = 4 * jnp.pi * x[:, 0], 4 * jnp.pi * x[:, 1]
    return -0.25 * jnp.exp(-16 * jnp.pi**2 * nu * t) * (jnp.cos(a) + jnp.cos(b))


def umax_error_samples(umax, *, dt: float, nu: float, samples: int = 10):
    """The signed error ``max|u| / e^{-8 pi^2 nu t} - 1`` at ``samples + 1`` steps evenly
    spread over the run, t = 0 included: returns (steps (M,) int, errors (M,)).

    ``umax``: the per-step history (index 0 = t = 0)."""
    n = len(umax) - 1
    k = np.unique(np.round(np.linspace(0, n, samples + 1)).astype(int))
    return k, np.asarray(umax)[k] / np.exp(-8 * np.pi**2 * nu * k * dt) - 1.0


def umax_rms_error(umax, *, dt: float, nu: float, samples: int = 10) -> float:
    """RMS of the signed u_max error (:func:`umax_error_samples`) at ``samples`` times
    evenly spread over the run after t = 0 (t_end / 10, 2 t_end / 10, ..., t_end).

    The u_max error at t_end alone swings by a few tenths of a percent with the moment
    it is read (the max over particles follows the particle disorder); this is the whole
    run's measure, as the benchmark's peers report it from their own outputs at the same
    times."""
    k, err = umax_error_samples(umax, dt=dt, nu=nu, samples=samples)
    err = err[k > 0]
    return float(np.sqrt(np.mean(err**2)))


PARAMS = [
    Param("re", float, 100.0, "Reynolds number U L / nu", 1.0, 1e5),
    Param("t_end", float, 1.0, "end time", 0.0, 100.0, low_open=True),
    Param("perturb", float, 0.0, "random initial displacement of the lattice, in units of dx "
          "(uniform in [-perturb, perturb] per coordinate; velocity and pressure are the "
          "exact fields at the displaced positions)", 0.0, 0.5),
    Param("seed", int, 0, "seed of the initial displacement", 0, 2**31 - 1),
    *solver_params(nx=50, save_every=50),
]


def _build(prm: dict) -> Setup:
    dtype = jnp.float64 if prm["dtype"] == "float64" else jnp.float32
    nx = prm["nx"]
    dx = 1.0 / nx
    nu = 1.0 / prm["re"]
    kernel = make_kernel(prm["kernel"], h=prm["h_factor"] * dx, dim=2)
    dt = prm["dt"] or prm["cfl"] * stable_dt(h=kernel.h, u_ref=1.0, nu_max=viscous_nu(prm, nu))
    n_steps = max(1, int(round(prm["t_end"] / dt)))
    dt = prm["t_end"] / n_steps  # land exactly on t_end
    domain = Domain((0.0, 0.0), (1.0, 1.0), periodic=True)
    # 1.5x head room, not jax-md's 1.25x: with 1.25 the list overflowed within the first
    # 50 steps at nx = 50 (46 neighbours within cutoff + skin against 45 slots), the
    # chunk re-ran on a grown list, and the run to t = 1 took 6.5 s instead of 4.7 s
    neighbors = Neighbors(domain=domain, cutoff=kernel.support, skin=prm["skin"] * dx,
                          capacity_multiplier=1.5)
    x0 = lattice((0.0, 0.0), (1.0, 1.0), dx)
    if prm["perturb"] > 0:
        rng = np.random.default_rng(prm["seed"])
        x0 = np.mod(x0 + prm["perturb"] * dx * rng.uniform(-1.0, 1.0, x0.shape), 1.0)
    x = jnp.asarray(x0, dtype)
    n = x.shape[0]
    state = State(
        x=x, v=exact_velocity(x, 0.0, nu).astype(dtype), phi=None,
        kind=jnp.full(n, FLUID, jnp.int8), volume=jnp.full(n, dx * dx, dtype),
        t=jnp.asarray(0.0, dtype), step=jnp.asarray(0, jnp.int32), nbrs=neighbors.allocate(x),
        shift=jnp.zeros_like(x), rebuilds=jnp.asarray(0, jnp.int32),
        p=exact_pressure(x, 0.0, nu).astype(dtype), rho=jnp.ones(n, dtype),
        mu=jnp.full(n, nu, dtype), cg_iters=jnp.asarray(0), cg_residual=jnp.asarray(0.0, dtype),
        visc_iters=None if prm["viscous"] == "explicit" else jnp.asarray(0),
    )

    def observe(s: State) -> dict:
        ue = exact_velocity(s.x, s.t, nu)
        sp, se = jnp.linalg.norm(s.v, axis=1), jnp.linalg.norm(ue, axis=1)
        return {
            "ke": 0.5 * jnp.sum(s.volume * sp**2),
            "umax": jnp.max(sp),
            "vel_l1": jnp.mean(jnp.abs(sp - se)) / jnp.mean(se),
            **solver_counters(s),
            **stability_guards(s, umax=jnp.max(sp), u_ref=1.0, cg_tol=prm["cg_tol"]),
        }

    def summarize(res: RunResult) -> dict:
        h = res.history
        t = float(res.state.t)
        decay = np.exp(-8 * np.pi**2 * nu * t)
        ke_exact = 0.25 * decay**2  # (1/2) * mean(|u|^2) = 1/4 at t = 0 on the unit square
        ke0 = float(h["ke"][0])
        return {
            "scene": "tgv", "n_particles": n, "steps_total": int(res.state.step), "dt": dt,
            "t_end": t, "re": prm["re"],
            "ke_rel_error": abs(float(h["ke"][-1]) / (ke0 / 0.25 * ke_exact) - 1.0),
            "umax_rel_error": abs(float(h["umax"][-1]) / decay - 1.0),
            "umax_rms_error": umax_rms_error(h["umax"], dt=dt, nu=nu),
            "vel_l1_error": float(h["vel_l1"][-1]),
            **cg_metrics(h, prm["cg_tol"]),
            "neighbor_rebuilds": res.rebuilds, "neighbor_reallocations": res.reallocations,
            "compile_s": res.compile_s, "wall_s": res.wall_s,
            "ms_per_step": 1e3 * res.wall_s / max(int(res.state.step), 1),
        }

    def figures(frames, res: RunResult, out_dir):
        return [plots.error_history({"vel_l1": res.history["vel_l1"]}, dt=dt,
                                    path=f"{out_dir}/error.png",
                                    title=f"tgv Re={prm['re']:g} nx={nx} shifting={prm['shifting']}"),
                plots.speed_map(frames[max(frames)], path=f"{out_dir}/speed.png",
                                title=f"tgv t={float(res.state.t):.3g}")]

    def make(theta):
        c = theta.get("shift_c", prm["shift_c"])
        g = theta.get("gravity")
        st = state.replace(mu=jnp.full(n, theta["nu"], dtype)) if "nu" in theta else state
        return st, isph_chain(dt=dt, domain=domain, neighbors=neighbors, kernel=kernel,
                              prm={**prm, "shift_c": c}, gravity=g, state=st)

    return Setup(state=state, step=make({})[1], n_steps=n_steps, neighbors=neighbors, observe=observe,
                 summarize=summarize, figures=figures, dx=dx, dt=dt, make=make,
                 differentiable={"nu": nu, "shift_c": prm["shift_c"],
                                 "gravity": jnp.zeros(2, dtype)})


SCENE = Scene(name="tgv", doc="decaying Taylor-Green vortex, periodic (ISPH validation)",
              params=PARAMS, build=_build)
