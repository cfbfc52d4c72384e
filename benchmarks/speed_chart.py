"""What the speed-against-accuracy charts share: running a peer code's script in its own
virtual environment, keeping the faster of two runs, and the error-against-wall-time
chart.  Not a study of its own: ``speed_accuracy.py``, ``speed_accuracy_cavity.py`` and
``head_to_head.py`` use it.

Peers: PySPH 1.0b2 (``peers/pysph_*.py`` in PySPH's environment,
``peers/install_pysph.sh``; wall time = its "Run took", after its Cython build and one
short warm-up run per scheme: a fresh install builds code inside the first run's timed
loop) and JAX-SPH 0.1.0 (``peers/jaxsph_*.py`` in its environment,
``peers/install_jaxsph.sh``, on a checkout of its repository at tag v0.1.0; wall time =
its printed loop time after its warm-up compilation; the relaxation run is reported as
``relax_s``).  A peer whose environment is not there is skipped, and the JSON says so.
"""
from __future__ import annotations

import json
import os
import subprocess
import tempfile

from common import PEERS, pyplot

plt = pyplot()

DEFAULT_PYSPH = os.path.expanduser("~/.cache/isph_jax_peers/pysph")
DEFAULT_JAXSPH = os.path.expanduser("~/.cache/isph_jax_peers/jaxsph")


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


def peer_options(ap, *, nx: str, peer_nx: str):
    """The peers' command-line options, with the chart's default resolutions."""
    ap.add_argument("--nx", default=nx, help=f"this engine's resolutions (default {nx})")
    ap.add_argument("--peer-nx", default=peer_nx, help=f"the peers' (default {peer_nx})")
    ap.add_argument("--pysph-venv", default=DEFAULT_PYSPH)
    ap.add_argument("--jaxsph-venv", default=DEFAULT_JAXSPH)
    ap.add_argument("--jaxsph-checkout", default=None)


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
