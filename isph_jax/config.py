"""Strings to option objects, in one place: the flat parameters of the command line, of
TOML files and of ``run_scene(name, **params)``.

A registered scene (:mod:`isph_jax.scenes`) is a function of its own parameters and of
option objects (``solver=ISPH(...)``, ``numerics=Numerics(...)``, ...).  Its flat
parameters are its own plus the *flags* below, each a name for a setting of those
options (``shift_c`` is ``solver.shifting.c``; ``shifting=none`` is
``solver.shifting=None``).  A flag's default, range and doc are those of the option
field it names, in the scene's default options: one source for the CLI, the Python API
and the error messages.

Configuration files: ``isph-jax run SCENE --config run.toml`` reads top-level keys as
parameters (``scene = "tgv"`` may name the scene, ``case = "file.py:obj"`` a case); for
a case, dotted keys (TOML tables) are setting paths.  :func:`dump_toml` writes the
resolved configuration back, so a run's ``config.toml`` reproduces it.
"""
from __future__ import annotations

import ast
import dataclasses
import importlib
import importlib.util
import inspect
import json
import math
import os
import tomllib
from typing import Any, Callable, Mapping, Sequence

from .case import Case
from .options import CG, Explicit, Fickian, Implicit, Jacobi, TaylorPhi, TwoLevel, Xu
from .params import Param, ParameterError

__all__ = ["Flag", "FLOW_FLAGS", "TRANSPORT_FLAGS", "scene_params", "scene_options",
           "inactive_flags",
           "load_config", "dump_toml", "flatten"]


@dataclasses.dataclass(frozen=True)
class Flag:
    """A flat name for the option setting at ``path`` (relative to the scene function's
    keyword arguments).  ``choices``: for a setting that holds an option object, the
    string for each: ``{"none": lambda old: None, "xu": lambda old: Xu()}``, and
    ``name_of(value)`` the string of a value."""

    name: str
    path: str
    doc: str | None = None
    choices: Mapping[str, Callable] | None = None
    name_of: Callable | None = None


def _keep(cls, **kw):
    """A choice factory: the old object if it is already a ``cls``, else ``cls(**kw)``."""
    return lambda old: old if isinstance(old, cls) and not kw else cls(**kw)


_SHIFTING = Flag("shifting", "shifting", "particle shifting: Xu (4.1), Fickian (Lind et al. "
                 "2012, A = 2), or none",
                 choices={"none": lambda old: None, "xu": _keep(Xu), "fickian": _keep(Fickian)},
                 name_of=lambda v: "none" if v is None else
                 ("fickian" if isinstance(v, Fickian) else "xu"))
_SHIFT = [
    _SHIFTING,
    Flag("shift_c", "shifting.c", "Xu shifting constant C in (4.1)"),
    Flag("shift_classes", "shifting.classes",
         "random particle classes the Xu shift sweeps in turn (1: all at once; k > 1: each "
         "class sees the classes before it shifted, a k-colour Gauss-Seidel sweep that "
         "breaks a lattice's symmetry)"),
    Flag("shift_interface", "shifting.near_interface",
         "the shift within the kernel support of Phi = 0: free, tangential (its "
         "component along grad Phi removed), or still (no shift there)"),
]
_PHI = Flag("phi_correction", "interface", "Taylor correction of Phi after each shift (5.3)",
            choices={"true": _keep(TaylorPhi), "false": lambda old: None},
            name_of=lambda v: v is not None)
_PHI_MORE = [
    Flag("phi_order", "interface.order",
         "order of the Taylor correction of Phi: 1 (5.3), or 2 (with its SPH Hessian)"),
    Flag("phi_conservative", "interface.conservative",
         "offset Phi near its zero level after the correction so that the phase-1 volume "
         "keeps its start value"),
    Flag("redistance_every", "interface.redistance_every",
         "restore Phi to a signed distance every k steps (0: never)"),
]
_VISCOUS = {"explicit": _keep(Explicit), "implicit": lambda old: Implicit(theta=1.0),
            "crank-nicolson": lambda old: Implicit(theta=0.5)}
_NUMERICS = [
    Flag("kernel", "numerics.kernel"),
    Flag("h_factor", "numerics.h_factor"),
    Flag("skin", "numerics.skin"),
    Flag("dtype", "numerics.dtype"),
]


def _prefixed(flags, prefix):
    return [dataclasses.replace(f, path=f"{prefix}{f.path}") for f in flags]


FLOW_FLAGS = [
    Flag("dt", "numerics.dt", "time step (default: the advective/viscous limit)"),
    Flag("cfl", "numerics.cfl", "fraction of the stable time step used when dt is not set"),
    Flag("courant", "numerics.courant",
         "advective Courant number C of the stable step dt <= C h / u_ref (scaled by cfl)"),
    Flag("viscous", "solver.viscous",
         "viscous predictor (3.2): explicit Euler (time step <= 0.125 h^2 / nu), or a second "
         "CG per step: backward Euler ('implicit') or Crank-Nicolson, which lift the viscous "
         "time-step limit", choices=_VISCOUS,
         name_of=lambda v: "explicit" if isinstance(v, Explicit) else
         ("implicit" if v.theta == 1.0 else "crank-nicolson")),
    *_prefixed(_SHIFT, "solver."),
    Flag("velocity_correction", "solver.velocity_correction"),
    Flag("density_relaxation", "solver.density_relaxation",
         "alpha of the density-invariance PPE source (0: the paper's divergence-only PPE)"),
    Flag("pressure_gradient", "solver.pressure_gradient",
         "pressure gradient in (3.4): the paper's difference form (2.6) or the "
         "momentum-conserving symmetric form"),
    Flag("cg_tol", "solver.cg.tol", "CG relative residual tolerance"),
    Flag("cg_maxiter", "solver.cg.maxiter", "CG iteration cap"),
    Flag("preconditioner", "solver.cg.preconditioner",
         "CG preconditioner: Jacobi + coarse-grid correction, or Jacobi alone",
         choices={"two-level": _keep(TwoLevel), "jacobi": _keep(Jacobi)},
         name_of=lambda v: "jacobi" if isinstance(v, Jacobi) else "two-level"),
    Flag("coarse_block", "solver.cg.preconditioner.block"),
    *_NUMERICS,
]
TWO_PHASE_FLAGS = [
    dataclasses.replace(_PHI, path="solver.interface"),
    *_prefixed(_PHI_MORE, "solver."),
    Flag("viscosity_mean", "solver.viscosity_mean", "mu_ij across the interface"),
    Flag("viscous_stress", "solver.viscous_stress"),
    Flag("csf_width", "solver.csf_width"),
]
TRANSPORT_FLAGS = [*_SHIFT, _PHI, *_PHI_MORE, Flag("renormalise", "interface.renormalise"),
                   *_NUMERICS]
SAVE_EVERY = Param("save_every", int, None, "steps between saved frames (default: the "
                   "scene's)", 1, 10**6, optional=True)


def _get(obj, path: str):
    """(the object holding the last key, the value) at ``path``; (None, None) where the
    path leads through an option that is off or of another kind (``shift_c`` once
    ``shifting = none``, ``coarse_block`` with the Jacobi preconditioner)."""
    owner = None
    for key in path.split("."):
        if obj is None or not (key in obj if isinstance(obj, Mapping) else hasattr(obj, key)):
            return None, None
        owner = obj
        obj = obj[key] if isinstance(obj, Mapping) else getattr(obj, key)
    return owner, obj


def _set(obj, path: str, value):
    key, _, rest = path.partition(".")
    if isinstance(obj, Mapping):
        return {**obj, key: value if not rest else _set(obj[key], rest, value)}
    return dataclasses.replace(obj, **{key: value if not rest else _set(getattr(obj, key),
                                                                        rest, value)})


def _field(owner, name):
    for f in dataclasses.fields(owner):
        if f.name == name:
            return f
    raise KeyError(name)


def _param(flag: Flag, defaults: dict) -> Param:
    """The Param of a flag, from the option field it names in ``defaults``."""
    owner, value = _get(defaults, flag.path)
    if flag.choices is not None:
        names = tuple(flag.choices)
        kind = bool if names == ("true", "false") else str
        default = flag.name_of(value)
        return Param(flag.name, kind, default, flag.doc or "", choices=None if kind is bool
                     else names)
    if owner is None:  # the option the flag belongs to is off in the scene's defaults
        raise ValueError(f"flag {flag.name}: {flag.path} is not set in the defaults")
    meta = _field(owner, flag.path.rsplit(".", 1)[-1]).metadata
    return Param(flag.name, meta["kind"], value, flag.doc or meta.get("doc", ""),
                 meta.get("low"), meta.get("high"), meta.get("low_open", False),
                 meta.get("choices"), optional=value is None)


def scene_defaults(fn: Callable) -> dict:
    """The keyword defaults of a scene function."""
    return {k: p.default for k, p in inspect.signature(fn).parameters.items()
            if p.default is not inspect.Parameter.empty}


def scene_params(own: Sequence[Param], flags: Sequence[Flag], fn: Callable) -> list[Param]:
    """A scene's flat parameters: its own, then its flags', then ``save_every``."""
    defaults = scene_defaults(fn)
    out = list(own) + [_param(f, defaults) for f in flags]
    if "save_every" in defaults:
        out.append(dataclasses.replace(SAVE_EVERY, default=defaults["save_every"]))
    return out


def _apply_choices(opts: dict, prm: dict, flags: Sequence[Flag]) -> dict:
    """``opts`` with every choice flag of ``prm`` applied (``shifting=none`` -> None)."""
    for flag in flags:
        if flag.choices is not None:
            value = prm[flag.name]
            key = str(value).lower() if isinstance(value, bool) else value
            _, old = _get(opts, flag.path)
            opts = _set(opts, flag.path, flag.choices[key](old))
    return opts


def scene_options(prm: dict, own: Sequence[Param], flags: Sequence[Flag], fn: Callable) -> dict:
    """The keyword arguments of the scene function for resolved flat parameters
    ``prm``: its own parameters as given, and its option objects with every flag
    applied (choices first, so ``shifting=none`` drops the shift's own settings)."""
    defaults = scene_defaults(fn)
    kwargs = {p.name: prm[p.name] for p in own}
    opts = _apply_choices({k: v for k, v in defaults.items() if k not in kwargs}, prm, flags)
    for flag in flags:
        if flag.choices is None:
            owner, _ = _get(opts, flag.path)
            if owner is not None:  # e.g. shift_c once shifting=none: nothing to set
                opts = _set(opts, flag.path, prm[flag.name])
    if "save_every" in prm:
        opts["save_every"] = prm["save_every"]
    return {**opts, **kwargs}


def inactive_flags(prm: dict, flags: Sequence[Flag], fn: Callable) -> list[str]:
    """The flags of resolved parameters ``prm`` whose option is off once the choices
    are applied (``shift_c`` with ``shifting = none``): they set nothing."""
    opts = _apply_choices(dict(scene_defaults(fn)), prm, flags)
    return [f.name for f in flags if f.choices is None and _get(opts, f.path)[0] is None]


# --- files ----------------------------------------------------------------------------

def flatten(d: Mapping, prefix: str = "") -> dict:
    """Nested tables to dotted keys: ``{"solver": {"cg": {"tol": 1e-8}}}`` ->
    ``{"solver.cg.tol": 1e-8}``."""
    out = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def load_config(path: str) -> dict:
    """Read a configuration file: TOML, or the JSON a run writes (``metrics.json``'s
    ``config`` entry, or a plain object).  Returns a flat dict (dotted keys)."""
    try:
        if str(path).endswith(".json"):
            with open(path) as f:
                data = json.load(f)
            data = data.get("config", data)
        else:
            with open(path, "rb") as f:
                data = tomllib.load(f)
    except FileNotFoundError:
        raise ParameterError(f"--config: no such file {path!r}") from None
    except IsADirectoryError:
        raise ParameterError(f"--config: {path} is a folder; give a TOML file (a run's "
                             "config.toml)") from None
    except OSError as err:
        raise ParameterError(f"--config: cannot read {path}: {err.strerror or err}") from None
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ParameterError(f"--config: {path} is not valid TOML/JSON: {err}") from None
    if not isinstance(data, Mapping):
        raise ParameterError(f"--config: {path} must hold a table of settings")
    return flatten(data)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v) or math.isinf(v):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(e) for e in v) + "]"
    raise TypeError(f"cannot write {v!r} to TOML")


def dump_toml(config: Mapping) -> str:
    """A flat configuration (dotted keys allowed, ``None`` values left out: they mean
    "the default") as TOML text; floats keep every digit (``repr``)."""
    lines = ["# the resolved configuration of an isph-jax run: isph-jax run --config FILE"]
    for k, v in config.items():
        if v is None:
            continue
        key = ".".join(json.dumps(p) if not p.replace("_", "").replace("-", "").isalnum()
                       else p for p in str(k).split("."))
        lines.append(f"{key} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"


def config_of(value: Any) -> Any:
    """A JSON-able description of a setting value (functions by qualified name)."""
    if callable(value) and not isinstance(value, type):
        mod = getattr(value, "__module__", "?")
        return f"<function {mod}.{getattr(value, '__qualname__', repr(value))}>"
    return value


def _check_defines(path: str, name: str) -> None:
    """Refuse (before the file runs) a source file that binds no top-level ``name``."""

    try:
        with open(path, "rb") as f:
            tree = ast.parse(f.read(), filename=path)
    except (OSError, SyntaxError, ValueError) as err:
        raise ParameterError(f"case: {path} cannot be read as Python: {err}") from None
    bound = set()
    for node in tree.body:
        targets = []
        if isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            bound.add(node.name)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            bound.update((a.asname or a.name).split(".")[0] for a in node.names)
        for t in targets:
            bound.update(n.id for n in ast.walk(t) if isinstance(n, ast.Name))
    if name not in bound:
        raise ParameterError(f"case: {path} defines no top-level {name!r} (checked before "
                             "running it)")


def load_object(spec: str):
    """The object a user case names: ``path/to/file.py`` (its ``case``, or its only
    :class:`~isph_jax.case.Case`), ``path/to/file.py:name`` or ``package.module:name``.
    Returns ``(object, spec)`` with the spec made absolute (a file's path), so that a
    saved configuration finds it again from anywhere."""
    path, _, name = spec.partition(":") if not spec.endswith(".py") else (spec, "", "")
    if path.endswith(".py"):
        path = os.path.abspath(path)
        if not os.path.isfile(path):
            raise ParameterError(f"case: no such file {path!r}")
        if name:
            _check_defines(path, name)
        mod_name = "isph_jax_user_case_" + os.path.splitext(os.path.basename(path))[0]
        loader = importlib.util.spec_from_file_location(mod_name, path)
        module = importlib.util.module_from_spec(loader)
        try:
            loader.loader.exec_module(module)
        except ParameterError:
            raise
        except Exception as err:
            raise ParameterError(f"case: {path} failed to load: {type(err).__name__}: "
                                 f"{err}") from err
        where = path
    else:
        if not name:
            raise ParameterError(f"case: {spec!r}: give module:NAME (a module is not "
                                 "imported without the object it should define)")
        try:
            found = importlib.util.find_spec(path)
        except (ImportError, ValueError) as err:
            raise ParameterError(f"case: cannot import {path!r}: {err}") from None
        if found is None:
            raise ParameterError(f"case: no module named {path!r}")
        if found.origin and found.origin.endswith(".py"):
            _check_defines(found.origin, name)  # before anything of it runs
        try:
            module = importlib.import_module(path)
        except ImportError as err:
            raise ParameterError(f"case: cannot import {path!r}: {err}") from None
        where = path
    if not name:
        cases = [k for k, v in vars(module).items() if isinstance(v, Case)]
        name = "case" if "case" in vars(module) else (cases[0] if len(cases) == 1 else "")
        if not name:
            raise ParameterError(f"case: {where} defines {len(cases)} Case objects; name one "
                                 f"as {where}:NAME (found: {', '.join(cases) or 'none'})")
    if not hasattr(module, name):
        raise ParameterError(f"case: {where} has no object {name!r}")
    return getattr(module, name), f"{where}:{name}"
