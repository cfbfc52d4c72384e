"""What a scene is: typed parameters plus a builder of the initial state and chain."""
from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

from ..neighbors import Neighbors
from ..params import Param
from ..run import RunResult
from ..state import State

__all__ = ["Scene", "Setup", "shift_params"]


def shift_params() -> list[Param]:
    """The particle-shifting parameters of every scene that shifts (SPEC §4)."""
    return [
        Param("shifting", str, "xu", "particle shifting", choices=("none", "xu")),
        Param("shift_c", float, 0.04, "Xu shifting constant C in (4.1)", 0.0, 1.0, low_open=True),
        Param("shift_classes", int, 1,
              "random particle classes the Xu shift sweeps in turn (1: all at once; "
              "k > 1: each class sees the classes before it shifted, a k-colour "
              "Gauss-Seidel sweep that breaks a lattice's symmetry)", 1, 64),
    ]


@dataclasses.dataclass(frozen=True)
class Setup:
    """A built scene, ready for :func:`isph_jax.run.simulate`.

    state: initial State; step: the composed chain; n_steps: total steps;
    neighbors: the neighbour-list builder; observe: per-step scalars;
    summarize(result) -> metrics dict; figures(frames, result, out_dir) -> list of paths;
    dx: particle spacing; dt: time step; until(history) -> bool: stop early (steady state); save_every: frame interval when
    the scene derives it (else the ``save_every`` parameter).
    differentiable: the continuous parameters a differentiable run may trace, with
    their built values; make(theta) -> (state, step): the initial state and chain for
    traced values ``theta`` (a dict over some of those names), everything else as
    built (:mod:`isph_jax.differentiable`).
    """

    state: State
    step: Callable[[State], State]
    n_steps: int
    neighbors: Neighbors
    observe: Callable[[State], dict]
    summarize: Callable[[RunResult], dict]
    figures: Callable
    dx: float
    dt: float
    until: Callable[[dict], bool] | None = None
    save_every: int | None = None
    differentiable: dict = dataclasses.field(default_factory=dict)
    make: Callable[[dict], tuple] | None = None


@dataclasses.dataclass(frozen=True)
class Scene:
    """A named scene: its parameters (with defaults and ranges) and its builder."""

    name: str
    doc: str
    params: Sequence[Param]
    build: Callable[[dict], Setup]
