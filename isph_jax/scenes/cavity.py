"""``cavity``: the lid-driven cavity, unit square, lid ``u = (1, 0)`` on top, no-slip
walls elsewhere, validated against Ghia, Ghia & Shin (1982).

The top wall slides at the lid speed (its corner blocks stay at rest); the wall velocity
seen by the fluid is extrapolated (Adami et al. 2012, :mod:`isph_jax.stages.boundary`).
Steady state: the run stops at ``t_end`` or earlier once the kinetic energy changes by
less than ``steady_tol`` (relative) over one time unit, checked after every saved chunk.

Two departures from the paper's projection: the density-invariance source in the PPE
(``density_relaxation = 0.05``) and the momentum-conserving pressure gradient
(``pressure_gradient = "symmetric"``); why (``benchmarks/RESULTS.md``, "The cavities'
projection options").
"""
from __future__ import annotations

import json
import os

from ..lazy import jnp
import numpy as np

from .. import plots
from ..case import Box, Case, NoSlip, Phase
from ..options import ISPH, Numerics, Options, options, setting
from .base import (FLOW_ALIASES, Scene, numerics_setting, nx_setting, save_every_setting,
                   solver_setting, t_end_setting)

GHIA = os.environ.get("ISPH_JAX_GHIA", os.path.join(os.path.dirname(__file__), "ghia1982.json"))


def ghia_reference(re: float) -> dict:
    """Ghia et al. (1982) centreline data for ``re`` (100 or 1000 ...)."""
    with open(GHIA) as f:
        ref = json.load(f)
    key = f"Re{int(re)}"
    u, v = ref["u_vertical_centreline"], ref["v_horizontal_centreline"]
    if key not in u:
        return {}
    return {"y": np.asarray(u["y"]), "u": np.asarray(u[key]),
            "x": np.asarray(v["x"]), "v": np.asarray(v[key])}


def shepard_probe(points, x, values, kernel):
    """Shepard-normalised SPH interpolation ``sum_j f_j W_j / sum_j W_j`` at probe
    points (P, 2) from particles x (N, 2) carrying values (N, m); host numpy."""
    d = np.linalg.norm(points[:, None, :] - x[None, :, :], axis=-1)
    w = np.asarray(kernel.w(jnp.asarray(d)))
    return (w @ values) / np.maximum(w.sum(axis=1, keepdims=True), 1e-300)


def centreline_errors(state_x, state_v, kernel, ref):
    """RMS and max differences of u(0.5, y) and v(x, 0.5) against the reference at its
    points.  The end points lie on the walls, where the velocity is the boundary
    condition (u = 1 on the lid, 0 elsewhere): they are taken as such."""
    x, v = np.asarray(state_x, np.float64), np.asarray(state_v, np.float64)
    py = np.stack([np.full_like(ref["y"], 0.5), ref["y"]], 1)
    px = np.stack([ref["x"], np.full_like(ref["x"], 0.5)], 1)
    u_sph = shepard_probe(py, x, v, kernel)[:, 0]
    v_sph = shepard_probe(px, x, v, kernel)[:, 1]
    u_sph = np.where(ref["y"] >= 1.0, 1.0, np.where(ref["y"] <= 0.0, 0.0, u_sph))
    v_sph = np.where((ref["x"] >= 1.0) | (ref["x"] <= 0.0), 0.0, v_sph)
    du, dv = u_sph - ref["u"], v_sph - ref["v"]
    return {"ghia_u_rms": float(np.sqrt(np.mean(du**2))), "ghia_v_rms": float(np.sqrt(np.mean(dv**2))),
            "ghia_u_max": float(np.max(np.abs(du))), "ghia_v_max": float(np.max(np.abs(dv)))}, (u_sph, v_sph)


def ke_change(ke, dt: float) -> float:
    """Relative change of the kinetic energy over the last time unit (inf if shorter)."""
    per_unit = max(1, int(round(1.0 / dt)))
    ke = np.asarray(ke)
    if ke.size <= per_unit:
        return np.inf
    return abs(ke[-1] - ke[-1 - per_unit]) / max(abs(ke[-1]), 1e-300)


def lid_cavity() -> Box:
    """The unit square with its top wall sliding at u = (1, 0)."""
    return Box(lo=(0.0, 0.0), hi=(1.0, 1.0), walls={"top": NoSlip(velocity=(1.0, 0.0))})


@options
class CavityOptions(Options):
    """The ``cavity`` scene's settings."""

    nx: int = nx_setting(50)
    re: float = setting(100.0, "Reynolds number U L / nu", low=1.0, high=1e4)
    t_end: float = t_end_setting(30.0, doc="end time (upper bound; see steady_tol)")
    steady_tol: float = setting(1e-3,
                                "stop when KE changes less than this over one time unit",
                                low=0.0, high=1.0)
    solver: ISPH = solver_setting(ISPH(density_relaxation=0.05,
                                       pressure_gradient="symmetric"))
    numerics: Numerics = numerics_setting()
    save_every: int | None = save_every_setting(100)


def case(o: CavityOptions) -> Case:
    nx, re, t_end, steady_tol, solver = o.nx, o.re, o.t_end, o.steady_tol, o.solver
    numerics, save_every = o.numerics, o.save_every
    ref = ghia_reference(re)

    def summarize(res, setup):
        xf = np.asarray(res.state.x[:setup.n_fluid])
        out = {"re": re, "steady_ke_change": float(ke_change(res.history["ke"], setup.dt)),
               "fluid_outside_box": int(np.sum(np.any((xf < 0) | (xf > 1), axis=1)))}
        if ref:
            out.update(centreline_errors(res.state.x, res.state.v, setup.kernel, ref)[0])
        return out

    def figures(frames, res, setup, out):
        s = res.state
        label = f"cavity Re={re:g} nx={nx}"
        paths = [plots.speed_map(frames[max(frames)], path=f"{out}/speed.png", fluid=setup.fluid,
                                 title=f"{label} t={float(s.t):.3g}")]
        if ref:
            fine = np.linspace(0, 1, 101)
            probe = [np.stack([np.full_like(fine, 0.5), fine], 1),
                     np.stack([fine, np.full_like(fine, 0.5)], 1)]
            line_u, line_v = (shepard_probe(p, np.asarray(s.x), np.asarray(s.v), setup.kernel)[:, k]
                              for k, p in enumerate(probe))
            paths.append(plots.centrelines(fine, line_u, line_v, ref, path=f"{out}/ghia.png",
                                           title=label))
        return paths

    return Case(name="cavity", box=lid_cavity(), dx=1.0 / nx, phases=[Phase(rho=1.0, mu=1.0 / re)],
                solver=solver, numerics=numerics, t_end=t_end, u_ref=1.0, save_every=save_every,
                until=lambda h, setup: ke_change(h["ke"], setup.dt) < steady_tol,
                summarize=summarize, figures=figures,
                headline=("ghia_u_rms", "ghia_v_rms"))


SCENE = Scene(name="cavity", doc="lid-driven cavity against Ghia et al. 1982 (walls, moving lid)",
              options=CavityOptions, case=case, aliases=FLOW_ALIASES,
              measures={
                  "re": "the lid's Reynolds number",
                  "steady_ke_change": "relative change of the kinetic energy over the last time "
                                      "unit (near 0: steady)",
                  "fluid_outside_box": "fluid particles outside the box (0)",
                  "ghia_u_rms": "RMS difference of u on the vertical centreline from Ghia, Ghia "
                                "& Shin (1982), in lid speeds",
                  "ghia_v_rms": "the same for v on the horizontal centreline",
                  "ghia_u_max": "largest difference of u from Ghia's points",
                  "ghia_v_max": "largest difference of v from Ghia's points"})
