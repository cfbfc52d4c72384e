"""Speed against accuracy on the lid-driven cavity (Re = 100, to t = 10) against Ghia et
al. (1982): this engine and its peers side by side, in one run on one machine.

    python benchmarks/speed_accuracy_cavity.py [--quick] [--nx 25,50] [--peer-nx 25,50]
        [--pysph-venv DIR] [--jaxsph-venv DIR --jaxsph-checkout DIR]

This engine's ``cavity`` at its defaults and PySPH's ``cavity`` example (its
transport-velocity default ``tvf`` and ``edac``, through ``peers/pysph_cavity.py``), nx
in {25, 50}, both run to the same t = 10 (PySPH's example end time; this engine's
steady-state stop is switched off), errors = RMS of u(0.5, y) and v(x, 0.5) at Ghia's 17
points; and JAX-SPH's cavity recipe (``validation/ldc2d.sh``: a relaxation, then
transport-velocity WCSPH from the relaxed state, through ``peers/jaxsph_cavity.py``),
run to the same t = 10 instead of its t = 20.
Writes ``speed_accuracy_cavity.json/.png``.
(How the peers run and are timed: ``speed_chart.py``.)
"""
from __future__ import annotations

import json
import os

from common import PEERS, cli, write_json
from speed_chart import _installed, jaxsph_points, peer_options, plot, pysph_points

from isph_jax import run_scene


def cavity_points(nxs, t_end):
    rows = []
    for nx in nxs:
        _, m = run_scene("cavity", re=100.0, nx=nx, t_end=t_end, steady_tol=0.0, figures=False)
        row = {"code": "isph-jax", "method": "ISPH + Xu, float64 (defaults)", "nx": nx,
               "n_particles": m["n_particles"], "steps": m["steps_total"], "t_end": m["t_end"],
               **{k: m[k] for k in ("ghia_u_rms", "ghia_v_rms", "ghia_u_max", "ghia_v_max",
                                    "wall_s", "compile_s")}}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def chart(a):
    t_end = 0.5 if a.quick else 10.0
    nxs = [16] if a.quick else [int(v) for v in a.nx.split(",")]
    rows = cavity_points(nxs, t_end)
    skipped = {}
    ghia = os.path.join(os.path.dirname(os.path.dirname(PEERS)), "isph_jax", "scenes",
                        "ghia1982.json")
    peer_nxs = [int(v) for v in a.peer_nx.split(",")]
    if a.quick:
        skipped["peers"] = "--quick runs this engine only"
    else:
        if _installed(a.pysph_venv, "pysph"):
            rows += pysph_points(a.pysph_venv, "pysph_cavity.py",
                                 {"tvf": "transport-velocity WCSPH", "edac": "EDAC"},
                                 peer_nxs, ("--tf", str(t_end), "--ghia", ghia))
        else:
            skipped["PySPH"] = f"no PySPH in {a.pysph_venv} (benchmarks/peers/install_pysph.sh)"
        rows += jaxsph_points(a, "jaxsph_cavity.py", peer_nxs,
                              ("--tf", str(t_end), "--ghia", ghia), skipped)
    write_json("speed_accuracy_cavity.json", {"case": {"scene": "cavity", "re": 100.0, "t_end": t_end},
                                              "rows": rows, "skipped": skipped}, out_dir=a.out)
    plot(rows, os.path.join(a.out, "speed_accuracy_cavity.png"),
         panels=(("ghia_u_rms", "RMS error vs Ghia, u(0.5, y)"),
                 ("ghia_v_rms", "RMS error vs Ghia, v(x, 0.5)")),
         title=f"lid-driven cavity Re = 100, t = {t_end:g}")


def main(argv=None):
    return cli(__doc__, {"chart": chart}, argv,
               options=lambda ap: peer_options(ap, nx="25,50", peer_nx="25,50"))


if __name__ == "__main__":
    main()
