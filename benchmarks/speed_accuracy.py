"""Speed against accuracy: the Taylor–Green vortex (Re = 100, to t = 1), this engine and
its peers side by side, in one run on one machine; ``--case cavity``: the lid-driven
cavity (Re = 100, to t = 10) against Ghia et al. (1982).

    python benchmarks/speed_accuracy.py [--quick]
        [--pysph-venv DIR] [--jaxsph-venv DIR --jaxsph-checkout DIR] [--peer-nx 25,50,100]
    python benchmarks/speed_accuracy.py --case cavity [--quick] [--pysph-venv DIR]
        [--jaxsph-venv DIR --jaxsph-checkout DIR]

Cavity: this engine's ``cavity`` at its defaults and PySPH's ``cavity`` example (its
transport-velocity default ``tvf`` and ``edac``, through ``peers/pysph_cavity.py``), nx
in {25, 50}, both run to the same t = 10 (PySPH's example end time; this engine's
steady-state stop is switched off), errors = RMS of u(0.5, y) and v(x, 0.5) at Ghia's 17
points; and JAX-SPH's cavity recipe (``validation/ldc2d.sh``: a relaxation, then
transport-velocity WCSPH from the relaxed state, through ``peers/jaxsph_cavity.py``),
run to the same t = 10 instead of its t = 20.
Writes ``speed_accuracy_cavity.json/.png``.

Points (each with its code, method, nx, error and wall time):
  * this engine, Xu shifting, float64 and float32, Xu shifting swept in 4 random
    classes (``shift_classes=4``, float64: the lattice start's symmetry broken, see
    ``solver_study.py --only shift-sweep``), without shifting (float64), and with Xu
    shifting but the Jacobi-only CG preconditioner (float64: what the two-level
    preconditioner saves), nx in {25, 50, 100} (``--nx``), and the three Xu variants
    also at nx = 141 (twice the particles of nx = 100, four times the cost: the viscous
    step limit falls as h^2); wall time = the scanned run after compilation
    (``compile_s`` separately);
  * PySPH 1.0b2: ISPH + Xu shifting (its ``taylor_green`` example with ``--scheme isph
    --shift-freq 1 --shift-kind simple``) and EDAC (``--scheme edac``), through
    ``peers/pysph_tgv.py`` in PySPH's own virtual environment
    (``peers/install_pysph.sh``); wall time = its "Run took" (after its Cython build,
    and after one short warm-up run per scheme: a fresh install builds code inside the
    first run's timed loop);
  * JAX-SPH 0.1.0: transport-velocity WCSPH (``solver.tvf=1.0``) from a relaxed start,
    through ``peers/jaxsph_tgv.py`` in its own environment (``peers/install_jaxsph.sh``)
    on a checkout of its repository at tag v0.1.0; wall time = its printed loop time
    after its warm-up compilation; the relaxation run is reported as ``relax_s``.
  * this engine's points and PySPH ISPH's are run twice, before and after the other
    peers, and keep the faster run (``runs`` lists both): the machine is shared and its
    speed drifts by up to 2x during the hour the chart takes (measured 2026-12-15: this
    engine's nx = 25 / 50 rows at 0.76 / 4.16 s in the chart, 0.31 / 2.16 s ten minutes
    after it);
  * head to head (``head_to_head`` in the JSON): the speed goal's ratio at nx = 50,
    ``--repeats`` interleaved rounds of this engine (float64, float32) and PySPH's ISPH,
    each round's PySPH / this-engine wall-time ratio and their median.
Peers whose environment is not given (or not installed) are skipped and the JSON says
so.  ``--quick`` runs this engine only, small (nx 16, t = 0.1): it is what the test
suite runs so the script cannot rot.

Errors: ``vel_l1_error`` = mean | |u| - |u_exact| | / mean |u_exact| (PySPH's measure)
and ``umax_rel_error`` = | max |u| / exact - 1 |, both at t_end; ``umax_rms_error`` = the
RMS of the signed u_max error at t = 0.1, 0.2, ..., 1 (every code: the u_max error at
t_end alone swings by tenths of a percent with the moment it is read, in PySPH's
ISPH as in this engine).
Writes ``speed_accuracy.json`` and ``speed_accuracy.png`` under ``--out``.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

from common import RESULTS, TGV_PLAIN, write_json  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from isph_jax import run_scene  # noqa: E402

PEERS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "peers")
DEFAULT_PYSPH = os.path.expanduser("~/.cache/isph_jax_peers/pysph")
DEFAULT_JAXSPH = os.path.expanduser("~/.cache/isph_jax_peers/jaxsph")

ENGINE_VARIANTS = (  # (label, params)
    ("ISPH + Xu, float64", {"shifting": "xu", "dtype": "float64"}),
    ("ISPH + Xu, float32", {"shifting": "xu", "dtype": "float32"}),
    ("ISPH + Xu, 4-class sweep, float64",
     {"shifting": "xu", "dtype": "float64", "shift_classes": 4}),
    ("ISPH, no shifting, float64", {"shifting": "none", "dtype": "float64"}),
    ("ISPH + Xu, Jacobi-only CG, float64",
     {"shifting": "xu", "dtype": "float64", "preconditioner": "jacobi"}),
)
REFERENCE_MAX_NX = 100  # the last two variants (references) only up to this nx
MAIN_VARIANTS = 3  # the first three run at every nx


def engine_points(nxs, t_end):
    rows = []
    for nx in nxs:
        variants = ENGINE_VARIANTS[:MAIN_VARIANTS] if nx > REFERENCE_MAX_NX else ENGINE_VARIANTS
        for label, prm in variants:
            _, m = run_scene("tgv", nx=nx, t_end=t_end, figures=False, **prm)
            row = {"code": "isph-jax", "method": label, "nx": nx,
                   "n_particles": m["n_particles"], "steps": m["steps_total"], "dt": m["dt"],
                   "t_end": m["t_end"], "vel_l1_error": m["vel_l1_error"],
                   "umax_rel_error": m["umax_rel_error"],
                   "umax_rms_error": m["umax_rms_error"], "wall_s": m["wall_s"],
                   "compile_s": m["compile_s"], "cg_iters_mean": m["cg_iters_mean"]}
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def cavity_points(nxs, t_end):
    rows = []
    for nx in nxs:
        _, m = run_scene("cavity", re=100.0, nx=nx, t_end=t_end, steady_tol=0.0, figures=False)
        row = {"code": "isph-jax", "method": "ISPH + Xu, float64 (defaults)", "nx": nx,
               "n_particles": m["n_particles"], "steps": m["steps_total"], "t_end": m["t_end"],
               **{k: m[k] for k in ("ghia_u_rms", "ghia_v_rms", "ghia_u_max", "ghia_v_max",
                                    "wall_s", "compile_s")}}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def cavity_main(a):
    t_end = 0.5 if a.quick else 10.0
    nxs = [16] if a.quick else [int(v) for v in a.nx.split(",")]
    rows = cavity_points(nxs, t_end)
    skipped = {}
    ghia = os.path.join(os.path.dirname(os.path.dirname(PEERS)), "isph_jax", "scenes",
                        "ghia1982.json")
    peer_nxs = [int(v) for v in a.peer_nx.split(",")]
    if a.quick:
        skipped["peers"] = "--quick runs this engine only"
    else:
        if _installed(a.pysph_venv, "pysph"):
            rows += pysph_points(a.pysph_venv, "pysph_cavity.py",
                                 {"tvf": "transport-velocity WCSPH", "edac": "EDAC"},
                                 peer_nxs, ("--tf", str(t_end), "--ghia", ghia))
        else:
            skipped["PySPH"] = f"no PySPH in {a.pysph_venv} (benchmarks/peers/install_pysph.sh)"
        rows += jaxsph_points(a, "jaxsph_cavity.py", peer_nxs,
                              ("--tf", str(t_end), "--ghia", ghia), skipped)
    os.makedirs(a.out, exist_ok=True)
    write_json("speed_accuracy_cavity.json", {"case": {"scene": "cavity", "re": 100.0, "t_end": t_end},
                                              "rows": rows, "skipped": skipped}, out_dir=a.out)
    plot(rows, os.path.join(a.out, "speed_accuracy_cavity.png"),
         panels=(("ghia_u_rms", "RMS error vs Ghia, u(0.5, y)"),
                 ("ghia_v_rms", "RMS error vs Ghia, v(x, 0.5)")),
         title=f"lid-driven cavity Re = 100, t = {t_end:g}")


def _peer(cmd, timeout):
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[:3])}...: exit {out.returncode}: {out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def pysph_points(venv, script, methods, nxs, args=()):
    """Run ``peers/SCRIPT`` in PySPH's environment for every nx and scheme;
    ``methods``: {scheme: label}; ``args``: more arguments of the script."""
    py = os.path.join(venv, "bin", "python")
    # one short warm-up run per scheme first: a fresh PySPH environment builds part of
    # its generated code inside the first run's timed loop (measured: ISPH nx = 25 took
    # 8.5 s on the first run, 1.4 s on the next), as this engine's compilation is not
    # timed either
    short = list(args)
    short[short.index("--tf") + 1] = "0.05"
    for scheme in methods:
        _peer([py, os.path.join(PEERS, script), "--scheme", scheme, "--nx", str(min(nxs)),
               *short], timeout=7200)
    rows = []
    for nx in nxs:
        for scheme, label in methods.items():
            row = _peer([py, os.path.join(PEERS, script), "--scheme", scheme, "--nx", str(nx),
                         *args], timeout=7200)
            row["method"] = label
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def jaxsph_points(a, script, nxs, args, skipped):
    """Run ``peers/SCRIPT`` (a relaxation, then the run with ``args``) in JAX-SPH's
    environment for every nx, or say in ``skipped`` why not."""
    if not (a.jaxsph_checkout and _installed(a.jaxsph_venv, "jax_sph")):
        skipped["JAX-SPH"] = ("needs --jaxsph-checkout (its repository at v0.1.0) and "
                              f"JAX-SPH in {a.jaxsph_venv} (benchmarks/peers/install_jaxsph.sh)")
        return []
    py = os.path.join(a.jaxsph_venv, "bin", "python")
    rows = []
    for nx in nxs:
        with tempfile.TemporaryDirectory() as work:
            base = [py, os.path.join(PEERS, script), "--checkout",
                    os.path.abspath(a.jaxsph_checkout), "--nx", str(nx), "--work", work]
            relax = _peer(base + ["--stage", "relax"], timeout=7200)
            row = _peer(base + ["--stage", "run", *args], timeout=7200)
        row.update(method="transport-velocity WCSPH (relaxed start)", relax_s=relax["relax_s"])
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def carried_rows(path, code):
    """The rows of ``code`` in an earlier ``speed_accuracy.json``, each marked with the
    date it was measured (``carried_from``): a peer's points do not depend on this
    engine's defaults, and its wall times are of that run (not comparable with this
    run's to better than the machine's drift)."""
    old = json.load(open(path))
    date = old["provenance"]["date"]
    return [{**r, "carried_from": r.get("carried_from", date)} for r in old["rows"]
            if r["code"] == code]


# the head-to-head's variants: the two defaults, and the paper's plain ISPH, whose step
# (0.25 h / U, 200 steps at nx = 50) is PySPH's: the same work per run
HEAD_TO_HEAD = (*ENGINE_VARIANTS[:2],
                ("ISPH + Xu, float64, the paper's plain ISPH", {"shifting": "xu", **TGV_PLAIN}))


def head_to_head(pysph_venv, *, nx, t_end, repeats):
    """The speed goal's ratio, measured interleaved: ``repeats`` rounds of (this engine
    float64, float32, the plain ISPH float64, PySPH ISPH + Xu) at the same nx, so that the machine's drift
    during the long chart run (a shared machine) affects both codes alike.  Reports every
    wall time, and the median of the per-round ratios PySPH / this engine."""
    py = os.path.join(pysph_venv, "bin", "python")
    rounds = []
    for k in range(repeats):
        r = {}
        for label, prm in HEAD_TO_HEAD:
            _, m = run_scene("tgv", nx=nx, t_end=t_end, figures=False, **prm)
            r[label] = m["wall_s"]
        peer = _peer([py, os.path.join(PEERS, "pysph_tgv.py"), "--scheme", "isph", "--nx",
                      str(nx), "--tf", str(t_end)], timeout=7200)
        r["PySPH ISPH + Xu shifting"] = peer["wall_s"]
        rounds.append(r)
        print("head-to-head", k, json.dumps(r), flush=True)
    out = {"nx": nx, "t_end": t_end, "rounds": rounds}
    for label, _ in HEAD_TO_HEAD:
        ratios = sorted(r["PySPH ISPH + Xu shifting"] / r[label] for r in rounds)
        out[f"pysph_over_ours {label}"] = {"per_round": ratios,
                                           "median": ratios[len(ratios) // 2]}
    return out


RUN_KEYS = ("vel_l1_error", "umax_rel_error", "umax_rms_error", "wall_s")


def keep_faster(rows, again):
    """Rows with a second run in ``again`` (same code, method and nx) keep the smaller
    wall time; both runs are listed in ``runs``.  The errors stay the first run's (this
    engine's runs are bitwise repeatable; PySPH's ISPH is not, its PPE solve adds random
    numbers to the matrix, so its two runs also show its own run-to-run spread)."""
    index = {(r["code"], r["method"], r["nx"]): r for r in again}
    out = []
    for r in rows:
        r2 = index.get((r["code"], r["method"], r["nx"]))
        if r2 is not None:
            r = {**r, "runs": [{k: x[k] for k in RUN_KEYS} for x in (r, r2)],
                 "wall_s": min(r["wall_s"], r2["wall_s"])}
        out.append(r)
    return out


def _installed(venv, module):
    py = os.path.join(venv, "bin", "python")
    return os.path.exists(py) and subprocess.run([py, "-c", f"import {module}"],
                                                 capture_output=True).returncode == 0


STYLE = {  # (code, method prefix) -> marker, colour
    ("isph-jax", "ISPH + Xu, float64"): ("o", "#1565c0"),
    ("isph-jax", "ISPH + Xu, float32"): ("s", "#42a5f5"),
    ("isph-jax", "ISPH + Xu, 4-class"): ("d", "#00897b"),
    ("isph-jax", "ISPH, no shifting"): ("x", "#90a4ae"),
    ("isph-jax", "ISPH + Xu, Jacobi"): ("o", "#9fa8da"),
    ("PySPH 1.0b2", "ISPH"): ("^", "#e53935"),
    ("PySPH 1.0b2", "EDAC"): ("v", "#fb8c00"),
    ("PySPH 1.0b2", "transport"): ("P", "#8e24aa"),
    ("JAX-SPH 0.1.0", "transport"): ("D", "#43a047"),
}


def plot(rows, path, *, panels, title):
    """Error against wall time, log-log, one line per (code, method) labelled by nx;
    ``panels``: ((row key, axis label), ...), one subplot each."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.8),
                             layout="constrained")
    groups = {}
    for r in rows:
        groups.setdefault((r["code"], r["method"]), []).append(r)
    for ax, (key, name) in zip(axes, panels):
        for (code, method), pts in groups.items():
            marker, colour = next((v for (c, m), v in STYLE.items()
                                   if c == code and method.startswith(m)), ("*", "k"))
            pts = sorted((r for r in pts if r.get(key) is not None), key=lambda r: r["nx"])
            xs = [max(r["wall_s"], 1e-3) for r in pts]
            ys = [max(r[key], 1e-5) for r in pts]
            carried = sorted({r["carried_from"] for r in pts if "carried_from" in r})
            ax.plot(xs, ys, marker=marker, color=colour, label=f"{code}: {method}"
                    + (f" (run {', '.join(carried)})" if carried else ""))
            for r, x, y in zip(pts, xs, ys):
                ax.annotate(str(r["nx"]), (x, y), textcoords="offset points", xytext=(4, 3),
                            fontsize=7, color=colour)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time after compilation [s]")
        ax.set_ylabel(name)
        ax.set_title(f"{title} (labels: nx)")
        ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, loc="outside lower center", ncol=4)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=RESULTS)
    ap.add_argument("--case", default="tgv", choices=("tgv", "cavity"))
    ap.add_argument("--nx", default=None, help="default 25,50,100,141 (tgv) / 25,50 (cavity)")
    ap.add_argument("--peer-nx", default=None, help="default 25,50,100 (tgv) / 25,50 (cavity)")
    ap.add_argument("--pysph-venv", default=DEFAULT_PYSPH)
    ap.add_argument("--jaxsph-venv", default=DEFAULT_JAXSPH)
    ap.add_argument("--jaxsph-checkout", default=None)
    ap.add_argument("--carry-jaxsph", action="store_true",
                    help="without JAX-SPH's environment, keep its rows of the earlier JSON")
    ap.add_argument("--only-head-to-head", action="store_true",
                    help="re-run the nx = 50 head-to-head alone into the existing JSON")
    ap.add_argument("--repeats", type=int, default=3,
                    help="rounds of the interleaved nx = 50 head-to-head with PySPH (tgv)")
    a = ap.parse_args(argv)
    peer_nx = "25,50,100" if a.case == "tgv" else "25,50"
    a.nx = a.nx or ("25,50,100,141" if a.case == "tgv" else peer_nx)
    a.peer_nx = a.peer_nx or peer_nx
    if a.case == "cavity":
        return cavity_main(a)
    t_end = 0.1 if a.quick else 1.0
    if a.only_head_to_head:
        path = os.path.join(a.out, "speed_accuracy.json")
        old = {k: v for k, v in json.load(open(path)).items() if k != "provenance"}
        old["head_to_head"] = head_to_head(a.pysph_venv, nx=50, t_end=t_end,
                                           repeats=a.repeats)
        old["head_to_head"]["run"] = "alone, after the rows (--only-head-to-head)"
        write_json("speed_accuracy.json", old, out_dir=a.out)
        return
    nxs = [16] if a.quick else [int(v) for v in a.nx.split(",")]
    peer_nxs = [int(v) for v in a.peer_nx.split(",")]
    rows = engine_points(nxs, t_end)
    skipped, ratio = {}, None
    if a.quick:
        skipped["peers"] = "--quick runs this engine only"
    else:
        if _installed(a.pysph_venv, "pysph"):
            rows += pysph_points(a.pysph_venv, "pysph_tgv.py",
                                 {"isph": "ISPH + Xu shifting", "edac": "EDAC"}, peer_nxs,
                                 ("--tf", str(t_end)))
            ratio = head_to_head(a.pysph_venv, nx=50, t_end=t_end, repeats=a.repeats)
        else:
            skipped["PySPH"] = f"no PySPH in {a.pysph_venv} (benchmarks/peers/install_pysph.sh)"
        rows += jaxsph_points(a, "jaxsph_tgv.py", peer_nxs, ("--tf", str(t_end)), skipped)
        if a.carry_jaxsph and "JAX-SPH" in skipped:
            rows += carried_rows(os.path.join(a.out, "speed_accuracy.json"), "JAX-SPH 0.1.0")
            skipped["JAX-SPH"] += "; its rows are carried from the earlier run (carried_from)"
        # a second pass, after the peers, of this engine and of PySPH's ISPH (the
        # front the goal is measured against): each point keeps its faster run
        again = engine_points(nxs, t_end)
        if ratio is not None:
            again += pysph_points(a.pysph_venv, "pysph_tgv.py", {"isph": "ISPH + Xu shifting"},
                                  peer_nxs, ("--tf", str(t_end)))
        rows = keep_faster(rows, again)
    os.makedirs(a.out, exist_ok=True)
    write_json("speed_accuracy.json", {"case": {"scene": "tgv", "re": 100.0, "t_end": t_end},
                                       "rows": rows, "head_to_head": ratio,
                                       "skipped": skipped}, out_dir=a.out)
    plot(rows, os.path.join(a.out, "speed_accuracy.png"),
         panels=(("vel_l1_error", "velocity L1 error"), ("umax_rel_error", "u_max error"),
                 ("umax_rms_error", "u_max error, RMS over t = 0.1, ..., 1")),
         title=f"Taylor–Green Re = 100, t = {t_end:g}")


if __name__ == "__main__":
    main()
