"""Iso and shading set-up without a GPU: scene keys, features, uniforms, and
the GLSL lighting constants against their Python mirror."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from glvol import cli, iso
from glvol.errors import SceneError
from glvol.features import Features, features_for
from glvol.scene import IsoSurface, Light, RenderSettings, Scene
from glvol.shaders import assemble, glsl_dir
from glvol.volume import Volume

ISO_SCENE = """
[volume]
synthetic = "sphere"
size = 8

[render]
mode = "iso"
width = 8
height = 8
{render}

[[iso]]
value = 0.5
color = [1, 0.5, 0.2]
opacity = 0.4

[[iso]]
value = 1.5

[[light]]
direction = [0, 0, -1]
intensity = 0.5
"""


def load(tmp_path: Path, render: str = "") -> Scene:
    path = tmp_path / "iso.toml"
    path.write_text(ISO_SCENE.format(render=render))
    return Scene.load(path)


def test_iso_scene_keys_parse_into_features(tmp_path):
    scene = load(tmp_path, 'refine = 6\nrefine_method = "secant"\nadaptive = true')
    assert scene.render.refine == 6 and scene.render.refine_method == "secant" and scene.render.adaptive
    f = features_for(scene)
    assert (f.mode, f.iso_count, f.num_lights, f.refine_method, f.adaptive, f.shading) == \
        ("iso", 2, 1, "secant", True, False)
    defines = dict(re.findall(r"^#define (\w+) (-?\d+)$", assemble("raycast.frag", f).text, re.M))
    assert defines["ISO_COUNT"] == "2" and defines["NUM_LIGHTS"] == "1" and defines["ADAPTIVE"] == "1"
    assert defines["REFINE_METHOD"] == defines["REFINE_METHOD_SECANT"]


@pytest.mark.parametrize(("render", "message"), [
    ('refine_method = "newton"', r"\[render\] refine_method: expected one of 'bisection', 'secant'"),
    ("adaptive = 1", r"\[render\] adaptive: expected true or false"),
    ("refine = -1", r"\[render\] refine: expected an integer in 0\.\.32"),
    ('aov = ["normals"]', r"\[render\] aov\[0\]: expected one of 'steps', 'normal'"),
])
def test_bad_iso_render_keys_name_the_key_and_file(tmp_path, render, message):
    with pytest.raises(SceneError, match=message) as info:
        load(tmp_path, render)
    assert "iso.toml" in str(info.value)


def test_iso_and_light_counts_are_limited():
    volume = Volume(np.zeros((4, 4, 4), np.float32))
    with pytest.raises(SceneError, match=r"\[\[iso\]\]: at most 16"):
        Scene(volume=volume, render=RenderSettings(mode="iso"), isos=[IsoSurface(0.1 * i) for i in range(17)])
    with pytest.raises(SceneError, match=r"\[\[light\]\]: at most 8"):
        Scene(volume=volume, render=RenderSettings(mode="iso"), isos=[IsoSurface(0.5)], lights=[Light()] * 9)
    with pytest.raises(ValueError, match="iso_count"):
        Features(mode="iso")


def test_features_compile_in_only_what_the_scene_uses():
    volume = Volume(np.zeros((4, 4, 4), np.float32))
    from .helpers import smooth_tf

    dvr = Scene(volume=volume, transfer=smooth_tf(), lights=[Light()])
    f = features_for(dvr)
    assert not f.shading and f.num_lights == 0 and f.iso_count == 0  # lights unused without shading
    f = features_for(dvr.with_render(shading=True))
    assert f.shading and f.num_lights == 1
    # iso-only settings do not split the dvr program cache
    assert features_for(dvr.with_render(refine_method="secant", adaptive=True)) == features_for(dvr)


def test_glsl_lighting_constants_match_python():
    text = (glsl_dir() / "lib" / "shading.glsl").read_text()
    constants = dict(re.findall(r"const float (\w+) = ([0-9.eE+-]+);", text))
    for name in ("K_AMBIENT", "K_DIFFUSE", "K_SPECULAR", "SHININESS"):
        assert float(constants[name]) == getattr(iso, name), name


def test_iso_values_convert_to_texel_units():
    data = np.array([[[-100, 200]]], dtype=np.int16)
    scene = Scene(volume=Volume(data), render=RenderSettings(mode="iso"), isos=[IsoSurface(50.0)])
    texel = iso.iso_texel_values(scene)
    storage = scene.volume.storage
    assert texel[0] * storage.scale + storage.offset == pytest.approx(50.0)


def test_lights_are_normalised_and_scaled():
    volume = Volume(np.zeros((4, 4, 4), np.float32))
    scene = Scene(volume=volume, render=RenderSettings(mode="iso"), isos=[IsoSurface(0.5)],
                  lights=[Light((0, 3, 4), (1.0, 0.5, 0.0), 2.0)])
    lights = iso.scene_lights(scene)
    np.testing.assert_allclose(lights.direction, [[0, 0.6, 0.8]])
    np.testing.assert_allclose(lights.color, [[2.0, 1.0, 0.0]])


def test_cli_rejects_an_unknown_aov(tmp_path, capsys):
    path = tmp_path / "iso.toml"
    path.write_text(ISO_SCENE.format(render=""))
    code = cli.main(["render", str(path), "-o", str(tmp_path / "x.png"), "--aov", "curvature=c.exr"])
    assert code == 2 and "expected steps, normal or error" in capsys.readouterr().err
