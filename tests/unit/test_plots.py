"""Figures a user looks at: snapshots thin many frames to at most six panels and carry
a legend; a phase animation draws walls grey with a two-colour legend, not a colour
bar; markers keep their size at small resolutions."""
import numpy as np
from PIL import Image

import isph_jax as ij
from isph_jax import plots


def _frames(n_frames, n=400):
    rng = np.random.default_rng(0)
    x = rng.uniform(size=(n, 2))
    return [{"x": x, "phi": x[:, 0] - 0.5 + 0.01 * k, "v": np.ones((n, 2))}
            for k in range(n_frames)]


def test_snapshots_thin_to_six_panels_with_a_legend(tmp_path):
    frames = _frames(17)
    fluid = np.ones(400, bool)
    wide = plots.snapshots(frames, curves=None, titles=[f"t{k}" for k in range(17)],
                           fluid=fluid, path=str(tmp_path / "a.png"))
    two = plots.snapshots(frames[:2], curves=None, titles=["a", "b"], fluid=fluid,
                          path=str(tmp_path / "b.png"))
    w17, w2 = Image.open(wide).size[0], Image.open(two).size[0]
    # 3.3 in a panel at 150 dpi: six panels about 3 times two (17 would be 8.5 times)
    assert 2.5 < w17 / w2 < 3.5, (w17, w2)


def test_phase_animation_draws_walls_grey_and_no_colour_bar(tmp_path):
    out = tmp_path / "run"
    ij.run_scene("two-phase-cavity", nx=12, t_end=0.05, out=out, figures=False)
    gif = plots.animate(str(out), field="phase", path=str(tmp_path / "p.gif"))
    img = np.asarray(Image.open(gif).convert("RGB")).reshape(-1, 3).astype(int)
    grey = np.all(np.abs(img - 153) <= 2, axis=1)  # matplotlib's "0.6"
    dark = np.all(np.abs(img - [0x1f, 0x3b, 0x73]) <= 6, axis=1)  # phase 1
    light = np.all(np.abs(img - [0xc6, 0xd7, 0xea]) <= 6, axis=1)  # phase 2
    assert grey.sum() > 100 and dark.sum() > 100 and light.sum() > 100
    # no viridis colour bar: none of its yellow end
    assert not np.any(np.all(np.abs(img - [253, 231, 37]) <= 8, axis=1))


def test_speed_map_markers_grow_at_small_resolutions(tmp_path, monkeypatch):
    frame = _frames(1, n=400)[0]
    frame["v"] = np.random.default_rng(1).normal(size=(400, 2))

    def coverage(name):
        path = plots.speed_map(frame, path=str(tmp_path / name))
        img = np.asarray(Image.open(path).convert("RGB")).astype(int)
        h, w, _ = img.shape
        inner = img[int(0.25 * h):int(0.75 * h), int(0.2 * w):int(0.6 * w)]  # inside the axes
        return np.any(np.abs(inner - img[0, 0]) > 30, axis=-1).mean()

    now = coverage("now.png")
    monkeypatch.setattr(plots, "_dot_size", lambda n: 2.0)  # the old fixed marker
    before = coverage("before.png")
    # 400 particles (tgv nx = 20) at 12.5 pt^2 instead of 2: several times the ink
    assert now > 3 * before, (now, before)
