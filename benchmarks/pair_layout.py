"""Does a tighter pair layout or float32 make a step cheaper on this CPU?

    python benchmarks/pair_layout.py [--nx 100] [--rounds 3] [--steps 60] [--quick]

tgv at ``--nx`` (float64 defaults) against, in interleaved rounds in one process:
  * ``compacted``: the neighbour refresh replaced (``Case.stages``:
    ``Replace("neighbors", ...)``) by one that computes the pair geometry on jax-md's
    padded slots, then keeps only the pairs inside the kernel support, packed into
    ``K_c`` slots (a per-row cumulative sum and one scatter), so every later pair sum
    and CG product runs over ``K_c`` instead of ``K`` slots; ``K_c`` = 1.2 x the most
    real pairs of any particle after a 20-step warm-up;
  * ``float32``: ``dtype="float32"`` (the CG tolerance stays 1e-6).
Per-step times are the best of ``--steps``-step simulations after compilation, one per
variant per round; the final kinetic energies show the variants compute the same run
(float32 to its precision).  Writes ``pair_layout.json``.
"""
from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from common import cli, write_json

import isph_jax as ij  # noqa: E402
from isph_jax.metrics import kinetic_energy  # noqa: E402
from isph_jax.operators import pair_geometry  # noqa: E402
from isph_jax.stages import Stage  # noqa: E402
from isph_jax.state import Pairs  # noqa: E402


def compacted_refresh(ctx, *, slots):
    """The neighbour refresh with the pairs inside the support packed into ``slots``."""
    slots = int(slots)

    def apply(state, count, links):
        nbrs = ctx.neighbors.update(state.nbrs, state.x)
        p = pair_geometry(state.x, nbrs.idx, domain=ctx.domain, kernel=ctx.kernel)
        n, k = p.mask.shape
        pos = jnp.where(p.mask, jnp.cumsum(p.mask, axis=1) - 1, slots)
        pos = jnp.minimum(pos, slots)  # a row with more real pairs than slots drops them
        rows = jnp.arange(n)[:, None]
        src = jnp.broadcast_to(jnp.arange(k, dtype=jnp.int32), (n, k))
        order = jnp.zeros((n, slots + 1), jnp.int32).at[rows, pos].set(src)[:, :slots]
        pad = jnp.argmin(p.mask, axis=1)[:, None]  # a masked slot of the row
        order = jnp.where(jnp.arange(slots)[None] < p.mask.sum(1, keepdims=True), order, pad)

        def take(a):
            return jnp.take_along_axis(a, order if a.ndim == 2 else order[..., None], axis=1)

        pairs = Pairs(j=take(p.j), mask=take(p.mask), xij=take(p.xij), r=take(p.r),
                      w=take(p.w), gw=take(p.gw))
        rebuilt = jnp.any(nbrs.reference_position != state.nbrs.reference_position)
        return state.replace(nbrs=nbrs, pairs=pairs), count + rebuilt.astype(jnp.int32)

    return Stage(name="neighbors", apply=apply, init=lambda s: jnp.asarray(0, jnp.int32),
                 observe=lambda count: {"rebuilds": count})


def real_pairs_max(setup, state) -> int:
    p = pair_geometry(state.x, state.nbrs.idx, domain=setup.domain, kernel=setup.kernel)
    return int(np.asarray(p.mask).sum(axis=1).max())


def timed(setup, steps):
    ij.simulate(setup, n_steps=steps, save_every=steps)  # compile
    t0 = time.perf_counter()
    res = ij.simulate(setup, n_steps=steps, save_every=steps)
    jax.block_until_ready(res.state.x)
    return (time.perf_counter() - t0) / steps, res


def run(a):
    if a.quick:
        a.nx, a.rounds, a.steps = 24, 1, 10
    base, _ = ij.build_scene("tgv", nx=a.nx)
    warm = ij.simulate(base, n_steps=20, save_every=20).state
    real = real_pairs_max(base, warm)
    slots = int(np.ceil(1.2 * real))
    compact = ij.build(base.case.replace(
        stages=[ij.Replace("neighbors", compacted_refresh, params={"slots": slots})]))
    f32, _ = ij.build_scene("tgv", nx=a.nx, dtype="float32")
    variants = {"default": base, "compacted": compact, "float32": f32}
    times = {k: [] for k in variants}
    ke = {}
    for _ in range(a.rounds):
        for name, setup in variants.items():
            t, res = timed(setup, a.steps)
            times[name].append(1e3 * t)
            ke[name] = float(kinetic_energy(res.state))
            print(name, f"{1e3 * t:.2f} ms/step", flush=True)
    best = {k: min(v) for k, v in times.items()}
    out = {"nx": a.nx, "n": int(base.state.n), "slots_padded": int(base.state.nbrs.max_occupancy),
           "real_pairs_max": real, "slots_compacted": slots, "steps": a.steps,
           "ms_per_step": times, "best_ms_per_step": best,
           "ratio_to_default": {k: best[k] / best["default"] for k in best},
           "final_ke": ke,
           "command": f"python benchmarks/pair_layout.py --nx {a.nx} --rounds {a.rounds} "
                      f"--steps {a.steps}"}
    print(out["ratio_to_default"], flush=True)
    write_json("pair_layout.json", out, a.out)


def _options(ap):
    ap.add_argument("--nx", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=60)


def main(argv=None):
    return cli(__doc__, {"pair-layout": run}, argv, options=_options)


if __name__ == "__main__":
    main()
