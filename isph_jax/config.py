"""Configuration files and user cases: reading, writing, loading.

A scene's flat parameters (``nx``, ``shift_c``, ...) are its settings and aliases
(:mod:`isph_jax.scenes.base`).  Configuration files: ``isph-jax run SCENE --config
run.toml`` reads top-level keys as parameters (``scene = "tgv"`` may name the scene,
``case = "file.py:obj"`` a case); for a case, dotted keys (TOML tables) are setting
paths.  :func:`dump_toml` writes the
resolved configuration back, so a run's ``config.toml`` reproduces it.
"""
from __future__ import annotations

import ast
import importlib
import importlib.util
import json
import math
import os
import tomllib
from typing import Any, Mapping

from .case import Case
from .params import ParameterError

__all__ = ["load_config", "dump_toml", "flatten", "load_object", "config_of"]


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
