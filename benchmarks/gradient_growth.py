"""Where the sensitivities of a whole run grow, stage by stage (issue: gradients that
stay meaningful over a whole run).

    python benchmarks/gradient_growth.py [--quick] [--only growth|nu|horizon [--nx N]]
        [--scene tgv|tg-transport] [--rows LABEL] [--add-smooth]

``growth``: Benettin's method on ``tgv`` nx = 50 over 1000 steps (t = 2.5 at the
scene's default step) and on
``tg-transport`` nx = 50 over 400 steps: a random tangent of the fluid particles'
positions and velocities (norm ``sqrt(sum (dx/dx0)^2 + (dv/U)^2 + (dPhi/dx0)^2)``, the
last where the scene has Φ) is pushed through
every step by forward-mode differentiation (``jax.jvp``) and renormalised; the log of
its growth per step, summed, gives the finite-time Lyapunov exponent
``lambda = (1/t) sum log g_n``.  Each stage in turn is frozen
(:func:`isph_jax.stages.chain.freeze`: its Jacobian in the state replaced by the
identity), and so are two parts inside a stage that are not stages of their own:
``V_max`` in Xu's alpha (4.2) and the Φ limiter of (5.3) (both by ``stop_gradient``,
patched in this script only).  The derivative surrogates of
``scene_function(smooth=...)`` (:mod:`isph_jax.surrogate`: the soft maximum for
``V_max``, the soft clip for the limiter, width 0.05) are variants too.  Same seed of
the tangent for every variant.

``nu``: forward-mode d KE(step n) / d nu for every step of the whole ``tgv`` nx = 50 run
(one ``jax.jvp`` of the run gives the whole curve), per frozen variant, beside the
smooth decay's ``-16 pi^2 t KE``.

``horizon``: d KE(t = 1) / d nu of the whole tgv run (nx = 50, or ``--nx``) per gradient
mode (exact, and with links frozen, ``scene_function(frozen=...)``), against central
differences of the whole run with large steps, over an ensemble of starts.

Every ``tgv`` run takes the scene's defaults (README "The tgv defaults": a 1e-6 dx
displaced start, the (4.3) corrections, an advective bound of 0.125 h / U); the
horizon's "exact lattice" start is ``perturb=0`` with those settings.

``--scene S`` (growth) re-runs only that scene's rows.  ``--rows LABEL`` re-runs only
the growth variants whose label contains LABEL (merged into the JSON);
``--add-smooth`` adds the smoothed-V_max mode to the horizon starts
already in the JSON.

Writes benchmarks/results/gradient_growth.{json,png}.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from common import RESULTS, write_json  # noqa: E402

jax.config.update("jax_enable_x64", True)
from isph_jax.metrics import kinetic_energy  # noqa: E402
import isph_jax.stages.shifting as shifting  # noqa: E402
from isph_jax.api import build_scene, resolve_case  # noqa: E402
from isph_jax import scene_function  # noqa: E402
from isph_jax.differentiable import freeze_links, with_smoothing  # noqa: E402
from isph_jax.setup import build  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

NU = "phases.0.mu"
SMOOTH_WIDTH = 0.05  # scene_function's default smooth_width


@contextlib.contextmanager
def frozen_part(part):
    """Stop the gradient of a part inside a stage while the run is traced."""
    if part is None:
        yield
        return
    name = {"vmax": "_v_max", "limiter": "_limit"}[part]
    orig = getattr(shifting, name)
    if part == "vmax":  # V_max a constant of the differentiation
        setattr(shifting, name, lambda s, soft=0.0: jax.lax.stop_gradient(orig(s, soft)))
    else:  # the clip's correction a constant: identity derivative through the limiter
        setattr(shifting, name, lambda f, lo, hi, soft=0.0:
                f + jax.lax.stop_gradient(orig(f, lo, hi, soft) - f))
    try:
        yield
    finally:
        setattr(shifting, name, orig)


def _prepared(scene, nx, capacity=1.5, smooth=(), **kw):
    case, config = resolve_case(scene, {"nx": nx, **kw})
    setup = build(with_smoothing(case, smooth, width=SMOOTH_WIDTH), config=config)
    state = setup.state
    if state.nbrs is not None:
        extra = int((capacity - 1.0) * state.nbrs.max_occupancy) + 1
        state = state.replace(nbrs=setup.neighbors.allocate(state.x, extra_capacity=extra))
    return setup, state


def _is_float(a):
    return jnp.issubdtype(jnp.asarray(a).dtype, jnp.inexact)


def tangent_growth(scene, *, nx, n_steps, frozen=(), part=None, smooth=(), seed=0, **kw):
    """log growth per step of a random (x, v) tangent; renormalised every step;
    ``smooth``: the derivative surrogates of ``scene_function(smooth=...)``."""
    setup, state = _prepared(scene, nx, smooth=smooth, **kw)
    step = freeze_links(setup.chain, frozen) if frozen else setup.chain
    sc0 = (state, step.init(state))
    leaves, tdef = jax.tree_util.tree_flatten(sc0)
    isf = [_is_float(a) for a in leaves]
    fl0 = [a for a, f in zip(leaves, isf) if f]
    ot0 = [a for a, f in zip(leaves, isf) if not f]

    def merge(fl, ot):
        fi, oi = iter(fl), iter(ot)
        return jax.tree_util.tree_unflatten(tdef, [next(fi) if f else next(oi) for f in isf])

    def split(tree):
        lv = jax.tree_util.tree_leaves(tree)
        return ([a for a, f in zip(lv, isf) if f], [a for a, f in zip(lv, isf) if not f])

    fluid = np.asarray(state.fluid)
    u_ref = float(setup.u_ref)
    # the tangent: random in the fluid's x and v, zero elsewhere
    rng = np.random.default_rng(seed)
    tan0 = [jnp.zeros_like(a) for a in fl0]
    ix = next(k for k, a in enumerate(fl0) if a is state.x)
    iv = next(k for k, a in enumerate(fl0) if a is state.v)
    tan0[ix] = jnp.asarray(rng.standard_normal(state.x.shape) * fluid[:, None] * setup.dx)
    tan0[iv] = jnp.asarray(rng.standard_normal(state.v.shape) * fluid[:, None] * u_ref)

    iphi = None if state.phi is None else next(k for k, a in enumerate(fl0)
                                                if a is state.phi)

    def norm(t):  # positions in dx, velocities in U, Φ (where there is one) in dx
        sq = (jnp.sum((t[ix] / setup.dx) ** 2 * fluid[:, None])
              + jnp.sum((t[iv] / u_ref) ** 2 * fluid[:, None]))
        if iphi is not None:
            sq = sq + jnp.sum((t[iphi] / setup.dx) ** 2 * fluid)
        return jnp.sqrt(sq)

    tan0 = [a / norm(tan0) for a in tan0]

    def body(carry, _):
        fl, ot, tan = carry

        def f(fl_):
            s, c = step.apply(*merge(fl_, ot))
            out_f, out_o = split((s, c))
            return out_f, out_o

        out_f, tan_out, out_o = jax.jvp(f, (fl,), (tan,), has_aux=True)
        g = norm(tan_out)
        return (out_f, out_o, [a / g for a in tan_out]), jnp.log(g)

    with frozen_part(part):
        run = jax.jit(lambda fl, ot, tan: jax.lax.scan(body, (fl, ot, tan), None,
                                                        length=n_steps))
        t0 = time.perf_counter()
        (fl, ot, _), logg = run(fl0, ot0, tan0)
        logg = np.asarray(logg)
        wall = time.perf_counter() - t0
    final = merge(fl, ot)[0]
    overflow = bool(final.nbrs.did_buffer_overflow) if final.nbrs is not None else False
    return {"log_growth": logg.tolist(), "dt": setup.dt, "wall_s": wall,
            "neighbor_overflow": overflow,
            "ftle": float(np.sum(logg) / (n_steps * setup.dt)),
            "total_log10_growth": float(np.sum(logg) / np.log(10))}



def nu_sensitivity(*, nx, frozen=(), part=None, n_steps=None):
    """dKE(step n)/dnu for every step n of a whole tgv run, by one forward-mode pass."""
    fn, th = scene_function("tgv", wrt=(NU,), nx=nx, n_steps=n_steps, frozen=frozen,
                            observe=lambda s: {"ke": kinetic_energy(s)})
    with frozen_part(part):
        run = jax.jit(lambda nu: fn({NU: nu})[1]["ke"])
        t0 = time.perf_counter()
        ke, dke = jax.jvp(run, (th[NU],), (1.0,))
        dke = np.asarray(dke)
        wall = time.perf_counter() - t0
    return {"nu": float(th[NU]), "ke": np.asarray(ke).tolist(), "dke_dnu": dke.tolist(),
            "wall_s": wall}


TGV_VARIANTS = (  # (label, frozen links, frozen part[, smoothed parts])
    ("nothing frozen", (), None),
    ("advection (update_positions)", ("update_positions",), None),
    ("viscosity (viscous)", ("viscous",), None),
    ("projection (project)", ("project",), None),
    ("shifting (shift)", ("shift",), None),
    ("neighbour refresh (neighbors)", ("neighbors",), None),
    ("V_max in Xu's alpha", (), "vmax"),
    ("shift and neighbours", ("shift", "neighbors"), None),
    ("smoothed: V_max (soft max)", (), None, ("v_max",)),
)
TRANSPORT_VARIANTS = (
    ("nothing frozen", (), None),
    ("advection (advect)", ("advect",), None),
    ("shifting (shift)", ("shift",), None),
    ("neighbour refresh (neighbors)", ("neighbors",), None),
    ("Phi correction (correct_phi)", ("correct_phi",), None),
    ("V_max in Xu's alpha", (), "vmax"),
    ("the Phi limiter", (), "limiter"),
    ("smoothed: V_max (soft max)", (), None, ("v_max",)),
    ("smoothed: the Phi limiter (soft clip)", (), None, ("limiter",)),
    ("smoothed: V_max and the limiter", (), None, ("v_max", "limiter")),
)


def growth(quick, rows_like=None, earlier=None, scenes=("tgv", "tg-transport")):
    """Every variant's tangent growth; ``rows_like``: only the variants whose label
    contains it, merged (by label) into the ``earlier`` result; ``scenes``: the scenes
    to run (the others' rows are kept from ``earlier``)."""
    nx, n_tgv, n_tr = (20, 100, 60) if quick else (50, 1000, 400)
    out = {}
    for scene, variants, n in (("tgv", TGV_VARIANTS, n_tgv),
                               ("tg-transport", TRANSPORT_VARIANTS, n_tr)):
        if scene not in scenes:
            if scene in (earlier or {}):
                out[scene] = earlier[scene]
            continue
        old = {r["variant"]: r for r in (earlier or {}).get(scene, {}).get("rows", [])}
        rows = []
        for label, frozen, part, *smooth in variants:
            smooth = tuple(smooth[0]) if smooth else ()
            if rows_like is not None and rows_like not in label:
                if label in old:
                    rows.append(old[label])
                continue
            r = tangent_growth(scene, nx=nx, n_steps=n, frozen=frozen, part=part, smooth=smooth)
            rows.append({"variant": label, "frozen": list(frozen), "part": part,
                         "smooth": list(smooth), **r})
            print(scene, label, f"FTLE {r['ftle']:.3g}, growth 1e{r['total_log10_growth']:.1f}"
                  f" in {n} steps, {r['wall_s']:.1f} s", flush=True)
        out[scene] = {"nx": nx, "n_steps": n, "rows": rows}
    return out


NU_VARIANTS = (("nothing frozen", (), None), ("shifting (shift)", ("shift",), None),
               ("shift and neighbours", ("shift", "neighbors"), None))


def nu_curves(quick):
    nx = 20 if quick else 50
    rows = []
    for label, frozen, part in NU_VARIANTS:
        r = nu_sensitivity(nx=nx, frozen=frozen, part=part, n_steps=100 if quick else None)
        rows.append({"variant": label, "frozen": list(frozen), "part": part, **r})
        print("nu", label, f"dKE/dnu at the end {r['dke_dnu'][-1]:.4g} ({r['wall_s']:.1f} s)",
              flush=True)
    return {"nx": nx, "rows": rows}


HORIZON_MODES = (("exact (default)", ()), ("shift frozen", ("shift",)),
                 ("neighbours frozen", ("neighbors",)))  # (shift and neighbours: as neighbours)
SMOOTH_MODES = (("V_max smoothed", (), ("v_max",)),)  # (label, frozen, smooth)


def mode_derivative(nx, start, frozen=(), smooth=()):
    """Forward-mode d KE(t = 1) / d nu of the whole tgv run in one gradient mode, and
    its wall time."""
    f2, th = scene_function("tgv", wrt=(NU,), nx=nx, frozen=frozen, smooth=smooth,
                            **start)
    run = jax.jit(lambda nu: kinetic_energy(f2({NU: nu})[0]))
    t0 = time.perf_counter()
    _, g = jax.jvp(run, (th[NU],), (1.0,))
    return float(g), time.perf_counter() - t0


def add_modes(result, modes=SMOOTH_MODES):
    """The gradient ``modes`` added to every start of a committed horizon ``result``
    (its differences and other modes kept), with the statistics recomputed."""
    for row in result["members"]:
        for label, frozen, smooth in modes:
            g, wall = mode_derivative(result["nx"], row["start"], frozen, smooth)
            row["modes"][label] = g
            row.setdefault("jvp_s", {})[label] = wall
            print("horizon", row["start"], label, g, f"({wall:.0f} s)", flush=True)
    result["stats"] = _horizon_stats(result["members"])
    return result


def horizon(quick, nx=None, members=None, deltas=(0.05, 0.1, 0.2), lattice=True,
            modes=HORIZON_MODES, seeds=None, earlier=()):
    """d KE(t = 1) / d nu over the whole tgv run: forward mode per gradient mode, against
    central differences of the whole run (relative steps ``deltas``, large enough to
    average out the particle-scale chaos), each over an ensemble of starts (the exact
    lattice and lattices displaced by 1e-6 dx, seeds 0..), and against the smooth decay's
    ``-16 pi^2 t KE``.  ``seeds``: the displaced starts to run (default ``0 ..
    members - 1``); ``earlier``: rows of an earlier run to pool with these."""
    nx = nx or (20 if quick else 50)
    members = (2 if quick else 3) if members is None else members
    seeds = range(members) if seeds is None else seeds
    starts = [{"perturb": 0.0}] * lattice + [{"perturb": 1e-6, "seed": k} for k in seeds]
    rows = [r for r in earlier if r["start"] not in starts]
    for start in starts:
        fn, th = scene_function("tgv", wrt=(NU,), nx=nx, **start)
        final_ke = jax.jit(lambda nu: kinetic_energy(fn({NU: nu})[0]))
        nu0 = float(th[NU])
        row = {"start": start, "nu": nu0, "modes": {}, "fd": {}}
        row["ke"] = float(final_ke(nu0))
        for d in deltas:
            row["fd"][str(d)] = float((final_ke(nu0 * (1 + d)) - final_ke(nu0 * (1 - d)))
                                      / (2 * d * nu0))
        for label, frozen in modes:
            row["modes"][label], wall = mode_derivative(nx, start, frozen)
            row.setdefault("jvp_s", {})[label] = wall
        setup, _ = build_scene("tgv", nx=nx, **start)
        row["t"] = setup.n_steps * setup.dt
        row["smooth"] = -16 * np.pi**2 * row["t"] * row["ke"]
        rows.append(row)
        print("horizon", json.dumps({k: row[k] for k in ("start", "ke", "fd", "modes",
                                                         "smooth")}), flush=True)
    return {"nx": nx, "members": rows, "stats": _horizon_stats(rows)}


def _horizon_stats(rows) -> dict:
    """Mean, spread (sample std) and range of each estimate over the starts that have it."""
    keys = ([f"fd {d}" for d in sorted({d for r in rows for d in r["fd"]})]
            + sorted({m for r in rows for m in r["modes"]}) + ["smooth decay"])
    stats = {}
    for key in keys:
        v = np.array([r["smooth"] if key == "smooth decay" else
                      r["fd"].get(key[3:]) if key.startswith("fd ") else r["modes"].get(key)
                      for r in rows], dtype=float)
        v = v[np.isfinite(v)]
        stats[key] = {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else 0.0,
                      "min": float(v.min()), "max": float(v.max()), "starts": int(v.size)}
    return stats


def figure(res, path):
    panels = [k for k in ("tgv", "tg-transport") if k in res.get("growth", {})]
    has_nu = "nu" in res
    fig, axes = plt.subplots(1, len(panels) + has_nu, figsize=(5.2 * (len(panels) + has_nu), 4.2))
    axes = np.atleast_1d(axes)
    for ax, scene in zip(axes, panels):
        g = res["growth"][scene]
        for row in g["rows"]:
            ax.plot(np.cumsum(row["log_growth"]) / np.log(10), label=row["variant"], lw=1.2)
        ax.set_xlabel("step")
        ax.set_ylabel("log10 |tangent| / |tangent at start|")
        ax.set_title(f"{scene} nx={g['nx']}: growth of an (x, v) tangent")
        ax.legend(fontsize=7)
    if has_nu:
        ax = axes[-1]
        nu = res["nu"]
        for row in nu["rows"]:
            ax.semilogy(np.abs(row["dke_dnu"]), label=row["variant"], lw=1.2)
        r0 = nu["rows"][0]
        dt = res["nu"].get("dt", 1e-3)
        t = dt * np.arange(1, len(r0["ke"]) + 1)
        ax.semilogy(16 * np.pi**2 * t * np.asarray(r0["ke"]), "k--", label="16 pi^2 t KE")
        ax.set_xlabel("step")
        ax.set_ylabel("|d KE(step) / d nu|")
        ax.set_title(f"tgv nx={nu['nx']}: forward-mode sensitivity")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", choices=("growth", "nu", "horizon"))
    ap.add_argument("--nx", type=int, help="horizon: the resolution (default 50)")
    ap.add_argument("--add-smooth", action="store_true",
                    help="horizon: add the smoothed-V_max mode to the starts in the JSON")
    ap.add_argument("--scene", choices=("tgv", "tg-transport"),
                    help="growth: only this scene's rows (the other's kept from the JSON)")
    ap.add_argument("--rows", help="growth: only the variants whose label contains this, "
                    "merged into the rows already in the JSON (e.g. 'smoothed')")
    ap.add_argument("--reduced", action="store_true",
                    help="horizon: one displaced start, the 0.2 step, the exact and the "
                         "frozen-neighbours modes (for nx = 100)")
    ap.add_argument("--seeds", type=int, nargs="+",
                    help="horizon --reduced: these displaced starts, frozen-neighbours mode "
                         "and the difference only, pooled with the starts already in the JSON")
    a = ap.parse_args(argv)
    name = "gradient_growth_quick.json" if a.quick else "gradient_growth.json"
    path = os.path.join(RESULTS, name)
    res = {}
    if a.only is not None and os.path.exists(path):
        with open(path) as f:
            res = {k: v for k, v in json.load(f).items() if k != "provenance"}
    done = []
    if a.only in (None, "growth"):
        res["growth"] = growth(a.quick, a.rows, res.get("growth"),
                               scenes=(a.scene,) if a.scene else ("tgv", "tg-transport"))
        done.append("growth")
    if a.only in (None, "nu"):
        res["nu"] = nu_curves(a.quick)
        setup, _ = build_scene("tgv", nx=res["nu"]["nx"])
        res["nu"]["dt"] = setup.dt
        done.append("nu")
    if a.only in (None, "horizon"):
        key = f"horizon_nx{a.nx or (20 if a.quick else 50)}"
        if a.add_smooth:
            res[key] = add_modes(res[key])
        else:
            kw = dict(members=1, deltas=(0.2,), lattice=False,
                      modes=(HORIZON_MODES[0], HORIZON_MODES[2])) if a.reduced else {}
            if a.reduced and a.seeds:
                kw.update(seeds=a.seeds, modes=(HORIZON_MODES[2],),
                          earlier=res.get(key, {}).get("members", ()))
            res[key] = horizon(a.quick, a.nx, **kw)
        done.append(key)
    # merged into the file as it is now: runs of different parts may go side by side
    if a.only is not None and os.path.exists(path):
        with open(path) as f:
            res = {**{k: v for k, v in json.load(f).items() if k != "provenance"},
                   **{k: res[k] for k in done}}
    write_json(name, res)
    figure(res, path.replace(".json", ".png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
