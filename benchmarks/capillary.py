"""Surface tension: the static drop's Laplace jump, the CSF force's net push on the
rising bubble, and an oscillating drop's period against theory, measured.

    python benchmarks/capillary.py [--only droplet|capillary] [--quick]

* ``droplet``: ``static-droplet`` (R = 0.25, sigma = 1) to t = 1 at nx = 20 and 40,
  density ratio 1 and 10, with and without the Φ correction: the Laplace jump against
  sigma / R and the spurious velocities.  ``droplet.json``.
* ``capillary``: the surface-tension force in motion.  (a) The net force that the CSF
  stage exerts on the rising bubble (nx = 40, its state at t = 0.5 and 1 with the plain
  Taylor correction, no re-distancing), against its buoyancy, in the engine's form
  ``delta(Phi) grad Phi`` and, from the same state, with the unit normal in place of
  ``grad Phi``; (b) a drop oscillating in its second mode
  (R = 0.25, ``r = R (1 + 0.08 cos 2 theta)`` at rest, sigma = 1, density 1 both sides,
  nu = 0.01, periodic unit box) at nx = 32, 48, 64: the first zero crossing of
  ``I_xx - I_yy`` of the drop's particles against the inviscid quarter period
  ``(pi / 2) sqrt(R^3 (rho_1 + rho_2) / (6 sigma))`` and the opposite extreme reached
  by 0.75 periods, over the start value.  ``capillary.json``.
"""
from __future__ import annotations

import time

import numpy as np

from common import cli, command, run_or_fail, write_json

from isph_jax import build


DROPLET_KEYS = ("n_fluid", "steps_total", "dt", "laplace_jump", "laplace_jump_error",
                "umax_end", "umax_max", "capillary_velocity", "volume_error_max", "wall_s")


def droplet(out_dir, quick):
    nxs, t_end = ((16,), 0.2) if quick else ((20, 40), 1.0)
    rows = []
    for ratio in (1.0, 10.0):
        for nx in nxs:
            for pc in (True, False):
                m, fail = run_or_fail("static-droplet", nx=nx, density_ratio=ratio, t_end=t_end,
                               phi_correction=pc)
                row = {"density_ratio": ratio, "nx": nx, "phi_correction": pc,
                       **(fail or {"status": "ok", **{k: m[k] for k in DROPLET_KEYS}})}
                rows.append(row)
                print("droplet", row, flush=True)
    write_json("droplet.json", {"scene": "static-droplet", "t_end": t_end, "rows": rows,
                                "command": command("capillary.py", "--only", "droplet")},
               out_dir)
    return rows


def _net_csf_force(nx, t_end):
    """The CSF acceleration's net force on the rising bubble at ``t_end``: the engine's
    ``delta(Phi) grad Phi`` form and the unit-normal form, from the same state."""
    import jax.numpy as jnp

    import isph_jax as ij
    from isph_jax.operators import pair_geometry
    from isph_jax.scenes import rising_bubble
    from isph_jax.stages.surface_tension import interface_curvature

    # the plain Taylor correction (no re-distancing): Φ as the flow stretches it
    case = rising_bubble.SCENE(nx=nx, t_end=t_end, solver=ij.ISPH(
        density_relaxation=0.05, viscosity_mean="harmonic", interface=ij.TaylorPhi()))
    setup = build(case)
    s = ij.simulate(setup).state
    nb = setup.neighbors.allocate(s.x)
    s = s.replace(pairs=pair_geometry(s.x, nb.idx, domain=setup.domain, kernel=setup.kernel))
    out, _ = setup.chain["surface_tension"].apply(s, None, None)
    a = (out.v - s.v) / setup.dt  # the stage's own acceleration, along grad Phi
    g, _, _ = interface_curvature(s)
    gn = jnp.linalg.norm(g, axis=1)
    a_unit = a / jnp.maximum(gn, 1e-12)[:, None]  # the same with the unit normal
    m = jnp.where(s.fluid, s.rho * s.volume, 0.0)
    bubble_ = s.fluid & (s.phi < 0)
    buoy = float((case.phases[0].rho - case.phases[1].rho) * -case.body_force[1]
                 * jnp.sum(jnp.where(bubble_, s.volume, 0.0)))
    near = s.fluid & (jnp.abs(s.phi) < case.solver.csf_width * case.dx)
    return {"nx": nx, "t": t_end, "buoyancy": buoy,
            "net_force_y_grad_phi": float(jnp.sum(m * a[:, 1])),
            "net_force_y_unit_normal": float(jnp.sum(m * a_unit[:, 1])),
            "grad_phi_band_min_max": [float(jnp.min(jnp.where(near, gn, jnp.inf))),
                                      float(jnp.max(jnp.where(near, gn, 0.0)))]}


def _oscillating_drop(nx, *, eps=0.08, radius=0.25, sigma=1.0, nu=0.01):
    import math

    import jax.numpy as jnp

    import isph_jax as ij

    omega = math.sqrt(6.0 * sigma / (radius**3 * 2.0))
    period = 2.0 * math.pi / omega

    def region(x):
        d = x - jnp.array([0.5, 0.5])
        th = jnp.arctan2(d[:, 1], d[:, 0])
        return jnp.linalg.norm(d, axis=1) - radius * (1.0 + eps * jnp.cos(2.0 * th))

    def observe(s):
        b = s.fluid & (s.phi < 0)
        nb = jnp.maximum(jnp.sum(b), 1)
        c = jnp.sum(jnp.where(b[:, None], s.x, 0.0), 0) / nb
        d = s.x - c
        return {"anisotropy": jnp.sum(jnp.where(b, d[:, 0]**2 - d[:, 1]**2, 0.0)) / nb}

    case = ij.Case(name="oscillating-drop", dx=1.0 / nx,
                   box=ij.Box(lo=(0.0, 0.0), hi=(1.0, 1.0), periodic=(True, True)),
                   phases=[ij.Phase(rho=1.0, mu=nu), ij.Phase(rho=1.0, mu=nu, region=region)],
                   surface_tension=sigma, t_end=0.75 * period,
                   solver=ij.ISPH(density_relaxation=0.05, viscosity_mean="harmonic"),
                   u_ref=4.0 * eps * radius * omega, observe=observe, frames=1)
    t0 = time.perf_counter()
    setup = build(case)
    res = ij.simulate(setup)
    a = np.asarray(res.history["anisotropy"])
    t = setup.dt * np.arange(1, len(a) + 1)
    i = int(np.argmax(a < 0))
    quarter = float(t[i - 1] + setup.dt * a[i - 1] / (a[i - 1] - a[i])) if i > 0 else float("nan")
    return {"nx": nx, "nu": nu, "quarter_period_theory": period / 4, "quarter_period": quarter,
            "ratio": quarter / (period / 4), "opposite_extreme_over_start": float(a.min() / a[0]),
            "steps": len(a), "wall_s": time.perf_counter() - t0}


def capillary(out_dir, quick):
    force = [_net_csf_force(20 if quick else 40, t) for t in ((0.2,) if quick else (0.5, 1.0))]
    for r in force:
        print("capillary force", r, flush=True)
    osc = []
    for nx in ((24,) if quick else (32, 48, 64)):
        osc.append(_oscillating_drop(nx))
        print("capillary oscillation", osc[-1], flush=True)
    write_json("capillary.json", {"net_force": force, "oscillating_drop": osc,
                                  "command": command("capillary.py", "--only", "capillary")},
               out_dir)
    return force, osc


def main(argv=None):
    return cli(__doc__, {"droplet": lambda a: droplet(a.out, a.quick),
                         "capillary": lambda a: capillary(a.out, a.quick)}, argv)


if __name__ == "__main__":
    main()
