"""Per-step cost on whatever accelerator JAX sees: ms/step, CG iterations, memory, at
10^4 to 10^6 particles (tgv, float64 unless ``--dtype``), in at most ``--budget`` s.

    python benchmarks/gpu_check.py [--budget 420] [--dtype float64] [--sizes 100,316,1000]
        [--out DIR]

For each nx (N = nx^2 fluid particles): build, run ``WARM`` steps (the neighbour
capacity the flow needs, a warm CG), then time one compiled scanned chunk of ``STEPS``
steps (best of two).  Memory: XLA's buffer assignment for the chunk (arguments,
outputs, temporaries) and, where the device reports it, its peak bytes in use.  A size
is skipped when the time left is under three times what the previous size took.
Writes ``results/gpu_check_<platform>.json`` (the device named in it).
"""
from __future__ import annotations

import json
import os
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import cli, write_json
from scaling import timed_chunk  # noqa: E402

from isph_jax import build_scene, simulate  # noqa: E402

WARM, STEPS = 5, 10


def measure(nx: int, dtype: str) -> dict:
    t0 = time.perf_counter()
    setup, _ = build_scene("tgv", nx=nx, dtype=dtype, t_end=1.0)
    build_s = time.perf_counter() - t0
    warm = simulate(setup, n_steps=WARM, save_every=WARM)
    t = timed_chunk(setup, warm.state, warm.carry, STEPS)
    compiled, state, iters = t["compiled"], t["state"], t["iters"]
    compile_s, best = t["compile_s"], t["best_s"]
    mem = compiled.memory_analysis()
    xla_mb = (mem.argument_size_in_bytes + mem.output_size_in_bytes
              + mem.temp_size_in_bytes) / 2**20
    stats = jax.devices()[0].memory_stats() or {}
    n = int(state.n)
    return {"nx": nx, "n_particles": n, "dtype": dtype, "ms_per_step": 1e3 * best / STEPS,
            "us_per_particle_step": 1e6 * best / STEPS / n,
            "cg_iters_per_step": float(np.mean(np.asarray(iters))),
            "neighbor_capacity": int(state.nbrs.max_occupancy),
            "xla_buffers_mb": xla_mb, "bytes_per_particle": xla_mb * 2**20 / n,
            "device_peak_mb": stats.get("peak_bytes_in_use", 0) / 2**20 or None,
            "build_s": build_s, "compile_s": compile_s,
            "total_s": time.perf_counter() - t0}


def run(a):
    start = time.perf_counter()
    rows, skipped, last = [], [], 0.0
    for nx in (int(v) for v in a.sizes.split(",")):
        left = a.budget - (time.perf_counter() - start)
        if rows and left < 3 * last:
            skipped.append({"nx": nx, "reason": f"{left:.0f} s left, the previous size took "
                                                f"{last:.0f} s"})
            continue
        try:
            row = measure(nx, a.dtype)
        except Exception as err:  # out of device memory, typically: recorded, not fatal
            skipped.append({"nx": nx, "reason": f"{type(err).__name__}: {str(err)[:300]}"})
            break
        rows.append(row)
        last = row["total_s"]
        print(json.dumps(row), flush=True)
    dev = jax.devices()[0]
    path = write_json(f"gpu_check_{dev.platform}.json", {
        "command": "python benchmarks/gpu_check.py " + " ".join(a.argv),
        "device_kind": dev.device_kind, "platform": dev.platform, "warm_steps": WARM,
        "timed_steps": STEPS, "rows": rows, "skipped": skipped,
        "elapsed_s": time.perf_counter() - start}, out_dir=a.out)
    print(path)


def _options(ap):
    ap.add_argument("--budget", type=float, default=420.0, help="seconds for all sizes")
    ap.add_argument("--dtype", default="float64", choices=("float32", "float64"))
    ap.add_argument("--sizes", default="100,316,1000", help="nx values (N = nx^2)")


def main(argv=None):
    return cli(__doc__, {"gpu-check": run}, argv, options=_options)


if __name__ == "__main__":
    main()
