"""One run per folder, nothing lost, nothing mixed: each probe of a hostile user (foreign
checkpoints, bad --out, missing or flipped frames, concurrent runs, overwrites, signals
at start-up and shutdown, contradictory settings, code named by data) is refused with
one line or gives the uninterrupted run's result; never silent wrong data.  Runs are
tgv / tg-transport at nx = 16 / 8 with a few steps."""
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

import isph_jax as ij
from isph_jax import cli
from isph_jax.io import TrajectoryError, TrajectoryWriter, frame_steps, read_trajectory
from isph_jax.runfolder import LOCK, RunFolderError, RunLock, run_identity

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..",
                                "benchmarks"))
from common import sigterm_after_frame  # noqa: E402  (shared with fault_injection.py)

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

A = dict(nx=16, t_end=0.5, save_every=4)  # tgv: 64 steps
B = dict(nx=20, t_end=0.5, save_every=4)
TIMING = ("wall_s", "compile_s", "ms_per_step", "figures", "config")


def _interrupted(out, prm, *, stop_at, every=None, scene="tgv"):
    """A run of ``scene`` stopped by a real SIGTERM after frame ``stop_at``."""
    with sigterm_after_frame(stop_at), pytest.raises(ij.RunInterrupted):
        ij.run_scene(scene, out=out, figures=False, checkpoint_every=every, **prm)


def _same(a, b):
    ta, tb = read_trajectory(a), read_trajectory(b)
    for k in ("x", "v", "p", "phi", "step", "t"):
        if k in ta:
            np.testing.assert_array_equal(ta[k], tb[k], err_msg=k)
    for k in ta["history"]:
        np.testing.assert_array_equal(ta["history"][k], tb["history"][k], err_msg=k)
    assert ta["attrs"]["complete"] and tb["attrs"]["complete"]
    ma, mb = (json.load(open(os.path.join(d, "metrics.json"))) for d in (a, b))
    assert {k: v for k, v in ma.items() if k not in TIMING} == \
        {k: v for k, v in mb.items() if k not in TIMING}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A: tgv nx = 16 complete, checkpoints every 8 steps; B: nx = 20 stopped at step 12."""
    root = tmp_path_factory.mktemp("runs")
    ij.run_scene("tgv", out=root / "A", figures=False, checkpoint_every=8, **A)
    _interrupted(root / "B", B, stop_at=12)
    return root


def _copy(src, dst):
    shutil.copytree(src, dst)
    return dst


# --- 1. resume refuses another run's checkpoint; frames are never deleted ----------------

def test_resume_refuses_a_foreign_checkpoint_and_keeps_the_frames(runs, tmp_path, capsys):
    b = _copy(runs / "B", tmp_path / "B")
    before = frame_steps(b)
    shutil.copy(runs / "A" / "checkpoint.h5", b / "checkpoint.h5")  # A's leftover
    rc = cli.main(["resume", str(b), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    ida = h5py.File(runs / "A" / "checkpoint.h5")["/"].attrs["run_id"]
    idb = read_trajectory(b)["attrs"]["run_id"]
    assert ida != idb and ida in err and idb in err and "nx = 16" in err and "nx = 20" in err
    assert frame_steps(b) == before and not read_trajectory(b)["attrs"]["complete"]


def test_identity_is_in_the_index_every_frame_and_the_checkpoint(runs):
    a = runs / "A"
    rid = read_trajectory(a)["attrs"]["run_id"]
    cfg = json.loads(read_trajectory(a)["attrs"]["config"])
    assert rid == run_identity(cfg, 256)
    for s in frame_steps(a):
        with h5py.File(a / "frames" / f"f{s:08d}.h5") as f:
            assert f.attrs["run_id"] == rid and f["x"].fletcher32
    with h5py.File(a / "checkpoint.h5") as f:
        assert f.attrs["run_id"] == rid


# --- 2. --out validated -------------------------------------------------------------------

@pytest.mark.parametrize("out", ["", "/", ".", ".."])
def test_out_that_is_not_a_run_folder_is_refused(out, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "frames").mkdir()
    (tmp_path / "frames" / "f00000000.h5").write_bytes(b"a user's file")
    rc = cli.main(["run", "tgv", "--set", "nx=16", "--out", out])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("isph-jax: error: out:") and len(err.splitlines()) == 1
    assert sorted(os.listdir(tmp_path)) == ["frames"]
    assert (tmp_path / "frames" / "f00000000.h5").read_bytes() == b"a user's file"
    assert not os.path.exists("/error.png") or os.path.getmtime("/error.png") < time.time() - 60


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    assert cli.main(["run", "tgv", "--out", str(tmp_path / "f")]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err


# --- 3. a missing, truncated or flipped frame is an error naming the file -----------------

def test_missing_frame_is_an_error_never_zeros(runs, tmp_path, capsys):
    a = _copy(runs / "A", tmp_path / "A")
    os.remove(a / "frames" / "f00000020.h5")
    with pytest.raises(TrajectoryError, match="f00000020.h5: missing"):
        read_trajectory(a)
    b = _copy(runs / "B", tmp_path / "B")
    os.remove(b / "frames" / "f00000004.h5")
    assert cli.main(["resume", str(b), "--quiet"]) == 2
    assert "f00000004.h5: missing" in capsys.readouterr().err
    shutil.rmtree(b / "frames")
    assert cli.main(["resume", str(b), "--quiet"]) == 2
    assert "missing" in capsys.readouterr().err


def test_truncated_frame_names_the_file(runs, tmp_path):
    a = _copy(runs / "A", tmp_path / "A")
    p = a / "frames" / "f00000008.h5"
    p.write_bytes(p.read_bytes()[:1000])
    with pytest.raises(TrajectoryError, match="f00000008.h5: truncated or corrupted"):
        read_trajectory(a)


def _flip(path, offset, bit=0):
    raw = bytearray(path.read_bytes())
    raw[offset] ^= 1 << bit
    path.write_bytes(bytes(raw))


def test_a_flipped_bit_in_frame_data_is_detected(runs, tmp_path):
    a = _copy(runs / "A", tmp_path / "A")
    p = a / "frames" / "f00000008.h5"
    with h5py.File(p) as f:
        offset = f["x"].id.get_chunk_info(0).byte_offset
    _flip(p, offset + 7, 6)  # the exponent of the first number: 1e308-scale
    with pytest.raises(TrajectoryError, match="f00000008.h5: truncated or corrupted"):
        read_trajectory(a)


# --- 4. one run at a time in a folder -----------------------------------------------------

def test_a_live_lock_refuses_a_second_run_and_a_stale_one_is_taken_over(runs, tmp_path,
                                                                        logs):
    d = tmp_path / "d"
    with RunLock(d):  # held by this (live) process
        with pytest.raises(RunFolderError, match="in use by another run .*pid "
                           f"{os.getpid()}"):
            ij.run_scene("tgv", out=d, figures=False, **A)
    assert not (d / LOCK).exists()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (d / LOCK).write_text(json.dumps({"pid": dead.pid, "host": os.uname().nodename,
                                      "proc_start": "1", "started": "then"}))
    b = _copy(runs / "B", tmp_path / "B")
    shutil.copy(d / LOCK, b / LOCK)
    with RunLock(b) as lock:
        assert lock.stale["pid"] == dead.pid
    assert any("killed" in m for m in logs) and not (b / LOCK).exists()


# --- 5. checksums cover the checkpoint's configuration ------------------------------------

def test_a_flipped_bit_in_the_checkpoint_config_is_refused(runs, tmp_path, capsys):
    b = _copy(runs / "B", tmp_path / "B")
    raw = bytearray((b / "checkpoint.h5").read_bytes())
    at = raw.find(b'"re": 100.0')
    assert at > 0
    raw[at + 7] ^= 0x08  # '1' -> '9': re = 900
    (b / "checkpoint.h5").write_bytes(bytes(raw))
    assert cli.main(["resume", str(b), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "checkpoint.h5" in err and "corrupted" in err
    assert not os.path.exists(b / "metrics.json") or \
        json.load(open(b / "metrics.json"))["status"] == "interrupted"


# --- 6. overwrite, complete runs, the checkpoint interval, temp files ---------------------

def test_run_into_a_run_folder_is_refused_unless_overwrite(runs, tmp_path, capsys):
    a = _copy(runs / "A", tmp_path / "A")
    before = sorted(os.listdir(a))
    assert cli.main(["run", "tgv", "--set", "nx=20", "--set", "t_end=0.05", "--quiet",
                     "--out", str(a)]) == 2
    assert "already holds a run" in capsys.readouterr().err and sorted(os.listdir(a)) == before
    (a / "notes.txt").write_text("mine")
    ij.run_scene("tgv", out=a, figures=False, overwrite=True, nx=16, t_end=0.05)
    assert not (a / "checkpoint.h5").exists() and (a / "notes.txt").read_text() == "mine"
    assert read_trajectory(a)["attrs"]["complete"]
    user = tmp_path / "user"
    user.mkdir()
    (user / "data.csv").write_text("1,2")
    with pytest.raises(RunFolderError, match="no isph-jax run among them"):
        ij.run_scene("tgv", out=user, figures=False, overwrite=True, nx=16, t_end=0.05)


@pytest.mark.slow  # about 40 s: two compilations and the figures
def test_a_resumed_free_surface_run_draws_its_pressure_figure_from_every_frame(tmp_path):
    """The figures of a resumed run read the frames before the resume from their files,
    with every field a frame holds (the elliptical drop's pressure snapshots need ``p``,
    ``t`` and ``surface`` of frames written before the stop; they were kept in memory,
    and a resumed run held only ``x``, ``v``, ``phi`` of them)."""
    prm = dict(nx=8, save_every=8)  # 49 steps, frames at 0, 8, ..., 48, 49
    run = tmp_path / "run"
    _interrupted(run, prm, stop_at=16, every=8, scene="elliptical-drop")
    _, m = ij.resume(run)
    assert m["status"] == "ok" and "snapshots.png" in m["figures"], m.get("figures")
    assert (run / "snapshots.png").stat().st_size > 0


def test_resume_of_a_complete_run_does_nothing(runs, tmp_path, capsys):
    a = _copy(runs / "A", tmp_path / "A")
    stamp = {p: os.path.getmtime(a / "frames" / p) for p in os.listdir(a / "frames")}
    assert cli.main(["resume", str(a)]) == 0
    assert "complete" in capsys.readouterr().err
    assert stamp == {p: os.path.getmtime(a / "frames" / p) for p in os.listdir(a / "frames")}


@pytest.mark.slow  # about 20 s in the fast tier
def test_resume_keeps_the_interval_and_cleans_temp_files(tmp_path):
    ref, run = tmp_path / "ref", tmp_path / "run"
    ij.run_scene("tgv", out=ref, figures=False, **A)
    _interrupted(run, A, stop_at=16, every=8)  # a checkpoint at 16 (every 8)
    (run / "frames" / "f00000020.h5.tmp999999").write_bytes(b"half a frame")
    (run / "checkpoint.h5.tmp999998").write_bytes(b"half a checkpoint")
    real = TrajectoryWriter.write_frame
    seen = []

    def write_frame(self, state, rows=None):
        real(self, state, rows)
        if int(state.step) in (24, 40):
            with h5py.File(run / "checkpoint.h5") as f:
                seen.append(int(f.attrs["step"]))
        if int(state.step) == 40:
            os.kill(os.getpid(), signal.SIGTERM)

    TrajectoryWriter.write_frame = write_frame
    try:
        with pytest.raises(ij.RunInterrupted):
            ij.resume(run, figures=False)  # no checkpoint_every: the run's own (8)
    finally:
        TrajectoryWriter.write_frame = real
    assert seen == [16, 32]  # 24: the checkpoint of 24 follows its frame; 32 at 40
    assert not [p for p in os.listdir(run) + os.listdir(run / "frames") if ".tmp" in p]
    ij.resume(run, figures=False)
    _same(ref, run)


# --- 7. one line and a documented exit code -----------------------------------------------

def test_config_that_is_a_folder_or_names_a_number(tmp_path, capsys):
    assert cli.main(["run", "--config", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "--config: " in capsys.readouterr().err
    (tmp_path / "c.toml").write_text("scene = 5\n")
    assert cli.main(["run", "--config", str(tmp_path / "c.toml"), "--out",
                     str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("isph-jax: error: scene: must be a string") and "Traceback" not in err


def _cli(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "isph_jax.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def test_scenes_into_a_closed_pipe_exits_quietly():
    r = subprocess.run(f"{sys.executable} -m isph_jax.cli scenes | head -1", shell=True,
                       capture_output=True, text=True, timeout=120)
    assert r.stdout.strip() and r.stderr == "", r.stderr


@pytest.mark.parametrize("sig, rc", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_start_up_is_one_line(sig, rc, tmp_path):
    p = _cli("run", "tgv", "--set", "nx=16", "--quiet", "--out", str(tmp_path / "o"))
    time.sleep(1.0)  # importing JAX, building
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == rc, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_a_second_sigint_during_shutdown_is_one_line(tmp_path):
    out = tmp_path / "o"
    p = _cli("run", "tg-transport", "--set", "nx=30", "--set", "steps=600", "--set",
             "dt=0.003", "--set", "save_every=20", "--checkpoint-every", "40", "--quiet",
             "--no-figures", "--out", str(out))
    while p.poll() is None and len(frame_steps(out)) < 3:
        time.sleep(0.01)
    p.send_signal(signal.SIGINT)
    time.sleep(0.02)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 130 and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    # what was written is whole (the index is rewritten just after each frame file, so
    # with three frame files on disk it lists at least two)
    assert read_trajectory(out)["x"].shape[0] >= 2


def test_a_write_that_fails_mid_run_stops_with_one_line(tmp_path, capsys, monkeypatch):
    import isph_jax.io as io

    real, calls = os.replace, []

    def replace(src, dst):  # the disk refuses from the 7th file on (config.toml, the
        calls.append(dst)  # particles, frame 0, the index, the XDMF, frame 2 pass)
        if len(calls) > 6:
            raise PermissionError(13, "Permission denied")
        return real(src, dst)

    monkeypatch.setattr(io.os, "replace", replace)
    out = tmp_path / "o"
    rc = cli.main(["run", "tgv", "--set", "nx=16", "--set", "t_end=0.1", "--set", "save_every=2",
                   "--quiet", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and len(err.splitlines()) == 1 and "Permission denied" in err, err
    monkeypatch.undo()
    assert not (out / LOCK).exists()
    tr = read_trajectory(out)  # the frames written before it are whole
    assert len(tr["step"]) >= 1 and not tr["attrs"]["complete"]


def test_animate_without_a_run_or_ffmpeg_is_one_line(runs, tmp_path, capsys, monkeypatch):
    assert cli.main(["animate", str(tmp_path / "nowhere")]) == 2
    assert "not a run's folder" in capsys.readouterr().err
    from matplotlib.animation import FFMpegWriter

    monkeypatch.setattr(FFMpegWriter, "isAvailable", classmethod(lambda cls: False))
    assert cli.main(["animate", str(runs / "A"), "--field", "speed", "--out",
                     str(tmp_path / "m.mp4")]) == 2
    assert "needs ffmpeg" in capsys.readouterr().err


# --- 8. contradictions warned or refused --------------------------------------------------

@pytest.fixture
def logs():
    """The package's log records (its logger does not propagate once the CLI set it up)."""
    records = []
    handler = logging.Handler(logging.INFO)
    handler.emit = lambda r: records.append(r.getMessage())
    log = logging.getLogger("isph_jax")
    log.addHandler(handler)
    old = log.level
    log.setLevel(logging.INFO)
    yield records
    log.removeHandler(handler)
    log.setLevel(old)


def test_a_setting_of_an_option_that_is_off_is_warned_and_not_recorded(logs):
    _, config = ij.api.resolve_case("tgv", {"nx": 16, "shifting": "none", "shift_c": 0.02})
    text = "\n".join(logs)
    assert "shift_c: ignored" in text and "shifting = none" in text
    assert config["shift_c"] is None


def test_duplicate_set_keys_are_refused(tmp_path, capsys):
    assert cli.main(["run", "tgv", "--set", "nx=16", "--set", "nx=18", "--out",
                     str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "nx: given twice" in err and not (tmp_path / "o").exists()


def test_a_time_step_far_beyond_the_stable_one_is_refused_unless_forced(tmp_path, capsys,
                                                                        logs):
    assert cli.main(["run", "tgv", "--set", "nx=16", "--set", "dt=0.5", "--out",
                     str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "dt: 0.5 is" in err and "stable step" in err and "--force" in err
    setup, _ = ij.build_scene("tgv", nx=16, dt=0.5)
    logs.clear()
    ij.api.check_time_step(setup, force=True)  # forced: a warning with the stable value
    ok, _ = ij.build_scene("tgv", nx=16, dt=0.5 * setup.dt_stable)
    ij.api.check_time_step(ok)  # below the stable step: silent
    assert [m for m in logs if "stable step" in m] == [
        f"dt: 0.5 is {0.5 / setup.dt_stable:.3g}x the stable step {setup.dt_stable:.4g} (the "
        "advective, viscous and "
        "capillary limits at cfl = 1): expect large errors or a blow-up"]


# --- 9. code runs only when the user names it ---------------------------------------------

CASE = textwrap.dedent('''
    import isph_jax as ij
    case = ij.Case(name="c", box=ij.Box(lo=(0.0, 0.0), hi=(1.0, 1.0), periodic=True), dx=1 / 8,
                   phases=[ij.Phase()], solver=ij.Prescribed(velocity=lambda x, t: 0 * x + 0.1),
                   numerics=ij.Numerics(dt=0.01), t_end=0.04, save_every=2)
''')


def test_a_case_file_that_changed_is_not_run_from_a_run_folder(tmp_path, capsys):
    path = tmp_path / "c.py"
    path.write_text(CASE)
    out = tmp_path / "o"
    assert cli.main(["run", str(path), "--checkpoint-every", "2", "--quiet", "--no-figures",
                     "--out", str(out)]) == 0
    capsys.readouterr()
    path.write_text(CASE + "\nopen(__file__ + '.ran', 'w').close()\n")
    for cmd in (["run", "--config", str(out / "config.toml"), "--out", str(tmp_path / "o2")],
                ["run", "--config", str(out / "metrics.json"), "--out", str(tmp_path / "o3")]):
        assert cli.main(cmd) == 2
        assert "changed since the run" in capsys.readouterr().err
    assert not os.path.exists(f"{path}.ran")
    assert cli.main(["run", "--config", str(out / "config.toml"), "--trust", "--quiet",
                     "--no-figures", "--out", str(tmp_path / "o4")]) == 0
    assert os.path.exists(f"{path}.ran")


def test_a_module_target_is_checked_before_import(tmp_path, capsys):
    sys.modules.pop("this", None)
    assert cli.main(["run", "this:x", "--out", str(tmp_path / "o")]) == 2
    assert "defines no top-level 'x'" in capsys.readouterr().err
    assert "this" not in sys.modules


# --- a run folder fuzzed: deletions, truncations, bit flips -------------------------------

@pytest.fixture(scope="module")
def stopped(tmp_path_factory):
    """tg-transport nx = 8, 24 steps, checkpoints every 8, stopped at 16; and the run
    uninterrupted."""
    root = tmp_path_factory.mktemp("fuzz")
    prm = dict(nx=8, steps=12, dt=0.01, save_every=4)  # tg-transport: 2 x 12 steps
    ij.run_scene("tg-transport", out=root / "ref", figures=False, **prm)
    _interrupted(root / "run", prm, stop_at=16, every=8, scene="tg-transport")
    return root


MUTATION = st.tuples(st.sampled_from(["delete", "truncate", "flip"]), st.integers(0, 10**6),
                     st.integers(0, 10**9), st.integers(0, 7))


@settings(max_examples=12, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(mutations=st.lists(MUTATION, min_size=1, max_size=2))
def test_a_damaged_run_folder_is_refused_or_resumes_identically(mutations, stopped, tmp_path):
    import uuid

    run = _copy(stopped / "run", tmp_path / uuid.uuid4().hex)
    files = sorted(os.path.relpath(os.path.join(d, f), run) for d, _, fs in os.walk(run)
                   for f in fs)
    for kind, which, where, bit in mutations:
        files = [f for f in files if os.path.exists(run / f)]
        if not files:
            break
        p = run / files[which % len(files)]
        size = p.stat().st_size
        if kind == "delete":
            os.remove(p)
        elif kind == "truncate":
            p.write_bytes(p.read_bytes()[: where % max(size, 1)])
        elif size:
            _flip(p, where % size, bit)
    try:
        ij.resume(run, figures=False)
    except ij.ParameterError as err:  # a clean refusal: it names a file of the folder
        assert str(run) in str(err) or "checkpoint" in str(err), err
        return
    _same(stopped / "ref", run)
