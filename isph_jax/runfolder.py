"""One run per folder: the output folder's checks, its run identity and its lock.

A run folder belongs to one run.  Its *identity* (:func:`run_identity`: a hash of the
resolved configuration, the particle count and the package version) is written into
the index, every frame and the checkpoint; ``resume`` refuses files of another
identity.  While a run writes, ``run.lock`` (the owner's pid, host and start time) is
held; a second run into the folder is refused, and a lock left by a killed run is
detected (its pid is gone) and reported.  :func:`check_out` refuses output paths that
are not a run's own folder (empty, ``/``, the current directory or one above it, a
file); :func:`prepare` refuses a folder that holds another run unless ``overwrite``,
which removes that run's files first.  Every refusal is a :class:`RunFolderError`
naming the folder (a :class:`~isph_jax.params.ParameterError`: the command line exits
with 2).  See the README's "Outputs" for what is guaranteed.
"""
from __future__ import annotations

import glob
import hashlib
import json
import logging
import os
import re
import shutil
import socket
import time

from ._version import __version__
from .params import ParameterError

__all__ = ["check_free", "check_resumable", "CheckpointError", "RunFolderError", "OutputError", "check_out", "run_identity", "RunLock", "prepare",
           "remove_temp_files", "LOCK", "RUN_FILES"]

log = logging.getLogger("isph_jax")
LOCK = "run.lock"
# what a run writes at the top of its folder (figures: the *.png / *.gif / *.mp4 there)
RUN_FILES = ("trajectory.h5", "trajectory.xdmf", "checkpoint.h5", "metrics.json",
             "failure.json", "config.toml")
_FIGURES = ("*.png", "*.gif", "*.mp4")
_TEMP = re.compile(r"\.tmp\d+$")


class RunFolderError(ParameterError):
    """A run folder that cannot be used as asked: another run's files, a lock held by a
    live run, a missing, truncated or corrupted frame.  The message names the file."""


class CheckpointError(ParameterError):
    """A checkpoint that cannot be used: missing, truncated, corrupted, or from an
    incompatible version.  The message names the file and what is wrong."""


CHECKPOINT = "checkpoint.h5"
INDEX = "trajectory.h5"


def check_resumable(out) -> None:
    """Refuse (:class:`CheckpointError`) a folder that holds no run to resume: not a
    folder, or neither a checkpoint nor a trajectory in it (the rest is checked by
    :func:`isph_jax.resume` with the files read)."""
    path = os.path.join(out, CHECKPOINT)
    if not os.path.isdir(out):
        raise CheckpointError(f"checkpoint: no checkpoint at {path} ({out} is not a folder: "
                              "no run to resume)")
    if not os.path.exists(path) and not os.path.exists(os.path.join(out, INDEX)):
        raise CheckpointError(f"checkpoint: no checkpoint at {path} (no run in {out})")


class OutputError(RuntimeError):
    """Writing the run's output failed (a full disk, a folder made read-only): the run
    stops; the message names the file and the system's reason."""


def check_out(out) -> str:
    """``out`` as a path, refused (:class:`RunFolderError`, naming ``out``) where it is
    empty, the file-system root, the current directory or a folder above it, or an
    existing file."""
    if out is None or not isinstance(out, (str, os.PathLike)):
        raise RunFolderError(f"out: must be a folder path, got {out!r}")
    path = os.fspath(out)
    if not path.strip():
        raise RunFolderError("out: must be a folder path, got '' (an empty path would write "
                             "into the current directory)")
    real = os.path.realpath(path)
    cwd = os.path.realpath(os.getcwd())
    if real == os.path.dirname(real):
        raise RunFolderError(f"out: {path!r} is the file-system root; give a folder of its own")
    if real == cwd or cwd.startswith(real.rstrip(os.sep) + os.sep):
        raise RunFolderError(f"out: {path!r} is the current directory or a folder above it; "
                             "give a folder of the run's own (e.g. runs/NAME)")
    if os.path.exists(path) and not os.path.isdir(path):
        raise RunFolderError(f"out: {path} exists and is not a folder")
    return path


def run_identity(config: dict, n_particles: int) -> str:
    """The run's identity: 16 hex digits of the SHA-256 of the resolved configuration
    (JSON, keys sorted), the particle count and the package version."""
    text = json.dumps({"config": config, "n_particles": int(n_particles),
                       "version": __version__}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _proc_start(pid: int) -> str | None:
    """The start time of a process in clock ticks since boot (Linux), or None."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _alive(pid: int, start: str | None) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    now = _proc_start(pid)
    return start is None or now is None or now == start  # a reused pid is another process


class RunLock:
    """The folder's exclusive lock (a context manager): ``run.lock`` created with
    ``O_EXCL``, holding ``{"pid", "host", "proc_start", "started"}``.  A lock whose pid is
    gone on this host is stale: it is reported (``stale``: its content) and taken over.
    A lock of a live process, or of another host, is refused."""

    def __init__(self, out):
        self.dir = os.fspath(out)
        self.path = os.path.join(self.dir, LOCK)
        self.stale: dict | None = None
        self.held = False

    def _owner(self) -> dict | None:
        try:
            with open(self.path) as f:
                return json.load(f)
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            return {}

    def acquire(self):
        try:
            os.makedirs(self.dir, exist_ok=True)
            return self._acquire()
        except OSError as err:  # a read-only or missing parent, a full disk
            raise RunFolderError(f"out: cannot write into {self.dir}: "
                                 f"{err.strerror or err}") from None

    def _acquire(self):
        me = {"pid": os.getpid(), "host": socket.gethostname(),
              "proc_start": _proc_start(os.getpid()),
              "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        for attempt in (0, 1):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                owner = self._owner()
                if owner is None:
                    continue  # it went away: try again
                if attempt or not self._is_stale(owner):
                    who = (f"pid {owner.get('pid')} on host {owner.get('host')}, started "
                           f"{owner.get('started')}") if owner else "an unreadable lock"
                    raise RunFolderError(
                        f"out: {self.dir} is in use by another run ({who}); wait for it, "
                        f"choose another folder, or delete {self.path} if no run is going on")
                self.stale = owner
                log.warning("%s: a lock left by a run that was killed (pid %s on %s, started "
                            "%s); taken over", self.path, owner.get("pid"), owner.get("host"),
                            owner.get("started"))
                try:
                    os.remove(self.path)
                except FileNotFoundError:
                    pass
                continue
            with os.fdopen(fd, "w") as f:
                json.dump(me, f)
            self.held = True
            return self
        raise RunFolderError(f"out: {self.dir} is in use by another run (its lock {self.path} "
                             "was taken while this one started)")

    def _is_stale(self, owner: dict) -> bool:
        if not owner:  # unreadable: a kill while it was being written (it is tiny)
            return True
        if owner.get("host") != socket.gethostname():
            return False
        pid = owner.get("pid")
        return not isinstance(pid, int) or not _alive(pid, owner.get("proc_start"))

    def release(self):
        if self.held:
            self.held = False
            owner = self._owner()
            if owner and owner.get("pid") == os.getpid():
                os.remove(self.path)

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def remove_temp_files(out) -> list[str]:
    """Remove the temporary files (``NAME.tmpPID``) that killed writers left in the
    folder and its ``frames/``; returns their paths.  Call with the lock held."""
    gone = []
    for d in (out, os.path.join(out, "frames")):
        if not os.path.isdir(d):
            continue
        for name in os.listdir(d):
            if _TEMP.search(name):
                os.remove(os.path.join(d, name))
                gone.append(os.path.join(d, name))
    if gone:
        log.info("removed %d temporary file(s) left by a killed writer in %s", len(gone), out)
    return gone


def _run_entries(out) -> list[str]:
    """The entries of ``out`` that a run writes (other files are the user's)."""
    names = [n for n in RUN_FILES if os.path.exists(os.path.join(out, n))]
    if os.path.isdir(os.path.join(out, "frames")):
        names.append("frames")
    names += sorted(os.path.basename(p) for g in _FIGURES for p in glob.glob(os.path.join(out, g)))
    return names


def check_free(out, *, overwrite: bool) -> list:
    """Refuse (:class:`RunFolderError`) a folder :func:`prepare` would refuse, changing
    nothing; returns the previous run's entries that ``overwrite`` would remove (empty
    for a new or empty folder)."""
    if not os.path.isdir(out):
        return []
    entries = [n for n in os.listdir(out) if n != LOCK and not _TEMP.search(n)]
    if not entries:
        return []
    ours = _run_entries(out)
    if not ours:
        raise RunFolderError(f"out: {out} is not empty ({len(entries)} entries, no isph-jax "
                             "run among them); give a new or empty folder")
    if not overwrite:
        raise RunFolderError(f"out: {out} already holds a run ({', '.join(ours[:4])}"
                             f"{' ...' if len(ours) > 4 else ''}): `isph-jax resume {out}` "
                             "continues it, --overwrite (overwrite=True) replaces it")
    return ours


def prepare(out, *, overwrite: bool):
    """Make ``out`` ready for a new run (call with the lock held): an empty or new folder
    is used as it is; one holding a run is refused unless ``overwrite``, which removes
    that run's files (its frames, index, checkpoint, reports and figures); a non-empty
    folder that holds no run is refused either way (its files are not a run's to
    delete)."""
    for name in check_free(out, overwrite=overwrite):
        path = os.path.join(out, name)
        if os.path.isdir(path):
            shutil.rmtree(path)
        else:
            os.remove(path)
    log.info("%s: the previous run's files removed (overwrite)", out)
