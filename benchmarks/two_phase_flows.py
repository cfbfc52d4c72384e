"""Two-phase flows with a density jump and gravity (issue 16), measured.

    python benchmarks/two_phase_flows.py [--only hydrostatic|cg|rt|growth] [--quick]

* ``hydrostatic``: ``hydrostatic-column`` (heavy below, density ratio 10 and 1000) to
  t = 1 at nx = 20, 40, 80: the largest fluid speed at t = 1 and over the run, the
  pressure's L2 error against the piecewise-linear exact one, particles that changed
  phase, the drift of Φ's zero level; and, at nx = 20 and 40, the same with the
  one-density pressure gradient ``(1/rho_i) sum_j V_j (p_j - p_i) grad W`` in place of
  the pair-density form the engine uses (why it uses it).  ``hydrostatic.json``.
* ``cg``: CG iterations against the density ratio (1, 2, 10, 100, 1000):
  ``rayleigh-taylor`` at nx = 30 to t = 1 with that ratio (heavy over light: a flow
  that moves), and the column at nx = 40: mean and max iterations, the run's status
  (where it fails: the step and quantity).  ``cg_density_ratio.json``.
* ``rt``: ``rayleigh-taylor`` (amplitude 0.15) at nx = 50 to t = 5, with and without
  the Φ correction: the fronts at t = 1..5 and their history, the phase volume error,
  the interface sharpness measure, wall time; snapshots.  ``rayleigh_taylor.json/.png``,
  ``rayleigh_taylor/``.
* ``growth``: the small-amplitude variant (0.01) at nx = 50 and 100 to t = 2.5: the
  growth rate fitted to the interface amplitude against the viscous linear rate.
  ``rt_growth.json/.png``.
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile

import numpy as np

from common import RESULTS, write_json

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import isph_jax.setup as _setup  # noqa: E402
from isph_jax import SimulationError, run_scene  # noqa: E402
from isph_jax.io import read_trajectory  # noqa: E402

COLUMN_KEYS = ("n_fluid", "steps_total", "dt", "umax_end", "umax_max", "pressure_l2_error",
               "changed_phase", "interface_offset_dx", "interface_offset_max_dx",
               "cg_iters_mean", "cg_iters_max", "wall_s")
RT_KEYS = ("n_fluid", "steps_total", "dt", "volume_error_max", "volume_error_final",
           "interface_outliers", "cg_iters_mean", "cg_iters_max", "wall_s", "ms_per_step")


def one_density_gradient():
    """A context in which cases build with the one-density pressure gradient."""
    class Ctx:
        def __enter__(self):
            self.orig = _setup.flow_chain
            _setup.flow_chain = lambda *a, **k: self.orig(*a, **{**k, "variable_density": False})

        def __exit__(self, *exc):
            _setup.flow_chain = self.orig
    return Ctx()


def _run(scene, **kw):
    """(metrics, None) or (None, failure dict) for a run that stops."""
    try:
        _, m = run_scene(scene, figures=False, **kw)
        return m, None
    except SimulationError as e:
        return None, {"status": "failed", "error": type(e).__name__, "step": e.step,
                      "quantity": e.quantity, "message": str(e).splitlines()[0]}


def hydrostatic(out_dir, quick):
    nxs, ratios = ((16, 24), (10.0, 1000.0)) if quick else ((20, 40, 80), (10.0, 1000.0))
    rows = []
    for form in ("pair density", "one density"):
        for ratio in ratios:
            for nx in nxs:
                if form == "one density" and nx == nxs[-1] and not quick:
                    continue
                if form == "one density":
                    with one_density_gradient():
                        m, fail = _run("hydrostatic-column", nx=nx, density_ratio=ratio)
                else:
                    m, fail = _run("hydrostatic-column", nx=nx, density_ratio=ratio)
                row = {"gradient": form, "density_ratio": ratio, "nx": nx,
                       **(fail or {"status": "ok", **{k: m[k] for k in COLUMN_KEYS}})}
                rows.append(row)
                print("hydrostatic", row, flush=True)
    write_json("hydrostatic.json", {"scene": "hydrostatic-column", "t_end": 1.0, "rows": rows,
                                    "command": "python benchmarks/two_phase_flows.py --only hydrostatic"},
               out_dir)
    return rows


def cg(out_dir, quick):
    ratios = (1.0, 10.0, 1000.0) if quick else (1.0, 2.0, 10.0, 100.0, 1000.0)
    rows = []
    for ratio in ratios:
        for scene, kw in (("rayleigh-taylor", dict(nx=16 if quick else 30, t_end=0.5 if quick else 1.0)),
                          ("hydrostatic-column", dict(nx=16 if quick else 40, t_end=0.5 if quick else 1.0))):
            m, fail = _run(scene, density_ratio=ratio, **kw)
            row = {"scene": scene, "density_ratio": ratio, **kw,
                   **(fail or {"status": "ok", **{k: m[k] for k in ("steps_total", "cg_iters_mean",
                                                                    "cg_iters_max", "cg_not_converged",
                                                                    "umax", "wall_s")
                                                  if k in m}})}
            rows.append(row)
            print("cg", row, flush=True)
    write_json("cg_density_ratio.json", {"rows": rows, "preconditioner": "TwoLevel (default)",
                                         "command": "python benchmarks/two_phase_flows.py --only cg"},
               out_dir)
    return rows


def _history(tmp):
    return read_trajectory(os.path.join(tmp, "trajectory.h5"))["history"]


def rt(out_dir, quick):
    nx, t_end = (20, 2.0) if quick else (50, 5.0)
    rows, hists = [], {}
    for pc in (True, False):
        with tempfile.TemporaryDirectory() as tmp:
            _, m = run_scene("rayleigh-taylor", nx=nx, t_end=t_end, phi_correction=pc, out=tmp)
            h = _history(tmp)
            hists[pc] = (np.arange(1, len(h["heavy_front"]) + 1) * m["dt"], h["heavy_front"],
                         h["light_front"])
            dest = os.path.join(out_dir, "rayleigh_taylor", f"nx{nx}_phi{pc}")
            os.makedirs(dest, exist_ok=True)
            for f in m.get("figures", []):
                shutil.copy(os.path.join(tmp, f), dest)
        fronts = {k: m[k] for k in m if k.startswith(("heavy_front_t", "light_front_t"))}
        row = {"nx": nx, "phi_correction": pc, **{k: m[k] for k in RT_KEYS}, **fronts}
        rows.append(row)
        print("rt", row, flush=True)
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for pc, style in ((True, "-"), (False, "--")):
        t, hf, lf = hists[pc]
        ax.plot(t, hf, "r" + style, label=f"lowest heavy, Φ correction {'on' if pc else 'off'}")
        ax.plot(t, lf, "b" + style, label=f"highest light, Φ correction {'on' if pc else 'off'}")
    ax.set_xlabel("t")
    ax.set_ylabel("front height y")
    ax.set_title(f"Rayleigh-Taylor, density 1.8 / 1, Re = 420, nx = {nx}", fontsize=9)
    ax.legend(fontsize=7)
    fig.savefig(os.path.join(out_dir, "rayleigh_taylor.png"), dpi=150)
    write_json("rayleigh_taylor.json", {"scene": "rayleigh-taylor", "t_end": t_end, "rows": rows,
                                        "command": "python benchmarks/two_phase_flows.py --only rt"},
               out_dir)
    return rows


def growth(out_dir, quick):
    nxs, t_end = ((20,), 1.5) if quick else ((50, 100), 2.5)
    rows, curves = [], {}
    for nx in nxs:
        with tempfile.TemporaryDirectory() as tmp:
            _, m = run_scene("rayleigh-taylor", nx=nx, amplitude=0.01, t_end=t_end, out=tmp,
                             figures=False)
            h = _history(tmp)
        curves[nx] = (np.arange(1, len(h["amplitude"]) + 1) * m["dt"], np.abs(h["amplitude"]),
                      m["growth_fit_b0"], m["growth_rate"])
        row = {"nx": nx, **{k: m[k] for k in ("growth_rate", "growth_rate_linear_theory",
                                              "growth_rate_error", "growth_fit_b0",
                                              "growth_fit_until_t", "steps_total", "wall_s")}}
        rows.append(row)
        print("growth", row, flush=True)
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for nx, (t, b, b0, sig) in curves.items():
        ax.semilogy(t, b, label=f"|b(t)|, nx = {nx}")
        ax.semilogy(t, b0 * np.cosh(sig * t), ":", label=f"fit, sigma = {sig:.3f}")
    theory = rows[0]["growth_rate_linear_theory"]
    t = curves[nxs[0]][0]
    ax.semilogy(t, 0.01 * np.cosh(theory * t), "k--", label=f"linear theory, sigma = {theory:.3f}")
    ax.set_xlabel("t")
    ax.set_ylabel("interface amplitude |b|")
    ax.legend(fontsize=7)
    fig.savefig(os.path.join(out_dir, "rt_growth.png"), dpi=150)
    write_json("rt_growth.json", {"scene": "rayleigh-taylor", "amplitude": 0.01, "t_end": t_end,
                                  "rows": rows,
                                  "command": "python benchmarks/two_phase_flows.py --only growth"},
               out_dir)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("hydrostatic", "cg", "rt", "growth"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=RESULTS)
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    for name, fn in (("hydrostatic", hydrostatic), ("cg", cg), ("rt", rt), ("growth", growth)):
        if a.only in (None, name):
            fn(a.out, a.quick)


if __name__ == "__main__":
    main()
