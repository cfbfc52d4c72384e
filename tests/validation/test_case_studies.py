"""Reduced versions of the two cases written with the public API only
(``benchmarks/case_studies.py`` runs the full ones)."""
import numpy as np
import pytest

from isph_jax import run_scene


def test_zalesak_no_shifting_rotates_back_exactly():
    # RK4 forward then backward in the (tapered) rotation, float64: 4.7e-8 dx measured at
    # nx = 30, 200 steps of 0.002 each way
    _, m = run_scene("zalesak", nx=30, steps=200, dt=0.002, reverse=True, shifting="none")
    assert m["misclassified"] == 0 and m["volume_error_max"] == 0.0
    assert m["position_error_max_dx"] < 1e-6
    assert m["neighbor_rebuilds"] == 0  # no neighbour list at all


@pytest.fixture(scope="module")
def zalesak_50():
    # nx = 50 at the default 2,500 steps: the benchmark's own nx = 50 rows
    return {v: run_scene("zalesak", nx=50, phi_correction=(v == "xu+phi"))[1]
            for v in ("xu", "xu+phi")}


@pytest.mark.slow
def test_zalesak_phi_correction_keeps_the_corners(zalesak_50, tmp_path):
    xu, phi = zalesak_50["xu"], zalesak_50["xu+phi"]
    # measured: 9 misclassified with colours carried, 1 with the correction, none deeper
    # than 2 dx; the bound 3x is about half the measured gain (round-off moves a count
    # by one or two)
    assert xu["misclassified"] >= 5
    assert 3 * phi["misclassified"] <= xu["misclassified"]
    assert phi["misclassified_deep"] == 0
    assert xu["volume_error_max"] == 0.0  # colours carried: the count cannot change
    # 3.3 % measured with the correction (151 particles in the disc: 5 of them)
    assert phi["volume_error_max"] < 0.05
    # error area against the exact shape: 0.0081 (carried) and 0.0075; the floor of the
    # particle representation itself (no shifting) is 0.0076 at this resolution
    assert phi["error_area"] <= xu["error_area"]
    assert 0.0 < phi["error_area_relative"] < 0.2


@pytest.fixture(scope="module")
def couette_20():
    """The scene's default (the tangential shift + (5.3)), the paper's free shift + (5.3),
    and the default shift with Φ carried (no correction)."""
    kw = dict(nx=20, viscosity_ratio=200.0, t_end=5.0, figures=False)
    return {"default": run_scene("layered-couette", **kw)[1],
            "free": run_scene("layered-couette", shift_interface="free", **kw)[1],
            "carried": run_scene("layered-couette", phi_correction=False, **kw)[1]}


@pytest.mark.slow
def test_layered_couette_reaches_the_exact_profile(couette_20):
    for name, m in couette_20.items():
        # measured L2 0.13-0.15 %, max 0.36 % of the wall speed at nx = 20, viscosity
        # ratio 200 (harmonic viscosity mean, t = 5, five times the slowest viscous decay
        # time); 0.5 % fails the arithmetic mean across the interface (5.2 % measured)
        # and a profile still developing (0.59 % at t = 1)
        assert m["profile_l2_error"] < 0.005, (name, m)
        assert m["profile_max_error"] < 0.01, (name, m)
        assert m["cg_not_converged"] == 0


@pytest.mark.slow  # over 20 s with its module fixture (the fast tier's rule)
def test_layered_couette_interface_measures(couette_20):
    carried, free, default = couette_20["carried"], couette_20["free"], couette_20["default"]
    # without the correction Φ is carried: no particle changes phase and Φ's zero level
    # stays where the particles put it (7e-4 dx measured; the particles' mean height
    # moves by 1e-5)
    assert carried["changed_phase"] == 0 and carried["misplaced"] == 0
    assert abs(carried["interface_offset_dx"]) < 0.01
    assert abs(carried["mean_height_drift"]) < 1e-3
    # with the paper's free shift the correction books each normal shift as permanent and
    # the zero level drifts (0.036 dx by t = 5 here; 0.68 / 1.53 dx by t = 20 at nx = 40
    # / 80 in the benchmark): the measure sees it
    assert free["interface_offset_max_dx"] > 0.01
    # the scene's default, the tangential shift, keeps it: issue 17's goal is 0.1 dx and
    # no phase change (measured 0.0012 dx at its largest, 0.034x the free shift's), with
    # the profile error of the uncorrected run (measured 0.1533 % against 0.1546 %;
    # bound 10 %: the free shift's drift raises it 17x by t = 20 at nx = 40)
    assert default["changed_phase"] == 0 and default["misplaced"] == 0
    assert default["interface_offset_max_dx"] < 0.1
    assert default["interface_offset_max_dx"] < 0.2 * free["interface_offset_max_dx"]
    assert abs(default["profile_l2_error"] - carried["profile_l2_error"]) \
        < 0.1 * carried["profile_l2_error"]
