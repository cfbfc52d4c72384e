"""Where methods fail: the Taylor–Green vortex at Re in {100, 1000} with time steps from
0.5x to 4x the default (``cfl``), with and without Xu shifting, run to t = 2.

    python benchmarks/stability_map.py [--quick]

A run is ``blew up`` when the runner stops it (SimulationError: the step and the
quantity are recorded), ``clumped`` when it reaches t_end with two fluid particles
closer than ``CLUMP = 0.25 dx``, else ``ok``; each row also has the velocity L1 error at
the end.  Writes benchmarks/results/stability_map.json and stability_map.png (this
engine only: the peers are issue 5's harness).
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import RESULTS, write_json  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from isph_jax import SimulationError, run_scene  # noqa: E402

CLUMP = 0.25


def min_distance(x, periodic_l=1.0):
    d = x[:, None, :] - x[None, :, :]
    d -= periodic_l * np.round(d / periodic_l)
    r = np.sqrt(np.sum(d**2, axis=-1))
    np.fill_diagonal(r, np.inf)
    return float(r.min())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=RESULTS)
    a = ap.parse_args(argv)
    nx, t_end = (16, 0.5) if a.quick else (32, 2.0)
    cfls = (0.5, 2.0) if a.quick else (0.5, 1.0, 2.0, 3.0, 4.0)
    rows = []
    for re in (100.0, 1000.0):
        for sh in ("none", "xu"):
            for cfl in cfls:
                row = {"re": re, "shifting": sh, "cfl": cfl, "nx": nx, "t_end": t_end}
                try:
                    s, m = run_scene("tgv", nx=nx, re=re, shifting=sh, cfl=cfl, t_end=t_end,
                                     figures=False)
                    dmin = min_distance(np.asarray(s.x, np.float64)) * nx
                    row.update(status="clumped" if dmin < CLUMP else "ok", dt=m["dt"],
                               min_distance_dx=dmin, vel_l1_error=m["vel_l1_error"],
                               cg_iters_mean=m["cg_iters_mean"])
                except SimulationError as e:
                    row.update(status="blew up", failed_step=e.step, failed_quantity=e.quantity,
                               error=str(e))
                rows.append(row)
                print(row, flush=True)
    os.makedirs(a.out, exist_ok=True)
    write_json("stability_map.json", {"clump_threshold_dx": CLUMP, "rows": rows}, out_dir=a.out)
    code = {"ok": 0, "clumped": 1, "blew up": 2}
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4), constrained_layout=True)
    for ax, re in zip(axes, (100.0, 1000.0)):
        grid = np.array([[code[next(r["status"] for r in rows if r["re"] == re and r["shifting"] == sh
                                    and r["cfl"] == c)] for c in cfls] for sh in ("none", "xu")])
        ax.imshow(grid, cmap=matplotlib.colors.ListedColormap(["#4caf50", "#ffc107", "#e53935"]),
                  vmin=0, vmax=2, aspect="auto")
        for i, sh in enumerate(("none", "xu")):
            for j, c in enumerate(cfls):
                r = next(r for r in rows if r["re"] == re and r["shifting"] == sh and r["cfl"] == c)
                txt = (f"{100 * r['vel_l1_error']:.1f}%" if "vel_l1_error" in r
                       else f"step {r['failed_step']}\n{r['failed_quantity']}")
                ax.text(j, i, txt, ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(cfls)), [f"{c:g}x" for c in cfls])
        ax.set_yticks([0, 1], ["no shifting", "Xu"])
        ax.set_xlabel("time step / default")
        ax.set_title(f"tgv Re = {re:g}, nx = {nx}, to t = {t_end:g}\n"
                     "green ok (L1 error), amber clumped, red blew up")
    fig.savefig(os.path.join(a.out, "stability_map.png"), dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
