"""Interface methods over the reversal time: misclassified particles on tg-transport.

    python benchmarks/interface_failure.py [--quick]

The failure chart of ``benchmarks/reversal_study.py --only failure``
redrawn for the best combinations: misclassified particles against the reversal time
(``steps x dt``, dt = 0.00125, T = 0.25 ... 2) on ``tg-transport`` at nx = 50 and 100,
for Xu alone (the colour carried), the paper's Xu + (5.3), Xu + (5.3) + the volume
offset, the tangential and the still Xu shift + (5.3); each with its volume error (a
row that lacks a combination gets it run).  The goal
(issue 17): at every T up to 2 the best one cuts Xu alone's count 5x or more with a
volume error of at most 1 %.  Writes ``interface_failure.json/.png``.
"""
from __future__ import annotations

import json
import os

import numpy as np

from common import cli, command, pyplot, save_figure, write_json

from isph_jax import run_scene

plt = pyplot()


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
    save_figure(fig, out_dir, "interface_failure.png", dpi=130)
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
            failure_outputs(rows, out_dir, dt=dt,
                            command=command("interface_failure.py",
                                            *(["--quick"] if quick else [])))
    return rows


def main(argv=None):
    return cli(__doc__, {"failure": lambda a: failure(a.out, a.quick)}, argv)


if __name__ == "__main__":
    main()
