"""The chunked runner: the only host loop.

``simulate`` runs ``n_steps`` of a step chain as a sequence of jit-compiled chunks of
``save_every`` steps; a chunk is one compiled loop (``lax.fori_loop`` over a dynamic
count, so the last, shorter chunk runs the same program) that carries the physics state
and the stages' own carries.  After each chunk, on the host, it:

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
import importlib.util
import signal
import threading
import time
import weakref
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
if importlib.util.find_spec("ipywidgets") is not None:  # a notebook's widget bar
    from tqdm.auto import tqdm
else:  # text bars (tqdm.auto would warn in Jupyter without ipywidgets)
    from tqdm.std import tqdm

from . import compilation
from .errors import CAUSES, BoundError, NeighborListError, NonFiniteError, RunInterrupted
from .neighbors import Clumped, Neighbors
from .setup import Setup
from .stages.chain import Chain, Stage, chain
from .state import State

__all__ = ["simulate", "RunResult", "as_chain"]

_CHECKED = ("x", "v", "phi", "p")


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


def _chunk_with_room(get, state, carries, length, neighbors, max_reallocations, fail, fluid):
    """Run one chunk; on a neighbour overflow grow the list (room for the worst
    configuration seen) and re-run the chunk from its start.  Where the overflow is a
    blow-up (:class:`~isph_jax.neighbors.Clumped`) the chunk's observations are checked
    first (:func:`_check`: the quantity that went bad first is the message;
    pairs were dropped from the overflow on, so it may come a few steps earlier than a
    full list would give: a Rayleigh-Taylor run past its stable step stopped on the CG
    residual at step 34 where the grown list gave umax at step 37), else it stops as a
    neighbour-list failure.  Returns the new state and carries, the
    observations, the run time, and (reallocations, start state)."""
    tries, wall = 0, 0.0
    while True:
        fn = get(length, (state, carries))
        t0 = time.perf_counter()
        (new_state, new_carries), obs = fn((state, carries))
        jax.block_until_ready(new_state)
        wall += time.perf_counter() - t0
        if new_state.nbrs is None or not bool(new_state.nbrs.did_buffer_overflow):
            return new_state, new_carries, obs, wall, (tries, state)
        tries += 1
        first, last = int(state.step) + 1, int(state.step) + length
        if tries > max_reallocations:
            fail(NeighborListError,
                 f"neighbour list overflow at step {first}...{last} persists after "
                 f"{max_reallocations} reallocations (capacity {state.nbrs.max_occupancy})",
                 at_step=first, quantity="neighbor_list", value=state.nbrs.max_occupancy)
        try:
            nbrs = neighbors.grow(new_state.nbrs, state.x, new_state.x)
        except Clumped as err:
            _check(jax.device_get(obs), state, carries, length, get, fail, fluid)
            fail(NeighborListError,
                 f"neighbour list overflow at step {first}...{last}: the particles clumped "
                 f"({err})", at_step=first, quantity="neighbor_list", value=err.seen)
        except (MemoryError, RuntimeError) as err:  # XLA reports no memory as a RuntimeError
            fail(NeighborListError,
                 f"neighbour list overflow at step {first}...{last}: growing it beyond "
                 f"{state.nbrs.max_occupancy} slots failed ({type(err).__name__}: "
                 f"{str(err).splitlines()[0][:200]})",
                 at_step=first, quantity="neighbor_list", value=state.nbrs.max_occupancy)
        state = state.replace(nbrs=nbrs)


def _check(obs, state, carries, length, get, fail, fluid):
    """Raise the first failure in a chunk's observations: a non-finite field, then a
    failed ``ok_`` guard, whichever came first; the chunk is re-run from ``state`` to the
    bad step to find the particles involved."""
    bad = {}
    for key, flags in obs.items():
        for prefix, what in (("finite_", "non-finite {}"), ("ok_", "{} out of bounds")):
            if key.startswith(prefix) and not np.all(flags):
                bad[key[len(prefix):]] = (int(np.argmin(flags)), what, prefix)
    if not bad:
        return
    name = min(bad, key=lambda k: bad[k][0])  # the quantity that went bad first
    first_bad, what, prefix = bad[name]
    bad_step = int(state.step) + first_bad + 1
    value = float(np.asarray(obs[name])[first_bad]) if name in obs else None
    detail = "" if value is None else f" (value {value:.3g})"
    (bad_state, _), _ = get(first_bad + 1, (state, carries))((state, carries))
    cls = NonFiniteError if prefix == "finite_" else CAUSES.get(name, BoundError)
    fail(cls, f"{what.format(name)} at step {bad_step}{detail}; last good frame: step "
         f"{int(state.step)}, t = {float(state.t):.6g}", at_step=bad_step, quantity=name,
         value=value, particles=_involved(name, bad_state, fluid), bad=bad_state)


class _Signals:
    """SIGINT / SIGTERM turned into a flag the host loop reads between chunks (only in
    the main thread; a second signal of the same kind acts at once)."""

    def __init__(self, active: bool):
        self.active = active and threading.current_thread() is threading.main_thread()
        self.caught = None
        self._old = {}

    def _handler(self, signum, frame):
        self.caught = signal.Signals(signum).name
        signal.signal(signum, self._old.get(signum, signal.SIG_DFL))

    def __enter__(self):
        if self.active:
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _involved(quantity: str, bad: State, fluid) -> np.ndarray:
    """The particles a failure is about, at the bad step (at most 20)."""
    if quantity in _CHECKED and getattr(bad, quantity) is not None:
        val = np.asarray(getattr(bad, quantity))
        flags = ~np.isfinite(val.reshape(val.shape[0], -1)).all(axis=1)
        return np.flatnonzero(flags)[:20]
    if quantity == "umax":
        sp = np.linalg.norm(np.asarray(bad.v), axis=1) * np.asarray(fluid)
        return np.argsort(sp)[::-1][:5]
    return np.zeros(0, int)


def _no_observations(state) -> dict:
    return {}


_COMPILED = weakref.WeakKeyDictionary()  # Chain -> {observe -> {key: compiled chunk}}


def _compiled(step: Chain, observe) -> dict:
    """The compiled chunks of ``step`` with ``observe``, kept while both live: a second
    :func:`simulate` of the same setup (same chain, same observations) compiles
    nothing."""
    by_observe = _COMPILED.setdefault(step, weakref.WeakKeyDictionary())
    return by_observe.setdefault(observe, {})


def _signature(tree):
    """What a compiled chunk depends on besides the chain: the tree structure (the
    static fields included: neighbour capacities) and each leaf's shape and dtype."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return treedef, tuple((np.shape(v), jnp.result_type(v)) for v in leaves)


def simulate(
    state,
    step: Chain | Callable[[State], State] | None = None,
    *,
    n_steps: int | None = None,
    neighbors: Neighbors | None = None,
    observe: Callable[[State], dict] | None = None,
    save_every: int | None = None,
    on_frame: Callable | None = None,
    progress: bool = False,
    max_reallocations: int = 8,
    until: Callable[[dict], bool] | None = None,
    carry: dict | None = None,
    history: dict | None = None,
    checkpoint_every: int | None = None,
    on_checkpoint: Callable | None = None,
    catch_signals: bool = False,
) -> RunResult:
    """Run ``n_steps`` of ``step`` in jit-compiled chunks of ``save_every`` steps.

    ``simulate(setup, ...)`` takes the state, chain, step count, neighbour builder,
    observations, frame interval and stop rule from a built case
    (:class:`~isph_jax.setup.Setup`; a case or a scene name is built first, by
    :func:`isph_jax.build` or :func:`isph_jax.build_scene`);
    keywords given override them.  ``simulate(state, step, n_steps=...)`` is the same
    runner on a state and a chain of your own.

    ``on_frame(state, rows)`` is called for the initial state and after every chunk,
    with the per-step observations since the previous call (``rows``: name -> 1-D array);
    ``until(history)`` (host, the per-step history so far) ends the run early when true.

    Continuing a run: ``carry`` (the stages' carries, default ``step.init(state)``) and
    ``history`` (the per-step history up to ``state``; then ``on_frame`` is not called
    for the starting state, whose frame exists).  ``checkpoint_every = k``: after every
    chunk that ends on a multiple of k steps, ``on_checkpoint(state, carry, info)``
    (``info``: the history so far, wall and compile seconds, reallocations).
    ``catch_signals``: SIGINT and SIGTERM end the run after the chunk under way, with a
    checkpoint (if ``on_checkpoint``) and :class:`RunInterrupted`.

    Raises a :class:`SimulationError` subclass on non-finite values, a failed bound or
    solve, or an overflow that persists after ``max_reallocations`` reallocations; the
    error carries the last good state and carries and the particles involved (the
    chunk is re-run from its start to the bad step to find them); frames already handed
    out stay valid.
    """
    if isinstance(state, Setup):
        setup = state
        state, step = setup.state, setup.chain if step is None else step
        n_steps = setup.n_steps if n_steps is None else n_steps
        neighbors = setup.neighbors if neighbors is None else neighbors
        observe = setup.observe if observe is None else observe
        save_every = setup.save_every if save_every is None else save_every
        until = setup.until if until is None else until
    elif not isinstance(state, State):
        raise TypeError(f"simulate: expected a Setup (isph_jax.build(case), "
                        f"isph_jax.build_scene(name)) or a State, got {type(state).__name__}")
    if step is None or n_steps is None:
        raise ValueError("simulate: give a setup, or a state with step= and n_steps=")
    step = as_chain(step)
    observe = observe or _no_observations
    save_every = 50 if save_every is None else save_every
    if n_steps < 0:
        raise ValueError(f"n_steps must be >= 0, got {n_steps}")
    if save_every < 1:
        raise ValueError(f"save_every must be >= 1, got {save_every}")

    # Every chunk is one program: a loop of at most `size` steps that runs a dynamic
    # count of them, so the last, shorter chunk and the re-run to a bad step reuse it
    # instead of compiling the whole step again for another length.
    size = max(1, min(save_every, n_steps))

    def chunk(sc, active):
        shapes = jax.eval_shape(lambda c: _observe_all(observe, step, *c), sc)
        rows = {k: jnp.zeros((size, *a.shape), a.dtype) for k, a in shapes.items()}

        def body(i, carry):
            (s, c), rows = carry
            s, c = step.apply(s, c)
            obs = _observe_all(observe, step, s, c)
            return (s, c), {k: rows[k].at[i].set(obs[k]) for k in rows}

        return jax.lax.fori_loop(0, active, body, (sc, rows))

    compiled = _compiled(step, observe)
    compile_s = 0.0

    def get(length, sc):
        """The chunk running ``length`` (<= size) steps from ``sc``: ``fn(sc)``."""
        nonlocal compile_s
        key = (size, _signature(sc))
        if key not in compiled:
            t0 = time.perf_counter()
            compiled[key] = compilation.jit(chunk, dtype=sc[0].x.dtype).lower(
                sc, np.int32(size)).compile()
            compile_s += time.perf_counter() - t0
        fn = compiled[key]

        def run_for(sc):  # observations on the host, cut to the steps run
            out, obs = fn(sc, np.int32(length))
            return out, {k: np.asarray(v)[:length] for k, v in jax.device_get(obs).items()}

        return run_for

    carries = step.init(state) if carry is None else carry
    if history is None:
        key = ("first", _signature((state, carries)))
        if key not in compiled:
            compiled[key] = compilation.jit(lambda s, c: _observe_all(observe, step, s, c),
                                            dtype=state.x.dtype).lower(state, carries).compile()
        first = jax.device_get(compiled[key](state, carries))
        hist = {k: [np.asarray(v)[None]] for k, v in first.items()}
        if on_frame is not None:
            on_frame(state, {k: v[0] for k, v in hist.items()})
    else:
        hist = {k: [np.asarray(v)] for k, v in history.items()}
    fluid = np.asarray(state.fluid)

    def fail(cls, message, *, at_step, quantity, value=None, particles=(), bad=None):
        src = state if bad is None else bad
        idx = np.asarray(particles, int)
        raise cls(message, step=at_step, quantity=quantity, state=state, carry=carries,
                  value=value, particles=idx, positions=np.asarray(src.x)[idx],
                  time=float(src.t))

    wall_s = 0.0
    reallocations = 0
    done = 0
    signals = _Signals(catch_signals)
    bar = tqdm(total=n_steps, disable=not progress, unit="step", leave=False)
    try:
        with signals:
            while done < n_steps:
                length = min(save_every, n_steps - done)
                new_state, new_carries, obs, t_run, grown = _chunk_with_room(
                    get, state, carries, length, neighbors, max_reallocations, fail, fluid)
                wall_s += t_run
                reallocations += grown[0]
                state = grown[1]  # the start state, with the grown list if it grew
                obs = jax.device_get(obs)
                _check(obs, state, carries, length, get, fail, fluid)
                rows = {k: np.asarray(v) for k, v in obs.items()}
                for k, v in rows.items():
                    hist[k].append(v)
                state, carries = new_state, new_carries
                done += length
                bar.update(length)
                if on_frame is not None:
                    on_frame(state, rows)
                info = None
                if on_checkpoint is not None and (signals.caught or (
                        checkpoint_every and int(state.step) % checkpoint_every == 0)):
                    info = {"history": {k: np.concatenate(v) for k, v in hist.items()},
                            "wall_s": wall_s, "compile_s": compile_s,
                            "reallocations": reallocations}
                    on_checkpoint(state, carries, info)
                if signals.caught:
                    fail(RunInterrupted, f"stopped by {signals.caught} after step "
                         f"{int(state.step)} (t = {float(state.t):.6g})"
                         + ("; a checkpoint was written" if info is not None else ""),
                         at_step=int(state.step), quantity=signals.caught.lower(), bad=state)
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
