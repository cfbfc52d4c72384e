"""The one time-step rule: ``dt = cfl x min(courant h / u_ref, 0.125 h^2 / nu_max,
sqrt(rho h^3 / (2 pi sigma)))``, shortened so that whole steps end at ``t_end``."""
from __future__ import annotations

import math

import jax

from .case import Case
from .layout import Layout
from .options import ISPH, Explicit, is_traced
from .params import ParameterError

__all__ = ["stable_dt", "stable_limit", "viscous_nu_max", "time_step", "step_count",
           "MAX_STEPS"]


def stable_dt(*, h: float, u_ref: float, nu_max: float | None, courant: float) -> float:
    """``dt <= courant h / V_max`` (advective; ``Numerics.courant``) and ``dt <= 0.125 h^2 /
    nu_max`` (viscous; ``nu_max=None`` for an implicit viscous step); no sound speed:
    this is ISPH."""
    adv = courant * h / u_ref
    return adv if nu_max is None else min(adv, 0.125 * h * h / nu_max)


MAX_STEPS = 10**7  # a run asking for more is refused (a time step far too small)


def step_count(case: Case, t_end: float, dt: float, rounding) -> int:
    n = t_end / dt
    if not n < MAX_STEPS:
        raise ParameterError(f"dt: t_end = {t_end:g} at dt = {dt:.3g} would take {n:.3g} steps "
                             f"(at most {MAX_STEPS:g}); give a larger dt or a shorter run")
    return max(1, int(rounding(n)))


def viscous_nu_max(case: Case) -> float | None:
    """The kinematic viscosity of the explicit viscous step's limit (None: no limit):
    the largest ``mu / rho`` of the phases and, with the arithmetic mean, of a pair
    across the interface (``(mu_a + mu_b) / 2`` over the lighter density)."""
    if not (isinstance(case.solver, ISPH) and isinstance(case.solver.viscous, Explicit)):
        return None
    nu_max = max(p.mu / p.rho for p in case.phases)
    if len(case.phases) == 2 and case.solver.viscosity_mean == "arithmetic":
        a, b = case.phases
        nu_max = max(nu_max, 0.5 * (a.mu + b.mu) / min(a.rho, b.rho))
    return None if nu_max == 0 else nu_max


def stable_limit(case: Case, *, h: float, u_ref: float) -> float:
    """The stable step of the time-step rule at cfl = 1 (the one rule, used by the build
    and by a failed run's suggestion): advective, viscous (explicit predictor) and
    capillary limits."""
    limit = stable_dt(h=h, u_ref=u_ref, nu_max=viscous_nu_max(case),
                      courant=case.numerics.courant)
    sigma = case.surface_tension
    if not is_traced(sigma) and sigma > 0:  # the capillary limit (Brackbill et al. 1992)
        rho_mean = 0.5 * sum(p.rho for p in case.phases)
        limit = min(limit, math.sqrt(rho_mean * h**3 / (2 * math.pi * sigma)))
    return limit


def time_step(case: Case, lay: Layout, u_ref: float) -> tuple[float, int, float | None]:
    """(dt, n_steps, the stable step at cfl = 1; None where a setting is traced)."""
    num = case.numerics
    if num.dt is not None:
        try:
            limit = float(stable_limit(case, h=lay.kernel.h, u_ref=u_ref))
        except jax.errors.ConcretizationTypeError:
            limit = None
        return num.dt, step_count(case, case.t_end, num.dt, round), limit
    limit = stable_limit(case, h=lay.kernel.h, u_ref=u_ref)
    dt_max = num.cfl * limit
    n = step_count(case, case.t_end, dt_max, lambda v: math.ceil(v - 1e-9))
    return case.t_end / n, n, limit


