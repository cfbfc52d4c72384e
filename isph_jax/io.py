"""Trajectories that survive: one HDF5 file per frame, an index, and XDMF for ParaView.

Layout of a run's output folder::

    frames/particles.h5   /kind (N,) int8 (FLUID = 0, WALL = 1), /volume (N,),
                          /connectivity (N, 1) (the Polyvertex topology)
    frames/f0000050.h5    one frame: /x (N, d), /v (N, d), /p (N,), /phi (N,),
                          /phase (N,) int8 (1 where Φ < 0), /surface (N,) int8 (1 on
                          the free surface), /t (1,), /step (1,), and
                          /history/<name> (the per-step observations since the
                          previous frame; the first frame holds step 0's)
    frames/b00000.h5      a full block of the index: virtual datasets that stack its
                          ``BLOCK`` consecutive frames (block k: frames k B to
                          k B + B - 1 in order), laid out as the index's
    trajectory.h5         the index: attributes (configuration, package version,
                          ``complete``), /kind, /volume, and virtual datasets that stack
                          the full blocks, then the frames after them: /x (F, N, d),
                          /v, /p, /phi, /phase, /t (F,), /step (F,),
                          /history/<name> (steps,)
    trajectory.xdmf       the same frames for ParaView, VisIt or meshio: a temporal
                          collection of Polyvertex grids, every field an attribute

Every frame file is written under a temporary name, flushed, synced and renamed, and
the index and the XDMF are rewritten the same way after it (and a block file, when a
block fills): at any moment, a kill included, every file in the folder is complete, and
a reader (this module, h5py, ParaView) can open the run while it is being written, with
no file locking between them.  The blocks bound a frame's write: the index maps
``F / BLOCK`` blocks and fewer than ``BLOCK`` frames, not all F frames
(``benchmarks/RESULTS.md``, "Durable output").  ``read_trajectory`` gives the frames
back stacked.

Integrity: every file is HDF5 with checksummed metadata (``libver="latest"``), every
dataset a frame holds carries HDF5's Fletcher-32 checksum, and every attribute is
sealed by a SHA-256 over all of them (:func:`seal`).  Each frame and the index carry the
run's identity (``run_id``, :func:`isph_jax.runfolder.run_identity`); the index lists
its frames (``frame_steps``).  :func:`read_trajectory` reads the frames the index lists,
each checked, and raises :class:`TrajectoryError` naming the file for one that is
missing, truncated, corrupted or of another run: never zeros.
"""
from __future__ import annotations

import glob
import json
import os
import re
from collections.abc import Mapping

import h5py
import numpy as np

from ._version import __version__
from .files import SEAL, TrajectoryError, atomic_write, attr_value, check_seal, plain, put, seal
from .runfolder import OutputError, RunFolderError
from .state import State
from .xdmf import xdmf_document, xdmf_grid

__all__ = ["TrajectoryWriter", "Frames", "read_trajectory", "atomic_write", "FRAMES",
           "TrajectoryError", "seal", "check_seal", "frame_steps"]

FRAMES = "frames"
BLOCK = 64  # frames per block file of the index
_FRAME_RE = re.compile(r"f(\d{8})\.h5$")
_BLOCK_RE = re.compile(r"b(\d{5})\.h5$")
_FIELDS = ("x", "v", "p", "phi", "phase", "surface")


def frame_steps(out_dir) -> list[int]:
    """The steps of the complete frame files in a run's folder, in order."""
    steps = []
    for p in glob.glob(os.path.join(out_dir, FRAMES, "f*.h5")):
        m = _FRAME_RE.search(os.path.basename(p))
        if m:
            steps.append(int(m.group(1)))
    return sorted(steps)


def _frame_name(step: int) -> str:
    return f"f{step:08d}.h5"


def _block_name(k: int) -> str:
    return f"b{k:05d}.h5"


def _block_files(out_dir) -> list[int]:
    """The numbers of the index's block files in a run's folder."""
    found = (_BLOCK_RE.search(os.path.basename(p))
             for p in glob.glob(os.path.join(out_dir, FRAMES, "b*.h5")))
    return sorted(int(m.group(1)) for m in found if m)


class Frames(Mapping):
    """The frames of a run's folder as a read-only mapping ``step -> frame``: a frame is
    ``{"x", "v", "t", "p", "phi", "surface"}`` (numpy; None for a field the run does not
    have), read from its file when asked, through its checksums and with its identity
    checked (:class:`TrajectoryError` otherwise).  Nothing is held in memory: a run's
    figures read the few frames they draw."""

    def __init__(self, out_dir, steps, *, run_id: str | None = None):
        self.dir, self._steps, self.run_id = os.fspath(out_dir), sorted(steps), run_id

    def __getitem__(self, step):
        if step not in self._steps:
            raise KeyError(step)
        fr = _read_frame(os.path.join(self.dir, FRAMES, _frame_name(step)), self.run_id, step)
        return {"x": fr["x"], "v": fr["v"], "t": float(fr["t"]),
                **{k: fr.get(k) for k in ("p", "phi", "surface")}}

    def __iter__(self):
        return iter(self._steps)

    def __len__(self):
        return len(self._steps)


class TrajectoryWriter:
    """Append frames of a run to ``out_dir`` (see the module docstring; a context
    manager).  ``attrs``: written on the index (the configuration, the scene...);
    ``run_id``: the run's identity, written on the index and every frame.
    ``resume_at``: continue a run whose frames up to that step are kept (later ones,
    written after its last checkpoint, are dropped: the resumed run writes them again);
    every frame on disk must carry ``run_id`` (:class:`~isph_jax.runfolder.RunFolderError`
    otherwise, before anything is removed)."""

    def __init__(self, out_dir, *, attrs: dict | None = None, resume_at: int | None = None,
                 run_id: str | None = None):
        self.dir = os.fspath(out_dir)
        self.run_id = run_id
        try:
            os.makedirs(os.path.join(self.dir, FRAMES), exist_ok=True)
        except OSError as err:
            raise OutputError(f"could not create {os.path.join(self.dir, FRAMES)}: "
                              f"{err.strerror or err}") from err
        self.attrs = {"isph_jax_version": __version__,
                      **({} if run_id is None else {"run_id": run_id}),
                      **{k: attr_value(v) for k, v in (attrs or {}).items() if v is not None}}
        self.frames: dict[int, dict] = {}  # step -> {"t": time, "rows": {name: count}}
        self.meta: dict | None = None  # shapes and dtypes of the frame datasets
        # block -> the steps its file on disk maps (None: a file of an earlier writer,
        # made again, or removed, by the first index write)
        self.blocks: dict[int, tuple | None] = {k: None for k in _block_files(self.dir)}
        self._particles = None  # (kind, volume), copied into every index
        self._grids: dict[int, str] = {}  # step -> its frame's XDMF grid
        if resume_at is None:  # a new run in this folder: no frame of an earlier one stays
            for s in frame_steps(self.dir):
                os.remove(os.path.join(self.dir, FRAMES, _frame_name(s)))
            for name in ("particles.h5",):
                if os.path.exists(os.path.join(self.dir, FRAMES, name)):
                    os.remove(os.path.join(self.dir, FRAMES, name))
        else:
            steps = frame_steps(self.dir)
            for s in steps:  # check them all before removing any
                path = os.path.join(self.dir, FRAMES, _frame_name(s))
                info = self._info_of(path, keep=s <= resume_at)
                if s <= resume_at:
                    self.frames[s] = info
                    if self.meta is None:
                        self.meta = self._meta_of(path)
            for s in steps:
                if s > resume_at:
                    os.remove(os.path.join(self.dir, FRAMES, _frame_name(s)))

    @property
    def index_path(self) -> str:
        return os.path.join(self.dir, "trajectory.h5")

    @property
    def steps(self) -> list[int]:
        return sorted(self.frames)

    def read_frames(self) -> Frames:
        """The frames written so far (those kept on a resume included), read from their
        files when asked (:class:`Frames`)."""
        return Frames(self.dir, self.steps, run_id=self.run_id)

    def _info_of(self, path, *, keep: bool) -> dict:
        """A frame on disk: its identity checked; if ``keep``, its time and history row
        counts (its data is not read: ``read_trajectory`` checks that)."""
        with _open(path) as f:
            try:
                check_seal(f, path)
                if self.run_id is not None and plain(f.attrs.get("run_id")) != self.run_id:
                    raise RunFolderError(
                        f"{path} belongs to run {plain(f.attrs.get('run_id'))}, this run is "
                        f"{self.run_id}: the folder mixes two runs; nothing was removed")
                if not keep:
                    return {}
                return {"t": float(f["t"][0]), "rows": {k: f["history"][k].shape[0]
                                                        for k in f.get("history", {})}}
            except RunFolderError:
                raise
            except (OSError, KeyError, ValueError, IndexError, RuntimeError) as err:
                raise _corrupt(path, err) from None

    @staticmethod
    def _meta_of(path) -> dict:
        meta = {}
        with h5py.File(path, "r") as f:
            for k in (*_FIELDS, "t", "step"):
                if k in f:
                    meta[k] = (f[k].shape, f[k].dtype)
            meta["history"] = {k: f["history"][k].dtype for k in f.get("history", {})}
        return meta

    def write_particles(self, state: State):
        """``frames/particles.h5``: the particles' kind and volume (a resumed run writes it
        again from its state, whatever happened to the file since)."""
        particles = os.path.join(self.dir, FRAMES, "particles.h5")

        def write_particles(tmp):
            with h5py.File(tmp, "w", libver="latest") as f:
                put(f, "kind", np.asarray(state.kind, np.int8))
                put(f, "volume", np.asarray(state.volume))
                # the Polyvertex topology, explicit (some readers want it)
                put(f, "connectivity", np.arange(state.n, dtype=np.int64)[:, None])
                if self.run_id is not None:
                    f.attrs["run_id"] = self.run_id
                seal(f)
        atomic_write(particles, write_particles)
        self._particles = (np.asarray(state.kind, np.int8), np.asarray(state.volume))

    def write_frame(self, state: State, rows: dict | None = None):
        """One frame: the state's fields, and ``rows`` (the per-step observations since
        the previous frame, 1-D arrays), then the index and the XDMF again."""
        step = int(state.step)
        if not os.path.exists(os.path.join(self.dir, FRAMES, "particles.h5")):
            self.write_particles(state)
        fields = {"x": state.x, "v": state.v, "p": state.p, "phi": state.phi}

        def write(tmp):
            with h5py.File(tmp, "w", libver="latest") as f:
                for k, val in fields.items():
                    if val is not None:
                        put(f, k, np.asarray(val))
                if state.phi is not None:
                    put(f, "phase", (np.asarray(state.phi) < 0).astype(np.int8))
                if state.surface is not None:
                    put(f, "surface", np.asarray(state.surface).astype(np.int8))
                put(f, "t", np.asarray([float(state.t)], np.float64))
                put(f, "step", np.asarray([step], np.int64))
                g = f.create_group("history")
                for k, val in (rows or {}).items():
                    put(g, k, np.atleast_1d(np.asarray(val)))
                f.attrs["step"] = step
                if self.run_id is not None:
                    f.attrs["run_id"] = self.run_id
                seal(f)

        path = os.path.join(self.dir, FRAMES, _frame_name(step))
        atomic_write(path, write)
        if self.meta is None:
            self.meta = self._meta_of(path)
        self.frames = {s: v for s, v in self.frames.items() if s < step}
        self._grids = {s: g for s, g in self._grids.items() if s < step}
        self.frames[step] = {"t": float(state.t), "rows": {
            k: int(np.atleast_1d(np.asarray(v)).shape[0]) for k, v in (rows or {}).items()}}
        self._write_index(complete=False)

    def _write_stacks(self, f, sources):
        """The virtual datasets in the open file ``f`` that stack ``sources`` in order:
        ``(file, steps, stacked)``, a frame file (``stacked`` False: one step) or a block
        file (its datasets stacked over its ``steps``), named relative to ``f``."""
        meta = self.meta
        at = np.cumsum([0] + [len(steps) for _, steps, _ in sources])
        for k in (*_FIELDS, "t", "step"):
            if k not in meta:
                continue
            shape, dtype = meta[k]
            one = shape[1:] if k in ("t", "step") else shape
            _stack(f, k, (int(at[-1]), *one), dtype,
                   [((int(i), *(0,) * len(one)), (len(steps), *one), name, k,
                     (len(steps), *one) if stacked else shape)
                    for (name, steps, stacked), i in zip(sources, at)])
        hist = f.create_group("history")
        for k, dtype in meta["history"].items():
            counts = [sum(self.frames[s]["rows"].get(k, 0) for s in steps)
                      for _, steps, _ in sources]
            starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int)
            _stack(hist, k, (sum(counts),), dtype,
                   [((int(i),), (c,), name, f"history/{k}", (c,))
                    for (name, _, _), c, i in zip(sources, counts, starts) if c])

    def _write_block(self, k: int, steps: list[int]):
        """``frames/b<k>.h5``: the virtual datasets of block ``k``'s frames."""
        def write(tmp):
            with h5py.File(tmp, "w", libver="latest") as f:
                if self.run_id is not None:
                    f.attrs["run_id"] = self.run_id
                f.attrs["frame_steps"] = json.dumps(steps)
                self._write_stacks(f, [(_frame_name(s), [s], False) for s in steps])
                seal(f)
        atomic_write(os.path.join(self.dir, FRAMES, _block_name(k)), write)
        self.blocks[k] = tuple(steps)

    def _particle_fields(self):
        if self._particles is None:
            with h5py.File(os.path.join(self.dir, FRAMES, "particles.h5"), "r") as pf:
                self._particles = (pf["kind"][()], pf["volume"][()])
        return self._particles

    def _write_index(self, *, complete: bool):
        """The index: full blocks of ``BLOCK`` frames through their block files (each
        written once, when it fills), the frames after them directly; then the XDMF."""
        steps, meta = self.steps, self.meta
        if meta is None:
            return
        full = len(steps) // BLOCK
        blocks = [steps[k * BLOCK:(k + 1) * BLOCK] for k in range(full)]
        for k, block in enumerate(blocks):  # new blocks, and those a resume changed
            if self.blocks.get(k) != tuple(block):
                self._write_block(k, block)
        for k in [k for k in self.blocks if k >= full]:
            os.remove(os.path.join(self.dir, FRAMES, _block_name(k)))
            del self.blocks[k]
        sources = ([(f"{FRAMES}/{_block_name(k)}", b, True) for k, b in enumerate(blocks)]
                   + [(f"{FRAMES}/{_frame_name(s)}", [s], False) for s in steps[full * BLOCK:]])
        kind, volume = self._particle_fields()

        def write(tmp):
            with h5py.File(tmp, "w", libver="latest") as f:
                for k, v in self.attrs.items():
                    f.attrs[k] = v
                f.attrs["complete"] = bool(complete)
                f.attrs["frames"] = len(steps)
                f.attrs["frame_steps"] = json.dumps(steps)
                put(f, "kind", kind)
                put(f, "volume", volume)
                self._write_stacks(f, sources)
                seal(f)

        atomic_write(self.index_path, write)
        self._grids = {s: self._grids.get(s) or xdmf_grid(
            meta, f"{FRAMES}/{_frame_name(s)}", self.frames[s]["t"], frames=FRAMES)
            for s in steps}
        xdmf = xdmf_document([self._grids[s] for s in steps])

        def write_xdmf(tmp):
            with open(tmp, "w") as f:
                f.write(xdmf)

        atomic_write(os.path.join(self.dir, "trajectory.xdmf"), write_xdmf)

    def close(self, *, complete: bool = False):
        """Finish: the index marks the run complete (or not: stopped, failed)."""
        self._write_index(complete=complete)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close(complete=exc[0] is None)


def _stack(group, name: str, shape, dtype, maps):
    """A virtual dataset ``name`` of ``shape`` in ``group`` (h5py's low-level API:
    about 6x faster than its ``VirtualLayout`` for the index's one mapping per frame and
    field).  ``maps``: ``(start, count, file, dataset, source shape)``, the hyperslab
    ``start``, ``count`` of the virtual dataset filled by the whole source dataset."""
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_layout(h5py.h5d.VIRTUAL)
    space = h5py.h5s.create_simple(tuple(shape))
    for start, count, file, dataset, source in maps:
        space.select_hyperslab(tuple(start), tuple(count))
        dcpl.set_virtual(space, file.encode(), dataset.encode(),
                         h5py.h5s.create_simple(tuple(source)))
    space.select_all()
    h5py.h5d.create(group.id, name.encode(), h5py.h5t.py_create(np.dtype(dtype), logical=1),
                    space, dcpl=dcpl)


def _corrupt(path, err) -> TrajectoryError:
    """The error for a file that cannot be read back whole."""
    text = str(err).splitlines()[0][:160] if str(err) else type(err).__name__
    return TrajectoryError(f"{path}: truncated or corrupted ({text})")


def _open(path):
    """An HDF5 file for reading; :class:`TrajectoryError` naming it if it cannot be."""
    if not os.path.exists(path):
        raise TrajectoryError(f"{path}: missing")
    try:
        return h5py.File(path, "r")
    except OSError as err:
        raise _corrupt(path, err) from None


def _read_frame(path, run_id, step) -> dict:
    """Every dataset of one frame file, read through its checksums, with its identity
    and step checked."""
    with _open(path) as f:
        try:
            check_seal(f, path)
            if run_id is not None and plain(f.attrs.get("run_id")) != run_id:
                raise TrajectoryError(f"{path}: belongs to run {plain(f.attrs.get('run_id'))}, "
                                      f"the index to run {run_id}")
            out = {k: f[k][()] for k in (*_FIELDS, "t", "step") if k in f}
            out["t"], out["step"] = out["t"][0], out["step"][0]
            if step is not None and int(out["step"]) != step:
                raise TrajectoryError(f"{path}: holds step {int(out['step'])}, the index says "
                                      f"{step}")
            out["history"] = {k: v[()] for k, v in f["history"].items()} if "history" in f else {}
        except TrajectoryError:
            raise
        except (OSError, KeyError, ValueError, IndexError, RuntimeError) as err:
            raise _corrupt(path, err) from None
    return out


def read_trajectory(path, *, fields: bool = True) -> dict:
    """Read a run back (its folder or its ``trajectory.h5``): a dict of numpy arrays
    (frames stacked: ``x`` (F, N, d), ``v``, ``p``, ``phi``, ``phase``, ``t`` (F,),
    ``step`` (F,); ``kind``, ``volume`` (N,)) plus ``"attrs"`` and ``"history"`` (dicts).
    Works while the run is still writing, and on a run that was killed: it holds every
    frame the index lists.  Each of them is read from its own file, through its
    checksums, with its identity checked: a missing, truncated, corrupted or foreign
    one raises :class:`TrajectoryError` naming the file.  ``fields=False``: the same
    checks, frame by frame, but only ``t``, ``step``, the history, ``kind`` and
    ``volume`` are kept (a run's size in memory is one frame, not F)."""
    path = os.fspath(path)
    index = os.path.join(path, "trajectory.h5") if os.path.isdir(path) else path
    folder = os.path.dirname(os.path.abspath(index))
    out = {}
    with _open(index) as f:
        try:
            check_seal(f, index)
            out["attrs"] = {k: (v.item() if hasattr(v, "item") else v) for k, v in f.attrs.items()
                            if k != SEAL}
            if "frame_steps" not in f.attrs:  # written before 0.2.1: its virtual datasets
                for k, v in f.items():
                    if isinstance(v, h5py.Dataset):
                        out[k] = v[()]
                out["history"] = ({k: v[()] for k, v in f["history"].items()}
                                  if "history" in f else {})
                return out
            steps = json.loads(f.attrs["frame_steps"])
            for k in ("kind", "volume"):
                out[k] = f[k][()]
        except TrajectoryError:
            raise
        except (OSError, KeyError, ValueError, RuntimeError) as err:
            raise _corrupt(index, err) from None
    run_id = out["attrs"].get("run_id")
    kept = (*_FIELDS, "t", "step") if fields else ("t", "step")
    stacks: dict = {}
    rows: dict = {}
    for s in steps:
        fr = _read_frame(os.path.join(folder, FRAMES, _frame_name(s)), run_id, s)
        if not stacks:  # the first frame's fields and observations are the run's
            stacks = {k: [] for k in kept if k in fr}
            rows = {k: [] for k in fr["history"]}
        for k, v in stacks.items():
            v.append(fr[k])
        for k, v in rows.items():
            if k in fr["history"]:
                v.append(fr["history"][k])
    out.update({k: np.stack(v) for k, v in stacks.items()})
    out["history"] = {k: np.concatenate(v) for k, v in rows.items()}
    return out
