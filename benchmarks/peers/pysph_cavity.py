"""Run PySPH's ``cavity`` example (lid-driven cavity) and print its centreline errors
against Ghia et al. (1982) as one JSON line.

Runs with the *peer's* interpreter (``install_pysph.sh``), never the project's:

    PEER/bin/python benchmarks/peers/pysph_cavity.py --scheme tvf --nx 50 --tf 10 --ghia FILE

PySPH's example settings otherwise (its ``tvf`` default or ``edac``, c0 = 10, its CFL
step, outputs every 500 steps).  Its own post-processing interpolates u(0.5, y) and
v(x, 0.5) on 101 points, averaged over its last output files (``results.npz``); the
errors are taken at Ghia's 17 points by linear interpolation of that profile, with the
end points on the walls set to the boundary values, as this engine's ``cavity`` does.
``wall_s`` is PySPH's "Run took".
"""
import argparse
import json
import os
import tempfile

from _pysph import run_example


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scheme", default="tvf", choices=("tvf", "edac"))
    ap.add_argument("--nx", type=int, default=50)
    ap.add_argument("--tf", type=float, default=10.0)
    ap.add_argument("--re", type=float, default=100.0)
    ap.add_argument("--ghia", required=True, help="ghia1982.json of isph_jax")
    a = ap.parse_args()
    import numpy as np

    with tempfile.TemporaryDirectory() as out:
        run = run_example("cavity", ["--scheme", a.scheme, "--nx", str(a.nx), "--re", str(a.re),
                                     "--tf", str(a.tf)], out)
        run_s, dt = run["run_s"], run["dt"]
        r = np.load(os.path.join(out, "results.npz"))
        ref = json.load(open(a.ghia))
        key = f"Re{int(a.re)}"
        y, u_ref = np.asarray(ref["u_vertical_centreline"]["y"]), np.asarray(ref["u_vertical_centreline"][key])
        x, v_ref = np.asarray(ref["v_horizontal_centreline"]["x"]), np.asarray(ref["v_horizontal_centreline"][key])
        u = np.interp(y, r["x"], r["u_c"])
        v = np.interp(x, r["x"], r["v_c"])
        u = np.where(y >= 1.0, 1.0, np.where(y <= 0.0, 0.0, u))
        v = np.where((x >= 1.0) | (x <= 0.0), 0.0, v)
        du, dv = u - u_ref, v - v_ref
        print(json.dumps({
            "code": "PySPH 1.0b2", "method": a.scheme, "nx": a.nx, "re": a.re, "t_end": a.tf,
            "dt": dt, "steps": int(round(a.tf / dt)),
            "ghia_u_rms": float(np.sqrt(np.mean(du**2))), "ghia_v_rms": float(np.sqrt(np.mean(dv**2))),
            "ghia_u_max": float(np.max(np.abs(du))), "ghia_v_max": float(np.max(np.abs(dv))),
            "wall_s": run_s,
        }))


if __name__ == "__main__":
    main()
