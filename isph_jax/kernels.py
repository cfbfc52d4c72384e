"""SPH smoothing kernels (the paper's §2: its "fifth-order" kernel is the quintic spline).

A kernel is a small frozen value object with ``w(r)``, ``dw_dr(r)``, ``grad_w(rij, r)``
and ``support`` (radius of compact support, in length units).  All functions are
pure, broadcast over arrays and are safe to differentiate at ``r = 0``; given NumPy
arrays or Python numbers they compute in NumPy (no JAX dispatch), given JAX arrays or
tracers in JAX.
"""
from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

__all__ = ["Kernel", "QuinticSpline", "WendlandC2", "make_kernel"]


def _pos(v):
    """``max(v, 0)`` in the array library of ``v``."""
    if isinstance(v, (np.ndarray, np.generic, float, int)):
        return np.clip(v, 0.0, None)
    return jnp.clip(v, 0.0, None)


@dataclasses.dataclass(frozen=True)
class Kernel:
    """Base class: radial kernel ``W(r, h) = sigma_d / h^d * f(r / h)``.

    Subclasses define ``_f(q)``, ``_df(q)`` (derivative w.r.t. q), ``_sigma`` (dimension
    dependent normalisation) and ``radius`` (support in units of h).
    """

    h: float
    dim: int = 2

    radius = 3.0  # support in units of h (overridden)

    def __post_init__(self):
        if not (self.h > 0):
            raise ValueError(f"h must be > 0, got {self.h}")
        if self.dim not in self._sigma_table():
            raise ValueError(
                f"dim must be one of {sorted(self._sigma_table())}, got {self.dim}"
            )

    # --- subclass hooks -------------------------------------------------------------
    @classmethod
    def _sigma_table(cls) -> dict[int, float]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _f(self, q):  # pragma: no cover - abstract
        raise NotImplementedError

    def _df(self, q):  # pragma: no cover - abstract
        raise NotImplementedError

    # --- public API -----------------------------------------------------------------
    @property
    def support(self) -> float:
        """Radius of compact support (length units): ``radius * h``."""
        return self.radius * self.h

    @property
    def norm(self) -> float:
        """Normalisation ``sigma_d / h^d``."""
        return self._sigma_table()[self.dim] / self.h**self.dim

    def w(self, r):
        """Kernel value ``W(r)``; ``r`` any shape, returns the same shape."""
        q = r / self.h
        return self.norm * self._f(q)

    def dw_dr(self, r):
        """Radial derivative ``dW/dr`` (<= 0)."""
        q = r / self.h
        return self.norm * self._df(q) / self.h

    def lattice_sum(self, dx: float) -> float:
        """``sum_j dx^d W(|x_i - x_j|)`` over a square lattice of spacing ``dx`` (self
        included): the number density of an undisturbed particle, close to 1."""
        m = int(math.ceil(self.support / dx))
        g = np.arange(-m, m + 1) * dx
        r = np.sqrt(sum(c**2 for c in np.meshgrid(*([g] * self.dim), indexing="ij")))
        return float(np.sum(self.w(r))) * dx**self.dim

    def laplacian_lattice_factor(self, dx: float, eta2: float, *, sheared: bool = False) -> float:
        """The Morris Laplacian (2.7) of ``y^2 / 2`` (exactly 1; ``y`` the last axis) on a
        square lattice of spacing ``dx``, with the regularisation ``eta^2 = eta2 h^2``: the
        factor by which the discrete viscous term is off on an undisturbed lattice (0.994
        for the quintic kernel at h = dx, eta2 = 0.01).

        ``sheared``: the same averaged over the rows sliding past each other along the
        first axis, as in a shear flow ``u(y)``: the lattice sum along that axis becomes
        its integral (0.9932 for the quintic kernel at h = dx, eta2 = 0.01; the rows of
        the particle's own height add nothing, their ``y`` being 0)."""
        m = int(math.ceil(self.support / dx))
        g = np.arange(-m, m + 1) * dx
        if sheared:  # composite Simpson along the first axis, weights summing to 2 m dx
            along = np.linspace(-m * dx, m * dx, 2 * 4096 * m + 1)
            wts = np.ones_like(along)
            wts[1:-1:2], wts[2:-1:2] = 4.0, 2.0
            wts *= (along[1] - along[0]) / 3.0
        else:
            along, wts = g, np.full(g.shape, dx)
        axes = [along] + [g] * (self.dim - 1)
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, self.dim)
        wt = np.broadcast_to(wts.reshape((-1,) + (1,) * (self.dim - 1)),
                             [len(a) for a in axes]).reshape(-1) * dx ** (self.dim - 1)
        r = np.linalg.norm(pts, axis=1)
        keep = (r > 0) & (r < self.support)
        pts, r, wt = pts[keep], r[keep], wt[keep]
        xdw = -r * np.asarray(self.dw_dr(r))  # (x_i - x_j) . grad_i W with x_i = 0
        return float(np.sum(wt * 2.0 * xdw / (r**2 + eta2 * self.h**2) * 0.5 * pts[:, -1] ** 2))

    def grad_w(self, rij, r):
        """``grad_i W_ij = dW/dr * rij / r`` with ``rij = x_i - x_j``.

        ``rij``: (..., d), ``r``: (...). Returns (..., d); zero at ``r = 0``.
        """
        safe_r = jnp.where(r > 0, r, 1.0)
        factor = jnp.where(r > 0, self.dw_dr(r) / safe_r, 0.0)
        return factor[..., None] * rij


@dataclasses.dataclass(frozen=True)
class QuinticSpline(Kernel):
    """Quintic spline of Morris (1997), support 3h (the paper's "fifth-order" kernel).

    ``W(q) = a_d [(3-q)^5 - 6(2-q)^5 + 15(1-q)^5]`` for ``0 <= q < 1``, dropping the last
    term for ``1 <= q < 2`` and keeping only ``(3-q)^5`` for ``2 <= q < 3``;
    ``a_1 = 1/(120h)``, ``a_2 = 7/(478 pi h^2)``, ``a_3 = 1/(120 pi h^3)``.
    """

    radius = 3.0

    @classmethod
    def _sigma_table(cls):
        return {1: 1.0 / 120.0, 2: 7.0 / (478.0 * math.pi), 3: 1.0 / (120.0 * math.pi)}

    def _f(self, q):
        t3, t2, t1 = _pos(3.0 - q), _pos(2.0 - q), _pos(1.0 - q)
        return t3**5 - 6.0 * t2**5 + 15.0 * t1**5

    def _df(self, q):
        t3, t2, t1 = _pos(3.0 - q), _pos(2.0 - q), _pos(1.0 - q)
        return -5.0 * (t3**4 - 6.0 * t2**4 + 15.0 * t1**4)


@dataclasses.dataclass(frozen=True)
class WendlandC2(Kernel):
    """Wendland C2 kernel, support 2h: ``W(q) = a_d (1 - q/2)^4 (2q + 1)``, ``q < 2``.

    ``a_2 = 7 / (4 pi h^2)``, ``a_3 = 21 / (16 pi h^3)`` (Dehnen & Aly 2012 scaling to 2h).
    """

    radius = 2.0

    @classmethod
    def _sigma_table(cls):
        return {2: 7.0 / (4.0 * math.pi), 3: 21.0 / (16.0 * math.pi)}

    def _f(self, q):
        t = _pos(1.0 - 0.5 * q)
        return t**4 * (2.0 * q + 1.0)

    def _df(self, q):
        t = _pos(1.0 - 0.5 * q)
        # d/dq [t^4 (2q+1)] = -2 t^3 (2q+1) + 2 t^4 = -5 q t^3
        return -5.0 * q * t**3


_KERNELS = {"quintic": QuinticSpline, "wendland_c2": WendlandC2}


def make_kernel(name: str, *, h: float, dim: int = 2) -> Kernel:
    """Build a kernel by name: ``"quintic"`` or ``"wendland_c2"``."""
    if name not in _KERNELS:
        raise ValueError(f"kernel must be one of {sorted(_KERNELS)}, got {name!r}")
    return _KERNELS[name](h=h, dim=dim)
