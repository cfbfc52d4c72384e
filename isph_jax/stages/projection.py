"""The ISPH projection step of Cummins & Rudman (1999) (paper §3), as stages.

A step is ``begin_step`` (3.1) -> ``refresh_neighbors`` -> a viscous predictor (3.2)
(:mod:`isph_jax.stages.viscosity`) ->
``pressure_project`` (3.3)-(3.4) -> ``update_positions`` (3.5), optionally followed by
shifting (:func:`isph_jax.schemes.flow_chain` composes it).  Boundary treatment (paper §3,
last paragraph): wall particles carry a velocity (prescribed, or
extrapolated for no-slip by :func:`isph_jax.walls.extrapolated_wall_velocity`) that
enters the velocity divergence and the viscous sum.  The pressure Poisson equation is
solved on fluid *and* wall particles: fluid rows carry ``div(v*)/dt``, wall rows a
zero right-hand side, so the pressure extends smoothly into the wall layers (the outer
layer's truncated support acts as a no-flux, homogeneous Neumann boundary) and the
pressure gradient near a wall is a full two-sided sum that keeps fluid out.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from ..domain import Domain
from ..linalg import CGInfo, solve_spd
from ..operators import correction_matrix, divergence, gradient, interpolate, laplacian_coefficients
from ..preconditioners import CoarseCorrection, jacobi, two_level
from ..state import State
from .chain import Stage, remakeable
from .viscosity import body_acceleration

GRADIENT_FORMS = ("difference", "symmetric", "renormalised")


def is_zero(value) -> bool:
    """True for a concrete number equal to zero: an option switched off when the chain
    is built.  A traced value (a differentiable run) is never "off", so its term is
    compiled and its derivative exists even at zero."""
    return isinstance(value, (int, float)) and value == 0


@remakeable
def begin_step(*, dt: float, domain: Domain, name: str = "begin_step") -> Stage:
    """Keep ``x^n, v^n`` (the carry, read by :func:`update_positions`) and move fluid to
    ``x* = x^n + dt v^n`` (3.1)."""

    def apply(s: State, carry, links):
        dx = jnp.where(s.fluid[:, None], dt * s.v, 0.0)
        return s.replace(x=domain.shift(s.x, dx)), (s.x, s.v)

    return Stage(name=name, apply=apply, init=lambda s: (s.x, s.v))


class PressureOperator(NamedTuple):
    """The PPE operator ``A p = d p + sum_k a_ik p_{j_ik} + rank_one * sum(p)``.

    matvec: p (N,) -> (N,); offdiag: (N, K) ``a_ik``; cols: (N, K) ``j_ik``;
    diag_pairs: (N,) ``d_i``; rank_one: () the mean-pressure pin."""

    matvec: Callable
    offdiag: jax.Array
    cols: jax.Array
    diag_pairs: jax.Array
    rank_one: jax.Array

    @property
    def diag(self) -> jax.Array:
        """(N,) the diagonal of ``A`` (the Jacobi preconditioner)."""
        return self.diag_pairs + self.rank_one


def pressure_operator(s: State, *, h: float, fixed=None, coef=None) -> PressureOperator:
    """The SPD form of the PPE operator, over all particles.

    ``A p = -sum_j c_ij (p_i - p_j) + (sigma / N) mean(p)`` with ``c_ij <= 0`` the
    Cleary–Monaghan weights (2.8): ``-L`` is symmetric positive semi-definite for equal
    volumes, its null space the constants (all-Neumann or periodic).  The rank-one term
    pins the mean pressure: for a zero-mean right-hand side the solution is the
    zero-mean solution of ``-L p = b``, and ``A`` is definite, so CG and its adjoint are
    well posed.

    ``fixed`` (N,) bool: Dirichlet rows (a free surface).  Their row and column keep
    only the diagonal (``A`` stays symmetric), the right-hand side carries the known
    values (:func:`dirichlet_rhs`), and the rank-one pin is 0.  Wall particles with no
    fluid particle in their support (the walls of an empty part of a tank) are then
    left out: their pairs are dropped and their rows keep a unit-scale diagonal (their
    pressure 0); the rest are solved with the fluid.  ``coef``: those pairs' weights
    (:func:`wet_coefficients`) when the caller has them already."""
    if fixed is not None:
        coef = wet_coefficients(s, h=h) if coef is None else coef
    else:
        coef = jnp.where(s.pairs.mask, -laplacian_coefficients(s.pairs, volume=s.volume,
                                                               rho=s.rho, h=h), 0.0)
    diag_l = jnp.sum(coef, axis=1)
    n = s.n
    sigma = jnp.mean(diag_l)  # mean diagonal: O(1) scaling
    if fixed is not None:
        free = ~fixed
        offdiag = jnp.where(free[:, None] & free[s.pairs.j], -coef, 0.0)
        diag_l = jnp.where(diag_l <= 0, sigma, diag_l)  # left-out walls, isolated particles

        def matvec(p):
            return diag_l * p + jnp.sum(offdiag * p[s.pairs.j], axis=1)

        return PressureOperator(matvec=matvec, offdiag=offdiag, cols=s.pairs.j,
                                diag_pairs=diag_l, rank_one=jnp.zeros((), diag_l.dtype))

    def matvec(p):
        lp = diag_l * p - jnp.sum(coef * p[s.pairs.j], axis=1)
        return lp + sigma * jnp.mean(p) / n

    rank_one = sigma / n**2
    return PressureOperator(matvec=matvec, offdiag=-coef, cols=s.pairs.j, diag_pairs=diag_l,
                            rank_one=rank_one)


def wet(s: State):
    """(N,) bool: fluid particles and wall particles with a fluid one in their support."""
    p = s.pairs
    return s.fluid | jnp.any(p.mask & s.fluid[p.j], axis=1)


def wet_coefficients(s: State, *, h: float):
    """(N, K) ``-c_ij >= 0`` of (2.8) over the pairs of two :func:`wet` particles, 0
    elsewhere."""
    p = s.pairs
    active = wet(s)
    return jnp.where(p.mask & active[:, None] & active[p.j],
                     -laplacian_coefficients(p, volume=s.volume, rho=s.rho, h=h), 0.0)


def dirichlet_rhs(s: State, op: PressureOperator, b, *, coef, fixed, values):
    """``b`` with the Dirichlet ``values`` (N,) on the ``fixed`` rows of ``op``
    (:func:`pressure_operator` with ``fixed``): ``d_i values_i`` there, and elsewhere
    the known part moved to the right, ``b_i - sum_{j fixed} A_ij values_j``
    (``coef``: :func:`wet_coefficients`, ``-A_ij`` before any row was fixed)."""
    known = jnp.sum(jnp.where(fixed[s.pairs.j], coef, 0.0) * values[s.pairs.j], axis=1)
    return jnp.where(fixed, op.diag_pairs * values, b + known)


@remakeable
def pressure_project(*, dt: float, h: float, tol: float = 1e-6, maxiter: int = 500,
                     density_relaxation: float = 0.0, w0: float | None = None,
                     n0: float = 1.0, gradient_form: str = "difference",
                     coarse: CoarseCorrection | None = None, fail_factor: float = 100.0,
                     variable_density: bool = False, gravity=None, mirror=None,
                     dirichlet: Callable | None = None, jump: Callable | None = None,
                     name: str = "project") -> Stage:
    """The projection (3.3)-(3.4): solve ``div((1/rho) grad p) = div(v*) / dt`` by
    matrix-free preconditioned CG warm-started from the previous ``p`` (Jacobi, or the
    multilevel ``coarse`` correction), then ``v = v* - dt (1/rho) grad p`` (2.6).

    Shapes: every field (N,) or (N, d); fluid rows carry the source, wall rows 0; the
    right-hand side is projected onto zero mean and the mean pressure pinned to 0.
    Carry: :class:`~isph_jax.linalg.CGInfo`, observed as ``cg_iters``, ``cg_residual``
    and the guard ``ok_cg_residual`` (a residual above ``fail_factor x tol`` ends the
    run).  Options: ``density_relaxation = alpha`` adds Asai et al.'s (2012) source
    ``alpha (n0 - n_i) / (n0 dt^2)`` (``n_i = sum_j V_j W_ij``, ``w0 = W(0)``);
    ``gravity`` gives the walls the hydrostatic condition ``(1/rho) dp/dn = g . n``
    (``mirror``: the walls' :class:`~isph_jax.walls.WallMotion` mirror factors);
    ``variable_density`` uses Cummins & Rudman's pair density ``2 / (rho_i + rho_j)`` in
    the gradient so that it matches the Laplacian (2.8) across a density jump;
    ``gradient_form = "symmetric"`` the momentum-conserving form on ``p - min p``,
    ``"renormalised"`` (2.6) with the correction matrix (exact for a linear ``p``);
    ``dirichlet(state) -> (fixed, values)``: rows held at known pressures (a free
    surface, :func:`~isph_jax.stages.free_surface.surface_pressure`): the mean is then
    neither projected out nor pinned; ``jump(state) -> (N, K)``: a known pressure
    jump across pairs (the Laplace jump of surface tension,
    :func:`~isph_jax.stages.surface_tension.pair_jump`): neighbour j's pressure enters
    row i's Laplacian and gradient as ``p_j + g_ij`` (a ghost-fluid value), its known
    part moved to the right-hand side.  A ``coarse`` with ``refresh_every = k`` is
    re-assembled every ``k`` steps (its ``E^{-1}`` then in the carry).
    Why each is as it is: ``benchmarks/RESULTS.md``, "The projection's options"."""
    if gradient_form not in GRADIENT_FORMS:
        raise ValueError(f"gradient_form: must be one of {'|'.join(GRADIENT_FORMS)}, "
                         f"got {gradient_form!r}")
    if jump is not None and gradient_form == "symmetric":
        raise ValueError("gradient_form: 'symmetric' sums p_i + p_j and cannot carry a "
                         "pressure jump; use 'difference' or 'renormalised'")
    relax = not is_zero(density_relaxation)
    refresh = coarse is not None and coarse.refresh_every > 0

    def apply(s: State, carry, links):
        if refresh:
            carry, inverse, age = carry
        fluid = s.fluid
        g = body_acceleration(gravity, s, s.x.dtype)
        v = s.v
        if g is not None:
            g = jnp.broadcast_to(g, s.x.shape)
            gw = 2.0 * dt * g if mirror is None else 2.0 * dt * g * jnp.asarray(mirror, g.dtype)
            v = jnp.where(fluid[:, None], s.v, s.v + gw)
        div = divergence(v, s.pairs, volume=s.volume)
        b = -div / dt
        if relax:
            n_i = interpolate(jnp.ones_like(s.volume), s.pairs, volume=s.volume, w0=w0)
            b = b + density_relaxation * (n_i / n0 - 1.0) / dt**2
        fixed = active = None
        if dirichlet is None:
            op = pressure_operator(s, h=h)
            offdiag = op.offdiag
        else:
            fixed, values = dirichlet(s)
            active = wet(s) & ~fixed  # the rows coupled to others
            wet_coef = wet_coefficients(s, h=h)
            op = pressure_operator(s, h=h, fixed=fixed, coef=wet_coef)
            offdiag = -wet_coef
        if g is None:
            b = jnp.where(fluid, b, 0.0)
        else:
            rho_ij = 0.5 * (s.rho[:, None] + s.rho[s.pairs.j])
            gx = jnp.einsum("nkd,nd->nk", s.pairs.xij, g)
            b = jnp.where(fluid, b, jnp.sum(-offdiag * rho_ij * gx, axis=1))
        g_ij = None
        if jump is not None:  # sum_j -A_ij g_ij: an antisymmetric g keeps the mean of b
            g_ij = jump(s)
            b = b + jnp.where(fluid, jnp.sum(-offdiag * g_ij, axis=1), 0.0)
        if fixed is None:
            b = b - jnp.mean(b)
        else:
            b = dirichlet_rhs(s, op, b, coef=-offdiag, fixed=fixed, values=values)
        cc = coarse
        if refresh:
            inverse = jax.lax.cond(  # (E^{-1}, the blocks' frame) of the last assembly
                age % coarse.refresh_every == 0,
                lambda: coarse.assemble(x=s.x, diag=op.diag_pairs, offdiag=op.offdiag,
                                        cols=op.cols, rank_one=op.rank_one, active=active),
                lambda: inverse)
            cc = dataclasses.replace(coarse, inverse=inverse[0], frame=inverse[1])
        precond = jacobi(op.diag) if cc is None else two_level(op.diag, cc, s.x, active)
        p, info = solve_spd(op.matvec, b, x0=s.p, tol=tol, maxiter=maxiter, precond=precond)
        if fixed is None:
            p = p - jnp.mean(p)
        # the difference-form gradient (2.6), written out (operators.gradient computes
        # the same sum in another order; the run's end-time errors move by round-off
        # chaos, so the benchmark numbers are tied to this form)
        if gradient_form == "symmetric":
            q = (p - jnp.min(p)) / s.rho**2
            mj = (s.volume * s.rho)[s.pairs.j]
            acc = jnp.einsum("nk,nk,nkd->nd", mj, q[:, None] + q[s.pairs.j], s.pairs.gw)
        elif gradient_form == "renormalised":
            acc = gradient(p, s.pairs, volume=s.volume,
                           correction=correction_matrix(s.pairs, volume=s.volume),
                           offset=g_ij)
            acc = acc / s.rho[:, None]
        else:
            dp = p[s.pairs.j] - p[:, None]
            dp = dp if g_ij is None else dp + g_ij
            if variable_density:
                w = s.volume[s.pairs.j] * 2.0 / (s.rho[:, None] + s.rho[s.pairs.j])
                acc = jnp.einsum("nk,nk,nkd->nd", w, dp, s.pairs.gw)
            else:
                gp = jnp.einsum("nk,nk,nkd->nd", s.volume[s.pairs.j], dp, s.pairs.gw)
                acc = gp / s.rho[:, None]
        v = jnp.where(fluid[:, None], s.v - dt * acc, s.v)
        return s.replace(v=v, p=p), (info, inverse, age + 1) if refresh else info

    def init(s: State):
        info = CGInfo(iterations=jnp.asarray(0), residual=jnp.asarray(0.0, s.x.dtype))
        if refresh:  # the build's E^{-1} (of the initial state), refreshed every k steps
            return info, (coarse.inverse, coarse.frame), jnp.asarray(1, jnp.int32)
        return info

    def observe(info) -> dict:
        if refresh:
            info = info[0]
        return {"cg_iters": info.iterations, "cg_residual": info.residual,
                "ok_cg_residual": info.residual <= fail_factor * tol}

    return Stage(name=name, apply=apply, init=init, observe=observe)


@remakeable
def update_positions(*, dt: float, domain: Domain, start: str = "begin_step",
                     name: str = "update_positions") -> Stage:
    """``x^{n+1} = x^n + dt/2 (v^{n+1} + v^n)`` (3.5) for fluid particles, with ``x^n,
    v^n`` from the carry of the link named ``start`` (:func:`begin_step`)."""

    def apply(s: State, carry, links):
        x_n, v_n = links[start]
        dx = jnp.where(s.fluid[:, None], 0.5 * dt * (s.v + v_n), 0.0)
        return s.replace(x=domain.shift(x_n, dx)), carry

    return Stage(name=name, apply=apply)
