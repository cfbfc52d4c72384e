"""Scenes declare their settings with setting(), as the options do; flat aliases take
their range, default and doc from the option field they name (one schema)."""
import dataclasses

import pytest

from isph_jax.options import Xu, spec_of
from isph_jax.params import ParameterError
from isph_jax.paths import settings
from isph_jax.scenes import SCENES, get_scene


@pytest.mark.parametrize("name", sorted(SCENES))
def test_every_scene_setting_is_a_documented_setting(name):
    scene = get_scene(name)
    for f in dataclasses.fields(scene.options):
        assert f.metadata.get("doc"), f"{name}: {f.name} has no setting() doc"
    for p in scene.params:  # every flat parameter has a doc and a range
        assert p.doc and p.allowed(), (name, p.name)
    names = [p.name for p in scene.params]
    assert len(names) == len(set(names)), name


def test_an_alias_reads_its_range_and_doc_from_the_field_it_names():
    specs = {p.name: p for p in get_scene("tgv").params}
    field = next(f for f in dataclasses.fields(Xu) if f.name == "c")
    assert specs["shift_c"].doc == field.metadata["doc"]
    assert specs["shift_c"].allowed() == spec_of(field).allowed() == "a number in (0, 1]"
    assert specs["shifting"].choices == ("none", "xu", "fickian")
    assert specs["viscous"].choices == ("explicit", "implicit", "crank-nicolson")
    # the default is the scene's own options' value, not the field's
    assert specs["courant"].default == 0.125 and specs["nx"].default == 50
    with pytest.raises(ParameterError, match=r"shift_c: must be a number in \(0, 1\], got 2"):
        get_scene("tgv").resolve({"shift_c": 2})


def test_a_scene_is_called_with_its_settings_and_checks_them():
    tgv = get_scene("tgv")
    solver = tgv.options().solver.replace(shifting="none")
    case = tgv(nx=16, t_end=0.25, solver=solver)
    assert case.dx == pytest.approx(1 / 16) and case.solver.shifting is None
    with pytest.raises(ParameterError, match=r"TgvOptions.nx: must be an integer in \[8, 1000\]"):
        tgv(nx=4)
    # flat parameters and the options object give the same case
    flat = tgv.make_case(tgv.resolve({"nx": 16, "t_end": 0.25, "shifting": "none"}))
    assert settings(flat) == settings(case)


def test_the_scene_listing_is_generated_from_the_settings():
    from isph_jax.cli import _scene_lines

    lines = "\n".join(_scene_lines(get_scene("cavity")))
    for p in get_scene("cavity").params:
        assert p.name in lines and p.doc in lines
