"""What the benchmark scripts share: the results folder, JSON with provenance, a run
that may fail, figures, and the command line every script has.

Every script is ``python benchmarks/NAME.py [--only PART] [--quick] [--out DIR]`` plus
its own options: :func:`cli` parses that shape and runs the parts asked for; a part is
a function of the parsed arguments.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import os
import platform
import signal
import subprocess
import sys
from typing import Callable, Mapping

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the repository
RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
PEERS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "peers")
# tgv as the paper's plain ISPH from the exact lattice: the scene's defaults before its
# lattice-start defaults (README, "The tgv defaults"); studies measured on it name it
TGV_PLAIN = {"perturb": 0.0, "velocity_correction": False, "courant": 0.25}


@contextlib.contextmanager
def worktree(rev: str | None):
    """A temporary git worktree of ``rev`` (detached) for the time of the block, its path
    given (None for ``rev`` None); removed afterwards, also on an error."""
    if rev is None:
        yield None
        return
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "before")
        subprocess.run(["git", "worktree", "add", "--detach", path, rev], cwd=ROOT,
                       check=True, capture_output=True)
        try:
            yield path
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", path], cwd=ROOT,
                           capture_output=True)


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


def command(script: str, *args: str) -> str:
    """The command line that writes a result, recorded with it."""
    return " ".join(["python", f"benchmarks/{script}", *args])


def read_json(name: str, out_dir: str = RESULTS) -> dict | None:
    """A result written earlier (None if there is none): for studies that resume or
    merge their parts into one file."""
    path = os.path.join(out_dir, name)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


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


def failure_row(err) -> dict:
    """What a run that stopped (a ``SimulationError``) records in a results row."""
    return {"status": "failed", "error": type(err).__name__, "step": err.step,
            "quantity": err.quantity, "message": str(err).splitlines()[0]}


def run_or_fail(target, **params):
    """``(metrics, None)``, or ``(None, failure row)`` for a run that stops: a scene name,
    a Case or a case file with its parameters, no figures."""
    from isph_jax import SimulationError, run_scene

    try:
        _, m = run_scene(target, figures=False, **params)
        return m, None
    except SimulationError as err:
        return None, failure_row(err)


def row_of(metrics, failure, keys) -> dict:
    """A results row: the failure, or ``status = ok`` with the metrics ``keys`` it has."""
    if failure is not None:
        return dict(failure)
    return {"status": "ok", **{k: metrics[k] for k in keys if k in metrics}}


def pyplot():
    """matplotlib's pyplot on the file-only backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, out_dir: str, name: str, *, dpi: int = 150) -> str:
    """Write ``fig`` to ``out_dir/name`` and close it; returns the path."""
    path = os.path.join(out_dir, name)
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path


def cli(doc: str, parts: Mapping[str, Callable], argv=None, *, options=None):
    """Parse ``[--only PART] [--quick] [--out DIR]`` (and the script's own ``options``,
    a function that adds arguments to the parser), then run every part asked for
    (all of them without ``--only``) in order, each as ``part(args)``; ``args.argv`` is
    the command line given.  Returns ``{part: its result}``."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    if len(parts) > 1:
        ap.add_argument("--only", choices=tuple(parts), help="run one part")
    ap.add_argument("--quick", action="store_true", help="reduced sizes (the tests' run)")
    ap.add_argument("--out", default=RESULTS, help="results folder")
    if options is not None:
        options(ap)
    a = ap.parse_args(argv)
    a.argv = list(sys.argv[1:] if argv is None else argv)  # recorded with a result
    os.makedirs(a.out, exist_ok=True)
    only = getattr(a, "only", None)
    return {name: part(a) for name, part in parts.items() if only in (None, name)}
