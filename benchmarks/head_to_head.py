"""Head to head with PySPH 1.0b2's ISPH + Xu at the same resolution, interleaved: the
speed goal's ratio, simulation time after compilation, tgv Re = 100 to t = 1.

    python benchmarks/head_to_head.py [--nx 50] [--repeats 3] [--pysph-venv DIR]

``--repeats`` rounds of (this engine float64, float32, the paper's plain ISPH float64,
PySPH's ISPH + Xu), so that the machine's drift affects both codes alike; every wall
time, each round's PySPH / this-engine ratio and their median.  Writes
``head_to_head.json`` (``speed_accuracy.py`` runs the same inside its chart).
"""
from __future__ import annotations

import json
import os

from common import PEERS, TGV_PLAIN, cli, write_json
from speed_chart import DEFAULT_PYSPH, _installed, _peer

from isph_jax import run_scene

# the head-to-head's variants: the two defaults, and the paper's plain ISPH, whose step
# (0.25 h / U, 200 steps at nx = 50) is PySPH's: the same work per run
HEAD_TO_HEAD = (("ISPH + Xu, float64", {"shifting": "xu", "dtype": "float64"}),
                ("ISPH + Xu, float32", {"shifting": "xu", "dtype": "float32"}),
                ("ISPH + Xu, float64, the paper's plain ISPH", {"shifting": "xu", **TGV_PLAIN}))


def head_to_head(pysph_venv, *, nx, t_end, repeats):
    """The speed goal's ratio, measured interleaved: ``repeats`` rounds of (this engine
    float64, float32, the plain ISPH float64, PySPH ISPH + Xu) at the same nx, so that the machine's drift
    during the long chart run (a shared machine) affects both codes alike.  Reports every
    wall time, and the median of the per-round ratios PySPH / this engine."""
    py = os.path.join(pysph_venv, "bin", "python")
    rounds = []
    for k in range(repeats):
        r = {}
        for label, prm in HEAD_TO_HEAD:
            _, m = run_scene("tgv", nx=nx, t_end=t_end, figures=False, **prm)
            r[label] = m["wall_s"]
        peer = _peer([py, os.path.join(PEERS, "pysph_tgv.py"), "--scheme", "isph", "--nx",
                      str(nx), "--tf", str(t_end)], timeout=7200)
        r["PySPH ISPH + Xu shifting"] = peer["wall_s"]
        rounds.append(r)
        print("head-to-head", k, json.dumps(r), flush=True)
    out = {"nx": nx, "t_end": t_end, "rounds": rounds}
    for label, _ in HEAD_TO_HEAD:
        ratios = sorted(r["PySPH ISPH + Xu shifting"] / r[label] for r in rounds)
        out[f"pysph_over_ours {label}"] = {"per_round": ratios,
                                           "median": ratios[len(ratios) // 2]}
    return out


def _run(a):
    if not _installed(a.pysph_venv, "pysph"):
        raise SystemExit(f"no PySPH in {a.pysph_venv} (benchmarks/peers/install_pysph.sh)")
    res = head_to_head(a.pysph_venv, nx=a.nx, t_end=0.1 if a.quick else 1.0,
                       repeats=1 if a.quick else a.repeats)
    return write_json("head_to_head.json", res, a.out)


def _options(ap):
    ap.add_argument("--nx", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--pysph-venv", default=DEFAULT_PYSPH)


def main(argv=None):
    return cli(__doc__, {"head-to-head": _run}, argv, options=_options)


if __name__ == "__main__":
    main()
