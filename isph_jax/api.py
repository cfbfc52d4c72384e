"""One-call entry points: ``build_scene`` and ``run_scene`` take a registered scene name
(with its flat parameters) or a :class:`~isph_jax.case.Case` (with setting paths)."""
from __future__ import annotations

import json
import os
import warnings

import numpy as np

from .case import Case, settings, with_settings
from .config import config_of, dump_toml
from .io import TrajectoryWriter
from .params import ParameterError
from .run import SimulationError, simulate
from .scenes import get_scene
from .setup import Setup, build, ensure_dtype

__all__ = ["run_scene", "build_scene", "resolve_case"]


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


def _flat_attrs(config: dict) -> dict:
    return {k: config_of(v) for k, v in config.items() if v is not None}


def run_scene(target, *, out=None, progress: bool = False, figures: bool = True, **params):
    """Run a scene (by name, with its parameters as keywords), a Case (with setting
    overrides by path: ``**{"solver.shifting.c": 0.02}``) or a built Setup to the end.

    ``out`` (a folder) receives ``trajectory.h5``, ``metrics.json``, ``config.toml``
    (the resolved configuration: ``isph-jax run --config out/config.toml`` runs it
    again) and the figures; ``progress``: a tqdm bar; ``figures``: draw them.

    Returns ``(final_state, metrics)``.  A run that goes unstable raises
    :class:`~isph_jax.run.SimulationError`; the trajectory written so far stays readable
    and ``metrics.json`` records the failure.
    """
    if isinstance(target, Setup):
        if params:
            raise ParameterError(f"{sorted(params)[0]}: a built Setup takes no parameters")
        setup = target
    else:
        setup, _ = build_scene(target, **params)
    config = setup.config or {"case": setup.case.name, **settings(setup.case)}
    name = config.get("scene", setup.case.name)
    frames = {}
    writer = None
    if out is not None:
        os.makedirs(out, exist_ok=True)
        writer = TrajectoryWriter(os.path.join(out, "trajectory.h5"),
                                  attrs={"scene": name, **_flat_attrs(config),
                                         "config": json.dumps(_flat_attrs(config))})
        with open(os.path.join(out, "config.toml"), "w") as f:
            f.write(dump_toml({k: v for k, v in config.items()
                               if not callable(v)}))

    def on_frame(state):
        frames[int(state.step)] = {"x": np.asarray(state.x), "v": np.asarray(state.v),
                                   "phi": None if state.phi is None else np.asarray(state.phi)}
        if writer is not None:
            writer.write_frame(state)

    try:
        res = simulate(setup, on_frame=on_frame, progress=progress)
    except BaseException as err:
        if writer is not None:
            writer.close()  # every frame written so far is already flushed
        if isinstance(err, SimulationError) and out is not None:
            with open(os.path.join(out, "metrics.json"), "w") as f:
                json.dump({"scene": name, "status": "failed", "error": str(err),
                           "failed_step": err.step, "failed_quantity": err.quantity,
                           "config": _flat_attrs(config)}, f, indent=1)
        raise
    metrics = {"status": "ok", **setup.summarize(res), "config": _flat_attrs(config)}
    if writer is not None:
        writer.write_history(res.history)
        writer.close()
    if out is not None:
        if figures:
            metrics["figures"] = [os.path.basename(p) for p in setup.figures(frames, res, out)]
        with open(os.path.join(out, "metrics.json"), "w") as f:
            json.dump(metrics, f, indent=1)
    if metrics.get("cg_not_converged"):
        warnings.warn(f"CG did not converge on {metrics['cg_not_converged']} steps")
    return res.state, metrics
