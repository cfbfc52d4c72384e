"""Run PySPH's ``rayleigh_taylor`` example and print its front positions as one JSON line.

Runs with the *peer's* interpreter (the virtual environment made by
``install_pysph.sh``), never the project's:

    PEER/bin/python benchmarks/peers/pysph_rt.py --tf 5 [--every 0.1] [--out DIR]

The example is PySPH's own, unchanged: the 1 x 2 box with 5 dx of ghost particles,
``nx = 50`` (fixed in the example), heavy fluid ``rho = 1.8`` above ``y = 1 - 0.15
sin(2 pi x)``, light ``rho = 1`` below, ``g = 1``, Re = 420 with ``V = sqrt(0.5 L_y g)``,
by its transport-velocity WCSPH scheme (``TVFScheme``, ``c0 = 10 V`` ... ``V / Fr``
with ``Fr = 0.01``, ``h = 1.2 dx``, ``dt`` = half its CFL / viscous / force limit).
Output files every ``--every`` time units (``--pfreq``); from each: the lowest heavy
(``fluid1``) and the highest light (``fluid2``) particle, the same front measures as
this engine's ``rayleigh-taylor`` scene.  ``wall_s`` is PySPH's "Run took" (time
stepping after its Cython build and setup; the file output every ``--every`` is in it).
``--out DIR`` keeps PySPH's output folder (default: a temporary one).  ``--from DIR``
runs nothing and reads the fronts from the files an earlier run left in DIR (a run
stopped before ``--tf``: ``t`` then ends where it stopped, and there is no wall time).
"""
import argparse
import json
import os
import tempfile

from _pysph import run_example


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tf", type=float, default=5.0)
    ap.add_argument("--every", type=float, default=0.1, help="output interval (time units)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--from", dest="src", default=None, help="read an existing output folder")
    a = ap.parse_args()
    import numpy as np

    # the example's own step (its module constants): dt = 0.5 min(cfl, viscous, force)
    dx, hdx, v, c0, nu = 1.0 / 50, 1.2, 1.0, 100.0, 2.0 / 420
    h0 = hdx * dx
    dt = 0.5 * min(0.25 * h0 / (c0 + v), 0.125 * h0**2 / nu, 0.25 * np.sqrt(h0))
    pfreq = max(1, int(round(a.every / dt)))
    if a.src:
        print(json.dumps({**fronts(a.src), "dt": dt, "wall_s": None, "stopped_early": True}))
        return
    with tempfile.TemporaryDirectory() as tmp:
        out = a.out or tmp
        os.makedirs(out, exist_ok=True)
        run = run_example("rayleigh_taylor", ["--tf", str(a.tf), "--pfreq", str(pfreq)], out)
        print(json.dumps({**fronts(out), "dt": run["dt"], "wall_s": run["run_s"],
                          "setup_s": run["setup_s"]}))


def fronts(out):
    """The fronts in every output file of the folder ``out``, and the step count."""
    import numpy as np
    from pysph.solver.utils import get_files, load

    t, heavy_min, light_max, finite, steps = [], [], [], True, 0
    for f in get_files(out, "rayleigh_taylor"):
        d = load(f)
        arr = d["arrays"]
        t.append(float(d["solver_data"]["t"]))
        steps = int(d["solver_data"]["count"])
        heavy_min.append(float(np.min(arr["fluid1"].y)))
        light_max.append(float(np.max(arr["fluid2"].y)))
        finite &= bool(np.all(np.isfinite(arr["fluid1"].y)) and np.all(np.isfinite(arr["fluid2"].y)))
    return {"code": "PySPH 1.0b2", "method": "TVF (WCSPH), its rayleigh_taylor example",
            "nx": 50, "steps": steps, "t": t, "heavy_front": heavy_min, "light_front": light_max,
            "finite": finite}


if __name__ == "__main__":
    main()
