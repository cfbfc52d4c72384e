"""Why the full viscous stress blows up at a viscosity ratio of 200: the spectrum of the
linearised viscous operator on the two-phase cavity.

    python benchmarks/viscous_spectrum.py [--nx 16] [--quick]

On the scene's initial state (after one neighbour refresh; fluid rows, the walls'
velocities held), the Jacobian ``J = d acc / d v`` of each form of the viscous
acceleration, built with ``jax.jacfwd``, and its eigenvalues.  A form whose ``J`` has
an eigenvalue of positive real part amplifies that mode at every time step, explicit or
implicit; ``M J`` (``M`` the particle masses) with a positive eigenvalue of its
symmetric part produces kinetic energy.  The forms:

* ``morris``: the Morris term (2.7) with the harmonic pair viscosity (the scene's);
* ``morris + product transpose``: the library's ``viscous_stress="full"``, the Morris
  term plus ``(grad mu) . (grad v)^T / rho`` (``operators.viscous_transpose``);
* ``morris + adjoint transpose``: the Morris term plus ``-M^-1 G^T (V mu (G v)^T)``,
  ``G`` the renormalised gradient (2.6) and ``G^T`` its transpose (``jax.vjp``);
* ``adjoint full``: ``-M^-1 G^T (V mu (G v + (G v)^T))`` alone, whose ``M J`` is
  symmetric negative semi-definite by construction.

Writes ``viscous_spectrum.json``.  Runs with the forms are in ``benchmarks/RESULTS.md``,
"Density jumps, gravity and surface tension".
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from common import cli, write_json

from isph_jax import build_scene
from isph_jax.operators import correction_matrix, gradient, viscous_morris
from isph_jax.stages.viscosity import _transpose

FORMS = ("morris", "morris + product transpose", "morris + adjoint transpose",
         "adjoint full")


def accelerations(s, h):
    """form -> acc(v) (N, d) on the state ``s`` (its pairs)."""
    corr = correction_matrix(s.pairs, volume=s.volume)
    mass = (s.rho * s.volume)[:, None]

    def grad(v):
        return gradient(v, s.pairs, volume=s.volume, correction=corr)  # (N, a, b)

    def adjoint(v, full):
        a = grad(v)
        stress = jnp.swapaxes(a, 1, 2) + (a if full else 0.0)
        tau = jnp.where(s.fluid[:, None, None], (s.volume * s.mu)[:, None, None] * stress, 0.0)
        return -jax.vjp(grad, v)[1](tau)[0] / mass

    def morris(v):
        return viscous_morris(v, s.pairs, volume=s.volume, rho=s.rho, mu=s.mu, h=h,
                              harmonic=True)

    return {"morris": morris,
            "morris + product transpose": lambda v: morris(v) + _transpose(s.replace(v=v)),
            "morris + adjoint transpose": lambda v: morris(v) + adjoint(v, False),
            "adjoint full": lambda v: adjoint(v, True)}


def spectrum(out_dir, nx):
    setup, _ = build_scene("two-phase-cavity", nx=nx, viscous="explicit")
    s, _ = setup.chain["neighbors"](setup.state)
    rows_ = np.where(np.asarray(s.fluid))[0]
    mass = np.repeat(np.asarray((s.rho * s.volume)[rows_]), 2)
    rows = []
    for form, acc in accelerations(s, setup.kernel.h).items():
        def on_fluid(vf, acc=acc):
            return acc(s.v.at[rows_].set(vf.reshape(-1, 2)))[rows_].reshape(-1)

        jac = np.asarray(jax.jacfwd(on_fluid)(s.v[rows_].reshape(-1)))
        ev = np.linalg.eigvals(jac)
        mj = mass[:, None] * jac
        sym = np.linalg.eigvalsh(0.5 * (mj + mj.T))
        row = {"form": form, "max_real_eigenvalue": float(ev.real.max()),
               "min_real_eigenvalue": float(ev.real.min()),
               "growth_modes": int(np.sum(ev.real > 1e-9 * np.abs(ev).max())),
               "energy_max_eigenvalue": float(sym.max()),
               "asymmetry": float(np.abs(mj - mj.T).max())}
        rows.append(row)
        print("spectrum", row, flush=True)
    write_json("viscous_spectrum.json", {"scene": "two-phase-cavity", "nx": nx,
                                         "viscosity_ratio": 200.0, "dt": setup.dt,
                                         "rows": rows}, out_dir)


def main(argv=None):
    return cli(__doc__, {"spectrum": lambda a: spectrum(a.out, 8 if a.quick else a.nx)},
               argv, options=lambda ap: ap.add_argument("--nx", type=int, default=16))


if __name__ == "__main__":
    main()
