"""Command line: ``isph-jax run SCENE [--set NAME=VALUE ...] --out DIR`` and
``isph-jax scenes``.  Bad input exits with code 2 and a one-line message naming the
parameter and what is allowed, before anything is compiled; an unstable run exits
with code 1 and names the step and the quantity."""
from __future__ import annotations

import argparse
import json
import sys


def _scenes_text() -> str:
    from .scenes import SCENES

    lines = []
    for s in SCENES.values():
        lines.append(f"{s.name}: {s.doc}")
        for p in s.params:
            lines.append(f"  {p.name:<15} default {str(p.default):<9} {p.allowed():<28} {p.doc}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="isph-jax", description="Incompressible SPH in JAX")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a scene")
    r.add_argument("scene")
    r.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a scene parameter (repeatable)")
    r.add_argument("--out", required=True, help="output folder")
    r.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    sub.add_parser("scenes", help="list scenes with their parameters")
    args = ap.parse_args(argv)

    if args.cmd == "scenes":
        print(_scenes_text())
        return 0

    from .params import ParameterError, parse_assignments, resolve
    from .scenes import get_scene

    try:
        given = parse_assignments(args.set)
        resolve(get_scene(args.scene).params, given)  # validate before any compilation
    except ParameterError as err:
        print(f"isph-jax: error: {err}", file=sys.stderr)
        return 2

    from .api import run_scene
    from .run import SimulationError

    try:
        _, metrics = run_scene(args.scene, out=args.out, progress=not args.quiet, **given)
    except SimulationError as err:
        print(f"isph-jax: run stopped: {err} (output so far in {args.out})", file=sys.stderr)
        return 1
    keys = [k for k in metrics if not isinstance(metrics[k], (dict, list))]
    print(json.dumps({k: metrics[k] for k in keys}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
