"""Files that are whole or absent, and HDF5 attributes that prove they are intact:
:func:`atomic_write` (a temporary name, fsync, rename), :func:`seal` /
:func:`check_seal` (a SHA-256 over every attribute), :func:`put` (datasets with the
Fletcher-32 checksum).  Used by the trajectory (:mod:`isph_jax.io`) and the checkpoint."""
from __future__ import annotations

import hashlib
import json
import os

import numpy as np

from .runfolder import OutputError, RunFolderError

__all__ = ["atomic_write", "seal", "check_seal", "put", "plain", "attr_value",
           "TrajectoryError", "SEAL"]

SEAL = "sha256_attrs"


class TrajectoryError(RunFolderError):
    """A trajectory that cannot be read back whole: its index or a frame it lists is
    missing, truncated, corrupted or of another run.  The message names the file."""


def plain(value):
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _attrs_digest(f) -> str:
    items = []

    def add(name, obj):
        items.append([name, sorted([k, plain(v)] for k, v in obj.attrs.items() if k != SEAL)])

    add("/", f)
    f.visititems(add)
    text = json.dumps(items, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def seal(f):
    """Seal every attribute of an open (writable) HDF5 file: a SHA-256 over all of them,
    stored as the root attribute ``sha256_attrs``.  Call after the last attribute."""
    f.attrs[SEAL] = _attrs_digest(f)


def check_seal(f, path) -> None:
    """Raise :class:`TrajectoryError` naming ``path`` if ``f``'s attributes do not match
    their seal (a file without a seal, from an earlier version, is not checked)."""
    if SEAL in f.attrs and plain(f.attrs[SEAL]) != _attrs_digest(f):
        raise TrajectoryError(f"{path}: its attributes do not match their checksum "
                              "(corrupted)")


def put(f, name, value):
    """A dataset with the Fletcher-32 checksum (chunked: scalars are stored as (1,))."""
    f.create_dataset(name, data=np.atleast_1d(np.asarray(value)), fletcher32=True)


def attr_value(value):
    if isinstance(value, (bool, int, float, str, np.number)):
        return value
    return json.dumps(value)


def _fsync_dir(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path, write):
    """Write a file atomically: ``write(tmp_path)`` writes it under a temporary name in
    the same folder, which is then synced to disk and renamed over ``path`` (and the
    folder synced), so ``path`` is always either the old file or the whole new one."""
    path = os.fspath(path)
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        try:
            write(tmp)
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)
        _fsync_dir(os.path.dirname(os.path.abspath(path)))
    except (OutputError, RunFolderError):
        raise
    except OSError as err:
        raise OutputError(f"could not write {path}: {err.strerror or err}") from err
