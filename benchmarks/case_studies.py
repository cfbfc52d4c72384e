"""The two cases written with the public API only, measured.

    python benchmarks/case_studies.py [--only zalesak|couette] [--quick]

* ``zalesak``: the slotted disc after one revolution, and rotated back (``reverse``),
  at nx = 50 and 100, with no shifting / Xu shifting / Xu + Φ correction:
  misclassified particles (and those deeper than 2 dx), the phase-1 volume error, the
  error area against the exact shape.  Writes ``zalesak.json`` and, at nx = 100, the
  figures of each variant under ``zalesak/``.
* ``couette``: the layered Couette flow to t = 20 at viscosity ratios 1, 10 and 200,
  nx = 20, 40, 80, with and without the Φ correction: L2 and max error of the
  row-averaged u(y) against the exact profile and their order in nx, particles that
  changed phase, the drift of Φ's zero level from y = 0.5, all with the paper's free
  shift (``shift_interface="free"``; the scene's default is the tangential shift, which
  ``interface_couette.py`` measures with every Φ correction).  Writes
  ``layered_couette.json``, ``layered_couette.png`` and ``layered_couette/``.
"""
from __future__ import annotations

import os
import shutil
import tempfile

import numpy as np

from common import cli, write_json

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from isph_jax import run_scene  # noqa: E402

VARIANTS = {"none": dict(shifting="none"), "xu": dict(shifting="xu", phi_correction=False),
            "xu+phi": dict(shifting="xu", phi_correction=True)}
ZALESAK_KEYS = ("n_fluid", "n_phase1", "steps_total", "misclassified", "misclassified_deep",
                "misclassified_fraction", "volume_error_max", "volume_error_final",
                "error_area", "error_area_relative", "position_error_max_dx", "wall_s",
                "ms_per_step")
COUETTE_KEYS = ("n_fluid", "steps_total", "dt", "profile_l2_error", "profile_max_error",
                "changed_phase", "misplaced", "interface_offset", "interface_offset_dx",
                "interface_offset_max_dx", "mean_height_drift", "cg_iters_mean",
                "visc_cg_iters_mean", "cg_not_converged", "wall_s", "ms_per_step")


def _keep_figures(m, tmp, dest):
    os.makedirs(dest, exist_ok=True)
    for f in m.get("figures", []):
        shutil.copy(os.path.join(tmp, f), dest)


def zalesak(out_dir, quick):
    nxs, extra = ((30,), dict(steps=800, dt=0.00125)) if quick else ((50, 100), {})
    rows = []
    for nx in nxs:
        for reverse in (False, True):
            for name, var in VARIANTS.items():
                with tempfile.TemporaryDirectory() as tmp:
                    keep = nx == nxs[-1]
                    _, m = run_scene("zalesak", nx=nx, reverse=reverse, out=tmp if keep else None,
                                     **var, **extra)
                    if keep:
                        _keep_figures(m, tmp, os.path.join(
                            out_dir, "zalesak", f"{'reversal' if reverse else 'revolution'}_{name}"))
                row = {"nx": nx, "reverse": reverse, "variant": name,
                       **{k: m[k] for k in ZALESAK_KEYS}}
                rows.append(row)
                print("zalesak", row, flush=True)
    write_json("zalesak.json", {"scene": "zalesak", "rows": rows,
                                "command": "python benchmarks/case_studies.py --only zalesak"},
               out_dir)
    return rows


def _order(rows, key):
    """log2 of the error ratio between successive resolutions (nx doubling)."""
    rows = sorted(rows, key=lambda r: r["nx"])
    return [float(np.log2(a[key] / b[key])) if b[key] > 0 else None
            for a, b in zip(rows[:-1], rows[1:])]


def couette(out_dir, quick):
    nxs, ratios, extra = (((10, 20), (1.0, 200.0), dict(t_end=2.0)) if quick else
                          ((20, 40, 80), (1.0, 10.0, 200.0), {}))
    rows, histories = [], {}
    for ratio in ratios:
        for nx in nxs:
            for pc in (True, False):
                keep = nx == nxs[len(nxs) // 2] and ratio == ratios[-1]
                with tempfile.TemporaryDirectory() as tmp:
                    res_state, m = run_scene("layered-couette", nx=nx, viscosity_ratio=ratio,
                                             phi_correction=pc, shift_interface="free",
                                             out=tmp if keep else None, **extra)
                    if keep:
                        from isph_jax.io import read_trajectory

                        h = read_trajectory(os.path.join(tmp, "trajectory.h5"))["history"]
                        histories[f"phi_correction={pc}"] = (np.arange(h["interface_offset"].size)
                                                             * m["dt"], h["interface_offset"] * nx)
                        _keep_figures(m, tmp, os.path.join(out_dir, "layered_couette",
                                                           f"ratio{ratio:g}_nx{nx}_phi{pc}"))
                row = {"viscosity_ratio": ratio, "nx": nx, "phi_correction": pc,
                       **{k: m[k] for k in COUETTE_KEYS}}
                rows.append(row)
                print("couette", row, flush=True)
    orders = []
    for ratio in ratios:
        for pc in (True, False):
            sel = [r for r in rows if r["viscosity_ratio"] == ratio and r["phi_correction"] == pc]
            orders.append({"viscosity_ratio": ratio, "phi_correction": pc,
                           "nx": [r["nx"] for r in sel],
                           "order_l2": _order(sel, "profile_l2_error"),
                           "order_max": _order(sel, "profile_max_error")})
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    for ratio, col in zip(ratios, ("k", "b", "r")):
        for pc, style in ((True, "-o"), (False, "--s")):
            sel = sorted((r for r in rows if r["viscosity_ratio"] == ratio and r["phi_correction"] == pc),
                         key=lambda r: r["nx"])
            a.loglog([r["nx"] for r in sel], [r["profile_l2_error"] for r in sel], col + style,
                     label=f"ratio {ratio:g}, Φ correction {'on' if pc else 'off'}")
    a.set_xlabel("nx")
    a.set_ylabel("L2 error of u(y) / U")
    a.legend(fontsize=7)
    for label, (t, off) in histories.items():
        b.plot(t, off, label=label)
    b.set_xlabel("t")
    b.set_ylabel("zero level of Φ above y = 0.5 [dx]")
    b.set_title(f"ratio {ratios[-1]:g}, nx = {nxs[len(nxs) // 2]}", fontsize=9)
    b.legend(fontsize=8)
    fig.savefig(os.path.join(out_dir, "layered_couette.png"), dpi=150)
    write_json("layered_couette.json", {"scene": "layered-couette", "t_end": extra.get("t_end", 20.0),
                                        "shift_interface": "free",
                                        "rows": rows, "orders": orders,
                                        "command": "python benchmarks/case_studies.py --only couette"},
               out_dir)
    return rows, orders


def main(argv=None):
    return cli(__doc__, {"zalesak": lambda a: zalesak(a.out, a.quick),
                         "couette": lambda a: couette(a.out, a.quick)}, argv)


if __name__ == "__main__":
    main()
