"""Command line.

::

    isph-jax run SCENE [--set NAME=VALUE ...] --out DIR       a registered scene
    isph-jax run path/to/case.py[:NAME] [--set PATH=VALUE]   a case of your own
    isph-jax run package.module:NAME ...                     (or importable)
    isph-jax run [TARGET] --config run.toml [--set ...]      settings from a file
    isph-jax scenes                                           scenes and parameters

``--set`` overrides the file.  A scene takes its flat parameters (``nx=50``,
``shift_c=0.02``); a case its setting paths (``solver.shifting.c=0.02``,
``phases.1.mu=2.0``), values as TOML literals.  Every run writes its resolved
configuration to ``DIR/config.toml`` (and into ``trajectory.h5`` and ``metrics.json``):
``isph-jax run --config DIR/config.toml --out DIR2`` runs it again.

Bad input exits with code 2 and a one-line message naming the parameter and what is
allowed, before anything is compiled; an unstable run exits with code 1 and names the
step and the quantity.
"""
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
            lines.append(f"  {p.name:<19} default {str(p.default):<9} {p.allowed():<28} {p.doc}")
    return "\n".join(lines)


def _resolve(args):
    """(setup, config) for the command line's target, file and overrides."""
    from .api import resolve_case
    from .case import Case, parse_value
    from .config import load_config, load_object
    from .params import ParameterError, parse_assignments
    from .scenes import SCENES, Scene
    from .setup import build

    given = load_config(args.config) if args.config else {}
    target = args.target or given.pop("scene", None) or given.pop("case", None)
    given.pop("scene", None)
    given.pop("case", None)
    if target is None:
        raise ParameterError("scene: give a scene name, a case file or --config with "
                             "scene = ... or case = ...")
    sets = parse_assignments(args.set)
    spec = None
    if target not in SCENES and (target.endswith(".py") or ":" in target):
        obj, spec = load_object(target)
        if isinstance(obj, Scene):
            target = obj
        elif not isinstance(obj, Case):
            raise ParameterError(f"case: {spec} is a {type(obj).__name__}, not a Case")
        else:
            target = obj
            sets = {k: parse_value(v) for k, v in sets.items()}
    if isinstance(target, Scene):
        prm = target.resolve({**given, **sets})
        case, config = target.make_case(prm), {"scene": target.name, **prm}
    else:
        case, config = resolve_case(target, {**given, **sets})
    if spec is not None and "case" in config:
        config["case"] = spec
    return build(case, config=config), config


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="isph-jax", description="Incompressible SPH in JAX")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a scene or a case of your own")
    r.add_argument("target", nargs="?", default=None,
                   help="a scene name, path/to/case.py[:NAME] or module:NAME")
    r.add_argument("--config", default=None, metavar="FILE",
                   help="TOML (or a run's metrics.json) with the settings")
    r.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter or setting path (repeatable)")
    r.add_argument("--out", required=True, help="output folder")
    r.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    sub.add_parser("scenes", help="list scenes with their parameters")
    args = ap.parse_args(argv)

    if args.cmd == "scenes":
        print(_scenes_text())
        return 0

    from . import api
    from .params import ParameterError
    from .run import SimulationError

    try:
        setup, _ = _resolve(args)  # validated (and built) before any compilation
    except ParameterError as err:
        print(f"isph-jax: error: {err}", file=sys.stderr)
        return 2
    try:
        _, metrics = api.run_scene(setup, out=args.out, progress=not args.quiet,
                                   figures=not args.no_figures)
    except SimulationError as err:
        print(f"isph-jax: run stopped: {err} (output so far in {args.out})", file=sys.stderr)
        return 1
    keys = [k for k in metrics if not isinstance(metrics[k], (dict, list))]
    print(json.dumps({k: metrics[k] for k in keys}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
