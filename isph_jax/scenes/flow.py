"""What the ISPH flow scenes share: the stage chain, the time-step rule, CG statistics."""
from __future__ import annotations

import jax
import numpy as np

from ..domain import Domain
from ..kernels import Kernel
from ..neighbors import Neighbors
from ..operators import pair_geometry
from ..params import Param
from ..preconditioners import MAX_BLOCKS, CoarseCorrection, CoarseGrid
from ..stages import (advance_clock, chain, refresh_neighbors, shift_xu, sweep_classes,
                      taylor_correct)
from ..stages.projection import begin_step, pressure_operator, pressure_project, update_positions
from ..stages.viscosity import implicit_viscous_predict, viscous_predict
from ..state import State
from ..walls import BoxWalls, confine, extrapolated_wall_velocity
from .base import shift_params

__all__ = ["solver_params", "isph_chain", "stable_dt", "cg_metrics", "solver_counters",
           "viscous_nu"]

VISCOUS = ("explicit", "implicit", "crank-nicolson")
_THETA = {"implicit": 1.0, "crank-nicolson": 0.5}


def viscous_nu(prm: dict, nu_max: float) -> float | None:
    """The ``nu_max`` :func:`stable_dt` takes: ``nu_max`` for the explicit viscous step,
    None (no viscous limit) for the implicit ones."""
    return nu_max if prm["viscous"] == "explicit" else None


def solver_params(*, nx: int, dtype: str = "float64", save_every: int = 50,
                  density_relaxation: float = 0.0,
                  pressure_gradient: str = "difference", viscous: str = "explicit") -> list[Param]:
    """Parameters every ISPH flow scene takes."""
    return [
        Param("nx", int, nx, "particles per side of the unit square", 8, 1000),
        Param("dt", float, None, "time step (default: the advective/viscous limit)", 0.0, 1.0,
              low_open=True, optional=True),
        Param("cfl", float, 1.0, "fraction of the stable time step used when dt is not set", 0.0, 4.0,
              low_open=True),
        Param("viscous", str, viscous,
              "viscous predictor (3.2): explicit Euler (time step <= 0.125 h^2 / nu), or a "
              "second CG per step: backward Euler ('implicit') or Crank-Nicolson, which lift "
              "the viscous time-step limit", choices=VISCOUS),
        *shift_params(),
        Param("velocity_correction", bool, False,
              "Taylor-correct velocity and pressure after shifting (4.3)"),
        Param("density_relaxation", float, density_relaxation,
              "alpha of the density-invariance PPE source (0: the paper's divergence-only PPE)",
              0.0, 1.0),
        Param("pressure_gradient", str, pressure_gradient,
              "pressure gradient in (3.4): the paper's difference form (2.6) or the "
              "momentum-conserving symmetric form", choices=("difference", "symmetric")),
        Param("cg_tol", float, 1e-6, "CG relative residual tolerance", 0.0, 0.1, low_open=True),
        Param("cg_maxiter", int, 1000, "CG iteration cap", 1, 100000),
        Param("preconditioner", str, "two-level",
              "CG preconditioner: Jacobi + coarse-grid correction, or Jacobi alone",
              choices=("two-level", "jacobi")),
        Param("coarse_block", float, 4.0,
              "edge of the two-level preconditioner's coarse blocks, in units of dx "
              f"(grown so that there are at most {MAX_BLOCKS} blocks)", 1.0, 1000.0),
        Param("kernel", str, "quintic", "smoothing kernel", choices=("quintic", "wendland_c2")),
        Param("h_factor", float, 1.0, "smoothing length h in units of dx", 0.5, 3.0),
        Param("skin", float, 0.5, "Verlet skin in units of dx", 0.0, 3.0),
        Param("dtype", str, dtype, "floating-point precision", choices=("float32", "float64")),
        Param("save_every", int, save_every, "steps between saved frames", 1, 10**6),
    ]


def stable_dt(*, h: float, u_ref: float, nu_max: float | None) -> float:
    """SPEC §2: ``dt <= 0.25 h / V_max`` (advective) and ``dt <= 0.125 h^2 / nu_max``
    (viscous; ``nu_max=None`` for an implicit viscous step); no sound speed."""
    adv = 0.25 * h / u_ref
    return adv if nu_max is None else min(adv, 0.125 * h * h / nu_max)


def coarse_correction(state: State, *, prm: dict, domain: Domain, kernel: Kernel):
    """The two-level preconditioner's coarse blocks (``coarse_block`` dx) and the
    inverse of the Galerkin coarse operator of ``state`` (the initial configuration), or
    None for Jacobi.  ``state.nbrs`` must be allocated."""
    if prm["preconditioner"] != "two-level":
        return None
    grid = CoarseGrid.over(lo=domain.lo, hi=domain.hi, block=prm["coarse_block"] / prm["nx"])
    with jax.ensure_compile_time_eval():
        s = state.replace(pairs=pair_geometry(state.x, state.nbrs.idx, domain=domain, kernel=kernel))
        op = pressure_operator(s, h=kernel.h)
    return CoarseCorrection.of(grid, x=state.x, diag=op.diag_pairs, offdiag=op.offdiag,
                               cols=op.cols, rank_one=op.rank_one)


def isph_chain(*, dt: float, domain: Domain, neighbors: Neighbors, kernel: Kernel,
               prm: dict, state: State, walls: BoxWalls | None = None, gravity=None, harmonic=False,
               interface_stages=(), wall_velocity=None):
    """The projection step (3.1)-(3.5) (viscous predictor as ``prm["viscous"]``), then
    (if asked) shifting, its Taylor corrections and any interface stages, then the clock.
    ``state``: the initial state (its configuration gives the two-level preconditioner's
    coarse operator; it must carry ``visc_iters`` for an implicit viscous step)."""
    h = kernel.h
    with jax.ensure_compile_time_eval():  # constants, also when the chain is built under a trace
        w0, n0 = float(kernel.w(0.0)), kernel.lattice_sum(1.0 / prm["nx"])
    coarse = coarse_correction(state, prm=prm, domain=domain, kernel=kernel)
    wall_bc = [] if wall_velocity is None else [extrapolated_wall_velocity(prescribed=wall_velocity)]
    stages = [
        begin_step(dt=dt, domain=domain),
        refresh_neighbors(neighbors=neighbors, kernel=kernel),
        *wall_bc,
        viscous_predict(dt=dt, h=h, gravity=gravity, harmonic=harmonic)
        if prm["viscous"] == "explicit" else
        implicit_viscous_predict(dt=dt, h=h, gravity=gravity, harmonic=harmonic,
                                 theta=_THETA[prm["viscous"]]),
        *wall_bc,
        pressure_project(dt=dt, h=h, tol=prm["cg_tol"], maxiter=prm["cg_maxiter"],
                         density_relaxation=prm["density_relaxation"],
                         w0=w0, n0=n0, gradient_form=prm["pressure_gradient"],
                         coarse=coarse),
        update_positions(dt=dt, domain=domain),
    ]
    if walls is not None:
        stages.append(confine(walls=walls))
    if prm["shifting"] == "xu":
        stages += [refresh_neighbors(neighbors=neighbors, kernel=kernel),
                   shift_xu(c=prm["shift_c"], dt=dt, domain=domain, walls=walls,
                            classes=sweep_classes(state.n, prm["shift_classes"]))]
        if walls is not None:
            stages.append(confine(walls=walls))
        if prm["velocity_correction"]:
            # the pressure is re-solved every step, so its correction only moves the CG
            # warm start
            stages += [taylor_correct("v"), taylor_correct("p")]
        stages += list(interface_stages)
    stages.append(advance_clock(dt=dt))
    return chain(*stages)


CG_FAIL_FACTOR = 100.0  # a solve this far above tolerance ends the run
BLOWUP_FACTOR = 10.0  # a fluid speed this many times the reference speed ends the run


def stability_guards(s, *, umax, u_ref: float, cg_tol: float) -> dict:
    """Per-step ``ok_*`` observations the runner enforces: the CG relative residual must
    stay within ``CG_FAIL_FACTOR x cg_tol`` (a solve between 1x and 100x the tolerance
    is kept but counted in ``cg_not_converged`` and warned about), and the fluid speed
    below ``BLOWUP_FACTOR x u_ref`` (these flows never exceed their reference speed)."""
    return {"ok_cg_residual": s.cg_residual <= CG_FAIL_FACTOR * cg_tol,
            "ok_umax": umax <= BLOWUP_FACTOR * u_ref}


def solver_counters(s: State) -> dict:
    """Per-step observations of the linear solves: the pressure CG's iterations and
    relative residual, and the implicit viscous CG's iterations where there is one."""
    extra = {} if s.visc_iters is None else {"visc_iters": s.visc_iters}
    return {"cg_iters": s.cg_iters, "cg_residual": s.cg_residual, **extra}


def cg_metrics(history: dict, tol: float) -> dict:
    it = np.asarray(history["cg_iters"][1:])
    res = np.asarray(history["cg_residual"][1:])
    out = {
        "cg_iters_mean": float(it.mean()) if it.size else 0.0,
        "cg_iters_max": int(it.max()) if it.size else 0,
        "cg_residual_max": float(res.max()) if res.size else 0.0,
        "cg_not_converged": int(np.sum(res > tol)),
    }
    if "visc_iters" in history and it.size:
        vit = np.asarray(history["visc_iters"][1:])
        out.update(visc_cg_iters_mean=float(vit.mean()), visc_cg_iters_max=int(vit.max()))
    return out


