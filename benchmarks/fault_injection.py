"""Fault injection on run folders: kills, deletions, truncations, bit flips, foreign
files and concurrent starts, each outcome counted as identical / clean refusal / other.

    python benchmarks/fault_injection.py [--quick] [--seed 0]

The run is ``tg-transport`` at nx = 12, 48 steps, a frame every 4 and a checkpoint every
8 (``--quick``: nx = 8).  The reference is the same run uninterrupted.

- **damage** (in-process): a run stopped by SIGTERM at step 24 is copied, one file of it
  (every file, in turn) is deleted, truncated (at a random length) or has one random
  bit flipped (``--flips`` per file), then ``resume``; and a complete run is damaged the
  same way, then ``read_trajectory``.  *identical*: the resumed run (or the data read)
  equals the reference exactly; *refused*: a ``ParameterError`` (one line naming the
  file); *other*: anything else (an exception of another kind, or different data).
- **foreign**: a checkpoint of another run (nx + 4) copied into the stopped run; a run
  into a folder that holds one.  Refused is the expected outcome.
- **kills** (``isph-jax`` processes): SIGKILL at a random moment (``--kills``), then
  ``resume`` until it ends; identical expected.
- **concurrent**: two ``isph-jax run`` into one new folder at once: one runs, the other
  is refused; the folder must equal the reference.

Writes ``benchmarks/results/fault_injection.json``; *other* must be 0.
"""
from __future__ import annotations

import contextlib
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

from common import cli, sigterm_after_frame, write_json

import isph_jax as ij  # noqa: E402
from isph_jax.io import frame_steps, read_trajectory  # noqa: E402
from isph_jax.params import ParameterError  # noqa: E402

SCENE = "tg-transport"


def _equal(a: dict, b: dict) -> bool:
    keys = ("x", "v", "p", "phi", "step", "t")
    if any((k in a) != (k in b) or (k in a and not np.array_equal(a[k], b[k])) for k in keys):
        return False
    return sorted(a["history"]) == sorted(b["history"]) and all(
        np.array_equal(a["history"][k], b["history"][k]) for k in a["history"])


def _stopped(out, prm, every, stop_at):
    with sigterm_after_frame(stop_at), contextlib.suppress(ij.RunInterrupted):
        ij.run_scene(SCENE, out=out, figures=False, checkpoint_every=every, **prm)


def _damage(path, kind, rng):
    size = os.path.getsize(path)
    if kind == "delete":
        os.remove(path)
    elif kind == "truncate":
        with open(path, "r+b") as f:
            f.truncate(rng.randrange(max(size, 1)))
    else:
        raw = bytearray(open(path, "rb").read())
        if raw:
            at = rng.randrange(len(raw))
            raw[at] ^= 1 << rng.randrange(8)
            open(path, "wb").write(bytes(raw))


def _outcome(action, ref) -> tuple[str, str]:
    try:
        got = action()
    except ParameterError as err:
        return "refused", str(err).splitlines()[0][:160]
    except Exception as err:  # noqa: BLE001 - counted: this is what must not happen
        return "other", f"{type(err).__name__}: {err}"[:200]
    return ("identical", "") if _equal(got, ref) else ("other", "different data")


def damage_matrix(root, prm, every, flips, rng):
    ref_dir, stop_dir = os.path.join(root, "ref"), os.path.join(root, "stopped")
    ij.run_scene(SCENE, out=ref_dir, figures=False, checkpoint_every=every, **prm)
    _stopped(stop_dir, prm, every, stop_at=24)
    ref = read_trajectory(ref_dir)
    rows = []
    for base, what in ((stop_dir, "resume"), (ref_dir, "read")):
        files = sorted(os.path.relpath(os.path.join(d, f), base)
                       for d, _, fs in os.walk(base) for f in fs)
        for name in files:
            for kind in ["delete", "truncate"] + ["flip"] * flips:
                work = os.path.join(root, "work")
                shutil.rmtree(work, ignore_errors=True)
                shutil.copytree(base, work)
                _damage(os.path.join(work, name), kind, rng)

                def act():
                    if what == "resume":
                        ij.resume(work, figures=False)
                    return read_trajectory(work)

                outcome, detail = _outcome(act, ref)
                rows.append({"on": what, "file": name, "damage": kind, "outcome": outcome,
                             "detail": detail})
                print(rows[-1], flush=True)
    return rows, ref


def foreign(root, prm, every, ref):
    rows = []
    other = os.path.join(root, "other")
    ij.run_scene(SCENE, out=other, figures=False, checkpoint_every=every,
                 **{**prm, "nx": prm["nx"] + 4})
    work = os.path.join(root, "work")
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(os.path.join(root, "stopped"), work)
    shutil.copy(os.path.join(other, "checkpoint.h5"), os.path.join(work, "checkpoint.h5"))
    before = frame_steps(work)
    outcome, detail = _outcome(lambda: (ij.resume(work, figures=False), read_trajectory(work))[1],
                               ref)
    rows.append({"on": "resume", "file": "checkpoint.h5", "damage": "another run's",
                 "outcome": outcome, "detail": detail, "frames_kept": frame_steps(work) == before})
    outcome, detail = _outcome(lambda: (ij.run_scene(SCENE, out=other, figures=False, **prm),
                                        read_trajectory(other))[1], ref)
    rows.append({"on": "run", "file": "(folder)", "damage": "holds another run",
                 "outcome": outcome, "detail": detail})
    for r in rows:
        print(r, flush=True)
    return rows


def _cli(args):
    return subprocess.Popen([sys.executable, "-m", "isph_jax.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def kills(root, prm, every, n, rng, ref):
    sets = [x for k, v in prm.items() for x in ("--set", f"{k}={v}")]
    run = os.path.join(root, "killed")
    first = ["run", SCENE, *sets, "--checkpoint-every", str(every), "--quiet", "--no-figures",
             "--out", run]
    rows, cmd = [], list(first)
    for i in range(n):
        p = _cli(cmd)
        target = rng.randint(1, 12)
        while p.poll() is None and len(frame_steps(run)) < target:
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.05))
        if p.poll() is None:
            p.send_signal(signal.SIGKILL)
        p.communicate()
        cmd = ["resume", run, "--quiet", "--no-figures"] if os.path.exists(
            os.path.join(run, "checkpoint.h5")) else first + ["--overwrite"]
    p = _cli(cmd)
    _, err = p.communicate(timeout=900)
    if p.returncode != 0:
        outcome, detail = "other", err.strip()[-200:]
    else:
        outcome, detail = _outcome(lambda: read_trajectory(run), ref)
    rows.append({"on": "run/resume", "file": "(process)", "damage": f"{n} SIGKILLs",
                 "outcome": outcome, "detail": detail})
    print(rows[-1], flush=True)
    return rows


def concurrent(root, prm, ref):
    sets = [x for k, v in prm.items() for x in ("--set", f"{k}={v}")]
    run = os.path.join(root, "both")
    ps = [_cli(["run", SCENE, *sets, "--quiet", "--no-figures", "--out", run]) for _ in range(2)]
    codes = sorted(p.wait(timeout=900) for p in ps)
    errs = [p.stderr.read() for p in ps]
    if codes == [0, 2]:
        outcome, detail = _outcome(lambda: read_trajectory(run), ref)
        refusal = [ln for e in errs for ln in e.splitlines() if ln.startswith("isph-jax: error")]
        detail = detail or (refusal[0][:160] if refusal else "")
    else:
        outcome, detail = "other", f"exit codes {codes}"
    row = {"on": "run", "file": "(folder)", "damage": "two runs at once", "outcome": outcome,
           "detail": detail}
    print(row, flush=True)
    return [row]


def run(a):
    prm = dict(nx=8 if a.quick else 12, steps=24, dt=0.005, save_every=4)  # 2 x 24 steps
    every, rng = 8, random.Random(a.seed)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as root:
        rows, ref = damage_matrix(root, prm, every, a.flips, rng)
        rows += foreign(root, prm, every, ref)
        rows += kills(root, prm, every, a.kills, rng, ref)
        rows += concurrent(root, prm, ref)
    counts = {k: sum(r["outcome"] == k for r in rows) for k in ("identical", "refused", "other")}
    print(counts, flush=True)
    write_json("fault_injection.json", {"scene": SCENE, **prm, "checkpoint_every": every,
                                        "seed": a.seed, "counts": counts,
                                        "wall_s": time.perf_counter() - t0, "rows": rows},
               a.out)
    return counts


def _options(ap):
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--flips", type=int, default=3)
    ap.add_argument("--kills", type=int, default=3)


def main(argv=None):
    return cli(__doc__, {"fault-injection": run}, argv, options=_options)


if __name__ == "__main__":
    sys.exit(1 if main()["fault-injection"]["other"] else 0)
