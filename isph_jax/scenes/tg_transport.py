"""``tg-transport``: the paper's Taylor–Green transport with reversal (§5, Fig. 2-4, 7):
the fixed field (5.1) carries a disc of radius 0.4 at (0.5, 0.5) for 400 steps of
0.00125, reverses, and brings it back in 400 more.  The field's normal velocity does not
vanish on the square's sides, so the box is periodic."""
from __future__ import annotations

from ..lazy import jnp

from .. import sdf
from ..case import Box
from ..config import TRANSPORT_FLAGS
from ..options import Numerics, TaylorPhi, Xu
from ..params import Param
from .base import Scene
from .reversal import MEASURES, reversal_case, reversal_params


def taylor_green_field(x, t):
    """(5.1): ``u = -cos(2 pi x) sin(2 pi y)``, ``v = sin(2 pi x) cos(2 pi y)``. (N,2)->(N,2)."""
    a, b = 2 * jnp.pi * x[:, 0], 2 * jnp.pi * x[:, 1]
    return jnp.stack([-jnp.cos(a) * jnp.sin(b), jnp.sin(a) * jnp.cos(b)], axis=1)


OWN = [*reversal_params(steps=400, dt=0.00125),
       Param("radius", float, 0.4, "radius of the phase-1 disc", 0.0, 0.5, low_open=True)]


def case(*, nx=100, steps=400, dt=0.00125, radius=0.4, shifting=Xu(), interface=TaylorPhi(),
         numerics=Numerics(), save_every=50):
    disc = sdf.circle((0.5, 0.5), radius, period=(1.0, 1.0))
    return reversal_case(name="tg-transport", velocity=taylor_green_field, region=disc,
                         box=Box(lo=(0.0, 0.0), hi=(1.0, 1.0), periodic=True), nx=nx,
                         steps=steps, dt=dt, shifting=shifting, interface=interface,
                         numerics=numerics, save_every=save_every,
                         zoom=(0.5 + radius * 0.5**0.5, 0.5 + radius * 0.5**0.5))


SCENE = Scene(name="tg-transport",
              doc="Taylor-Green transport with reversal (paper Fig. 2-4, 7), periodic",
              case=case, own=OWN, flags=TRANSPORT_FLAGS,
              measures=MEASURES)
