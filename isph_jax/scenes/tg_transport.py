"""``tg-transport``: the paper's Taylor–Green transport with reversal (§5, Fig. 2-4, 7):
the fixed field (5.1) carries a disc of radius 0.4 at (0.5, 0.5) for 400 steps of
0.00125, reverses, and brings it back in 400 more.  The field's normal velocity does not
vanish on the square's sides, so the box is periodic."""
from __future__ import annotations

from typing import Any

from ..lazy import jnp

from .. import sdf
from ..case import Box
from ..options import (Numerics, Options, interface_setting, options, setting,
                       shifting_setting)
from .base import Scene, TRANSPORT_ALIASES, numerics_setting, nx_setting, save_every_setting
from .reversal import MEASURES, dt_setting, steps_setting, reversal_case


def taylor_green_field(x, t):
    """(5.1): ``u = -cos(2 pi x) sin(2 pi y)``, ``v = sin(2 pi x) cos(2 pi y)``. (N,2)->(N,2)."""
    a, b = 2 * jnp.pi * x[:, 0], 2 * jnp.pi * x[:, 1]
    return jnp.stack([-jnp.cos(a) * jnp.sin(b), jnp.sin(a) * jnp.cos(b)], axis=1)


@options
class TgTransportOptions(Options):
    """The ``tg-transport`` scene's settings."""

    nx: int = nx_setting(100)
    steps: int = steps_setting(400)
    dt: float = dt_setting(0.00125)
    radius: float = setting(0.4, "radius of the phase-1 disc", low=0.0, high=0.5,
                            low_open=True)
    shifting: Any = shifting_setting()
    interface: Any = interface_setting()
    numerics: Numerics = numerics_setting()
    save_every: int | None = save_every_setting(50)


def case(o: TgTransportOptions):
    nx, steps, dt, radius, shifting = o.nx, o.steps, o.dt, o.radius, o.shifting
    interface, numerics, save_every = o.interface, o.numerics, o.save_every
    disc = sdf.circle((0.5, 0.5), radius, period=(1.0, 1.0))
    return reversal_case(name="tg-transport", velocity=taylor_green_field, region=disc,
                         box=Box(lo=(0.0, 0.0), hi=(1.0, 1.0), periodic=True), nx=nx,
                         steps=steps, dt=dt, shifting=shifting, interface=interface,
                         numerics=numerics, save_every=save_every,
                         zoom=(0.5 + radius * 0.5**0.5, 0.5 + radius * 0.5**0.5))


SCENE = Scene(name="tg-transport",
              doc="Taylor-Green transport with reversal (paper Fig. 2-4, 7), periodic",
              options=TgTransportOptions, case=case, aliases=TRANSPORT_ALIASES,
              measures=MEASURES)
