"""``poiseuille``: plane Poiseuille flow driven by a body force, periodic in x, no-slip
walls at y = 0 and 1 (written with the public API only).  One fluid of kinematic
viscosity ``nu``, ``g`` along x, started at rest.

The start-up flow is the series (``n`` odd)::

    u(y, t) = sum_n 4 g / (nu n^3 pi^3) (1 - exp(-n^2 pi^2 nu t)) sin(n pi y)

whose limit is the steady profile ``u = g y (1 - y) / (2 nu)``, largest ``g / (8 nu)``
at mid-channel.  Measured per step: the RMS and the largest ``|u - u_exact(y, t)|`` over
the fluid particles, relative to ``g / (8 nu)``; summarised at the end and as the
largest over the run (the transient).  A test of the walls and of the viscous term.

Its solver: the wall particles' velocity extrapolated to second order
(``wall_velocity="taylor"``), the Morris term normalised for rows that slide past each
other (``viscous_norm="sheared"``: the rows of a channel flow do), Crank–Nicolson
viscous steps (``Implicit(theta=0.5)``), and no shifting (the particles of a laminar
channel flow stay on their rows); the library's defaults (``"shepard"``, ``"paper"``,
Xu shifting) converge to a floor near 0.5 % (``benchmarks/RESULTS.md``, "Walls").
"""
from __future__ import annotations

import numpy as np

from .. import plots
from ..case import Box, Case, NoSlip, Phase
from ..lazy import jnp
from ..options import ISPH, Implicit, Numerics, Options, options, setting
from .base import (FLOW_ALIASES, Scene, numerics_setting, nx_setting, save_every_setting,
                   solver_setting, t_end_setting)

TERMS = 199  # the series' last odd n: its first neglected term is below 1e-7 of the peak


def exact_velocity(y, t, *, nu: float, g: float, terms: int = TERMS):
    """The start-up series u(y, t) at heights ``y`` (any shape, jnp or numpy)."""
    xp = jnp if isinstance(y, jnp.ndarray) else np
    n = xp.arange(1, terms + 1, 2, dtype=float)
    k = n * np.pi
    amp = 4.0 * g / (nu * n**3 * np.pi**3) * (1.0 - xp.exp(-(k**2) * nu * t))
    return xp.sum(amp * xp.sin(k * xp.asarray(y)[..., None]), axis=-1)


@options
class PoiseuilleOptions(Options):
    """The ``poiseuille`` scene's settings."""

    nx: int = nx_setting(20, "particles across the channel (its width is 1)")
    nu: float = setting(0.1, "kinematic viscosity", low=1e-4, high=10.0)
    g: float = setting(1.0, "body force along x", low=0.0, high=100.0, low_open=True)
    length: float = setting(0.5, "length of the periodic channel section", low=0.1, high=10.0)
    t_end: float = t_end_setting(8.0)
    solver: ISPH = solver_setting(ISPH(viscous=Implicit(theta=0.5), shifting=None,
                                       viscous_norm="sheared", wall_velocity="taylor"))
    numerics: Numerics = numerics_setting()
    save_every: int | None = save_every_setting(None)


def case(o: PoiseuilleOptions) -> Case:
    """``u_ref = g / (8 nu)``, the steady peak (the flow starts at rest)."""
    nx, nu, g, length, t_end = o.nx, o.nu, o.g, o.length, o.t_end
    dx, u_peak = 1.0 / nx, g / (8.0 * nu)

    def observe(s):
        err = jnp.where(s.fluid, s.v[:, 0] - exact_velocity(s.x[:, 1], s.t, nu=nu, g=g), 0.0)
        nf = jnp.sum(s.fluid)
        return {"l2_error": jnp.sqrt(jnp.sum(err**2) / nf) / u_peak,
                "max_error": jnp.max(jnp.abs(err)) / u_peak,
                "u_mean": jnp.sum(jnp.where(s.fluid, s.v[:, 0], 0.0)) / nf}

    def summarize(res, setup):
        h = res.history
        t = float(res.state.t)
        mean_exact = float(np.mean(exact_velocity(np.asarray(res.state.x)[setup.fluid, 1], t,
                                                  nu=nu, g=g)))
        return {"profile_l2_error": float(h["l2_error"][-1]),
                "profile_max_error": float(h["max_error"][-1]),
                "transient_l2_error_max": float(np.max(h["l2_error"])),
                "transient_max_error_max": float(np.max(h["max_error"])),
                "mean_flow_error": float(h["u_mean"][-1]) / mean_exact - 1.0}

    def figures(frames, res, setup, out):
        s = res.state
        y, u = np.asarray(s.x)[setup.fluid, 1], np.asarray(s.v)[setup.fluid, 0]
        order = np.argsort(y)
        exact = exact_velocity(y[order], float(s.t), nu=nu, g=g)
        return [plots.velocity_profile(y[order], u[order], exact, path=f"{out}/profile.png",
                                       title=f"Poiseuille, nu = {nu:g}, nx = {nx}, "
                                             f"t = {float(s.t):.3g}")]

    return Case(name="poiseuille", dx=dx,
                box=Box(lo=(0.0, 0.0), hi=(length, 1.0), periodic=(True, False),
                        walls={"top": NoSlip(), "bottom": NoSlip()}),
                phases=[Phase(mu=nu)], body_force=(g, 0.0), solver=o.solver,
                numerics=o.numerics, t_end=t_end, u_ref=u_peak, save_every=o.save_every,
                frames=4, observe=observe, summarize=summarize, figures=figures,
                headline=("profile_l2_error", "transient_l2_error_max"))


SCENE = Scene(name="poiseuille",
              doc="plane Poiseuille flow from rest against the start-up series (walls)",
              options=PoiseuilleOptions, case=case, aliases=FLOW_ALIASES,
              measures={
                  "profile_l2_error": "RMS of u - u_exact over the fluid at the end, over "
                                      "the steady peak g / (8 nu)",
                  "profile_max_error": "largest |u - u_exact| at the end, the same scale",
                  "transient_l2_error_max": "the largest profile_l2_error over the run",
                  "transient_max_error_max": "the largest profile_max_error over the run",
                  "mean_flow_error": "mean fluid u over the exact one's, minus 1, at the "
                                     "end"})
