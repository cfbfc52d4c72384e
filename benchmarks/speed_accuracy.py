"""Speed against accuracy: the Taylor–Green vortex (Re = 100, to t = 1), this engine and
its peers side by side, in one run on one machine.

    python benchmarks/speed_accuracy.py [--quick] [--nx 25,50,100,141] [--peer-nx 25,50,100]
        [--pysph-venv DIR] [--jaxsph-venv DIR --jaxsph-checkout DIR] [--carry-jaxsph]
        [--repeats 3]

Points (each with its code, method, nx, error and wall time):
  * this engine, Xu shifting, float64 and float32, Xu shifting swept in 4 random
    classes (``shift_classes=4``, float64: the lattice start's symmetry broken, see
    ``tgv_study.py --only shift-sweep``), without shifting (float64), and with Xu
    shifting but the Jacobi-only CG preconditioner (float64: what the two-level
    preconditioner saves), nx in {25, 50, 100} (``--nx``), and the three Xu variants
    also at nx = 141 (twice the particles of nx = 100, four times the cost: the viscous
    step limit falls as h^2); wall time = the scanned run after compilation
    (``compile_s`` separately);
  * PySPH 1.0b2: ISPH + Xu shifting (its ``taylor_green`` example with ``--scheme isph
    --shift-freq 1 --shift-kind simple``) and EDAC (``--scheme edac``), through
    ``peers/pysph_tgv.py``; JAX-SPH 0.1.0: transport-velocity WCSPH
    (``solver.tvf=1.0``) from a relaxed start, through ``peers/jaxsph_tgv.py``
    (how the peers run and are timed: ``speed_chart.py``);
  * this engine's points and PySPH ISPH's are run twice, before and after the other
    peers, and keep the faster run (``runs`` lists both): the machine is shared and its
    speed drifts by up to 2x during the hour the chart takes (measured 2026-12-15: this
    engine's nx = 25 / 50 rows at 0.76 / 4.16 s in the chart, 0.31 / 2.16 s ten minutes
    after it);
  * head to head (``head_to_head`` in the JSON, ``head_to_head.py``): the speed goal's
    ratio at nx = 50, ``--repeats`` interleaved rounds.
``--quick`` runs this engine only, small (nx 16, t = 0.1): it is what the test suite
runs so the script cannot rot.

Errors: ``vel_l1_error`` = mean | |u| - |u_exact| | / mean |u_exact| (PySPH's measure)
and ``umax_rel_error`` = | max |u| / exact - 1 |, both at t_end; ``umax_rms_error`` = the
RMS of the signed u_max error at t = 0.1, 0.2, ..., 1 (every code: the u_max error at
t_end alone swings by tenths of a percent with the moment it is read, in PySPH's
ISPH as in this engine).
Writes ``speed_accuracy.json`` and ``speed_accuracy.png`` under ``--out``.
"""
from __future__ import annotations

import json
import os

from common import cli, write_json
from head_to_head import head_to_head
from speed_chart import (_installed, carried_rows, jaxsph_points, keep_faster, peer_options,
                         plot, pysph_points)

from isph_jax import run_scene

ENGINE_VARIANTS = (  # (label, params)
    ("ISPH + Xu, float64", {"shifting": "xu", "dtype": "float64"}),
    ("ISPH + Xu, float32", {"shifting": "xu", "dtype": "float32"}),
    ("ISPH + Xu, 4-class sweep, float64",
     {"shifting": "xu", "dtype": "float64", "shift_classes": 4}),
    ("ISPH, no shifting, float64", {"shifting": "none", "dtype": "float64"}),
    ("ISPH + Xu, Jacobi-only CG, float64",
     {"shifting": "xu", "dtype": "float64", "preconditioner": "jacobi"}),
)
REFERENCE_MAX_NX = 100  # the last two variants (references) only up to this nx
MAIN_VARIANTS = 3  # the first three run at every nx


def engine_points(nxs, t_end):
    rows = []
    for nx in nxs:
        variants = ENGINE_VARIANTS[:MAIN_VARIANTS] if nx > REFERENCE_MAX_NX else ENGINE_VARIANTS
        for label, prm in variants:
            _, m = run_scene("tgv", nx=nx, t_end=t_end, figures=False, **prm)
            row = {"code": "isph-jax", "method": label, "nx": nx,
                   "n_particles": m["n_particles"], "steps": m["steps_total"], "dt": m["dt"],
                   "t_end": m["t_end"], "vel_l1_error": m["vel_l1_error"],
                   "umax_rel_error": m["umax_rel_error"],
                   "umax_rms_error": m["umax_rms_error"], "wall_s": m["wall_s"],
                   "compile_s": m["compile_s"], "cg_iters_mean": m["cg_iters_mean"]}
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def chart(a):
    t_end = 0.1 if a.quick else 1.0
    nxs = [16] if a.quick else [int(v) for v in a.nx.split(",")]
    peer_nxs = [int(v) for v in a.peer_nx.split(",")]
    rows = engine_points(nxs, t_end)
    skipped, ratio = {}, None
    if a.quick:
        skipped["peers"] = "--quick runs this engine only"
    else:
        if _installed(a.pysph_venv, "pysph"):
            rows += pysph_points(a.pysph_venv, "pysph_tgv.py",
                                 {"isph": "ISPH + Xu shifting", "edac": "EDAC"}, peer_nxs,
                                 ("--tf", str(t_end)))
            ratio = head_to_head(a.pysph_venv, nx=50, t_end=t_end, repeats=a.repeats)
        else:
            skipped["PySPH"] = f"no PySPH in {a.pysph_venv} (benchmarks/peers/install_pysph.sh)"
        rows += jaxsph_points(a, "jaxsph_tgv.py", peer_nxs, ("--tf", str(t_end)), skipped)
        if a.carry_jaxsph and "JAX-SPH" in skipped:
            rows += carried_rows(os.path.join(a.out, "speed_accuracy.json"), "JAX-SPH 0.1.0")
            skipped["JAX-SPH"] += "; its rows are carried from the earlier run (carried_from)"
        # a second pass, after the peers, of this engine and of PySPH's ISPH (the
        # front the goal is measured against): each point keeps its faster run
        again = engine_points(nxs, t_end)
        if ratio is not None:
            again += pysph_points(a.pysph_venv, "pysph_tgv.py", {"isph": "ISPH + Xu shifting"},
                                  peer_nxs, ("--tf", str(t_end)))
        rows = keep_faster(rows, again)
    write_json("speed_accuracy.json", {"case": {"scene": "tgv", "re": 100.0, "t_end": t_end},
                                       "rows": rows, "head_to_head": ratio,
                                       "skipped": skipped}, out_dir=a.out)
    plot(rows, os.path.join(a.out, "speed_accuracy.png"),
         panels=(("vel_l1_error", "velocity L1 error"), ("umax_rel_error", "u_max error"),
                 ("umax_rms_error", "u_max error, RMS over t = 0.1, ..., 1")),
         title=f"Taylor–Green Re = 100, t = {t_end:g}")


def _options(ap):
    peer_options(ap, nx="25,50,100,141", peer_nx="25,50,100")
    ap.add_argument("--carry-jaxsph", action="store_true",
                    help="without JAX-SPH's environment, keep its rows of the earlier JSON")
    ap.add_argument("--repeats", type=int, default=3,
                    help="rounds of the interleaved nx = 50 head-to-head with PySPH")


def main(argv=None):
    return cli(__doc__, {"chart": chart}, argv, options=_options)


if __name__ == "__main__":
    main()
