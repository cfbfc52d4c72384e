"""``two-phase-cavity``: the paper's §6 (Fig. 8): unit lid-driven cavity to t = 8, equal
densities, viscosity ratio ``mu_1 / mu_2 = 200`` with the more viscous fluid (phase 1,
``Phi < 0``) in the upper half; Xu shifting with the Φ correction (5.3).

The paper gives no Reynolds numbers.  Defaults: ``re = 200`` for the lower (less
viscous) fluid, so ``Re = 1`` in the upper one: both are resolved at nx = 50, the
upper fluid is a creeping layer dragged by the lid that in turn drives the lower one,
and the ratio is the paper's.  With explicit viscosity the upper fluid limits
``dt <= 0.125 h^2 / nu_1`` (5e-5 at nx = 50, 160,000 steps to t = 8); the default is
the implicit viscous step (a second matrix-free CG), which leaves the advective limit
``0.25 h / U`` (0.005, 1,600 steps).  Viscosities are averaged harmonically across
the interface by default (``viscosity_mean``).

Two additions to the paper's method, both measured (nx = 30, t = 8, README):
the PPE carries the density-invariance source (``density_relaxation = 0.05``,
:func:`~isph_jax.stages.projection.pressure_project`): with the divergence-only PPE the
viscous layer dragged by the lid opens voids under the lid and packs fluid against the
bottom wall, the neighbour capacity grows 45 -> 95 and the run stalls near t = 2; and
the Φ correction is limited (:func:`~isph_jax.stages.shifting.correct_phi`).
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .. import plots
from ..metrics import accumulated_volume_error
from ..operators import pair_geometry
from ..params import Param
from ..run import RunResult
from ..stages import correct_phi
from ..stages.interface import assign_materials
from ..state import State
from .base import Scene, Setup
from .cavity import cavity_particles
from .flow import (cg_metrics, isph_chain, solver_counters, solver_params, stability_guards,
                   stable_dt, viscous_nu)

PARAMS = [
    Param("re", float, 200.0, "Reynolds number U L / nu_2 of the lower, less viscous fluid", 1.0, 1e4),
    Param("viscosity_ratio", float, 200.0, "mu_1 / mu_2 (upper / lower)", 1.0, 1e4),
    Param("t_end", float, 8.0, "end time", 0.0, 1000.0, low_open=True),
    Param("phi_correction", bool, True, "Taylor correction of Phi after each shift (5.3)"),
    Param("viscosity_mean", str, "harmonic", "mu_ij across the interface",
          choices=("harmonic", "arithmetic")),
    *[p for p in solver_params(nx=50, save_every=400, density_relaxation=0.05,
                                   viscous="implicit")
      if p.name != "save_every"],
    Param("save_every", int, None, "steps between saved frames (default: every 2 time units)",
          1, 10**6, optional=True),
]


def interface_sharpness(x, phi, fluid, neighbors, kernel):
    """Fraction of fluid particles whose phase differs from the majority of their fluid
    neighbours inside the kernel support (0 for a sharp interface; isolated particles of
    one phase inside the other count)."""
    nbrs = neighbors.allocate(x)
    p = pair_geometry(x, nbrs.idx, domain=neighbors.domain, kernel=kernel)
    one = np.asarray(phi) < 0
    m = np.asarray(p.mask) & np.asarray(fluid)[np.asarray(p.j)]
    same = (one[np.asarray(p.j)] == one[:, None]) & m
    frac_same = same.sum(1) / np.maximum(m.sum(1), 1)
    f = np.asarray(fluid)
    return float(np.mean(frac_same[f] < 0.5))


def _build(prm: dict) -> Setup:
    nx = prm["nx"]
    dx = 1.0 / nx
    mu2 = 1.0 / prm["re"]
    mu1 = mu2 * prm["viscosity_ratio"]

    def phi0(x):
        return 0.5 - x[:, 1]  # signed distance to y = 1/2, < 0 (phase 1) above

    state, walls, domain, neighbors, kernel, nf = cavity_particles(
        prm, mu=lambda x: jnp.where(phi0(x) < 0, mu1, mu2), phi=phi0)
    dt = prm["dt"] or prm["cfl"] * stable_dt(h=kernel.h, u_ref=1.0, nu_max=viscous_nu(prm, mu1))
    n_steps = max(1, int(round(prm["t_end"] / dt)))
    save_every = prm["save_every"] or max(1, int(round(2.0 / dt)))
    interface = [correct_phi(limit_radius=1.5 * dx)] if prm["phi_correction"] else []
    interface.append(assign_materials(rho=(1.0, 1.0), mu=(mu1, mu2)))
    step = isph_chain(dt=dt, domain=domain, neighbors=neighbors, kernel=kernel, prm=prm,
                      walls=walls, wall_velocity=state.v, state=state,
                      harmonic=prm["viscosity_mean"] == "harmonic", interface_stages=interface)

    def observe(s: State) -> dict:
        sp2 = jnp.sum(s.v**2, axis=1)
        umax = jnp.sqrt(jnp.max(jnp.where(s.fluid, sp2, 0.0)))
        lower = jnp.sum(jnp.where(s.fluid & (s.phi >= 0), s.volume, 0.0))
        return {"volume_lower": lower, "umax": umax, **solver_counters(s),
                **stability_guards(s, umax=umax, u_ref=1.0, cg_tol=prm["cg_tol"])}

    def summarize(res: RunResult) -> dict:
        h = res.history
        vn = h["volume_lower"] / h["volume_lower"][0]
        ev = accumulated_volume_error(vn, dt)
        fin = res.state
        return {
            "scene": "two-phase-cavity", "n_particles": fin.n, "n_fluid": nf,
            "steps_total": int(fin.step), "dt": dt, "t_end": float(fin.t),
            "re_lower": prm["re"], "re_upper": prm["re"] / prm["viscosity_ratio"],
            "volume_error_max": float(np.max(np.abs(1 - vn))),
            "volume_error_final": float(abs(1 - vn[-1])), "E_V_final": float(ev[-1]),
            "interface_outliers": interface_sharpness(fin.x, fin.phi, fin.fluid, neighbors, kernel),
            **cg_metrics(h, prm["cg_tol"]),
            "neighbor_rebuilds": res.rebuilds, "neighbor_reallocations": res.reallocations,
            "compile_s": res.compile_s, "wall_s": res.wall_s,
            "ms_per_step": 1e3 * res.wall_s / max(int(fin.step), 1),
        }

    def figures(frames, res: RunResult, out_dir):
        ks = sorted(frames)
        fluid = np.arange(state.n) < nf
        label = (f"two-phase cavity, mu1/mu2={prm['viscosity_ratio']:g}, Re2={prm['re']:g}, "
                 f"Φ correction={'on' if prm['phi_correction'] else 'off'}, nx={nx}")
        return [
            plots.snapshots([frames[k] for k in ks], curves=None,
                            titles=[f"t = {k * dt:.2f}" for k in ks], fluid=fluid,
                            path=f"{out_dir}/snapshots.png", suptitle=label, periodic=False),
            plots.volume_history(res.history["volume_lower"], dt=dt, t_reverse=None,
                                 path=f"{out_dir}/volume.png", title=label),
        ]

    return Setup(state=state, step=step, n_steps=n_steps, neighbors=neighbors, observe=observe,
                 summarize=summarize, figures=figures, dx=dx, dt=dt, save_every=save_every)


SCENE = Scene(name="two-phase-cavity",
              doc="the paper's two-phase lid-driven cavity (Fig. 8), viscosity ratio 200",
              params=PARAMS, build=_build)
