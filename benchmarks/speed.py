"""Speed of the transport scene: per-step time and its split between stages.

    python benchmarks/speed.py [--quick]

tg-transport, Xu shifting + Φ correction, nx = 100 (10^4 particles) by default.  The
split is measured by running prefixes of the scene's own chain side by side in one
process (advect; + neighbour refresh; + shifting; + Φ correction), each for the same
steps, so differences are the cost of each stage.  Also times the default 800-step CLI
run end to end (process start, compilation, run, HDF5 and figures).
Writes benchmarks/results/speed.json.
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
import time

from common import cli, write_json

from isph_jax import build_scene, simulate  # noqa: E402
from isph_jax.stages import chain  # noqa: E402


def split(nx, dtype, steps):
    setup, _ = build_scene("tg-transport", nx=nx, steps=steps, dtype=dtype)
    link = setup.chain.__getitem__
    advect, refresh, shift, correct, clock = (link(n) for n in ("advect", "neighbors", "shift",
                                                                "correct_phi", "clock"))
    prefixes = {
        "advect": (advect, clock),
        "advect+neighbors": (advect, refresh, clock),
        "advect+neighbors+shift": (advect, refresh, shift, clock),
        "full (xu + phi)": (advect, refresh, shift, correct, clock),
    }
    out = {}
    for name, stages in prefixes.items():
        st = setup.state if refresh in stages else setup.state.replace(nbrs=None)
        res = simulate(st, chain(*stages), n_steps=setup.n_steps, neighbors=setup.neighbors,
                       observe=setup.observe, save_every=setup.n_steps // 4)
        out[name] = {"ms_per_step": 1e3 * res.wall_s / setup.n_steps, "compile_s": res.compile_s,
                     "rebuilds": res.rebuilds}
        print(nx, dtype, name, out[name], flush=True)
    t = {k: v["ms_per_step"] for k, v in out.items()}
    out["split_ms"] = {
        "advection": t["advect"],
        "neighbour update + pair geometry": t["advect+neighbors"] - t["advect"],
        "xu shifting": t["advect+neighbors+shift"] - t["advect+neighbors"],
        "phi correction": t["full (xu + phi)"] - t["advect+neighbors+shift"],
    }
    out["n_particles"] = int(setup.state.n)
    out["steps"] = setup.n_steps
    return out


def cli_run(quick):
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "isph_jax.cli", "run", "tg-transport", "--quiet", "--out", tmp]
        if quick:
            cmd[5:5] = ["--set", "nx=30", "--set", "steps=50"]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        return time.perf_counter() - t0


def run(a):
    nx, steps = (30, 25) if a.quick else (100, 200)
    res = {f"nx{nx}_{dt}": split(nx, dt, steps) for dt in ("float64", "float32")}
    res["cli_default_run_s"] = cli_run(a.quick)
    res["cli_command"] = "isph-jax run tg-transport --out DIR" + (" (quick: nx=30, steps=50)" if a.quick else "")
    print(res["cli_default_run_s"], flush=True)
    write_json("speed.json", res, a.out)


def main(argv=None):
    return cli(__doc__, {"speed": run}, argv)


if __name__ == "__main__":
    main()
