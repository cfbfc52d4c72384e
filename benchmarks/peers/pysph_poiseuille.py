"""Run PySPH's ``poiseuille`` example at a given resolution and print its final
profile as one JSON line.

Runs with the *peer's* interpreter (``install_pysph.sh``'s environment):

    PEER/bin/python benchmarks/peers/pysph_poiseuille.py --nx 20 --re 12.5 --tf 80 --times 20 --length 0.5

The example (PySPH 1.0b2, transport-velocity formulation, quintic spline, h = dx, five
rows of wall particles each side, a channel 1 wide and 0.4 long (``--length``),
nu = 0.01, the body force set for the Reynolds number ``--re`` of the steady peak)
fixes its spacing at 1/60 in a module constant; this runner sets that constant (and
the wall thickness and h with it, as the example derives them) to ``1 / nx`` before
the application is made.  Everything else is the example's own, its step included (the
smallest of its CFL, viscous and force limits).  Printed: for each of ``--times`` and
``--tf``, the nearest output's ``t`` and the fluid's ``y`` and ``u``; ``nu``, ``fx``,
the number of fluid particles, ``dt`` and ``wall_s`` (PySPH's "Run took", after its
Cython build).
"""
import argparse
import json
import os
import re
import sys
import tempfile

import _pysph  # noqa: F401  (MPI initialised before PySPH is imported)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--nx", type=int, default=20)
    ap.add_argument("--re", type=float, default=12.5)
    ap.add_argument("--tf", type=float, default=80.0)
    ap.add_argument("--times", default="20", help="more times to report, before tf")
    ap.add_argument("--length", type=float, default=0.4, help="the periodic section")
    a = ap.parse_args()
    times = [float(v) for v in a.times.split(",") if v] + [a.tf]
    import pysph.examples.poiseuille as ex
    from pysph.solver.utils import get_files, load

    # ``pysph run`` executes the example's file afresh, so its constant could not be
    # set; the application is made here from the imported module instead
    ex.dx = 1.0 / a.nx
    ex.ghost_extent = 5 * ex.dx
    ex.h0 = ex.hdx * ex.dx
    with tempfile.TemporaryDirectory() as out:
        sys.argv = ["poiseuille", "--re", repr(a.re), "--tf", repr(a.tf), "--pfreq",
                    "1000000", "-d", out]
        stdout = sys.stdout
        with open(os.path.join(out, "stdout.txt"), "w") as f:
            sys.stdout = f
            try:
                class App(ex.PoiseuilleFlow):
                    def initialize(self):
                        super().initialize()
                        self.Lx = a.length

                    def configure_scheme(self):
                        super().configure_scheme()
                        self.scheme.get_solver().set_output_at_times(times[:-1])

                app = App(fname="poiseuille")
                app.run()
            finally:
                sys.stdout = stdout
        log = open(os.path.join(out, "stdout.txt")).read()
        if os.path.exists(os.path.join(out, "poiseuille.log")):
            log += open(os.path.join(out, "poiseuille.log")).read()
        dumps = [load(f) for f in get_files(out, "poiseuille")]
        profiles = []
        for want in times:  # the dump nearest each time
            d = min(dumps, key=lambda d: abs(d["solver_data"]["t"] - want))
            fluid = d["arrays"]["fluid"]
            profiles.append({"t": float(d["solver_data"]["t"]), "y": fluid.y.tolist(),
                             "u": fluid.u.tolist()})
        print(json.dumps({"nx": a.nx, "re": a.re, "tf": a.tf, "profiles": profiles,
                          "nu": app.nu, "fx": app.fx,
                          "n_fluid": int(fluid.get_number_of_particles()),
                          "dt": float(re.findall(r"dt = ([0-9.eE+-]+)", log)[0]),
                          "wall_s": float(re.findall(r"Run took: ([0-9.]+) secs", log)[-1]),
                          "setup_s": float(re.findall(r"Setup took: ([0-9.]+) secs", log)[-1])}))


if __name__ == "__main__":
    main()
