"""Free surfaces: the still tank, Monaghan's elliptical drop and the dam break against
experiment and against PySPH, each at several resolutions.

    python benchmarks/free_surface.py [--quick] [--only PART]
                                      [--pysph-venv DIR] [--peer-nx 20,40]
                                      [--jaxsph-checkout DIR] [--jaxsph-venv DIR]
                                      [--jaxsph-nx 20,40]

* ``tank``: ``hydrostatic-tank`` at nx = 20, 40 to t = 20 (= 20 sqrt(H / g)), with the
  scene's solver and without its density-invariance source: the pressure at
  mid-depth against rho g (H - y), the surface's drift, the largest speed; and the
  CG iterations of the same tank filled to a lid (confined, to t = 2; the first solve,
  from p = 0, compares the operators: later ones start from the last pressure);
* ``drop``: ``elliptical-drop`` at nx = 20, 40, 80 to t = 0.0076: the semi-major axis
  against the ODE and the area;
* ``wave``: ``standing-wave`` (the first sloshing mode, A = 0.05 d) at nx = 20, 40, 80
  for three periods: the period against linear theory and the damping rate;
* ``dam-break``: ``dam-break`` at nx = 20, 40, 80 to t = 0.7 (T = 3.1): the surge front
  against Martin & Moyce (1952) and Koshizuka & Oka (1996), the CG iterations and the
  wall time; and PySPH 1.0b2's ``dam_break_2d`` (WCSPH, its default scheme) at the
  same particle spacings (``peers/pysph_dam_break.py``), its front against the same
  experiments and its "Run took" (after a warm-up run that builds its code); and
  JAX-SPH 0.1.0's own dam-break recipe (Riemann SPH, ``peers/jaxsph_dam_break.py``,
  given ``--jaxsph-checkout``) in the same geometry at ``--jaxsph-nx``, its front
  measured the same way and its printed loop time.  Wall times are each code's time
  stepping after compilation; the runs are interleaved, resolution by resolution.  A
  peer that is not installed keeps its rows of the last run that had it (``kept_from``).

Writes ``free_surface.json``, ``free_surface_front.png``, ``free_surface_buchner.png``
and ``free_surface_stability.png``.
"""
from __future__ import annotations

import json
import os
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

from common import PEERS, cli, command, failure_row, pyplot, read_json, save_figure, write_json
from speed_chart import DEFAULT_JAXSPH, DEFAULT_PYSPH, _peer

import isph_jax as ij
from isph_jax.io import read_trajectory
from isph_jax.scenes import get_scene
from isph_jax.scenes.dam_break import EXPERIMENTS, buchner, experiments, front_rms

TANK = ("pressure_mid_error", "pressure_mid_error_max", "pressure_rms_error",
        "surface_drift_dx", "umax_max", "umax_end", "surface_particles", "cg_iters_mean")
DROP = ("semi_major", "semi_major_exact", "semi_major_error", "semi_major_error_max",
        "semi_minor_error", "area_error", "cg_iters_mean")
WAVE = ("period", "period_exact", "period_error", "damping_rate", "damping_rate_viscous",
        "cg_iters_mean")
SERIES = ("t", "front", "front_particle", "probe_p")  # a dam-break row's per-step lists
DAM = ("front_rms_martin_moyce", "front_rms_koshizuka_oka", "front_T1", "front_T2",
       "front_particle_T2", "wall_T", "probe_peak", "probe_peak_T", "cg_iters_mean", "cg_iters_max")


def one(name: str, keys, **params):
    """Build and run a scene; its row (with the history's front for the dam break)."""
    scene = get_scene(name)
    setup = ij.build(scene.make_case(scene.resolve(params)))
    try:
        res = ij.simulate(setup)
    except ij.SimulationError as err:
        return {**params, **failure_row(err)}
    m = ij.metrics.summarize(res, setup)
    row = {**params, "status": "ok", "n_particles": setup.state.n, "n_fluid": setup.n_fluid,
           "steps": setup.n_steps, "dt": setup.dt,
           "umax_run_max": float(np.max(res.history["umax"])),
           "cg_iters_first": int(res.history["cg_iters"][1]),
           **{k: m[k] for k in ("wall_s", "compile_s", "ms_per_step", *keys)}}
    if "front" in res.history:
        row["t"] = np.asarray(res.history["t"]).tolist()
        row["front"] = np.asarray(res.history["front"]).tolist()
        row["front_particle"] = np.asarray(res.history["front_particle"]).tolist()
        row["probe_p"] = np.asarray(res.history["probe_p"]).tolist()
    return row


def confined(nx: int, t_end: float) -> dict:
    """The tank filled to a lid (no free surface, the same particles and solver
    otherwise): the CG iterations of a confined flow of the same size."""
    c = get_scene("hydrostatic-tank")(nx=nx, t_end=t_end)
    c = c.replace(box=ij.Box(lo=(0.0, 0.0), hi=(c.box.hi[0], 1.0)), fluid=None,
                  solver=c.solver.replace(free_surface=None))
    setup = ij.build(c)
    res = ij.simulate(setup)
    m = ij.metrics.summarize(res, setup)
    return {"variant": "confined: the tank filled to a lid", "nx": nx, "t_end": t_end,
            "status": "ok", "n_particles": setup.state.n, "n_fluid": setup.n_fluid,
            "cg_iters_first": int(res.history["cg_iters"][1]),
            **{k: m[k] for k in ("wall_s", "ms_per_step", "cg_iters_mean", "cg_iters_max")}}


def tank(a):
    nxs = (12,) if a.quick else (20, 40)
    t_end = 2.0 if a.quick else 20.0
    rows = [confined(nx, 2.0) for nx in nxs]
    for nx in nxs:
        for label, extra in (("scene's solver", {}),
                             ("without the density-invariance source",
                              {"density_relaxation": 0.0})):
            rows.append({"variant": label, **one("hydrostatic-tank", TANK, nx=nx, t_end=t_end,
                                                 **extra)})
            print(json.dumps(rows[-1]), flush=True)
    return rows


def drop(a):
    nxs = (12,) if a.quick else (20, 40, 80)
    rows = [one("elliptical-drop", DROP, nx=nx, **({"t_end": 0.002} if a.quick else {}))
            for nx in nxs]
    for r in rows:
        print(json.dumps(r), flush=True)
    return rows


def wave(a):
    nxs = (12,) if a.quick else (20, 40, 80)
    rows = [one("standing-wave", WAVE, nx=nx, **({"periods": 1.0} if a.quick else {}))
            for nx in nxs]
    for r in rows:
        print(json.dumps(r), flush=True)
    return rows


def _front_measures(r):
    return {**{f"front_rms_{k.split('_a')[0]}": front_rms(r["t"], r["Z"], a=1.0, length=4.0,
                                                          name=k) for k in EXPERIMENTS},
            "front_T1": float(np.interp(1.0, r["T"], r["Z"])),
            "front_T2": float(np.interp(2.0, r["T"], r["Z"]))}


def _peer_row(code, r, nx):
    """A peer's printed front as a dam-break row, measured against the experiments (and,
    where the peer prints it, its largest fluid x at T = 2)."""
    r.update({"code": code, "nx": nx, "front": r["Z"], **_front_measures(r)})
    if "Z_max" in r:
        r["front_particle_T2"] = float(np.interp(2.0, r["T_max"], r["Z_max"]) + 0.5 / nx)
    return r


def _kept_rows(a, prefix):
    """A peer's dam-break rows of the last run that had it (when it is not installed)."""
    old = read_json("free_surface.json", a.out) or {}
    made = old.get("provenance", {})
    return [{**r, "kept_from": r.get("kept_from") or f"{made.get('commit')} ({made.get('date')})"}
            for r in old.get("dam-break", {}).get("rows", [])
            if r.get("code", "").startswith(prefix)]


def dam_break(a):
    """isph-jax at ``--nx``, PySPH's WCSPH at ``--peer-nx`` and JAX-SPH's Riemann SPH at
    ``--jaxsph-nx``, interleaved resolution by resolution (each peer's code built or
    compiled once first, not timed)."""
    nxs = (10,) if a.quick else tuple(int(v) for v in a.nx.split(","))
    t_end = 0.2 if a.quick else 0.7
    peer_nx = () if a.quick else tuple(int(v) for v in a.peer_nx.split(","))
    jax_nx = () if a.quick else tuple(int(v) for v in a.jaxsph_nx.split(","))
    py = os.path.join(a.pysph_venv, "bin", "python")
    jpy = os.path.join(a.jaxsph_venv, "bin", "python")
    have_peer = os.path.exists(py) and peer_nx
    have_jax = os.path.exists(jpy) and a.jaxsph_checkout and jax_nx
    if have_peer:  # its code built once, not timed
        _peer([py, os.path.join(PEERS, "pysph_dam_break.py"), "--dx", "0.05", "--tf", "0.01"],
              timeout=3600)
    rows = []
    if not a.quick:
        rows += [] if have_peer else _kept_rows(a, "PySPH")
        rows += [] if have_jax else _kept_rows(a, "JAX-SPH")
    for nx in sorted(set(nxs) | set(peer_nx if have_peer else ()) |
                     set(jax_nx if have_jax else ())):
        if nx in nxs:
            rows.append({"code": "isph-jax", **one("dam-break", DAM, nx=nx, t_end=t_end)})
            print(json.dumps({k: v for k, v in rows[-1].items() if k not in SERIES}),
                  flush=True)
        peers = []
        if have_peer and nx in peer_nx:
            peers.append(("PySPH 1.0b2 wcsph",
                          [py, os.path.join(PEERS, "pysph_dam_break.py"), "--dx",
                           repr(1.0 / nx), "--tf", repr(t_end)]))
        if have_jax and nx in jax_nx:
            peers.append(("JAX-SPH 0.1.0 riemann",
                          [jpy, os.path.join(PEERS, "jaxsph_dam_break.py"), "--checkout",
                           os.path.abspath(a.jaxsph_checkout), "--nx", str(nx), "--tf",
                           repr(t_end)]))
        for code, cmd in peers:
            try:
                r = _peer_row(code, _peer(cmd, timeout=7200), nx)
            except RuntimeError as err:  # its crash is a result (a segmentation fault at dx 0.025)
                r = {"code": code, "nx": nx, "status": "failed", "error": str(err)[:300]}
            rows.append(r)
            print(json.dumps({k: v for k, v in r.items()
                              if k not in ("t", "front", "T", "Z", "T_max", "Z_max")}),
                  flush=True)
    return rows


def preconditioner(a):
    """The dam break at nx = 40 with the two-level preconditioner (re-assembled) and with
    Jacobi, interleaved, two rounds: iterations and wall time side by side."""
    nx, t_end, rounds = (10, 0.1, 1) if a.quick else (40, 0.7, 2)
    rows = []
    for k in range(rounds):
        for pc in ("two-level", "jacobi"):
            r = one("dam-break", DAM, nx=nx, t_end=t_end, preconditioner=pc)
            for key in SERIES:
                r.pop(key, None)
            rows.append({"round": k, **r})
            print(json.dumps(rows[-1]), flush=True)
    return rows


STABILITY = (("Xu shifting, div r < 1.6 (the scene's)", {}),
             ("no shifting", {"shifting": "none"}),
             ("Xu shifting, div r < 1.5 (Lee et al.)", {"surface_threshold": 1.5}))


def stability(a):
    nxs = (10,) if a.quick else (20, 40)
    cfls = (1.0,) if a.quick else (0.5, 1.0, 2.0, 4.0)
    t_end = 0.2 if a.quick else 0.7
    rows = []
    for label, extra in STABILITY:
        for nx in nxs:
            for cfl in cfls:
                r = one("dam-break", DAM, nx=nx, t_end=t_end, cfl=cfl, **extra)
                for key in SERIES:
                    r.pop(key, None)
                rows.append({"variant": label, **r})
                print(json.dumps(rows[-1]), flush=True)
    return rows


def gradient(a):
    """d(mean fluid x)/d(g_y, mu) of the dam break: reverse mode against central
    differences over a short window, then over the whole run with the bounded mode."""
    nx, steps = (8, 10) if a.quick else (10, 40)
    out = {}
    for label, n_steps, adjoint in (("window", steps, ij.Reverse()),
                                    ("whole run, Reverse(window=20)", None,
                                     ij.Reverse(window=20))):
        fn, th0 = ij.scene_function("dam-break", wrt=("body_force", "phases.0.mu"),
                                    n_steps=n_steps, adjoint=adjoint, nx=nx,
                                    t_end=0.1 if a.quick else 0.4)

        def spread(th):
            s, _ = fn(th)
            return jnp.sum(jnp.where(s.fluid, s.x[:, 0], 0.0)) / jnp.sum(s.fluid)

        t0 = time.perf_counter()
        value, g = jax.jit(jax.value_and_grad(spread))(th0)
        row = {"nx": nx, "n_steps": n_steps, "value": float(value), "grad_s": time.perf_counter() - t0,
               "d_dgy": float(g["body_force"][1]), "d_dmu": float(g["phases.0.mu"])}
        if n_steps is not None:
            f = jax.jit(spread)
            for key, h, ad in (("body_force", 1e-3 * 9.81, row["d_dgy"]),
                               ("phases.0.mu", 1e-4, row["d_dmu"])):
                def at(e, key=key):
                    v = th0[key]
                    return f({**th0, key: v.at[1].add(e) if key == "body_force" else v + e})
                fd = float((at(h) - at(-h)) / (2 * h))
                row[f"fd_{key}"] = fd
                row[f"rel_diff_{key}"] = abs(ad - fd) / abs(fd)
        out[label] = row
        print(json.dumps(row), flush=True)
    return out


BUCHNER = dict(height=0.5, length=2.683, probe=0.1)  # a = 2 H


def buchner_part(a):
    """The dam break in Buchner's geometry: the far-wall pressure against the experiment."""
    nxs = (10,) if a.quick else (40, 80)
    t_end = 0.3 if a.quick else 7.36 / np.sqrt(2 * 9.81)  # the data's last T
    te, pe = buchner()
    rows = []
    for nx in nxs:
        r = one("dam-break", DAM, nx=nx, t_end=t_end, **BUCHNER)
        if r["status"] != "ok":  # the history up to the last saved frame, from its folder
            with tempfile.TemporaryDirectory() as out:
                try:
                    ij.run_scene("dam-break", out=out, figures=False, nx=nx, t_end=t_end,
                                 **BUCHNER)
                except ij.SimulationError:
                    pass
                h = read_trajectory(out)["history"]
                r.update(t=np.asarray(h["t"]).tolist(), probe_p=np.asarray(h["probe_p"]).tolist())
        if "t" in r:
            T = np.asarray(r["t"]) * np.sqrt(2 * 9.81)
            p = 2.0 * np.asarray(r["probe_p"]) / 9.81  # p / (rho g a) -> p / (rho g H)
            keep = te <= T[-1]
            sim = np.interp(te[keep], T, p)
            first = T < 4.0
            k = int(np.argmax(np.where(first, p, -np.inf)))
            ke = int(np.argmax(np.where(te < 4.0, pe, -np.inf)))
            r.update(probe_rms_buchner=float(np.sqrt(np.mean((sim - pe[keep]) ** 2))),
                     first_peak=float(p[k]), first_peak_T=float(T[k]),
                     first_peak_buchner=float(pe[ke]), first_peak_T_buchner=float(te[ke]),
                     impact_T=float(T[np.argmax(p > 0.05)]) if np.any(p > 0.05) else None)
        r.pop("front", None), r.pop("front_particle", None)
        rows.append(r)
        print(json.dumps({k: v for k, v in r.items() if k not in ("t", "probe_p")}), flush=True)
    return rows


def buchner_figure(rows, out_dir):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 3.6), constrained_layout=True)
    te, pe = buchner()
    ax.plot(te, pe, "ko", mfc="none", ms=4, label="Buchner (2002)")
    for r in rows:
        if "t" in r:
            ax.plot(np.asarray(r["t"]) * np.sqrt(2 * 9.81), 2.0 * np.asarray(r["probe_p"]) / 9.81,
                    lw=1, label=f"isph-jax nx = {r['nx']}" + ("" if r["status"] == "ok" else
                                                              f" (stopped: {r['quantity']})"))
    ax.set_xlabel("T = t sqrt(g / H)")
    ax.set_ylabel("p / (rho g H) at 0.2 H on the far wall")
    ax.set_ylim(-0.2, 2.0)
    ax.legend(fontsize=7)
    ax.set_title("dam break, Buchner's geometry (column 2 H x H, tank 5.366 H)", fontsize=8)
    return save_figure(fig, out_dir, "free_surface_buchner.png")


def stability_figure(rows, out_dir):
    plt = pyplot()
    fig, axes = plt.subplots(1, len(STABILITY), figsize=(3.2 * len(STABILITY), 3),
                             constrained_layout=True, sharey=True)
    for ax, (label, _) in zip(axes, STABILITY):
        for r in rows:
            if r["variant"] != label:
                continue
            ok = r["status"] == "ok"
            ax.plot(r["nx"], r["cfl"], "o" if ok else "x", color="g" if ok else "r", ms=8)
            ax.annotate(f"{r.get('front_T2', float('nan')):.2f}" if ok else
                        f"{r.get('quantity', '?')} @{r.get('step', '?')}",
                        (r["nx"], r["cfl"]), fontsize=6, xytext=(4, 4),
                        textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("nx (particles across the column)")
        ax.set_title(label, fontsize=8)
    axes[0].set_ylabel("cfl (fraction of the stable step)")
    fig.suptitle("dam break to T = 3.1: ran (o, Z at T = 2) or stopped (x)", fontsize=9)
    return save_figure(fig, out_dir, "free_surface_stability.png")


def front_figure(rows, out_dir):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 4), constrained_layout=True)
    for r in rows:
        if r.get("status", "ok") != "ok" or "front" not in r or r.get("variant"):
            continue
        T = np.asarray(r["t"]) * np.sqrt(2 * 9.81)
        style = "-" if r["code"] == "isph-jax" else "--"
        ax.plot(T, r["front"], style, lw=1.2, label=f"{r['code']} nx = {r['nx']}")
    for (name, (te, ze)), m in zip(experiments().items(), "osd"):
        if name in EXPERIMENTS:
            keep = te < 3.3
            ax.plot(te[keep], ze[keep], m, mfc="none", color="k", ms=5,
                    label=name.replace("_", " "))
    ax.set_xlabel("T = t sqrt(2 g / a)")
    ax.set_ylabel("Z = z / a")
    ax.set_title("dam break (column 1 x 2, tank 4): surge front", fontsize=9)
    ax.legend(fontsize=6)
    return save_figure(fig, out_dir, "free_surface_front.png")


def run_part(part):
    def run(a):
        res = read_json("free_surface.json", a.out) or {}
        res.pop("provenance", None)
        res[part] = {"rows": {"tank": tank, "drop": drop, "wave": wave,
                              "dam-break": dam_break, "preconditioner": preconditioner,
                              "buchner": buchner_part,
                              "stability": stability, "gradient": gradient}[part](a),
                     "command": command("free_surface.py", *a.argv)}
        write_json("free_surface.json", res, a.out)
        if part == "dam-break":
            return front_figure(res[part]["rows"], a.out)
        if part == "stability":
            return stability_figure(res[part]["rows"], a.out)
        if part == "buchner":
            return buchner_figure(res[part]["rows"], a.out)
        return None
    return run


def _options(ap):
    ap.add_argument("--nx", default="20,40,80", help="dam-break resolutions")
    ap.add_argument("--peer-nx", default="20,40", help="PySPH's resolutions")
    ap.add_argument("--pysph-venv", default=DEFAULT_PYSPH)
    ap.add_argument("--jaxsph-nx", default="20,40", help="JAX-SPH's resolutions")
    ap.add_argument("--jaxsph-venv", default=DEFAULT_JAXSPH)
    ap.add_argument("--jaxsph-checkout", default=None,
                    help="JAX-SPH's repository at tag v0.1.0 (without it, no JAX-SPH rows)")


def main(argv=None):
    return cli(__doc__, {p: run_part(p) for p in ("tank", "drop", "wave", "dam-break",
                                                  "preconditioner", "buchner", "stability",
                                                  "gradient")},
               argv, options=_options)


if __name__ == "__main__":
    main()
