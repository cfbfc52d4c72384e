"""What durable output costs: checkpoints and per-frame files against a bare run.

    python benchmarks/durability.py [--quick] [--rounds 2]

``tgv`` at nx = 100 to t = 2.5 (2,000 steps, a frame every 50), in one process, three
ways interleaved over ``--rounds``: no output folder (``out=None``: nothing written),
an output folder (a frame file, the index and the XDMF every 50 steps), and an output
folder with ``checkpoint_every=500``.  The measure is the run's ``wall_s`` (the time
stepping after compilation: the frame and checkpoint writes happen between chunks, on
the host, and are inside it).  Also times one checkpoint write and one resume read on
the final state.  Writes ``benchmarks/results/durability.json``.

``--only frames [--before REV] [--name FILE]``: what one frame write costs as the frames
add up.  ``tgv`` nx = 50's state and its 11 per-step observations (10 rows a frame)
written ``--frames`` times through :class:`isph_jax.io.TrajectoryWriter` (each write is
the frame file, the index, a block file when a block of 64 frames fills, and the
XDMF), in a fresh process per round; with ``--before``, the same in a git worktree of
REV, interleaved, the order swapped every round.  Writes
``benchmarks/results/durability_frames.json`` (or ``--name``).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from common import ROOT, cli, worktree, write_json

from isph_jax import build_scene, run_scene  # noqa: E402
from isph_jax.checkpoint import read_checkpoint, write_checkpoint  # noqa: E402


def run(a):
    prm = dict(nx=20, t_end=0.5, save_every=10) if a.quick else dict(nx=100, t_end=2.5,
                                                                      save_every=50)
    every = 20 if a.quick else 500
    ways = {"no output": dict(out=False), "frames": dict(out=True),
            f"frames + checkpoint every {every}": dict(out=True, checkpoint_every=every)}
    runs = {k: [] for k in ways}
    for r in range(a.rounds):
        order = list(ways) if r % 2 == 0 else list(ways)[::-1]
        for name in order:
            w = ways[name]
            with tempfile.TemporaryDirectory() as tmp:
                _, m = run_scene("tgv", figures=False, out=tmp if w["out"] else None,
                                 checkpoint_every=w.get("checkpoint_every"), **prm)
            runs[name].append(m["wall_s"])
            print(r, name, m["wall_s"], flush=True)
    base = np.median(runs["no output"])
    rows = [{"way": k, "wall_s": v, "median_s": float(np.median(v)),
             "overhead": float(np.median(v) / base - 1.0)} for k, v in runs.items()]
    setup, _ = build_scene("tgv", **prm)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "checkpoint.h5")
        carry = setup.chain.init(setup.state)
        t0 = time.perf_counter()
        write_checkpoint(path, state=setup.state, carry=carry, config={}, progress={})
        t_write = time.perf_counter() - t0
        t0 = time.perf_counter()
        read_checkpoint(path)
        t_read = time.perf_counter() - t0
        size = os.path.getsize(path)
    res = {"scene": "tgv", **prm, "steps": setup.n_steps, "n_particles": int(setup.state.n),
           "rows": rows, "checkpoint_write_s": t_write, "checkpoint_read_s": t_read,
           "checkpoint_bytes": size}
    for row in rows:
        print(row, flush=True)
    write_json("durability.json", res, a.out)


MARKS = (1, 10, 50, 100, 200, 400, 800)
FRAMES = """
import json, sys, tempfile, time
import numpy as np
from isph_jax import build_scene, simulate
from isph_jax.io import TrajectoryWriter
setup, _ = build_scene("tgv", nx=50)
r = simulate(setup, n_steps=10, save_every=10)
state, rows = r.state, {k: np.asarray(v[1:]) for k, v in r.history.items()}
times = []
with tempfile.TemporaryDirectory() as d:
    w = TrajectoryWriter(d, run_id="bench")
    for i in range(int(sys.argv[1])):
        s = state.replace(step=np.int32(10 * i))
        t0 = time.perf_counter()
        w.write_frame(s, rows)
        times.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    w.close(complete=True)
    close = time.perf_counter() - t0
print(json.dumps({"times": times, "close_s": close, "keys": len(rows)}))
"""


def _frames_once(path, n):
    out = subprocess.run([sys.executable, "-c", FRAMES, str(n)], check=True, text=True,
                         capture_output=True, env=dict(os.environ, PYTHONPATH=path),
                         cwd=tempfile.gettempdir())
    return json.loads(out.stdout.strip().splitlines()[-1])


def _frames_row(res, n):
    t = np.asarray(res["times"])
    return {"write_ms_at": {str(m): float(1e3 * np.median(t[max(0, m - 5):m]))
                            for m in MARKS if m <= n},
            "total_s": float(t.sum() + res["close_s"]), "history_keys": res["keys"]}


def frames(a):
    n = 20 if a.quick else a.frames
    with worktree(a.before) as before:
        paths = {"after": ROOT, **({} if before is None else {"before": before})}
        rows = {k: [] for k in paths}
        for r in range(1 if a.quick else a.rounds):
            for which in (list(paths) if r % 2 == 0 else list(paths)[::-1]):
                rows[which].append(_frames_row(_frames_once(paths[which], n), n))
                print(r, which, rows[which][-1], flush=True)
    summary = {w: {"total_s_median": float(np.median([x["total_s"] for x in v])),
                   "write_ms_at_median": {m: float(np.median([x["write_ms_at"][m] for x in v]))
                                          for m in v[0]["write_ms_at"]}}
               for w, v in rows.items()}
    print(summary, flush=True)
    write_json(a.name, {"scene": "tgv", "nx": 50, "frames": n, "before": a.before,
                        "rounds": rows, "summary": summary}, a.out)


def _options(ap):
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--frames", type=int, default=400, help="frames written (--only frames)")
    ap.add_argument("--before", default=None, help="a commit to compare with (--only frames)")
    ap.add_argument("--name", default="durability_frames.json",
                    help="the result file's name (--only frames)")


def main(argv=None):
    return cli(__doc__, {"durability": run, "frames": frames}, argv, options=_options)


if __name__ == "__main__":
    main()
