"""Tune Xu's shifting constant C on tg-transport (with the Φ correction) at the reversal
time with optax, through a differentiable run, beside a grid scan of C.

    python benchmarks/shift_fit.py [--quick]

At the reversal time (maximum deformation, where shifting matters)
``J(C) = <(V_s(t) / V_s(0) - 1)^2 + mean_i (n_i / n_0 - 1)^2>`` (``<>``: the mean over
the last 10 steps before the reversal, through which alone it is differentiated,
``Reverse(window=10)``), ``V_s`` the smoothed phase-1 volume (``H_eps(-Phi)``, eps = dx),
``n_i = sum_j V_j W_ij`` the particle number density (uniformity penalty: clumping
without enough shifting, disorder with too much).  Adam over log(C) from C = 0.01; a
grid scan of J, with the local gradient at each grid point, beside the path (the JSON
records where its sign follows the grid's trend).  The same over a whole reversal:
``shift_fit_whole.py``.

Writes ``shift_fit.json/.png``.
"""
from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from common import cli, pyplot, save_figure, write_json

jax.config.update("jax_enable_x64", True)
from isph_jax import build_scene, compilation, scene_function
from isph_jax.differentiable import Reverse, fit, neighbor_overflow, smoothed_phase_volume
from isph_jax.operators import interpolate, pair_geometry

plt = pyplot()

C = "solver.shifting.c"  # Xu's C

C_START = 0.01  # the paper's lower bound


def shift_study(quick: bool) -> dict:
    nx, steps, iters = (20, 40, 8) if quick else (30, 100, 30)
    kw = dict(nx=nx, dt=0.5 / steps, steps=steps)  # reversal time 0.5 as the defaults
    setup, _ = build_scene("tg-transport", **kw)
    dx = setup.dx
    kernel = setup.kernel
    w0, n0 = float(kernel.w(0.0)), kernel.lattice_sum(dx)
    v0 = float(smoothed_phase_volume(setup.state, eps=dx))

    def observe(s):
        p = pair_geometry(s.x, s.nbrs.idx, domain=setup.domain, kernel=kernel)
        n = interpolate(jnp.ones_like(s.volume), p, volume=s.volume, w0=w0)
        return {"vol": (smoothed_phase_volume(s, eps=dx) / v0 - 1.0) ** 2,
                "unif": jnp.mean((n / n0 - 1.0) ** 2)}

    window = 10
    fn, _ = scene_function("tg-transport", wrt=(C,), n_steps=steps, capacity_factor=2.5,
                           observe=observe, adjoint=Reverse(window=window), **kw)

    def terms(c):
        # over the last `window` steps before the reversal, differentiated through those
        # steps only (Reverse(window=...)): full-horizon gradients through 100 steps of shifting
        # in a clumping particle system explode (|dJ/dlogC| 1e7-1e9, up to 1e177 where
        # the shifting is unstable: measured with an earlier version of this study)
        s, h = fn({C: c})
        return jnp.mean(h["vol"][-window:]), jnp.mean(h["unif"][-window:]), s

    def loss(th):
        a, b, _ = terms(jnp.exp(th["log_c"]))
        return a + b

    grid = np.geomspace(0.005, 0.32, 7 if quick else 13)
    fterms = compilation.jit(terms)
    dloss = compilation.jit(jax.grad(loss))
    scan = []
    for c in grid:
        a, b, s = fterms(c)
        scan.append({"C": float(c), "volume_term": float(a), "uniformity_term": float(b),
                     "J": float(a + b), "dJ_dlogC": float(dloss({"log_c": jnp.log(c)})["log_c"]),
                     "overflow": neighbor_overflow(s)})
    # does the local gradient follow the trend of the grid?  sign of dJ/dlogC against the
    # secant slope through the neighbouring grid points
    js, gs = np.log([p["J"] for p in scan]), [p["dJ_dlogC"] for p in scan]
    agree = [bool(np.sign(gs[i]) == np.sign(js[i + 1] - js[i - 1])) for i in range(1, len(js) - 1)]
    t0 = time.perf_counter()
    th, hist = fit(loss, {"log_c": jnp.log(C_START)},
                   optimizer=optax.adam(optax.cosine_decay_schedule(0.2, iters)), steps=iters)
    c_fit = float(np.exp(th["log_c"]))
    a, b, s = fterms(c_fit)
    return {"scene": "tg-transport", "nx": nx, "steps_to_reversal": steps, "dt": kw["dt"],
            "objective": "(V_s(t)/V_s(0) - 1)^2 + mean((n_i/n_0 - 1)^2), averaged over the "
                         f"last {window} steps to the reversal time (grad_window={window})",
            "C_start": C_START, "C_optimum": c_fit,
            "gradient_sign_agrees_with_grid_trend": agree, "J_optimum": float(a + b),
            "volume_term": float(a), "uniformity_term": float(b),
            "overflow_at_optimum": neighbor_overflow(s), "paper_range": [0.01, 0.1],
            "loss": hist["loss"], "C_path": [float(np.exp(t["log_c"])) for t in hist["theta"]],
            "grid": scan, "wall_s": time.perf_counter() - t0,
            "optimizer": "adam(cosine decay from 0.2) on log(C)"}


_TERM_STYLE = {"volume": "b:", "misclassified": "m:", "uniformity": "g:"}


def _grid_panel(ax, r: dict, terms, path_label: str, title: str) -> None:
    """The grid scan of J (and its terms) against C, with the optimiser's path."""
    g = r["grid"]
    cs = [p["C"] for p in g]
    ax.loglog(cs, [p["J"] for p in g], "k.-", label="J (grid scan)")
    for t in terms:
        ax.loglog(cs, [p[f"{t}_term"] for p in g], _TERM_STYLE[t], label=f"{t} term")
    ax.plot(r["C_path"], r["loss"], "r.-", ms=4, lw=0.8, label=path_label)
    ax.set(xlabel="C", ylabel="objective", title=title)


def figure(r: dict, out_dir: str) -> str:
    fig, ax = plt.subplots(1, 2, figsize=(10, 4.2))
    ax[0].semilogy(r["loss"], "o-", ms=3)
    ax[0].set(xlabel="Adam iteration", ylabel="J",
              title=f"tg-transport nx={r['nx']}: C -> {r['C_optimum']:.3g}")
    _grid_panel(ax[1], r, ("volume", "uniformity"), "Adam path", "objective against C")
    ax[1].axvspan(*r["paper_range"], color="0.9", label="paper's range")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, out_dir, "shift_fit.png", dpi=110)


def _window(a):
    r = shift_study(a.quick)
    print(f"shift_c: {r['C_start']} -> {r['C_optimum']:.4g}, J {r['loss'][0]:.3g} -> "
          f"{r['J_optimum']:.3g}, {r['wall_s']:.0f} s")
    return write_json("shift_fit.json", {"shift_c": r}, a.out), figure(r, a.out)


def main(argv=None):
    return cli(__doc__, {"window": _window}, argv)


if __name__ == "__main__":
    main()
