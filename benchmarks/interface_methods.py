"""Interface methods side by side: every shifting law x interface-aware form x
Φ-correction variant on the six interface scenes, at reduced size.

    python benchmarks/interface_methods.py [--only SCENE] [--quick]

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
The same methods over the reversal time: ``interface_failure.py``; on layered-couette:
``interface_couette.py``.
"""
from __future__ import annotations

import itertools
import json
import time

import numpy as np

from common import cli, command, pyplot, read_json, save_figure, write_json

from isph_jax import SimulationError, build_scene, run_scene
from isph_jax.operators import correction_matrix, fluid_pairs, gradient, pair_geometry

plt = pyplot()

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
    save_figure(fig, out_dir, "interface_methods.png", dpi=130)


def study(a, scene):
    """Every combination on ``scene`` not yet in the JSON (an interrupted study goes on
    where it stopped); the JSON after every run, the figure at the end."""
    sizes = QUICK if a.quick else SCENES
    rows = (read_json("interface_methods.json", a.out) or {}).get("rows", [])
    key = lambda r: (r["scene"], json.dumps(r["params"], sort_keys=True), r["shifting"],  # noqa: E731
                     r["shift_interface"], r["phi"])
    done = {key(r) for r in rows}
    cmd = command("interface_methods.py", *(["--quick"] if a.quick else []))
    for law, form, phi in COMBOS:
        probe = {"scene": scene, "params": sizes[scene], "shifting": law,
                 "shift_interface": form, "phi": phi}
        if key(probe) in done:
            continue
        row = one(scene, sizes[scene], law, form, phi)
        rows.append(row)
        print("interface", {k: (round(v, 5) if isinstance(v, float) else v)
                            for k, v in row.items() if k != "params"}, flush=True)
        write_json("interface_methods.json", {"rows": rows, "phi_variants": PHI,
                                              "command": cmd}, a.out)
    figure(rows, a.out)
    return write_json("interface_methods.json", {"rows": rows, "phi_variants": PHI,
                                                 "command": cmd}, a.out)


def main(argv=None):
    return cli(__doc__, {s: (lambda a, s=s: study(a, s)) for s in SCENES}, argv)


if __name__ == "__main__":
    main()
