"""What a setting allows, and the error that says so.

A :class:`Spec` is the range of one setting as :func:`isph_jax.options.setting`
declares it (read back from the field's metadata by :func:`spec_of`;
nothing declares a Spec by hand).  Every check happens on the host before anything is
compiled; a bad value raises :class:`ParameterError` (a ``ValueError``) whose message
names the parameter and what is allowed, e.g. ``nx: must be an integer in [8, 1000],
got 0``.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, Sequence

__all__ = ["Spec", "ParameterError", "resolve", "parse_assignments", "spec_of", "choice_name",
           "choose"]


class ParameterError(ValueError):
    """Invalid scene parameter (name, allowed values and the offending value)."""


@dataclasses.dataclass(frozen=True)
class Spec:
    """The range of one setting, under the name it is given by (a field's, or a flat
    alias's).

    kind: ``int``, ``float``, ``bool`` or ``str``; ``low``/``high`` bound numbers
    (inclusive; ``low_open`` makes the lower bound exclusive); ``choices`` lists the
    allowed strings; ``default`` ``None`` means "derived from other parameters".
    """

    name: str
    kind: type
    default: Any
    doc: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: Sequence[str] | None = None
    optional: bool = False

    def allowed(self) -> str:
        if self.kind is bool:
            return "true or false"
        if self.choices is not None:
            return "one of " + "|".join(self.choices)
        word = "an integer" if self.kind is int else "a number"
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        br = "(" if self.low_open else "["
        return f"{word} in {br}{lo}, {hi}]"

    def _fail(self, value):
        raise ParameterError(f"{self.name}: must be {self.allowed()}, got {value!r}")

    def coerce(self, value):
        """Convert ``value`` (a Python value or a CLI string) and range-check it."""
        if value is None and (self.optional or self.default is None):
            return None
        if self.kind is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in ("true", "false", "1", "0", "yes", "no"):
                return value.lower() in ("true", "1", "yes")
            self._fail(value)
        if self.kind is str:
            if not isinstance(value, str) or (self.choices is not None and value not in self.choices):
                self._fail(value)
            return value
        try:
            if isinstance(value, bool):
                raise TypeError
            if self.kind is int:
                if isinstance(value, str):
                    value_c = int(value.strip())
                elif isinstance(value, float) and not value.is_integer():
                    raise ValueError
                else:
                    value_c = int(value)
            else:
                value_c = float(value)
        except (TypeError, ValueError):
            self._fail(value)
        if isinstance(value_c, float) and not math.isfinite(value_c):
            self._fail(value)
        if self.low is not None and (value_c < self.low or (self.low_open and value_c == self.low)):
            self._fail(value)
        if self.high is not None and value_c > self.high:
            self._fail(value)
        return value_c


def resolve(specs: Sequence[Spec], given: dict) -> dict:
    """Defaults overridden by ``given``; unknown names and bad values raise
    :class:`ParameterError`."""
    by_name = {p.name: p for p in specs}
    unknown = sorted(set(given) - set(by_name))
    if unknown:
        raise ParameterError(
            f"{unknown[0]}: unknown parameter; allowed: {', '.join(sorted(by_name))}"
        )
    out = {}
    for p in specs:
        out[p.name] = p.coerce(given[p.name]) if p.name in given else p.default
    return out


def parse_assignments(items: Sequence[str]) -> dict:
    """``["nx=50", "shifting=xu"]`` -> ``{"nx": "50", "shifting": "xu"}`` (strings); a
    name given twice is refused (which one was meant cannot be known)."""
    out = {}
    for item in items:
        if "=" not in item:
            raise ParameterError(f"--set: expected NAME=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        name = name.strip()
        if name in out:
            raise ParameterError(f"{name}: given twice with --set ({name}={out[name]} and "
                                 f"{name}={value.strip()}); give it once")
        out[name] = value.strip()
    return out


def choice_name(names: dict, value) -> str | None:
    """The string of ``names`` (a setting's) that names ``value``: a ``None`` entry
    matches None, a class its instances, a ``partial`` its instances with those keywords;
    the first entry of the value's class where no keywords match."""
    loose = None
    for name, make in names.items():
        if make is None:
            if value is None:
                return name
            continue
        cls = make.func if isinstance(make, functools.partial) else make
        if type(value) is cls:
            kw = make.keywords if isinstance(make, functools.partial) else {}
            if all(getattr(value, k) == v for k, v in kw.items()):
                return name
            loose = loose or name
    return loose


def choose(names: dict, name: str, old=None):
    """The value ``name`` stands for in ``names``; ``old`` where it already is one
    (so that its own settings are kept)."""
    if name not in names:
        raise KeyError(name)
    if old is not None and choice_name(names, old) == name:
        return old
    make = names[name]
    return None if make is None else make()


def spec_of(f: dataclasses.Field, *, name: str | None = None, default=dataclasses.MISSING
            ) -> Spec:
    """The range of field ``f`` as a :class:`~isph_jax.params.Spec` under ``name`` (the
    field's own by default), with ``default`` (the field's by default).  A field with
    ``names`` takes its strings (true/false: a bool)."""
    m = f.metadata
    if default is dataclasses.MISSING:
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING \
            else f.default
    name = name or f.name
    if m.get("names"):
        keys = tuple(m["names"])
        is_bool = keys == ("true", "false")
        label = choice_name(m["names"], default)
        return Spec(name, bool if is_bool else str, label == "true" if is_bool else label,
                    m.get("doc", ""), choices=None if is_bool else keys)
    return Spec(name, m["kind"], default, m.get("doc", ""), m.get("low"), m.get("high"),
                m.get("low_open", False), m.get("choices"), optional=default is None)
