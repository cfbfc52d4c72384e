"""Where the sensitivities of a whole run grow, stage by stage.

    python benchmarks/gradient_growth.py [--quick] [--scene tgv|tg-transport] [--rows LABEL]

Benettin's method on ``tgv`` nx = 50 over 1000 steps (t = 2.5 at the scene's default
step) and on ``tg-transport`` nx = 50 over 400 steps: a random tangent of the fluid
particles' positions and velocities (norm ``sqrt(sum (dx/dx0)^2 + (dv/U)^2 +
(dPhi/dx0)^2)``, the last where the scene has Φ) is pushed through every step by
forward-mode differentiation (``jax.jvp``) and renormalised; the log of its growth per
step, summed, gives the finite-time Lyapunov exponent ``lambda = (1/t) sum log g_n``.
Each stage in turn is frozen (:func:`isph_jax.stages.chain.freeze`: its Jacobian in the
state replaced by the identity), and so are two parts inside a stage that are not stages
of their own: ``V_max`` in Xu's alpha (4.2) and the Φ limiter of (5.3) (both by
``stop_gradient``, patched in this script only).  The derivative surrogates of
``scene_function(smooth=...)`` (:mod:`isph_jax.surrogate`: the soft maximum for
``V_max``, the soft clip for the limiter, width 0.05) are variants too.  Same seed of
the tangent for every variant.  Every ``tgv`` run takes the scene's defaults.  The
derivative of the kinetic energy in nu over the same runs: ``gradient_sensitivity.py``.

``--scene S`` re-runs only that scene's rows; ``--rows LABEL`` only the variants whose
label contains LABEL (merged into the JSON).  Writes ``gradient_growth.json/.png``.
"""
from __future__ import annotations

import contextlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from common import cli, pyplot, read_json, save_figure, write_json

jax.config.update("jax_enable_x64", True)
import isph_jax.stages.shifting as shifting
from isph_jax.api import resolve_case
from isph_jax.differentiable import freeze_links, with_smoothing
from isph_jax.setup import build

plt = pyplot()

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


def figure(res, out_dir):
    panels = [k for k in ("tgv", "tg-transport") if k in res.get("growth", {})]
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.2))
    for ax, scene in zip(np.atleast_1d(axes), panels):
        g = res["growth"][scene]
        for row in g["rows"]:
            ax.plot(np.cumsum(row["log_growth"]) / np.log(10), label=row["variant"], lw=1.2)
        ax.set_xlabel("step")
        ax.set_ylabel("log10 |tangent| / |tangent at start|")
        ax.set_title(f"{scene} nx={g['nx']}: growth of an (x, v) tangent")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, out_dir, "gradient_growth.png", dpi=120)


def _growth(a):
    name = "gradient_growth_quick.json" if a.quick else "gradient_growth.json"
    old = read_json(name, a.out) or {}
    res = {k: v for k, v in old.items() if k != "provenance"}
    res["growth"] = growth(a.quick, a.rows, res.get("growth"),
                           scenes=(a.scene,) if a.scene else ("tgv", "tg-transport"))
    return write_json(name, res, a.out), figure(res, a.out)


def _options(ap):
    ap.add_argument("--scene", choices=("tgv", "tg-transport"),
                    help="only this scene's rows (the other's kept from the JSON)")
    ap.add_argument("--rows", help="only the variants whose label contains this, merged "
                    "into the rows already in the JSON (e.g. 'smoothed')")


def main(argv=None):
    return cli(__doc__, {"growth": _growth}, argv, options=_options)


if __name__ == "__main__":
    main()
