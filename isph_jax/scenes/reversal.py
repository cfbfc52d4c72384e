"""Prescribed-flow transport with field reversal (SPEC §6 scenes 1–3; paper §5).

Particles on a Cartesian lattice carry Φ, the signed distance to a circle (5.2).  They
are advected with RK4 for ``steps`` steps, the field is reversed, and ``steps`` more are
taken: the exact answer is the initial state.  Variants, chosen by building the chain:

* ``shifting=none``: RK4 only: no neighbour list and no pair sum is compiled;
* ``shifting=xu, phi_correction=false``: Xu shifting (4.1) after each step, colours
  carried unchanged (the paper's Fig. 3b defect);
* ``shifting=xu, phi_correction=true``: plus the Taylor correction of Φ (5.3).

This module holds what both transport scenes share; ``tg_transport`` and
``single_vortex`` give the field, the geometry and the defaults.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .. import compilation, plots
from ..domain import Domain
from ..kernels import make_kernel
from ..metrics import accumulated_volume_error, misclassification, phase_volume
from ..neighbors import Neighbors
from ..params import Param, ParameterError
from ..run import RunResult
from ..stages import (advance_clock, advect_rk4, chain, correct_phi, refresh_neighbors, shift_xu,
                      sweep_classes)
from ..state import FLUID, WALL, State
from ..walls import BoxWalls, lattice
from .base import Scene, Setup, shift_params

__all__ = ["ReversalCase", "make_scene"]


@dataclasses.dataclass(frozen=True)
class ReversalCase:
    """Field and geometry of one reversal test on the unit square.

    velocity(x, t): (N, 2) -> (N, 2), jnp; periodic: periodic box, else walls.
    """

    name: str
    doc: str
    velocity: Callable
    center: tuple[float, float]
    radius: float
    periodic: bool
    steps: int
    dt: float
    save_every: int


def _params(case: ReversalCase) -> list[Param]:
    return [
        Param("nx", int, 100, "particles per side of the unit square", 8, 1000),
        Param("steps", int, case.steps, "steps before the reversal (as many after)", 1, 10**6),
        Param("dt", float, case.dt, "time step", 0.0, 1.0, low_open=True),
        *shift_params(),
        Param("phi_correction", bool, True, "Taylor correction of Phi after each shift (5.3)"),
        Param("renormalise", bool, True, "kernel-gradient correction in grad(Phi)"),
        Param("radius", float, case.radius, "radius of the phase-1 disc", 0.0, 0.5, low_open=True),
        Param("kernel", str, "quintic", "smoothing kernel", choices=("quintic", "wendland_c2")),
        Param("h_factor", float, 1.0, "smoothing length h in units of dx", 0.5, 3.0),
        Param("skin", float, 0.5, "Verlet skin in units of dx", 0.0, 3.0),
        Param("dtype", str, "float64", "floating-point precision", choices=("float32", "float64")),
        Param("save_every", int, case.save_every, "steps between saved frames", 1, 10**6),
    ]


def signed_distance(x, center, radius, domain: Domain):
    """(5.2) ``Phi = |x - c| - r`` (minimum image in periodic boxes). x: (N, 2) -> (N,)."""
    c = jnp.broadcast_to(jnp.asarray(center, dtype=x.dtype), x.shape)
    d = domain.distance_to_exact(x, c)
    return jnp.sqrt(jnp.sum(d * d, axis=-1)) - radius


def linear_r2(t, y) -> float:
    """R^2 of the least-squares line through (t, y): how linearly E_V grows (paper §5.1)."""
    y = np.asarray(y, np.float64)
    if np.ptp(y) == 0:
        return 1.0
    fit = np.polyval(np.polyfit(t, y, 1), t)
    return float(1.0 - np.sum((y - fit) ** 2) / np.sum((y - y.mean()) ** 2))


def _exact_phi_np(x, center, radius, periodic):
    d = np.asarray(x, np.float64) - np.asarray(center)
    if periodic:
        d -= np.round(d)
    return np.linalg.norm(d, axis=1) - radius


def _build(case: ReversalCase, prm: dict) -> Setup:
    dtype = jnp.float64 if prm["dtype"] == "float64" else jnp.float32
    nx, dt, steps = prm["nx"], prm["dt"], prm["steps"]
    dx = 1.0 / nx
    kernel = make_kernel(prm["kernel"], h=prm["h_factor"] * dx, dim=2)
    fluid_x = lattice((0.0, 0.0), (1.0, 1.0), dx)
    if case.periodic:
        walls = None
        domain = Domain((0.0, 0.0), (1.0, 1.0), periodic=True)
        x = fluid_x
    else:
        walls = BoxWalls.for_kernel((0.0, 0.0), (1.0, 1.0), dx=dx, support=kernel.support)
        domain = Domain(walls.outer_lo, walls.outer_hi, periodic=False)
        x = np.concatenate([fluid_x, walls.particles()])
    n_fluid = fluid_x.shape[0]
    kind = np.full(x.shape[0], WALL, np.int8)
    kind[:n_fluid] = FLUID
    x = jnp.asarray(x, dtype)
    shifting = prm["shifting"] == "xu"
    neighbors = Neighbors(domain=domain, cutoff=kernel.support, skin=prm["skin"] * dx)
    t_rev = steps * dt

    def make_step(c):
        stages = [advect_rk4(velocity=case.velocity, dt=dt, domain=domain, t_reverse=t_rev)]
        if shifting:
            stages += [
                refresh_neighbors(neighbors=neighbors, kernel=kernel),
                shift_xu(c=c, dt=dt, domain=domain, walls=walls,
                         classes=sweep_classes(x.shape[0], prm["shift_classes"])),
            ]
            if prm["phi_correction"]:
                stages.append(correct_phi(renormalise=prm["renormalise"], limit_radius=1.5 * dx))
        stages.append(advance_clock(dt=dt))
        return chain(*stages)

    step = make_step(prm["shift_c"])

    v0 = jnp.where(jnp.asarray(kind == FLUID)[:, None], case.velocity(x, 0.0), 0.0).astype(dtype)
    state = State(
        x=x,
        v=v0,
        phi=signed_distance(x, case.center, prm["radius"], domain).astype(dtype),
        kind=jnp.asarray(kind),
        volume=jnp.full(x.shape[0], dx * dx, dtype),
        t=jnp.asarray(0.0, dtype),
        step=jnp.asarray(0, jnp.int32),
        nbrs=neighbors.allocate(x) if shifting else None,
        shift=jnp.zeros_like(x),
        rebuilds=jnp.asarray(0, jnp.int32),
    )
    if not bool(jnp.any(state.phi[:n_fluid] < 0)):
        raise ParameterError(f"radius: the disc holds no particle at nx={nx}; increase radius or nx")
    x0 = np.asarray(x[:n_fluid], np.float64)
    n_phase1 = int(np.sum(np.asarray(state.phi[:n_fluid]) < 0))

    def observe(s: State) -> dict:
        return {"volume1": phase_volume(s)}

    def summarize(res: RunResult) -> dict:
        fin = res.state
        xf = np.asarray(fin.x[:n_fluid], np.float64)
        exact = _exact_phi_np(xf, case.center, prm["radius"], case.periodic)
        mis = misclassification(np.asarray(fin.phi[:n_fluid]) < 0, exact, dx=dx, n_phase1=n_phase1)
        d = xf - x0
        if case.periodic:
            d -= np.round(d)
        vol = res.history["volume1"].astype(np.float64)
        vn = vol / vol[0]
        ev = accumulated_volume_error(vn, dt)
        return {
            "scene": case.name,
            "n_particles": int(x.shape[0]),
            "n_fluid": int(n_fluid),
            "n_phase1": n_phase1,
            "steps_total": int(fin.step),
            "dt": dt,
            "t_reverse": t_rev,
            **mis,
            "position_error_max_dx": float(np.max(np.linalg.norm(d, axis=1)) / dx),
            "volume_error_max": float(np.max(np.abs(1.0 - vn))),
            "volume_error_final": float(abs(1.0 - vn[-1])),
            "E_V_final": float(ev[-1]),
            "E_V_linear_r2": linear_r2(np.arange(ev.size) * dt, ev),
            "neighbor_rebuilds": res.rebuilds,
            "neighbor_reallocations": res.reallocations,
            "neighbor_capacity": int(fin.nbrs.max_occupancy) if fin.nbrs is not None else 0,
            "compile_s": res.compile_s,
            "wall_s": res.wall_s,
            "ms_per_step": 1e3 * res.wall_s / max(int(fin.step), 1),
        }

    def exact_interface(frame_steps, n_markers=6000):
        """Marker points on the initial circle advected by the same RK4 (no shifting)."""
        th = np.linspace(0.0, 2 * np.pi, n_markers, endpoint=False)
        m = np.stack([case.center[0] + prm["radius"] * np.cos(th),
                      case.center[1] + prm["radius"] * np.sin(th)], axis=1)
        mdom = Domain((0.0, 0.0), (1.0, 1.0), periodic=case.periodic)
        mstep = chain(advect_rk4(velocity=case.velocity, dt=dt, domain=mdom, t_reverse=t_rev),
                      advance_clock(dt=dt))
        ms = State(x=jnp.asarray(m, dtype), v=jnp.zeros_like(jnp.asarray(m, dtype)), phi=None,
                   kind=jnp.zeros(n_markers, jnp.int8), volume=jnp.zeros(n_markers, dtype),
                   t=jnp.asarray(0.0, dtype), step=jnp.asarray(0, jnp.int32), nbrs=None,
                   rebuilds=jnp.asarray(0, jnp.int32))
        out = {0: m}
        targets = sorted(set(int(k) for k in frame_steps if k > 0))
        done = 0
        run = compilation.jit(lambda s, n: jax.lax.fori_loop(0, n, lambda i, c: mstep(c), s))
        for k in targets:
            ms = run(ms, k - done)
            done = k
            out[k] = np.asarray(ms.x)
        return out

    def figures(frames, res: RunResult, out_dir):
        total = 2 * steps
        want = [0, steps // 2, steps, total]
        have = sorted(frames)
        picks = [min(have, key=lambda k: abs(k - w)) for w in want]
        curves = exact_interface(picks)
        titles = [f"step {k}" + (" (reversal)" if k == steps else "") for k in picks]
        fluid = np.arange(x.shape[0]) < n_fluid
        label = f"{case.name}: shifting={prm['shifting']}, Φ correction={'on' if prm['phi_correction'] and shifting else 'off'}, nx={nx}"
        paths = [
            plots.snapshots(
                [frames[k] for k in picks], curves=[curves[k] for k in picks], titles=titles,
                fluid=fluid, path=f"{out_dir}/snapshots.png", suptitle=label,
                periodic=case.periodic,
            ),
            plots.interface_zoom(
                frames[picks[-1]], curve=curves[0], fluid=fluid, center=case.center,
                radius=prm["radius"], dx=dx, path=f"{out_dir}/final_zoom.png", title=label,
            ),
            plots.volume_history(
                res.history["volume1"], dt=dt, t_reverse=t_rev, path=f"{out_dir}/volume.png",
                title=label,
            ),
        ]
        return paths

    def make(theta):
        return state, make_step(theta.get("shift_c", prm["shift_c"]))

    return Setup(
        state=state, step=step, n_steps=2 * steps, neighbors=neighbors, observe=observe,
        summarize=summarize, figures=figures, dx=dx, dt=dt, make=make,
        differentiable={"shift_c": prm["shift_c"]} if shifting else {},
    )


def make_scene(case: ReversalCase) -> Scene:
    """A :class:`~isph_jax.scenes.Scene` for a reversal case."""
    return Scene(name=case.name, doc=case.doc, params=_params(case),
                 build=lambda prm: _build(case, prm))


