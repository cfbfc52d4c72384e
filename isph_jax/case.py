"""A case: a flow described by its parts, validated at construction.

::

    import isph_jax as ij

    case = ij.Case(
        box=ij.Box(lo=(0, 0), hi=(1, 1), periodic=(True, False),
                   walls={"top": ij.NoSlip(velocity=(1.0, 0.0)), "bottom": ij.NoSlip()}),
        dx=1 / 40,
        phases=[ij.Phase(rho=1.0, mu=0.01),                               # fills the box
                ij.Phase(rho=1.0, mu=2.0, region=ij.sdf.half_plane((0, 0.5), (0, -1)))],
        solver=ij.ISPH(shifting=ij.Xu(c=0.04), interface=ij.TaylorPhi()),
        t_end=20.0,
    )
    setup = ij.build(case)        # particles, chain of stages, time step: a Setup

A case holds no particles and no stages: :func:`isph_jax.setup.build` makes them.
Every float setting that is not *static* (viscosities, densities, the body force, a
wall's velocity, the shift's C, ...) can be traced by :func:`isph_jax.scene_function`
through its dotted path (``"phases.1.mu"``, ``"solver.shifting.c"``,
``"box.walls.top.velocity"``); :func:`isph_jax.paths.settings` lists the paths and
:func:`isph_jax.paths.with_settings` replaces values by path (the CLI's ``--set`` on a case).

Conventions: the phase of a particle is ``sign(Phi)`` (paper §5); ``phases[1]``
occupies its region, where ``Phi = region(x) < 0`` (the paper's "phase 1"), and
``phases[0]`` the rest.  Regions are functions of the positions (N, d) -> (N,): a
signed distance (negative inside) or a boolean mask (True inside); Φ needs a distance.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .options import (ISPH, Numerics, Options, Prescribed, check_field, is_traced, options,
                      setting)
from .params import ParameterError

__all__ = ["Case", "Box", "NoSlip", "FreeSlip", "Phase", "Solid", "Insert", "Replace",
           "SIDES", "is_vector"]

SIDES = ("left", "right", "bottom", "top", "back", "front")  # (axis 0 lo, hi), (axis 1 ...), ...


def is_vector(value, dim=None) -> bool:
    if is_traced(value):
        return dim is None or np.shape(value) == (dim,)
    if isinstance(value, (str, bytes)) or not np.ndim(value) == 1:
        return False
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return bool(np.all(np.isfinite(arr))) and (dim is None or arr.shape == (dim,))


def _velocity_ok(value, dim) -> bool:
    return value is None or callable(value) or is_vector(value, dim)


@options
class NoSlip(Options):
    """A no-slip wall (paper §3): the fluid sticks to it.  ``velocity``: None (at rest),
    a vector (the wall slides in its own surface at that velocity, as a lid), or a
    function of time ``t -> (d,)`` (jnp)."""

    velocity: Any = setting(None, "wall velocity: None, a vector, or a function of t")

    def validate(self):
        if not _velocity_ok(self.velocity, None):
            raise ParameterError(f"NoSlip.velocity: must be None, a vector of numbers or a "
                                 f"function of time t -> (d,), got {self.velocity!r}")


@options
class FreeSlip(Options):
    """A free-slip box wall at rest: no flow through it and no shear stress on it (the
    side walls of Hysing et al.'s rising bubble).  Its particles mirror the normal
    component of the fluid velocity next to them and copy the tangential ones
    (:func:`~isph_jax.stages.boundary.wall_velocity`)."""


@options
class Solid(Options):
    """Wall particles filling ``region`` (sdf (N, d) -> (N,) < 0 inside, or a mask):
    an obstacle of any shape.  ``velocity`` as for :class:`NoSlip`."""

    region: Callable = setting(None, "the solid's signed distance function or mask")
    velocity: Any = setting(None, "wall velocity: None, a vector, or a function of t")

    def validate(self):
        if not callable(self.region):
            raise ParameterError(f"Solid.region: must be a function of the positions "
                                 f"(N, d) -> (N,), got {self.region!r}")
        if not _velocity_ok(self.velocity, None):
            raise ParameterError(f"Solid.velocity: must be None, a vector of numbers or a "
                                 f"function of time t -> (d,), got {self.velocity!r}")


@options
class Box(Options):
    """The axis-aligned box ``[lo, hi]``: periodic per axis, or walled.

    ``periodic``: a bool, or one per axis.  ``walls``: the wall of each side of a
    non-periodic axis, by name (``left``/``right`` for axis 0, ``bottom``/``top`` for
    axis 1, ``back``/``front`` for axis 2), ``NoSlip(...)`` or ``FreeSlip()``; sides
    left out get ``NoSlip()``.  Box
    walls are ``ceil(support / dx)`` layers of particles beyond each walled face."""

    lo: tuple = setting(doc="lower corner", static=True)
    hi: tuple = setting(doc="upper corner", static=True)
    periodic: Any = setting(False, "periodic flag, one for all axes or one per axis",
                            types=(bool, tuple, list), static=True)
    walls: Mapping = setting(None, "walls by side name")

    @property
    def dim(self) -> int:
        return len(self.lo)

    @property
    def axes_periodic(self) -> tuple[bool, ...]:
        p = self.periodic
        return (bool(p),) * self.dim if isinstance(p, (bool, np.bool_)) else tuple(map(bool, p))

    def validate(self):
        if not (is_vector(self.lo) and is_vector(self.hi)) or len(self.lo) != len(self.hi):
            raise ParameterError(f"Box.lo, Box.hi: must be two vectors of the same length, "
                                 f"got {self.lo!r}, {self.hi!r}")
        if len(self.lo) not in (2, 3):
            raise ParameterError(f"Box.lo: 2 or 3 dimensions, got {len(self.lo)}")
        object.__setattr__(self, "lo", tuple(float(v) for v in self.lo))
        object.__setattr__(self, "hi", tuple(float(v) for v in self.hi))
        if any(h <= l for l, h in zip(self.lo, self.hi)):
            raise ParameterError(f"Box.hi: must exceed Box.lo on every axis, got lo={self.lo} "
                                 f"hi={self.hi}")
        per = self.periodic
        if not isinstance(per, (bool, np.bool_)) and (
                not isinstance(per, (tuple, list)) or len(per) != self.dim
                or not all(isinstance(p, (bool, np.bool_)) for p in per)):
            raise ParameterError(f"Box.periodic: must be a bool or {self.dim} bools, got {per!r}")
        if not isinstance(per, (bool, np.bool_)):
            object.__setattr__(self, "periodic", tuple(bool(p) for p in per))
        walls = dict(self.walls or {})
        sides = SIDES[:2 * self.dim]
        for name, wall in walls.items():
            if name not in sides:
                raise ParameterError(f"Box.walls: unknown side {name!r}; sides are "
                                     f"{', '.join(sides)}")
            if self.axes_periodic[sides.index(name) // 2]:
                raise ParameterError(f"Box.walls[{name!r}]: the axis of side {name!r} is "
                                     "periodic; it has no wall")
            if not isinstance(wall, (NoSlip, FreeSlip)):
                raise ParameterError(f"Box.walls[{name!r}]: must be NoSlip(...) or "
                                     f"FreeSlip(), got {wall!r}")
            if isinstance(wall, NoSlip) and not _velocity_ok(wall.velocity, self.dim):
                raise ParameterError(f"Box.walls[{name!r}].velocity: must be None, a vector of "
                                     f"{self.dim} numbers or a function of time t -> "
                                     f"({self.dim},), got {wall.velocity!r}")
        for i, name in enumerate(sides):
            if not self.axes_periodic[i // 2]:
                walls.setdefault(name, NoSlip())
        object.__setattr__(self, "walls", {k: walls[k] for k in sides if k in walls})


@options
class Phase(Options):
    """One fluid: density ``rho`` and dynamic viscosity ``mu`` (the ISPH solver needs
    it; ``mu = 0`` in every phase: inviscid, the predictor has no viscous term).
    ``region``: where this phase starts, a signed distance function (N, d) -> (N,)
    negative inside, which becomes Φ; the first phase has none (it fills the rest)."""

    rho: float = setting(1.0, "density", low=0.0, low_open=True, kind=float)
    mu: float | None = setting(None, "dynamic viscosity", low=0.0, kind=float)
    region: Callable | None = setting(None, "signed distance function of the phase's region")

    def validate(self):
        if self.region is not None and not callable(self.region):
            raise ParameterError(f"Phase.region: must be a signed distance function of the "
                                 f"positions (N, d) -> (N,), got {self.region!r}")


def _check_edit(edit, what: str):
    if not callable(edit.stage):  # a Stage is callable too
        raise ParameterError(f"{what}.stage: must be a Stage or a function "
                             f"make(ctx, **params) -> Stage, got {edit.stage!r}")
    if not isinstance(edit.params, Mapping) or not all(isinstance(k, str) for k in edit.params):
        raise ParameterError(f"{what}.params: must be a mapping of names to numbers, "
                             f"got {edit.params!r}")


def _made(edit, ctx):
    """The edit's stage: given, or made by ``stage(ctx, **params)``."""
    if hasattr(edit.stage, "apply") and hasattr(edit.stage, "init"):
        return edit.stage
    return edit.stage(ctx, **dict(edit.params))


@dataclasses.dataclass(frozen=True, eq=False)
class Insert:
    """A chain edit (``Case(stages=[Insert(...)])``): ``stage``, a
    :class:`~isph_jax.stages.Stage` or ``make(ctx, **params) -> Stage`` (called at
    every build with a :class:`~isph_jax.setup.StageContext`: the case, its traced
    settings included, the time step, kernel, domain, neighbour builder), right after the first
    link named ``after`` or before the first named ``before``.  ``params``: the stage's
    own numbers, settings of the case at ``stages.<i>.params.<name>`` (``--set``,
    recorded with the run, traceable by :func:`isph_jax.scene_function`)."""

    stage: Any = dataclasses.field(metadata={"opaque": True})  # code, not a setting
    after: str | None = None
    before: str | None = None
    params: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        _check_edit(self, "Insert")
        if (self.after is None) == (self.before is None):
            raise ParameterError("Insert: give exactly one of after= or before= (a stage name)")

    def apply(self, chain, ctx):
        """``chain`` with the stage inserted (``Chain.insert``); ``ctx`` the build's
        :class:`~isph_jax.setup.StageContext`."""
        return chain.insert(_made(self, ctx), after=self.after, before=self.before)


@dataclasses.dataclass(frozen=True, eq=False)
class Replace:
    """A chain edit: every link named ``name`` replaced by ``stage`` (a Stage or
    ``make(ctx, **params) -> Stage``, as for :class:`Insert`)."""

    name: str
    stage: Any = dataclasses.field(metadata={"opaque": True})
    params: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        _check_edit(self, "Replace")
        if not isinstance(self.name, str) or not self.name:
            raise ParameterError(f"Replace.name: must be a stage name, got {self.name!r}")

    def apply(self, chain, ctx):
        """``chain`` with the link replaced (``Chain.replace``)."""
        return chain.replace(self.name, _made(self, ctx))


@options
class Case(Options):
    """A flow: geometry, fluids, initial fields, forcing, the solver and its numerics,
    the run's length and what to measure.

    Geometry: ``box`` (:class:`Box`), lattice spacing ``dx``, ``fluid`` (a region the
    fluid lattice is kept in: sdf or mask; default the whole box), ``solids`` (wall
    regions, :class:`Solid`), ``jitter`` (a random displacement of the lattice, in units
    of ``dx``, uniform per coordinate, fixed by ``seed``), ``displacement`` (a
    deterministic displacement ``d(x) -> (N, d)`` of the fluid lattice, added after the
    jitter: e.g. an eigenmode that carries a perturbation smaller than ``dx``).
    Fluids: ``phases`` (one or two :class:`Phase`).
    Initial fields: ``velocity(x) -> (N, d)`` and ``pressure(x) -> (N,)`` (jnp; default
    rest and zero; a :class:`~isph_jax.options.Prescribed` flow starts at its field).
    Forcing: ``body_force``, a vector or ``g(x, t) -> (N, d)``; ``surface_tension``, the
    coefficient sigma of the interface between two phases (the continuum surface force
    with Φ's normal and curvature, :mod:`isph_jax.stages.surface_tension`).
    Solver: ``solver`` (:class:`~isph_jax.options.ISPH` or
    :class:`~isph_jax.options.Prescribed`), ``numerics``
    (:class:`~isph_jax.options.Numerics`), ``u_ref`` (the velocity scale of the
    advective time-step limit and of the blow-up guard, 10 ``u_ref``; default the
    largest initial fluid or wall speed).
    Run: ``t_end``, ``save_every`` (steps between saved frames; default: ``frames``
    evenly spaced frames after t = 0), ``name``.
    Measures, added to the shared ones (:mod:`isph_jax.metrics`): ``observe(state) ->
    dict`` of per-step scalars, ``summarize(result, setup) -> dict``,
    ``figures(frames, result, setup, out_dir) -> [paths]`` (``frames``: step -> frame, each
    read from its file when asked, :class:`~isph_jax.io.Frames`), ``until(history, setup) ->
    bool`` (stop early, checked after every saved chunk), ``headline`` (the summary
    measures the command line prints when the run ends).
    Physics of one's own: ``stages``, :class:`Insert` / :class:`Replace` edits applied
    in order to the chain the solver's scheme builds.
    """

    box: Box = setting(doc="the box", types=(Box,))
    dx: float = setting(doc="lattice spacing", low=0.0, low_open=True, kind=float, static=True)
    t_end: float = setting(doc="end time", low=0.0, low_open=True, kind=float, static=True)
    solver: Any = setting(default_factory=ISPH, doc="ISPH() or Prescribed(...)",
                          types=(ISPH, Prescribed))
    phases: Sequence = setting((Phase(),), "one or two phases")
    fluid: Callable | None = setting(None, "region holding fluid (sdf or mask)")
    solids: Sequence = setting((), "solid wall regions")
    velocity: Callable | None = setting(None, "initial velocity v(x)")
    pressure: Callable | None = setting(None, "initial pressure p(x)")
    body_force: Any = setting(None, "body force per unit mass: a vector or g(x, t)")
    surface_tension: float = setting(0.0, "surface tension coefficient sigma of the interface",
                                     low=0.0, kind=float)
    numerics: Numerics = setting(default_factory=Numerics, doc="Numerics(...)",
                                 types=(Numerics,))
    jitter: float = setting(0.0, "random lattice displacement in units of dx", low=0.0,
                            high=0.5, kind=float, static=True)
    seed: int = setting(0, "seed of the lattice displacement", low=0, high=2**31 - 1,
                        kind=int, static=True)
    displacement: Callable | None = setting(None, "displacement d(x) of the fluid lattice")
    u_ref: float | None = setting(None, "velocity scale of the time-step rule", low=0.0,
                                  low_open=True, kind=float, static=True)
    save_every: int | None = setting(None, "steps between saved frames", low=1, high=10**7,
                                     kind=int, static=True)
    frames: int = setting(10, "frames saved after t = 0 when save_every is not set", low=1,
                          high=10**6, kind=int, static=True)
    name: str = setting("case", "name of the case in outputs", kind=str, static=True)
    observe: Callable | None = setting(None, "per-step observations of the case")
    summarize: Callable | None = setting(None, "summary measures of the case")
    figures: Callable | None = setting(None, "figures of the case")
    until: Callable | None = setting(None, "early stop rule")
    stages: Sequence = setting((), "edits of the scheme's chain: Insert / Replace")
    headline: tuple = dataclasses.field(default=(), metadata={
        "opaque": True, "doc": "summary measures the command line prints when a run ends"})

    def validate(self):
        dim = self.box.dim
        object.__setattr__(self, "phases", tuple(self.phases))
        object.__setattr__(self, "solids", tuple(self.solids))
        object.__setattr__(self, "stages", tuple(self.stages))
        object.__setattr__(self, "headline", tuple(self.headline))
        if not all(isinstance(k, str) for k in self.headline):
            raise ParameterError(f"Case.headline: must be summary measure names, got "
                                 f"{self.headline!r}")
        if not all(isinstance(e, (Insert, Replace)) for e in self.stages):
            raise ParameterError(f"Case.stages: must be Insert(...) or Replace(...) edits, "
                                 f"got {self.stages!r}")
        if not 1 <= len(self.phases) <= 2 or not all(isinstance(p, Phase) for p in self.phases):
            raise ParameterError("Case.phases: one or two Phase(...) (one Φ field separates "
                                 f"two phases), got {self.phases!r}")
        if self.phases[0].region is not None:
            raise ParameterError("Case.phases[0].region: the first phase fills the fluid "
                                 "left by the others; give it no region")
        if len(self.phases) == 2 and self.phases[1].region is None:
            raise ParameterError("Case.phases[1].region: the second phase needs a region "
                                 "(a signed distance function, negative inside)")
        if isinstance(self.solver, ISPH):
            for i, ph in enumerate(self.phases):
                if ph.mu is None:
                    raise ParameterError(f"Case.phases[{i}].mu: the ISPH solver needs each "
                                         "phase's viscosity (a number >= 0)")
        if (is_traced(self.surface_tension) or self.surface_tension > 0) and (
                len(self.phases) != 2 or not isinstance(self.solver, ISPH)):
            raise ParameterError("Case.surface_tension: needs two phases (an interface) and "
                                 "the ISPH solver")
        if not all(isinstance(s, Solid) for s in self.solids):
            raise ParameterError(f"Case.solids: must be Solid(...) objects, got {self.solids!r}")
        for name in ("fluid", "velocity", "pressure", "observe", "summarize", "figures",
                     "until", "displacement"):
            value = getattr(self, name)
            if value is not None and not callable(value):
                raise ParameterError(f"Case.{name}: must be a function or None, got {value!r}")
        bf = self.body_force
        if bf is not None and not callable(bf) and not is_vector(bf, dim):
            raise ParameterError(f"Case.body_force: must be a vector of {dim} numbers or a "
                                 f"function g(x, t) -> (N, {dim}), got {bf!r}")
        if not is_traced(self.dx):
            short = min(h - l for l, h in zip(self.box.lo, self.box.hi))
            if short / self.dx < 4:
                raise ParameterError(f"Case.dx: must fit at least 4 particles across the box's "
                                     f"shortest side ({short:g}), got {self.dx!r}")
        if isinstance(self.solver, Prescribed) and self.solver.reverse_at is not None \
                and self.t_end is not None and self.solver.reverse_at > self.t_end:
            raise ParameterError(f"Prescribed.reverse_at: must be within the run (t_end = "
                                 f"{self.t_end:g}), got {self.solver.reverse_at:g}")
