"""Shared helpers for the benchmark scripts: results folder, JSON with provenance."""
from __future__ import annotations

import contextlib
import datetime
import json
import os
import platform
import signal
import subprocess

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
PEERS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "peers")
# tgv as the paper's plain ISPH from the exact lattice: the scene's defaults before its
# lattice-start defaults (README, "The tgv defaults"); studies measured on it name it
TGV_PLAIN = {"perturb": 0.0, "velocity_correction": False, "courant": 0.25}


def provenance() -> dict:
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, cwd=os.path.dirname(RESULTS)).stdout.strip()
    except OSError:
        commit = "unknown"
    import jax

    return {
        "date": datetime.date.today().isoformat(),
        "commit": commit,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}",
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
    }


def write_json(name: str, payload: dict, out_dir: str = RESULTS) -> str:
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, name)
    with open(path, "w") as f:
        json.dump({"provenance": provenance(), **payload}, f, indent=1)
    return path


@contextlib.contextmanager
def sigterm_after_frame(step: int):
    """Within the block, a real SIGTERM is sent to this process right after the frame of
    ``step`` is written (a kill at a known moment, for the run-folder probes)."""
    from isph_jax.io import TrajectoryWriter

    real = TrajectoryWriter.write_frame

    def write_frame(self, state, rows=None):
        real(self, state, rows)
        if int(state.step) == step:
            os.kill(os.getpid(), signal.SIGTERM)

    TrajectoryWriter.write_frame = write_frame
    try:
        yield
    finally:
        TrajectoryWriter.write_frame = real
