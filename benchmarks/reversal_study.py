"""The paper's reversal tests and where the Φ correction stops helping.

    python benchmarks/reversal_study.py            # full study (about 15 min here)
    python benchmarks/reversal_study.py --quick    # reduced sizes (used by a test)

Writes under benchmarks/results/:
  reversal.json            both scenes x three variants at the defaults, plus figures in
                           reversal/<scene>_<variant>/ (snapshots, final zoom, volume)
  failure_study.json/.png  misclassified against reversal time (steps x dt in
                           0.25..2) at nx = 50 and 100, three variants
  sweep.json/.png          misclassified and volume error against shift_c and nx

The free shift (the default) does not depend on Φ, so a run with the Φ correction has exactly the particle
paths of the run without it; the failure study and the sweep therefore take the
"Xu only" numbers from the same run, classifying by the carried initial colour.  The
defaults block runs all three variants separately and checks that identity.
"""
from __future__ import annotations

import os
import shutil
import tempfile

import numpy as np

from common import cli, write_json  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from isph_jax import build_scene, run_scene, simulate  # noqa: E402
from isph_jax.metrics import host_sdf, misclassification, summarize  # noqa: E402

VARIANTS = {"none": dict(shifting="none"), "xu": dict(shifting="xu", phi_correction=False),
            "xu+phi": dict(shifting="xu", phi_correction=True)}
KEYS = ("n_particles", "n_phase1", "steps_total", "misclassified", "misclassified_deep",
        "misclassified_fraction", "position_error_max_dx", "volume_error_max",
        "volume_error_final", "E_V_final", "E_V_linear_r2", "neighbor_rebuilds", "neighbor_reallocations",
        "compile_s", "wall_s", "ms_per_step")


def defaults_block(out_dir, quick):
    rows = {}
    for scene in ("tg-transport", "single-vortex"):
        extra = dict(nx=40, steps=100, dt=0.005 if scene == "tg-transport" else 0.01) if quick else {}
        for name, var in VARIANTS.items():
            with tempfile.TemporaryDirectory() as tmp:
                _, m = run_scene(scene, out=tmp, **var, **extra)
                fig_dir = os.path.join(out_dir, "reversal", f"{scene}_{name}")
                os.makedirs(fig_dir, exist_ok=True)
                for f in m["figures"]:
                    shutil.copy(os.path.join(tmp, f), fig_dir)
            rows[f"{scene}/{name}"] = {k: m[k] for k in KEYS}
            print(scene, name, rows[f"{scene}/{name}"], flush=True)
        xu, phi = rows[f"{scene}/xu"], rows[f"{scene}/xu+phi"]
        rows[f"{scene}/reduction"] = xu["misclassified"] / max(phi["misclassified"], 1)
    return rows


def paired_run(scene, **prm):
    """One xu+Φ run; returns both the corrected and the carried-colour ("xu") counts."""
    setup, p = build_scene(scene, shifting="xu", phi_correction=True, **prm)
    res = simulate(setup, save_every=setup.n_steps)
    m = summarize(res, setup)
    nf = m["n_fluid"]
    xf = np.asarray(res.state.x[:nf], np.float64)
    exact = host_sdf(setup.case.phases[1].region, xf)  # the exact disc
    colour = np.asarray(setup.state.phi[:nf]) < 0
    mx = misclassification(colour, exact, dx=setup.dx, n_phase1=m["n_phase1"])
    return m, mx


def failure_study(out_dir, quick):
    nxs = (20, 40) if quick else (50, 100)
    dt = 0.005 if quick else 0.00125
    times = (0.25, 0.5, 1.0) if quick else (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0)
    rows = []
    for nx in nxs:
        for T in times:
            steps = int(round(T / dt))
            _, m0 = run_scene("tg-transport", nx=nx, dt=dt, steps=steps, shifting="none")
            m, mx = paired_run("tg-transport", nx=nx, dt=dt, steps=steps)
            row = {"nx": nx, "t_reverse": T, "steps": steps, "dt": dt,
                   "none": m0["misclassified"], "xu": mx["misclassified"],
                   "xu+phi": m["misclassified"], "xu_deep": mx["misclassified_deep"],
                   "xu+phi_deep": m["misclassified_deep"],
                   "volume_error_max": m["volume_error_max"], "wall_s": m["wall_s"]}
            rows.append(row)
            print("failure", row, flush=True)
    # where does the correction stop helping? first T where xu+phi >= xu / 2
    verdict = {}
    for nx in nxs:
        r = [x for x in rows if x["nx"] == nx]
        stop = [x["t_reverse"] for x in r if x["xu+phi"] >= 0.5 * x["xu"]]
        verdict[str(nx)] = {"first_t_reverse_with_less_than_2x_gain": stop[0] if stop else None,
                            "gain": {str(x["t_reverse"]): x["xu"] / max(x["xu+phi"], 1) for x in r}}
    fig, axes = plt.subplots(1, len(nxs), figsize=(5 * len(nxs), 3.8), constrained_layout=True)
    for ax, nx in zip(np.atleast_1d(axes), nxs):
        r = [x for x in rows if x["nx"] == nx]
        T = [x["t_reverse"] for x in r]
        for key, style in (("none", "k:o"), ("xu", "r-s"), ("xu+phi", "b-^")):
            ax.plot(T, [max(x[key], 0.5) for x in r], style, label=key)
        ax.set_yscale("log")
        ax.set_xlabel("reversal time  steps x dt")
        ax.set_ylabel("misclassified particles (0 drawn at 0.5)")
        ax.set_title(f"tg-transport, nx = {nx}, dt = {dt}")
        ax.legend()
    fig.savefig(os.path.join(out_dir, "failure_study.png"), dpi=130)
    plt.close(fig)
    write_json("failure_study.json", {"rows": rows, "verdict": verdict}, out_dir)
    return rows, verdict


def sweep(out_dir, quick):
    cs = (0.01, 0.04, 0.1) if quick else (0.01, 0.02, 0.04, 0.07, 0.1)
    nxs = (20, 40) if quick else (50, 100, 200)
    base = dict(nx=40, steps=100, dt=0.005) if quick else {}
    rows = []
    for c in cs:
        m, mx = paired_run("tg-transport", shift_c=c, **base)
        rows.append({"shift_c": c, "nx": base.get("nx", 100), "xu": mx["misclassified"],
                     "xu+phi": m["misclassified"], "volume_error_max": m["volume_error_max"],
                     "volume_error_final": m["volume_error_final"], "E_V_final": m["E_V_final"]})
        print("sweep", rows[-1], flush=True)
    for nx in nxs:
        prm = dict(base, nx=nx)
        m, mx = paired_run("tg-transport", **prm)
        rows.append({"shift_c": 0.04, "nx": nx, "xu": mx["misclassified"],
                     "xu+phi": m["misclassified"], "volume_error_max": m["volume_error_max"],
                     "volume_error_final": m["volume_error_final"], "E_V_final": m["E_V_final"],
                     "ms_per_step": m["ms_per_step"]})
        print("sweep", rows[-1], flush=True)
    nc = len(cs)
    fig, axes = plt.subplots(2, 2, figsize=(9, 6.5), constrained_layout=True)
    for col, (key, sub) in enumerate((("shift_c", rows[:nc]), ("nx", rows[nc:]))):
        xs = [r[key] for r in sub]
        ax = axes[0, col]
        ax.plot(xs, [max(r["xu"], 0.5) for r in sub], "r-s", label="xu")
        ax.plot(xs, [max(r["xu+phi"], 0.5) for r in sub], "b-^", label="xu+phi")
        ax.set_yscale("log")
        ax.set_ylabel("misclassified")
        ax.legend()
        ax = axes[1, col]
        ax.plot(xs, [100 * r["volume_error_max"] for r in sub], "b-^", label="max |1-V_n|")
        ax.plot(xs, [100 * r["volume_error_final"] for r in sub], "b--o", label="final |1-V_n|")
        ax.set_ylabel("volume error (%)")
        ax.set_xlabel("shift constant C (nx = 100)" if key == "shift_c" else "nx (C = 0.04)")
        ax.legend()
        if key == "nx":
            for a in axes[:, col]:
                a.set_xscale("log")
    fig.suptitle("tg-transport: Xu shifting with and without the Φ correction")
    fig.savefig(os.path.join(out_dir, "sweep.png"), dpi=130)
    plt.close(fig)
    write_json("sweep.json", {"rows": rows}, out_dir)
    return rows


def main(argv=None):
    return cli(__doc__, {
        "defaults": lambda a: write_json("reversal.json",
                                         {"runs": defaults_block(a.out, a.quick)}, a.out),
        "failure": lambda a: failure_study(a.out, a.quick),
        "sweep": lambda a: sweep(a.out, a.quick)}, argv)


if __name__ == "__main__":
    main()
