"""Two-phase flows with a density jump and gravity (issue 16), measured.

    python benchmarks/two_phase_flows.py [--only hydrostatic|cg|cg-sizes|rt|growth|droplet|bubble|capillary|failure-map|peer]
                                          [--quick]

* ``hydrostatic``: ``hydrostatic-column`` (heavy below, density ratio 10 and 1000) to
  t = 1 at nx = 20, 40, 80: the largest fluid speed at t = 1 and over the run, the
  pressure's L2 error against the piecewise-linear exact one, particles that changed
  phase, the drift of Φ's zero level; and, at nx = 20 and 40, the same with the
  one-density pressure gradient ``(1/rho_i) sum_j V_j (p_j - p_i) grad W`` in place of
  the pair-density form the engine uses (why it uses it).  ``hydrostatic.json``.
* ``cg``: CG iterations against the density ratio (1, 2, 10, 100, 1000):
  ``rayleigh-taylor`` at nx = 30 to t = 1 with that ratio (heavy over light: a flow
  that moves; harmonic viscosity mean, whose time step does not shrink with the
  ratio), and the column at nx = 40: mean and max iterations, the run's status
  (where it fails: the step and quantity).  ``cg_density_ratio.json``.
* ``rt``: ``rayleigh-taylor`` (amplitude 0.15) at nx = 50 to t = 5, with and without
  the Φ correction: the fronts at t = 1..5 and their history, the phase volume error,
  the interface sharpness measure, wall time; snapshots.  ``rayleigh_taylor.json/.png``,
  ``rayleigh_taylor/``.
* ``droplet``: ``static-droplet`` (R = 0.25, sigma = 1) to t = 1 at nx = 20 and 40,
  density ratio 1 and 10, with and without the Φ correction: the Laplace jump against
  sigma / R and the spurious velocities.  ``droplet.json``.
* ``bubble``: ``rising-bubble`` (Hysing et al. 2009, test 1) to t = 3 at nx = 20, 40,
  80, with and without the Φ correction: the maximum rise velocity and its time, the
  centroid at t = 3, the minimum circularity, against the reference; the circularity
  also from the zero contour of Φ in 60 frames, of all its pieces and of the largest
  alone (the per-step one sums Φ's smoothed delta, which reads the perimeter only
  while Φ stays a distance); wall time.
  ``rising_bubble.json/.png``, ``rising_bubble/``.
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
* ``failure-map``: where the solver fails: ``rayleigh-taylor`` (harmonic viscosity
  mean) at density ratio 1.8, 10, 100, 1000 to t = 2, and the rising bubble of
  Hysing et al.'s test 1 (ratio 10) and test 2 (ratio 1000, viscosity 10 / 0.1,
  sigma = 1.96) to t = 1.5, each at nx = 20 and 40 and at 0.5, 1, 2 and 4 times the
  stable time step (``cfl``): the status (the step and quantity where a run stops),
  steps, volume error, CG iterations.  ``two_phase_failure.json/.png``.
* ``peer``: ``rayleigh-taylor`` at nx = 50 to t = 5 (its defaults, Φ correction on) and
  PySPH's own ``rayleigh_taylor`` example (nx = 50 is fixed in it; its TVF weakly
  compressible scheme; ``peers/pysph_rt.py`` in PySPH's environment, ``--pysph-venv``,
  made by ``peers/install_pysph.sh``), one after the other in one command: the fronts
  against time side by side, and each code's wall time (this engine's: the whole
  ``run_scene`` call, its compilation included; PySPH's: its "Run took", after its
  Cython build).  ``--pysph-from DIR`` reads PySPH's fronts from an earlier run's
  output folder instead (its wall time is then not measured).  ``rt_pysph.json/.png``.
* ``growth``: the small-amplitude variant (0.01) at nx = 50 and 100 to t = 2.5: the
  growth rate fitted to the interface amplitude against the viscous linear rate.
  ``rt_growth.json/.png``.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import tempfile
import time

import numpy as np

from common import PEERS, RESULTS, write_json

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from isph_jax import Replace, SimulationError, build, build_scene, run_scene  # noqa: E402
from isph_jax.api import resolve_case  # noqa: E402
from isph_jax.setup import coarse_correction  # noqa: E402
from isph_jax.io import read_trajectory  # noqa: E402

COLUMN_KEYS = ("n_fluid", "steps_total", "dt", "umax_end", "umax_max", "pressure_l2_error",
               "changed_phase", "interface_offset_dx", "interface_offset_max_dx",
               "cg_iters_mean", "cg_iters_max", "wall_s")
RT_KEYS = ("n_fluid", "steps_total", "dt", "volume_error_max", "volume_error_final",
           "interface_outliers", "cg_iters_mean", "cg_iters_max", "wall_s", "ms_per_step")


def one_density(ctx):
    """The projection with the one-density pressure gradient ``(1/rho_i) grad p`` instead
    of the pair density: a chain edit (``Replace("project", one_density)``)."""
    return ctx.chain["project"].remake(variable_density=False)


def _run(scene, **kw):
    """(metrics, None) or (None, failure dict) for a run that stops."""
    try:
        _, m = run_scene(scene, figures=False, **kw)
        return m, None
    except SimulationError as e:
        return None, {"status": "failed", "error": type(e).__name__, "step": e.step,
                      "quantity": e.quantity, "message": str(e).splitlines()[0]}


def hydrostatic(out_dir, quick):
    nxs, ratios = ((16,), (10.0,)) if quick else ((20, 40, 80), (10.0, 1000.0))
    rows = []
    for form in ("pair density", "one density"):
        for ratio in ratios:
            for nx in nxs:
                if form == "one density" and nx == 80:
                    continue
                case, _ = resolve_case("hydrostatic-column", {"nx": nx, "density_ratio": ratio})
                if form == "one density":
                    case = case.replace(stages=[Replace("project", one_density)])
                m, fail = _run(case)
                row = {"gradient": form, "density_ratio": ratio, "nx": nx,
                       **(fail or {"status": "ok", **{k: m[k] for k in COLUMN_KEYS}})}
                rows.append(row)
                print("hydrostatic", row, flush=True)
    write_json("hydrostatic.json", {"scene": "hydrostatic-column", "t_end": 1.0, "rows": rows,
                                    "command": "python benchmarks/two_phase_flows.py --only hydrostatic"},
               out_dir)
    return rows


def cg(out_dir, quick):
    ratios = (1.0, 10.0, 1000.0) if quick else (1.0, 2.0, 10.0, 100.0, 1000.0)
    rows = []
    for ratio in ratios:
        for scene, kw in (("rayleigh-taylor", dict(nx=16 if quick else 30, t_end=0.5 if quick else 1.0,
                                                    viscosity_mean="harmonic")),
                          ("hydrostatic-column", dict(nx=16 if quick else 40, t_end=0.5 if quick else 1.0))):
            m, fail = _run(scene, density_ratio=ratio, **kw)
            row = {"scene": scene, "density_ratio": ratio, **kw,
                   **(fail or {"status": "ok", **{k: m[k] for k in ("steps_total", "cg_iters_mean",
                                                                    "cg_iters_max", "cg_not_converged",
                                                                    "umax", "wall_s")
                                                  if k in m}})}
            rows.append(row)
            print("cg", row, flush=True)
    write_json("cg_density_ratio.json", {"rows": rows, "preconditioner": "TwoLevel (default)",
                                         "command": "python benchmarks/two_phase_flows.py --only cg"},
               out_dir)
    return rows


def _history(tmp):
    return read_trajectory(os.path.join(tmp, "trajectory.h5"))["history"]


def rt(out_dir, quick):
    nx, t_end = (20, 2.0) if quick else (50, 5.0)
    rows, hists = [], {}
    for pc in (True, False):
        with tempfile.TemporaryDirectory() as tmp:
            _, m = run_scene("rayleigh-taylor", nx=nx, t_end=t_end, phi_correction=pc, out=tmp)
            h = _history(tmp)
            hists[pc] = (np.arange(1, len(h["heavy_front"]) + 1) * m["dt"], h["heavy_front"],
                         h["light_front"])
            dest = os.path.join(out_dir, "rayleigh_taylor", f"nx{nx}_phi{pc}")
            os.makedirs(dest, exist_ok=True)
            for f in m.get("figures", []):
                shutil.copy(os.path.join(tmp, f), dest)
        fronts = {k: m[k] for k in m if k.startswith(("heavy_front_t", "light_front_t"))}
        row = {"nx": nx, "phi_correction": pc, **{k: m[k] for k in RT_KEYS}, **fronts}
        rows.append(row)
        print("rt", row, flush=True)
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for pc, style in ((True, "-"), (False, "--")):
        t, hf, lf = hists[pc]
        ax.plot(t, hf, "r" + style, label=f"lowest heavy, Φ correction {'on' if pc else 'off'}")
        ax.plot(t, lf, "b" + style, label=f"highest light, Φ correction {'on' if pc else 'off'}")
    ax.set_xlabel("t")
    ax.set_ylabel("front height y")
    ax.set_title(f"Rayleigh-Taylor, density 1.8 / 1, Re = 420, nx = {nx}", fontsize=9)
    ax.legend(fontsize=7)
    fig.savefig(os.path.join(out_dir, "rayleigh_taylor.png"), dpi=150)
    write_json("rayleigh_taylor.json", {"scene": "rayleigh-taylor", "t_end": t_end, "rows": rows,
                                        "command": "python benchmarks/two_phase_flows.py --only rt"},
               out_dir)
    return rows


def peer(out_dir, quick, pysph_venv, pysph_from=None):
    t_end, every = (0.05, 0.01) if quick else (5.0, 0.1)
    py = os.path.join(pysph_venv, "bin", "python")
    if not os.path.exists(py):
        print(f"peer: no PySPH in {pysph_venv} (benchmarks/peers/install_pysph.sh)")
        return None
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        _, m = run_scene("rayleigh-taylor", nx=50, t_end=t_end, out=tmp, figures=False)
        ours_wall = time.perf_counter() - t0
        h = _history(tmp)
    t = np.arange(1, len(h["heavy_front"]) + 1) * m["dt"]
    ours = {"code": "isph-jax", "method": "ISPH + Xu shifting + Φ correction (defaults)",
            "nx": 50, "dt": m["dt"], "steps": m["steps_total"], "wall_s": ours_wall,
            "cg_iters_mean": m["cg_iters_mean"], "volume_error_max": m["volume_error_max"]}
    pick = np.minimum(np.round(np.arange(0.0, t_end + 1e-9, every)[1:] / m["dt"]).astype(int),
                      len(t)) - 1
    ours.update(t=t[pick].tolist(), heavy_front=np.asarray(h["heavy_front"])[pick].tolist(),
                light_front=np.asarray(h["light_front"])[pick].tolist())
    print("peer ours", {k: v for k, v in ours.items() if not isinstance(v, list)}, flush=True)
    cmd = [py, os.path.join(PEERS, "pysph_rt.py"), "--tf", str(t_end), "--every", str(every)]
    res = subprocess.run(cmd + (["--from", pysph_from] if pysph_from else []),
                         capture_output=True, text=True, check=True)
    theirs = json.loads(res.stdout.strip().splitlines()[-1])
    print("peer PySPH", {k: v for k, v in theirs.items() if not isinstance(v, list)}, flush=True)
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for r, style in ((ours, "-"), (theirs, "--")):
        ax.plot(r["t"], r["heavy_front"], "r" + style, label=f"lowest heavy, {r['code']}")
        ax.plot(r["t"], r["light_front"], "b" + style, label=f"highest light, {r['code']}")
    ax.set_xlabel("t")
    ax.set_ylabel("front height y")
    ax.set_title("Rayleigh-Taylor, nx = 50: isph-jax (ISPH) and PySPH (TVF WCSPH)", fontsize=9)
    ax.legend(fontsize=7)
    fig.savefig(os.path.join(out_dir, "rt_pysph.png"), dpi=150)
    write_json("rt_pysph.json", {"t_end": t_end, "ours": ours, "pysph": theirs,
                                 "pysph_over_ours_wall": (None if theirs["wall_s"] is None
                                                          else theirs["wall_s"] / ours_wall),
                                 "command": "python benchmarks/two_phase_flows.py --only peer"},
               out_dir)
    return ours, theirs


def growth(out_dir, quick):
    nxs, t_end = ((20,), 1.5) if quick else ((50, 100), 2.5)
    rows, curves = [], {}
    for nx in nxs:
        with tempfile.TemporaryDirectory() as tmp:
            _, m = run_scene("rayleigh-taylor", nx=nx, amplitude=0.01, t_end=t_end, out=tmp,
                             figures=False)
            h = _history(tmp)
        curves[nx] = (np.arange(1, len(h["amplitude"]) + 1) * m["dt"], np.abs(h["amplitude"]),
                      m["growth_fit_b0"], m["growth_rate"])
        row = {"nx": nx, **{k: m[k] for k in ("growth_rate", "growth_rate_linear_theory",
                                              "growth_rate_error", "growth_fit_b0",
                                              "growth_fit_until_t", "steps_total", "wall_s")}}
        rows.append(row)
        print("growth", row, flush=True)
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for nx, (t, b, b0, sig) in curves.items():
        ax.semilogy(t, b, label=f"|b(t)|, nx = {nx}")
        ax.semilogy(t, b0 * np.cosh(sig * t), ":", label=f"fit, sigma = {sig:.3f}")
    theory = rows[0]["growth_rate_linear_theory"]
    t = curves[nxs[0]][0]
    ax.semilogy(t, 0.01 * np.cosh(theory * t), "k--", label=f"linear theory, sigma = {theory:.3f}")
    ax.set_xlabel("t")
    ax.set_ylabel("interface amplitude |b|")
    ax.legend(fontsize=7)
    fig.savefig(os.path.join(out_dir, "rt_growth.png"), dpi=150)
    write_json("rt_growth.json", {"scene": "rayleigh-taylor", "amplitude": 0.01, "t_end": t_end,
                                  "rows": rows,
                                  "command": "python benchmarks/two_phase_flows.py --only growth"},
               out_dir)
    return rows


DROPLET_KEYS = ("n_fluid", "steps_total", "dt", "laplace_jump", "laplace_jump_error",
                "umax_end", "umax_max", "capillary_velocity", "volume_error_max", "wall_s")
BUBBLE_KEYS = ("n_fluid", "steps_total", "dt", "rise_velocity_max", "rise_velocity_max_t",
               "rise_velocity_max_error", "centroid_y_t3", "centroid_y_t3_error",
               "circularity_min", "circularity_min_t", "volume_error_max", "volume_error_final",
               "cg_iters_mean", "wall_s", "ms_per_step")


def droplet(out_dir, quick):
    nxs, t_end = ((16,), 0.2) if quick else ((20, 40), 1.0)
    rows = []
    for ratio in (1.0, 10.0):
        for nx in nxs:
            for pc in (True, False):
                m, fail = _run("static-droplet", nx=nx, density_ratio=ratio, t_end=t_end,
                               phi_correction=pc)
                row = {"density_ratio": ratio, "nx": nx, "phi_correction": pc,
                       **(fail or {"status": "ok", **{k: m[k] for k in DROPLET_KEYS}})}
                rows.append(row)
                print("droplet", row, flush=True)
    write_json("droplet.json", {"scene": "static-droplet", "t_end": t_end, "rows": rows,
                                "command": "python benchmarks/two_phase_flows.py --only droplet"},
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
                                  "command": "python benchmarks/two_phase_flows.py --only capillary"},
               out_dir)
    return force, osc


def contour_circularity(frame, fluid):
    """``2 sqrt(pi A) / P`` of the zero contour of Φ over the fluid particles (a
    Delaunay triangulation): (all contours, A their enclosed area; the largest contour
    alone, the bubble without the particles shed from it)."""
    import matplotlib.tri as mtri

    x, phi = np.asarray(frame["x"])[fluid], np.asarray(frame["phi"])[fluid]
    fig, ax = plt.subplots()
    cs = ax.tricontour(mtri.Triangulation(x[:, 0], x[:, 1]), phi, levels=[0.0])
    parts = []
    for seg in cs.allsegs[0]:
        per = float(np.sum(np.linalg.norm(np.diff(seg, axis=0), axis=1)))
        area = 0.5 * abs(float(np.sum(seg[:-1, 0] * seg[1:, 1] - seg[1:, 0] * seg[:-1, 1])))
        parts.append((area, per))
    plt.close(fig)
    if not parts:
        return float("nan"), float("nan")
    area, per = sum(a for a, _ in parts), sum(p for _, p in parts)
    big = max(parts)
    return 2.0 * np.sqrt(np.pi * area) / per, 2.0 * np.sqrt(np.pi * big[0]) / big[1]


def bubble(out_dir, quick):
    from isph_jax.scenes.rising_bubble import REFERENCE

    nxs, t_end = ((16,), 0.5) if quick else ((20, 40, 80), 3.0)
    rows, hists = [], {}
    for nx in nxs:
        for pc in (True, False):
            steps = build_scene("rising-bubble", nx=nx, t_end=t_end)[0].n_steps
            with tempfile.TemporaryDirectory() as tmp:
                try:
                    _, m = run_scene("rising-bubble", nx=nx, t_end=t_end, phi_correction=pc,
                                     out=tmp, figures=nx == nxs[-1] and pc,
                                     save_every=max(1, steps // 60))
                except SimulationError as e:
                    rows.append({"nx": nx, "phi_correction": pc, "status": "failed",
                                 "error": type(e).__name__, "step": e.step,
                                 "quantity": e.quantity, "message": str(e).splitlines()[0]})
                    print("bubble", rows[-1], flush=True)
                    continue
                tr = read_trajectory(os.path.join(tmp, "trajectory.h5"))
                h = tr["history"]
                fluid = np.asarray(tr["kind"]) == 0 if "kind" in tr else None
                if nx == nxs[-1] and pc:
                    dest = os.path.join(out_dir, "rising_bubble", f"nx{nx}")
                    os.makedirs(dest, exist_ok=True)
                    for f in m.get("figures", []):
                        shutil.copy(os.path.join(tmp, f), dest)
            t = np.arange(1, len(h["rise_velocity"]) + 1) * m["dt"]
            hists[(nx, pc)] = (t, h["rise_velocity"], h["centroid_y"], h["circularity"])
            row = {"nx": nx, "phi_correction": pc, "status": "ok", **{k: m.get(k) for k in BUBBLE_KEYS}}
            if fluid is not None:
                frames = [{"x": tr["x"][i], "phi": tr["phi"][i]} for i in range(len(tr["step"]))]
                circ = np.array([contour_circularity(f, fluid) for f in frames])
                i, j = int(np.nanargmin(circ[:, 0])), int(np.nanargmin(circ[:, 1]))
                row.update(contour_circularity_min=float(circ[i, 0]),
                           contour_circularity_min_t=float(tr["step"][i] * m["dt"]),
                           main_contour_circularity_min=float(circ[j, 1]),
                           main_contour_circularity_min_t=float(tr["step"][j] * m["dt"]))
            rows.append(row)
            print("bubble", row, flush=True)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    for (nx, pc), (t, u, y, c) in hists.items():
        style = "-" if pc else "--"
        lab = f"nx = {nx}, Φ correction {'on' if pc else 'off'}"
        for ax, v in zip(axes, (u, y, c)):
            ax.plot(t, v, style, lw=1, label=lab)
    axes[0].plot([REFERENCE["rise_velocity_max_t"]], [REFERENCE["rise_velocity_max"]], "k*",
                 ms=10, label="Hysing et al. max")
    axes[1].plot([3.0], [REFERENCE["centroid_y_t3"]], "k*", ms=10)
    axes[2].plot([REFERENCE["circularity_min_t"]], [REFERENCE["circularity_min"]], "k*", ms=10)
    for ax, lab in zip(axes, ("rise velocity", "centroid y", "circularity (delta sum)")):
        ax.set_xlabel("t")
        ax.set_ylabel(lab)
    axes[0].legend(fontsize=6)
    fig.savefig(os.path.join(out_dir, "rising_bubble.png"), dpi=150)
    write_json("rising_bubble.json", {"scene": "rising-bubble", "t_end": t_end,
                                      "reference": REFERENCE, "rows": rows,
                                      "command": "python benchmarks/two_phase_flows.py --only bubble"},
               out_dir)
    return rows


MAP_KEYS = ("steps_total", "dt", "volume_error_max", "cg_iters_mean", "cg_iters_max", "wall_s")


def _hysing2(nx, t_end):
    """Hysing et al.'s test case 2 (density 1000 / 1, viscosity 10 / 0.1, sigma = 1.96):
    the ``rising-bubble`` case with its phases and sigma replaced, and the Morris viscous
    term alone: with the full stress (the scene's default) it blew up at every time step
    of the map (nx = 20: steps 330, 74, 12, 5; nx = 40, 0.5x and 1x: steps 893, 346;
    benchmarks/RESULTS.md): the explicit transpose term ``(grad u)^T grad mu / rho``
    gives a light particle (rho = 1) the heavy phase's viscosity jump."""
    import dataclasses

    from isph_jax.scenes import rising_bubble

    c = rising_bubble.SCENE(nx=nx, t_end=t_end)
    return dataclasses.replace(c, phases=[dataclasses.replace(c.phases[0], rho=1000.0, mu=10.0),
                                          dataclasses.replace(c.phases[1], rho=1.0, mu=0.1)],
                               surface_tension=1.96,
                               solver=dataclasses.replace(c.solver, viscous_stress="morris"))


def failure_map(out_dir, quick):
    """Where the two-phase solver fails: density ratio x resolution x time step."""
    nxs, cfls = ((16,), (1.0, 4.0)) if quick else ((20, 40), (0.5, 1.0, 2.0, 4.0))
    ratios = (1000.0,) if quick else (1.8, 10.0, 100.0, 1000.0)
    t_rt, t_bub = (0.3, 0.2) if quick else (2.0, 1.5)
    scenes = [("rayleigh-taylor", r) for r in ratios] + [("rising-bubble test 1", 10.0),
                                                         ("rising-bubble test 2", 1000.0)]
    jobs = [(scene, r, nx, c) for nx in nxs for scene, r in scenes for c in cfls]
    path = os.path.join(out_dir, "two_phase_failure.json")
    rows = [] if quick or not os.path.exists(path) else json.load(open(path))["rows"]
    done = {(r["scene"], r["density_ratio"], r["nx"], r["cfl"]) for r in rows}
    for scene, ratio, nx, cfl in jobs:
        if (scene, ratio, nx, cfl) in done:  # a stopped map goes on where it stopped
            continue
        if scene == "rayleigh-taylor":
            m, fail = _run(scene, nx=nx, density_ratio=ratio, cfl=cfl, t_end=t_rt,
                           viscosity_mean="harmonic")
        elif scene.endswith("1"):
            m, fail = _run("rising-bubble", nx=nx, cfl=cfl, t_end=t_bub)
        else:
            m, fail = _run(_hysing2(nx, t_bub), **{"numerics.cfl": cfl})
        row = {"scene": scene, "density_ratio": ratio, "nx": nx, "cfl": cfl,
               **(fail or {"status": "ok", **{k: m[k] for k in MAP_KEYS}})}
        rows.append(row)
        print("map", row, flush=True)
        _failure_map_outputs(rows, out_dir, quick=quick, cfls=cfls, t_rt=t_rt, t_bub=t_bub)
    return rows


def _failure_map_outputs(rows, out_dir, *, quick, cfls, t_rt, t_bub):
    """``two_phase_failure.png/.json`` from the rows so far (written after every run)."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), constrained_layout=True)
    for ax, prefix in zip(axes, ("rayleigh-taylor", "rising-bubble test 1", "rising-bubble test 2")):
        r = [x for x in rows if x["scene"] == prefix]
        ys = sorted({(x["density_ratio"], x["nx"]) for x in r})
        for x in r:
            y = ys.index((x["density_ratio"], x["nx"]))
            ok = x["status"] == "ok"
            ax.plot(cfls.index(x["cfl"]), y, "o" if ok else "x", color="g" if ok else "r", ms=11)
            if not ok:
                ax.annotate(f"{x['quantity']} @ {x['step']}", (cfls.index(x["cfl"]), y),
                            textcoords="offset points", xytext=(0, 8), ha="center", fontsize=6)
        ax.set_xticks(range(len(cfls)), [str(c) for c in cfls])
        ax.set_yticks(range(len(ys)), [f"ratio {a:g}, nx {b}" for a, b in ys], fontsize=7)
        ax.set_xlabel("cfl (fraction of the stable time step)")
        ax.set_ylim(-0.5, max(len(ys), 1) - 0.5)
        ax.set_title(prefix + (f", to t = {t_rt}" if prefix == "rayleigh-taylor" else f", to t = {t_bub}"),
                     fontsize=9)
    fig.savefig(os.path.join(out_dir, "two_phase_failure.png"), dpi=130)
    plt.close(fig)
    write_json("two_phase_failure.json",
               {"rows": rows, "t_end": {"rayleigh-taylor": t_rt, "rising-bubble": t_bub},
                "note": "rayleigh-taylor with the harmonic viscosity mean (the arithmetic one "
                        "shrinks the explicit step with the ratio); rising-bubble test 2 is "
                        "Hysing et al.'s case 2 (1000 / 1, viscosity 10 / 0.1, sigma 1.96)",
                "command": "python benchmarks/two_phase_flows.py --only failure-map"
                           + (" --quick" if quick else "")}, out_dir)


def cg_sizes(out_dir, quick):
    """CG iterations against resolution on the density-ratio-1000 column, past the
    1024 coarse blocks where the preconditioner's coarse solve becomes the W-cycle."""
    rows = []
    for nx in ((12, 16) if quick else (40, 80, 160)):
        kw = dict(nx=nx, t_end=0.05 if quick else 0.1)
        setup, _ = build_scene("hydrostatic-column", density_ratio=1000.0, **kw)
        coarse = coarse_correction(setup.case, setup.state, domain=setup.domain,
                                          kernel=setup.kernel)
        m, fail = _run("hydrostatic-column", density_ratio=1000.0, **kw)
        row = {"scene": "hydrostatic-column", "density_ratio": 1000.0, **kw,
               "n_particles": int(setup.state.n), "coarse_blocks": coarse.grid.size,
               "coarse_levels": len(coarse.levels),
               **(fail or {"status": "ok", **{k: m[k] for k in ("steps_total", "cg_iters_mean",
                                                                "cg_iters_max", "cg_not_converged",
                                                                "umax", "wall_s") if k in m}})}
        rows.append(row)
        print("cg-sizes", row, flush=True)
    write_json("cg_column_sizes.json", {
        "rows": rows, "preconditioner": "TwoLevel (default): dense coarse inverse up to 1024 "
        "blocks, the W-cycle beyond",
        "command": "python benchmarks/two_phase_flows.py --only cg-sizes"}, out_dir)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("hydrostatic", "cg", "cg-sizes", "rt", "growth", "droplet",
                                       "bubble", "capillary", "failure-map", "peer"))
    ap.add_argument("--pysph-venv", default=os.path.expanduser("~/.cache/isph_jax_peers/pysph"))
    ap.add_argument("--pysph-from", default=None,
                    help="peer: read PySPH's fronts from the output folder of an earlier "
                         "(possibly stopped) run instead of running it")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=RESULTS)
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    for name, fn in (("hydrostatic", hydrostatic), ("cg", cg), ("cg-sizes", cg_sizes),
                     ("rt", rt), ("growth", growth),
                     ("droplet", droplet), ("bubble", bubble), ("capillary", capillary),
                     ("failure-map", failure_map)):
        if a.only in (None, name):
            fn(a.out, a.quick)
    if a.only in (None, "peer"):
        peer(a.out, a.quick, a.pysph_venv, a.pysph_from)


if __name__ == "__main__":
    main()
