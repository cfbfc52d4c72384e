"""The runner's failure handling and the HDF5 trajectory."""
import jax.numpy as jnp
import numpy as np
import pytest

from isph_jax.io import TrajectoryWriter, read_trajectory
from isph_jax.errors import NonFiniteError
from isph_jax.run import simulate
from isph_jax.stages import advance_clock, chain, stage
from isph_jax.state import FLUID, State


def _state(n=50):
    x = jnp.linspace(0, 1, 2 * n).reshape(n, 2)
    return State(x=x, v=jnp.ones_like(x), phi=x[:, 0] - 0.5, kind=jnp.full(n, FLUID, jnp.int8),
                 volume=jnp.full(n, 0.01), t=jnp.asarray(0.0), step=jnp.asarray(0), nbrs=None)


def _poison_v_at(k):
    def poison(s):
        return s.replace(v=jnp.where(s.step == k - 1, jnp.nan, s.v), x=s.x + 0.001 * s.v)
    return stage(poison)


def test_nan_stops_with_step_and_quantity_and_keeps_frames(tmp_path):
    path = tmp_path / "run"
    step = chain(_poison_v_at(13), advance_clock(dt=0.1))
    w = TrajectoryWriter(path, attrs={"scene": "test", "nx": 5})
    with pytest.raises(NonFiniteError) as info:
        simulate(_state(), step, n_steps=40, save_every=5, on_frame=w.write_frame)
    w.close(complete=False)
    assert info.value.step == 13 and info.value.quantity == "v"
    assert "step 13" in str(info.value) and "v" in str(info.value)
    # the chunk is re-run to the bad step: every particle's v is NaN there
    assert info.value.particles[:3] == [0, 1, 2] and len(info.value.positions) == 20
    assert int(info.value.state.step) == 10  # the last good state
    tr = read_trajectory(path)
    # frames 0, 5, 10 were good and stay readable; nothing after the failure
    np.testing.assert_array_equal(tr["step"], [0, 5, 10])
    assert np.all(np.isfinite(tr["v"]))
    assert tr["attrs"]["scene"] == "test" and tr["attrs"]["nx"] == 5
    assert "isph_jax_version" in tr["attrs"] and not tr["attrs"]["complete"]


def test_history_and_phase_round_trip(tmp_path):
    path = tmp_path / "t"
    s = _state()
    with TrajectoryWriter(path) as w:
        res = simulate(s, chain(advance_clock(dt=0.5)), n_steps=6, save_every=3,
                       observe=lambda st: {"tt": st.t}, on_frame=w.write_frame)
    np.testing.assert_allclose(res.history["tt"], np.arange(7) * 0.5)
    tr = read_trajectory(path / "trajectory.h5")
    np.testing.assert_array_equal(tr["phase"][0], (np.asarray(s.phi) < 0).astype(np.int8))
    np.testing.assert_allclose(tr["history"]["tt"], res.history["tt"])  # written as it ran
    np.testing.assert_array_equal(tr["step"], [0, 3, 6]) and tr["attrs"]["complete"]



def test_the_index_stacks_every_frame_for_plain_h5py(tmp_path):
    """``trajectory.h5``'s virtual datasets, opened with h5py alone (no ``read_trajectory``),
    hold what the frames hold: fields stacked (F, N, ...), ``t`` / ``step`` (F,), and each
    history observation concatenated over the frames (the first frame's one row, then
    the rows each chunk added; a bool observation stays bool)."""
    import h5py

    path = tmp_path / "t"
    with TrajectoryWriter(path) as w:
        simulate(_state(), chain(_poison_v_at(10**6), advance_clock(dt=0.5)), n_steps=7,
                 save_every=3, on_frame=w.write_frame,
                 observe=lambda st: {"tt": st.t, "odd": st.step % 2 == 1})
    tr = read_trajectory(path)
    with h5py.File(path / "trajectory.h5", "r") as f:
        for k in ("x", "v", "phi", "phase", "t", "step"):
            np.testing.assert_array_equal(f[k][()], tr[k], err_msg=k)
        assert f["x"].shape == (4, 50, 2) and f["x"].is_virtual
        for k in ("tt", "odd"):
            np.testing.assert_array_equal(f["history"][k][()], tr["history"][k], err_msg=k)
        np.testing.assert_allclose(f["history"]["tt"][()], np.arange(8) * 0.5)
        assert f["history"]["odd"].dtype == bool
    np.testing.assert_array_equal(tr["step"], [0, 3, 6, 7])


def _plain_h5py_matches(path, tr):
    import h5py

    with h5py.File(path / "trajectory.h5", "r") as f:
        for k in ("x", "v", "phi", "phase", "t", "step"):
            np.testing.assert_array_equal(f[k][()], tr[k], err_msg=k)
        for k in tr["history"]:
            np.testing.assert_array_equal(f["history"][k][()], tr["history"][k], err_msg=k)
        return len(f["x"].virtual_sources())


def test_the_index_maps_blocks_of_frames_and_a_resume_remakes_them(tmp_path, monkeypatch):
    """With blocks of 2 frames (``io.BLOCK``), 8 frames make 4 block files and the index
    maps those 4, not the 8 frames, and still reads as the frames (plain h5py); a writer
    resuming at step 3 that writes 3 more frames keeps the index whole (blocks 0-2 and
    the seventh frame; the fourth block file, of the dropped frames, gone), and the XDMF
    lists the frames on disk.  ``read_trajectory`` reads the frame files themselves."""
    from isph_jax import io
    from isph_jax.xdmf import xdmf_document, xdmf_grid

    monkeypatch.setattr(io, "BLOCK", 2)
    path = tmp_path / "t"
    with TrajectoryWriter(path, run_id="r1") as w:
        res = simulate(_state(), chain(_poison_v_at(10**6), advance_clock(dt=0.5)), n_steps=7,
                       save_every=1, on_frame=w.write_frame, observe=lambda st: {"tt": st.t})
    tr = read_trajectory(path)
    np.testing.assert_array_equal(tr["step"], np.arange(8))
    assert _plain_h5py_matches(path, tr) == 4
    assert sorted(p.name for p in (path / "frames").glob("b*.h5")) == [
        f"b{k:05d}.h5" for k in range(4)]
    w = TrajectoryWriter(path, run_id="r1", resume_at=3)
    rows = {"tt": np.asarray([9.0])}
    for step in (4, 5, 6):
        w.write_frame(res.state.replace(step=jnp.asarray(step), v=res.state.v * step), rows)
    w.close(complete=True)
    tr = read_trajectory(path)
    np.testing.assert_array_equal(tr["step"], np.arange(7))
    np.testing.assert_array_equal(tr["v"][5], np.asarray(res.state.v) * 5)
    np.testing.assert_allclose(tr["history"]["tt"], [*np.arange(4) * 0.5, 9.0, 9.0, 9.0])
    assert _plain_h5py_matches(path, tr) == 4
    assert not (path / "frames" / "b00003.h5").exists()
    light = read_trajectory(path, fields=False)  # every frame checked, no field kept
    assert not {"x", "v", "phi"} & set(light) and light["attrs"] == tr["attrs"]
    for k in ("t", "step", "kind", "volume"):
        np.testing.assert_array_equal(light[k], tr[k], err_msg=k)
    np.testing.assert_array_equal(light["history"]["tt"], tr["history"]["tt"])
    frames = w.read_frames()  # read from the files when asked
    assert list(frames) == list(range(7)) and len(frames) == 7
    np.testing.assert_array_equal(frames[5]["v"], tr["v"][5])
    assert frames[3]["t"] == 1.5 and frames[3]["p"] is None and frames[3]["phi"] is not None
    with pytest.raises(KeyError):
        frames[7]
    # the XDMF, each frame's grid kept from its first write, is the one made afresh
    fresh = xdmf_document([xdmf_grid(w.meta, f"frames/f{s:08d}.h5", float(t))
                           for s, t in zip(range(7), tr["t"])])
    assert (path / "trajectory.xdmf").read_text() == fresh


def test_compiler_options_turn_off_ynn_fusions_on_cpu():
    """The engine compiles without YNNPACK fusions on CPU (isph_jax.compilation: they made
    jax-md's rebuild and the pair sums slower); the numbers are unchanged."""
    import jax

    from isph_jax import compilation

    x = jnp.asarray(np.random.default_rng(0).random((3000, 2)))
    f = lambda a: jnp.sum(a * a, axis=-1)  # noqa: E731  (the reduce YNN took over)
    ours = compilation.jit(f).lower(x).compile()
    if jax.default_backend() == "cpu":  # a jaxlib without the option fails here: re-measure
        assert compilation.options() == {"xla_cpu_experimental_ynn_fusion_type": ""}
        assert "__ynn_fusion" not in ours.as_text()
    np.testing.assert_allclose(np.asarray(ours(x)), np.asarray(jax.jit(f)(x)), rtol=1e-14)


def test_float64_pair_sums_are_not_tree_reductions_on_cpu():
    """float64 programs sum the neighbour slots as they gather (isph_jax.compilation: no
    tree reduction rewriter), float32 ones keep XLA's tree-shaped sums; the float64 sum
    agrees with XLA's own to round-off (54 terms of magnitude 1: 1e-15 relative)."""
    import jax

    from isph_jax import compilation

    rng = np.random.default_rng(0)
    j = jnp.asarray(rng.integers(0, 2000, (2000, 54)), jnp.int32)
    c = jnp.asarray(rng.random((2000, 54)))
    f = lambda p: jnp.sum(c * p[j], axis=1)  # noqa: E731  (the CG's matrix-free product)
    p = jnp.asarray(rng.random(2000))
    f64 = compilation.jit(f, dtype=jnp.float64).lower(p).compile()
    f32 = compilation.jit(f, dtype=jnp.float32).lower(p.astype(jnp.float32)).compile()
    if jax.default_backend() == "cpu":
        assert "reduce-window" not in f64.as_text()
        assert "reduce-window" in f32.as_text()
        assert compilation.options(jnp.float32) == compilation.options()
    np.testing.assert_allclose(np.asarray(f64(p)), np.asarray(jax.jit(f)(p)), rtol=1e-14)
