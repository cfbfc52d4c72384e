"""A density jump under gravity (the hydrostatic column), and the pressure solve's cost
against the density ratio and the resolution, measured.

    python benchmarks/density_jump.py [--only hydrostatic|cg|cg-sizes] [--quick]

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
* ``cg-sizes``: CG iterations against resolution on the density-ratio-1000 column
  (nx = 40, 80, 160), past the coarse hierarchy's 1024 blocks.  ``cg_column_sizes.json``.
"""
from __future__ import annotations

from common import cli, command, run_or_fail, write_json

from isph_jax import Replace, build_scene
from isph_jax.api import resolve_case
from isph_jax.setup import coarse_correction


COLUMN_KEYS = ("n_fluid", "steps_total", "dt", "umax_end", "umax_max", "pressure_l2_error",
               "changed_phase", "interface_offset_dx", "interface_offset_max_dx",
               "cg_iters_mean", "cg_iters_max", "wall_s")


def one_density(ctx):
    """The projection with the one-density pressure gradient ``(1/rho_i) grad p`` instead
    of the pair density: a chain edit (``Replace("project", one_density)``)."""
    return ctx.chain["project"].remake(variable_density=False)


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
                m, fail = run_or_fail(case)
                row = {"gradient": form, "density_ratio": ratio, "nx": nx,
                       **(fail or {"status": "ok", **{k: m[k] for k in COLUMN_KEYS}})}
                rows.append(row)
                print("hydrostatic", row, flush=True)
    write_json("hydrostatic.json", {"scene": "hydrostatic-column", "t_end": 1.0, "rows": rows,
                                    "command": command("density_jump.py", "--only", "hydrostatic")},
               out_dir)
    return rows


def cg(out_dir, quick):
    ratios = (1.0, 10.0, 1000.0) if quick else (1.0, 2.0, 10.0, 100.0, 1000.0)
    rows = []
    for ratio in ratios:
        for scene, kw in (("rayleigh-taylor", dict(nx=16 if quick else 30, t_end=0.5 if quick else 1.0,
                                                    viscosity_mean="harmonic")),
                          ("hydrostatic-column", dict(nx=16 if quick else 40, t_end=0.5 if quick else 1.0))):
            m, fail = run_or_fail(scene, density_ratio=ratio, **kw)
            row = {"scene": scene, "density_ratio": ratio, **kw,
                   **(fail or {"status": "ok", **{k: m[k] for k in ("steps_total", "cg_iters_mean",
                                                                    "cg_iters_max", "cg_not_converged",
                                                                    "umax", "wall_s")
                                                  if k in m}})}
            rows.append(row)
            print("cg", row, flush=True)
    write_json("cg_density_ratio.json", {"rows": rows, "preconditioner": "TwoLevel (default)",
                                         "command": command("density_jump.py", "--only", "cg")},
               out_dir)
    return rows


def cg_sizes(out_dir, quick):
    """CG iterations against resolution on the density-ratio-1000 column, past the
    1024 coarse blocks where the preconditioner's coarse solve becomes the W-cycle."""
    rows = []
    for nx in ((12, 16) if quick else (40, 80, 160)):
        kw = dict(nx=nx, t_end=0.05 if quick else 0.1)
        setup, _ = build_scene("hydrostatic-column", density_ratio=1000.0, **kw)
        coarse = coarse_correction(setup.case, setup.state, domain=setup.domain,
                                          kernel=setup.kernel)
        m, fail = run_or_fail("hydrostatic-column", density_ratio=1000.0, **kw)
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
        "command": command("density_jump.py", "--only", "cg-sizes")}, out_dir)
    return rows


def main(argv=None):
    return cli(__doc__, {"hydrostatic": lambda a: hydrostatic(a.out, a.quick),
                         "cg": lambda a: cg(a.out, a.quick),
                         "cg-sizes": lambda a: cg_sizes(a.out, a.quick)}, argv)


if __name__ == "__main__":
    main()
