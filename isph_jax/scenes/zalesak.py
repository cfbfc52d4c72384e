"""``zalesak``: Zalesak's slotted disc in solid-body rotation, a shape with corners
(written with the public API only, as a user's own case would be).

The disc of radius 0.15 at (0.5, 0.75) with a slot of width 0.05 cut 0.25 deep from its
bottom, in the rotation ``u = omega (0.5 - y, x - 0.5)`` of angular speed
``omega = 2 pi`` about (0.5, 0.5): one revolution in ``steps`` steps brings it back to
where it started (``reverse``: then as many steps rotating back).  The fluid fills the
walled unit square; the rotation is tapered to rest between r = 0.45 and r = 0.5 from
the centre (a cosine), so no fluid is carried through a wall, while the disc (within
r = 0.4) turns as a solid body.  (A circular vessel of wall particles does not work:
fluid turning past its lattice staircase comes arbitrarily close to wall particles and
the Xu shift, which goes as 1/r^2, throws it out.)  Measures against the exact shape
(the initial one): misclassified particles, the volume error and the error area.
"""
from __future__ import annotations

from typing import Any

import math

from ..lazy import jnp

from .. import sdf
from ..case import Box
from ..options import (Numerics, Options, interface_setting, options, setting,
                       shifting_setting)
from .base import Scene, TRANSPORT_ALIASES, numerics_setting, nx_setting, save_every_setting
from .reversal import MEASURES, dt_setting, steps_setting, error_area, reversal_case

OMEGA = 2.0 * math.pi
R_TAPER = (0.45, 0.5)  # the rotation goes to rest between these distances from the centre


def slotted_disc(center=(0.5, 0.75), radius=0.15, width=0.05, depth=0.25):
    """The signed distance of Zalesak's slotted disc: the disc minus the slot (a
    rectangle ``width`` wide, from below the disc up to ``depth`` above its bottom)."""
    cx, cy = center
    bottom = cy - radius
    slot = sdf.rectangle((cx - 0.5 * width, bottom - radius), (cx + 0.5 * width, bottom + depth))
    return sdf.difference(sdf.circle(center, radius), slot)


def rotation(x, t):
    """Solid-body rotation about (0.5, 0.5), ``u = omega (0.5 - y)``, ``v = omega (x - 0.5)``,
    within r = 0.45, tapered to rest at r = 0.5 (a cosine in r)."""
    r = jnp.sqrt((x[:, 0] - 0.5) ** 2 + (x[:, 1] - 0.5) ** 2)
    a, b = R_TAPER
    taper = jnp.where(r <= a, 1.0, jnp.where(r >= b, 0.0,
                                             0.5 + 0.5 * jnp.cos(jnp.pi * (r - a) / (b - a))))
    return (OMEGA * taper)[:, None] * jnp.stack([0.5 - x[:, 1], x[:, 0] - 0.5], axis=1)


@options
class ZalesakOptions(Options):
    """The ``zalesak`` scene's settings."""

    nx: int = nx_setting(100)
    steps: int = steps_setting(2500)
    dt: float = dt_setting(0.0004)
    reverse: bool = setting(False, "after the revolution, rotate back as far")
    shifting: Any = shifting_setting()
    interface: Any = interface_setting()
    numerics: Numerics = numerics_setting()
    save_every: int | None = save_every_setting(250)


def case(o: ZalesakOptions):
    """2500 steps per revolution: Xu's ``alpha = V_max dt`` is then 0.11 dx at nx = 100
    (V_max = 0.9 pi at r = 0.45), as in the paper's Taylor–Green test (0.125 dx); at
    0.57 dx (nx = 40, 200 steps) the shift packs the sheared fluid of the taper against
    the walls until particles nearly touch and are thrown out."""
    nx, steps, dt, reverse, shifting = o.nx, o.steps, o.dt, o.reverse, o.shifting
    interface, numerics, save_every = o.interface, o.numerics, o.save_every
    disc = slotted_disc()
    return reversal_case(name="zalesak", velocity=rotation, region=disc,
                         box=Box(lo=(0.0, 0.0), hi=(1.0, 1.0)), nx=nx, steps=steps, dt=dt,
                         reverse=reverse, shifting=shifting,
                         interface=interface, numerics=numerics, save_every=save_every,
                         zoom=(0.5, 0.85),
                         extra_summary=lambda res, setup: error_area(res, setup, disc))


SCENE = Scene(name="zalesak", doc="Zalesak's slotted disc in solid-body rotation (corners)",
              options=ZalesakOptions, case=case, aliases=TRANSPORT_ALIASES,
              measures={
                  **MEASURES,
                  "error_area": "area where the particles' phase (nearest particle, on a grid "
                                "4x finer) and the exact slotted disc disagree",
                  "error_area_relative": "error_area over the exact disc's area"})
