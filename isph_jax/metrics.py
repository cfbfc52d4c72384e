"""Measures a run can report (SPEC §5, §7): phase volume, V_n, E_V, misclassification."""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .state import State

__all__ = [
    "phase_volume",
    "accumulated_volume_error",
    "misclassification",
]


def phase_volume(state: State) -> jnp.ndarray:
    """Volume (area in 2D) of phase 1: sum of fluid particle volumes with ``Phi < 0``."""
    inside = state.fluid & (state.phi < 0)
    return jnp.sum(jnp.where(inside, state.volume, 0.0))


def accumulated_volume_error(vn, dt: float) -> np.ndarray:
    """``E_V(t_n) = (dt/2) sum_{r<n} (|1 - V_n(t_r)| + |1 - V_n(t_{r+1})|)`` (5.6).

    vn: (T,) normalised volume at steps 0..T-1. Returns (T,) with ``E_V(0) = 0``."""
    e = np.abs(1.0 - np.asarray(vn, dtype=np.float64))
    return np.concatenate([[0.0], np.cumsum(0.5 * dt * (e[1:] + e[:-1]))])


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
