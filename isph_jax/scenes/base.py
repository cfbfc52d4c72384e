"""What a registered scene is: a function that returns a :class:`~isph_jax.case.Case`,
its own typed parameters, and the flags (:mod:`isph_jax.config`) that name settings of
its options on the command line."""
from __future__ import annotations

import dataclasses
import logging
from typing import Callable, Mapping, Sequence

from ..config import inactive_flags, scene_options, scene_params
from ..params import Param, resolve

log = logging.getLogger("isph_jax")

__all__ = ["Scene"]


@dataclasses.dataclass(frozen=True)
class Scene:
    """A named scene.  ``case(**kwargs) -> Case``: keyword-only, its parameters' and its
    options' defaults in its signature; ``own``: the parameters it takes itself;
    ``flags``: the option settings it exposes by flat name; ``measures``: what each of
    its own summary measures means (the shared ones: :data:`isph_jax.measures.SHARED`)."""

    name: str
    doc: str
    case: Callable
    own: Sequence[Param]
    flags: Sequence = ()
    measures: Mapping[str, str] = dataclasses.field(default_factory=dict)

    @property
    def params(self) -> list[Param]:
        """Every flat parameter, with defaults, ranges and docs."""
        return scene_params(self.own, self.flags, self.case)

    def resolve(self, given: dict) -> dict:
        """Defaults overridden by ``given``, validated (ParameterError otherwise).  A
        flag whose option is off (``shift_c`` with ``shifting = none``) resolves to None,
        so that it is not recorded as if it mattered; given, it is warned about."""
        prm = resolve(self.params, given)
        for name in inactive_flags(prm, self.flags, self.case):
            if name in given and given[name] is not None:
                why = ", ".join(f"{k} = {prm[k]}" for k in self._switches(name))
                log.warning("%s: ignored, its option is off%s; not recorded", name,
                            f" ({why})" if why else "")
            prm[name] = None
        return prm

    def _switches(self, name: str) -> list[str]:
        """The choice flags whose path leads to flag ``name``'s (what turned it off)."""
        path = next(f.path for f in self.flags if f.name == name)
        return [f.name for f in self.flags if f.choices is not None
                and path.startswith(f.path + ".")]

    def make_case(self, prm: dict):
        """The Case for resolved parameters ``prm``."""
        return self.case(**scene_options(prm, self.own, self.flags, self.case))
