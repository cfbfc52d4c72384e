"""Walls and the viscous term on plane Poiseuille flow: the error against the start-up
series at nx = 20, 40, 80, and its order, per wall model and Morris normalisation.

    python benchmarks/walls.py [--quick] [--nx 20,40,80]

Variants (each a set of ``poiseuille`` flat parameters; the scene's own defaults are
the last but one): the library's defaults (Shepard walls, (2.7) as written, Xu
shifting with the density-invariance source 0.05, as ``layered-couette``'s solver);
the same walls and term without shifting; the lattice-normalised term; the
second-order walls with it (the scene's defaults); and those with Xu shifting and the
source back.  Measured: the RMS and largest error at t = 8 (over the steady peak
g / (8 nu)), the mean-flow error, the RMS error at t = 0.25, 0.5, 1 and 2 of the
start-up, wall time; the order ``log2(e(nx) / e(2 nx))``.  Writes ``walls.json/.png``.
"""
from __future__ import annotations

import time

import numpy as np

from common import cli, command, pyplot, save_figure, write_json

import isph_jax as ij
from isph_jax.scenes import get_scene

VARIANTS = (  # (label, poiseuille parameters)
    ("library defaults (Shepard, (2.7), Xu, alpha 0.05)",
     dict(wall_velocity="shepard", viscous_norm="paper", shifting="xu",
          density_relaxation=0.05)),
    ("Shepard, (2.7), no shifting", dict(wall_velocity="shepard", viscous_norm="paper")),
    ("Shepard, lattice-normalised (2.7)", dict(wall_velocity="shepard")),
    ("Taylor walls, lattice-normalised (2.7) (the scene's defaults)", {}),
    ("Taylor walls, lattice-normalised, Xu, alpha 0.05",
     dict(shifting="xu", density_relaxation=0.05)),
)
TIMES = (0.25, 0.5, 1.0, 2.0)


def one(nx: int, params: dict, t_end: float) -> dict:
    scene = get_scene("poiseuille")
    setup = ij.build(scene.make_case(scene.resolve({"nx": nx, "t_end": t_end, **params})))
    t0 = time.perf_counter()
    res = ij.simulate(setup)
    wall = time.perf_counter() - t0
    m = ij.metrics.summarize(res, setup)
    l2 = np.asarray(res.history["l2_error"])
    at = {f"l2_error_t{t:g}": float(l2[int(round(t / setup.dt)) - 1]) for t in TIMES
          if t <= t_end}
    return {"nx": nx, "dt": setup.dt, "steps": setup.n_steps, "wall_s": wall,
            **{k: m[k] for k in ("profile_l2_error", "profile_max_error", "mean_flow_error")},
            **at}


def figure(rows, out_dir):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.2), constrained_layout=True)
    for label, _ in VARIANTS:
        r = sorted((x for x in rows if x["variant"] == label), key=lambda x: x["nx"])
        ax.loglog([1 / x["nx"] for x in r], [x["profile_l2_error"] for x in r], "o-",
                  label=label)
    dx = np.array([1 / 80, 1 / 20])
    ax.loglog(dx, 0.004 * (dx / dx[1]) ** 2, "k:", label="second order")
    ax.loglog(dx, 0.008 * (dx / dx[1]), "k--", label="first order")
    ax.set_xlabel("dx")
    ax.set_ylabel("RMS error at t = 8 / (g / 8 nu)")
    ax.set_title("Poiseuille flow, nu = 0.1, g = 1", fontsize=9)
    ax.legend(fontsize=6)
    return save_figure(fig, out_dir, "walls.png")


def run(a):
    nxs = (16, 20) if a.quick else tuple(int(v) for v in a.nx.split(","))
    t_end = 1.0 if a.quick else 8.0
    rows = []
    for label, params in VARIANTS:
        for nx in nxs:
            rows.append({"variant": label, "params": params, **one(nx, params, t_end)})
            print(rows[-1], flush=True)
    for label, _ in VARIANTS:
        r = sorted((x for x in rows if x["variant"] == label), key=lambda x: x["nx"])
        for lo, hi in zip(r, r[1:]):
            hi["order_from_previous"] = float(np.log(lo["profile_l2_error"] / hi["profile_l2_error"])
                                              / np.log(hi["nx"] / lo["nx"]))
    write_json("walls.json", {"scene": "poiseuille", "t_end": t_end, "rows": rows,
                              "command": command("walls.py", *a.argv)}, a.out)
    return figure(rows, a.out)


def main(argv=None):
    return cli(__doc__, {"walls": run}, argv,
               options=lambda ap: ap.add_argument("--nx", default="20,40,80"))


if __name__ == "__main__":
    main()
