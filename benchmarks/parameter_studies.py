"""Gradient-based parameter studies with optax (issue: differentiable runs).

    python benchmarks/parameter_studies.py [--quick] [--only viscosity|shift_c]

(a) viscosity: recover nu of a ``tgv`` run from its kinetic-energy history.  The target
    history comes from a run at nu = 0.01 (Re = 100); the fit starts at 2x that and
    minimises ``mean_t (KE(t; nu) / KE_target(t) - 1)^2`` over log(nu) with Adam.
(b) shift_c: tune Xu's C on ``tg-transport`` (with Φ correction) at the reversal time
    (maximum deformation, where shifting matters; at the end of the reversal an
    unshifted run is back on its lattice).  Objective, both terms dimensionless:
    ``J(C) = <(V_s(t) / V_s(0) - 1)^2 + mean_i (n_i / n_0 - 1)^2>`` (``<>``: mean over the
    last 10 steps before the reversal time, through which alone it is differentiated:
    ``Reverse(window=...)``) with ``V_s`` the smoothed
    phase-1 volume (``H_eps(-Phi)``, eps = dx) and ``n_i = sum_j V_j W_ij`` the particle
    number density (uniformity penalty: clumping without enough shifting, disorder with
    too much).  Adam over log(C) from C = 0.01; a grid scan of J, with the
    local gradient at each grid point, is drawn beside the path (the JSON records where
    its sign follows the grid's trend).

Writes benchmarks/results/parameter_studies.json and parameter_studies.png.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from common import RESULTS, write_json  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

jax.config.update("jax_enable_x64", True)
from isph_jax.metrics import kinetic_energy  # noqa: E402
from isph_jax import build_scene, compilation  # noqa: E402
from isph_jax import scene_function  # noqa: E402
from isph_jax.differentiable import (Forward, Reverse, fit, neighbor_overflow,  # noqa: E402
                                     smoothed_heaviside, smoothed_phase_volume)
from isph_jax.operators import interpolate, pair_geometry  # noqa: E402


NU = "phases.0.mu"  # the tgv's viscosity (rho = 1: mu = nu)
C = "solver.shifting.c"  # Xu's C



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


def viscosity_full(quick: bool, modes=(("neighbours frozen", ("neighbors",)),)) -> dict:
    """(c) nu from the KE history of a whole tgv run to t = 1 (nx = 50, 400 steps of dt =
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


SHIFT_MODES = {"window 10": dict(adjoint=Reverse(window=10)),
               "window 50": dict(adjoint=Reverse(window=50)),
               "shift frozen": dict(frozen=("shift",)),
               "window 10 smoothed": dict(adjoint=Reverse(window=10), smooth=("v_max", "limiter"))}


def shift_full(quick: bool, mode: str = "window 10", nx: int = 100, grid_modes=None,
               part: str = "both") -> dict:
    """(d) Xu's C over a whole tg-transport reversal (nx = 100 or ``--nx``, 400 + 400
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


def figure(res: dict, path: str) -> str:
    full = "viscosity_full" in res or "shift_c_full" in res
    fig, axes = plt.subplots(2 if full else 1, 3, figsize=(15, 8.4 if full else 4.2))
    ax = axes[0] if full else axes
    if full:
        _figure_full(res, axes[1])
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
    if "shift_c" in res:
        r = res["shift_c"]
        ax[1].semilogy(r["loss"], "o-", ms=3)
        ax[1].set(xlabel="Adam iteration", ylabel="J",
                  title=f"(b) tg-transport nx={r['nx']}: C -> {r['C_optimum']:.3g}")
        _grid_panel(ax[2], r, ("volume", "uniformity"), "Adam path",
                    "(b) objective against C")
        ax[2].axvspan(*r["paper_range"], color="0.9", label="paper's range")
        ax[2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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


def _figure_full(res: dict, ax) -> None:
    if "viscosity_full" in res:
        r = res["viscosity_full"]
        for label, m in r["modes"].items():
            ax[0].semilogy(m["loss"], "o-", ms=3, label=f"loss, {label}")
        ax[0].set(xlabel="Adam iteration", ylabel="loss",
                  title=f"(c) tgv nx={r['nx']}, whole run to t={r['t_end']:g} ({r['n_steps']} steps)")
        ax2 = ax[0].twinx()
        for label, m in r["modes"].items():
            ax2.plot(m["nu_path"], "r-", lw=1)
        ax2.axhline(r["nu_true"], color="r", ls=":")
        ax2.set_ylabel("nu", color="r")
        ax[0].legend(fontsize=8)
    keys = [k for k in res if k.startswith("shift_c_full")]
    for k in keys:  # either part may be missing while the other runs
        r = res[k]
        if "C_path" in r:
            ax[1].semilogy(r["C_path"], "o-", ms=3, label=f"nx={r['nx']}: C ({r['gradient_mode']})")
        g = r.get("grid", [])
        line, = ax[2].loglog([p["C"] for p in g], [p["J"] for p in g], ".-",
                             label=f"nx={r['nx']}: J (grid)" if g else None)
        if "C_path" in r:
            ax[2].plot(r["C_path"], r["loss"], "x:", color=line.get_color(), ms=4, lw=0.8,
                       label=f"nx={r['nx']}: Adam path ({r['gradient_mode']})")
            ax[2].plot([r["C_optimum"]], [r["J_optimum"]], "*", color=line.get_color(), ms=12)
    if keys:
        ax[1].set(xlabel="Adam iteration", ylabel="C",
                  title="(d) tg-transport, whole reversal: Xu's C per Adam iteration")
        ax[1].legend(fontsize=8)
        ax[2].set(xlabel="C", ylabel="J", title="(d) whole-reversal objective against C")
        ax[2].legend(fontsize=8)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", choices=("viscosity", "shift_c", "viscosity_full", "shift_c_full"))
    ap.add_argument("--out", default=RESULTS)
    ap.add_argument("--nx", type=int, default=100, help="shift_c_full: the resolution")
    ap.add_argument("--mode", choices=tuple(SHIFT_MODES), default="window 10",
                    help="shift_c_full: the gradient mode of the fit")
    ap.add_argument("--part", choices=("grid", "fit", "both"), default="both",
                    help="shift_c_full: the sweep, the Adam fit or both (two processes merge)")
    a = ap.parse_args(argv)
    res = {}
    if a.only in (None, "viscosity"):
        res["viscosity"] = viscosity_study(a.quick)
        r = res["viscosity"]
        print(f"viscosity: {r['nu_start']} -> {r['nu_recovered']:.6g} (true {r['nu_true']}), "
              f"loss {r['loss'][0]:.3g} -> {r['loss'][-1]:.3g}, {r['wall_s']:.0f} s")
    if a.only in (None, "shift_c"):
        res["shift_c"] = shift_study(a.quick)
        r = res["shift_c"]
        print(f"shift_c: {r['C_start']} -> {r['C_optimum']:.4g}, J {r['loss'][0]:.3g} -> {r['J_optimum']:.3g}, "
              f"{r['wall_s']:.0f} s")
    if a.only in (None, "viscosity_full"):
        res["viscosity_full"] = viscosity_full(a.quick)
    merge = None
    if a.only in (None, "shift_c_full"):
        merge = ("shift_c_full" + ("" if a.nx == 100 else f"_nx{a.nx}")
                 + ("" if a.mode == "window 10" else "_" + a.mode.replace(" ", "_")))
        res[merge] = r = shift_full(a.quick, nx=a.nx, part=a.part, mode=a.mode)
        print("shift_c_full:", {k: r[k] for k in ("C_optimum", "J_optimum", "grid_best") if k in r})
    os.makedirs(a.out, exist_ok=True)
    path = os.path.join(a.out, "parameter_studies.json")
    if a.only is not None and os.path.exists(path):  # one study re-run: keep the others
        with open(path) as f:
            old = json.load(f)
        if a.part != "both" and merge in old:  # the other part of the same study
            res[merge] = {**old[merge], **res[merge]}
        res = {**{k: v for k, v in old.items() if k != "provenance"}, **res}
    return [write_json("parameter_studies.json", res, out_dir=a.out),
            figure(res, os.path.join(a.out, "parameter_studies.png"))]


if __name__ == "__main__":
    main()
