"""What a gradient through a run costs: reverse-mode memory with and without
checkpointing, the time of a gradient against a forward run per mode, where that time
goes (XLA op times), and vmapped ensembles against separate runs.

    python benchmarks/gradient_cost.py [--only memory|speed|profile|ensemble] [--quick]

Memory: XLA's buffer assignment for the compiled reverse-mode program (argument, output
and temporary bytes: what the run needs at its peak), for ``n_steps`` steps of ``tgv``;
the checkpointed program is also run and its process peak RSS recorded.  Writes
``gradients.json`` (each part merged into the file).  Whether the gradients are right:
``gradient_check.py``.
"""
from __future__ import annotations

import contextlib
import json
import os
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np

from common import cli, read_json, write_json

jax.config.update("jax_enable_x64", True)
from isph_jax import compilation, scene_function  # noqa: E402
from isph_jax.differentiable import (Forward, Reverse, ensemble, neighbor_overflow,  # noqa: E402
                                     value_and_grad)
from isph_jax.metrics import kinetic_energy  # noqa: E402

NU = "phases.0.mu"  # the tgv's viscosity (rho = 1: mu = nu)
ADJOINT = {"reverse": Reverse(), "forward": Forward()}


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


def _part(name, fn):
    def run(a):
        r = fn(a.quick)
        print(name, r)
        old = read_json("gradients.json", a.out) or {}
        res = {**{k: v for k, v in old.items() if k != "provenance"}, name: r}
        return write_json("gradients.json", res, a.out)
    return run


def main(argv=None):
    return cli(__doc__, {"memory": _part("memory", memory), "speed": _part("speed", speed),
                         "profile": _part("profile", profile),
                         "ensemble": _part("ensemble", ensembles)}, argv)


if __name__ == "__main__":
    main()
