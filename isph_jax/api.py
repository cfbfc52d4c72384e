"""One-call entry point: ``run_scene(name, **params)`` (what the CLI calls)."""
from __future__ import annotations

import json
import os
import warnings

import jax
import numpy as np

from .io import TrajectoryWriter
from .params import resolve
from .run import SimulationError, simulate
from .scenes import get_scene

__all__ = ["run_scene", "build_scene"]


def _ensure_dtype(dtype: str):
    if dtype == "float64" and not jax.config.jax_enable_x64:
        # float64 needs JAX's x64 mode, a process-wide switch; float32 arrays made with
        # an explicit dtype stay float32 afterwards.
        jax.config.update("jax_enable_x64", True)


def build_scene(name: str, **params):
    """Validate ``params`` (before any compilation) and build the scene's Setup.

    Returns ``(setup, resolved_params)``."""
    scene = get_scene(name)
    prm = resolve(scene.params, params)
    if "dtype" in prm:
        _ensure_dtype(prm["dtype"])
    return scene.build(prm), prm


def run_scene(name: str, *, out=None, progress: bool = False, figures: bool = True, **params):
    """Run a scene to the end.

    Args: ``name`` (see ``isph-jax scenes``), ``out`` (a folder: writes
    ``trajectory.h5``, ``metrics.json`` and figures there), ``progress`` (tqdm bar),
    ``figures``; any scene parameter as a keyword.

    Returns ``(final_state, metrics)``.  A run that goes unstable raises
    :class:`~isph_jax.run.SimulationError`; the trajectory written so far stays readable
    and ``metrics.json`` records the failure.
    """
    setup, prm = build_scene(name, **params)
    frames = {}
    writer = None
    if out is not None:
        os.makedirs(out, exist_ok=True)
        writer = TrajectoryWriter(os.path.join(out, "trajectory.h5"), attrs={"scene": name, **prm})

    def on_frame(state):
        frames[int(state.step)] = {"x": np.asarray(state.x), "v": np.asarray(state.v),
                                   "phi": None if state.phi is None else np.asarray(state.phi)}
        if writer is not None:
            writer.write_frame(state)

    try:
        res = simulate(
            setup.state, setup.step, n_steps=setup.n_steps, neighbors=setup.neighbors,
            observe=setup.observe, save_every=setup.save_every or prm.get("save_every") or 50,
            on_frame=on_frame,
            progress=progress, until=setup.until,
        )
    except BaseException as err:
        if writer is not None:
            writer.close()  # every frame written so far is already flushed
        if isinstance(err, SimulationError) and out is not None:
            with open(os.path.join(out, "metrics.json"), "w") as f:
                json.dump({"scene": name, "status": "failed", "error": str(err),
                           "failed_step": err.step, "failed_quantity": err.quantity}, f, indent=1)
        raise
    metrics = {"status": "ok", **setup.summarize(res), "params": prm}
    if writer is not None:
        writer.write_history(res.history)
        writer.close()
    if out is not None:
        if figures:
            metrics["figures"] = [os.path.basename(p) for p in setup.figures(frames, res, out)]
        with open(os.path.join(out, "metrics.json"), "w") as f:
            json.dump(metrics, f, indent=1)
    if "cg_not_converged" in metrics and metrics["cg_not_converged"]:
        warnings.warn(f"CG did not converge on {metrics['cg_not_converged']} steps")
    return res.state, metrics
