"""Interface methods side by side (issue 17): every shifting law x interface-aware form x
Φ-correction variant on the six interface scenes, at reduced size.

    python benchmarks/interface_methods.py [--only SCENE] [--quick]
    python benchmarks/interface_methods.py --failure [--quick]
    python benchmarks/interface_methods.py --couette [--nx 40,80] [--variants A,B] [--quick]

Combinations (28 per scene):
* shifting law: ``xu`` (4.1), ``fickian`` (Lind et al. 2012, A = 2);
* its form within the kernel support of ``Phi = 0``: ``free`` or ``tangential``, with
* Φ: ``none`` (carried, uncorrected), ``taylor`` (5.3), ``conservative`` ((5.3) + the
  volume offset), ``taylor+redist`` and ``conservative+redist`` (re-distancing every
  10 steps), ``taylor2`` (second-order Taylor);
* and the form ``still`` (no shift there) with Φ ``none`` and ``taylor`` only (no
  shift reaches the band where Φ's sign could change: the offset is 0 and the other
  variants have nothing to follow there).

Scenes and sizes (each row's ``params``; 168 runs, so small ones): ``tg-transport``
nx = 50 (its 400 steps to the reversal at t = 0.5); ``single-vortex`` nx = 40, 400
steps of 0.0025 (reversal at t = 1); ``zalesak`` nx = 40, 1000 steps of 0.001 (one
revolution); ``two-phase-cavity`` nx = 24 to t = 8; ``rayleigh-taylor`` nx = 24 to
t = 3; ``rising-bubble`` nx = 20 to t = 3.  The JSON is written after every run, and
a run already in it (same scene, size and combination) is not run again: an
interrupted study continues where it stopped.

Measured per run: misclassified (and deep) particles where the scene has an exact
answer, the phase volume error (max and final), E_V, the interface sharpness measure
(``interface_outliers``) where the scene gives it, the drift of ``|grad Phi|`` from 1
at the end (mean and max of ``| |grad Phi| - 1 |`` over fluid particles with ``|Phi| <
2 dx``), each flow scene's own metrics (RT fronts at t = 3; the bubble's maximum rise
velocity, centroid and circularity) and the wall time.  A run that stops is a row with
its status, step and quantity.  Writes ``interface_methods.json`` and
``interface_methods.png`` (misclassified, volume error and ``|grad Phi|`` drift per
scene and combination).

``--failure``: the failure chart of ``benchmarks/reversal_study.py --only failure``
redrawn for the best combinations: misclassified particles against the reversal time
(``steps x dt``, dt = 0.00125, T = 0.25 ... 2) on ``tg-transport`` at nx = 50 and 100,
for Xu alone (the colour carried), the paper's Xu + (5.3), Xu + (5.3) + the volume
offset, the tangential and the still Xu shift + (5.3); each with its volume error (a
row that lacks a combination gets it run).  The goal
(issue 17): at every T up to 2 the best one cuts Xu alone's count 5x or more with a
volume error of at most 1 %.  Writes ``interface_failure.json/.png``.

``--couette``: ``layered-couette`` (the flat interface at y = 0.5 that must not move)
at viscosity ratio 10 and 200 (``--ratios``) to t = 20 at each ``--nx``, for every Φ
variant with the free and with the tangential Xu shift, and for the still shift with
(5.3): the zero level's offset from y = 0.5 (final and largest, in dx; goal 0.1 dx), the particles that
changed phase (goal 0), the velocity profile's L2 error (goal: that of the run without
correction with the same shift: ``none``).  The tangential shift is the scene's default.
Writes ``interface_couette.json``.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import time

import numpy as np

from common import RESULTS, write_json

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from isph_jax import SimulationError, build_scene, run_scene  # noqa: E402
from isph_jax.operators import (correction_matrix, fluid_pairs, gradient,  # noqa: E402
                                pair_geometry)

SCENES = {
    "tg-transport": dict(nx=50),
    "single-vortex": dict(nx=40, steps=400, dt=0.0025),
    "zalesak": dict(nx=40, steps=1000, dt=0.001),
    "two-phase-cavity": dict(nx=24, t_end=8.0),
    "rayleigh-taylor": dict(nx=24, t_end=3.0),
    "rising-bubble": dict(nx=20, t_end=3.0),
}
QUICK = {
    "tg-transport": dict(nx=20, steps=40, dt=0.005),
    "single-vortex": dict(nx=20, steps=40, dt=0.005),
    "zalesak": dict(nx=20, steps=100, dt=0.005),
    "two-phase-cavity": dict(nx=16, t_end=0.5),
    "rayleigh-taylor": dict(nx=16, t_end=0.5),
    "rising-bubble": dict(nx=16, t_end=0.3),
}
# Every field of the correction is set, so a variant means the same on every scene
# (rising-bubble's own default is conservative + re-distanced)
_PLAIN = dict(phi_correction=True, phi_order=1, phi_conservative=False, redistance_every=0)
PHI = {
    "none": dict(phi_correction=False),
    "taylor": _PLAIN,
    "conservative": dict(_PLAIN, phi_conservative=True),
    "taylor+redist": dict(_PLAIN, redistance_every=10),
    "conservative+redist": dict(_PLAIN, phi_conservative=True, redistance_every=10),
    "taylor2": dict(_PLAIN, phi_order=2),
}
LAWS = ("xu", "fickian")
FORMS = ("free", "tangential")
# The still form (no shift within the kernel support of Phi = 0) with Φ uncorrected and
# with (5.3) only: no shift reaches the band where Φ's sign could change, so the volume
# keeps without the offset (the offset is 0), and a re-distancing or second-order step
# has no shift to follow there.
COMBOS = (list(itertools.product(LAWS, FORMS, PHI))
          + list(itertools.product(LAWS, ("still",), ("none", "taylor"))))
KEYS = ("misclassified", "misclassified_deep", "volume_error_max", "volume_error_final",
        "E_V_final", "interface_outliers", "heavy_front_t3", "light_front_t3",
        "rise_velocity_max", "rise_velocity_max_t", "centroid_y_end", "circularity_min",
        "cg_iters_mean", "wall_s", "ms_per_step")


def grad_phi_drift(setup, state):
    """(mean, max) of ``| |grad Phi| - 1 |`` over fluid particles with ``|Phi| < 2 dx``,
    with the renormalised gradient (2.6) over fluid neighbours at the final positions."""
    p = pair_geometry(state.x, state.nbrs.idx, domain=setup.domain, kernel=setup.kernel)
    p = fluid_pairs(p, state.fluid)
    g = gradient(state.phi, p, volume=state.volume, correction=correction_matrix(p, volume=state.volume))
    e = np.abs(np.linalg.norm(np.asarray(g), axis=1) - 1.0)
    near = np.asarray(state.fluid) & (np.abs(np.asarray(state.phi)) < 2 * setup.dx)
    return float(e[near].mean()), float(e[near].max())


def one(scene, params, law, form, phi):
    kw = dict(params, shifting=law, shift_interface=form, **PHI[phi])
    row = {"scene": scene, "params": params, "shifting": law, "shift_interface": form, "phi": phi}
    setup, _ = build_scene(scene, **kw)
    if hasattr(setup.case.solver, "viscous_stress") and setup.case.phases[1:]:
        row["viscous_stress"] = setup.case.solver.viscous_stress  # the scene's own choice
    t0 = time.perf_counter()
    try:
        state, m = run_scene(setup, figures=False)
    except SimulationError as e:
        return {**row, "status": "failed", "error": type(e).__name__, "step": e.step,
                "quantity": e.quantity, "message": str(e).splitlines()[0]}
    mean, mx = grad_phi_drift(setup, state)
    return {**row, "status": "ok", **{k: m[k] for k in KEYS if k in m},
            "grad_phi_drift_mean": mean, "grad_phi_drift_max": mx,
            "run_s": time.perf_counter() - t0}


def figure(rows, out_dir):
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    combos = list(dict.fromkeys((r["shifting"], r["shift_interface"]) for r in rows))
    phis = list(PHI)
    panels = (("misclassified", "misclassified (0 drawn at 0.5)", True),
              ("volume_error_max", "max volume error |1 - V_n|", True),
              ("grad_phi_drift_mean", "mean | |grad Phi| - 1 | near Phi = 0", True))
    fig, axes = plt.subplots(len(panels), len(scenes), figsize=(3.2 * len(scenes), 8.5),
                             constrained_layout=True, squeeze=False)
    width = 0.8 / len(combos)
    for c, scene in enumerate(scenes):
        for r_, (key, label, log) in enumerate(panels):
            ax = axes[r_, c]
            for k, (law, form) in enumerate(combos):
                vals = []
                for phi in phis:
                    row = next((r for r in rows if r["scene"] == scene and r["shifting"] == law
                                and r["shift_interface"] == form and r["phi"] == phi), None)
                    v = np.nan if row is None or row["status"] != "ok" else row.get(key, np.nan)
                    vals.append(np.nan if v is None else max(float(v), 0.5 if key == "misclassified" else 1e-6))
                ax.bar(np.arange(len(phis)) + k * width, vals, width, label=f"{law}/{form}")
            if log:
                ax.set_yscale("log")
            ax.set_xticks(np.arange(len(phis)) + 0.4 - width / 2)
            ax.set_xticklabels(phis, rotation=60, fontsize=6)
            if c == 0:
                ax.set_ylabel(label, fontsize=7)
            if r_ == 0:
                ax.set_title(scene, fontsize=9)
    axes[0, 0].legend(fontsize=6)
    fig.savefig(os.path.join(out_dir, "interface_methods.png"), dpi=130)
    plt.close(fig)


BEST = {"xu": dict(shifting="xu", phi_correction=False),
        "xu+taylor": dict(shifting="xu", phi_correction=True),
        "xu+conservative": dict(shifting="xu", phi_correction=True, phi_conservative=True),
        "xu/tangential+taylor": dict(shifting="xu", shift_interface="tangential",
                                     phi_correction=True),
        "xu/still+taylor": dict(shifting="xu", shift_interface="still", phi_correction=True),
        "xu/still+conservative": dict(shifting="xu", shift_interface="still",
                                       phi_correction=True, phi_conservative=True)}


def failure_outputs(rows, out_dir, *, dt, command):
    """``interface_failure.png`` and ``.json`` from the failure rows."""
    nxs = sorted({x["nx"] for x in rows})
    fig, axes = plt.subplots(1, len(nxs), figsize=(5.5 * len(nxs), 4), constrained_layout=True,
                             squeeze=False)
    for ax, nx in zip(axes[0], nxs):
        r = [x for x in rows if x["nx"] == nx]
        T = [x["t_reverse"] for x in r]
        for (name, style) in zip(BEST, ("r-s", "b-^", "g-o", "m-D", "k-v", "c--x")):
            ax.plot(T, [max(x[name], 0.5) if name in x else np.nan for x in r], style,
                    label=name)
        ax.set_yscale("log")
        ax.set_xlabel("reversal time  steps x dt")
        ax.set_ylabel("misclassified particles (0 drawn at 0.5)")
        ax.set_title(f"tg-transport, nx = {nx}, dt = {dt}")
        ax.legend(fontsize=7)
    fig.savefig(os.path.join(out_dir, "interface_failure.png"), dpi=130)
    plt.close(fig)
    write_json("interface_failure.json", {"rows": rows, "combinations": BEST, "command": command},
               out_dir)


def failure(out_dir, quick):
    nxs = (20,) if quick else (50, 100)
    dt = 0.005 if quick else 0.00125
    times = (0.25, 0.5) if quick else (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0)
    path = os.path.join(out_dir, "interface_failure.json")
    rows = json.load(open(path))["rows"] if os.path.exists(path) and not quick else []
    for nx in nxs:
        for T in times:
            steps = int(round(T / dt))
            row = next((r for r in rows if (r["nx"], r["t_reverse"], r.get("dt")) == (nx, T, dt)),
                       None)
            if row is None:
                row = {"nx": nx, "t_reverse": T, "steps": steps, "dt": dt}
                rows.append(row)
            missing = [name for name in BEST if name not in row]
            if not missing:  # a stopped study goes on where it stopped
                continue
            for name in missing:
                _, m = run_scene("tg-transport", nx=nx, dt=dt, steps=steps, figures=False,
                                 **BEST[name])
                row[name] = m["misclassified"]
                row[f"{name}_deep"] = m["misclassified_deep"]
                row[f"{name}_exact_count_change"] = m["exact_count_change"]
                row[f"{name}_volume_error_max"] = m["volume_error_max"]
                row[f"{name}_wall_s"] = m["wall_s"]
            rows.sort(key=lambda r: (r["nx"], r["t_reverse"]))
            print("failure", row, flush=True)
            # written after every row: a stopped study keeps what it measured
            failure_outputs(rows, out_dir, dt=dt, command="python benchmarks/interface_methods.py"
                            " --failure" + (" --quick" if quick else ""))
    return rows


COUETTE = {**{f"xu/free {k}": dict(PHI[k], shifting="xu", shift_interface="free") for k in PHI},
           **{f"xu/tangential {k}": dict(PHI[k], shift_interface="tangential") for k in PHI},
           "xu/still taylor": dict(PHI["taylor"], shift_interface="still")}
COUETTE_KEYS = ("interface_offset_dx", "interface_offset_max_dx", "changed_phase",
                "profile_l2_error", "profile_max_error", "mean_height_drift", "wall_s")


def couette(out_dir, quick, nxs, variants=None, ratios=(10.0, 200.0)):
    t_end = 1.0 if quick else 20.0
    nxs = (16,) if quick else nxs
    path = os.path.join(out_dir, "interface_couette.json")

    def stored():
        return json.load(open(path))["rows"] if os.path.exists(path) and not quick else []

    key = lambda r: (r["viscosity_ratio"], r["nx"], r["variant"])  # noqa: E731
    done = {key(r) for r in stored()}
    mine = []

    def merged():  # re-read before writing: studies of other variants may run beside this one
        ours = {key(r) for r in mine}
        order = list(COUETTE)
        rank = lambda v: order.index(v) if v in order else len(order)  # noqa: E731
        return sorted([r for r in stored() if key(r) not in ours] + mine,
                      key=lambda r: (r["nx"], r["viscosity_ratio"], rank(r["variant"])))

    for nx in nxs:
        for ratio in ratios:
            for name, kw in COUETTE.items():
                if (ratio, nx, name) in done or name not in (variants or COUETTE):
                    continue
                _, m = run_scene("layered-couette", nx=nx, viscosity_ratio=ratio, t_end=t_end,
                                 figures=False, **kw)
                row = {"viscosity_ratio": ratio, "nx": nx, "variant": name,
                       **{k: m[k] for k in COUETTE_KEYS}}
                mine.append(row)
                print("couette", row, flush=True)
                write_json("interface_couette.json",
                           {"rows": merged(), "t_end": t_end, "variants": COUETTE,
                            "command": "python benchmarks/interface_methods.py --couette"
                            + (" --quick" if quick else "")}, out_dir)
    return merged()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=tuple(SCENES))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--failure", action="store_true", help="the failure chart instead")
    ap.add_argument("--couette", action="store_true", help="the layered-couette study instead")
    ap.add_argument("--nx", default="40", help="--couette: resolutions, comma-separated")
    ap.add_argument("--variants", help="--couette: only these variants, comma-separated"
                    f" (of {', '.join(COUETTE)})")
    ap.add_argument("--ratios", default="10,200",
                    help="--couette: viscosity ratios, comma-separated (of 10, 200)")
    ap.add_argument("--out", default=RESULTS)
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    if a.failure:
        return failure(a.out, a.quick)
    if a.couette:
        variants = a.variants.split(",") if a.variants else None
        unknown = set(variants or ()) - set(COUETTE)
        if unknown:
            ap.error(f"--variants: unknown {sorted(unknown)}; allowed: {', '.join(COUETTE)}")
        ratios = tuple(float(r) for r in a.ratios.split(","))
        if set(ratios) - {10.0, 200.0}:
            ap.error(f"--ratios: {a.ratios!r}; allowed: 10, 200")
        return couette(a.out, a.quick, tuple(int(n) for n in a.nx.split(",")), variants, ratios)
    sizes = QUICK if a.quick else SCENES
    path = os.path.join(a.out, "interface_methods.json")
    rows = json.load(open(path))["rows"] if os.path.exists(path) else []
    key = lambda r: (r["scene"], json.dumps(r["params"], sort_keys=True), r["shifting"],  # noqa: E731
                     r["shift_interface"], r["phi"])
    done = {key(r) for r in rows}
    command = "python benchmarks/interface_methods.py" + (" --quick" if a.quick else "")
    for scene, params in sizes.items():
        if a.only not in (None, scene):
            continue
        for law, form, phi in COMBOS:
            probe = {"scene": scene, "params": params, "shifting": law, "shift_interface": form,
                     "phi": phi}
            if key(probe) in done:
                continue
            row = one(scene, params, law, form, phi)
            rows.append(row)
            print("interface", {k: (round(v, 5) if isinstance(v, float) else v)
                                for k, v in row.items() if k != "params"}, flush=True)
            write_json("interface_methods.json", {"rows": rows, "phi_variants": PHI,
                                                  "command": command}, a.out)
    figure(rows, a.out)
    write_json("interface_methods.json", {"rows": rows, "phi_variants": PHI, "command": command},
               a.out)
    return rows


if __name__ == "__main__":
    main()
