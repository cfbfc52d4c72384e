"""Command line.

::

    isph-jax run SCENE [--set NAME=VALUE ...] --out DIR       a registered scene
    isph-jax run path/to/case.py[:NAME] [--set PATH=VALUE]   a case of your own
    isph-jax run package.module:NAME ...                     (or importable)
    isph-jax run [TARGET] --config run.toml [--set ...]      settings from a file
    isph-jax run ... --checkpoint-every N                    checkpoints to resume from
    isph-jax resume DIR                                      continue a stopped run
    isph-jax animate DIR [--field phase] [--out movie.gif]   a GIF or MP4 of a run
    isph-jax scenes                                          scenes and parameters
    isph-jax run SCENE --help                                one scene's parameters
    isph-jax measures [SCENE]                                what metrics.json holds

``--set`` overrides the file (each name once).  A scene takes its flat parameters
(``nx=50``, ``shift_c=0.02``); a case its setting paths (``solver.shifting.c=0.02``,
``phases.1.mu=2.0``), values as TOML literals.  Every run writes its resolved
configuration to ``DIR/config.toml`` (and into ``trajectory.h5`` and ``metrics.json``):
``isph-jax run --config DIR/config.toml --out DIR2`` runs it again (a case file whose
content changed since is refused unless ``--trust``).  ``DIR`` belongs to one run: a
folder holding another is refused unless ``--overwrite``; a ``dt`` more than 10x the
stable step is refused unless ``--force``.

Exit codes: 0 done (also: ``resume`` of a complete run); 2 bad input or a refused
folder (one line naming the parameter or the file, before anything is compiled); 1 a
failed run (an unstable one: the step and the quantity; a write that failed: the file;
``DIR/failure.json`` has the rest); 130 / 143 stopped by SIGINT / SIGTERM at any stage
(with a checkpoint: ``isph-jax resume DIR`` continues); 141 the output pipe closed.
Nothing heavy is imported until a run needs it, so listing and help answer at once.
"""
from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading

from ._version import __version__


def _scene_lines(s) -> list[str]:
    lines = [f"{s.name}: {s.doc}"]
    for p in s.params:
        lines.append(f"  {p.name:<19} default {str(p.default):<9} {p.allowed():<28} {p.doc}")
    return lines


def _measures_text(scene=None) -> str:
    """The summary measures of metrics.json: every run's, then a scene's own."""
    from .measures import SHARED

    lines = ["every run:"] + [f"  {k:<26} {v}" for k, v in SHARED.items()]
    if scene is not None:
        lines += [f"{scene.name}:"] + [f"  {k:<26} {v}" for k, v in scene.measures.items()]
    return "\n".join(lines)


def _scenes_text() -> str:
    from .scenes import SCENES

    return "\n".join(line for s in SCENES.values() for line in _scene_lines(s))


def _resolve(args):
    """(case, config) for the command line's target, file and overrides: everything
    checked, nothing of JAX imported (:mod:`isph_jax.targets`)."""
    from .config import load_config
    from .params import parse_assignments
    from .targets import resolve_config

    given = load_config(args.config) if args.config else {}
    return resolve_config(given, sets=parse_assignments(args.set), target=args.target,
                          trust=args.trust, origin=args.config)


class _Stderr(logging.StreamHandler):
    """A handler on whatever ``sys.stderr`` is when a record comes (not the one of the
    call that set it up)."""

    def emit(self, record):
        self.stream = sys.stderr
        super().emit(record)


def _logging(args):
    """The package's own messages on stderr (other libraries' logging is left alone)."""
    level = logging.WARNING if args.quiet else (logging.DEBUG if args.verbose else logging.INFO)
    log = logging.getLogger("isph_jax")
    for old in [h for h in log.handlers if getattr(h, "isph_jax_cli", False)]:
        log.removeHandler(old)
    handler = _Stderr()
    handler.isph_jax_cli = True
    handler.setFormatter(logging.Formatter("isph-jax: %(message)s"))
    log.addHandler(handler)
    log.setLevel(level)
    log.propagate = False


def _parser():
    ap = argparse.ArgumentParser(prog="isph-jax", description="Incompressible SPH in JAX")
    ap.add_argument("--version", action="version", version=f"isph-jax {__version__}")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a scene or a case of your own", add_help=False)
    r.add_argument("target", nargs="?", default=None,
                   help="a scene name, path/to/case.py[:NAME] or module:NAME")
    r.add_argument("-h", "--help", action="store_true", help="this help, or a scene's parameters")
    r.add_argument("--config", default=None, metavar="FILE",
                   help="TOML (or a run's metrics.json) with the settings")
    r.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter or setting path (repeatable)")
    r.add_argument("--out", default=None, help="output folder (required to run)")
    r.add_argument("--checkpoint-every", type=int, default=None, metavar="N",
                   help="write DIR/checkpoint.h5 every N steps (a multiple of save_every)")
    r.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    r.add_argument("--overwrite", action="store_true",
                   help="replace the run already in --out (its files are removed first)")
    r.add_argument("--force", action="store_true",
                   help="run a dt more than 10x the stable step (refused otherwise)")
    for p in (r, sub.add_parser("resume", help="continue a run from its checkpoint")):
        p.add_argument("--quiet", action="store_true", help="no progress bar, warnings only")
        p.add_argument("--verbose", action="store_true", help="debug messages")
        p.add_argument("--trust", action="store_true",
                       help="run a case file whose content changed since the run was made")
    rs = sub.choices["resume"]
    rs.add_argument("dir", help="the run's output folder")
    rs.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    rs.add_argument("--checkpoint-every", type=int, default=None, metavar="N",
                    help="checkpoint interval (default: the run's own)")
    an = sub.add_parser("animate", help="a GIF or MP4 of a run's frames")
    an.add_argument("dir", help="the run's output folder")
    an.add_argument("--field", default="phase", help="phase|speed|p|phi|kind")
    an.add_argument("--out", default=None, help="file (.gif or .mp4; default DIR/FIELD.gif)")
    an.add_argument("--fps", type=int, default=10)
    sub.add_parser("scenes", help="list scenes with their parameters")
    ms = sub.add_parser("measures", help="what each summary measure of metrics.json means")
    ms.add_argument("scene", nargs="?", help="a scene: its own measures too")
    return ap, r


def _stop(signum, frame):
    """SIGINT / SIGTERM outside the run's own handling (start-up, shutdown, a second
    one, the figures): one line, then exit at once.  Every file already in the folder
    is whole (each is written under a temporary name and renamed); a temporary file cut
    short is removed by the next start, a lock left behind is detected as stale."""
    name = signal.Signals(signum).name
    where = f"; the output so far is in {_OUT[-1]}" if _OUT else ""
    try:
        os.write(2, f"isph-jax: stopped by {name}{where}\n".encode())
    finally:
        os._exit(128 + signum)


def main(argv=None) -> int:
    """The command line (module docstring); returns the exit code."""
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, _stop)
    try:
        return _main(argv)
    except BrokenPipeError:
        try:  # the reader went away (``| head``): no traceback, no second error at exit
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 141
    finally:
        _OUT.clear()
        for sig, handler in old.items():
            signal.signal(sig, handler)


_OUT: list = []  # the folder of the command under way (for the signal message)


def _main(argv=None) -> int:
    ap, run_parser = _parser()
    args = ap.parse_args(argv)
    if args.cmd == "scenes":
        print(_scenes_text())
        sys.stdout.flush()
        return 0
    from .params import ParameterError

    if args.cmd == "measures":
        from .scenes import get_scene

        try:
            scene = None if args.scene is None else get_scene(args.scene)
        except ParameterError as err:
            print(f"isph-jax: error: {err}", file=sys.stderr)
            return 2
        print(_measures_text(scene))
        sys.stdout.flush()
        return 0
    if args.cmd == "run" and args.help:
        if args.target is None:
            run_parser.print_help()
            return 0
        from .scenes import SCENES

        if args.target in SCENES:
            print("\n".join(_scene_lines(SCENES[args.target])))
            print(f"(its summary measures: isph-jax measures {args.target})")
            return 0
        run_parser.print_help()
        return 0
    if args.cmd == "animate":
        from .plots import animate

        try:
            path = animate(args.dir, field=args.field, path=args.out, fps=args.fps)
        except (ParameterError, OSError) as err:
            print(f"isph-jax: error: {err}", file=sys.stderr)
            return 2
        print(path)
        return 0
    _logging(args)
    from .runfolder import OutputError, check_free, check_out, check_resumable

    out = args.dir if args.cmd == "resume" else args.out
    try:
        if out is None:
            raise ParameterError("--out: an output folder is required")
        out = check_out(out)
        _OUT.append(out)
        if args.cmd == "resume":
            check_resumable(out)
        if args.cmd == "run":
            if args.checkpoint_every is not None and args.checkpoint_every < 1:
                raise ParameterError(f"--checkpoint-every: must be a positive multiple of "
                                     f"save_every, got {args.checkpoint_every}")
            check_free(out, overwrite=args.overwrite)
            case, config = _resolve(args)  # all checked, before JAX is imported
            from .setup import build

            setup = build(case, config=config)  # the checks that need the particles
    except ParameterError as err:
        print(f"isph-jax: error: {err}", file=sys.stderr)
        return 2
    from . import api
    from .errors import RunInterrupted, SimulationError

    progress = not args.quiet
    try:
        if args.cmd == "run":
            _, metrics = api.run_scene(setup, out=out, progress=progress,
                                       figures=not args.no_figures,
                                       checkpoint_every=args.checkpoint_every,
                                       overwrite=args.overwrite, force=args.force)
        else:
            _, metrics = api.resume(out, progress=progress, figures=not args.no_figures,
                                    checkpoint_every=args.checkpoint_every, trust=args.trust)
    except ParameterError as err:
        print(f"isph-jax: error: {err}", file=sys.stderr)
        return 2
    except RunInterrupted as err:
        print(f"isph-jax: {err}; isph-jax resume {out} continues", file=sys.stderr)
        return 130 if err.quantity == "sigint" else 143
    except SimulationError as err:
        print(f"isph-jax: run stopped: {err} (output so far in {out}; failure.json has the "
              "details)", file=sys.stderr)
        return 1
    except OutputError as err:
        print(f"isph-jax: run stopped: {err} (the files written before it are whole)",
              file=sys.stderr)
        return 1
    from .metrics import headline

    n = sum(1 for v in metrics.values() if not isinstance(v, (dict, list)))
    print(f"{metrics.get('scene', 'run')}: {headline(metrics)}; files in {out} "
          f"(metrics.json: all {n} measures)")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
