"""Run PySPH's ``dam_break_2d`` example and print its surge front as one JSON line.

Runs with the *peer's* interpreter (``install_pysph.sh``'s environment):

    PEER/bin/python benchmarks/peers/pysph_dam_break.py --scheme wcsph --dx 0.04 --tf 0.7

The example's geometry is this engine's ``dam-break`` scene's: a column 1 wide and 2
tall (g = 9.81) in a tank 4 long.  Its schemes run with their own settings
(``wcsph``: Wendland quintic, h = 1.3 dx, c0 = 10 sqrt(2 g H), adaptive step; ``sisph``,
``iisph``, ``edac``, ``aha``, ...); an output file every ``--pfreq`` steps gives the
front.  Printed: ``T`` (t sqrt(2 g / a)) and ``Z`` (the fluid's leading edge over a, as
the ``dam-break`` scene measures it: cut at the first gap along x wider than 3 dx, plus
half a spacing, from each output file), ``Z_max`` (the largest fluid x over a, PySPH's
own post-processing, ``results.npz``), ``t`` in seconds, the number of fluid particles,
``wall_s`` (PySPH's "Run took", after its Cython build) and ``setup_s``.
"""
import argparse
import json
import os
import tempfile

from _front import leading_edge
from _pysph import run_example


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scheme", default="wcsph")
    ap.add_argument("--dx", type=float, default=0.04)
    ap.add_argument("--tf", type=float, default=0.7)
    ap.add_argument("--pfreq", type=int, default=100)
    a = ap.parse_args()
    import numpy as np

    with tempfile.TemporaryDirectory() as out:
        args = ["--scheme", a.scheme, "--dx", repr(a.dx), "--tf", repr(a.tf),
                "--pfreq", str(a.pfreq)]
        run = run_example("dam_break_2d", args, out)
        r = np.load(os.path.join(out, "results.npz"))
        from pysph.solver.utils import get_files, load

        files = get_files(out, "dam_break_2d")
        last = load(files[-1])["arrays"]["fluid"]
        T, Z_max = np.asarray(r["t"]), np.asarray(r["x_max"])
        ts, Z = [], []
        for f in files:
            d = load(f)
            ts.append(float(d["solver_data"]["t"]))
            Z.append(leading_edge(d["arrays"]["fluid"].x, a.dx))
        T = np.asarray(ts) * np.sqrt(2 * 9.81)
        print(json.dumps({"scheme": a.scheme, "dx": a.dx, "tf": a.tf, "n_fluid": int(last.get_number_of_particles()),
                          "T": T.tolist(), "Z": Z, "T_max": np.asarray(r["t"]).tolist(),
                          "Z_max": Z_max.tolist(), "t": ts,
                          "finite": bool(np.all(np.isfinite(last.x))),
                          "wall_s": run["run_s"], "setup_s": run["setup_s"]}))


if __name__ == "__main__":
    main()
