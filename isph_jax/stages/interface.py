"""Every stage of the interface Φ (the paper's §5), in the order a chain runs them:

* :func:`correct_phi`: the paper's correction (5.3) after every shift;

* :func:`conserve_volume`: the paper ends by noting that (5.3) does not conserve the
  phases' volumes; this stage offsets Φ near its zero level by the one constant that
  restores the phase-1 volume to its start value;
* :func:`redistance`: repeated Taylor steps (and the flow's strain, which carries Φ
  with the particles) let ``|grad Phi|`` drift from 1, and every use of Φ as a distance
  (the curvature's ``kappa = k / (1 - Phi k)``, the smoothed delta of the surface force,
  the limiter) then reads it wrongly; this stage restores Φ to a signed distance every
  k steps from the interface points near ``Phi = 0``.

* :func:`assign_materials`: density and viscosity from the phase ``sign(Phi)``, after
  the correction, so a particle it moved across the interface takes the other fluid's.

The second-order Taylor step is an option of :func:`~isph_jax.stages.taylor_correct`.
All of it is jit-able, runs inside the scan, and is differentiable almost everywhere.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from ..domain import Domain
from ..kernels import Kernel
from ..operators import correction_matrix, fluid_pairs, gradient
from ..state import State
from .chain import Stage, remakeable
from .shifting import taylor_correct

__all__ = ["correct_phi", "phase_volume", "volume_offset", "conserve_volume",
           "interface_points", "redistance", "assign_materials"]


def phase_volume(phi, volume, fluid):
    """The phase-1 volume of the paper's §5: ``sum V_i`` over fluid particles with
    ``Phi_i < 0``."""
    return jnp.sum(jnp.where(fluid & (phi < 0), volume, 0.0))


def _taper(phi, band):
    """``b_i = (1 + cos(pi Phi_i / band)) / 2`` for ``|Phi_i| < band``, else 0: the offset
    is full at the interface and fades to nothing at the band's edge."""
    return jnp.where(jnp.abs(phi) < band, 0.5 * (1.0 + jnp.cos(jnp.pi * phi / band)), 0.0)


@jax.custom_jvp
def volume_offset(phi, weight, volume, fluid, target, band):
    """The smallest offset ``c`` for which ``Phi + c b`` (``weight`` = ``b``, the
    :func:`_taper` of Φ) has the phase-1 volume nearest ``target``: ``V(c) = sum V_i
    [Phi_i + c b_i < 0]`` is monotone in ``c`` and piecewise constant, so ``c = 0`` if
    ``V(0)`` is within half a particle volume of the target, else bisection between 0
    and ``±band`` for the step of ``V`` that crosses it, which stops just past the
    particle whose flip brings the volume nearest (the smallest move that does).  Its
    derivative (the JVP below) is that of the smoothed volume ``sum V_i H(-(Phi_i + c
    b_i))`` with a tanh step of width ``band / 3``, by the implicit function theorem,
    in Φ only (the weights, volumes and target are held fixed)."""
    def miss(c):
        return phase_volume(phi + c * weight, volume, fluid) - target

    m0 = miss(0.0)
    side = jnp.sign(m0)  # > 0: too much phase 1, raise Phi (c > 0)

    def body(_, ab):
        a, b = ab  # miss(a) on the side of miss(0), b beyond
        mid = 0.5 * (a + b)
        same = miss(mid) * side > 0
        return jnp.where(same, mid, a), jnp.where(same, b, mid)

    a, b = jax.lax.fori_loop(0, 48, body, (jnp.zeros_like(target), side * band))
    c = jnp.where(jnp.abs(miss(b)) < jnp.abs(miss(a)), b, a)
    half = 0.5 * jnp.max(jnp.where(fluid, volume, 0.0))
    return jnp.where(jnp.abs(m0) <= half, jnp.zeros_like(c), c)


@volume_offset.defjvp
def _volume_offset_jvp(primals, tangents):
    phi, weight, volume, fluid, target, band = primals
    dphi = tangents[0]
    c = volume_offset(phi, weight, volume, fluid, target, band)
    eps = band / 3.0
    z = -(phi + c * weight) / eps
    dh = jnp.where(fluid, volume * 0.5 / eps / jnp.cosh(jnp.clip(z, -30.0, 30.0)) ** 2, 0.0)
    # d/dθ sum V H(-(phi + c w)) = -sum V H' (dphi + dc w) = 0
    dc = -jnp.sum(dh * dphi) / jnp.maximum(jnp.sum(dh * weight), 1e-300)
    return c, dc


@remakeable
def conserve_volume(*, band: float, name: str = "conserve_volume") -> Stage:
    """After the Φ correction: ``Phi_i += c b_i`` (fluid particles), ``b_i`` the cosine
    taper over ``|Phi_i| < band`` (the kernel support), with ``c``
    (:func:`volume_offset`) the one offset that brings the phase-1 volume back to its
    value at the start (the carry).  Where Φ is a distance the offset moves the zero
    level a distance ``c`` along its normal, everywhere at once (one global offset:
    a phase made of several pieces shares it).  Keeps ``|V_n / V_0 - 1|`` within one
    particle volume of ``V_0`` at every step while the band holds enough particles;
    ``|c|`` is bounded by ``band``."""

    def init(s: State):
        return phase_volume(s.phi, s.volume, s.fluid)

    def apply(s: State, target, links):
        w = jnp.where(s.fluid, _taper(s.phi, band), 0.0)
        c = volume_offset(s.phi, w, s.volume, s.fluid, target, jnp.asarray(band, s.phi.dtype))
        return s.replace(phi=s.phi + c * w), target

    return Stage(name=name, apply=apply, init=init)


def interface_points(s: State, xij, gw, *, reach: float):
    """(offset (N, d), normal (N, d), valid (N,)): every fluid particle ``j`` with a
    fluid neighbour ``k`` of the other sign of Φ gives one point ``q_j`` of the zero
    level: the crossing ``q_j = x_j + t (x_k - x_j)``, ``t = Phi_j / (Phi_j - Phi_k)``,
    on the segment to its nearest such neighbour if it is closer than ``reach`` (the
    scenes: 1.5 dx, so the segment is short; linear interpolation, which does not
    depend on ``|grad Phi|``, unlike a Newton step ``Phi / |grad Phi|``); returned as
    the offset ``x_j - q_j`` (so a periodic wrap needs no care), with the unit normal
    ``g_j / |g_j|`` of the renormalised gradient (2.6) over fluid neighbours at the
    geometry ``xij``, ``gw``."""
    pairs = fluid_pairs(dataclasses.replace(s.pairs, xij=xij, gw=gw), s.fluid)
    g = gradient(s.phi, pairs, volume=s.volume, correction=correction_matrix(pairs, volume=s.volume))
    g2 = jnp.sum(g * g, axis=1)
    phik = s.phi[pairs.j]
    other = pairs.mask & s.fluid[pairs.j] & ((phik < 0) != (s.phi < 0)[:, None])
    r = jnp.where(other, jnp.sqrt(jnp.sum(xij * xij, axis=-1)), jnp.inf)
    k = jnp.argmin(r, axis=1)
    near = jnp.take_along_axis(r, k[:, None], axis=1)[:, 0]
    phik = jnp.take_along_axis(phik, k[:, None], axis=1)[:, 0]
    t = s.phi / jnp.where(jnp.isfinite(near), s.phi - phik, 1.0)
    off = t[:, None] * jnp.take_along_axis(xij, k[:, None, None], axis=1)[:, 0]
    valid = s.fluid & (near < reach) & (g2 > 1e-24)
    return off, g / jnp.sqrt(jnp.maximum(g2, 1e-24))[:, None], valid


@remakeable
def redistance(*, every: int, kernel: Kernel, domain: Domain, dx: float,
               name: str = "redistance") -> Stage:
    """Every ``every`` steps (the carry counts them), restore Φ to a signed distance on
    fluid particles near the interface: from the :func:`interface_points` ``q_j`` and
    their normals ``n_j``, the zero level is approximated by tangent segments of length
    ``dx`` centred on each ``q_j``, and ``|Phi_i|`` becomes the distance to the nearest
    segment among the particle's own point and its neighbours' (``sqrt((t.n)^2 +
    max(|t x n| - dx/2, 0)^2)``, ``t = x_i - q_j``), then to the nearest segment any
    neighbour found (twice), which reaches about two kernel supports from the
    interface; the sign of Φ is kept, so no particle changes phase.  Particles farther
    keep Φ.  The geometry is recomputed at the current positions (the pairs
    cached by the last refresh are those before the shift)."""

    def init(s: State):
        return jnp.zeros((), jnp.int32)

    def distance(s: State):
        p = s.pairs
        xij = domain.pair_displacement(s.x, p.j)
        r = jnp.sqrt(jnp.maximum(jnp.sum(xij * xij, axis=-1), 1e-300))
        mask = p.mask & (r < kernel.support)
        gw = jnp.where(mask[..., None], kernel.grad_w(xij, jnp.where(mask, r, kernel.support)), 0.0)
        off, n, valid = interface_points(s, xij, gw, reach=1.5 * dx)

        def seg(t, nj):  # distance from t (..., d) to a segment of length dx along nj's tangent
            a = jnp.sum(t * nj, axis=-1)
            b = jnp.sqrt(jnp.maximum(jnp.sum(t * t, axis=-1) - a * a, 0.0))
            return jnp.sqrt(a * a + jnp.maximum(b - 0.5 * dx, 0.0) ** 2)

        # pass 1: the segments of the particle's own point and its neighbours' points
        # (t = x_i - q_j = x_ij + (x_j - q_j)); then the nearest segment each
        # neighbour found (twice), which carries the distance out to two kernel supports
        big = jnp.asarray(jnp.inf, s.phi.dtype)
        best_d = jnp.where(valid, seg(off, n), big)
        best_o, best_n = off, n
        for _ in range(2):
            cand = seg(xij + best_o[p.j], best_n[p.j])
            cand = jnp.where(mask & jnp.isfinite(best_d)[p.j], cand, big)
            k = jnp.argmin(cand, axis=1)
            dk = jnp.take_along_axis(cand, k[:, None], axis=1)[:, 0]
            better = dk < best_d
            jk = jnp.take_along_axis(p.j, k[:, None], axis=1)[:, 0]
            o_k = jnp.take_along_axis(xij, k[:, None, None], axis=1)[:, 0] + best_o[jk]
            nk = best_n[jk]
            best_o = jnp.where(better[:, None], o_k, best_o)
            best_n = jnp.where(better[:, None], nk, best_n)
            best_d = jnp.where(better, dk, best_d)
        found = jnp.isfinite(best_d) & s.fluid
        sign = jnp.where(s.phi < 0, -1.0, 1.0)
        return jnp.where(found, sign * jnp.where(found, best_d, 0.0), s.phi)

    def apply(s: State, k, links):
        k = k + 1
        phi = jax.lax.cond(k % every == 0, distance, lambda s: s.phi, s)
        return s.replace(phi=phi), k

    return Stage(name=name, apply=apply, init=init)


@remakeable
def correct_phi(*, limit_radius: float | None, renormalise: bool = True, order: int = 1,
                soft_limiter: float = 0.0, shift: str = "shift") -> Stage:
    """The paper's interface correction (5.3): ``Phi_i' = Phi_i + dx_i . grad(Phi)_i``
    after every shift; the phase is then ``sign(Phi')`` (``Phi < 0``: phase 1).

    ``limit_radius`` (the scenes use 1.5 dx; ``None``: the bare update) bounds the
    corrected value by the values of the particle and its fluid neighbours closer than
    that (a local maximum principle, as a slope limiter does; why:
    ``benchmarks/RESULTS.md``, "The Φ limiter").  ``soft_limiter``: as in
    :func:`~isph_jax.stages.shifting.taylor_correct`."""
    return taylor_correct("phi", renormalise=renormalise, limit_radius=limit_radius,
                          order=order, soft_limiter=soft_limiter, shift=shift)


@remakeable
def assign_materials(*, rho: tuple, mu: tuple, name: str = "materials") -> Stage:
    """``rho_i, mu_i = (rho[0], mu[0])`` where ``Phi_i < 0`` (phase 1), else index 1.
    Wall particles keep their phase from their (fixed) Φ as well."""

    def apply(s: State, carry, links):
        one = s.phi < 0
        dt = s.x.dtype
        return s.replace(rho=jnp.where(one, rho[0], rho[1]).astype(dt),
                         mu=jnp.where(one, mu[0], mu[1]).astype(dt)), carry

    return Stage(name=name, apply=apply)
