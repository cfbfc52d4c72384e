"""Command line: bad input is refused before compilation with exit code 2."""
import json

import pytest

from isph_jax import cli


@pytest.mark.parametrize("setting, name", [
    ("nx=0", "nx"), ("dt=-1", "dt"), ("shifting=foo", "shifting"), ("bogus=1", "bogus"),
    ("nx=abc", "nx"), ("shift_c=nan", "shift_c"), ("phi_correction=maybe", "phi_correction"),
])
def test_bad_input_exit_2_one_line(setting, name, capsys, monkeypatch, tmp_path):
    import isph_jax.api

    def never(*a, **k):  # validation must happen before anything is built or compiled
        raise AssertionError("run_scene called despite bad input")

    monkeypatch.setattr(isph_jax.api, "run_scene", never)
    rc = cli.main(["run", "tg-transport", "--set", setting, "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and err.split("error: ")[1].startswith(name)
    assert "must be" in err or "unknown parameter" in err


def test_unknown_scene_and_scene_listing(capsys, tmp_path):
    assert cli.main(["run", "nope", "--out", str(tmp_path)]) == 2
    assert "scene: must be one of" in capsys.readouterr().err
    assert cli.main(["scenes"]) == 0
    text = capsys.readouterr().out
    for word in ("tg-transport", "single-vortex", "nx", "steps", "dt", "shifting", "shift_c",
                 "phi_correction", "dtype", "save_every", "none|xu", "float32|float64"):
        assert word in text


def test_small_run_writes_outputs(tmp_path, capsys):
    rc = cli.main(["run", "tg-transport", "--set", "nx=20", "--set", "steps=20", "--set",
                   "dt=0.01", "--set", "save_every=10", "--quiet", "--out", str(tmp_path)])
    assert rc == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    for k in ("n_particles", "steps_total", "wall_s", "compile_s", "misclassified",
              "misclassified_deep", "misclassified_fraction", "volume_error_max",
              "volume_error_final", "E_V_final", "neighbor_rebuilds", "neighbor_reallocations"):
        assert k in m
    assert m["n_particles"] == 400 and m["steps_total"] == 40
    assert (tmp_path / "trajectory.h5").exists() and (tmp_path / "snapshots.png").exists()
