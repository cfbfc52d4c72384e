"""Measures a run reports (the paper's §5 and the usual ones): per-step observations,
the run summary every case shares, and the volume and misclassification measures.

:func:`observations` and :func:`summary` are the shared defaults a built case
(:class:`~isph_jax.setup.Setup`) records and reports, written once for every case; a
case adds its own through ``Case.observe`` and ``Case.summarize``.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .options import ISPH
from .stages.interface import phase_volume as _phase_volume
from .state import State

__all__ = ["summarize", "headline", "phase_volume", "kinetic_energy", "accumulated_volume_error",
           "misclassification", "observations", "summary", "cg_metrics", "linear_r2",
           "BLOWUP_FACTOR", "host_sdf"]

BLOWUP_FACTOR = 10.0  # a fluid speed this many times the case's u_ref ends the run


def phase_volume(state: State) -> jnp.ndarray:
    """Volume (area in 2D) of phase 1 of a state (the paper's §5 ``V``:
    :func:`isph_jax.stages.interface.phase_volume`)."""
    return _phase_volume(state.phi, state.volume, state.fluid)


def kinetic_energy(state: State) -> jnp.ndarray:
    """``0.5 sum_i V_i |v_i|^2`` over the fluid particles (the observation ``ke``)."""
    return 0.5 * jnp.sum(jnp.where(state.fluid, state.volume * jnp.sum(state.v**2, axis=1),
                                   0.0))


def accumulated_volume_error(vn, dt: float) -> np.ndarray:
    """``E_V(t_n) = (dt/2) sum_{r<n} (|1 - V_n(t_r)| + |1 - V_n(t_{r+1})|)`` (5.6).

    vn: (T,) normalised volume at steps 0..T-1. Returns (T,) with ``E_V(0) = 0``."""
    e = np.abs(1.0 - np.asarray(vn, dtype=np.float64))
    return np.concatenate([[0.0], np.cumsum(0.5 * dt * (e[1:] + e[:-1]))])


def linear_r2(t, y) -> float:
    """R^2 of the least-squares line through (t, y): how linearly E_V grows (paper §5.1)."""
    y = np.asarray(y, np.float64)
    if np.ptp(y) == 0:
        return 1.0
    fit = np.polyval(np.polyfit(t, y, 1), t)
    return float(1.0 - np.sum((y - fit) ** 2) / np.sum((y - y.mean()) ** 2))


def host_sdf(fn, x) -> np.ndarray:
    """A signed distance function evaluated in float64 on the host (measures: the
    exact phase of a particle), whatever the run's precision."""
    with jax.enable_x64(True):
        return np.asarray(fn(jnp.asarray(np.asarray(x, np.float64))), np.float64)


def misclassification(phase1, exact_phi, *, dx: float, n_phase1: int, tie=1e-6, deep=2.0):
    """Compare particle phases with the exact interface.

    phase1: (M,) bool, the particles' phase (``Phi < 0``); exact_phi: (M,) signed
    distance of their positions to the exact interface (< 0 inside phase 1).  Particles
    within ``tie * dx`` of the exact interface are ties (lattice points can lie on it)
    and are not counted; ``misclassified_deep`` counts those farther than ``deep * dx``.
    """
    phase1 = np.asarray(phase1, bool)
    exact_phi = np.asarray(exact_phi, np.float64)
    wrong = (phase1 != (exact_phi < 0)) & (np.abs(exact_phi) > tie * dx)
    n_wrong = int(np.sum(wrong))
    return {
        "misclassified": n_wrong,
        "misclassified_deep": int(np.sum(wrong & (np.abs(exact_phi) > deep * dx))),
        "misclassified_fraction": n_wrong / max(int(n_phase1), 1),
    }


def _is_flow(setup) -> bool:
    return isinstance(setup.case.solver, ISPH)


def observations(setup):
    """The per-step scalars of a built case: for the flow solver the kinetic energy
    ``ke`` and the largest fluid speed ``umax`` of the fluid, with the guard ``ok_umax``
    (a speed above ``BLOWUP_FACTOR x u_ref`` ends the run); with two phases the
    phase-1 volume ``volume1``; then the case's own ``Case.observe``.  (The stages add
    theirs: CG iterations and residual, neighbour rebuilds, ...)"""
    flow, two = _is_flow(setup), len(setup.case.phases) == 2
    limit = BLOWUP_FACTOR * setup.u_ref
    own = setup.case.observe

    def observe(s: State) -> dict:
        out = {}
        if flow:
            sp2 = jnp.sum(s.v**2, axis=1)
            umax = jnp.sqrt(jnp.max(jnp.where(s.fluid, sp2, 0.0)))
            out.update(ke=kinetic_energy(s), umax=umax, ok_umax=umax <= limit)
        if two:
            out["volume1"] = phase_volume(s)
        if own is not None:
            out.update(own(s))
        return out

    return observe


def cg_metrics(history: dict, tol: float) -> dict:
    """Statistics of the pressure solves (and the viscous ones, if any) over the run."""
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


def summary(res, setup) -> dict:
    """The summary every case reports: sizes, steps, time step, neighbour rebuilds and
    reallocations (and the list's final capacity), compilation and run times; for the
    flow solver the CG statistics; with two phases the phase-1 particle count and the
    volume measures of the paper's §5.1: ``max |1 - V_n|``, the final ``|1 - V_n|``,
    ``E_V(t_end)`` (5.6) and how linearly ``E_V`` grows (R^2)."""
    fin, h = res.state, res.history
    steps = int(fin.step)
    out = {"scene": setup.case.name, "n_particles": int(fin.n), "n_fluid": setup.n_fluid,
           "steps_total": steps, "dt": setup.dt, "t_end": float(fin.t),
           "neighbor_rebuilds": res.rebuilds, "neighbor_reallocations": res.reallocations,
           "neighbor_capacity": int(fin.nbrs.max_occupancy) if fin.nbrs is not None else 0,
           "compile_s": res.compile_s, "wall_s": res.wall_s,
           "ms_per_step": 1e3 * res.wall_s / max(steps, 1)}
    if _is_flow(setup):
        out.update(cg_metrics(h, setup.case.solver.cg.tol))
    if "volume1" in h:
        vn = np.asarray(h["volume1"], np.float64) / float(h["volume1"][0])
        ev = accumulated_volume_error(vn, setup.dt)
        phi0 = np.asarray(setup.state.phi)[:setup.n_fluid]
        out.update(n_phase1=int(np.sum(phi0 < 0)),
                   volume_error_max=float(np.max(np.abs(1.0 - vn))),
                   volume_error_final=float(abs(1.0 - vn[-1])), E_V_final=float(ev[-1]),
                   E_V_linear_r2=linear_r2(np.arange(ev.size) * setup.dt, ev))
    return out


def headline(metrics: dict) -> str:
    """One line for the end of a run: size, steps, times and the case's headline
    measures (``metrics["headline"]``: ``Case.headline``, those present)."""
    parts = [f"{metrics.get('n_particles', '?')} particles, {metrics.get('steps_total', '?')} "
             f"steps in {metrics.get('wall_s', 0.0):.1f} s "
             f"(+ {metrics.get('compile_s', 0.0):.1f} s compiling)"]
    shown = [f"{k} {metrics[k]:.4g}" if isinstance(metrics[k], float) else f"{k} {metrics[k]}"
             for k in metrics.get("headline", ()) if k in metrics]
    return "; ".join(parts + ([", ".join(shown)] if shown else []))


def summarize(res, setup) -> dict:
    """:func:`summary` with the case's own measures (``Case.summarize``) on top."""
    out = summary(res, setup)
    if setup.case.summarize is not None:
        out.update(setup.case.summarize(res, setup))
    out["headline"] = list(setup.case.headline)
    return out
