"""``single-vortex``: the Rider–Kothe single vortex (5.4) in a walled unit square, a disc
of radius 0.15 at (0.5, 0.75) (the paper's "1.5" cannot fit in the unit square: it is
the standard disc of radius 0.15), 1000 steps of 0.001, reversed, 1000 more."""
from __future__ import annotations

from typing import Any

from ..lazy import jnp

from .. import sdf
from ..case import Box
from ..options import (Numerics, Options, interface_setting, options, setting,
                       shifting_setting)
from .base import Scene, TRANSPORT_ALIASES, numerics_setting, nx_setting, save_every_setting
from .reversal import MEASURES, dt_setting, steps_setting, reversal_case


def single_vortex_field(x, t):
    """From ``Psi = sin^2(pi x) sin^2(pi y) / pi`` (5.4): ``u = dPsi/dy``,
    ``v = -dPsi/dx``. (N, 2) -> (N, 2)."""
    px, py = jnp.pi * x[:, 0], jnp.pi * x[:, 1]
    u = jnp.sin(px) ** 2 * jnp.sin(2 * py)
    v = -jnp.sin(2 * px) * jnp.sin(py) ** 2
    return jnp.stack([u, v], axis=1)


@options
class SingleVortexOptions(Options):
    """The ``single-vortex`` scene's settings."""

    nx: int = nx_setting(100)
    steps: int = steps_setting(1000)
    dt: float = dt_setting(0.001)
    radius: float = setting(0.15, "radius of the phase-1 disc", low=0.0, high=0.5,
                            low_open=True)
    shifting: Any = shifting_setting()
    interface: Any = interface_setting()
    numerics: Numerics = numerics_setting()
    save_every: int | None = save_every_setting(100)


def case(o: SingleVortexOptions):
    nx, steps, dt, radius, shifting = o.nx, o.steps, o.dt, o.radius, o.shifting
    interface, numerics, save_every = o.interface, o.numerics, o.save_every
    return reversal_case(name="single-vortex", velocity=single_vortex_field,
                         region=sdf.circle((0.5, 0.75), radius),
                         box=Box(lo=(0.0, 0.0), hi=(1.0, 1.0)), nx=nx, steps=steps, dt=dt,
                         shifting=shifting, interface=interface, numerics=numerics,
                         save_every=save_every,
                         zoom=(0.5 + radius * 0.5**0.5, 0.75 + radius * 0.5**0.5))


SCENE = Scene(name="single-vortex", doc="single vortex with reversal (paper Fig. 5-6), walls",
              options=SingleVortexOptions, case=case, aliases=TRANSPORT_ALIASES,
              measures=MEASURES)
