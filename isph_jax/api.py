"""One-call entry points: ``build_scene``, ``run_scene`` and ``resume`` take a registered
scene name (with its flat parameters) or a :class:`~isph_jax.case.Case` (with setting
paths), and write a run's folder (:mod:`isph_jax.io`, :mod:`isph_jax.checkpoint`)."""
from __future__ import annotations

import json
import logging
import os

import numpy as np

from .case import Case, settings, with_settings
from .checkpoint import CheckpointError, read_checkpoint, restore, write_checkpoint
from .config import config_of, dump_toml, load_object
from .io import TrajectoryWriter, atomic_write, read_trajectory
from .params import ParameterError
from .run import RunInterrupted, SimulationError, simulate
from .scenes import get_scene
from .setup import Setup, build, ensure_dtype, stable_dt

__all__ = ["run_scene", "build_scene", "resolve_case", "resume", "setup_from_config"]

log = logging.getLogger("isph_jax")
CHECKPOINT = "checkpoint.h5"


def resolve_case(target, params: dict | None = None) -> tuple[Case, dict]:
    """The Case and the resolved configuration for a scene name and its flat parameters,
    or for a Case and setting overrides by path (``{"solver.shifting.c": 0.02}``).
    Everything is validated here, before anything is built or compiled."""
    params = dict(params or {})
    if isinstance(target, str):
        scene = get_scene(target)
        prm = scene.resolve(params)
        if prm.get("dtype") is not None:
            ensure_dtype(prm["dtype"])
        return scene.make_case(prm), {"scene": target, **prm}
    if isinstance(target, Case):
        case = with_settings(target, params) if params else target
        return case, {"case": case.name, **settings(case)}
    raise ParameterError(f"scene: must be a scene name or a Case, got {target!r}")


def build_scene(target, **params):
    """Validate (before any compilation) and build: returns ``(setup, config)``, with
    ``config`` the resolved configuration (a scene's every flat parameter, or a case's
    every setting by path)."""
    case, config = resolve_case(target, params)
    return build(case, config=config), config


def setup_from_config(config: dict) -> Setup:
    """Build the run a saved configuration describes: ``scene = NAME`` with its flat
    parameters, or ``case = "file.py:NAME"`` with its setting paths."""
    config = dict(config)
    if "scene" in config:
        name = config.pop("scene")
        config.pop("case", None)
        return build_scene(name, **{k: v for k, v in config.items() if v is not None})[0]
    if "case" in config:
        spec = config.pop("case")
        obj, spec = load_object(spec)
        if not isinstance(obj, Case):
            raise ParameterError(f"case: {spec} is a {type(obj).__name__}, not a Case")
        case, full = resolve_case(obj, config)
        return build(case, config={**full, "case": spec})
    raise ParameterError("config: names neither a scene (scene = ...) nor a case (case = ...)")


def _flat_attrs(config: dict) -> dict:
    return {k: config_of(v) for k, v in config.items() if v is not None}


def _suggestion(err: SimulationError, setup: Setup) -> str | None:
    """What the failure suggests, where something is known."""
    from .options import ISPH, Explicit

    case = setup.case
    if err.quantity in ("umax", "x", "v", "p", "phi") and err.state is not None:
        fluid = np.asarray(err.state.fluid)
        vmax = float(np.max(np.linalg.norm(np.asarray(err.state.v)[fluid], axis=1)))
        nu = None
        if isinstance(case.solver, ISPH) and isinstance(case.solver.viscous, Explicit):
            nu = max(p.mu / p.rho for p in case.phases) or None
        dt_max = stable_dt(h=setup.kernel.h, u_ref=max(vmax, setup.u_ref), nu_max=nu,
                           courant=case.numerics.courant)
        vc = isinstance(case.solver, ISPH) and case.solver.velocity_correction
        return (f"the stability limit at the last good state (V_max = {vmax:.3g}"
                + ("" if nu is None else f", nu_max = {nu:.3g}") + f") is dt <= {dt_max:.3g}; "
                f"this run used dt = {setup.dt:.3g}: set a smaller dt (or cfl)"
                + ("; the velocity correction (4.3) narrows the stable steps: "
                   "velocity_correction=false widens them" if vc else ""))
    if err.quantity == "cg_residual":
        return ("the pressure solve stalled: raise cg_maxiter (CG.maxiter), use the two-level "
                "preconditioner, or look for a blow-up (umax in the history) just before")
    if err.quantity == "neighbor_list":
        return ("particles packed far closer than the lattice: a smaller time step, or "
                "shifting (Xu), keeps them apart")
    return None


def _failure_report(err: SimulationError, setup: Setup, writer) -> dict:
    return {"status": "interrupted" if isinstance(err, RunInterrupted) else "failed",
            "cause": type(err).__name__, "error": str(err), "step": err.step,
            "time": err.time, "quantity": err.quantity, "value": err.value,
            "particles": err.particles, "positions": err.positions,
            "last_good_step": None if err.state is None else int(err.state.step),
            "last_good_frame": None if writer is None or not writer.steps else writer.steps[-1],
            "checkpoint": CHECKPOINT if err.state is not None else None,
            "suggestion": _suggestion(err, setup)}


def _write_json(path, payload):
    def write(tmp):
        with open(tmp, "w") as f:
            json.dump(payload, f, indent=1)
    atomic_write(path, write)


def _run(setup: Setup, config: dict, *, out, progress, figures, checkpoint_every,
         start=None):
    """The one run loop of ``run_scene`` and ``resume``: frames, checkpoints, failure
    reports and the summary.  ``start``: (state, carry, history, progress, frames) to
    continue (``frames``: the frames so far, for the figures)."""
    name = config.get("scene", setup.case.name)
    if checkpoint_every is not None:
        if checkpoint_every < 1 or checkpoint_every % setup.save_every:
            raise ParameterError(f"checkpoint_every: must be a positive multiple of save_every "
                                 f"({setup.save_every}), got {checkpoint_every}")
    frames = {} if start is None else dict(start[4])
    writer = None
    prior = {} if start is None else start[3]
    if out is not None:
        writer = TrajectoryWriter(out, attrs={"scene": name, **_flat_attrs(config),
                                              "config": json.dumps(_flat_attrs(config))},
                                  resume_at=None if start is None else int(start[0].step))
        toml = dump_toml({k: v for k, v in config.items() if not callable(v)})

        def write_toml(tmp):
            with open(tmp, "w") as f:
                f.write(toml)

        atomic_write(os.path.join(out, "config.toml"), write_toml)

    def on_frame(state, rows):
        frames[int(state.step)] = {"x": np.asarray(state.x), "v": np.asarray(state.v),
                                   "phi": None if state.phi is None else np.asarray(state.phi)}
        if writer is not None:
            writer.write_frame(state, rows)

    def on_checkpoint(state, carry, info):
        progress_ = {"wall_s": prior.get("wall_s", 0.0) + info["wall_s"],
                     "compile_s": prior.get("compile_s", 0.0) + info["compile_s"],
                     "reallocations": prior.get("reallocations", 0) + info["reallocations"]}
        write_checkpoint(os.path.join(out, CHECKPOINT), state=state, carry=carry,
                         config=_flat_attrs(config), progress=progress_)

    kw = dict(on_frame=on_frame, progress=progress, catch_signals=out is not None,
              checkpoint_every=checkpoint_every,
              on_checkpoint=on_checkpoint if out is not None else None)
    try:
        if start is None:
            res = simulate(setup, **kw)
        else:
            state, carry, history = start[:3]
            res = simulate(state, setup.step, n_steps=setup.n_steps - int(state.step),
                           neighbors=setup.neighbors, observe=setup.observe,
                           save_every=setup.save_every, until=setup.until, carry=carry,
                           history=history, **kw)
    except SimulationError as err:
        report = _failure_report(err, setup, writer)
        if writer is not None:
            writer.close(complete=False)  # every frame written so far is whole
            if err.state is not None and not isinstance(err, RunInterrupted):
                on_checkpoint(err.state, err.carry, {"wall_s": 0.0, "compile_s": 0.0,
                                                    "reallocations": 0})
            if not isinstance(err, RunInterrupted):
                _write_json(os.path.join(out, "failure.json"), report)
            _write_json(os.path.join(out, "metrics.json"),
                        {"scene": name, **report, "config": _flat_attrs(config)})
        log.debug("run stopped: %s", err)
        raise
    except BaseException:
        if writer is not None:
            writer.close(complete=False)
        raise
    res.wall_s += prior.get("wall_s", 0.0)
    res.compile_s += prior.get("compile_s", 0.0)
    res.reallocations += prior.get("reallocations", 0)
    metrics = {"status": "ok", **setup.summarize(res), "config": _flat_attrs(config)}
    if writer is not None:
        writer.close(complete=True)
    if out is not None:
        if figures:
            metrics["figures"] = [os.path.basename(p) for p in setup.figures(frames, res, out)]
        _write_json(os.path.join(out, "metrics.json"), metrics)
        failure = os.path.join(out, "failure.json")
        if os.path.exists(failure):
            os.remove(failure)  # a resumed run that finished
    if metrics.get("cg_not_converged"):
        log.warning("CG did not converge on %d steps (residual above tolerance, below the "
                    "failure bound)", metrics["cg_not_converged"])
    if res.reallocations:
        log.info("the neighbour list was reallocated %d times", res.reallocations)
    return res.state, metrics


def run_scene(target, *, out=None, progress: bool = False, figures: bool = True,
              checkpoint_every: int | None = None, **params):
    """Run a scene (by name, with its parameters as keywords), a Case (with setting
    overrides by path: ``**{"solver.shifting.c": 0.02}``) or a built Setup to the end.

    ``out`` (a folder) receives ``trajectory.h5`` (+ ``frames/`` and
    ``trajectory.xdmf``), ``metrics.json``, ``config.toml`` (the resolved configuration:
    ``isph-jax run --config out/config.toml`` runs it again) and the figures;
    ``progress``: a tqdm bar; ``figures``: draw them.  ``checkpoint_every = k`` (a
    multiple of the frame interval) writes ``out/checkpoint.h5`` every k steps, from
    which :func:`resume` continues.  With ``out``, SIGINT / SIGTERM stop the run after
    the chunk under way with a checkpoint (:class:`~isph_jax.run.RunInterrupted`).

    Returns ``(final_state, metrics)``.  A run that goes unstable raises a
    :class:`~isph_jax.run.SimulationError` subclass; the trajectory written so far
    stays readable, and ``out`` gets the last good state as a checkpoint and a
    ``failure.json`` (step, time, quantity and value, the particles involved, the last
    good frame, a suggestion).
    """
    if isinstance(target, Setup):
        if params:
            raise ParameterError(f"{sorted(params)[0]}: a built Setup takes no parameters")
        setup = target
    else:
        setup, _ = build_scene(target, **params)
    if out is not None and os.path.exists(out) and not os.path.isdir(out):
        raise ParameterError(f"out: {out} exists and is not a folder")
    config = setup.config or {"case": setup.case.name, **settings(setup.case)}
    return _run(setup, config, out=out, progress=progress, figures=figures,
                checkpoint_every=checkpoint_every)


def resume(out, *, progress: bool = False, figures: bool = True,
           checkpoint_every: int | None = None):
    """Continue the run in folder ``out`` from its ``checkpoint.h5`` to the end,
    appending to its trajectory (frames written after the checkpoint are written
    again).  The case is built again from the saved configuration.  Returns
    ``(final_state, metrics)`` as :func:`run_scene`; equal to the uninterrupted run bit
    for bit on the same machine and build."""
    path = os.path.join(os.fspath(out), CHECKPOINT)
    ckpt = read_checkpoint(path)
    setup = setup_from_config(ckpt["config"])
    state, carry = restore(ckpt, setup)
    k = int(state.step)
    try:
        tr = read_trajectory(out)
    except (OSError, KeyError) as err:
        raise CheckpointError(f"checkpoint: the trajectory in {out} cannot be read back "
                              f"({type(err).__name__}: {err})") from None
    history = {n: v[:k + 1] for n, v in tr["history"].items()}
    frames = {int(st): {"x": tr["x"][i], "v": tr["v"][i],
                        "phi": tr["phi"][i] if "phi" in tr else None}
              for i, st in enumerate(tr["step"]) if int(st) <= k}
    if any(len(v) != k + 1 for v in history.values()):
        raise CheckpointError(f"checkpoint: {path} is at step {k} but the trajectory in {out} "
                              "holds fewer steps: not this run's checkpoint")
    config = setup.config or ckpt["config"]
    return _run(setup, config, out=out, progress=progress, figures=figures,
                checkpoint_every=checkpoint_every,
                start=(state, carry, history, ckpt["progress"], frames))
