"""Validation of the ISPH solver (issue: projection solver).

    python benchmarks/solver_study.py [--quick] [--only tgv|tgv-spread|shift-sweep|lattice-start|cavity|two-phase|viscous-cost]

Writes under benchmarks/results/:
  tgv.json, tgv_error.png        Taylor-Green vortex Re = 100 to t = 1, nx in {25, 50,
                                 100}, with and without Xu shifting; convergence order;
                                 error against time; per-step split (neighbours, CG, rest)
  lattice_start.json             candidate defaults for a lattice start (displacements,
                                 sweep classes, the Fickian shift) at nx = 50 and 100
  tgv_spread.json                the same run from lattices displaced by 1e-6 dx (10
                                 seeds, float64 and float32): the chaotic spread of the
                                 end-time errors
  cavity.json, cavity/*.png      lid-driven cavity against Ghia et al. (1982)
  two_phase.json, two_phase/*    the paper's two-phase cavity, with and without Φ correction
  two_phase_viscous.json         explicit against implicit viscosity: cost per step, to t = 8
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time

import numpy as np

from common import RESULTS, TGV_PLAIN, provenance, write_json  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from isph_jax import SimulationError, build_scene, run_scene, simulate  # noqa: E402
from isph_jax.metrics import summarize  # noqa: E402
from isph_jax.scenes.tgv import umax_error_samples  # noqa: E402

TGV_KEYS = ("n_particles", "steps_total", "dt", "vel_l1_error", "umax_rel_error", "ke_rel_error",
            "cg_iters_mean", "cg_iters_max", "cg_not_converged", "neighbor_rebuilds",
            "compile_s", "wall_s", "ms_per_step")


def tgv_split(nx, quick):
    """Where a step's time goes: the profiled split of :mod:`scaling` (CG / neighbour
    rebuild / rest inside the scanned chunk, scaled to its wall time)."""
    import scaling

    return scaling.measure(nx, "float64")


def tgv(out_dir, quick):
    """tgv Re = 100 at its defaults, with and without shifting, at each nx; at the middle
    nx also the paper's plain ISPH (:data:`common.TGV_PLAIN`: exact lattice, no (4.3)
    corrections, the library's advective bound 0.25 h / U), the defaults before."""
    nxs = (16, 24) if quick else (25, 50, 100)
    t_end = 0.25 if quick else 1.0
    rows, hist = [], {}
    for nx in nxs:
        plain = (("plain", {"shifting": "xu", **TGV_PLAIN}),) if nx == nxs[1] else ()
        for variant, kw in (("default", {"shifting": "xu"}),
                            ("no shifting", {"shifting": "none"}), *plain):
            setup, prm = build_scene("tgv", nx=nx, t_end=t_end, **kw)
            res = simulate(setup, save_every=max(1, setup.n_steps // 4))
            m = summarize(res, setup)
            row = {"nx": nx, "variant": variant, "shifting": kw["shifting"],
                   "velocity_correction": prm["velocity_correction"],
                   "perturb": prm["perturb"], "courant": prm["courant"],
                   **{k: m[k] for k in TGV_KEYS}}
            rows.append(row)
            hist[(nx, variant)] = (np.arange(res.history["vel_l1"].size) * setup.dt,
                                   res.history["vel_l1"])
            print("tgv", row, flush=True)
    xu = [r for r in rows if r["variant"] == "default"]
    dxs = np.array([1.0 / r["nx"] for r in xu])
    order = {k: float(np.polyfit(np.log(dxs), np.log([r[k] for r in xu]), 1)[0])
             for k in ("vel_l1_error", "umax_rel_error")}
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for (nx, variant), (t, e) in hist.items():
        ax.plot(t, e, {"default": "-", "no shifting": "--", "plain": ":"}[variant],
                label=f"nx={nx} {variant}")
    ax.set_yscale("log")
    ax.set_xlabel("t")
    ax.set_ylabel("relative L1 velocity error")
    ax.set_title("Taylor-Green vortex, Re = 100")
    ax.legend(fontsize=7)
    fig.savefig(os.path.join(out_dir, "tgv_error.png"), dpi=130)
    plt.close(fig)
    split = {str(nx): tgv_split(nx, quick) for nx in (nxs[1:] if quick else (50, 100))}
    print("split", split, flush=True)
    write_json("tgv.json", {"rows": rows, "order_xu": order, "split": split}, out_dir)


def tgv_spread(out_dir, quick):
    """How much of the end-time error is chaos: the same tgv run (its defaults) from
    lattices displaced by 1e-6 dx (seeds 0..9; a change far below any modelling error;
    seed 0 is the default start) and from the exact lattice, float64 and float32.  The
    spread of the members is the resolution to which two runs (or two codes) can be
    compared at all."""
    nx, members = (16, 3) if quick else (50, 10)
    t_end = 0.25 if quick else 1.0
    rows, stats = [], {}
    for dtype in ("float64", "float32"):
        for seed in [None, *range(members)]:
            kw = {"perturb": 0.0} if seed is None else {"perturb": 1e-6, "seed": seed}
            _, m = run_scene("tgv", nx=nx, t_end=t_end, dtype=dtype, figures=False, **kw)
            row = {"dtype": dtype, "seed": seed, "perturb": kw["perturb"],
                   **{k: m[k] for k in ("vel_l1_error", "umax_rel_error", "ke_rel_error",
                                        "cg_iters_mean", "wall_s")}}
            rows.append(row)
            print("tgv-spread", row, flush=True)
        for k in ("vel_l1_error", "umax_rel_error"):
            v = np.array([r[k] for r in rows if r["dtype"] == dtype and r["seed"] is not None])
            stats[f"{dtype}:{k}"] = {"mean": float(v.mean()), "std": float(v.std(ddof=1)),
                                     "min": float(v.min()), "max": float(v.max())}
    print("tgv-spread", stats, flush=True)
    write_json("tgv_spread.json", {"nx": nx, "t_end": t_end, "re": 100.0, "rows": rows,
                                   "stats": stats}, out_dir)


LATTICE_STARTS = (  # (nx, scene overrides): candidate defaults for a lattice start
    *[(50, kw) for kw in ({}, *[{"perturb": 1e-6, "seed": k} for k in range(4)],
                          *[{"perturb": 1e-9, "seed": k} for k in range(4)],
                          {"perturb": 1e-12}, {"shift_classes": 4}, {"shifting": "fickian"})],
    *[(100, kw) for kw in ({}, *[{"perturb": 1e-6, "seed": k} for k in range(4)],
                           *[{"perturb": 1e-9, "seed": k} for k in range(2)],
                           {"shifting": "fickian"})],
    # the Taylor correction of v and p after the shift (4.3), and with half the step
    *[(nx, {"velocity_correction": True, **kw}) for nx, kw in (
        (50, {}), (50, {"perturb": 1e-6, "seed": 0}), (50, {"perturb": 1e-6, "seed": 1}),
        *[(100, {"perturb": 1e-6, "seed": k}) for k in range(3)])],
    *[(nx, {"velocity_correction": True, "cfl": 0.5, **kw}) for nx, kw in (
        (25, {}), (25, {"perturb": 1e-6, "seed": 0}), (50, {}),
        *[(50, {"perturb": 1e-6, "seed": k}) for k in range(4)],
        (100, {}), *[(100, {"perturb": 1e-6, "seed": k}) for k in range(2)])],
    *[(nx, {"cfl": 0.5, "perturb": 1e-6, "seed": 0}) for nx in (50, 100)],
    # the default chosen (tgv's defaults since): (4.3), 1e-6 dx, advective bound 0.125 h / U
    *[(nx, {"velocity_correction": True, "courant": 0.125, "perturb": 1e-6, "seed": k})
      for nx, k in ((25, 0), *[(50, k) for k in range(4)], *[(100, k) for k in range(3)])],
)


def lattice_start(out_dir, quick):
    """tgv Re = 100 to t = 1: which start or shift could be the default (issue 17 item 5:
    nx = 50 needs L1 <= 1.5 % and u_max <= 1 %; nx = 100 must stay at or under 0.41 % /
    0.11 %).  One run per row: the exact lattice, lattices displaced by 1e-6, 1e-9 and
    1e-12 dx (several seeds), a sweep in 4 classes, the Fickian shift, the Taylor
    correction of v and p (4.3) with the stable step and with half of it, and the
    default chosen.  Each row's settings are overrides of :data:`common.TGV_PLAIN` (the
    defaults when the study began).  A row already in the JSON is not run again."""
    path = os.path.join(out_dir, "lattice_start.json")
    rows = json.load(open(path))["rows"] if os.path.exists(path) and not quick else []
    metrics = ("vel_l1_error", "umax_rel_error", "umax_rms_error", "wall_s", "measured")
    key = lambda r: json.dumps({k: v for k, v in r.items() if k not in metrics},  # noqa: E731
                               sort_keys=True)
    done = {key(r) for r in rows}
    for nx, kw in (((16, {}), (16, {"perturb": 1e-6})) if quick else LATTICE_STARTS):
        if key({"nx": nx, **kw}) in done:
            continue
        _, m = run_scene("tgv", nx=nx, t_end=0.25 if quick else 1.0, figures=False,
                         **{**TGV_PLAIN, **kw})
        rows.append({"nx": nx, **kw, **{k: m[k] for k in metrics[:-1]},
                     "measured": provenance()["date"]})
        print("lattice-start", rows[-1], flush=True)
        write_json("lattice_start.json", {"re": 100.0, "t_end": 1.0, "rows": rows,
                                          "source": "run_scene('tgv', nx=..., figures=False, "
                                          "**TGV_PLAIN, **row), the calls of this "
                                          "function; a row without "
                                          "'measured' is of 2026-12-17.  Wall times share "
                                          "the machine with other benchmarks: not comparable"},
                   out_dir)


SWEEP_VARIANTS = (  # (label, scene overrides)
    ("default (all at once, lattice displaced 1e-6 dx)", {}),
    ("all at once, exact lattice", {"perturb": 0.0}),
    ("4 classes in turn, exact lattice", {"perturb": 0.0, "shift_classes": 4}),
    ("all at once, lattice displaced 1e-3 dx", {"perturb": 1e-3}),
    ("plain ISPH, all at once, exact lattice", TGV_PLAIN),
    ("plain ISPH, 4 classes in turn, exact lattice", {**TGV_PLAIN, "shift_classes": 4}),
)


def shift_sweep(out_dir, quick):
    """tgv Re = 100 to t = 1 from the lattice: the simultaneous Xu shift keeps the
    lattice's symmetry and at nx = 50 the vortex breaks up late and hard (t = 0.1-0.4);
    a sweep in classes (or a displaced start) breaks the symmetry.  At tgv's defaults
    and, for the exact lattice, with the paper's plain ISPH (:data:`common.TGV_PLAIN`).
    u_max's signed error and L1 at ten times of the run, per nx and variant."""
    nxs, t_end = ((16,), 0.25) if quick else ((25, 50, 100), 1.0)
    rows = []
    for nx in nxs:
        for label, kw in SWEEP_VARIANTS:
            setup, prm = build_scene("tgv", nx=nx, t_end=t_end, **kw)
            res = simulate(setup, save_every=setup.n_steps)
            m = summarize(res, setup)
            k, err = umax_error_samples(res.history["umax"], dt=setup.dt, nu=1.0 / prm["re"])
            rows.append({"nx": nx, "variant": label, **kw,
                         **{key: m[key] for key in ("vel_l1_error", "umax_rel_error", "umax_rms_error",
                                                    "cg_iters_mean", "wall_s")},
                         "t": (k * setup.dt).tolist(), "umax_signed_error": err.tolist(),
                         "vel_l1": np.asarray(res.history["vel_l1"])[k].tolist()})
            print("shift-sweep", {q: v for q, v in rows[-1].items() if not isinstance(v, list)}, flush=True)
    fig, axes = plt.subplots(2, len(nxs), figsize=(4 * len(nxs), 6), squeeze=False,
                             constrained_layout=True, sharex=True)
    for c, nx in enumerate(nxs):
        for r in (r for r in rows if r["nx"] == nx):
            axes[0, c].plot(r["t"], 100 * np.asarray(r["umax_signed_error"]), "o-", ms=3,
                            label=r["variant"])
            axes[1, c].plot(r["t"][1:], 100 * np.asarray(r["vel_l1"][1:]), "o-", ms=3)
        axes[0, c].axhline(0.0, color="0.6", lw=0.8)
        axes[0, c].set_title(f"nx = {nx}")
        axes[1, c].set_yscale("log")
        axes[1, c].set_xlabel("t")
    axes[0, 0].set_ylabel("u_max error (signed) [%]")
    axes[1, 0].set_ylabel("velocity L1 error [%]")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Taylor-Green vortex Re = 100: when the Xu shift moves the particles")
    fig.savefig(os.path.join(out_dir, "shift_sweep.png"), dpi=130)
    plt.close(fig)
    write_json("shift_sweep.json", {"re": 100.0, "t_end": t_end, "rows": rows}, out_dir)


CAVITY_CASES = [  # (re, nx, t_end, overrides of the scene defaults)
    (100, 50, 30.0, {}),
    (100, 50, 30.0, {"pressure_gradient": "difference"}),
    (100, 50, 30.0, {"pressure_gradient": "difference", "density_relaxation": 0.0}),
    (1000, 50, 40.0, {}),
    (1000, 100, 40.0, {}),
]


def cavity(out_dir, quick, select=None):
    """``select``: (re, nx) to run only those cases; rows of other cases already in
    cavity.json are kept (the nx = 100, Re = 1000 case alone takes most of an hour)."""
    cases = [(100, 20, 5.0, {})] if quick else [
        c for c in CAVITY_CASES if select is None or (c[0], c[1]) == select]
    path = os.path.join(out_dir, "cavity.json")
    rows = []
    if select is not None and os.path.exists(path):
        with open(path) as f:
            rows = [r for r in json.load(f).get("rows", [])
                    if (r.get("re"), r.get("n_fluid")) != (select[0], select[1] ** 2)]
    for re, nx, t_end, over in cases:
        label = "_".join(f"{k}-{v}" for k, v in over.items())
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            try:
                _, m = run_scene("cavity", re=re, nx=nx, t_end=t_end, out=tmp, **over)
            except SimulationError as e:
                m = {"status": "failed", "scene": "cavity", "re": re, "n_fluid": nx * nx,
                     "error": str(e), "figures": [], "params": None}
            m["total_s"] = time.perf_counter() - t0
            d = os.path.join(out_dir, "cavity")
            os.makedirs(d, exist_ok=True)
            for f in m["figures"]:
                shutil.copy(os.path.join(tmp, f),
                            os.path.join(d, f"re{int(re)}_nx{nx}{'_' + label if label else ''}_{f}"))
        m.pop("params")
        rows.append({"overrides": over, **m})
        print("cavity", rows[-1], flush=True)
        write_json("cavity.json", {"rows": rows}, out_dir)  # after each case: runs are long


def two_phase(out_dir, quick):
    kw = dict(nx=20, t_end=2.0) if quick else dict(nx=50, t_end=8.0)
    rows = []
    for pc in (True, False):
        with tempfile.TemporaryDirectory() as tmp:
            _, m = run_scene("two-phase-cavity", phi_correction=pc, out=tmp, **kw)
            d = os.path.join(out_dir, "two_phase")
            os.makedirs(d, exist_ok=True)
            for f in m["figures"]:
                shutil.copy(os.path.join(tmp, f), os.path.join(d, f"phi_{'on' if pc else 'off'}_{f}"))
        m.pop("params")
        rows.append({"phi_correction": pc, **m})
        print("two-phase", rows[-1], flush=True)
    write_json("two_phase.json", {"rows": rows}, out_dir)


def viscous_cost(out_dir, quick):
    """Explicit against implicit viscosity in the two-phase cavity: the explicit step is
    cheaper but limited to dt <= 0.125 h^2 / nu_max; time both per step over a short run
    and project the cost of reaching t = 8."""
    nx = 20 if quick else 50
    rows = []
    for visc, t_end in (("explicit", 0.01), ("implicit", 0.5)):
        _, m = run_scene("two-phase-cavity", nx=nx, viscous=visc, t_end=t_end, figures=False)
        rows.append({"viscous": visc, "dt": m["dt"], "steps_run": m["steps_total"],
                     "ms_per_step": m["ms_per_step"], "compile_s": m["compile_s"],
                     "steps_to_t8": round(8.0 / m["dt"]),
                     "projected_s_to_t8": 8.0 / m["dt"] * m["ms_per_step"] / 1e3})
        print("viscous", rows[-1], flush=True)
    write_json("two_phase_viscous.json", {"nx": nx, "rows": rows,
               "implicit_speedup_to_t8": rows[0]["projected_s_to_t8"] / rows[1]["projected_s_to_t8"]},
               out_dir)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=RESULTS)
    ap.add_argument("--only", choices=("tgv", "tgv-spread", "shift-sweep", "lattice-start",
                                       "cavity", "two-phase", "viscous-cost"),
                    default=None)
    ap.add_argument("--cavity-case", nargs=2, type=int, metavar=("RE", "NX"),
                    help="run only this cavity case (keeps the other rows of cavity.json)")
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    sel = None if a.cavity_case is None else tuple(a.cavity_case)
    for name, fn in (("tgv", tgv), ("tgv-spread", tgv_spread), ("shift-sweep", shift_sweep),
                     ("lattice-start", lattice_start),
                     ("cavity", lambda o, q: cavity(o, q, sel)),
                     ("two-phase", two_phase), ("viscous-cost", viscous_cost)):
        if a.only in (None, name):
            fn(a.out, a.quick)


if __name__ == "__main__":
    main()
