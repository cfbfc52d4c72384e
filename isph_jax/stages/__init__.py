"""Stages of a time step, composed like optax transformations.

A *stage* is a pure function ``State -> State`` built from keyword-only configuration.
A scene picks its chain, e.g. the paper's transport test with interface correction::

    step = chain(
        advect_rk4(velocity=field, dt=dt, domain=domain, t_reverse=0.5),
        refresh_neighbors(neighbors=nb, kernel=kernel),
        shift_xu(c=0.04, dt=dt, domain=domain),
        correct_phi(limit_radius=1.5 * dx),
        advance_clock(dt=dt),
    )

A chain without ``shift_xu`` compiles no shifting; a chain without ``correct_phi``
carries Φ (the colour) unchanged.  Stages read the pair geometry cached in
``state.pairs`` by ``refresh_neighbors``; the Taylor corrections read it *before* the
shift moved the particles, which is what (4.3)/(5.3) need (expansion about the old
position).
"""
from __future__ import annotations

from typing import Callable

from ..state import State
from .advect import advect_rk4
from .clock import advance_clock
from .neighbors import refresh_neighbors
from .shifting import correct_phi, shift_xu, sweep_classes, taylor_correct

Stage = Callable[[State], State]

__all__ = [
    "Stage",
    "chain",
    "advect_rk4",
    "advance_clock",
    "refresh_neighbors",
    "shift_xu",
    "sweep_classes",
    "taylor_correct",
    "correct_phi",
]


def chain(*stages: Stage) -> Stage:
    """Compose stages left to right into one step function ``State -> State``."""
    stages = tuple(s for s in stages if s is not None)

    def step(state: State) -> State:
        for stage in stages:
            state = stage(state)
        return state

    step.stages = stages
    return step
