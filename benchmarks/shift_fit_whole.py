"""Xu's shifting constant C over a whole tg-transport reversal, by optax through a
differentiable run per gradient mode, beside a brute-force sweep of C.

    python benchmarks/shift_fit_whole.py [--quick] [--nx N] [--mode MODE]
                                         [--part grid|fit|both]

The objective and the modes: :func:`shift_full`.  ``--part grid|fit`` runs the sweep or
the fit alone (two processes merge into one file); each ``--nx`` and ``--mode`` is its
own entry of the file.

Writes ``shift_fit_whole.json/.png``.
"""
from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from common import cli, pyplot, read_json, save_figure, write_json

jax.config.update("jax_enable_x64", True)
from isph_jax import build_scene, compilation, scene_function
from isph_jax.differentiable import (Forward, Reverse, fit, smoothed_heaviside,
                                     smoothed_phase_volume)
from isph_jax.operators import interpolate, pair_geometry

plt = pyplot()

C = "solver.shifting.c"  # Xu's C
C_START = 0.01  # the paper's lower bound


SHIFT_MODES = {"window 10": dict(adjoint=Reverse(window=10)),
               "window 50": dict(adjoint=Reverse(window=50)),
               "shift frozen": dict(frozen=("shift",)),
               "window 10 smoothed": dict(adjoint=Reverse(window=10), smooth=("v_max", "limiter"))}


def shift_full(quick: bool, mode: str = "window 10", nx: int = 100, grid_modes=None,
               part: str = "both") -> dict:
    """Xu's C over a whole tg-transport reversal (nx = 100 or ``--nx``, 400 + 400
    steps), on
    ``J(C) = (V_s(T)/V_s(0) - 1)^2 + (M_s(T)/V_s(0))^2 + <mean_i (n_i/n_0 - 1)^2>``: the
    smoothed volume error and the smoothed misclassified area ``M_s = sum_i V_i
    (H_eps(-Phi_i) - H_eps(-Phi_exact(x_i)))^2`` (eps = dx) at the end, when the disc is
    back where it started, plus the uniformity penalty averaged over every step (without
    it C -> 0 would be optimal: an unshifted run returns to its lattice exactly).

    A brute-force sweep of C over the same objective, with the local derivative
    ``d log J / d log C`` of each gradient mode in ``grid_modes`` at every grid point
    (forward mode, one ``jax.jvp`` for the value and the derivative; by default both
    modes up to nx = 50, ``mode`` alone above).  Then Adam on
    ``log J`` (scale-free: J spans three decades over the sweep) over ``log C`` from
    C = 0.01 with the gradient ``mode``:

    * ``"window 10"``: the exact derivative, its sensitivities restarted every 10 steps
      (``scene_function(adjoint=Reverse(window=10))``): each step's uniformity is differentiated
      through the 10 steps before it, the end state's terms through the last 10;
    * ``"window 50"``: the same with 50-step windows;
    * ``"shift frozen"``: every step differentiated, the shift's response to the
      positions frozen (``frozen=("shift",)``);
    * ``"window 10 smoothed"``: ``"window 10"`` with the derivative surrogates of V_max
      and the Φ limiter (``smooth=("v_max", "limiter")``).

    The whole-run exact derivative grows 1e19 over these 800 steps
    (``gradient_growth.py``) and is not a mode here.  ``part``: ``"grid"``, ``"fit"``
    or ``"both"`` (the first two can run in two processes; :func:`main` merges them)."""
    nx, steps, iters = (20, 40, 6) if quick else (nx, 400, 15)
    if grid_modes is None:
        grid_modes = ("window 10", "shift frozen") if nx <= 50 and mode == "window 10" else (mode,)
    grid = (0.01, 0.04, 0.16) if quick else (0.005, 0.01, 0.02, 0.04, 0.08, 0.12, 0.16, 0.2,
                                            0.25, 0.32)
    kw = dict(nx=nx, steps=steps, dt=0.5 / steps)
    setup, _ = build_scene("tg-transport", **kw)
    dx, kernel, region = setup.dx, setup.kernel, setup.case.phases[1].region
    w0, n0 = float(kernel.w(0.0)), kernel.lattice_sum(dx)
    v0 = float(smoothed_phase_volume(setup.state, eps=dx))

    def observe(s):
        p = pair_geometry(s.x, s.nbrs.idx, domain=setup.domain, kernel=kernel)
        n = interpolate(jnp.ones_like(s.volume), p, volume=s.volume, w0=w0)
        return {"unif": jnp.mean(jnp.where(s.fluid, (n / n0 - 1.0) ** 2, 0.0))
                        * s.fluid.size / jnp.sum(s.fluid)}

    # overflow is checked at every grid point and at the optimum (has_aux below)
    fns = {m: scene_function("tg-transport", wrt=(C,), n_steps=2 * steps, observe=observe,
                             **SHIFT_MODES[m], **kw)[0] for m in {mode, *grid_modes}}

    def terms(fn, log_c):
        s, h = fn({C: jnp.exp(log_c)})
        exact = smoothed_heaviside(-region(s.x), dx)
        mis = jnp.sum(jnp.where(s.fluid, s.volume * (smoothed_heaviside(-s.phi, dx) - exact) ** 2,
                                0.0))
        t = jnp.stack([(smoothed_phase_volume(s, eps=dx) / v0 - 1.0) ** 2, (mis / v0) ** 2,
                       jnp.mean(h["unif"])])
        return t, s.nbrs.did_buffer_overflow

    # log C -> (terms, d terms / d log C, overflow), compiled once per mode
    jvp = {m: compilation.jit(lambda lc, fn=fn: jax.jvp(lambda x: terms(fn, x), (lc,),
                                                         (jnp.ones_like(lc),), has_aux=True))
           for m, fn in fns.items()}

    out = {"scene": "tg-transport", "nx": nx, "steps": 2 * steps, "dt": kw["dt"],
           "objective": "(V_s(T)/V_s(0)-1)^2 + (M_s(T)/V_s(0))^2 + mean over steps of "
                        "mean_i (n_i/n_0-1)^2, T the end of the reversal",
           "mode_settings": {m: {k: list(v) if isinstance(v, tuple) else repr(v)
                                 for k, v in SHIFT_MODES[m].items()} for m in SHIFT_MODES}}
    if part in ("grid", "both"):
        t0 = time.perf_counter()
        scan = []
        for c in grid:
            row = {"C": float(c)}
            for m in grid_modes:
                tv, dt, ovf = jvp[m](jnp.log(c))
                row.update(volume_term=float(tv[0]), misclassified_term=float(tv[1]),
                           uniformity_term=float(tv[2]), J=float(jnp.sum(tv)))
                row[f"dlogJ_dlogC {m}"] = float(jnp.sum(dt) / jnp.sum(tv))
                row["overflow"] = bool(ovf) or row.get("overflow", False)
            scan.append(row)
            print("shift-full grid", row, flush=True)
        grid_s = time.perf_counter() - t0
        # the grid's own slope of log J at each inner point (central secant in log C)
        lc, lj = np.log([p["C"] for p in scan]), np.log([p["J"] for p in scan])
        for i in range(1, len(scan) - 1):
            scan[i]["dlogJ_dlogC grid secant"] = float((lj[i + 1] - lj[i - 1]) / (lc[i + 1] - lc[i - 1]))
        out.update(grid=scan, grid_s=grid_s, grid_best=min(scan, key=lambda p: p["J"]))
    if part == "grid":
        return out

    def loss(th):
        return jnp.log(jnp.sum(terms(fns[mode], th["log_c"])[0]))

    t0 = time.perf_counter()
    # clip: the exact derivative explodes where the shift itself goes unstable (C >= 0.25
    # at nx = 50, measured); one such step must not throw the iterate out of range
    opt = optax.chain(optax.clip(1.0), optax.adam(optax.cosine_decay_schedule(0.4, iters), b1=0.5))
    th, hist = fit(loss, {"log_c": jnp.log(C_START)}, adjoint=Forward(), optimizer=opt,
                   steps=iters,
                   callback=lambda k, t, v: print("shift-full fit", k,
                                                  float(np.exp(t["log_c"])), float(np.exp(v)),
                                                  flush=True))
    c_fit = float(np.exp(th["log_c"]))
    tv, _, ovf = jvp[mode](jnp.log(c_fit))
    out.update(gradient_mode=mode, C_start=C_START, C_optimum=c_fit, J_optimum=float(jnp.sum(tv)),
               terms_optimum={"volume": float(tv[0]), "misclassified": float(tv[1]),
                              "uniformity": float(tv[2])},
               overflow_at_optimum=bool(ovf), loss=[float(np.exp(v)) for v in hist["loss"]],
               C_path=[float(np.exp(t["log_c"])) for t in hist["theta"]],
               fit_s=time.perf_counter() - t0,
               optimizer="clip(1) then adam(cosine decay from 0.4, b1 = 0.5) on log J over "
                         "log C, forward mode")
    return out


def figure(res: dict, out_dir: str) -> str:
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    for r in res.values():  # either part may be missing while the other runs
        if not isinstance(r, dict) or "nx" not in r:
            continue
        if "C_path" in r:
            ax[0].semilogy(r["C_path"], "o-", ms=3, label=f"nx={r['nx']}: C ({r['gradient_mode']})")
        g = r.get("grid", [])
        line, = ax[1].loglog([p["C"] for p in g], [p["J"] for p in g], ".-",
                             label=f"nx={r['nx']}: J (grid)" if g else None)
        if "C_path" in r:
            ax[1].plot(r["C_path"], r["loss"], "x:", color=line.get_color(), ms=4, lw=0.8,
                       label=f"nx={r['nx']}: Adam path ({r['gradient_mode']})")
            ax[1].plot([r["C_optimum"]], [r["J_optimum"]], "*", color=line.get_color(), ms=12)
    ax[0].set(xlabel="Adam iteration", ylabel="C",
              title="tg-transport, whole reversal: Xu's C per Adam iteration")
    ax[0].legend(fontsize=8)
    ax[1].set(xlabel="C", ylabel="J", title="whole-reversal objective against C")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, out_dir, "shift_fit_whole.png", dpi=110)


def _whole(a):
    key = ("shift_c_full" + ("" if a.nx == 100 else f"_nx{a.nx}")
           + ("" if a.mode == "window 10" else "_" + a.mode.replace(" ", "_")))
    r = shift_full(a.quick, nx=a.nx, part=a.part, mode=a.mode)
    print("shift_c_full:", {k: r[k] for k in ("C_optimum", "J_optimum", "grid_best") if k in r})
    old = read_json("shift_fit_whole.json", a.out) or {}
    if a.part != "both" and key in old:  # the other part of the same study
        r = {**old[key], **r}
    res = {**{k: v for k, v in old.items() if k != "provenance"}, key: r}
    return write_json("shift_fit_whole.json", res, a.out), figure(res, a.out)


def _options(ap):
    ap.add_argument("--nx", type=int, default=100, help="the resolution")
    ap.add_argument("--mode", choices=tuple(SHIFT_MODES), default="window 10",
                    help="the gradient mode of the fit")
    ap.add_argument("--part", choices=("grid", "fit", "both"), default="both",
                    help="the sweep, the Adam fit or both (two processes merge)")


def main(argv=None):
    return cli(__doc__, {"whole": _whole}, argv, options=_options)


if __name__ == "__main__":
    main()
