"""Hysing et al.'s (2009) rising bubble, test cases 1 and 2, against the reference.

    python benchmarks/rising_bubble.py [--only bubble|test2] [--nx N ...] [--variant V ...] [--quick]

* ``bubble``: ``rising-bubble`` (Hysing et al. 2009, test 1) to t = 3 at nx = 20, 40,
  80, with and without the Φ correction: the maximum rise velocity and its time, the
  centroid at t = 3, the minimum circularity, against the reference; the circularity
  also from the zero contour of Φ in 60 frames, of all its pieces and of the largest
  alone (the per-step one sums Φ's smoothed delta, which reads the perimeter only
  while Φ stays a distance); wall time.
  ``rising_bubble.json/.png``, ``rising_bubble/``.
* ``test2``: test case 2 (density ratio 1000, ``test=2``) the same way at nx = 20, 40,
  80 (``--nx``), with the scene's explicit viscous step and with ``viscous=implicit``
  (``--variant``), with and without the Φ correction (``--phi on off``), plus the
  second rise-velocity maximum, at t = 3 the bubble particles cut from its main body
  (clusters within 1.5 dx), and about 200 points of each history (``history``).
  ``rising_bubble_test2.json``, ``rising_bubble_test2_nx*.png``, ``rising_bubble/test2_*``.
"""
from __future__ import annotations

import os
import shutil
import tempfile

import numpy as np

from common import cli, command, failure_row, pyplot, read_json, write_json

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


def satellites(x, phi, fluid, dx) -> dict:
    """The bubble's particles (Φ < 0) cut from its main body: clusters of bubble
    particles linked within 1.5 dx; returns the number of clusters and the fraction of
    bubble particles outside the largest."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pts = np.asarray(x)[fluid & (np.asarray(phi) < 0)]
    if len(pts) == 0:
        return {"clusters": 0, "detached_fraction": float("nan")}
    pairs = cKDTree(pts).query_pairs(1.5 * dx, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                       shape=(len(pts), len(pts)))
    n, labels = connected_components(graph, directed=False)
    sizes = np.bincount(labels)
    return {"clusters": int(n), "detached_fraction": float(1.0 - sizes.max() / len(pts))}


def run_row(nx, t_end, pc, out_dir, *, keep_figures, extra=None, tag=""):
    """One rising-bubble run: its row (the benchmark quantities, the contour
    circularities over 60 frames, the detached particles at the end) and its history
    (t, rise velocity, centroid, circularity), or a failure row and None."""
    extra = dict(extra or {})
    steps = build_scene("rising-bubble", nx=nx, t_end=t_end, **extra)[0].n_steps
    label = {"nx": nx, "phi_correction": pc, **extra}
    with tempfile.TemporaryDirectory() as tmp:
        try:
            _, m = run_scene("rising-bubble", nx=nx, t_end=t_end, phi_correction=pc, out=tmp,
                             figures=keep_figures, save_every=max(1, steps // 60), **extra)
        except SimulationError as e:
            row = {**label, **failure_row(e)}
            print("bubble", row, flush=True)
            return row, None
        tr = read_trajectory(os.path.join(tmp, "trajectory.h5"))
        h = tr["history"]
        fluid = np.asarray(tr["kind"]) == 0 if "kind" in tr else None
        if keep_figures:
            dest = os.path.join(out_dir, "rising_bubble", f"{tag}nx{nx}")
            os.makedirs(dest, exist_ok=True)
            for f in m.get("figures", []):
                shutil.copy(os.path.join(tmp, f), dest)
    t = np.arange(1, len(h["rise_velocity"]) + 1) * m["dt"]
    keys = BUBBLE_KEYS + tuple(k for k in ("rise_velocity_max2", "rise_velocity_max2_t",
                                           "rise_velocity_max2_error", "visc_cg_iters_mean")
                               if k in m)
    row = {**label, "status": "ok", **{k: m.get(k) for k in keys}}
    if fluid is not None:
        frames = [{"x": tr["x"][i], "phi": tr["phi"][i]} for i in range(len(tr["step"]))]
        circ = np.array([contour_circularity(f, fluid) for f in frames])
        i, j = int(np.nanargmin(circ[:, 0])), int(np.nanargmin(circ[:, 1]))
        row.update(contour_circularity_min=float(circ[i, 0]),
                   contour_circularity_min_t=float(tr["step"][i] * m["dt"]),
                   main_contour_circularity_min=float(circ[j, 1]),
                   main_contour_circularity_min_t=float(tr["step"][j] * m["dt"]))
        row.update(satellites(frames[-1]["x"], frames[-1]["phi"], fluid, 1.0 / nx))
    print("bubble", row, flush=True)
    return row, (t, h["rise_velocity"], h["centroid_y"], h["circularity"])


def history_figure(hists, reference, path, label):
    """Rise velocity, centroid and circularity against t, the reference's scalars as
    stars."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    for key, (t, u, y, c) in hists.items():
        style = "-" if key[1] else "--"
        for ax, v in zip(axes, (u, y, c)):
            ax.plot(t, v, style, lw=1, label=label(key))
    for k in ("rise_velocity_max", "rise_velocity_max2"):
        if k in reference:
            axes[0].plot([reference[f"{k}_t"]], [reference[k]], "k*", ms=10,
                         label="Hysing et al." if k == "rise_velocity_max" else None)
    axes[1].plot([3.0], [reference["centroid_y_t3"]], "k*", ms=10)
    axes[2].plot([reference["circularity_min_t"]], [reference["circularity_min"]], "k*", ms=10)
    for ax, lab in zip(axes, ("rise velocity", "centroid y", "circularity (delta sum)")):
        ax.set_xlabel("t")
        ax.set_ylabel(lab)
    axes[0].legend(fontsize=6)
    fig.savefig(path, dpi=150)
    plt.close(fig)


def bubble(out_dir, quick):
    from isph_jax.scenes.rising_bubble import REFERENCES

    nxs, t_end = ((16,), 0.5) if quick else ((20, 40, 80), 3.0)
    rows, hists = [], {}
    for nx in nxs:
        for pc in (True, False):
            row, hist = run_row(nx, t_end, pc, out_dir, keep_figures=nx == nxs[-1] and pc)
            rows.append(row)
            if hist is not None:
                hists[(nx, pc)] = hist
    history_figure(hists, REFERENCES[1], os.path.join(out_dir, "rising_bubble.png"),
                   lambda k: f"nx = {k[0]}, Φ correction {'on' if k[1] else 'off'}")
    write_json("rising_bubble.json", {"scene": "rising-bubble", "t_end": t_end,
                                      "reference": REFERENCES[1], "rows": rows,
                                      "command": command("rising_bubble.py", "--only", "bubble")},
               out_dir)
    return rows


# test 2's runs: the scene's explicit viscous step (0.125 h^2 / nu of the light phase)
# and an implicit one, whose step is the advective and capillary bound
TEST2_VARIANTS = {"explicit": {}, "implicit": {"viscous": "implicit"}}


def test2(out_dir, quick, nxs=None, variants=None, phi=None):
    """Hysing test 2 at each nx and viscous variant, with and without the Φ correction
    (``phi``: a subset of ``("on", "off")``; ``quick``: with it only)."""
    from isph_jax.scenes.rising_bubble import REFERENCES

    t_end = 0.5 if quick else 3.0
    nxs = nxs or ((16,) if quick else (20, 40, 80))
    variants = variants or (("explicit",) if quick else tuple(TEST2_VARIANTS))
    # rows of runs not repeated here are kept (the parts are run one --nx at a time)
    rows = [] if quick else (read_json("rising_bubble_test2.json", out_dir) or {}).get("rows", [])
    hists = {}
    for nx in nxs:
        for name in variants:
            for pc in [p == "on" for p in (phi or (("on",) if quick else ("on", "off")))]:
                extra = {"test": 2, **TEST2_VARIANTS[name]}
                row, hist = run_row(nx, t_end, pc, out_dir, extra=extra, tag=f"test2_{name}_",
                                    keep_figures=pc and nx == nxs[-1])
                if hist is not None:  # about 200 points of each history, to re-read later
                    k = max(1, len(hist[0]) // 200)
                    row["history"] = {key: [round(float(v), 6) for v in np.asarray(a)[::k]]
                                      for key, a in zip(("t", "rise_velocity", "centroid_y",
                                                         "circularity"), hist)}
                rows = [r for r in rows if (r["nx"], r["viscous_variant"], r["phi_correction"])
                        != (nx, name, pc)] + [{"viscous_variant": name, **row}]
                if hist is not None:
                    hists[(nx, pc, name)] = hist
                write_json("rising_bubble_test2.json", {
                    "scene": "rising-bubble", "test": 2, "t_end": t_end,
                    "reference": REFERENCES[2], "rows": rows,
                    "command": command("rising_bubble.py", "--only", "test2")}, out_dir)
    history_figure(hists, REFERENCES[2],
                   os.path.join(out_dir, f"rising_bubble_test2_nx{'_'.join(map(str, nxs))}.png"),
                   lambda k: f"nx = {k[0]}, {k[2]}, Φ correction {'on' if k[1] else 'off'}")
    return rows


def main(argv=None):
    return cli(__doc__, {"bubble": lambda a: bubble(a.out, a.quick),
                         "test2": lambda a: test2(a.out, a.quick, a.nx, a.variant, a.phi)},
               argv, options=_options)


def _options(ap):
    ap.add_argument("--nx", type=int, nargs="+", default=None, help="test2: resolutions")
    ap.add_argument("--variant", nargs="+", choices=tuple(TEST2_VARIANTS), default=None,
                    help="test2: viscous variants")
    ap.add_argument("--phi", nargs="+", choices=("on", "off"), default=None,
                    help="test2: with (on) and / or without (off) the Φ correction")


if __name__ == "__main__":
    main()
