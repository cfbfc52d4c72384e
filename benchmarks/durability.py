"""What durable output costs: checkpoints and per-frame files against a bare run.

    python benchmarks/durability.py [--quick] [--rounds 2]

``tgv`` at nx = 100 to t = 2.5 (2,000 steps, a frame every 50), in one process, three
ways interleaved over ``--rounds``: no output folder (``out=None``: nothing written),
an output folder (a frame file, the index and the XDMF every 50 steps), and an output
folder with ``checkpoint_every=500``.  The measure is the run's ``wall_s`` (the time
stepping after compilation: the frame and checkpoint writes happen between chunks, on
the host, and are inside it).  Also times one checkpoint write and one resume read on
the final state.  Writes ``benchmarks/results/durability.json``.
"""
from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from common import cli, write_json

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


def _options(ap):
    ap.add_argument("--rounds", type=int, default=2)


def main(argv=None):
    return cli(__doc__, {"durability": run}, argv, options=_options)


if __name__ == "__main__":
    main()
