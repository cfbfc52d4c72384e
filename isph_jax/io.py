"""HDF5 trajectories through h5py.

Layout of ``trajectory.h5``::

    /           attrs: scene, package version, every scene parameter
    /kind       (N,) int8, FLUID = 0, WALL = 1
    /volume     (N,) particle volumes
    /step       (F,) int64, /t (F,)
    /x          (F, N, d) positions          /v (F, N, d) velocities
    /phi        (F, N) Φ (two-phase scenes)  /phase (F, N) int8, 1 where Φ < 0
    /p          (F, N) pressure (solver scenes)
    /history/*  per-step series (written when the run ends)

Every frame is flushed when written, so a run that stops early leaves a readable file
holding every frame up to the last good one.
"""
from __future__ import annotations

import json

import h5py
import numpy as np

from . import __version__
from .state import State

__all__ = ["TrajectoryWriter", "read_trajectory"]


def _attr(value):
    if isinstance(value, (bool, int, float, str, np.number)):
        return value
    return json.dumps(value)


class TrajectoryWriter:
    """Append frames of a run to an HDF5 file (a context manager)."""

    def __init__(self, path, *, attrs: dict | None = None):
        self.path = str(path)
        self._f = h5py.File(self.path, "w")
        self._f.attrs["isph_jax_version"] = __version__
        for k, v in (attrs or {}).items():
            if v is not None:
                self._f.attrs[k] = _attr(v)
        self._n = 0

    def _append(self, name, value):
        value = np.asarray(value)
        if name not in self._f:
            self._f.create_dataset(
                name, shape=(0,) + value.shape, maxshape=(None,) + value.shape,
                dtype=value.dtype, chunks=(1,) + value.shape,
            )
        ds = self._f[name]
        ds.resize(self._n + 1, axis=0)
        ds[self._n] = value

    def write_frame(self, state: State):
        """Append the state's positions, velocities, Φ/phase and pressure."""
        if self._n == 0:
            self._f["kind"] = np.asarray(state.kind, np.int8)
            self._f["volume"] = np.asarray(state.volume)
        self._append("step", np.int64(state.step))
        self._append("t", np.float64(state.t))
        self._append("x", state.x)
        self._append("v", state.v)
        if state.phi is not None:
            self._append("phi", state.phi)
            self._append("phase", (np.asarray(state.phi) < 0).astype(np.int8))
        if state.p is not None:
            self._append("p", state.p)
        self._n += 1
        self._f.flush()

    def write_history(self, history: dict):
        g = self._f.require_group("history")
        for k, v in history.items():
            if k in g:
                del g[k]
            g[k] = np.asarray(v)
        self._f.flush()

    def close(self):
        if self._f.id.valid:
            self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_trajectory(path) -> dict:
    """Read a trajectory back: a dict of numpy arrays plus ``"attrs"`` and
    ``"history"`` (dicts)."""
    out = {}
    with h5py.File(path, "r") as f:
        out["attrs"] = {k: (v.item() if hasattr(v, "item") else v) for k, v in f.attrs.items()}
        for k, v in f.items():
            if isinstance(v, h5py.Dataset):
                out[k] = v[()]
        out["history"] = {k: v[()] for k, v in f["history"].items()} if "history" in f else {}
    return out
