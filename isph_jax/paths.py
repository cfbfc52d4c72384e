"""Settings by dotted path, for a case or any option: :func:`settings` lists them
(numbers, strings, bools, vectors; ``phases.0.mu``, ``solver.shifting.c``,
``box.walls.top.velocity``, ``stages.0.params.g``), :func:`traceable` the float ones a
differentiable run may trace, :func:`lookup` reads one, :func:`with_settings` replaces
values by path (validated again), :func:`parse_value` reads a command-line value.  JAX-free."""
from __future__ import annotations

import dataclasses
import tomllib
from typing import Any, Mapping

import numpy as np

from .case import is_vector
from .options import is_traced
from .params import ParameterError

__all__ = ["settings", "traceable", "with_settings", "lookup", "parse_value"]


def _children(obj):
    """(key, value, field-or-None) of a case node's children."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return [(f.name, getattr(obj, f.name), f) for f in dataclasses.fields(obj)
                if not f.metadata.get("opaque")]
    if isinstance(obj, Mapping):
        return [(str(k), v, None) for k, v in obj.items()]
    if isinstance(obj, (list, tuple)) and obj and all(
            dataclasses.is_dataclass(v) for v in obj):
        return [(str(i), v, None) for i, v in enumerate(obj)]
    return None


def _leaf(value) -> bool:
    if isinstance(value, (bool, int, float, str, np.number)) and not isinstance(value, bytes):
        return True
    return is_vector(value) and len(value) > 0


def settings(obj, *, static: bool | None = None, prefix: str = "") -> dict[str, Any]:
    """Every setting of a case (or an option) by dotted path: numbers, strings, bools
    and vectors; functions and ``None`` are not settings.  ``static=False``: only those
    that can be traced; ``static=True``: only the static ones."""
    out: dict[str, Any] = {}
    for key, value, f in _children(obj) or []:
        path = f"{prefix}{key}"
        is_static = bool(f is not None and f.metadata.get("static"))
        kids = _children(value)
        if kids is not None and not _leaf(value):
            if not is_static or static is not False:
                out.update(settings(value, static=static, prefix=path + "."))
        elif _leaf(value):
            if static is None or static == is_static:
                out[path] = tuple(value) if isinstance(value, (list, tuple)) else value
    return out


def traceable(case) -> dict[str, Any]:
    """The float settings (numbers and vectors) a differentiable run may trace."""
    def is_float(v):
        return (isinstance(v, (float, np.floating)) or
                (isinstance(v, tuple) and not any(isinstance(e, bool) for e in v)))
    return {k: v for k, v in settings(case, static=False).items() if is_float(v)}


def lookup(obj, path: str):
    """``(owner, value)`` at dotted ``path``: the object holding its last key and the
    value there; ``(None, None)`` where the path leads through a setting that is off or
    of another kind (``shifting.c`` once ``shifting`` is None)."""
    owner = None
    for key in path.split("."):
        kids = _children(obj)
        found = None if kids is None else next((v for k, v, _ in kids if k == key), _NONE)
        if kids is None or found is _NONE:
            return None, None
        owner, obj = obj, found
    return owner, obj


_NONE = object()


def _replace_path(obj, keys: list[str], value, full: str):
    key = keys[0]
    if dataclasses.is_dataclass(obj):
        names = [f.name for f in dataclasses.fields(obj)]
        if key not in names:
            raise ParameterError(f"{full}: {type(obj).__name__} has no setting {key!r}; it has "
                                 f"{', '.join(names)}")
        old = getattr(obj, key)
        new = value if len(keys) == 1 else _replace_path(old, keys[1:], value, full)
        return dataclasses.replace(obj, **{key: new})
    if isinstance(obj, Mapping):
        if key not in obj:
            raise ParameterError(f"{full}: no entry {key!r}; there are {', '.join(map(str, obj))}")
        new = value if len(keys) == 1 else _replace_path(obj[key], keys[1:], value, full)
        return {**obj, key: new}
    if isinstance(obj, (list, tuple)):
        if not key.isdigit() or int(key) >= len(obj):
            raise ParameterError(f"{full}: index {key!r} out of range (0..{len(obj) - 1})")
        items = list(obj)
        i = int(key)
        items[i] = value if len(keys) == 1 else _replace_path(items[i], keys[1:], value, full)
        return type(obj)(items) if isinstance(obj, tuple) else items
    raise ParameterError(f"{full}: {key!r} is not a setting")


def _coerce_like(old, value, path):
    """A value from a file or the command line, converted to the type of the setting
    it replaces (an int for a float, a list for a vector)."""
    if is_traced(value) or old is None or callable(old):
        return value
    if isinstance(old, bool):
        return value
    if isinstance(old, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(old, tuple) and isinstance(value, list):
        return tuple(value)
    return value


def with_settings(obj, values: Mapping[str, Any]):
    """A copy of a case with settings replaced by dotted path (validated again)."""
    current = settings(obj)
    for path, value in values.items():
        if not isinstance(path, str) or not path:
            raise ParameterError(f"setting path: must be a dotted name, got {path!r}")
        value = _coerce_like(current.get(path), value, path)
        obj = _replace_path(obj, path.split("."), value, path)
    return obj


def parse_value(text: str):
    """A command-line value: a TOML literal (``0.5``, ``true``, ``[1.0, 0.0]``,
    ``"quintic"``), else the text itself."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text

