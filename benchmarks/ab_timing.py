"""A/B timing of this checkout against an earlier commit, interleaved in one run.

    python benchmarks/ab_timing.py --before REV [--rounds 5] [--quick]

Checks out ``REV`` into a temporary git worktree and runs each case in a fresh process
per round, alternating before/after (and swapping which goes first every round), so
both see the same machine.  In each process the case is built once and run ``--runs``
times through ``simulate`` (the call both versions share); the measure is the fastest
run's ``wall_s`` (execution after compilation).  The result is the median over rounds
of the after/before ratio of each case.  Cases: ``tgv`` nx = 50 to t = 1 and
``tg-transport`` nx = 100 (the paper's 800 steps), at their defaults; with
``--cases per-step``, ``tgv`` and ``two-phase-cavity`` at nx = 100 to t = 0.25 (200 and
100 steps of 10^4 particles; the result also gives microseconds per particle-step);
with ``--cases free-surface``, ``dam-break`` nx = 40 to t = 0.35 and
``elliptical-drop`` nx = 40.
Writes ``benchmarks/results/ab_timing.json``.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

import numpy as np

from common import ROOT, cli, worktree, write_json
CASES = {"tgv nx=50 t=1": ("tgv", dict(nx=50, t_end=1.0)),
         "tg-transport nx=100": ("tg-transport", dict(nx=100))}
QUICK = {"tgv nx=50 t=1": ("tgv", dict(nx=20, t_end=0.2)),
         "tg-transport nx=100": ("tg-transport", dict(nx=30, steps=40, dt=0.005))}
# the per-step cases of the performance targets: 10^4 particles, 200 and 100 steps
PER_STEP = {"tgv nx=100 t=0.25": ("tgv", dict(nx=100, t_end=0.25)),
            "two-phase-cavity nx=100 t=0.25": ("two-phase-cavity", dict(nx=100, t_end=0.25))}
# free surfaces: the dam break (its water a sixth of the box at first) and the drop
FREE_SURFACE = {"dam-break nx=40 t=0.35": ("dam-break", dict(nx=40, t_end=0.35)),
                "elliptical-drop nx=40": ("elliptical-drop", dict(nx=40))}
RUN = """
import json, sys
from isph_jax import build_scene, simulate
setup, _ = build_scene(sys.argv[1], **json.loads(sys.argv[2]))
walls = []
for _ in range(int(sys.argv[3])):
    chain = setup.chain if hasattr(setup, "chain") else setup.step  # its name before 2026-12-20
    r = simulate(setup.state, chain, n_steps=setup.n_steps, neighbors=setup.neighbors,
                 observe=setup.observe, save_every=setup.n_steps)
    walls.append(r.wall_s)
cg = r.history.get("cg_iters") if hasattr(r.history, "get") else None
print(json.dumps({"wall_s": min(walls), "runs": walls, "compile_s": r.compile_s,
                  "steps_total": int(r.state.step), "n": int(r.state.x.shape[0]),
                  "cg_iters_mean": None if cg is None else float(sum(cg) / len(cg))}))
"""


def one(path, scene, prm, runs):
    env = dict(os.environ, PYTHONPATH=path)
    out = subprocess.run([sys.executable, "-c", RUN, scene, json.dumps(prm), str(runs)], env=env,
                         capture_output=True, text=True, check=True, cwd=tempfile.gettempdir())
    return json.loads(out.stdout.strip().splitlines()[-1])


def run(a):
    cases = (QUICK if a.quick else
             {"per-step": PER_STEP, "free-surface": FREE_SURFACE}.get(a.cases, CASES))
    with worktree(a.before) as before:
        runs = {name: {"before": [], "after": []} for name in cases}
        for r in range(a.rounds):
            for name, (scene, prm) in cases.items():
                order = ("before", "after") if r % 2 == 0 else ("after", "before")
                for which in order:
                    res = one(before if which == "before" else ROOT, scene, prm, a.runs)
                    runs[name][which].append(res)
                    print(r, name, which, res, flush=True)
    rows = []
    for name, rr in runs.items():
        b = np.array([x["wall_s"] for x in rr["before"]])
        f = np.array([x["wall_s"] for x in rr["after"]])
        rows.append({"case": name, "before_wall_s": b.tolist(), "after_wall_s": f.tolist(),
                     "steps": rr["after"][0]["steps_total"],
                     "median_ratio_after_over_before": float(np.median(f / b)),
                     "ratio_of_medians": float(np.median(f) / np.median(b)),
                     "ratio_of_minima": float(f.min() / b.min()),
                     "cg_iters_mean": {w: rr[w][0].get("cg_iters_mean")
                                       for w in ("before", "after")},
                     "us_per_particle_step": {
                         w: float(1e6 * np.median(v) / (rr["after"][0]["steps_total"]
                                                        * rr["after"][0].get("n", 1)))
                         for w, v in (("before", b), ("after", f))}})
        print(rows[-1], flush=True)
    write_json(a.name, {"before": a.before, "rounds": a.rounds, "runs": a.runs,
                        "quick": a.quick, "cases": a.cases,
                        "rows": rows}, a.out)


def _options(ap):
    ap.add_argument("--before", required=True, help="the commit to compare against")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--runs", type=int, default=3, help="runs per process (the fastest counts)")
    ap.add_argument("--cases", choices=("default", "per-step", "free-surface"),
                    default="default")
    ap.add_argument("--name", default="ab_timing.json", help="the results file's name")


def main(argv=None):
    return cli(__doc__, {"ab": run}, argv, options=_options)


if __name__ == "__main__":
    main()
