import jax
import jax.numpy as jnp
import numpy as np
import pytest

from isph_jax.kernels import QuinticSpline, WendlandC2, make_kernel


def _lattice(dim, half, spacing):
    g = np.arange(-half, half + 1) * spacing
    return np.stack(np.meshgrid(*[g] * dim, indexing="ij"), -1).reshape(-1, dim)


@pytest.mark.parametrize("cls", [QuinticSpline, WendlandC2])
@pytest.mark.parametrize("dim", [2, 3])
def test_kernel_integrates_to_one(cls, dim):
    k = cls(h=0.1, dim=dim)
    spacing = 0.01 if dim == 2 else 0.02
    pts = _lattice(dim, int(np.ceil(k.support / spacing)), spacing)
    total = float(jnp.sum(k.w(jnp.linalg.norm(pts, axis=-1)))) * spacing**dim
    # lattice quadrature of a C2/C4 function with 15-30 points per h: error << 1e-5
    assert abs(total - 1.0) < 1e-5


@pytest.mark.parametrize("cls", [QuinticSpline, WendlandC2])
@pytest.mark.parametrize("dim", [2, 3])
def test_kernel_gradient_matches_finite_differences(cls, dim):
    k = cls(h=0.7, dim=dim)
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1, 1, (200, dim)) * k.support / np.sqrt(dim)
    r = np.linalg.norm(pts, axis=1)
    g = np.asarray(k.grad_w(jnp.asarray(pts), jnp.asarray(r)))
    eps = 1e-6
    fd = np.zeros_like(pts)
    for a in range(dim):
        e = np.zeros(dim)
        e[a] = eps
        fd[:, a] = (np.asarray(k.w(jnp.linalg.norm(pts + e, axis=1)))
                    - np.asarray(k.w(jnp.linalg.norm(pts - e, axis=1)))) / (2 * eps)
    scale = np.max(np.abs(g))
    # central differences, step 1e-6 on an O(1) length scale: truncation ~1e-12
    assert np.max(np.abs(g - fd)) < 1e-7 * scale
    # and jax.grad of w agrees with the closed form
    auto = jax.vmap(jax.grad(lambda x: k.w(jnp.linalg.norm(x))))(jnp.asarray(pts))
    np.testing.assert_allclose(np.asarray(auto), g, rtol=1e-10, atol=1e-12 * scale)


def test_kernel_zero_outside_support_and_bad_input():
    k = make_kernel("quintic", h=0.5, dim=2)
    assert float(k.w(jnp.asarray(k.support * 1.0001))) == 0.0
    assert float(k.dw_dr(jnp.asarray(k.support))) == 0.0
    with pytest.raises(ValueError, match="kernel"):
        make_kernel("gauss", h=1.0)
    with pytest.raises(ValueError, match="h must be > 0"):
        QuinticSpline(h=0.0)
    with pytest.raises(ValueError, match="dim"):
        WendlandC2(h=1.0, dim=1)
