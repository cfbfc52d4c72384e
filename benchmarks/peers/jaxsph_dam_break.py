"""Run JAX-SPH 0.1.0's 2D dam break and print its surge front as one JSON line.

Runs with the *peer's* interpreter (``install_jaxsph.sh``'s environment), on a checkout
of JAX-SPH's public repository at tag v0.1.0 (its ``main.py`` and ``cases/`` are not in
the PyPI files; nothing of it is copied here):

    PEER/bin/python benchmarks/peers/jaxsph_dam_break.py --checkout DIR --nx 20 --tf 0.7

What it runs is JAX-SPH's own dam-break recipe (``validation/db2d.sh``: its case
``cases/db.yaml`` with ``solver.name=RIE`` (Riemann SPH, weakly compressible),
``case.viscosity=0``, ``solver.artificial_alpha=0``, ``solver.eta_limiter=3``,
``solver.free_slip=True``, quintic spline at h = dx, float64), in this engine's
``dam-break`` geometry instead of the case file's Buchner one: a column ``a = 1`` wide
and 2 tall in a tank 4 long and 3 tall (``case.special.L/H/L_wall/H_wall``), under
g = 9.81, particle spacing ``1 / nx``.  The recipe's reference speed and step are
scaled with the geometry as the recipe sets them for its own (``u_ref = 2 sqrt(g H)``,
the speed of sound ``c0 = 10 u_ref``, ``dt = 0.2 dx / c0``: its 0.0002 at dx = 0.02,
g = 1, H = 1).

Printed: ``T`` (``t sqrt(2 g / a)``) and ``Z`` (the fluid's leading edge over ``a``,
measured from the left wall's face as the ``dam-break`` scene measures it: the fluid's
x sorted and cut at the first gap wider than 3 dx, plus half a spacing), from a state
written every ``--every`` steps; the number of fluid particles, the step and the
number of steps; ``finite``; ``reallocations`` (its neighbour list's, each a re-run
step); ``wall_s``, JAX-SPH's printed loop time (after its
warm-up compilation, its Python loop and its file writes included).
"""
import argparse
import glob
import json
import math
import os
import re
import tempfile

import numpy as np

from _front import leading_edge
from jaxsph_tgv import _run_main

G = 9.81


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkout", required=True, help="JAX-SPH repository at tag v0.1.0")
    ap.add_argument("--nx", type=int, default=20, help="particles across the column (a / dx)")
    ap.add_argument("--tf", type=float, default=0.7, help="end time in seconds")
    ap.add_argument("--every", type=int, default=0,
                    help="steps between written states (0: about 60 over the run)")
    a = ap.parse_args()
    checkout = os.path.abspath(a.checkout)
    dx, width, height, length, tank = 1.0 / a.nx, 1.0, 2.0, 4.0, 3.0
    u_ref = 2.0 * math.sqrt(G * height)
    dt = 0.2 * dx / (10.0 * u_ref)
    steps = int(round(a.tf / dt))
    every = a.every or max(1, steps // 60)
    n_walls = 3
    with tempfile.TemporaryDirectory() as work:
        out = _run_main(checkout, [
            "config=cases/db.yaml", "case.dim=2", f"case.dx={dx}", "gpu=-1", "dtype=float64",
            f"case.g_ext_magnitude={G}", f"case.u_ref={u_ref}", "case.viscosity=0.0",
            f"case.special.L={width}", f"case.special.H={height}",
            f"case.special.L_wall={length}", f"case.special.H_wall={tank}",
            "solver.name=RIE", f"solver.dt={dt}", f"solver.t_end={steps * dt}",
            "solver.free_slip=True", "solver.artificial_alpha=0.0", "solver.eta_limiter=3",
            f"io.write_every={every}", "io.write_type=[h5]", f"io.data_path={work}/"],
            fix_state0=False)
        wall = float(re.findall(r"time: ([0-9.]+) s", out)[-1])
        reallocations = len(re.findall(r"Reallocate neighbors list", out))
        import h5py
        from jax_sph.utils import Tag

        def step_of(f):
            return int(re.findall(r"traj_(\d+)\.h5", f)[0])

        files = sorted(glob.glob(os.path.join(work, "**", "traj_*.h5"), recursive=True),
                       key=step_of)
        ts, Z, finite, n_fluid = [], [], True, 0
        for f in files:
            with h5py.File(f, "r") as h:
                r, tag = np.asarray(h["r"]), np.asarray(h["tag"])
            xf = r[tag == Tag.FLUID, 0] - n_walls * dx  # from the left wall's face
            finite = finite and bool(np.all(np.isfinite(r)))
            n_fluid = int(xf.size)
            ts.append(step_of(f) * dt)
            Z.append(leading_edge(xf, dx) / width)
    print(json.dumps({"code": "JAX-SPH 0.1.0", "method": "riemann-wcsph", "nx": a.nx,
                      "dx": dx, "tf": a.tf, "dt": dt, "steps": steps, "c0": 10.0 * u_ref,
                      "n_fluid": n_fluid, "t": ts,
                      "T": (np.asarray(ts) * math.sqrt(2 * G / width)).tolist(), "Z": Z,
                      "finite": finite, "reallocations": reallocations, "wall_s": wall}))


if __name__ == "__main__":
    main()
