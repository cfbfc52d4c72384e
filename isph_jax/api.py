"""One-call entry points: ``build_scene``, ``run_scene`` and ``resume`` take a registered
scene name (with its flat parameters) or a :class:`~isph_jax.case.Case` (with setting
paths), and write a run's folder (:mod:`isph_jax.io`, :mod:`isph_jax.checkpoint`), one
run per folder (:mod:`isph_jax.runfolder`)."""
from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import sys

from . import plots
from .checkpoint import CheckpointError, read_checkpoint, restore, write_checkpoint
from .config import config_of, dump_toml
from .differentiable import Forward, Reverse, setup_function, with_smoothing
from .errors import RunInterrupted, SimulationError, failure_report
from .io import TrajectoryWriter, atomic_write, read_trajectory
from .metrics import summarize
from .params import ParameterError
from .paths import settings
from .run import simulate
from .runfolder import (OutputError, RunFolderError, RunLock, check_out, check_resumable,
                        prepare, remove_temp_files, run_identity)
from .setup import Setup, build
from .targets import (case_sha256, check_case_file, file_sha256, resolve_case,
                      resolve_config)

__all__ = ["run_scene", "build_scene", "scene_function", "resolve_case", "resume",
           "setup_from_config", "check_time_step", "check_case_file", "case_sha256", "file_sha256",
           "DT_REFUSE_FACTOR"]

log = logging.getLogger("isph_jax")
CHECKPOINT = "checkpoint.h5"
# a given dt above this many times the stable step is refused (unless force): the
# stability map (benchmarks/RESULTS.md, "Stability map") has no run that stayed
# accurate that far out
DT_REFUSE_FACTOR = 10.0


def check_time_step(setup: Setup, *, force: bool = False) -> None:
    """Warn where the run's ``dt`` is above the stable step of the time-step rule
    (``setup.dt_stable``, cfl = 1), and refuse (ParameterError naming ``dt``) one more
    than :data:`DT_REFUSE_FACTOR` times above it unless ``force``."""
    limit = setup.dt_stable
    if limit is None or not setup.dt > limit:
        return
    ratio = setup.dt / limit
    text = (f"dt: {setup.dt:.4g} is {ratio:.3g}x the stable step {limit:.4g} (the advective, "
            "viscous and capillary limits at cfl = 1)")
    if ratio > DT_REFUSE_FACTOR and not force:
        raise ParameterError(f"{text}; more than {DT_REFUSE_FACTOR:g}x is refused: give "
                             f"dt <= {DT_REFUSE_FACTOR * limit:.4g}, or --force (force=True)")
    log.warning("%s: expect large errors or a blow-up", text)


def build_scene(target, **params):
    """Validate (before any compilation) and build: returns ``(setup, config)``, with
    ``config`` the resolved configuration (a scene's every flat parameter, or a case's
    every setting by path)."""
    case, config = resolve_case(target, params)
    return build(case, config=config), config


def scene_function(target, *, wrt: tuple[str, ...], n_steps: int | None = None,
                   observe=None, adjoint: Reverse | Forward = Reverse(),
                   capacity_factor: float = 1.5, frozen: tuple[str, ...] = (),
                   smooth: tuple[str, ...] = (), smooth_width: float = 0.05, **params):
    """A scene (by name, with its flat parameters) or a Case (with setting overrides by
    path) as a pure function of its continuous settings: ``(fn, theta0)``,
    ``fn(theta) -> (final_state, history)``, ``theta`` a dict over ``wrt`` (paths among
    ``Setup.differentiable``: ``phases.0.mu``, ``solver.shifting.c``, ``body_force``,
    ...; ``theta0`` the built values).  Compose with ``jax.grad``, ``jit``, ``vmap``.
    Time step, step count and particles are the concrete build's; everything is
    validated before anything is traced.

    ``adjoint``: :class:`~isph_jax.differentiable.Reverse` (``checkpoint_every = k``:
    the backward pass keeps chunk-boundary states only; ``window = W``: sensitivities
    restart every W steps, bounded whole-run gradients) or
    :class:`~isph_jax.differentiable.Forward`.  ``capacity_factor`` (>= 1): neighbour
    head room (the list cannot grow under a trace; check with
    :func:`isph_jax.neighbor_overflow`).  ``frozen``: chain
    links whose derivative in the state is cut (:func:`isph_jax.stages.freeze`), e.g.
    ``("shift",)`` or ``("neighbors",)``.  ``smooth``: ``"v_max"`` and/or ``"limiter"``
    replaced in the derivative by smooth stand-ins of relative width ``smooth_width``.
    What each mode means and measures: ``benchmarks/RESULTS.md``, "Gradients over a
    whole run"."""
    case, config = resolve_case(target, params)
    setup = build(with_smoothing(case, smooth, width=smooth_width), config=config)
    return setup_function(setup, wrt=wrt, n_steps=n_steps, observe=observe, adjoint=adjoint,
                          capacity_factor=capacity_factor, frozen=frozen)


def setup_from_config(config: dict, *, trust: bool = False) -> Setup:
    """Build the run a saved configuration describes (:func:`isph_jax.targets.resolve_config`:
    ``scene = NAME`` with its flat parameters, or ``case = "file.py:NAME"`` with its
    setting paths and ``case_sha256``, the file's content hash when the run was made: a
    file that changed is refused unless ``trust``)."""
    if "scene" not in config and "case" not in config:
        raise ParameterError("config: names neither a scene (scene = ...) nor a case "
                             "(case = ...)")
    case, full = resolve_config(config, trust=trust)
    if "case" in full and config.get("case_sha256") is not None:
        full["case_sha256"] = config["case_sha256"]  # the run's record stays as it was
    return build(case, config=full)


def _flat_attrs(config: dict) -> dict:
    return {k: config_of(v) for k, v in config.items() if v is not None}


def _write_json(path, payload):
    def write(tmp):
        with open(tmp, "w") as f:
            json.dump(payload, f, indent=1)
    atomic_write(path, write)


@dataclasses.dataclass(frozen=True)
class _Resume:
    """Where a resumed run starts: the restored state and carries, the history up to
    it, the progress so far (wall seconds ...) and the run's identity."""

    state: object
    carry: dict
    history: dict
    progress: dict
    run_id: str


def interactive() -> bool:
    """True in a Jupyter kernel or an interactive Python session (where a progress bar
    is wanted by default), False in scripts, tests and the command line's subprocesses."""
    return hasattr(sys, "ps1") or bool(sys.flags.interactive) or "ipykernel" in sys.modules


def _run(setup: Setup, config: dict, *, out, progress, figures, checkpoint_every,
         start: _Resume | None = None):
    """The one run loop of ``run_scene`` and ``resume`` (``out`` prepared and locked by
    the caller): frames, checkpoints, failure reports and the summary."""
    name = config.get("scene", setup.case.name)
    _check_every(setup, checkpoint_every)
    writer = None
    prior = {} if start is None else start.progress
    progress = interactive() if progress is None else bool(progress)
    flat = _flat_attrs(config)
    run_id = run_identity(flat, setup.state.n) if start is None else start.run_id
    if out is not None:
        writer = TrajectoryWriter(out, attrs={"scene": name, **flat, "config": json.dumps(flat)},
                                  resume_at=None if start is None else int(start.state.step),
                                  run_id=run_id)
        if start is not None:
            writer.write_particles(start.state)
        toml = dump_toml({k: v for k, v in config.items() if not callable(v)})

        def write_toml(tmp):
            with open(tmp, "w") as f:
                f.write(toml)

        atomic_write(os.path.join(out, "config.toml"), write_toml)

    def on_frame(state, rows):
        if writer is not None:
            writer.write_frame(state, rows)

    def on_checkpoint(state, carry, info):
        progress_ = {"wall_s": prior.get("wall_s", 0.0) + info["wall_s"],
                     "compile_s": prior.get("compile_s", 0.0) + info["compile_s"],
                     "reallocations": prior.get("reallocations", 0) + info["reallocations"],
                     "checkpoint_every": checkpoint_every}
        write_checkpoint(os.path.join(out, CHECKPOINT), state=state, carry=carry,
                         config=flat, progress=progress_, run_id=run_id)

    kw = dict(on_frame=on_frame, progress=progress, catch_signals=out is not None,
              checkpoint_every=checkpoint_every,
              on_checkpoint=on_checkpoint if out is not None else None)
    try:
        if start is None:
            res = simulate(setup, **kw)
        else:
            state = start.state
            res = simulate(state, setup.chain, n_steps=setup.n_steps - int(state.step),
                           neighbors=setup.neighbors, observe=setup.observe,
                           save_every=setup.save_every, until=setup.until, carry=start.carry,
                           history=start.history, **kw)
    except SimulationError as err:
        report = failure_report(err, setup, writer, checkpoint=CHECKPOINT)
        if writer is not None:
            writer.close(complete=False)  # every frame written so far is whole
            if err.state is not None and not isinstance(err, RunInterrupted):
                on_checkpoint(err.state, err.carry, {"wall_s": 0.0, "compile_s": 0.0,
                                                    "reallocations": 0})
            if not isinstance(err, RunInterrupted):
                _write_json(os.path.join(out, "failure.json"), report)
            _write_json(os.path.join(out, "metrics.json"),
                        {"scene": name, **report, "config": flat})
        log.debug("run stopped: %s", err)
        raise
    except OutputError as err:
        if writer is not None:
            _try(lambda: writer.close(complete=False))
            _try(lambda: _write_json(os.path.join(out, "failure.json"),
                                     {"status": "failed", "cause": "OutputError",
                                      "error": str(err)}))
        raise
    except BaseException:
        if writer is not None:
            _try(lambda: writer.close(complete=False))
        raise
    res.wall_s += prior.get("wall_s", 0.0)
    res.compile_s += prior.get("compile_s", 0.0)
    res.reallocations += prior.get("reallocations", 0)
    metrics = {"status": "ok", **summarize(res, setup), "config": flat}
    if out is not None:
        if figures:
            paths = plots.figures(setup, writer.read_frames(), res, out)
            metrics["figures"] = [os.path.basename(p) for p in paths]
        failure = os.path.join(out, "failure.json")
        if os.path.exists(failure):
            os.remove(failure)  # a resumed run that finished
        _write_json(os.path.join(out, "metrics.json"), metrics)
    if writer is not None:
        writer.close(complete=True)  # last: "complete" means every output is there
    if metrics.get("cg_not_converged"):
        log.warning("CG did not converge on %d steps (residual above tolerance, below the "
                    "failure bound)", metrics["cg_not_converged"])
    if res.reallocations:
        log.info("the neighbour list was reallocated %d times", res.reallocations)
    return res.state, metrics


def _check_every(setup: Setup, checkpoint_every) -> None:
    if checkpoint_every is not None:
        if (isinstance(checkpoint_every, bool) or not isinstance(checkpoint_every, int)
                or checkpoint_every < 1 or checkpoint_every % setup.save_every):
            raise ParameterError(f"checkpoint_every: must be a positive multiple of save_every "
                                 f"({setup.save_every}), got {checkpoint_every!r}")


def _try(action):
    """Run a clean-up action whose failure must not hide the error being raised."""
    try:
        action()
    except (OSError, OutputError, RunFolderError):
        pass


def run_scene(target, *, out=None, progress: bool | None = None, figures: bool = True,
              checkpoint_every: int | None = None, overwrite: bool = False,
              force: bool = False, **params):
    """Run a scene (by name, with its parameters as keywords), a Case (with setting
    overrides by path: ``**{"solver.shifting.c": 0.02}``) or a built Setup to the end.

    ``out`` (a folder of this run's own) receives ``trajectory.h5`` (+ ``frames/`` and
    ``trajectory.xdmf``), ``metrics.json``, ``config.toml`` (the resolved configuration:
    ``isph-jax run --config out/config.toml`` runs it again) and the figures; a folder
    that holds another run is refused unless ``overwrite`` (which removes that run's
    files), and ``out`` is locked while the run writes (:mod:`isph_jax.runfolder`).
    ``progress``: a tqdm bar (default: in Jupyter and the interactive interpreter only,
    :func:`interactive`); ``figures``: draw them.  ``checkpoint_every = k`` (a
    multiple of the frame interval) writes ``out/checkpoint.h5`` every k steps, from
    which :func:`resume` continues.  With ``out``, SIGINT / SIGTERM stop the run after
    the chunk under way with a checkpoint (:class:`~isph_jax.errors.RunInterrupted`).
    ``force``: run a ``dt`` more than :data:`DT_REFUSE_FACTOR` times the stable step.

    Returns ``(final_state, metrics)``.  A run that goes unstable raises a
    :class:`~isph_jax.errors.SimulationError` subclass; the trajectory written so far
    stays readable, and ``out`` gets the last good state as a checkpoint and a
    ``failure.json`` (step, time, quantity and value, the particles involved, the last
    good frame, a suggestion).  A write that fails raises
    :class:`~isph_jax.runfolder.OutputError` naming the file.
    """
    if out is not None:
        out = check_out(out)
    if isinstance(target, Setup):
        if params:
            raise ParameterError(f"{sorted(params)[0]}: a built Setup takes no parameters")
        setup = target
    else:
        setup, _ = build_scene(target, **params)
    check_time_step(setup, force=force)
    _check_every(setup, checkpoint_every)
    config = setup.config or {"case": setup.case.name, **settings(setup.case)}
    with RunLock(out) if out is not None else contextlib.nullcontext():
        if out is not None:
            remove_temp_files(out)
            prepare(out, overwrite=overwrite)
        return _run(setup, config, out=out, progress=progress, figures=figures,
                    checkpoint_every=checkpoint_every)


def _read_metrics(out) -> dict | None:
    try:
        with open(os.path.join(out, "metrics.json")) as f:
            m = json.load(f)
        return m if isinstance(m, dict) else None
    except (OSError, ValueError):
        return None


def resume(out, *, progress: bool | None = None, figures: bool = True,
           checkpoint_every: int | None = None, trust: bool = False):
    """Continue the run in folder ``out`` from its ``checkpoint.h5`` to the end,
    appending to its trajectory (frames written after the checkpoint are written
    again), checkpointing at the run's own interval unless ``checkpoint_every`` is
    given.  The case is built again from the checkpoint's configuration (a case file
    whose content changed since is refused unless ``trust``).  Returns
    ``(final_state, metrics)`` as :func:`run_scene`, equal to the uninterrupted run bit
    for bit on the same machine and build; on a run that is already complete, logs so
    and returns ``(None, metrics)`` (its ``metrics.json``) without work.

    Refused (:class:`~isph_jax.checkpoint.CheckpointError`,
    :class:`~isph_jax.runfolder.RunFolderError`, naming the file): no checkpoint; a
    checkpoint, index or frame of another run (their identities named); a missing,
    truncated or corrupted file; a folder another live run holds."""
    out = check_out(out)
    check_resumable(out)
    with RunLock(out):
        remove_temp_files(out)
        return _resume_locked(out, progress=progress, figures=figures,
                              checkpoint_every=checkpoint_every, trust=trust)


def _resume_locked(out, *, progress, figures, checkpoint_every, trust):
    path = os.path.join(out, CHECKPOINT)
    index = os.path.join(out, "trajectory.h5")
    try:
        tr = read_trajectory(out, fields=False)  # every frame checked, none kept
    except RunFolderError as err:
        if not os.path.exists(path) and not os.path.exists(index):
            raise CheckpointError(f"checkpoint: no checkpoint at {path} (no run in {out})"
                                  ) from None
        raise RunFolderError(f"resume: {err}") from None
    metrics = _read_metrics(out)
    if tr["attrs"].get("complete") and metrics is not None and metrics.get("status") == "ok":
        log.info("%s: the run is complete (step %d); nothing to resume", out,
                 int(tr["step"][-1]) if "step" in tr and len(tr["step"]) else 0)
        return None, metrics
    if not os.path.exists(path):
        raise CheckpointError(f"checkpoint: no checkpoint at {path}: the run was started "
                              "without checkpoint_every (--checkpoint-every); run it again "
                              "(--overwrite)")
    ckpt = read_checkpoint(path)
    ours, theirs = ckpt["run_id"], tr["attrs"].get("run_id")
    if ours != theirs:
        raise CheckpointError(f"checkpoint: {path} is of run {ours or '(none)'} "
                              f"({_describe(ckpt['config'])}), the trajectory in {out} of "
                              f"run {theirs or '(none)'} ({_describe(_index_config(tr))}): "
                              "not this run's checkpoint; nothing was changed")
    setup = setup_from_config(ckpt["config"], trust=trust)
    state, carry = restore(ckpt, setup)
    k = int(state.step)
    history = {n: v[:k + 1] for n, v in tr["history"].items()}
    if any(len(v) != k + 1 for v in history.values()):
        raise CheckpointError(f"checkpoint: {path} is at step {k} but the trajectory in {out} "
                              "holds fewer steps: not this run's checkpoint")
    config = setup.config or ckpt["config"]
    every = checkpoint_every if checkpoint_every is not None else \
        ckpt["progress"].get("checkpoint_every")
    return _run(setup, config, out=out, progress=progress, figures=figures,
                checkpoint_every=every,
                start=_Resume(state=state, carry=carry, history=history,
                              progress=ckpt["progress"], run_id=ours))


def _index_config(tr) -> dict:
    try:
        return json.loads(tr["attrs"].get("config", "{}"))
    except (TypeError, ValueError):
        return {}


def _describe(config: dict) -> str:
    """A few settings that tell two runs apart."""
    keys = [k for k in ("scene", "case", "nx", "dx", "t_end", "steps") if k in config]
    return ", ".join(f"{k} = {config[k]}" for k in keys) or "no configuration"
