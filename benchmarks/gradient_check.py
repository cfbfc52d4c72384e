"""Gradients through whole runs against central finite differences: the tgv viscosity,
tg-transport's C with the Φ correction, the cavity's lid speed.

    python benchmarks/gradient_check.py [--quick]

Writes ``gradient_check.json`` (each check's relative error against central finite
differences of relative step 1e-4).  What a gradient costs: ``gradient_cost.py``.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from common import cli, write_json

jax.config.update("jax_enable_x64", True)
from isph_jax import compilation, scene_function  # noqa: E402
from isph_jax.differentiable import smoothed_phase_volume  # noqa: E402
from isph_jax.metrics import kinetic_energy  # noqa: E402

NU = "phases.0.mu"  # the tgv's viscosity (rho = 1: mu = nu)
C = "solver.shifting.c"  # Xu's C
LID = "box.walls.top.velocity"  # the cavity lid's velocity vector


def _fd(f, x, rel=1e-4):
    h = rel * abs(x)
    return float((f(x + h) - f(x - h)) / (2 * h))


def gradient_checks(quick: bool) -> list[dict]:
    rows = []
    # (i) d KE(step 20) / d nu, tgv nx = 20 (20 CG solves, implicit adjoint)
    fn, th = scene_function("tgv", wrt=(NU,), nx=20, n_steps=20, cg_tol=1e-12)
    plain = lambda t: kinetic_energy(fn(t)[0])  # noqa: E731
    loss = compilation.jit(plain)  # (compiler options go on the outermost jit only)
    g = float(compilation.jit(jax.grad(plain))(th)[NU])
    fd = _fd(lambda nu: loss({NU: nu}), th[NU])
    rows.append({"check": "dKE(step 20)/dnu, tgv nx=20, 20 CG solves", "grad": g, "fd": fd,
                 "rel_error": abs(g - fd) / abs(fd)})
    # (ii) d smoothed phase-1 volume after 50 steps / d shift_c, tg-transport nx = 30, Φ on
    fn, th = scene_function("tg-transport", wrt=(C,), nx=30, n_steps=50)
    plain = lambda t: smoothed_phase_volume(fn(t)[0], eps=1.0 / 30)  # noqa: E731
    loss = compilation.jit(plain)
    g = float(compilation.jit(jax.grad(plain))(th)[C])
    fd = _fd(lambda c: loss({C: c}), th[C])
    rows.append({"check": "dV_smooth(step 50)/dC, tg-transport nx=30, phi correction",
                 "grad": g, "fd": fd, "rel_error": abs(g - fd) / abs(fd)})
    # (iii) lid speed of the cavity: gradient through wall velocities and 10 CG solves
    n = 10
    fn, th = scene_function("cavity", wrt=(LID,), nx=16 if quick else 20, n_steps=n,
                            cg_tol=1e-12)

    def plain(u):  # the lid's speed: its velocity is (u, 0)
        return kinetic_energy(fn({LID: jnp.stack([u, 0.0 * u])})[0])

    loss = compilation.jit(plain)
    u0 = float(th[LID][0])
    g = float(compilation.jit(jax.grad(plain))(u0))
    fd = _fd(loss, u0)
    rows.append({"check": f"dKE(step {n})/d lid_speed, cavity, {n} CG solves", "grad": g,
                 "fd": fd, "rel_error": abs(g - fd) / abs(fd)})
    return rows


def _check(a):
    rows = gradient_checks(a.quick)
    for r in rows:
        print(f"{r['check']}: grad {r['grad']:.10g} fd {r['fd']:.10g} rel {r['rel_error']:.2e}")
    return write_json("gradient_check.json", {"fd_relative_step": 1e-4, "checks": rows}, a.out)


def main(argv=None):
    return cli(__doc__, {"check": _check}, argv)


if __name__ == "__main__":
    main()
