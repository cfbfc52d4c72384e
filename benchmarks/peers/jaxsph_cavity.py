"""Run JAX-SPH 0.1.0's 2D lid-driven cavity and print its centreline errors against Ghia
et al. (1982) as one JSON line.

Runs with the *peer's* interpreter (``install_jaxsph.sh``) on a checkout of JAX-SPH's
repository at tag v0.1.0, like ``jaxsph_tgv.py``.  No fix is needed here: the cavity's
initial positions are a NumPy array, which v0.1.0's relaxed-state loading
(``state[k][mask] = ...``) handles (upstream's later ``.at[]`` fix, which the tgv
needs, would fail on it):

    PEER/bin/python benchmarks/peers/jaxsph_cavity.py --checkout DIR --nx 50 --tf 10 \
        --stage relax|run --work DIR --ghia FILE

What it runs is JAX-SPH's own validation recipe (``validation/ldc2d.sh``): a relaxation
(``case.mode=rlx``, 5000 steps from a noisy lattice, no background pressure), then the
transport-velocity WCSPH run (``solver.name=SPH solver.tvf=1.0``) from the relaxed
positions, Re = 100 (its viscosity 0.01, lid speed 1), quintic spline, h = dx, its case
file's time step 0.0004 at dx = 0.02 (scaled with dx at other resolutions), float64.
The recipe runs to t = 20; ``--tf`` sets the end (10: the end time the other codes use
here).

Errors: u(0.5, y) and v(x, 0.5) at Ghia's 17 points from the last written state, by a
Shepard (normalised quintic-kernel, h = dx) average over fluid particles, with the end
points on the walls set to the boundary values, as this engine's ``cavity`` and
``pysph_cavity.py`` do.  ``wall_s``: JAX-SPH's printed loop time (after its warm-up
compilation); the relaxation time is ``relax_s``.
"""
import glob
import json
import os
import re
import tempfile

import numpy as np

from jaxsph_tgv import _run_main, stage_parser


def quintic(q):
    """Quintic spline W(q) up to its constant (q = r / h, support 3)."""
    return (np.clip(3 - q, 0, None) ** 5 - 6 * np.clip(2 - q, 0, None) ** 5
            + 15 * np.clip(1 - q, 0, None) ** 5)


def shepard(points, r, values, h):
    d = np.linalg.norm(points[:, None, :] - r[None, :, :], axis=-1)
    w = quintic(d / h)
    return (w @ values) / np.maximum(w.sum(axis=1), 1e-300)


def main():
    ap = stage_parser(tf=10.0)
    ap.add_argument("--ghia", help="ghia1982.json of isph_jax (stage run)")
    a = ap.parse_args()
    checkout = os.path.abspath(a.checkout)
    dx = 1.0 / a.nx
    dt = 0.0004 * dx / 0.02
    relaxed = os.path.join(a.work, "relaxed")
    common = ["config=cases/ldc.yaml", "case.dim=2", f"case.dx={dx}", "seed=123", "gpu=-1",
              "io.write_type=[h5]", "dtype=float64", f"solver.dt={dt}"]
    if a.stage == "relax":
        out = _run_main(checkout, fix_state0=False, args=common + [
            "case.mode=rlx", "solver.tvf=1.0", "case.r0_noise_factor=0.25",
            f"io.data_path={relaxed}/", "eos.p_bg_factor=0.0"])
        res = {"relax_s": float(re.findall(r"time: ([0-9.]+) s", out)[-1])}
        json.dump(res, open(os.path.join(a.work, "relax.json"), "w"))
        print(json.dumps(res))
        return
    state0 = glob.glob(os.path.join(relaxed, f"ldc_2_{dx}_123.h5"))[0]
    steps = int(a.tf / dt)  # as JAX-SPH computes its sequence length
    run_dir = tempfile.mkdtemp(dir=a.work)
    out = _run_main(checkout, fix_state0=False, args=common + [
        "solver.name=SPH", "solver.tvf=1.0", f"solver.t_end={a.tf}",
        f"io.write_every={steps}", f"case.state0_path={state0}", f"io.data_path={run_dir}/"])
    wall = float(re.findall(r"time: ([0-9.]+) s", out)[-1])
    import h5py

    files = sorted(glob.glob(os.path.join(run_dir, "**", "traj_*.h5"), recursive=True))
    h = h5py.File(files[-1], "r")
    step = int(re.findall(r"traj_(\d+)\.h5", files[-1])[0])
    fluid = np.asarray(h["tag"]) == 0
    n_walls = 3  # JAX-SPH's default solver.n_walls: the fluid starts at 3 dx
    r = np.asarray(h["r"])[fluid] - n_walls * dx
    u = np.asarray(h["u"])[fluid]
    ref = json.load(open(a.ghia))
    y = np.asarray(ref["u_vertical_centreline"]["y"])
    x = np.asarray(ref["v_horizontal_centreline"]["x"])
    u_ref = np.asarray(ref["u_vertical_centreline"]["Re100"])
    v_ref = np.asarray(ref["v_horizontal_centreline"]["Re100"])
    uc = shepard(np.stack([np.full_like(y, 0.5), y], 1), r, u[:, 0], dx)
    vc = shepard(np.stack([x, np.full_like(x, 0.5)], 1), r, u[:, 1], dx)
    uc = np.where(y >= 1.0, 1.0, np.where(y <= 0.0, 0.0, uc))
    vc = np.where((x >= 1.0) | (x <= 0.0), 0.0, vc)
    du, dv = uc - u_ref, vc - v_ref
    print(json.dumps({
        "code": "JAX-SPH 0.1.0", "method": "transport-velocity WCSPH (relaxed start)",
        "nx": a.nx, "re": 100.0, "n_particles": int(np.asarray(h["r"]).shape[0]),
        "t_end": step * dt, "dt": dt, "steps": step,
        "ghia_u_rms": float(np.sqrt(np.mean(du**2))), "ghia_v_rms": float(np.sqrt(np.mean(dv**2))),
        "ghia_u_max": float(np.max(np.abs(du))), "ghia_v_max": float(np.max(np.abs(dv))),
        "wall_s": wall,
    }))


if __name__ == "__main__":
    main()
