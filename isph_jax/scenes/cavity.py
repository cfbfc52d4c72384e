"""``cavity``: the lid-driven cavity, unit square, lid ``u = (1, 0)`` on top, no-slip
walls elsewhere, validated against Ghia, Ghia & Shin (1982) (SPEC §6).

Walls are ``ceil(support/dx)`` layers of fixed particles; the top-wall particles above
the fluid (0 < x < 1; the corner blocks stay at rest) move with the lid; the wall
velocity seen by the fluid is extrapolated (Adami et al. 2012, :mod:`isph_jax.walls`).  Steady state: the run stops at ``t_end`` or
earlier once the kinetic energy changes by less than ``steady_tol`` (relative) over one
time unit, checked after every saved chunk.

Two departures from the paper's projection, both measured at Re = 100, nx = 50 (RMS
difference from Ghia, u / v): the PPE carries the density-invariance source
(``density_relaxation = 0.05``; 0 is the paper's divergence-only PPE): 0.021 / 0.021
-> 0.010 / 0.010, steady at t = 8.5 instead of 18; and the pressure gradient is the
momentum-conserving symmetric form (``pressure_gradient = "symmetric"``, with the
pressure offset to a zero minimum): 0.0051 / 0.0038, and the only form with which
Re = 1000 runs at all (with the difference form nx = 30 blows up at t ~ 3.3, two
particles collapsing onto one another near the lid; with the symmetric form nx = 50
is steady at t = 27).  The Taylor–Green vortex keeps the paper's difference form: the
symmetric one (whose offset pressure adds a regularising, dissipative force) makes its
L1 error 10 % instead of 1.7 % at nx = 50.
"""
from __future__ import annotations

import json
import os

import jax.numpy as jnp
import numpy as np

from .. import plots
from ..domain import Domain
from ..kernels import make_kernel
from ..neighbors import Neighbors
from ..params import Param
from ..run import RunResult
from ..state import FLUID, WALL, State
from ..walls import BoxWalls, lattice
from .base import Scene, Setup
from .flow import (cg_metrics, isph_chain, solver_counters, solver_params, stability_guards,
                   stable_dt, viscous_nu)

GHIA = os.environ.get("ISPH_JAX_GHIA", os.path.join(os.path.dirname(__file__), "ghia1982.json"))

PARAMS = [
    Param("re", float, 100.0, "Reynolds number U L / nu", 1.0, 1e4),
    Param("t_end", float, 30.0, "end time (upper bound; see steady_tol)", 0.0, 1000.0, low_open=True),
    Param("steady_tol", float, 1e-3, "stop when KE changes less than this over one time unit",
          0.0, 1.0),
    *solver_params(nx=50, save_every=100, density_relaxation=0.05,
                   pressure_gradient="symmetric"),
]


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


def cavity_particles(prm: dict, *, mu, phi=None):
    """Fluid lattice plus wall layers with the lid (top wall, 0 < x < 1) at u = 1.

    ``mu``: viscosity, a number or a function of the positions (N, 2) -> (N,);
    ``phi``: None or a function of the positions -> (N,) (two-phase scenes).
    Returns ``(state, walls, domain, neighbors, kernel, n_fluid)``."""
    dtype = jnp.float64 if prm["dtype"] == "float64" else jnp.float32
    dx = 1.0 / prm["nx"]
    kernel = make_kernel(prm["kernel"], h=prm["h_factor"] * dx, dim=2)
    walls = BoxWalls.for_kernel((0.0, 0.0), (1.0, 1.0), dx=dx, support=kernel.support)
    domain = Domain(walls.outer_lo, walls.outer_hi, periodic=False)
    neighbors = Neighbors(domain=domain, cutoff=kernel.support, skin=prm["skin"] * dx)
    xf = lattice((0.0, 0.0), (1.0, 1.0), dx)
    xw = walls.particles()
    x = np.concatenate([xf, xw])
    n, nf = x.shape[0], xf.shape[0]
    kind = np.full(n, WALL, np.int8)
    kind[:nf] = FLUID
    v = np.zeros_like(x)
    v[nf:, 0] = np.where((xw[:, 1] > 1.0) & (xw[:, 0] > 0.0) & (xw[:, 0] < 1.0), 1.0, 0.0)  # the lid
    x = jnp.asarray(x, dtype)
    mu_arr = mu(x) if callable(mu) else jnp.full(n, mu)
    state = State(
        x=x, v=jnp.asarray(v, dtype), phi=None if phi is None else phi(x).astype(dtype),
        kind=jnp.asarray(kind),
        volume=jnp.full(n, dx * dx, dtype), t=jnp.asarray(0.0, dtype),
        step=jnp.asarray(0, jnp.int32), nbrs=neighbors.allocate(x), shift=jnp.zeros_like(x),
        rebuilds=jnp.asarray(0, jnp.int32), p=jnp.zeros(n, dtype), rho=jnp.ones(n, dtype),
        mu=mu_arr.astype(dtype), cg_iters=jnp.asarray(0), cg_residual=jnp.asarray(0.0, dtype),
        visc_iters=None if prm["viscous"] == "explicit" else jnp.asarray(0),
    )
    return state, walls, domain, neighbors, kernel, nf


def _build(prm: dict) -> Setup:
    nx = prm["nx"]
    dx = 1.0 / nx
    nu = 1.0 / prm["re"]
    state, walls, domain, neighbors, kernel, nf = cavity_particles(prm, mu=nu)
    n = state.n
    dt = prm["dt"] or prm["cfl"] * stable_dt(h=kernel.h, u_ref=1.0, nu_max=viscous_nu(prm, nu))
    n_steps = max(1, int(round(prm["t_end"] / dt)))
    ref = ghia_reference(prm["re"])
    per_unit = max(1, int(round(1.0 / dt)))

    def observe(s: State) -> dict:
        sp2 = jnp.sum(s.v**2, axis=1)
        umax = jnp.sqrt(jnp.max(jnp.where(s.fluid, sp2, 0.0)))
        return {"ke": 0.5 * jnp.sum(jnp.where(s.fluid, s.volume * sp2, 0.0)), "umax": umax,
                **solver_counters(s),
                **stability_guards(s, umax=umax, u_ref=1.0, cg_tol=prm["cg_tol"])}

    def ke_change(ke):
        if ke.size <= per_unit:
            return np.inf
        return abs(ke[-1] - ke[-1 - per_unit]) / max(abs(ke[-1]), 1e-300)

    def until(history) -> bool:
        return ke_change(np.asarray(history["ke"])) < prm["steady_tol"]

    def summarize(res: RunResult) -> dict:
        h = res.history
        out = {"scene": "cavity", "n_particles": n, "n_fluid": nf, "steps_total": int(res.state.step),
               "dt": dt, "t_end": float(res.state.t), "re": prm["re"],
               "steady_ke_change": float(ke_change(np.asarray(h["ke"]))),
               "fluid_outside_box": int(np.sum(np.any((np.asarray(res.state.x[:nf]) < 0)
                                                      | (np.asarray(res.state.x[:nf]) > 1), axis=1))),
               **cg_metrics(h, prm["cg_tol"]),
               "neighbor_rebuilds": res.rebuilds, "neighbor_reallocations": res.reallocations,
               "compile_s": res.compile_s, "wall_s": res.wall_s,
               "ms_per_step": 1e3 * res.wall_s / max(int(res.state.step), 1)}
        if ref:
            err, _ = centreline_errors(res.state.x, res.state.v, kernel, ref)
            out.update(err)
        return out

    def figures(frames, res: RunResult, out_dir):
        paths = [plots.speed_map(frames[max(frames)], path=f"{out_dir}/speed.png",
                                 fluid=np.arange(n) < nf,
                                 title=f"cavity Re={prm['re']:g} nx={nx} t={float(res.state.t):.3g}")]
        if ref:
            _, (u_sph, v_sph) = centreline_errors(res.state.x, res.state.v, kernel, ref)
            fine = np.linspace(0, 1, 101)
            line_u = shepard_probe(np.stack([np.full_like(fine, 0.5), fine], 1),
                                   np.asarray(res.state.x), np.asarray(res.state.v), kernel)[:, 0]
            line_v = shepard_probe(np.stack([fine, np.full_like(fine, 0.5)], 1),
                                   np.asarray(res.state.x), np.asarray(res.state.v), kernel)[:, 1]
            paths.append(plots.centrelines(fine, line_u, line_v, ref, path=f"{out_dir}/ghia.png",
                                           title=f"cavity Re={prm['re']:g}, nx={nx}"))
        return paths

    def make(theta):
        st = state
        if "lid_speed" in theta:
            st = st.replace(v=state.v * theta["lid_speed"])  # only the lid rows are non-zero
        if "nu" in theta:
            st = st.replace(mu=jnp.full(n, theta["nu"], state.mu.dtype))
        return st, isph_chain(dt=dt, domain=domain, neighbors=neighbors, kernel=kernel,
                              prm={**prm, "shift_c": theta.get("shift_c", prm["shift_c"])},
                              walls=walls, wall_velocity=st.v, state=st)

    setup = Setup(state=state, step=make({})[1], n_steps=n_steps, neighbors=neighbors, observe=observe,
                  summarize=summarize, figures=figures, dx=dx, dt=dt, until=until, make=make,
                  differentiable={"nu": nu, "lid_speed": 1.0, "shift_c": prm["shift_c"]})
    return setup


SCENE = Scene(name="cavity", doc="lid-driven cavity against Ghia et al. 1982 (walls, moving lid)",
              params=PARAMS, build=_build)
