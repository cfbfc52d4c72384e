"""``single-vortex``: the Rider–Kothe single vortex (5.4) in a walled unit square, a disc
of radius 0.15 at (0.5, 0.75) (the paper's "1.5" cannot fit in the unit square: it is
the standard disc of radius 0.15), 1000 steps of 0.001, reversed, 1000 more."""
from __future__ import annotations

from ..lazy import jnp

from .. import sdf
from ..case import Box
from ..config import TRANSPORT_FLAGS
from ..options import Numerics, TaylorPhi, Xu
from ..params import Param
from .base import Scene
from .reversal import MEASURES, reversal_case, reversal_params


def single_vortex_field(x, t):
    """From ``Psi = sin^2(pi x) sin^2(pi y) / pi`` (5.4): ``u = dPsi/dy``,
    ``v = -dPsi/dx``. (N, 2) -> (N, 2)."""
    px, py = jnp.pi * x[:, 0], jnp.pi * x[:, 1]
    u = jnp.sin(px) ** 2 * jnp.sin(2 * py)
    v = -jnp.sin(2 * px) * jnp.sin(py) ** 2
    return jnp.stack([u, v], axis=1)


OWN = [*reversal_params(steps=1000, dt=0.001),
       Param("radius", float, 0.15, "radius of the phase-1 disc", 0.0, 0.5, low_open=True)]


def case(*, nx=100, steps=1000, dt=0.001, radius=0.15, shifting=Xu(), interface=TaylorPhi(),
         numerics=Numerics(), save_every=100):
    return reversal_case(name="single-vortex", velocity=single_vortex_field,
                         region=sdf.circle((0.5, 0.75), radius),
                         box=Box(lo=(0.0, 0.0), hi=(1.0, 1.0)), nx=nx, steps=steps, dt=dt,
                         shifting=shifting, interface=interface, numerics=numerics,
                         save_every=save_every,
                         zoom=(0.5 + radius * 0.5**0.5, 0.75 + radius * 0.5**0.5))


SCENE = Scene(name="single-vortex", doc="single vortex with reversal (paper Fig. 5-6), walls",
              case=case, own=OWN, flags=TRANSPORT_FLAGS,
              measures=MEASURES)
