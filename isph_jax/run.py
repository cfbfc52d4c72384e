"""The chunked ``lax.scan`` runner: the only host loop (SPEC §3, DESIGN.md).

``simulate`` runs ``n_steps`` of a step function as a sequence of jit-compiled
``lax.scan`` chunks of ``save_every`` steps.  After each chunk, on the host, it:

1. checks jax-md's sticky neighbour-overflow bit; on overflow it reallocates a larger
   list and re-runs the chunk from its saved start (the chunk's results are discarded),
   so no pair is ever silently dropped;
2. checks that positions, velocities, Φ and pressure are finite, and that every
   observation named ``ok_<quantity>`` is true (a scene's own bounds, e.g. the CG
   residual); otherwise raises :class:`SimulationError` naming the first bad step and
   the quantity;
3. hands the state to ``on_frame`` (e.g. the HDF5 writer).

Per-step observations (``observe(state) -> dict of scalars``) come back stacked.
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
    rebuilds; reallocations: overflow reallocations.
    """

    state: State
    history: dict
    compile_s: float
    wall_s: float
    rebuilds: int
    reallocations: int


def _finite_flags(state: State) -> dict:
    out = {}
    for name in _CHECKED:
        val = getattr(state, name)
        if val is not None:
            out[f"finite_{name}"] = jnp.all(jnp.isfinite(val))
    return out


def _observe_all(observe, state):
    obs = dict(observe(state))
    obs.update(_finite_flags(state))
    obs["rebuilds"] = state.rebuilds if state.rebuilds is not None else jnp.asarray(0, jnp.int32)
    return obs


def simulate(
    state: State,
    step: Callable[[State], State],
    *,
    n_steps: int,
    neighbors: Neighbors | None = None,
    observe: Callable[[State], dict] = lambda s: {},
    save_every: int = 50,
    on_frame: Callable[[State], None] | None = None,
    progress: bool = False,
    max_reallocations: int = 8,
    until: Callable[[dict], bool] | None = None,
) -> RunResult:
    """Run ``n_steps`` of ``step`` in jit-compiled scanned chunks of ``save_every``.

    ``on_frame(state)`` is called for the initial state and after every chunk;
    ``until(history)`` (host, the per-step history so far) ends the run early when true.  Raises
    :class:`SimulationError` on non-finite values or on an overflow that persists after
    ``max_reallocations`` reallocations; frames already handed out stay valid.
    """
    if n_steps < 0:
        raise ValueError(f"n_steps must be >= 0, got {n_steps}")
    if save_every < 1:
        raise ValueError(f"save_every must be >= 1, got {save_every}")

    def chunk(s, length):
        def body(carry, _):
            carry = step(carry)
            return carry, _observe_all(observe, carry)

        return jax.lax.scan(body, s, None, length=length)

    compiled: dict = {}
    compile_s = 0.0

    def get(length, s):
        nonlocal compile_s
        nb = s.nbrs
        key = (length, None if nb is None else (nb.max_occupancy, nb.cell_list_capacity))
        if key not in compiled:
            t0 = time.perf_counter()
            compiled[key] = compilation.jit(chunk, static_argnums=1).lower(s, length).compile()
            compile_s += time.perf_counter() - t0
        return compiled[key]

    first = jax.device_get(compilation.jit(lambda s: _observe_all(observe, s))(state))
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
                fn = get(length, state)
                t0 = time.perf_counter()
                new_state, obs = fn(state)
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
            state = new_state
            done += length
            bar.update(length)
            if on_frame is not None:
                on_frame(state)
            if until is not None and until({k: np.concatenate(v) for k, v in hist.items()}):
                break
    finally:
        bar.close()
    history = {k: np.concatenate(v) for k, v in hist.items()}
    return RunResult(
        state=state,
        history=history,
        compile_s=compile_s,
        wall_s=wall_s,
        rebuilds=int(history["rebuilds"][-1] - history["rebuilds"][0]),
        reallocations=reallocations,
    )
