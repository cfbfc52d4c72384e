"""Stages and chains: a time step as a composition of small pure transformations,
in the manner of optax's ``GradientTransformation(init, update)`` and ``chain``.

A :class:`Stage` is a named pair of pure functions:

* ``init(state) -> carry``: the stage's own carried state, made from the physics state
  (``()`` for a stage that keeps nothing);
* ``apply(state, carry, links) -> (state, carry)``: one application within a step.
  ``links`` maps the name of every link of the chain to its carry as it stands at
  this point of the step (read-only), so a stage can read what an earlier one wrote
  (the Φ correction reads the shift's displacement from ``links["shift"]``);
* ``observe(carry) -> dict`` (optional): per-step scalars the runner records (the CG
  iterations, neighbour rebuilds, ...) and guards (``ok_<quantity>`` flags).

:func:`chain` composes stages left to right into a :class:`Chain`, whose carry is the
dict ``name -> carry`` of its links.  A chain compiles only what it contains.  The same
stage object may appear more than once (the two neighbour refreshes of an ISPH step):
its occurrences share one carry.  :func:`named_chain` renames links; ``chain[name]``
finds one.  :func:`stage` turns a plain ``State -> State`` function into a stage.
:func:`freeze` gives a stage whose derivative in the state is the identity (for
differentiable runs, :func:`isph_jax.scene_function`'s ``frozen``).
"""
from __future__ import annotations

import dataclasses
import functools
import types
from typing import Any, Callable, Mapping

import jax
import jax.numpy as jnp

from ..state import State

__all__ = ["Stage", "Chain", "chain", "named_chain", "stage", "no_carry", "freeze",
           "remakeable"]


def no_carry(state: State):
    """The carry of a stage that keeps nothing: ``()`` (an empty PyTree)."""
    return ()


@dataclasses.dataclass(frozen=True, eq=False)
class Stage:
    """A named link of a time step: ``init``, ``apply`` and optionally ``observe``
    (see the module docstring for their signatures).  ``reads``: the names of the
    links whose carries ``apply`` reads from ``links``; a chain checks, when it is
    built, that each comes earlier in it.  ``remake(**changes)``: the stage made again
    by its factory with some options changed (set by :func:`remakeable`)."""

    name: str
    apply: Callable[[State, Any, Mapping[str, Any]], tuple[State, Any]]
    init: Callable[[State], Any] = no_carry
    observe: Callable[[Any], dict] | None = None
    reads: tuple[str, ...] = ()
    remake: Callable[..., "Stage"] | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"stage name: must be a non-empty string, got {self.name!r}")
        if isinstance(self.reads, str) or not all(isinstance(r, str) for r in self.reads):
            raise ValueError(f"stage {self.name!r}: reads must be a tuple of link names, "
                             f"got {self.reads!r}")

    def renamed(self, name: str) -> "Stage":
        return dataclasses.replace(self, name=name)

    def __call__(self, state: State, carry=None, links: Mapping[str, Any] | None = None):
        """Apply the stage once outside a chain (tests, notebooks): ``carry`` defaults
        to ``init(state)``; returns ``(state, carry)``."""
        carry = self.init(state) if carry is None else carry
        return self.apply(state, carry, types.MappingProxyType(dict(links or {})))


def remakeable(factory: Callable[..., Stage]) -> Callable[..., Stage]:
    """A keyword-only stage factory whose stages remember their options:
    ``factory(**options).remake(**changes) == factory(**{**options, **changes})``
    (every built-in stage factory is one; a chain edit uses it to vary one option of a
    stage the scheme built, e.g. ``ctx.chain["project"].remake(tol=1e-10)``)."""

    @functools.wraps(factory)
    def make(**options) -> Stage:
        made = factory(**options)
        return dataclasses.replace(made, remake=lambda **changes: make(**{**options, **changes}))

    return make


def stage(fn: Callable[[State], State], *, name: str | None = None) -> Stage:
    """A carry-less stage from a pure ``State -> State`` function (a user's own
    forcing, damping or diagnostic)."""
    nm = name or getattr(fn, "__name__", None)
    if not nm or nm == "<lambda>":
        raise ValueError("stage: give a name= for an anonymous function")
    return Stage(name=nm, apply=lambda s, c, links: (fn(s), c))


class Chain:
    """Stages applied in order (:func:`chain`).  The carry is ``{name: carry}``.

    ``init(state)``, ``apply(state, carries) -> (state, carries)``,
    ``observe(carries) -> dict``, ``chain[name]`` (a link), ``names``, ``links``."""

    def __init__(self, links):
        flat = []
        for link in links:
            if link is None:
                continue
            flat.extend(link.links if isinstance(link, Chain) else [link])
        by_name: dict[str, Stage] = {}
        for link in flat:
            if not isinstance(link, Stage):
                raise TypeError(f"chain: every link must be a Stage, got {link!r}")
            if by_name.setdefault(link.name, link) is not link:
                raise ValueError(f"chain: two different stages are named {link.name!r}; "
                                 "rename one (named_chain)")
        seen: set[str] = set()
        for link in flat:
            missing = [r for r in link.reads if r not in seen]
            if missing:
                raise ValueError(f"chain: stage {link.name!r} reads {missing} from links that "
                                 f"do not come before it (the chain is {[s.name for s in flat]})")
            seen.add(link.name)
        self.links = tuple(flat)
        self._by_name = by_name

    @property
    def names(self) -> tuple[str, ...]:
        """The distinct link names, in order of first appearance."""
        return tuple(self._by_name)

    def __getitem__(self, name: str) -> Stage:
        if name not in self._by_name:
            raise KeyError(f"no stage {name!r} in this chain; it has {list(self._by_name)}")
        return self._by_name[name]

    def __contains__(self, name) -> bool:
        return name in self._by_name

    def _position(self, name: str, what: str) -> int:
        for i, link in enumerate(self.links):
            if link.name == name:
                return i
        raise ValueError(f"{what}: no stage {name!r} in this chain; it has {list(self.names)}")

    def insert(self, stage: Stage, *, after: str | None = None,
               before: str | None = None) -> "Chain":
        """A new chain with ``stage`` right after the first link named ``after`` or
        right before the first named ``before`` (exactly one of them)."""
        if (after is None) == (before is None):
            raise ValueError("insert: give exactly one of after= or before=")
        i = self._position(after or before, "insert")
        links = list(self.links)
        links.insert(i + 1 if after is not None else i, stage)
        return Chain(links)

    def replace(self, name: str, stage: Stage) -> "Chain":
        """A new chain with every occurrence of the link ``name`` replaced by ``stage``."""
        self._position(name, "replace")
        return Chain([stage if link.name == name else link for link in self.links])

    def init(self, state: State) -> dict:
        return {name: link.init(state) for name, link in self._by_name.items()}

    def apply(self, state: State, carries: Mapping[str, Any]):
        carries = dict(carries)
        view = types.MappingProxyType(carries)
        for link in self.links:
            state, carries[link.name] = link.apply(state, carries[link.name], view)
        return state, carries

    __call__ = apply

    def observe(self, carries: Mapping[str, Any]) -> dict:
        out: dict = {}
        for name, link in self._by_name.items():
            if link.observe is not None:
                out.update(link.observe(carries[name]))
        return out

    def __repr__(self):
        return f"Chain({', '.join(link.name for link in self.links)})"


def chain(*stages: Stage | Chain | None) -> Chain:
    """Compose stages (or chains, flattened) left to right; ``None`` entries are
    skipped, so a builder can write ``shift if shifting else None``."""
    return Chain(stages)


def named_chain(*pairs: tuple[str, Stage]) -> Chain:
    """``named_chain(("a", stage_a), ("b", stage_b))``: a chain whose links are renamed."""
    return Chain([s.renamed(n) for n, s in pairs])


def _frozen_increment(before, after, before_stopped):
    """``before + (after - stop_gradient(before))`` on the float leaves of one field (the
    increment ``after - before`` carried with no derivative in the state); ``after`` for
    integer leaves and for a field whose structure the stage changed (e.g. the pair
    cache it filled)."""
    if jax.tree_util.tree_structure(before) != jax.tree_util.tree_structure(after):
        return after

    def leaf(a, b, a0):
        if jnp.issubdtype(jnp.asarray(b).dtype, jnp.inexact):
            return a + (b - a0)
        return b
    return jax.tree_util.tree_map(leaf, before, after, before_stopped)


def freeze(link: Stage) -> Stage:
    """``link`` with its derivative in the state frozen: the stage runs on
    ``stop_gradient`` of its inputs (state, carry and the links it reads), and its output
    state is ``x + (stage(x) - x)`` with the increment constant in ``x``.  Its Jacobian
    in the state is the identity: tangents pass through it unchanged; its dependence on
    the parameters a differentiable run traces (its closure: Xu's ``C``, a viscosity) is
    kept; its values are unchanged (to round-off: ``x + (x' - x)``).  Its carry is
    computed from the stopped inputs (no derivative in the state).

    What this approximates, per stage: freezing the shift (``"shift"``) treats it as a
    non-physical regularisation of the particle distribution whose displacement does
    not respond to the positions; freezing a neighbour refresh keeps the pair geometry's
    tangent from the step before.  Used by :func:`isph_jax.scene_function`
    (``frozen=``) and by ``benchmarks/gradient_growth.py`` to split the growth of
    sensitivities by stage."""

    def apply(state: State, carry, links):
        stopped = jax.lax.stop_gradient(state)
        out, new_carry = link.apply(stopped, jax.lax.stop_gradient(carry),
                                    types.MappingProxyType(jax.lax.stop_gradient(dict(links))))
        fields = {f.name: _frozen_increment(getattr(state, f.name), getattr(out, f.name),
                                            getattr(stopped, f.name))
                  for f in dataclasses.fields(state)}
        return state.replace(**fields), new_carry

    return dataclasses.replace(link, apply=apply)
