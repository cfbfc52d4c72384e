"""Scene registry: ``get_scene(name)``, ``SCENES`` (name -> Scene).

Every scene is a short module that returns a :class:`~isph_jax.case.Case` built with
the public API, exactly as a user's own case would be."""
from __future__ import annotations

from .base import Scene
from .cavity import SCENE as _cavity
from .single_vortex import SCENE as _single_vortex
from .standing_wave import SCENE as _standing_wave
from .tg_transport import SCENE as _tg_transport
from .tgv import SCENE as _tgv
from .dam_break import SCENE as _dam_break
from .droplet import SCENE as _droplet
from .elliptical_drop import SCENE as _elliptical_drop
from .hydrostatic import SCENE as _hydrostatic
from .hydrostatic_tank import SCENE as _hydrostatic_tank
from .layered_couette import SCENE as _layered_couette
from .oscillating_drop import SCENE as _oscillating_drop
from .poiseuille import SCENE as _poiseuille
from .rayleigh_taylor import SCENE as _rayleigh_taylor
from .rising_bubble import SCENE as _rising_bubble
from .two_phase_cavity import SCENE as _two_phase_cavity
from .zalesak import SCENE as _zalesak

SCENES: dict[str, Scene] = {s.name: s for s in (_tg_transport, _single_vortex, _tgv, _cavity,
                                               _two_phase_cavity, _zalesak, _layered_couette,
                                               _poiseuille, _hydrostatic, _rayleigh_taylor,
                                               _droplet, _rising_bubble, _hydrostatic_tank,
                                               _dam_break, _elliptical_drop,
                                               _standing_wave, _oscillating_drop)}

__all__ = ["SCENES", "Scene", "get_scene"]


def get_scene(name: str) -> Scene:
    """The scene called ``name``; ``ParameterError`` lists the known ones otherwise."""
    from ..params import ParameterError

    if name not in SCENES:
        raise ParameterError(f"scene: must be one of {'|'.join(SCENES)}, got {name!r}")
    return SCENES[name]
