"""Recover the tgv viscosity from its kinetic-energy history with optax, through a
differentiable run.

    python benchmarks/viscosity_fit.py [--only short|whole] [--quick]

* ``short``: the target history comes from a run at nu = 0.01 (Re = 100, nx = 30, 100
  steps); the fit starts at 2x that and minimises ``mean_t (KE(t; nu) / KE_target(t) -
  1)^2`` over log(nu) with Adam (reverse mode).
* ``whole``: the same from a whole run to t = 1 (nx = 50, 400 steps of dt = 0.0025:
  below the explicit viscous limit for every nu the fit visits), forward-mode gradients
  (one tangent, no stored steps), the pair geometry frozen.

Writes ``viscosity_fit.json/.png`` (each part merged into the file, so one may be re-run
alone).
"""
from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from common import cli, pyplot, read_json, save_figure, write_json

jax.config.update("jax_enable_x64", True)
from isph_jax import compilation, scene_function
from isph_jax.differentiable import Forward, fit, neighbor_overflow
from isph_jax.metrics import kinetic_energy

plt = pyplot()

NU = "phases.0.mu"  # the tgv's viscosity (rho = 1: mu = nu)


def viscosity_study(quick: bool) -> dict:
    # dt is fixed below the explicit viscous limit 0.125 h^2 / nu for every nu the fit
    # can visit (up to 0.05); the scene's automatic dt is chosen for the built nu only,
    # and an unstable run has a meaningless gradient
    nx, dt, n_steps, iters = (16, 0.01, 20, 15) if quick else (30, 0.0025, 100, 40)
    nu_true = 0.01
    fn, _ = scene_function("tgv", wrt=(NU,), nx=nx, n_steps=n_steps, dt=dt,
                           observe=lambda s: {"ke": kinetic_energy(s)})
    target = compilation.jit(fn)({NU: jnp.asarray(nu_true)})[1]["ke"]

    def loss(th):
        ke = fn({NU: jnp.exp(th["log_nu"])})[1]["ke"]
        return jnp.mean((ke / target - 1.0) ** 2)

    t0 = time.perf_counter()
    th, hist = fit(loss, {"log_nu": jnp.log(2 * nu_true)}, optimizer=optax.adam(optax.cosine_decay_schedule(0.1, iters), b1=0.5), steps=iters)
    nu_fit = float(np.exp(th["log_nu"]))
    return {"scene": "tgv", "nx": nx, "dt": dt, "n_steps": n_steps, "nu_true": nu_true,
            "nu_start": 2 * nu_true, "nu_recovered": nu_fit,
            "nu_rel_error": abs(nu_fit / nu_true - 1), "iterations": iters,
            "loss": hist["loss"], "nu_path": [float(np.exp(t["log_nu"])) for t in hist["theta"]],
            "wall_s": time.perf_counter() - t0, "optimizer": "adam(cosine decay from 0.1, b1=0.5) on log(nu)"}


def viscosity_full(quick: bool, modes=(("neighbours frozen", ("neighbors",)),)) -> dict:
    """nu from the KE history of a whole tgv run to t = 1 (nx = 50, 400 steps of dt =
    0.0025: below the explicit viscous limit for every nu the fit visits), forward-mode
    gradients (:func:`value_and_grad` ``adjoint=Forward()``: one tangent, no stored
    steps), per gradient mode."""
    nx, dt, t_end, iters = (16, 0.01, 0.2, 10) if quick else (50, 0.0025, 1.0, 25)
    n_steps = int(round(t_end / dt))
    nu_true = 0.01
    out = {"scene": "tgv", "nx": nx, "dt": dt, "n_steps": n_steps, "t_end": t_end,
           "nu_true": nu_true, "nu_start": 2 * nu_true, "iterations": iters,
           "optimizer": "adam(cosine decay from 0.1, b1=0.5, b2=0.9) on log(nu), forward mode",
           "modes": {}}
    for label, frozen in modes:
        fn, _ = scene_function("tgv", wrt=(NU,), nx=nx, n_steps=n_steps, dt=dt, frozen=frozen,
                               observe=lambda s: {"ke": kinetic_energy(s)})
        final, hist = compilation.jit(fn)({NU: jnp.asarray(nu_true)})
        target = hist["ke"]

        def loss(th):
            ke = fn({NU: jnp.exp(th["log_nu"])})[1]["ke"]
            return jnp.mean((ke / target - 1.0) ** 2)

        t0 = time.perf_counter()
        th, hist = fit(loss, {"log_nu": jnp.log(2 * nu_true)}, adjoint=Forward(),
                       optimizer=optax.adam(optax.cosine_decay_schedule(0.1, iters), b1=0.5,
                                            b2=0.9),
                       steps=iters, callback=lambda k, t, v: print(
                           "viscosity-full", label, k, float(np.exp(t["log_nu"])), float(v),
                           flush=True))
        nu_fit = float(np.exp(th["log_nu"]))
        out["modes"][label] = {
            "frozen": list(frozen), "nu_recovered": nu_fit,
            "nu_rel_error": abs(nu_fit / nu_true - 1), "loss": hist["loss"],
            "nu_path": [float(np.exp(t["log_nu"])) for t in hist["theta"]],
            "neighbor_overflow": neighbor_overflow(final),
            "wall_s": time.perf_counter() - t0}
        print("viscosity-full", label, nu_fit, f"{time.perf_counter() - t0:.0f} s", flush=True)
    return out


def figure(res: dict, out_dir: str) -> str:
    fig, ax = plt.subplots(1, 2, figsize=(10, 4.2))
    if "viscosity" in res:
        r = res["viscosity"]
        ax[0].semilogy(r["loss"], "o-", ms=3)
        ax[0].set(xlabel="Adam iteration", ylabel="loss",
                  title=f"(a) tgv nx={r['nx']}: nu {r['nu_start']:g} -> {r['nu_recovered']:.5g} "
                        f"(true {r['nu_true']:g})")
        ax2 = ax[0].twinx()
        ax2.plot(r["nu_path"], "r-", lw=1)
        ax2.axhline(r["nu_true"], color="r", ls=":")
        ax2.set_ylabel("nu", color="r")
    if "viscosity_full" in res:
        r = res["viscosity_full"]
        for label, m in r["modes"].items():
            ax[1].semilogy(m["loss"], "o-", ms=3, label=f"loss, {label}")
        ax[1].set(xlabel="Adam iteration", ylabel="loss",
                  title=f"(b) tgv nx={r['nx']}, whole run to t={r['t_end']:g} ({r['n_steps']} steps)")
        ax2 = ax[1].twinx()
        for label, m in r["modes"].items():
            ax2.plot(m["nu_path"], "r-", lw=1)
        ax2.axhline(r["nu_true"], color="r", ls=":")
        ax2.set_ylabel("nu", color="r")
        ax[1].legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, out_dir, "viscosity_fit.png", dpi=110)


def _short(a):
    r = viscosity_study(a.quick)
    print(f"viscosity: {r['nu_start']} -> {r['nu_recovered']:.6g} (true {r['nu_true']}), "
          f"loss {r['loss'][0]:.3g} -> {r['loss'][-1]:.3g}, {r['wall_s']:.0f} s")
    return _merge(a, {"viscosity": r})


def _merge(a, res):
    old = read_json("viscosity_fit.json", a.out) or {}
    res = {**{k: v for k, v in old.items() if k != "provenance"}, **res}
    return write_json("viscosity_fit.json", res, a.out), figure(res, a.out)


def main(argv=None):
    return cli(__doc__, {"short": _short,
                         "whole": lambda a: _merge(a, {"viscosity_full": viscosity_full(a.quick)})},
               argv)


if __name__ == "__main__":
    main()
