"""Hysing et al.'s (2009) rising bubble, test case 1, against the reference, measured.

    python benchmarks/rising_bubble.py [--quick]

* ``bubble``: ``rising-bubble`` (Hysing et al. 2009, test 1) to t = 3 at nx = 20, 40,
  80, with and without the Φ correction: the maximum rise velocity and its time, the
  centroid at t = 3, the minimum circularity, against the reference; the circularity
  also from the zero contour of Φ in 60 frames, of all its pieces and of the largest
  alone (the per-step one sums Φ's smoothed delta, which reads the perimeter only
  while Φ stays a distance); wall time.
  ``rising_bubble.json/.png``, ``rising_bubble/``.
"""
from __future__ import annotations

import os
import shutil
import tempfile

import numpy as np

from common import cli, command, failure_row, pyplot, write_json

from isph_jax import SimulationError, build_scene, run_scene
from isph_jax.io import read_trajectory

plt = pyplot()


BUBBLE_KEYS = ("n_fluid", "steps_total", "dt", "rise_velocity_max", "rise_velocity_max_t",
               "rise_velocity_max_error", "centroid_y_t3", "centroid_y_t3_error",
               "circularity_min", "circularity_min_t", "volume_error_max", "volume_error_final",
               "cg_iters_mean", "wall_s", "ms_per_step")


def contour_circularity(frame, fluid):
    """``2 sqrt(pi A) / P`` of the zero contour of Φ over the fluid particles (a
    Delaunay triangulation): (all contours, A their enclosed area; the largest contour
    alone, the bubble without the particles shed from it)."""
    import matplotlib.tri as mtri

    x, phi = np.asarray(frame["x"])[fluid], np.asarray(frame["phi"])[fluid]
    fig, ax = plt.subplots()
    cs = ax.tricontour(mtri.Triangulation(x[:, 0], x[:, 1]), phi, levels=[0.0])
    parts = []
    for seg in cs.allsegs[0]:
        per = float(np.sum(np.linalg.norm(np.diff(seg, axis=0), axis=1)))
        area = 0.5 * abs(float(np.sum(seg[:-1, 0] * seg[1:, 1] - seg[1:, 0] * seg[:-1, 1])))
        parts.append((area, per))
    plt.close(fig)
    if not parts:
        return float("nan"), float("nan")
    area, per = sum(a for a, _ in parts), sum(p for _, p in parts)
    big = max(parts)
    return 2.0 * np.sqrt(np.pi * area) / per, 2.0 * np.sqrt(np.pi * big[0]) / big[1]


def bubble(out_dir, quick):
    from isph_jax.scenes.rising_bubble import REFERENCE

    nxs, t_end = ((16,), 0.5) if quick else ((20, 40, 80), 3.0)
    rows, hists = [], {}
    for nx in nxs:
        for pc in (True, False):
            steps = build_scene("rising-bubble", nx=nx, t_end=t_end)[0].n_steps
            with tempfile.TemporaryDirectory() as tmp:
                try:
                    _, m = run_scene("rising-bubble", nx=nx, t_end=t_end, phi_correction=pc,
                                     out=tmp, figures=nx == nxs[-1] and pc,
                                     save_every=max(1, steps // 60))
                except SimulationError as e:
                    rows.append({"nx": nx, "phi_correction": pc, **failure_row(e)})
                    print("bubble", rows[-1], flush=True)
                    continue
                tr = read_trajectory(os.path.join(tmp, "trajectory.h5"))
                h = tr["history"]
                fluid = np.asarray(tr["kind"]) == 0 if "kind" in tr else None
                if nx == nxs[-1] and pc:
                    dest = os.path.join(out_dir, "rising_bubble", f"nx{nx}")
                    os.makedirs(dest, exist_ok=True)
                    for f in m.get("figures", []):
                        shutil.copy(os.path.join(tmp, f), dest)
            t = np.arange(1, len(h["rise_velocity"]) + 1) * m["dt"]
            hists[(nx, pc)] = (t, h["rise_velocity"], h["centroid_y"], h["circularity"])
            row = {"nx": nx, "phi_correction": pc, "status": "ok", **{k: m.get(k) for k in BUBBLE_KEYS}}
            if fluid is not None:
                frames = [{"x": tr["x"][i], "phi": tr["phi"][i]} for i in range(len(tr["step"]))]
                circ = np.array([contour_circularity(f, fluid) for f in frames])
                i, j = int(np.nanargmin(circ[:, 0])), int(np.nanargmin(circ[:, 1]))
                row.update(contour_circularity_min=float(circ[i, 0]),
                           contour_circularity_min_t=float(tr["step"][i] * m["dt"]),
                           main_contour_circularity_min=float(circ[j, 1]),
                           main_contour_circularity_min_t=float(tr["step"][j] * m["dt"]))
            rows.append(row)
            print("bubble", row, flush=True)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    for (nx, pc), (t, u, y, c) in hists.items():
        style = "-" if pc else "--"
        lab = f"nx = {nx}, Φ correction {'on' if pc else 'off'}"
        for ax, v in zip(axes, (u, y, c)):
            ax.plot(t, v, style, lw=1, label=lab)
    axes[0].plot([REFERENCE["rise_velocity_max_t"]], [REFERENCE["rise_velocity_max"]], "k*",
                 ms=10, label="Hysing et al. max")
    axes[1].plot([3.0], [REFERENCE["centroid_y_t3"]], "k*", ms=10)
    axes[2].plot([REFERENCE["circularity_min_t"]], [REFERENCE["circularity_min"]], "k*", ms=10)
    for ax, lab in zip(axes, ("rise velocity", "centroid y", "circularity (delta sum)")):
        ax.set_xlabel("t")
        ax.set_ylabel(lab)
    axes[0].legend(fontsize=6)
    fig.savefig(os.path.join(out_dir, "rising_bubble.png"), dpi=150)
    write_json("rising_bubble.json", {"scene": "rising-bubble", "t_end": t_end,
                                      "reference": REFERENCE, "rows": rows,
                                      "command": command("rising_bubble.py", "--only", "bubble")},
               out_dir)
    return rows


def main(argv=None):
    return cli(__doc__, {"bubble": lambda a: bubble(a.out, a.quick)}, argv)


if __name__ == "__main__":
    main()
