"""``tgv``: the decaying Taylor–Green vortex, periodic unit square (single-phase ISPH
validation).

``u = -U e^{-8 pi^2 nu t} cos(2 pi x) sin(2 pi y)``, ``v = U e^{-8 pi^2 nu t} sin(2 pi x)
cos(2 pi y)``, ``p = -(rho U^2 / 4) e^{-16 pi^2 nu t} (cos 4 pi x + cos 4 pi y)``, with
``U = 1``, ``rho = 1``, ``nu = 1 / Re``.  Single phase: no Φ.
"""
from __future__ import annotations

from ..lazy import jnp
import numpy as np

from .. import plots
from ..case import Box, Case, Phase
from ..options import ISPH, Numerics, Options, options, setting
from .base import (FLOW_ALIASES, Scene, numerics_setting, nx_setting, save_every_setting,
                   solver_setting, t_end_setting)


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
    run's measure, as the benchmark's peers report it from their own outputs."""
    k, err = umax_error_samples(umax, dt=dt, nu=nu, samples=samples)
    err = err[k > 0]
    return float(np.sqrt(np.mean(err**2)))


def errors(res, setup, nu: float) -> dict:
    """Kinetic energy, u_max and velocity L1 errors against the analytic decay."""
    h, t = res.history, float(res.state.t)
    decay = np.exp(-8 * np.pi**2 * nu * t)
    ke0 = float(h["ke"][0])
    return {"ke_rel_error": abs(float(h["ke"][-1]) / (ke0 * decay**2) - 1.0),
            "umax_rel_error": abs(float(h["umax"][-1]) / decay - 1.0),
            "umax_rms_error": umax_rms_error(h["umax"], dt=setup.dt, nu=nu),
            "vel_l1_error": float(h["vel_l1"][-1])}


@options
class TgvOptions(Options):
    """The ``tgv`` scene's settings."""

    nx: int = nx_setting(50)
    re: float = setting(100.0, "Reynolds number U L / nu", low=1.0, high=1e5)
    t_end: float = t_end_setting(1.0, 100.0)
    perturb: float = setting(1e-6, "random initial displacement of the lattice, in units "
                             "of dx (uniform in [-perturb, perturb] per coordinate; velocity "
                             "and pressure are the exact fields at the displaced positions)",
                             low=0.0, high=0.5)
    seed: int = setting(0, "seed of the initial displacement", low=0, high=2**31 - 1)
    solver: ISPH = solver_setting(ISPH(velocity_correction=True))
    numerics: Numerics = numerics_setting(Numerics(neighbor_capacity=1.5, courant=0.125))
    save_every: int | None = save_every_setting(50)


def case(o: TgvOptions) -> Case:
    """The vortex at ``U = 1`` (Re = ``re``), against the exact decay.  Its defaults
    differ from the library's: a lattice displaced by ``perturb`` = 1e-6 dx, the (4.3)
    corrections (``velocity_correction``), ``courant`` = 0.125 and 1.5x neighbour head
    room; each is measured in ``benchmarks/RESULTS.md``, "The tgv defaults".
    ``tgv(perturb=0.0, velocity_correction=False, courant=0.25)`` is the plain ISPH of
    the paper's §3-4 from the exact lattice."""
    nx, re, t_end, perturb, seed = o.nx, o.re, o.t_end, o.perturb, o.seed
    solver, numerics, save_every = o.solver, o.numerics, o.save_every
    nu = 1.0 / re

    def l1(s):
        sp = jnp.linalg.norm(s.v, axis=1)
        se = jnp.linalg.norm(exact_velocity(s.x, s.t, nu), axis=1)
        return {"vel_l1": jnp.mean(jnp.abs(sp - se)) / jnp.mean(se)}

    def figures(frames, res, setup, out):
        label = f"tgv Re={re:g} nx={nx} shifting={'none' if solver.shifting is None else 'xu'}"
        return [plots.error_history({"vel_l1": res.history["vel_l1"]}, dt=setup.dt,
                                    path=f"{out}/error.png", title=label),
                plots.speed_map(frames[max(frames)], path=f"{out}/speed.png",
                                title=f"tgv t={float(res.state.t):.3g}")]

    return Case(name="tgv", box=Box(lo=(0.0, 0.0), hi=(1.0, 1.0), periodic=True), dx=1.0 / nx,
                phases=[Phase(rho=1.0, mu=nu)], body_force=(0.0, 0.0),
                velocity=lambda x: exact_velocity(x, 0.0, nu),
                pressure=lambda x: exact_pressure(x, 0.0, nu), jitter=perturb, seed=seed,
                solver=solver, numerics=numerics, t_end=t_end, u_ref=1.0,
                save_every=save_every, observe=l1, figures=figures,
                summarize=lambda res, setup: {"re": re, **errors(res, setup, nu)},
                headline=("vel_l1_error", "ke_rel_error"))


SCENE = Scene(name="tgv", doc="decaying Taylor-Green vortex, periodic (ISPH validation)",
              options=TgvOptions, case=case, aliases=FLOW_ALIASES,
              measures={
                  "re": "the Reynolds number U L / nu",
                  "ke_rel_error": "kinetic energy at the end against the exact decay, relative",
                  "umax_rel_error": "largest speed at the end against the exact decay, relative",
                  "umax_rms_error": "RMS over time of the largest speed's relative error",
                  "vel_l1_error": "mean | |v| - |v_exact| | over mean |v_exact| at the end"})
