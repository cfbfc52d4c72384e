"""Reduced-size versions of the paper's reversal tests (benchmarks/reversal_study.py runs
the full ones).  tg-transport: nx = 70 at the default's dt nx = 0.125, to t = 0.5 (half
the particles, a third of the steps); single-vortex: nx = 50 with dt doubled keeps the
default's reversal times (t = 0.5 and t = 1) at a quarter of the particles and half the
steps."""
import numpy as np
import pytest

from isph_jax import run_scene
from isph_jax.io import read_trajectory

TG = dict(nx=70, dt=0.125 / 70, steps=280)
SV = dict(nx=50, dt=0.002, steps=500)


@pytest.fixture(scope="module")
def tg_runs():
    return {name: run_scene("tg-transport", shifting=s, phi_correction=c, **TG)[1]
            for name, s, c in (("none", "none", False), ("xu", "xu", False), ("phi", "xu", True))}


@pytest.mark.slow
def test_without_shifting_the_reversal_returns_the_initial_state(tg_runs):
    m = tg_runs["none"]
    assert m["misclassified"] == 0
    # RK4 forward then backward in float64: 2.3e-10 dx measured; 1e-6 dx bound
    assert m["position_error_max_dx"] < 1e-6
    assert m["neighbor_rebuilds"] == 0  # no neighbour list is built at all


@pytest.mark.slow  # over 20 s with its module fixture (the fast tier's rule)
def test_xu_shifting_misplaces_and_phi_correction_repairs(tg_runs):
    xu, phi = tg_runs["xu"], tg_runs["phi"]
    # measured at this size: 87 (20 deep) without, 16 (5 deep) with the correction; with
    # the other round-off of XLA's YNN fusions 84 / 12, in float32 74 / 5.  The counts
    # move with round-off (at nx = 50 the ratio ranged 2.9x-9x over the same three
    # variants, so the test moved here); the filaments at t = 0.5 are thinner relative
    # to the spacing than in the benchmark (>= 5x at nx = 100), so 3x is asked here.
    assert xu["misclassified"] >= 20
    assert xu["misclassified"] >= 3 * phi["misclassified"]
    assert phi["misclassified_deep"] < xu["misclassified_deep"]
    # colours are carried without the correction, so the phase volume cannot change
    assert xu["volume_error_max"] == 0.0
    # with it, 0.77 % measured (nx = 70); the paper's Fig. 7 case reports about 2 % at nx = 100
    assert phi["volume_error_max"] < 0.03


@pytest.mark.slow
def test_single_vortex_reduced(tmp_path):
    _, xu = run_scene("single-vortex", shifting="xu", phi_correction=False, **SV)
    _, phi = run_scene("single-vortex", out=tmp_path, **SV)
    # measured: 22 -> 1 misclassified with 177 disc particles
    assert xu["misclassified"] >= 10
    assert phi["misclassified"] * 5 <= xu["misclassified"]
    assert phi["misclassified_deep"] == 0
    # fluid stays inside the walled box
    tr = read_trajectory(tmp_path / "trajectory.h5")
    fluid = tr["kind"] == 0
    assert np.all((tr["x"][:, fluid] > 0) & (tr["x"][:, fluid] < 1))
    assert tr["attrs"]["scene"] == "single-vortex" and tr["attrs"]["nx"] == 50
    for f in ("snapshots.png", "final_zoom.png", "volume.png"):
        assert (tmp_path / f).stat().st_size > 10000  # a real picture, not an empty canvas
    assert (tmp_path / "metrics.json").exists()
    assert tr["x"].shape[0] == SV["steps"] * 2 // 100 + 1
