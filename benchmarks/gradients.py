"""Differentiable runs: gradient checks, memory with and without checkpointing, the cost
of a gradient, and vmapped ensembles (issue: differentiable runs).

    python benchmarks/gradients.py [--quick] [--only check|memory|speed|profile|ensemble]

Writes benchmarks/results/gradient_check.json (each check's rel_error against central
finite differences) and benchmarks/results/gradients.json (memory, speed, ensemble).
Memory: XLA's buffer assignment for the compiled reverse-mode program (argument,
output and temporary bytes: what the run needs at its peak), for ``n_steps`` steps of
``tgv``; the checkpointed program is also run and its process peak RSS recorded.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from common import RESULTS, write_json  # noqa: E402

jax.config.update("jax_enable_x64", True)
from isph_jax.metrics import kinetic_energy  # noqa: E402
from isph_jax import compilation  # noqa: E402
from isph_jax import scene_function  # noqa: E402
from isph_jax.differentiable import (Forward, Reverse, ensemble, neighbor_overflow,  # noqa: E402
                                     smoothed_phase_volume, value_and_grad)



NU = "phases.0.mu"  # the tgv's viscosity (rho = 1: mu = nu)
ADJOINT = {"reverse": Reverse(), "forward": Forward()}
C = "solver.shifting.c"  # Xu's C
LID = "box.walls.top.velocity"  # the cavity lid's velocity vector


def _fd(f, x, rel=1e-4):
    h = rel * abs(x)
    return float((f(x + h) - f(x - h)) / (2 * h))


def gradient_checks(quick: bool) -> list[dict]:
    rows = []
    # (i) d KE(step 20) / d nu, tgv nx = 20 (20 CG solves, implicit adjoint)
    fn, th = scene_function("tgv", wrt=(NU,), nx=20, n_steps=20, cg_tol=1e-12)
    plain = lambda t: kinetic_energy(fn(t)[0])  # noqa: E731
    loss = compilation.jit(plain)  # (compiler options go on the outermost jit only)
    g = float(compilation.jit(jax.grad(plain))(th)[NU])
    fd = _fd(lambda nu: loss({NU: nu}), th[NU])
    rows.append({"check": "dKE(step 20)/dnu, tgv nx=20, 20 CG solves", "grad": g, "fd": fd,
                 "rel_error": abs(g - fd) / abs(fd)})
    # (ii) d smoothed phase-1 volume after 50 steps / d shift_c, tg-transport nx = 30, Φ on
    fn, th = scene_function("tg-transport", wrt=(C,), nx=30, n_steps=50)
    plain = lambda t: smoothed_phase_volume(fn(t)[0], eps=1.0 / 30)  # noqa: E731
    loss = compilation.jit(plain)
    g = float(compilation.jit(jax.grad(plain))(th)[C])
    fd = _fd(lambda c: loss({C: c}), th[C])
    rows.append({"check": "dV_smooth(step 50)/dC, tg-transport nx=30, phi correction",
                 "grad": g, "fd": fd, "rel_error": abs(g - fd) / abs(fd)})
    # (iii) lid speed of the cavity: gradient through wall velocities and 10 CG solves
    n = 10
    fn, th = scene_function("cavity", wrt=(LID,), nx=16 if quick else 20, n_steps=n,
                            cg_tol=1e-12)

    def plain(u):  # the lid's speed: its velocity is (u, 0)
        return kinetic_energy(fn({LID: jnp.stack([u, 0.0 * u])})[0])

    loss = compilation.jit(plain)
    u0 = float(th[LID][0])
    g = float(compilation.jit(jax.grad(plain))(u0))
    fd = _fd(loss, u0)
    rows.append({"check": f"dKE(step {n})/d lid_speed, cavity, {n} CG solves", "grad": g,
                 "fd": fd, "rel_error": abs(g - fd) / abs(fd)})
    return rows


def _memory_bytes(compiled) -> dict:
    m = compiled.memory_analysis()
    total = m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
    return {"temp_bytes": int(m.temp_size_in_bytes), "total_bytes": int(total),
            "total_gb": total / 1e9}


def memory(quick: bool) -> dict:
    nx, n_steps, every = (20, 100, 10) if quick else (50, 1000, 20)
    out = {"scene": "tgv", "nx": nx, "n_steps": n_steps}
    for label, ck in (("plain", None), ("checkpointed", every)):
        fn, th = scene_function("tgv", wrt=(NU,), nx=nx, n_steps=n_steps,
                                adjoint=Reverse(checkpoint_every=ck))
        grad = compilation.jit(jax.grad(lambda t: kinetic_energy(fn(t)[0])))
        t0 = time.perf_counter()
        compiled = grad.lower(th).compile()
        out[label] = {"checkpoint_every": ck, "compile_s": time.perf_counter() - t0,
                      **_memory_bytes(compiled)}
    # the forward run must not overflow its neighbour list (it would drop pairs)
    out["neighbor_overflow"] = neighbor_overflow(compilation.jit(fn)(th)[0])
    # run the checkpointed one for real
    t0 = time.perf_counter()
    g = compiled(th)
    jax.block_until_ready(g)
    out["checkpointed"]["run_s"] = time.perf_counter() - t0
    out["checkpointed"]["peak_rss_gb_process"] = resource.getrusage(
        resource.RUSAGE_SELF).ru_maxrss / 1e6
    out["checkpointed"]["grad"] = float(g[NU])
    return out


def _timed(f, *args, reps=3):
    jax.block_until_ready(f(*args))  # compile + warm
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        best = min(best, time.perf_counter() - t0)
    return best


@contextlib.contextmanager
def _stored_intermediates():
    """The reverse pass as it was before 2026-12-17: a plain scan, whose backward pass
    loads every step's stored intermediates (for the comparison only)."""
    import isph_jax.differentiable as d

    def rollout(step, state, *, n_steps, observe=None, carry=None, adjoint=None):
        def body(sc, _):
            return step.apply(*sc), {}
        (final, _), hist = jax.lax.scan(body, (state, step.init(state)), None, length=n_steps)
        return final, hist

    saved, d.rollout = d.rollout, rollout
    try:
        yield
    finally:
        d.rollout = saved


def speed(quick: bool) -> dict:
    """One forward run against one value-and-gradient, side by side in one process:
    reverse mode (the default; with the shift or the neighbours frozen; and with every
    step's intermediates stored, as before), forward mode (one tangent for the one
    parameter; also with the shift or the neighbours frozen).  ``temp_gb``: XLA's
    temporary buffers of the compiled program."""
    nx, n_steps = (20, 20) if quick else (50, 100)
    out = {"scene": "tgv", "nx": nx, "n_steps": n_steps, "modes": {}}
    fn, th = scene_function("tgv", wrt=(NU,), nx=nx, n_steps=n_steps)
    fwd = compilation.jit(lambda t: kinetic_energy(fn(t)[0]))
    out["forward_s"] = _timed(fwd, th)
    for label, frozen, mode in (("reverse", (), "reverse"),
                                ("reverse, intermediates stored (before)", (), "reverse"),
                                ("reverse, shift frozen", ("shift",), "reverse"),
                                ("reverse, neighbours frozen", ("neighbors",), "reverse"),
                                ("forward", (), "forward"),
                                ("forward, shift frozen", ("shift",), "forward"),
                                ("forward, neighbours frozen", ("neighbors",), "forward")):
        with (_stored_intermediates() if "before" in label else contextlib.nullcontext()):
            f2, _ = scene_function("tgv", wrt=(NU,), nx=nx, n_steps=n_steps, frozen=frozen,
                                   adjoint=ADJOINT[mode])
            vg = compilation.jit(value_and_grad(lambda t: kinetic_energy(f2(t)[0]),
                                                adjoint=ADJOINT[mode]))
            temp = vg.lower(th).compile().memory_analysis().temp_size_in_bytes / 1e9
            tg = _timed(vg, th)  # (traced here, inside the context)
            grad = float(vg(th)[1][NU])
        out["modes"][label] = {"value_and_grad_s": tg, "ratio": tg / out["forward_s"],
                               "grad": grad, "temp_gb": temp}
        print("speed", label, f"{tg:.2f} s, {tg / out['forward_s']:.2f}x, {temp:.2f} GB",
              flush=True)
    out["forward_again_s"] = _timed(fwd, th)  # the machine's drift over the run
    # the default's figures under their earlier names
    out["value_and_grad_s"] = out["modes"]["reverse"]["value_and_grad_s"]
    out["ratio"] = out["modes"]["reverse"]["ratio"]
    out["neighbor_overflow"] = neighbor_overflow(compilation.jit(fn)(th)[0])
    return out


def _op_times(f, th, hlo_text, trace_dir) -> dict:
    """Run ``f(th)`` under ``jax.profiler.trace`` and sum the XLA ops' durations by the
    ``op_name`` the HLO gives them: the forward sweep (with what it stores) against the
    backward sweep (``transpose(...)``), and the 12 largest op kinds."""
    import collections
    import glob
    import gzip
    import re
    import shutil

    names = {m.group(1): m.group(2) for m in re.finditer(
        r'^\s*(?:ROOT )?%?([\w.\-]+) = .*?op_name="([^"]+)"', hlo_text, re.M)}
    shutil.rmtree(trace_dir, ignore_errors=True)
    with jax.profiler.trace(trace_dir, create_perfetto_trace=True):
        jax.block_until_ready(f(th))
    events = json.load(gzip.open(sorted(glob.glob(f"{trace_dir}/**/*.trace.json.gz",
                                                  recursive=True))[-1]))["traceEvents"]
    by = collections.Counter()
    sweep = collections.Counter()
    for e in events:
        if e.get("ph") != "X" or e["name"].startswith(("ThunkExecutor", "$")):
            continue
        op = names.get(e["name"], "")
        side = "backward" if "transpose(" in op else "forward"
        sweep[side] += e.get("dur", 0) / 1e6
        kind = op.rsplit("/", 1)[-1] if op else re.sub(r"\.\d+$", "", e["name"])
        by[f"{side}: {kind}"] += e.get("dur", 0) / 1e6
    return {"forward_sweep_s": sweep["forward"], "backward_sweep_s": sweep["backward"],
            "largest_ops_s": dict(by.most_common(12))}


def profile(quick: bool) -> dict:
    """Where a reverse pass spends its time: the XLA op times of reverse mode on tgv
    (KE after ``n_steps`` in nu), for the default program and the one that stores every
    step's intermediates, beside a plain forward run's."""
    import tempfile

    nx, n_steps = (20, 10) if quick else (50, 20)
    out = {"scene": "tgv", "nx": nx, "n_steps": n_steps}
    fn, th = scene_function("tgv", wrt=(NU,), nx=nx, n_steps=n_steps)
    programs = [("forward run", contextlib.nullcontext, None),
                ("reverse", contextlib.nullcontext, "reverse"),
                ("reverse, intermediates stored (before)", _stored_intermediates, "reverse")]
    with tempfile.TemporaryDirectory() as tmp:
        for label, context, mode in programs:
            with context():
                f2, _ = scene_function("tgv", wrt=(NU,), nx=nx, n_steps=n_steps)
                loss = lambda t: kinetic_energy(f2(t)[0])  # noqa: E731
                f = compilation.jit(loss if mode is None else
                                    value_and_grad(loss, adjoint=ADJOINT[mode]))
                hlo = f.lower(th).compile().as_text()
                jax.block_until_ready(f(th))
                out[label] = _op_times(f, th, hlo, os.path.join(tmp, "trace"))
            print("profile", label, {k: v for k, v in out[label].items()
                                     if k != "largest_ops_s"}, flush=True)
    return out


def ensembles(quick: bool) -> dict:
    nx, n_steps, b = (16, 10, 4) if quick else (30, 50, 8)
    fn, th = scene_function("tgv", wrt=(NU,), nx=nx, n_steps=n_steps)
    f1 = compilation.jit(lambda t: kinetic_energy(fn(t)[0]))
    nus = jnp.linspace(0.005, 0.02, b)
    t_single = sum(_timed(f1, {NU: nu}, reps=1) for nu in nus)
    fb = ensemble(lambda s: kinetic_energy(fn(s)[0]), devices=jax.devices()[:1])
    t_batch = _timed(fb, {NU: nus}, reps=1)
    overflow = any(neighbor_overflow(compilation.jit(fn)({NU: nu})[0]) for nu in nus)
    return {"scene": "tgv", "nx": nx, "n_steps": n_steps, "batch": b, "neighbor_overflow": overflow,
            "separate_total_s": t_single, "vmapped_total_s": t_batch,
            "per_member_separate_s": t_single / b, "per_member_vmapped_s": t_batch / b,
            "vmapped_over_separate": t_batch / t_single}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="reduced sizes (the test suite's run)")
    ap.add_argument("--only", choices=("check", "memory", "speed", "profile", "ensemble"))
    ap.add_argument("--out", default=None, help="results folder (default benchmarks/results)")
    a = ap.parse_args(argv)
    kw = {} if a.out is None else {"out_dir": a.out}
    paths = []
    if a.only in (None, "check"):
        rows = gradient_checks(a.quick)
        for r in rows:
            print(f"{r['check']}: grad {r['grad']:.10g} fd {r['fd']:.10g} rel {r['rel_error']:.2e}")
        paths.append(write_json("gradient_check.json", {"fd_relative_step": 1e-4, "checks": rows},
                                **kw))
    res = {}
    if a.only in (None, "memory"):
        res["memory"] = memory(a.quick)
        print("memory", res["memory"])
    if a.only in (None, "speed"):
        res["speed"] = speed(a.quick)
        print("speed", res["speed"])
    if a.only in (None, "profile"):
        res["profile"] = profile(a.quick)
    if a.only in (None, "ensemble"):
        res["ensemble"] = ensembles(a.quick)
        print("ensemble", res["ensemble"])
    if res:
        path = os.path.join(a.out or RESULTS, "gradients.json")
        if a.only is not None and os.path.exists(path):  # one block re-run: keep the others
            with open(path) as f:
                old = json.load(f)
            res = {**{k: old[k] for k in ("memory", "speed", "profile", "ensemble")
                      if k in old}, **res}
        paths.append(write_json("gradients.json", res, **kw))
    return paths


if __name__ == "__main__":
    main()
