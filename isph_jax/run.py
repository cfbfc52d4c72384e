"""The chunked ``lax.scan`` runner: the only host loop.

``simulate`` runs ``n_steps`` of a step chain as a sequence of jit-compiled
``lax.scan`` chunks of ``save_every`` steps; the scan carries the physics state and the
stages' own carries.  After each chunk, on the host, it:

1. checks jax-md's sticky neighbour-overflow bit; on overflow it reallocates a larger
   list and re-runs the chunk from its saved start (the chunk's results are discarded),
   so no pair is ever silently dropped;
2. checks that positions, velocities, Φ and pressure are finite, and that every
   observation named ``ok_<quantity>`` is true (a case's own bounds, the CG
   residual's of the projection stage); otherwise raises :class:`SimulationError`
   naming the first bad step and the quantity;
3. hands the state to ``on_frame`` (e.g. the HDF5 writer).

Per-step observations come back stacked: the case's (``observe(state) -> dict of
scalars``) and the stages' (``Chain.observe``: CG iterations, neighbour rebuilds, ...).
"""
from __future__ import annotations

import dataclasses
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from . import compilation
from .neighbors import Neighbors
from .stages.chain import Chain, Stage, chain
from .state import State

__all__ = ["simulate", "RunResult", "SimulationError"]

_CHECKED = ("x", "v", "phi", "p")


class SimulationError(RuntimeError):
    """A run went unstable.  ``step``: the first bad step; ``quantity``: what failed."""

    def __init__(self, message: str, *, step: int, quantity: str, state: State | None = None):
        super().__init__(message)
        self.step = step
        self.quantity = quantity
        self.state = state


@dataclasses.dataclass
class RunResult:
    """What :func:`simulate` returns.

    state: the final State; history: dict name -> (n_steps + 1,) numpy array (index 0 is
    the initial state); compile_s / wall_s: compilation and execution seconds (wall_s
    excludes compilation and re-run chunks are counted); rebuilds: neighbour-list
    rebuilds; reallocations: overflow reallocations; carry: the stages' final carries
    (``{name: carry}``).
    """

    state: State
    history: dict
    compile_s: float
    wall_s: float
    rebuilds: int
    reallocations: int
    carry: dict = dataclasses.field(default_factory=dict)


def _finite_flags(state: State) -> dict:
    out = {}
    for name in _CHECKED:
        val = getattr(state, name)
        if val is not None:
            out[f"finite_{name}"] = jnp.all(jnp.isfinite(val))
    return out


def _observe_all(observe, step: Chain, state, carries):
    obs = dict(observe(state))
    obs.update(step.observe(carries))
    obs.update(_finite_flags(state))
    return obs


def as_chain(step) -> Chain:
    """A :class:`Chain` from a chain, a stage, or a plain ``State -> State`` function."""
    if isinstance(step, Chain):
        return step
    if isinstance(step, Stage):
        return chain(step)
    if callable(step):
        return chain(Stage(name="step", apply=lambda s, c, links: (step(s), c)))
    raise TypeError(f"step: must be a Chain, a Stage or a function, got {step!r}")


def simulate(
    state,
    step: Chain | Callable[[State], State] | None = None,
    *,
    n_steps: int | None = None,
    neighbors: Neighbors | None = None,
    observe: Callable[[State], dict] | None = None,
    save_every: int | None = None,
    on_frame: Callable[[State], None] | None = None,
    progress: bool = False,
    max_reallocations: int = 8,
    until: Callable[[dict], bool] | None = None,
) -> RunResult:
    """Run ``n_steps`` of ``step`` in jit-compiled scanned chunks of ``save_every``.

    ``simulate(setup, ...)`` takes the state, chain, step count, neighbour builder,
    observations, frame interval and stop rule from a built case
    (:class:`~isph_jax.setup.Setup`, or a :class:`~isph_jax.case.Case`, built here);
    keywords given override them.  ``simulate(state, step, n_steps=...)`` is the same
    runner on a state and a chain of your own.

    ``on_frame(state)`` is called for the initial state and after every chunk;
    ``until(history)`` (host, the per-step history so far) ends the run early when true.  Raises
    :class:`SimulationError` on non-finite values or on an overflow that persists after
    ``max_reallocations`` reallocations; frames already handed out stay valid.
    """
    if not isinstance(state, State):
        from .setup import as_setup

        setup = as_setup(state)
        state, step = setup.state, setup.step if step is None else step
        n_steps = setup.n_steps if n_steps is None else n_steps
        neighbors = setup.neighbors if neighbors is None else neighbors
        observe = setup.observe if observe is None else observe
        save_every = setup.save_every if save_every is None else save_every
        until = setup.until if until is None else until
    if step is None or n_steps is None:
        raise ValueError("simulate: give a setup, or a state with step= and n_steps=")
    step = as_chain(step)
    observe = observe or (lambda s: {})
    save_every = 50 if save_every is None else save_every
    if n_steps < 0:
        raise ValueError(f"n_steps must be >= 0, got {n_steps}")
    if save_every < 1:
        raise ValueError(f"save_every must be >= 1, got {save_every}")

    def chunk(sc, length):
        def body(carry, _):
            s, c = step.apply(*carry)
            return (s, c), _observe_all(observe, step, s, c)

        return jax.lax.scan(body, sc, None, length=length)

    compiled: dict = {}
    compile_s = 0.0

    def get(length, sc):
        nonlocal compile_s
        nb = sc[0].nbrs
        key = (length, None if nb is None else (nb.max_occupancy, nb.cell_list_capacity))
        if key not in compiled:
            t0 = time.perf_counter()
            compiled[key] = compilation.jit(chunk, static_argnums=1).lower(sc, length).compile()
            compile_s += time.perf_counter() - t0
        return compiled[key]

    carries = step.init(state)
    first = jax.device_get(compilation.jit(
        lambda s, c: _observe_all(observe, step, s, c))(state, carries))
    hist = {k: [np.asarray(v)[None]] for k, v in first.items()}
    if on_frame is not None:
        on_frame(state)

    wall_s = 0.0
    reallocations = 0
    done = 0
    bar = tqdm(total=n_steps, disable=not progress, unit="step", leave=False)
    try:
        while done < n_steps:
            length = min(save_every, n_steps - done)
            tries = 0
            while True:
                fn = get(length, (state, carries))
                t0 = time.perf_counter()
                (new_state, new_carries), obs = fn((state, carries))
                jax.block_until_ready(new_state)
                wall_s += time.perf_counter() - t0
                if new_state.nbrs is None or not bool(new_state.nbrs.did_buffer_overflow):
                    break
                tries += 1
                if tries > max_reallocations:
                    raise SimulationError(
                        f"neighbour list overflow at step {int(state.step) + 1}..."
                        f"{int(state.step) + length} persists after {max_reallocations} "
                        f"reallocations (capacity {state.nbrs.max_occupancy})",
                        step=int(state.step) + 1,
                        quantity="neighbor_list",
                        state=state,
                    )
                # room for the worst configuration seen; the chunk re-runs from its start
                nbrs = neighbors.grow(new_state.nbrs, state.x, new_state.x)
                state = state.replace(nbrs=nbrs)
                reallocations += 1
            obs = jax.device_get(obs)
            bad = {}
            for key, flags in obs.items():
                for prefix, what in (("finite_", "non-finite {}"), ("ok_", "{} out of bounds")):
                    if key.startswith(prefix) and not np.all(flags):
                        bad[key[len(prefix):]] = (int(np.argmin(flags)), what)
            if bad:
                name = min(bad, key=lambda k: bad[k][0])  # the quantity that went bad first
                first_bad, what = bad[name]
                bad_step = int(state.step) + first_bad + 1
                detail = ""
                if name in obs:
                    detail = f" (value {float(np.asarray(obs[name])[first_bad]):.3g})"
                raise SimulationError(
                    f"{what.format(name)} at step {bad_step}{detail}; last good frame: step "
                    f"{int(state.step)}, t = {float(state.t):.6g}",
                    step=bad_step,
                    quantity=name,
                    state=state,
                )
            for k, v in obs.items():
                hist[k].append(np.asarray(v))
            state, carries = new_state, new_carries
            done += length
            bar.update(length)
            if on_frame is not None:
                on_frame(state)
            if until is not None and until({k: np.concatenate(v) for k, v in hist.items()}):
                break
    finally:
        bar.close()
    history = {k: np.concatenate(v) for k, v in hist.items()}
    rebuilds = history.get("rebuilds")
    return RunResult(
        state=state,
        history=history,
        compile_s=compile_s,
        wall_s=wall_s,
        rebuilds=0 if rebuilds is None else int(rebuilds[-1] - rebuilds[0]),
        reallocations=reallocations,
        carry=carries,
    )
