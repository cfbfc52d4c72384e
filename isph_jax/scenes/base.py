"""What a registered scene is: a function that returns a :class:`~isph_jax.case.Case`,
its own typed parameters, and the flags (:mod:`isph_jax.config`) that name settings of
its options on the command line."""
from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

from ..config import scene_options, scene_params
from ..params import Param, resolve

__all__ = ["Scene"]


@dataclasses.dataclass(frozen=True)
class Scene:
    """A named scene.  ``case(**kwargs) -> Case``: keyword-only, its parameters' and its
    options' defaults in its signature; ``own``: the parameters it takes itself;
    ``flags``: the option settings it exposes by flat name."""

    name: str
    doc: str
    case: Callable
    own: Sequence[Param]
    flags: Sequence = ()

    @property
    def params(self) -> list[Param]:
        """Every flat parameter, with defaults, ranges and docs."""
        return scene_params(self.own, self.flags, self.case)

    def resolve(self, given: dict) -> dict:
        """Defaults overridden by ``given``, validated (ParameterError otherwise)."""
        return resolve(self.params, given)

    def make_case(self, prm: dict):
        """The Case for resolved parameters ``prm``."""
        return self.case(**scene_options(prm, self.own, self.flags, self.case))
