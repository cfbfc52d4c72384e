"""What the prescribed-flow transport scenes share (the paper's §5): a phase-1 region
carried by a velocity field, shifted or not, and measured against the exact answer.

Particles on a Cartesian lattice carry Φ, the signed distance to the region's boundary
(5.2).  RK4 moves them for ``steps`` steps, the field is reversed (``reverse``), and
``steps`` more are taken: the exact answer is the initial state.  Variants, chosen by
the case's options: no shifting (RK4 only: no neighbour list and no pair sum is
compiled); Xu shifting (4.1) with colours carried unchanged (the paper's Fig. 3b
defect); Xu shifting with the Φ correction (5.3).
"""
from __future__ import annotations

import numpy as np

from .. import plots
from ..case import Box, Case, Phase
from ..options import Numerics, Prescribed, setting

__all__ = ["steps_setting", "dt_setting", "reversal_case", "reversal_summary", "error_area", "MEASURES"]


def steps_setting(default: int):
    """The ``steps`` setting of a transport scene: steps before the reversal."""
    return setting(default, "steps before the reversal (as many after)", low=1, high=10**6,
                   static=True)


def dt_setting(default: float):
    """The ``dt`` setting of a transport scene."""
    return setting(default, "time step", low=0.0, high=1.0, low_open=True, static=True)


MEASURES = {
    "exact_count_change": "particles inside the exact region at the end minus the phase-1 "
                          "particles at the start (the shift moves particles across it)",
    "position_error_max_dx": "largest distance of a particle from its start, in dx (the "
                             "exact answer after the reversal is the start)",
    "t_reverse": "the time the field reverses",
}


def reversal_summary(res, setup, region) -> dict:
    """Misclassified particles against the exact answer (``region`` at each particle's
    final position, ties within round-off not counted), the largest distance of a
    particle from its start (in dx), and the reversal time.

    ``exact_count_change``: the particles inside the exact region at the end less the
    phase-1 particles at the start.  The shift moves particles across the exact
    interface, so this count changes even though the region's area does not; a
    correction that keeps the phase-1 count (``TaylorPhi(conservative=True)``) must
    therefore misclassify at least ``|exact_count_change|`` particles."""
    from ..metrics import host_sdf, misclassification

    nf = setup.n_fluid
    xf = np.asarray(res.state.x[:nf], np.float64)
    exact = host_sdf(region, xf)
    n0 = int(np.sum(np.asarray(setup.state.phi[:nf]) < 0))
    mis = misclassification(np.asarray(res.state.phi[:nf]) < 0, exact, dx=setup.dx, n_phase1=n0)
    mis["exact_count_change"] = int(np.sum(exact < 0)) - n0
    d = xf - np.asarray(setup.state.x[:nf], np.float64)
    side = np.asarray(setup.case.box.hi) - np.asarray(setup.case.box.lo)
    d = np.where(setup.case.box.axes_periodic, d - side * np.round(d / side), d)
    return {**mis, "position_error_max_dx": float(np.max(np.linalg.norm(d, axis=1)) / setup.dx),
            "t_reverse": setup.case.solver.reverse_at}


def reversal_figures(frames, res, setup, out, *, region, label, zoom):
    """Phase snapshots at the start, half-way, the reversal and the end with the exact
    interface over them, a zoom on the final interface around ``zoom`` (a point), and
    V_n(t) / E_V(t) (the paper's Fig. 2-7)."""
    from ..markers import advect_markers, interface_markers

    total = setup.n_steps
    rev = setup.case.solver.reverse_at
    k_rev = total if rev is None else int(round(rev / setup.dt))
    have = sorted(frames)
    want = (0, k_rev // 2, k_rev, total) if rev is not None else (0, total // 3,
                                                                    2 * total // 3, total)
    picks = [min(have, key=lambda k: abs(k - w)) for w in want]
    markers = interface_markers(region, setup.case.box)
    curves = advect_markers(markers, setup, picks)
    titles = [f"step {k}" + (" (reversal)" if rev is not None and k == k_rev else "")
              for k in picks]
    periodic = any(setup.case.box.axes_periodic)
    return [
        plots.snapshots([frames[k] for k in picks], curves=[curves[k] for k in picks],
                        titles=titles, fluid=setup.fluid, path=f"{out}/snapshots.png",
                        suptitle=label, periodic=periodic),
        plots.interface_zoom(frames[picks[-1]], curve=markers, fluid=setup.fluid, point=zoom,
                             dx=setup.dx, path=f"{out}/final_zoom.png", title=label),
        plots.volume_history(res.history["volume1"], dt=setup.dt, t_reverse=rev,
                             path=f"{out}/volume.png", title=label),
    ]


def reversal_case(*, name: str, velocity, region, box: Box, nx: int, steps: int, dt: float,
                  shifting, interface, numerics: Numerics, save_every, zoom, reverse=True,
                  extra_summary=None) -> Case:
    """A transport case on the box: phase 1 in ``region``, carried by ``velocity`` for
    ``steps`` steps of ``dt`` and, with ``reverse``, as many back."""
    n = 2 * steps if reverse else steps
    label = (f"{name}: shifting={'none' if shifting is None else 'xu'}, Φ correction="
             f"{'on' if interface is not None and shifting is not None else 'off'}, nx={nx}")

    def summarize(res, setup):
        out = reversal_summary(res, setup, region)
        return out if extra_summary is None else {**out, **extra_summary(res, setup)}

    return Case(name=name, box=box, dx=1.0 / nx, phases=[Phase(), Phase(region=region)],
                solver=Prescribed(velocity=velocity, reverse_at=steps * dt if reverse else None,
                                  shifting=shifting, interface=interface),
                numerics=numerics.replace(dt=dt),
                t_end=n * dt, save_every=save_every, summarize=summarize,
                headline=("misclassified", "volume_error_max"),
                figures=lambda fr, res, setup, out: reversal_figures(
                    fr, res, setup, out, region=region, label=label, zoom=zoom))


def error_area(res, setup, region, *, refine: int = 4) -> dict:
    """The area where the particles' phase and the exact shape disagree: the box on a
    grid ``refine`` times finer than the particles, each point taking the phase of its
    nearest fluid particle, against ``region`` there; in absolute terms and relative to
    the exact shape's area (on the same grid)."""
    from scipy.spatial import cKDTree

    from ..metrics import host_sdf

    nf = setup.n_fluid
    xf = np.asarray(res.state.x[:nf], np.float64)
    one = np.asarray(res.state.phi[:nf]) < 0
    h = setup.dx / refine
    box = setup.case.box
    axes = [np.arange(l + 0.5 * h, u, h) for l, u in zip(box.lo, box.hi)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(axes))
    dist, k = cKDTree(xf).query(g)
    inside_fluid = dist < setup.dx  # grid points in the fluid (not in a solid)
    exact = host_sdf(region, g) < 0
    wrong = inside_fluid & (one[k] != exact)
    area = float(np.sum(wrong)) * h ** len(axes)
    return {"error_area": area,
            "error_area_relative": area / max(float(np.sum(exact & inside_fluid)) * h ** len(axes),
                                             1e-300)}
