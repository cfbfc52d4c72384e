"""Run PySPH's ``taylor_green`` example and print its metrics as one JSON line.

Runs with the *peer's* interpreter (the virtual environment made by
``install_pysph.sh``), never the project's:

    PEER/bin/python benchmarks/peers/pysph_tgv.py --scheme isph --nx 50 --tf 1.0

Schemes: ``isph`` (Cummins & Rudman + Xu shifting, ``--shift-freq 1 --shift-kind
simple``, PySPH's defaults otherwise: quintic spline, h = dx, dt = 0.25 h / U) and
``edac``.  Output files are written at t = 0 and every tenth of the run (``--pfreq``:
ten files of at most 20k particles; the u_max error history below), so the timing is
the time stepping.  ``--dt`` overrides PySPH's step (``--timestep``); the final state's
finiteness, maximum speed and smallest particle distance (in dx) are reported for the
stability map.  Metrics are PySPH's own post-processing (``results.npz``): ``l1`` =
mean | |u| - |u_exact| | / mean |u_exact| and ``linf`` = | max |u| / exact max - 1 |,
the same measures as this engine's ``vel_l1_error`` and ``umax_rel_error``;
``umax_rms_error`` = the RMS over the output times after t = 0 of the signed u_max
error (this engine's tgv reports the same).  ``wall_s`` is PySPH's "Run took" (time
stepping after its Cython compilation and setup), ``setup_s`` its "Setup took".
"""
import argparse
import json
import os
import tempfile

from _pysph import run_example


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scheme", default="isph", choices=("isph", "edac"))
    ap.add_argument("--nx", type=int, default=50)
    ap.add_argument("--tf", type=float, default=1.0)
    ap.add_argument("--re", type=float, default=100.0)
    ap.add_argument("--dt", type=float, default=None, help="time step (default: PySPH's)")
    a = ap.parse_args()
    import numpy as np

    # PySPH's own step rule (its taylor_green.py, h = dx, c0 = 10 U), to write a file
    # every tenth of the run
    h0 = 1.0 / a.nx
    dt = a.dt or min(0.25 * h0 / (1.0 if a.scheme == "isph" else 11.0),
                     0.125 * h0**2 * a.re, 0.25)
    pfreq = max(1, int(round(a.tf / dt / 10)))
    with tempfile.TemporaryDirectory() as out:
        args = ["--scheme", a.scheme, "--nx", str(a.nx), "--tf", str(a.tf), "--re", str(a.re),
                "--pfreq", str(pfreq)]
        if a.scheme == "isph":
            args += ["--shift-freq", "1", "--shift-kind", "simple"]
        if a.dt is not None:
            args += ["--timestep", repr(a.dt)]
        run = run_example("taylor_green", args, out)
        run_s, setup_s = run["run_s"], run["setup_s"]
        dt = a.dt if a.dt is not None else run["dt"]
        r = np.load(os.path.join(out, "results.npz"))
        from pysph.solver.utils import get_files, load

        last = load(get_files(out, "taylor_green")[-1])["arrays"]["fluid"]
        xy = np.stack([last.x, last.y], axis=1)
        d = xy[:, None, :] - xy[None, :, :]
        d -= np.round(d)  # unit periodic box
        dist = np.sqrt(np.sum(d * d, axis=-1))
        np.fill_diagonal(dist, np.inf)
        print(json.dumps({
            "code": "PySPH 1.0b2", "method": a.scheme, "nx": a.nx, "n_particles": a.nx**2,
            "t_end": float(r["t"][-1]), "dt": dt, "steps": int(round(float(r["t"][-1]) / dt)),
            "vel_l1_error": float(r["l1"][-1]), "umax_rel_error": float(r["linf"][-1]),
            "umax_rms_error": float(np.sqrt(np.mean(
                (r["decay"][1:] / r["decay_ex"][1:] - 1) ** 2))),
            "umax_error_times": r["t"][1:].tolist(),
            "ke_ratio": float(r["ke"][-1] / r["ke_ex"][-1]),
            "wall_s": run_s, "setup_s": setup_s,
            "finite": bool(np.all(np.isfinite(last.u)) and np.all(np.isfinite(xy))),
            "u_max_final": float(np.nanmax(np.hypot(last.u, last.v))),
            "min_distance_dx": float(np.min(dist) * a.nx),
        }))


if __name__ == "__main__":
    main()
