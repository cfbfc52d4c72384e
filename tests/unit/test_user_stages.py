"""Physics of one's own: a user-written stage added to a case through ``Case.stages``
(``Insert`` / ``Replace``), run, stopped and resumed bit for bit, differentiated
through (its own parameter, against finite differences); chain edits and their
errors."""
import json
import os
import signal
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import isph_jax as ij
from isph_jax.io import TrajectoryWriter, read_trajectory
from isph_jax.params import ParameterError
from isph_jax.stages import Stage, chain, stage

CASE_FILE = textwrap.dedent('''
    """tgv at nx = 16 with a body force in x that ramps up over t_ramp (a user stage)."""
    import jax.numpy as jnp

    import isph_jax as ij
    from isph_jax.scenes.tgv import SCENE as tgv
    from isph_jax.stages import stage


    def ramped_force(ctx, *, g=1.0, t_ramp=0.1):
        def push(s):
            a = g * jnp.minimum(s.t / t_ramp, 1.0)
            fluid = (s.kind == 0)[:, None]
            push = ctx.dt * a * jnp.asarray([1.0, 0.0], s.v.dtype)
            return s.replace(v=s.v + jnp.where(fluid, push, 0.0))
        return stage(push, name="ramp")


    case = tgv(nx=16, t_end=0.25).replace(
        stages=[ij.Insert(ramped_force, after="viscous", params={"g": 2.0, "t_ramp": 0.1})],
        save_every=4, name="ramped-tgv")
''')


@pytest.fixture
def case_file(tmp_path):
    path = tmp_path / "ramped.py"
    path.write_text(CASE_FILE)
    return str(path)


def _load(path):
    from isph_jax.config import load_object
    return load_object(path)[0]


def test_the_user_stage_is_in_the_chain_and_its_params_are_settings(case_file):
    case = _load(case_file)
    setup = ij.build(case)
    names = [link.name for link in setup.chain.links]
    assert names[names.index("viscous") + 1] == "ramp"
    assert ij.settings(case)["stages.0.params.g"] == 2.0
    # the ramp pushes the mean flow: after t_end = 0.25 (ramp done at 0.1),
    # <v_x> = g (t_end - t_ramp / 2) = 2.0 x 0.2 = 0.4 to the time step's rounding
    res = ij.simulate(setup)
    fluid = np.asarray(setup.state.kind) == 0
    mean = float(np.asarray(res.state.v)[fluid, 0].mean())
    assert abs(mean - 0.4) < 0.02, mean
    # and a setting path overrides the stage's own number
    twice = ij.build(ij.with_settings(case, {"stages.0.params.g": 4.0}))
    mean4 = float(np.asarray(ij.simulate(twice).state.v)[fluid, 0].mean())
    # linear in g but for the shift's Taylor velocity correction, whose size follows
    # Xu's alpha = V_max dt and so the push: 2.6e-6 relative here
    np.testing.assert_allclose(mean4, 2.0 * mean, rtol=1e-4)


def test_a_user_stage_run_stops_and_resumes_bit_for_bit(case_file, tmp_path, monkeypatch):
    a, b = tmp_path / "a", tmp_path / "b"
    ij.run_scene(case_file, out=a, figures=False)
    real = TrajectoryWriter.write_frame

    def write_frame(self, state, rows=None):  # a real SIGTERM in the middle of the run
        real(self, state, rows)
        if int(state.step) == 12:
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(TrajectoryWriter, "write_frame", write_frame)
    with pytest.raises(ij.RunInterrupted):
        ij.run_scene(case_file, out=b, figures=False, checkpoint_every=8)
    monkeypatch.setattr(TrajectoryWriter, "write_frame", real)
    assert json.load(open(b / "metrics.json"))["status"] == "interrupted"
    ij.resume(b, figures=False)
    ta, tb = read_trajectory(a), read_trajectory(b)
    assert tb["attrs"]["complete"]
    for k in ("x", "v", "p", "step"):
        np.testing.assert_array_equal(ta[k], tb[k], err_msg=k)


@pytest.mark.slow  # 22 s; the README example differentiates through a user stage in the fast tier
def test_gradient_through_a_user_stage_matches_finite_differences(case_file):
    case = _load(case_file)
    fn, th = ij.scene_function(case, wrt=("stages.0.params.g", "phases.0.mu"), n_steps=6)

    def objective(theta):
        s = fn(theta)[0]
        return jnp.sum(jnp.where((s.kind == 0)[:, None], s.v, 0.0) ** 2)

    grad = jax.grad(objective)(th)
    for path, eps in (("stages.0.params.g", 1e-4), ("phases.0.mu", 1e-6)):
        up = objective({**th, path: th[path] + eps})
        down = objective({**th, path: th[path] - eps})
        fd = float(up - down) / (2 * eps)
        # central differences of a smooth objective: O(eps^2) truncation, far below 1e-5
        np.testing.assert_allclose(float(grad[path]), fd, rtol=1e-5, err_msg=path)
    assert float(grad["stages.0.params.g"]) > 0


def _noop(name):
    return Stage(name=name, apply=lambda s, c, links: (s, c))


def test_chain_insert_replace_and_reads():
    a = _noop("a")  # one stage twice (as the two neighbour refreshes of an ISPH step)
    base = chain(a, _noop("b"), a)
    assert [x.name for x in base.insert(_noop("x"), after="a").links] == ["a", "x", "b", "a"]
    assert [x.name for x in base.insert(_noop("x"), before="b").links] == ["a", "x", "b", "a"]
    new_a = _noop("a")
    swapped = base.replace("a", new_a)
    assert swapped.links[0] is new_a and swapped.links[2] is new_a
    with pytest.raises(ValueError, match="no stage 'z'"):
        base.insert(_noop("x"), after="z")
    with pytest.raises(ValueError, match="exactly one"):
        base.insert(_noop("x"))
    reader = Stage(name="r", apply=lambda s, c, links: (s, c), reads=("b",))
    base.insert(reader, after="b")  # b comes before it: fine
    with pytest.raises(ValueError, match=r"reads \['b'\]"):
        base.insert(reader, before="b")


def test_bad_chain_edits_are_refused_before_compilation(case_file):
    case = _load(case_file)
    with pytest.raises(ParameterError, match="exactly one of after= or before="):
        ij.Insert(stage(lambda s: s, name="x"))
    with pytest.raises(ParameterError, match="Case.stages: must be Insert"):
        case.replace(stages=["not an edit"])
    with pytest.raises(ParameterError, match=r"Case.stages.0 \(Insert\): .*no stage 'nowhere'"):
        ij.build(case.replace(stages=[ij.Insert(stage(lambda s: s, name="x"), after="nowhere")]))
    with pytest.raises(ParameterError, match=r"Case.stages.0 \(Replace\): chain: every link"):
        ij.build(case.replace(stages=[ij.Replace("shift", lambda ctx: 42)]))
    with pytest.raises(ParameterError, match="Insert.params: must be a mapping"):
        ij.Insert(stage(lambda s: s, name="x"), after="shift", params=[1.0])


def test_a_built_in_stage_remade_with_one_option_changed(case_file):
    """``remake`` rebuilds a stage from its factory's options with some changed; a chain
    edit reaches the scheme's stages through ``ctx.chain``."""
    from isph_jax.stages import advance_clock

    case = _load(case_file)
    state = ij.build(case).state
    clock = advance_clock(dt=0.1)
    assert float(clock(state)[0].t) == pytest.approx(0.1)
    assert float(clock.remake(dt=0.25)(state)[0].t) == pytest.approx(0.25)
    seen = {}

    def tighter(ctx):
        seen["names"] = ctx.chain.names
        return ctx.chain["project"].remake(tol=1e-11)

    setup = ij.build(case.replace(stages=[*case.stages, ij.Replace("project", tighter)]))
    assert "ramp" in seen["names"]  # the chain as edited so far
    loose = ij.simulate(ij.build(case), n_steps=4, save_every=4).history["cg_residual"]
    tight = ij.simulate(setup, n_steps=4, save_every=4).history["cg_residual"]
    assert np.max(tight[1:]) < 1e-11 < np.min(loose[1:])  # [0]: the start, no solve
