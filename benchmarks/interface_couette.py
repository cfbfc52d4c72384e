"""Interface methods on layered-couette: a flat interface that must not move.

    python benchmarks/interface_couette.py [--quick] [--nx 40,80] [--ratios 10,200]
                                           [--variants A,B]

``layered-couette`` (the flat interface at y = 0.5 that must not move)
at viscosity ratio 10 and 200 (``--ratios``) to t = 20 at each ``--nx``, for every Φ
variant with the free and with the tangential Xu shift, and for the still shift with
(5.3): the zero level's offset from y = 0.5 (final and largest, in dx; goal 0.1 dx), the particles that
changed phase (goal 0), the velocity profile's L2 error (goal: that of the run without
correction with the same shift: ``none``).  The tangential shift is the scene's default.
Writes ``interface_couette.json``.
Processes given different ``--variants`` or ``--ratios`` may run side by side (each
re-reads the file before it writes).
"""
from __future__ import annotations

import json
import os

from common import cli, command, write_json
from interface_methods import PHI

from isph_jax import run_scene

COUETTE = {**{f"xu/free {k}": dict(PHI[k], shifting="xu", shift_interface="free") for k in PHI},
           **{f"xu/tangential {k}": dict(PHI[k], shift_interface="tangential") for k in PHI},
           "xu/still taylor": dict(PHI["taylor"], shift_interface="still")}
COUETTE_KEYS = ("interface_offset_dx", "interface_offset_max_dx", "changed_phase",
                "profile_l2_error", "profile_max_error", "mean_height_drift", "wall_s")


def couette(out_dir, quick, nxs, variants=None, ratios=(10.0, 200.0)):
    t_end = 1.0 if quick else 20.0
    nxs = (16,) if quick else nxs
    path = os.path.join(out_dir, "interface_couette.json")

    def stored():
        return json.load(open(path))["rows"] if os.path.exists(path) and not quick else []

    key = lambda r: (r["viscosity_ratio"], r["nx"], r["variant"])  # noqa: E731
    done = {key(r) for r in stored()}
    mine = []

    def merged():  # re-read before writing: studies of other variants may run beside this one
        ours = {key(r) for r in mine}
        order = list(COUETTE)
        rank = lambda v: order.index(v) if v in order else len(order)  # noqa: E731
        return sorted([r for r in stored() if key(r) not in ours] + mine,
                      key=lambda r: (r["nx"], r["viscosity_ratio"], rank(r["variant"])))

    for nx in nxs:
        for ratio in ratios:
            for name, kw in COUETTE.items():
                if (ratio, nx, name) in done or name not in (variants or COUETTE):
                    continue
                _, m = run_scene("layered-couette", nx=nx, viscosity_ratio=ratio, t_end=t_end,
                                 figures=False, **kw)
                row = {"viscosity_ratio": ratio, "nx": nx, "variant": name,
                       **{k: m[k] for k in COUETTE_KEYS}}
                mine.append(row)
                print("couette", row, flush=True)
                write_json("interface_couette.json",
                           {"rows": merged(), "t_end": t_end, "variants": COUETTE,
                            "command": command("interface_couette.py",
                                               *(["--quick"] if quick else []))}, out_dir)
    return merged()


def _couette(a):
    variants = a.variants.split(",") if a.variants else None
    unknown = set(variants or ()) - set(COUETTE)
    if unknown:
        raise SystemExit(f"--variants: unknown {sorted(unknown)}; allowed: {', '.join(COUETTE)}")
    ratios = tuple(float(r) for r in a.ratios.split(","))
    if set(ratios) - {10.0, 200.0}:
        raise SystemExit(f"--ratios: {a.ratios!r}; allowed: 10, 200")
    return couette(a.out, a.quick, tuple(int(n) for n in a.nx.split(",")), variants, ratios)


def _options(ap):
    ap.add_argument("--nx", default="40", help="resolutions, comma-separated")
    ap.add_argument("--variants", help="only these variants, comma-separated"
                    f" (of {', '.join(COUETTE)})")
    ap.add_argument("--ratios", default="10,200",
                    help="viscosity ratios, comma-separated (of 10, 200)")


def main(argv=None):
    return cli(__doc__, {"couette": _couette}, argv, options=_options)


if __name__ == "__main__":
    main()
