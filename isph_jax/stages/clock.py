"""The clock stage, last in every chain: ``t += dt``, ``step += 1``.

It also drops the per-step pair-geometry cache (``state.pairs = None``): the geometry is
rebuilt by the next step's neighbour refresh, so it is never part of the scan carry
(smaller carry, and the neighbour capacity can change between chunks).
"""
from __future__ import annotations

from ..state import State
from .chain import Stage, remakeable


@remakeable
def advance_clock(*, dt: float, name: str = "clock") -> Stage:
    """Advance time by ``dt`` and the step counter by one; clear ``state.pairs``."""

    def apply(state: State, carry, links):
        return state.replace(t=state.t + dt, step=state.step + 1, pairs=None), carry

    return Stage(name=name, apply=apply)
