"""The derivative of the kinetic energy in the viscosity over a whole tgv run, per
gradient mode, against finite differences.

    python benchmarks/gradient_sensitivity.py [--only nu|horizon] [--quick] [--nx N]
        [--add-smooth] [--reduced [--seeds K ...]]

``nu``: forward-mode d KE(step n) / d nu for every step of the whole ``tgv`` nx = 50 run
(one ``jax.jvp`` of the run gives the whole curve), per frozen variant, beside the
smooth decay's ``-16 pi^2 t KE``.

``horizon``: d KE(t = 1) / d nu of the whole tgv run (nx = 50, or ``--nx``) per gradient
mode (exact, and with links frozen, ``scene_function(frozen=...)``), against central
differences of the whole run with large steps, over an ensemble of starts (the
"exact lattice" start is ``perturb=0`` with the scene's other defaults).
``--add-smooth`` adds the smoothed-V_max mode to the starts already in the JSON.

Writes ``gradient_sensitivity.json/.png`` (each part merged into the file).  Where the
growth comes from, stage by stage: ``gradient_growth.py``.
"""
from __future__ import annotations

import json
import time

import jax
import numpy as np

from common import cli, pyplot, read_json, save_figure, write_json

jax.config.update("jax_enable_x64", True)
from isph_jax import scene_function  # noqa: E402
from isph_jax.api import build_scene  # noqa: E402
from isph_jax.metrics import kinetic_energy  # noqa: E402

plt = pyplot()

NU = "phases.0.mu"


def nu_sensitivity(*, nx, frozen=(), n_steps=None):
    """dKE(step n)/dnu for every step n of a whole tgv run, by one forward-mode pass."""
    fn, th = scene_function("tgv", wrt=(NU,), nx=nx, n_steps=n_steps, frozen=frozen,
                            observe=lambda s: {"ke": kinetic_energy(s)})
    run = jax.jit(lambda nu: fn({NU: nu})[1]["ke"])
    t0 = time.perf_counter()
    ke, dke = jax.jvp(run, (th[NU],), (1.0,))
    dke = np.asarray(dke)
    wall = time.perf_counter() - t0
    return {"nu": float(th[NU]), "ke": np.asarray(ke).tolist(), "dke_dnu": dke.tolist(),
            "wall_s": wall}


NU_VARIANTS = (("nothing frozen", (), None), ("shifting (shift)", ("shift",), None),
               ("shift and neighbours", ("shift", "neighbors"), None))


def nu_curves(quick):
    nx = 20 if quick else 50
    rows = []
    for label, frozen, part in NU_VARIANTS:
        r = nu_sensitivity(nx=nx, frozen=frozen, n_steps=100 if quick else None)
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


def figure(res, out_dir):
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    if "nu" in res:
        nu = res["nu"]
        for row in nu["rows"]:
            ax.semilogy(np.abs(row["dke_dnu"]), label=row["variant"], lw=1.2)
        r0 = nu["rows"][0]
        t = nu.get("dt", 1e-3) * np.arange(1, len(r0["ke"]) + 1)
        ax.semilogy(16 * np.pi**2 * t * np.asarray(r0["ke"]), "k--", label="16 pi^2 t KE")
        ax.set_xlabel("step")
        ax.set_ylabel("|d KE(step) / d nu|")
        ax.set_title(f"tgv nx={nu['nx']}: forward-mode sensitivity")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, out_dir, "gradient_sensitivity.png", dpi=120)


def _merged(a, key, value):
    """The part's result merged into the file as it is now (parts may run side by side)."""
    name = "gradient_sensitivity_quick.json" if a.quick else "gradient_sensitivity.json"
    res = {k: v for k, v in (read_json(name, a.out) or {}).items() if k != "provenance"}
    res[key] = value
    return write_json(name, res, a.out), figure(res, a.out)


def _nu(a):
    r = nu_curves(a.quick)
    r["dt"] = build_scene("tgv", nx=r["nx"])[0].dt
    return _merged(a, "nu", r)


def _horizon(a):
    key = f"horizon_nx{a.nx or (20 if a.quick else 50)}"
    name = "gradient_sensitivity_quick.json" if a.quick else "gradient_sensitivity.json"
    earlier = (read_json(name, a.out) or {}).get(key, {})
    if a.add_smooth:
        return _merged(a, key, add_modes(earlier))
    kw = dict(members=1, deltas=(0.2,), lattice=False,
              modes=(HORIZON_MODES[0], HORIZON_MODES[2])) if a.reduced else {}
    if a.reduced and a.seeds:
        kw.update(seeds=a.seeds, modes=(HORIZON_MODES[2],), earlier=earlier.get("members", ()))
    return _merged(a, key, horizon(a.quick, a.nx, **kw))


def _options(ap):
    ap.add_argument("--nx", type=int, help="horizon: the resolution (default 50)")
    ap.add_argument("--add-smooth", action="store_true",
                    help="horizon: add the smoothed-V_max mode to the starts in the JSON")
    ap.add_argument("--reduced", action="store_true",
                    help="horizon: one displaced start, the 0.2 step, the exact and the "
                         "frozen-neighbours modes (for nx = 100)")
    ap.add_argument("--seeds", type=int, nargs="+",
                    help="horizon --reduced: these displaced starts, frozen-neighbours mode "
                         "and the difference only, pooled with the starts already in the JSON")


def main(argv=None):
    return cli(__doc__, {"nu": _nu, "horizon": _horizon}, argv, options=_options)


if __name__ == "__main__":
    main()
