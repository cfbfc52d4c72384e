"""What a run names, resolved to a :class:`~isph_jax.case.Case` and its configuration,
without JAX.

A target is a registered scene (by name, with flat parameters), a ``Case`` (with
setting overrides by path), a case file or module (``path/to/case.py[:NAME]``,
``package.module:NAME``), or a saved configuration (``scene = ...`` or ``case = ...``
with the rest).  Everything here is plain Python: every parameter, setting and case
file is checked, and its :class:`~isph_jax.params.ParameterError` raised, before JAX or
jax-md is imported (the command line answers a bad input in well under a second).
Building (:func:`isph_jax.setup.build`) is the next layer.
"""
from __future__ import annotations

import hashlib
import os

from .case import Case
from .paths import parse_value, settings, with_settings
from .config import load_object
from .params import ParameterError
from .scenes import SCENES, Scene, get_scene

__all__ = ["resolve_case", "resolve_config", "resolve_spec", "case_sha256",
           "check_case_file", "file_sha256"]


PYTHON = "python:"  # the recorded case of a run made from a Case object, not a file


def file_sha256(path) -> str:
    """The SHA-256 of a file's content (hex)."""
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def _case_path(spec: str) -> str | None:
    """The file a case spec names (``path.py`` or ``path.py:NAME``), or None (a module)."""
    path = spec if spec.endswith(".py") else spec.partition(":")[0]
    return path if path.endswith(".py") else None


def case_sha256(spec: str) -> str | None:
    """The SHA-256 of the case file a spec names (None for a module target)."""
    path = _case_path(spec)
    return None if path is None else file_sha256(path)


def check_case_file(spec: str, digest: str | None, *, trust: bool = False) -> None:
    """Refuse (ParameterError naming ``case``) to run the case file of ``spec``
    (``path.py[:NAME]``) where its content no longer has the SHA-256 ``digest`` recorded
    with the run, unless ``trust``.  ``digest`` None: nothing recorded, nothing checked."""
    path = _case_path(spec)
    if digest is None or trust or path is None:
        return
    if not os.path.isfile(path):
        raise ParameterError(f"case: the run's case file {path} is gone")
    now = file_sha256(path)
    if now != digest:
        raise ParameterError(f"case: {path} changed since the run was made (sha256 "
                             f"{digest[:12]}... recorded, {now[:12]}... now); it is not run "
                             "unless you pass --trust (trust=True)")


def resolve_case(target, params: dict | None = None) -> tuple[Case, dict]:
    """The Case and the resolved configuration for a scene (name or :class:`Scene`) and
    its flat parameters, for a Case and setting overrides by path
    (``{"solver.shifting.c": 0.02}``), or for a case file or module spec
    (``path/to/case.py[:NAME]``, ``module:NAME``; :func:`resolve_spec`)."""
    params = dict(params or {})
    if isinstance(target, str) and (target.endswith(".py") or ":" in target):
        return resolve_spec(target, params)
    if isinstance(target, str):
        target = get_scene(target)
    if isinstance(target, Scene):
        prm = target.resolve(params)
        return target.make_case(prm), {"scene": target.name, **prm}
    if isinstance(target, Case):
        case = with_settings(target, params) if params else target
        # a Case object made in Python: recorded as such (a case file or module spec
        # replaces it in resolve_spec), so that a replay names what it needs
        return case, {"case": f"{PYTHON}{case.name}", **settings(case)}
    raise ParameterError(f"scene: must be a scene name or a Case, got {target!r}")


def resolve_spec(spec: str, params: dict | None = None, *, sets: dict | None = None,
                 digest: str | None = None, trust: bool = False) -> tuple[Case, dict]:
    """A case file or module (``path.py[:NAME]``, ``module:NAME``, holding a Case or a
    Scene) with overrides: ``params`` typed (a configuration file's), ``sets`` as text
    (the command line's ``--set``: TOML literals for a Case's setting paths, a scene's
    own parsing for its flat parameters).  ``digest``: the file's SHA-256 recorded with
    a run (a changed file is refused unless ``trust``).  The configuration records the
    spec and the file's hash."""
    check_case_file(spec, digest, trust=trust)
    obj, spec = load_object(spec)
    if not isinstance(obj, (Scene, Case)):
        raise ParameterError(f"case: {spec} is a {type(obj).__name__}, not a Case")
    sets = dict(sets or {})
    if isinstance(obj, Case):
        sets = {k: parse_value(v) for k, v in sets.items()}
    case, config = resolve_case(obj, {**(params or {}), **sets})
    if "case" in config:
        config["case"] = spec
        sha = case_sha256(spec)
        if sha is not None:
            config["case_sha256"] = sha
    return case, config


def resolve_config(config: dict, *, sets: dict | None = None, target=None,
                   trust: bool = False, origin: str | None = None) -> tuple[Case, dict]:
    """The run a configuration describes (``scene = NAME`` with flat parameters, or
    ``case = "file.py:NAME"`` with setting paths and ``case_sha256``), with ``sets``
    (text values, as ``--set`` gives them) on top; ``target`` (a scene name or a case
    spec given on the command line) replaces the file's; ``origin``: the file the
    configuration came from (named in errors)."""
    config = dict(config)
    where = f" in {origin}" if origin else ""
    for key in ("scene", "case", "case_sha256"):
        if key in config and not isinstance(config[key], str):
            raise ParameterError(f"{key}: must be a string{where}, got {config[key]!r}")
    scene, case = config.pop("scene", None), config.pop("case", None)
    named = scene or case
    digest = config.pop("case_sha256", None)
    sets = dict(sets or {})
    name = target or named
    if name is None:
        raise ParameterError("scene: give a scene name, a case file or a configuration "
                             "with scene = ... or case = ...")
    if name.startswith(PYTHON):
        raise ParameterError(
            f"case: the run{where} was made from a Case object in Python "
            f"({name[len(PYTHON):]!r}), which a configuration cannot import; put the case "
            "in a file and run that (isph-jax run my_case.py --config ...), or run it from "
            "Python again")
    if name in SCENES:  # an unset (None) parameter takes its default
        return resolve_case(name, {**{k: v for k, v in config.items() if v is not None},
                                   **sets})
    if name.endswith(".py") or ":" in name:
        return resolve_spec(name, config, sets=sets, trust=trust,
                            digest=None if target is not None else digest)
    get_scene(name)  # the error lists the scenes
    raise AssertionError("unreachable")  # pragma: no cover
