"""Run JAX-SPH 0.1.0's 2D Taylor–Green vortex and print its metrics as one JSON line.

Runs with the *peer's* interpreter (the virtual environment made by
``install_jaxsph.sh``), on a checkout of JAX-SPH's public repository at tag v0.1.0
(its ``main.py`` and ``cases/`` are not in the PyPI files; nothing of it is copied here):

    PEER/bin/python benchmarks/peers/jaxsph_tgv.py --checkout DIR --nx 50 --tf 1.0

What it runs is JAX-SPH's own validation recipe (``validation/tgv2d.sh``): a
relaxation run (``case.mode=rlx``, 5000 steps from a noisy lattice, background pressure
0.02) and then the transport-velocity WCSPH run (``solver.name=SPH solver.tvf=1.0``)
from the relaxed positions; from a lattice start the run goes unstable.  Re = 100
(JAX-SPH's default viscosity 0.01, U = 1), quintic spline, h = dx, its own CFL time
step, float64.

One fix is applied in memory: v0.1.0 cannot load a relaxed state (``state[k][mask] =
...`` on a JAX array raises ``TypeError``); the method is re-defined with the one-line
change of upstream commit 090bdea (``state[k] = state[k].at[mask].set(...)``).  No file
of the checkout is modified.

``wall_s`` is JAX-SPH's printed loop time (after its warm-up compilation), the relaxation
time is reported separately (``relax_s``).  Metrics from the last written state: velocity
L1 (mean | |u| - |u_exact| | / mean |u_exact|) and u_max error, as for this engine;
``umax_rms_error``: the RMS of the signed u_max error over the states written every
tenth of the run (this engine's tgv and the PySPH runner report the same).
"""
import argparse
import glob
import inspect
import json
import os
import re
import runpy
import sys
import tempfile
import textwrap

import numpy as np


def _patched_case_setup():
    import jax_sph.case_setup as cs

    if getattr(cs, "_isph_jax_patched", False):
        return
    cs._isph_jax_patched = True
    src = textwrap.dedent(inspect.getsource(cs.SimulationSetup.initialize))
    old = "state[k][mask] = _state[k][_mask]"
    new = "state[k] = state[k].at[mask].set(_state[k][_mask])"
    if old in src:
        ns = {}
        exec(compile(src.replace(old, new), cs.__file__, "exec"), cs.__dict__, ns)
        cs.SimulationSetup.initialize = ns["initialize"]


def _run_main(checkout, args, *, fix_state0=True):
    """Run the checkout's main.py with OmegaConf CLI args; return its stdout.
    ``fix_state0``: apply upstream's relaxed-state fix (needed where the case's initial
    positions are a JAX array, as in the tgv)."""
    import io
    from contextlib import redirect_stdout

    sys.path.insert(0, checkout)
    if fix_state0:
        _patched_case_setup()
    buf = io.StringIO()
    sys.argv = ["main.py", *args]
    cwd = os.getcwd()
    os.chdir(checkout)
    try:
        with redirect_stdout(buf):
            runpy.run_path(os.path.join(checkout, "main.py"), run_name="__main__")
    finally:
        os.chdir(cwd)
    return buf.getvalue()


def stage_parser(*, tf: float) -> argparse.ArgumentParser:
    """The command line the JAX-SPH runners share (``--tf`` defaults to ``tf``)."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkout", required=True, help="JAX-SPH repository at tag v0.1.0")
    ap.add_argument("--nx", type=int, default=50)
    ap.add_argument("--tf", type=float, default=tf)
    ap.add_argument("--stage", choices=("relax", "run"), required=True)
    ap.add_argument("--work", required=True, help="folder for the relaxed state and output")
    return ap


def main():
    a = stage_parser(tf=1.0).parse_args()
    checkout = os.path.abspath(a.checkout)
    dx = 1.0 / a.nx
    relaxed = os.path.join(a.work, "relaxed")
    common = ["config=cases/tgv.yaml", "case.dim=2", f"case.dx={dx}", "seed=123", "gpu=-1",
              "io.write_type=[h5]", "dtype=float64"]
    if a.stage == "relax":
        out = _run_main(checkout, common + [
            "case.mode=rlx", "solver.tvf=1.0", "case.r0_noise_factor=0.25",
            f"io.data_path={relaxed}/", "eos.p_bg_factor=0.02"])
        res = {"relax_s": float(re.findall(r"time: ([0-9.]+) s", out)[-1]),
               "dt": float(re.findall(r"dt_final\s*:\s*([0-9.eE+-]+)", out)[-1])}
        json.dump(res, open(os.path.join(a.work, "relax.json"), "w"))
        print(json.dumps(res))
        return
    state0 = glob.glob(os.path.join(relaxed, f"tgv_2_{dx}_123.h5"))[0]
    # the relaxation printed JAX-SPH's CFL step (the same rule for the run); write the
    # initial state and every tenth of the run (the u_max error history)
    dt = json.load(open(os.path.join(a.work, "relax.json")))["dt"]
    steps = int(a.tf / dt)
    run_dir = tempfile.mkdtemp(dir=a.work)
    out = _run_main(checkout, common + [
        "solver.name=SPH", "solver.tvf=1.0", f"solver.t_end={a.tf}",
        f"io.write_every={max(1, steps // 10)}", f"case.state0_path={state0}",
        f"io.data_path={run_dir}/"])
    wall = float(re.findall(r"time: ([0-9.]+) s", out)[-1])
    dt = float(re.findall(r"dt_final\s*:\s*([0-9.eE+-]+)", out)[-1])
    import h5py

    def step_of(f):
        return int(re.findall(r"traj_(\d+)\.h5", f)[0])

    files = sorted(glob.glob(os.path.join(run_dir, "**", "traj_*.h5"), recursive=True),
                   key=step_of)

    def speeds(f):
        with h5py.File(f, "r") as h:
            r, u = np.asarray(h["r"]), np.asarray(h["u"])
        t = step_of(f) * dt
        decay = np.exp(-8 * np.pi**2 * 0.01 * t)
        a2, b2 = 2 * np.pi * r[:, 0], 2 * np.pi * r[:, 1]
        ue = decay * np.stack([-np.cos(a2) * np.sin(b2), np.sin(a2) * np.cos(b2)], 1)
        return r, t, decay, np.linalg.norm(u, axis=1), np.linalg.norm(ue, axis=1)

    later = [speeds(f) for f in files if step_of(f) > 0]
    umax_err = np.asarray([sp.max() / decay - 1.0 for _, _, decay, sp, _ in later])
    r, t, decay, sp, se = later[-1]
    step = step_of(files[-1])
    print(json.dumps({
        "code": "JAX-SPH 0.1.0", "method": "tvf-wcsph", "nx": a.nx, "n_particles": int(r.shape[0]),
        "t_end": t, "dt": dt, "steps": step,
        "vel_l1_error": float(np.mean(np.abs(sp - se)) / np.mean(se)),
        "umax_rel_error": float(abs(sp.max() / decay - 1.0)),
        "umax_rms_error": float(np.sqrt(np.mean(umax_err**2))),
        "umax_error_times": [x[1] for x in later],
        "wall_s": wall,
    }))


if __name__ == "__main__":
    main()
