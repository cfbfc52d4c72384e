"""Hostile input, property-tested: random and hostile values for every scene's parameters,
``--set`` strings, TOML files and the case API.  Each is accepted (and then runs, at a
tiny size) or refused with a ParameterError naming the parameter: never an exception
from inside JAX, NumPy or h5py."""
import math
import os
import tempfile

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import isph_jax as ij  # noqa: E402
from isph_jax import cli  # noqa: E402
from isph_jax.api import resolve_case  # noqa: E402
from isph_jax.config import load_config  # noqa: E402
from isph_jax.params import ParameterError  # noqa: E402
from isph_jax.scenes import SCENES  # noqa: E402

# the smallest runs of each scene: hostile values go on top of these
TINY = {
    "tg-transport": dict(nx=8, steps=2, dt=0.01), "single-vortex": dict(nx=8, steps=2, dt=0.01),
    "zalesak": dict(nx=8, steps=2, dt=0.01), "tgv": dict(nx=8, t_end=0.05),
    "cavity": dict(nx=8, t_end=0.05), "two-phase-cavity": dict(nx=8, t_end=0.05),
    "layered-couette": dict(nx=8, t_end=0.05), "hydrostatic-column": dict(nx=8, t_end=0.05),
    "rayleigh-taylor": dict(nx=8, t_end=0.05), "static-droplet": dict(nx=8, t_end=0.01),
    "rising-bubble": dict(nx=8, t_end=0.05),
    "poiseuille": dict(nx=16, t_end=0.05),  # nx = 8: the kernel wider than the 0.5 section
    "hydrostatic-tank": dict(nx=8, t_end=0.05), "dam-break": dict(nx=8, t_end=0.02),
    "elliptical-drop": dict(nx=8, t_end=0.0005), "standing-wave": dict(nx=8, periods=0.5),
    "oscillating-drop": dict(nx=8, periods=0.5),
}
NASTY = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-300, -1e-300, 0, -1, 0.0, -0.0,
         2**63, -(2**63), "", " ", "abc", "nan", "inf", "1e999", "0x10", "-0", None, [], {},
         [1.0, 2.0], True, False, "true", "none", "xu", "float16", "quintic"]
VALUES = st.one_of(st.sampled_from(NASTY), st.floats(allow_nan=True, allow_infinity=True),
                   st.integers(-10**15, 10**15), st.text(max_size=6))
NAMES = st.one_of(st.sampled_from(sorted({p.name for s in SCENES.values() for p in s.params})),
                  st.text(max_size=8))
# derandomized: the same examples on every run (CI is reproducible); no example database
SETTINGS = settings(max_examples=25, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


def _named(err: ParameterError, *names) -> bool:
    text = str(err)
    return any(n and n in text for n in names)


def _valid(p):
    """Values a parameter allows (the other half of what is thrown at it)."""
    if p.kind is bool:
        return st.booleans()
    if p.choices:
        return st.sampled_from(list(p.choices))
    if p.kind is str:
        return st.text(max_size=4)
    lo = -1e6 if p.low is None else p.low
    hi = 1e6 if p.high is None else p.high
    if p.kind is int:
        return st.integers(int(math.ceil(lo)), int(min(hi, lo + 64)))
    return st.floats(lo, min(hi, lo + 10.0), allow_nan=False)


@st.composite
def scene_input(draw):
    scene = draw(st.sampled_from(sorted(SCENES)))
    params = [p for p in SCENES[scene].params if p.name not in TINY[scene]]
    if draw(st.booleans()) or not params:
        name = draw(NAMES)
        return scene, name, draw(VALUES)
    p = draw(st.sampled_from(params))
    return scene, p.name, draw(st.one_of(_valid(p), VALUES))


@pytest.mark.slow
@SETTINGS
@given(drawn=scene_input())
def test_scene_parameters(drawn):
    scene, name, value = drawn
    params = {**TINY[scene], name: value}
    try:
        case, _ = resolve_case(scene, params)
        setup = ij.build(case)
    except ParameterError as err:
        # the message names the parameter, or what it fed (an option or a case setting)
        assert _named(err, name, "Case", "Numerics", "ISPH", "Xu", "CG", "dt", "h_factor",
                      "memory", "scene"), err
        return
    try:  # accepted: it runs (one step; a wild but valid setting may blow up, and says so)
        ij.simulate(setup, n_steps=1, save_every=1)
    except ij.SimulationError:
        pass


SET_STRINGS = st.one_of(st.text(max_size=24),
                        st.builds(lambda n, v: f"{n}={v}", NAMES, st.text(max_size=10)),
                        st.builds(lambda n, v: f"{n}={v}", NAMES, VALUES.map(str)))


@SETTINGS
@given(text=SET_STRINGS)
def test_set_strings(text, monkeypatch_module):
    with tempfile.TemporaryDirectory() as out:
        rc = cli.main(["run", "tg-transport", "--set", "nx=8", "--set", "steps=2", "--set", text,
                       "--out", os.path.join(out, "o")])
    assert rc in (0, 2)


@pytest.fixture(scope="module")
def monkeypatch_module():
    """run_scene replaced by a no-op: these tests are about what is refused up front."""
    import isph_jax.api

    mp = pytest.MonkeyPatch()
    mp.setattr(isph_jax.api, "run_scene", lambda setup, **kw: (setup.state, {"status": "ok"}))
    yield mp
    mp.undo()


TOML_VALUES = st.one_of(st.booleans(), st.integers(-10**6, 10**6),
                        st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6),
                        st.lists(st.floats(-1e3, 1e3), max_size=3))


def _toml(v):
    from isph_jax.config import _toml_value

    return _toml_value(v)


@SETTINGS
@given(doc=st.dictionaries(NAMES.filter(lambda s: s.isidentifier()), TOML_VALUES, max_size=3),
       junk=st.one_of(st.none(), st.text(max_size=30)))
def test_toml_configs(doc, junk, monkeypatch_module):
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "run.toml")
        with open(path, "w") as f:
            f.write('scene = "tg-transport"\nnx = 8\nsteps = 2\n')
            for k, v in doc.items():
                if k not in ("scene", "case", "nx", "steps"):
                    f.write(f"{k} = {_toml(v)}\n")
            if junk is not None:
                f.write(junk + "\n")
        try:
            load_config(path)
        except ParameterError as err:
            assert "--config" in str(err)
        rc = cli.main(["run", "--config", path, "--out", os.path.join(d, "o")])
    assert rc in (0, 2)


OPTION_FIELDS = [(ij.Xu, "c"), (ij.Xu, "classes"), (ij.TaylorPhi, "limit_radius"),
                 (ij.CG, "tol"), (ij.CG, "maxiter"), (ij.CG, "preconditioner"),
                 (ij.Implicit, "theta"), (ij.ISPH, "shifting"), (ij.ISPH, "viscous"),
                 (ij.ISPH, "pressure_gradient"), (ij.ISPH, "density_relaxation"),
                 (ij.Numerics, "kernel"), (ij.Numerics, "h_factor"), (ij.Numerics, "dt"),
                 (ij.Numerics, "dtype"), (ij.Phase, "rho"), (ij.Phase, "mu"), (ij.Phase, "region"),
                 (ij.NoSlip, "velocity"), (ij.Box, "periodic"), (ij.Box, "hi")]


@settings(max_examples=150, deadline=None, derandomize=True, database=None)
@given(field=st.sampled_from(OPTION_FIELDS), value=VALUES)
def test_case_api_options(field, value):
    cls, name = field
    base = {"lo": (0.0, 0.0), "hi": (1.0, 1.0)} if cls is ij.Box else {}
    try:
        cls(**{**base, name: value})
    except ParameterError as err:
        assert f"{cls.__name__}.{name}" in str(err) or cls.__name__ in str(err), err


@settings(max_examples=40, deadline=None, derandomize=True, database=None)
@given(dx=VALUES, t_end=VALUES, jitter=VALUES, u_ref=VALUES)
def test_case_api_cases(dx, t_end, jitter, u_ref):
    try:
        ij.Case(box=ij.Box(lo=(0, 0), hi=(1, 1)), dx=dx, t_end=t_end, jitter=jitter, u_ref=u_ref,
                phases=[ij.Phase(mu=0.1)])
    except ParameterError as err:
        assert "Case." in str(err), err
