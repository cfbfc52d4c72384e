"""Rayleigh–Taylor: the fronts with and without the Φ correction, the linear growth rate
against theory, and PySPH's own example side by side, measured.

    python benchmarks/rayleigh_taylor.py [--only rt|growth|peer] [--quick] [--pysph-venv DIR] [--pysph-from DIR]

* ``rt``: ``rayleigh-taylor`` (amplitude 0.15) at nx = 50 to t = 5, with and without
  the Φ correction: the fronts at t = 1..5 and their history, the phase volume error,
  the interface sharpness measure, wall time; snapshots.  ``rayleigh_taylor.json/.png``,
  ``rayleigh_taylor/``.
* ``growth``: the small-amplitude variant (0.01) at nx = 50 and 100 to t = 2.5: the
  growth rate fitted to the interface amplitude against the viscous linear rate.
  ``rt_growth.json/.png``.
* ``peer``: ``rayleigh-taylor`` at nx = 50 to t = 5 (its defaults, Φ correction on) and
  PySPH's own ``rayleigh_taylor`` example (nx = 50 is fixed in it; its TVF weakly
  compressible scheme; ``peers/pysph_rt.py`` in PySPH's environment, ``--pysph-venv``,
  made by ``peers/install_pysph.sh``), one after the other in one command: the fronts
  against time side by side, and each code's wall time (this engine's: the whole
  ``run_scene`` call, its compilation included; PySPH's: its "Run took", after its
  Cython build).  ``--pysph-from DIR`` reads PySPH's fronts from an earlier run's
  output folder instead (its wall time is then not measured).  ``rt_pysph.json/.png``.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
import time

import numpy as np

from common import PEERS, cli, command, pyplot, write_json

from isph_jax import run_scene
from isph_jax.io import read_trajectory

plt = pyplot()


RT_KEYS = ("n_fluid", "steps_total", "dt", "volume_error_max", "volume_error_final",
           "interface_outliers", "cg_iters_mean", "cg_iters_max", "wall_s", "ms_per_step")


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
                                        "command": command("rayleigh_taylor.py", "--only", "rt")},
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
                                  "command": command("rayleigh_taylor.py", "--only", "growth")},
               out_dir)
    return rows


def peer(out_dir, quick, pysph_venv, pysph_from=None):
    t_end, every = (0.05, 0.01) if quick else (5.0, 0.1)
    py = os.path.join(pysph_venv, "bin", "python")
    if not os.path.exists(py):
        print(f"peer: no PySPH in {pysph_venv} (benchmarks/peers/install_pysph.sh)")
        return None
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        _, m = run_scene("rayleigh-taylor", nx=50, t_end=t_end, out=tmp, figures=False)
        ours_wall = time.perf_counter() - t0
        h = _history(tmp)
    t = np.arange(1, len(h["heavy_front"]) + 1) * m["dt"]
    ours = {"code": "isph-jax", "method": "ISPH + Xu shifting + Φ correction (defaults)",
            "nx": 50, "dt": m["dt"], "steps": m["steps_total"], "wall_s": ours_wall,
            "cg_iters_mean": m["cg_iters_mean"], "volume_error_max": m["volume_error_max"]}
    pick = np.minimum(np.round(np.arange(0.0, t_end + 1e-9, every)[1:] / m["dt"]).astype(int),
                      len(t)) - 1
    ours.update(t=t[pick].tolist(), heavy_front=np.asarray(h["heavy_front"])[pick].tolist(),
                light_front=np.asarray(h["light_front"])[pick].tolist())
    print("peer ours", {k: v for k, v in ours.items() if not isinstance(v, list)}, flush=True)
    cmd = [py, os.path.join(PEERS, "pysph_rt.py"), "--tf", str(t_end), "--every", str(every)]
    res = subprocess.run(cmd + (["--from", pysph_from] if pysph_from else []),
                         capture_output=True, text=True, check=True)
    theirs = json.loads(res.stdout.strip().splitlines()[-1])
    print("peer PySPH", {k: v for k, v in theirs.items() if not isinstance(v, list)}, flush=True)
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for r, style in ((ours, "-"), (theirs, "--")):
        ax.plot(r["t"], r["heavy_front"], "r" + style, label=f"lowest heavy, {r['code']}")
        ax.plot(r["t"], r["light_front"], "b" + style, label=f"highest light, {r['code']}")
    ax.set_xlabel("t")
    ax.set_ylabel("front height y")
    ax.set_title("Rayleigh-Taylor, nx = 50: isph-jax (ISPH) and PySPH (TVF WCSPH)", fontsize=9)
    ax.legend(fontsize=7)
    fig.savefig(os.path.join(out_dir, "rt_pysph.png"), dpi=150)
    write_json("rt_pysph.json", {"t_end": t_end, "ours": ours, "pysph": theirs,
                                 "pysph_over_ours_wall": (None if theirs["wall_s"] is None
                                                          else theirs["wall_s"] / ours_wall),
                                 "command": command("rayleigh_taylor.py", "--only", "peer")},
               out_dir)
    return ours, theirs


def _options(ap):
    ap.add_argument("--pysph-venv", default=os.path.expanduser("~/.cache/isph_jax_peers/pysph"))
    ap.add_argument("--pysph-from", default=None,
                    help="peer: read PySPH's fronts from the output folder of an earlier "
                         "(possibly stopped) run instead of running it")


def main(argv=None):
    return cli(__doc__, {"rt": lambda a: rt(a.out, a.quick),
                         "growth": lambda a: growth(a.out, a.quick),
                         "peer": lambda a: peer(a.out, a.quick, a.pysph_venv, a.pysph_from)},
               argv, options=_options)


if __name__ == "__main__":
    main()
