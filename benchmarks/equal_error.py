"""Time to reach an error: this engine against PySPH's ISPH on the Taylor–Green vortex
(Re = 100, to t = 1), as whole processes and as simulation time, at equal velocity L1.

    python benchmarks/equal_error.py [--nx 25,50,100] [--targets 0.01,0.005]
        [--pysph-venv DIR] [--rounds 1]

For each nx, both codes run as separate processes at their defaults, interleaved:
``isph-jax run tgv --set nx=N --no-figures --quiet`` (warm compilation cache: one
warm-up run per nx first) and ``peers/pysph_tgv.py --scheme isph --nx N --tf 1.0``
(its Cython built by a warm-up run).  Each row has the whole process's wall time
(timed from outside), the simulation time each code reports (this engine's ``wall_s``
after compilation; PySPH's "Run took") and ``vel_l1_error``.  For each target error,
each code's time is interpolated log-log between the two resolutions whose errors
bracket it (extrapolated from the last two where none do, and marked so); the ratio
is PySPH's time over this engine's.  Writes ``results/equal_error.json``.
"""
from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import PEERS, cli, write_json
from startup import timed  # noqa: E402


def at_error(points, target):
    """(time, how) at ``target`` error from (error, time) points, log-log between the
    bracketing pair; how = "interpolated" or "extrapolated"."""
    pts = sorted(points, key=lambda p: -p[0])  # coarse (large error) first
    err = np.log([p[0] for p in pts])
    t = np.log([p[1] for p in pts])
    for k in range(len(pts) - 1):
        if err[k] >= np.log(target) >= err[k + 1]:
            w = (np.log(target) - err[k]) / (err[k + 1] - err[k])
            return float(np.exp(t[k] + w * (t[k + 1] - t[k]))), "interpolated"
    k = len(pts) - 2 if np.log(target) < err[-1] else 0
    w = (np.log(target) - err[k]) / (err[k + 1] - err[k])
    return float(np.exp(t[k] + w * (t[k + 1] - t[k]))), "extrapolated"


def run(a):
    nxs = [int(v) for v in a.nx.split(",")]
    pysph = os.path.join(a.pysph_venv, "bin", "python")
    work = tempfile.mkdtemp(prefix="isph_equal_error_")
    ours_cmd = [sys.executable, "-m", "isph_jax.cli", "run", "tgv", "--no-figures", "--quiet"]
    def ours(nx, tag):
        r = timed(ours_cmd + ["--set", f"nx={nx}", "--out", os.path.join(work, f"{tag}{nx}")])
        assert r["rc"] == 0, r["stderr"][-2000:]
        with open(os.path.join(work, f"{tag}{nx}", "metrics.json")) as f:  # the run's summary
            m = json.load(f)
        return {"whole_s": r["wall_s"], "simulation_s": m["wall_s"], "compile_s": m["compile_s"],
                "vel_l1_error": m["vel_l1_error"], "steps": m["steps_total"],
                "peak_mib": r["peak_mib"]}
    def peer(nx):
        r = timed([pysph, os.path.join(PEERS, "pysph_tgv.py"), "--scheme", "isph", "--nx",
                   str(nx), "--tf", "1.0"], cwd=PEERS)
        assert r["rc"] == 0, r["stderr"][-2000:]
        m = json.loads(r["stdout"].strip().splitlines()[-1])
        return {"whole_s": r["wall_s"], "simulation_s": m["wall_s"],
                "vel_l1_error": m["vel_l1_error"], "steps": m["steps"], "peak_mib": r["peak_mib"]}
    have_peer = os.path.exists(pysph)
    if have_peer:
        peer(min(nxs))  # its Cython build, not timed
    rows = {"isph-jax": {}, "PySPH 1.0b2 isph": {}}
    for nx in nxs:
        ours(nx, "warm")  # the compilation cache of this size
        for i in range(a.rounds):
            rows["isph-jax"].setdefault(nx, []).append(ours(nx, f"r{i}-"))
            if have_peer:
                rows["PySPH 1.0b2 isph"].setdefault(nx, []).append(peer(nx))
        print(nx, json.dumps({k: v.get(nx, [None])[-1] for k, v in rows.items()}), flush=True)
    summary = {}
    for code, by_nx in rows.items():
        summary[code] = [{"nx": nx, "whole_s": statistics.median(r["whole_s"] for r in rs),
                          "simulation_s": statistics.median(r["simulation_s"] for r in rs),
                          "vel_l1_error": rs[-1]["vel_l1_error"], "steps": rs[-1]["steps"],
                          "peak_mib": max(r["peak_mib"] for r in rs)}
                         for nx, rs in sorted(by_nx.items())]
    ratios = {}
    if have_peer:
        for target in (float(v) for v in a.targets.split(",")):
            row = {}
            for kind in ("whole_s", "simulation_s"):
                got = {}
                for code in rows:
                    got[code] = at_error([(r["vel_l1_error"], r[kind]) for r in summary[code]],
                                         target)
                row[kind] = {"isph-jax_s": got["isph-jax"][0], "isph-jax": got["isph-jax"][1],
                             "pysph_s": got["PySPH 1.0b2 isph"][0],
                             "pysph": got["PySPH 1.0b2 isph"][1],
                             "pysph_over_ours": got["PySPH 1.0b2 isph"][0] / got["isph-jax"][0]}
            ratios[f"L1 {100 * target:g} %"] = row
    path = write_json("equal_error.json", {
        "command": "python benchmarks/equal_error.py " + " ".join(a.argv),
        "rows": summary, "runs": {c: {str(k): v for k, v in r.items()} for c, r in rows.items()},
        "at_equal_error": ratios}, out_dir=a.out)
    print(json.dumps({"rows": summary, "at_equal_error": ratios}, indent=1))
    print(path)


def _options(ap):
    ap.add_argument("--nx", default="25,50,100")
    ap.add_argument("--targets", default="0.01,0.005")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--pysph-venv", default=os.path.expanduser("~/.cache/isph_jax_peers/pysph"))


def main(argv=None):
    return cli(__doc__, {"equal-error": run}, argv, options=_options)


if __name__ == "__main__":
    main()
