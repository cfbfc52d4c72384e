"""Walls and the viscous term on plane Poiseuille flow: the error against the start-up
series at nx = 20, 40, 80, and its order, per wall model, Morris normalisation and
viscous time step.

    python benchmarks/walls.py [--quick] [--nx 20,40,80] [--only walls|pysph]

Variants (each a set of ``poiseuille`` flat parameters): the library's defaults
(Shepard walls, (2.7) as written, Xu shifting with the density-invariance source 0.05,
as ``layered-couette``'s solver); the same walls and term without shifting; the
lattice-normalised term; the second-order walls with it, with backward Euler (the
scene's defaults before 2026-12-24) and with Crank–Nicolson; the term normalised for
sliding rows (``viscous_norm="sheared"``) with either step, the last the scene's
defaults; and those with Xu shifting and the source back.  Measured: the RMS and
largest error at t = 8 (over the steady peak g / (8 nu)), the mean-flow error, the
RMS error at t = 0.25, 0.5, 1 and 2 of the start-up, wall time; the order
``log2(e(nx) / e(2 nx))`` at t = 8 and at t = 2.  Writes ``walls.json/.png``.

``--only pysph``: PySPH 1.0b2's ``poiseuille`` example (transport-velocity WCSPH,
``peers/pysph_poiseuille.py``, in its own environment: ``peers/install_pysph.sh``) at
the same nx, Reynolds number (12.5, on the steady peak) and section (0.5 long), to the
same viscous times (nu t = 0.2 and 0.8), side by side with the scene's defaults: the
RMS error against the same start-up series, and the simulation time after compilation
(PySPH's "Run took", after its Cython build; one warm-up run first).  Writes
``walls_pysph.json``.
"""
from __future__ import annotations

import os
import time

import numpy as np

from common import PEERS, cli, command, pyplot, save_figure, write_json
from speed_chart import DEFAULT_PYSPH, _peer

import isph_jax as ij
from isph_jax.scenes import get_scene
from isph_jax.scenes.poiseuille import exact_velocity

BE, CN = dict(viscous="implicit"), dict(viscous="crank-nicolson")
VARIANTS = (  # (label, poiseuille parameters)
    ("library defaults (Shepard, (2.7), Xu, alpha 0.05), BE",
     dict(wall_velocity="shepard", viscous_norm="paper", shifting="xu",
          density_relaxation=0.05, **BE)),
    ("Shepard, (2.7), no shifting, BE", dict(wall_velocity="shepard", viscous_norm="paper",
                                             **BE)),
    ("Shepard, lattice-normalised (2.7), BE", dict(wall_velocity="shepard",
                                                   viscous_norm="lattice", **BE)),
    ("Taylor walls, lattice-normalised, BE", dict(viscous_norm="lattice", **BE)),
    ("Taylor walls, lattice-normalised, CN", dict(viscous_norm="lattice", **CN)),
    ("Taylor walls, sheared-normalised, BE", dict(**BE)),
    ("Taylor walls, sheared-normalised, CN (the scene's defaults)", {}),
    ("Taylor walls, sheared-normalised, CN, Xu, alpha 0.05",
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
    # the history's row k is the state after k steps (row 0: the start)
    at = {f"l2_error_t{t:g}": float(l2[int(round(t / setup.dt))]) for t in TIMES
          if t <= t_end}
    return {"nx": nx, "dt": setup.dt, "steps": setup.n_steps, "n_fluid": setup.n_fluid,
            "wall_s": wall, "sim_s": m["wall_s"], "compile_s": m["compile_s"],
            **{k: m[k] for k in ("profile_l2_error", "profile_max_error", "mean_flow_error")},
            **at}


def figure(rows, out_dir):
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
    dx = np.array([1 / 80, 1 / 20])
    for ax, key, when in ((axes[0], "l2_error_t2", "t = 2 (start-up)"),
                          (axes[1], "profile_l2_error", "t = 8 (steady)")):
        for label, _ in VARIANTS:
            r = sorted((x for x in rows if x["variant"] == label and key in x),
                       key=lambda x: x["nx"])
            if r:
                ax.loglog([1 / x["nx"] for x in r], [x[key] for x in r], "o-", label=label)
        ax.loglog(dx, 0.004 * (dx / dx[1]) ** 2, "k:", label="second order")
        ax.loglog(dx, 0.008 * (dx / dx[1]), "k--", label="first order")
        ax.set_xlabel("dx")
        ax.set_ylabel(f"RMS error at {when} / (g / 8 nu)")
        ax.set_title(f"Poiseuille flow, nu = 0.1, g = 1, {when}", fontsize=9)
    axes[1].legend(fontsize=6)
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
            for key, name in (("profile_l2_error", "order_from_previous"),
                              ("l2_error_t2", "order_t2_from_previous")):
                if key in lo and key in hi:
                    hi[name] = float(np.log(lo[key] / hi[key]) / np.log(hi["nx"] / lo["nx"]))
    write_json("walls.json", {"scene": "poiseuille", "t_end": t_end, "rows": rows,
                              "command": command("walls.py", *a.argv)}, a.out)
    return figure(rows, a.out)


def pysph(a):
    nxs = (16,) if a.quick else tuple(int(v) for v in a.nx.split(","))
    nu_t = (0.05, 0.1) if a.quick else (0.2, 0.8)  # viscous times nu t / width^2
    py = os.path.join(a.pysph_venv, "bin", "python")
    script = os.path.join(PEERS, "pysph_poiseuille.py")
    have_peer = os.path.exists(py) and not a.quick  # --quick: this engine's side only
    if have_peer:  # its Cython build
        _peer([py, script, "--nx", "16", "--tf", "0.1", "--times", ""], timeout=7200)
    rows = []
    nu = 0.1  # the scene's (g = 1); PySPH's example: nu 0.01, fx 0.01 (Re 12.5 both)
    for nx in nxs:
        r = one(nx, {}, nu_t[-1] / nu)  # the scene's defaults
        ours = {"code": "isph-jax", "nx": nx, "dt_nu": r["dt"] * nu,
                **{k: r[k] for k in ("steps", "n_fluid", "sim_s", "compile_s")},
                f"l2_error_nu_t{nu_t[0]:g}": r[f"l2_error_t{nu_t[0] / nu:g}"],
                f"l2_error_nu_t{nu_t[-1]:g}": r["profile_l2_error"]}
        rows.append(ours)
        print(ours, flush=True)
        if not have_peer:
            continue
        r = _peer([py, script, "--nx", str(nx), "--re", "12.5", "--length", "0.5",
                   "--tf", repr(nu_t[-1] / 0.01), "--times", repr(nu_t[0] / 0.01)],
                  timeout=7200)
        peak = r["fx"] / (8 * r["nu"])
        theirs = {"code": "PySPH 1.0b2 TVF", "nx": nx, "dt_nu": r["dt"] * r["nu"],
                  "steps": int(round(r["tf"] / r["dt"])), "n_fluid": r["n_fluid"],
                  "sim_s": r["wall_s"], "setup_s": r["setup_s"]}
        for v, prof in zip(nu_t, r["profiles"]):
            err = np.asarray(prof["u"]) - exact_velocity(np.asarray(prof["y"]), prof["t"],
                                                         nu=r["nu"], g=r["fx"])
            theirs[f"l2_error_nu_t{v:g}"] = float(np.sqrt(np.mean(err**2)) / peak)
        rows.append(theirs)
        print(theirs, flush=True)
    write_json("walls_pysph.json", {"scene": "poiseuille", "re": 12.5, "nu_t": nu_t,
                                    "skipped": [] if have_peer else ["peers"],
                                    "rows": rows, "command": command("walls.py", *a.argv)},
               a.out)
    return rows


def _options(ap):
    ap.add_argument("--nx", default="20,40,80")
    ap.add_argument("--pysph-venv", default=DEFAULT_PYSPH)


def main(argv=None):
    return cli(__doc__, {"walls": run, "pysph": pysph}, argv, options=_options)


if __name__ == "__main__":
    main()
