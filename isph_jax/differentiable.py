"""Differentiable runs: a whole simulation as a pure function of its parameters.

``jax.grad`` of any scalar of the final state (or of the per-step observations) with
respect to any continuous setting of a case (by its path: ``"phases.0.mu"``,
``"solver.shifting.c"``, ``"body_force"``, ``"box.walls.top.velocity"``, ...) flows
through every stage: kernel sums,
shifting, the Φ correction and the pressure solve, which is differentiated implicitly
(:func:`isph_jax.linalg.solve_spd` wraps CG in ``lax.custom_linear_solve``, so the
backward pass is one more CG solve per step, never an unrolled loop).

What is *not* differentiated: the neighbour-list indices (integers; jax-md rebuilds
them from the positions, and a perturbation that changes which pairs are listed is a
change of the function's branch) and the integer counters.  Pairs are listed up to
the kernel support plus the Verlet skin and the kernel vanishes smoothly at its
support, so the function is continuous across a rebuild.

Memory and cost: every step is a ``jax.checkpoint`` whose policy keeps only the CG
solutions and the neighbour lists (:func:`rollout`).  The backward pass recomputes each
step's other intermediates from its input state, so reverse mode stores one state,
one pressure and one neighbour list per step, not the step's pair arrays (on ``tgv``
nx = 50 about 2 MB a step instead of 90 MB), and is faster for it: streaming the
stored pair arrays in and out cost more than recomputing them (``benchmarks/RESULTS.md``,
"The cost of a reverse pass").  ``checkpoint_every = k`` also wraps chunks of ``k``
steps: the backward pass then keeps only the states at chunk boundaries and recomputes
one chunk at a time, for one more forward pass (``benchmarks/gradient_cost.py`` measures
both).

Phase counts (``V_n``, misclassified particles) are piecewise constant in every
parameter, so their gradient is zero almost everywhere; objectives use the smoothed
indicator :func:`smoothed_phase_volume` instead.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from . import compilation
from .paths import with_settings
from .options import TaylorPhi, Xu
from .params import ParameterError
from .run import as_chain
from .stages.chain import Chain, freeze
from .stages.refresh import NEIGHBOR_LIST
from .state import State

__all__ = ["Reverse", "Forward", "rollout", "setup_function", "freeze_links",
           "smoothed_heaviside", "smoothed_phase_volume", "neighbor_overflow", "ensemble",
           "ensemble_value_and_grad", "fit", "value_and_grad",
           "with_smoothing"]


@dataclasses.dataclass(frozen=True)
class Reverse:
    """Reverse mode (``jax.grad``: one backward pass, whatever the number of
    parameters).  Each step is rematerialised in the backward pass but for its CG
    solutions and neighbour list; ``checkpoint_every = k`` also rematerialises chunks
    of k steps (only chunk-boundary states stored, one more forward pass);
    ``window = W`` restarts the sensitivities every W steps counted back from the end
    (each observation and the final state differentiated through at most W steps)."""

    checkpoint_every: int | None = None
    window: int | None = None


@dataclasses.dataclass(frozen=True)
class Forward:
    """Forward mode (``jax.jacfwd``): one tangent per scalar parameter carried beside
    the run, nothing stored, no rematerialisation: the cheaper choice for a few scalars
    over a long run.  ``window`` as for :class:`Reverse`."""

    window: int | None = None


ADJOINTS = (Reverse, Forward)


def _check_adjoint(adjoint, n_steps: int):
    if not isinstance(adjoint, ADJOINTS):
        raise ParameterError(f"adjoint: must be Reverse(...) or Forward(...), got {adjoint!r}")
    every = getattr(adjoint, "checkpoint_every", None)
    if every is not None and (every < 1 or n_steps % every):
        raise ParameterError(f"Reverse.checkpoint_every: must divide n_steps={n_steps}, "
                             f"got {every}")
    if adjoint.window is not None and not 1 <= adjoint.window <= n_steps:
        raise ParameterError(f"{type(adjoint).__name__}.window: must be in [1, n_steps="
                             f"{n_steps}], got {adjoint.window}")


def rollout(step, state: State, *, n_steps: int,
            observe: Callable[[State], dict] | None = None, carry: dict | None = None,
            adjoint: Reverse | Forward = Reverse()):
    """Apply the chain ``step`` ``n_steps`` times in one ``lax.scan``; pure and
    differentiable.  The stages' carries start from ``carry`` (default
    ``step.init(state)``); ``observe(state) -> dict`` is recorded after every step
    (history leaves get a leading axis of ``n_steps``).  ``adjoint``: how the run is
    differentiated (:class:`Reverse`, :class:`Forward`); a window's restart makes the
    kinematic state and the carries constants of the differentiation (:func:`_restart`),
    values unchanged.  Returns ``(final_state, history)``."""
    _check_adjoint(adjoint, n_steps)
    obs = observe or (lambda s: {})
    step = as_chain(step)
    window = adjoint.window
    every = getattr(adjoint, "checkpoint_every", None)

    def body(sc, i):
        if window is not None:
            sc = _restart(sc, (n_steps - i) % window == 0)
        s, c = step.apply(*sc)
        return (s, c), obs(s)

    if isinstance(adjoint, Reverse):
        body = jax.checkpoint(body, policy=_saved_in_step)
    sc0 = (state, step.init(state) if carry is None else carry)
    steps = jnp.arange(n_steps)
    if every is None:
        (final, _), hist = jax.lax.scan(body, sc0, steps)
        return final, hist

    @jax.checkpoint
    def chunk(sc, idx):
        return jax.lax.scan(body, sc, idx)

    (final, _), hist = jax.lax.scan(chunk, sc0, steps.reshape(-1, every))
    return final, jax.tree_util.tree_map(lambda a: a.reshape((-1,) + a.shape[2:]), hist)


def _restart(sc, cut):
    """``(state, carries)`` with the kinematic fields (positions, velocities, Φ, pressure,
    the pair geometry) and the stages' carries made constants of the differentiation
    where ``cut``; the material fields (volume, density, viscosity) keep their
    dependence on the parameters they were built from."""
    stop = lambda a: jnp.where(cut, jax.lax.stop_gradient(a), a)  # noqa: E731
    state, carries = sc
    kin = {f: jax.tree_util.tree_map(stop, getattr(state, f))
           for f in ("x", "v", "phi", "p", "pairs", "nbrs")}
    return state.replace(**kin), jax.tree_util.tree_map(stop, carries)


def _saved_in_step(prim, *_, **params) -> bool:
    """What the backward pass keeps of each step (the checkpoint policy of
    :func:`rollout`): the CG solutions and the neighbour lists.  Everything else (the
    pair geometry, the kernel sums) is recomputed from the step's input state, which is
    cheaper than storing and reloading it."""
    return (prim.name == "custom_linear_solve"
            or (prim.name == "name" and params.get("name") == NEIGHBOR_LIST))


def setup_function(setup, *, wrt: tuple[str, ...], n_steps: int | None = None,
                   observe: Callable[[State], dict] | None = None,
                   adjoint: Reverse | Forward = Reverse(), capacity_factor: float = 1.5,
                   frozen: tuple[str, ...] = ()):
    """A built :class:`~isph_jax.setup.Setup` as a function of its continuous settings
    ``wrt`` (paths among ``setup.differentiable``): ``(fn, theta0)`` with
    ``fn(theta) -> (final_state, history)`` through :func:`rollout`, wrapped in
    ``jax.jit``.  The arguments are
    :func:`isph_jax.scene_function`'s, which resolves a scene or a case, applies
    ``smooth`` and builds it, then calls this; every one is checked before anything is
    traced."""
    frozen = _names("frozen", frozen, setup.chain.names, "the chain's links ")
    wrt = _names("wrt", wrt, sorted(setup.differentiable), "", f" for {setup.case.name!r}")
    theta0 = {w: (jnp.asarray(v) if isinstance(v, tuple) else v)
              for w, v in setup.differentiable.items() if w in wrt}
    n = setup.n_steps if n_steps is None else int(n_steps)
    if n < 1:
        raise ParameterError(f"n_steps: must be >= 1, got {n_steps}")
    if not capacity_factor >= 1.0:
        raise ParameterError(f"capacity_factor: must be >= 1, got {capacity_factor}")
    nbrs = setup.state.nbrs
    if nbrs is not None and capacity_factor > 1.0:
        extra = int((capacity_factor - 1.0) * nbrs.max_occupancy) + 1
        nbrs = setup.neighbors.allocate(setup.state.x, extra_capacity=extra)

    _check_adjoint(adjoint, n)  # now, before anything is traced

    def fn(theta):
        state, step = setup.make(theta)
        if frozen:
            step = freeze_links(step, frozen)
        if nbrs is not None:
            state = state.replace(nbrs=nbrs)
        return rollout(step, state, n_steps=n, observe=observe, adjoint=adjoint)

    # jit-compiled: a second call of the same shapes (a finite difference, a sweep
    # outside jit) reuses the program instead of tracing and compiling the run again;
    # inside a user's jit, grad or vmap it is inlined.  (Plain jax.jit: XLA accepts
    # compiler options on the outermost jit only, and fn is composed.)
    return jax.jit(fn), theta0


SMOOTHABLE = {"v_max": ("shifting", Xu, "soft_v_max", "Xu shifting"),
              "limiter": ("interface", TaylorPhi, "soft_limiter", "the Phi limiter (two phases, "
                          "TaylorPhi with a limit_radius)")}


def with_smoothing(case, smooth, *, width: float = 0.05):
    """``case`` with the derivative surrogates ``smooth`` (names of :data:`SMOOTHABLE`)
    of relative width ``width`` set, each checked against the case's solver."""
    smooth = _names("smooth", smooth, tuple(SMOOTHABLE), "")
    if not smooth:
        return case
    if not (isinstance(width, (int, float)) and not isinstance(width, bool)
            and 0.0 < width <= 1.0):
        raise ParameterError(f"smooth_width: must be a number in (0, 1], got {width!r}")
    changes = {}
    for name in smooth:
        field, cls, setting, needs = SMOOTHABLE[name]
        opt = getattr(case.solver, field, None)
        one_phase = cls is TaylorPhi and len(case.phases) != 2
        if one_phase or not isinstance(opt, cls) or getattr(opt, "limit_radius", 1) is None:
            has = "one phase (no Phi)" if one_phase else f"solver.{field} = {opt!r}"
            raise ParameterError(f"smooth: {name!r} needs {needs}; case {case.name!r} has {has}")
        changes[f"solver.{field}.{setting}"] = float(width)
    return with_settings(case, changes)


def _names(what: str, value, allowed, kind: str, where: str = "") -> tuple:
    """``value`` (a name or names) as a tuple, each among ``allowed``, checked now."""
    value = (value,) if isinstance(value, str) else tuple(value)
    if any(v not in allowed for v in value):
        raise ParameterError(f"{what}: must be among {kind}{list(allowed)}{where}, "
                             f"got {list(value)}")
    return value


def freeze_links(step, names) -> Chain:
    """``step`` with the links called ``names`` frozen (:func:`freeze`); a stage that
    occurs twice (the neighbour refresh) is frozen once and keeps one carry."""
    wrapped = {}
    return Chain([wrapped.setdefault(id(link), freeze(link)) if link.name in names else link
                  for link in as_chain(step).links])


def neighbor_overflow(state: State) -> bool:
    """True if the run's neighbour list overflowed (its gradient would miss pairs):
    check it on the result of a differentiable run, outside ``jax.grad``."""
    return state.nbrs is not None and bool(state.nbrs.did_buffer_overflow)


def smoothed_heaviside(z, eps):
    """``H_eps(z) = (1 + tanh(z / eps)) / 2``: a phase indicator with width ``eps``."""
    return 0.5 * (1.0 + jnp.tanh(z / eps))


def smoothed_phase_volume(state: State, *, eps: float):
    """Smoothed volume of phase 1 (``Phi < 0``): ``sum_i V_i H_eps(-Phi_i)`` over fluid
    particles.  ``eps`` about one particle spacing makes it differentiable in the
    parameters while staying within a fraction of a particle of the count ``V``
    (the paper's §5)."""
    ind = smoothed_heaviside(-state.phi, eps)
    return jnp.sum(jnp.where(state.fluid, state.volume * ind, 0.0))


def ensemble(fn: Callable, *, devices=None):
    """``fn`` over a batch of parameter sets: returns ``run(thetas)``, which applies
    ``jax.vmap(fn)`` over the leading axis of every leaf of ``thetas``, jit-compiled
    once, and, when more than one device is given
    (default: all of ``jax.devices()``), sharded along that axis with a
    ``NamedSharding`` over a one-axis mesh ``("batch",)`` so each device runs its share
    of the members.  The same code runs on one CPU, several GPUs, or (after
    ``jax.distributed.initialize()``) several hosts.  The batch size must be a multiple
    of the device count.  Returns ``fn``'s output with a leading batch axis.

    Under ``vmap`` the neighbour-list rebuild decision (a ``lax.cond`` in jax-md)
    becomes a select: every member rebuilds every step, so a batch costs more per
    member than a lone run's rebuild rate suggests (``benchmarks/gradient_cost.py``
    measures it)."""
    devices = list(jax.devices() if devices is None else devices)
    batched = compilation.jit(jax.vmap(fn))
    sharding = None
    if len(devices) > 1:
        mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))

    def run(thetas):
        if sharding is not None:
            size = jax.tree_util.tree_leaves(thetas)[0].shape[0]
            if size % len(devices):
                raise ParameterError(f"thetas: batch size must be a multiple of the "
                                     f"{len(devices)} devices, got {size}")
            thetas = jax.device_put(thetas, sharding)
        return batched(thetas)

    return run


def value_and_grad(loss: Callable, *, adjoint: Reverse | Forward = Reverse()) -> Callable:
    """``theta -> (loss(theta), grad)`` by reverse mode (:class:`Reverse`:
    ``jax.value_and_grad``) or forward mode (:class:`Forward`: ``jax.jacfwd``); give the
    ``adjoint`` the run was made with (:func:`isph_jax.scene_function`).  Both give the
    same derivative of the same discrete run."""
    if isinstance(adjoint, Reverse):
        return jax.value_and_grad(loss)
    if isinstance(adjoint, Forward):
        def vg(theta):
            def twice(t):
                value = loss(t)
                return value, value
            grads, value = jax.jacfwd(twice, has_aux=True)(theta)
            return value, grads
        return vg
    raise ParameterError(f"adjoint: must be Reverse(...) or Forward(...), got {adjoint!r}")


def ensemble_value_and_grad(losses, *, adjoint: Reverse | Forward = Reverse()) -> Callable:
    """The ensemble objective ``J(theta) = mean_k J_k(theta)`` over members ``losses``
    (the same objective from perturbed starts, e.g. ``scene_function("tgv", ...,
    perturb=1e-6, seed=k)``), its gradient and that gradient's sampling error.

    Returns ``vg(theta) -> (J, grad, stderr)``: ``grad`` the mean of the members'
    gradients (:func:`value_and_grad` with ``adjoint``, each member compiled once) and
    ``stderr`` the standard error of that mean, ``std_k(grad_k) / sqrt(K)`` (sample
    std), leaf by leaf.  Where a member's derivative is chaotic the mean is the
    statistic a user wants and ``stderr`` says how well the ensemble pins it;
    where it grows exponentially (the exact derivative over a long horizon) no
    ensemble of a practical size averages it out (``benchmarks/RESULTS.md``,
    "Gradients over a whole run")."""
    losses = list(losses)
    if len(losses) < 2:
        raise ParameterError(f"losses: an ensemble needs at least 2 members for its "
                             f"sampling error, got {len(losses)}")
    members = [compilation.jit(value_and_grad(loss, adjoint=adjoint)) for loss in losses]
    k = len(members)

    def vg(theta):
        values, grads = zip(*(member(theta) for member in members))
        mean = jax.tree_util.tree_map(lambda *g: jnp.mean(jnp.stack(g), axis=0), *grads)
        stderr = jax.tree_util.tree_map(
            lambda *g: jnp.std(jnp.stack(g), axis=0, ddof=1) / np.sqrt(k), *grads)
        return jnp.mean(jnp.stack(values)), mean, stderr

    return vg


def fit(loss: Callable, theta0, *, optimizer, steps: int, callback=None,
        adjoint: Reverse | Forward = Reverse()):
    """Minimise ``loss(theta)`` with an optax ``optimizer`` for ``steps`` iterations,
    one jit-compiled :func:`value_and_grad` (``adjoint``: :class:`Reverse` or :class:`Forward`)
    per iteration.

    ``callback(k, theta, value)`` is called after each evaluation (e.g. to log).
    Returns ``(theta, history)`` with ``history = {"loss": [...], "theta": [...]}``
    (the loss at each iterate, before its update)."""
    import optax  # optional at import time of the package

    vg = compilation.jit(value_and_grad(loss, adjoint=adjoint))
    theta, opt_state = theta0, optimizer.init(theta0)
    hist = {"loss": [], "theta": []}
    for k in range(steps):
        value, grads = vg(theta)
        hist["loss"].append(float(value))
        hist["theta"].append(jax.tree_util.tree_map(np.asarray, theta))
        if callback is not None:
            callback(k, theta, value)
        updates, opt_state = optimizer.update(grads, opt_state, theta)
        theta = optax.apply_updates(theta, updates)
    return theta, hist
