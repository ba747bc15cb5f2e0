"""Effects are compile-time features: what a scene turns off leaves no code.

GPU-free: the preprocessor-condition evaluator behind ``--print-shader``,
the active code of each feature set, the features a scene derives, and the
scene keys of the effects (strict validation).
"""

from __future__ import annotations

import dataclasses
import re
import sys
from pathlib import Path

import pytest

from glvol import cli
from glvol.errors import GlvolError, SceneError, ShaderError
from glvol.features import (
    AUTO_NONE_MIN_OCCUPANCY,
    AUTO_SEGMENTS_MAX_OCCUPANCY,
    MAX_CLIP_PLANES,
    Features,
    brick_occupied_fraction,
    brick_occupied_lower_bound,
    features_for,
    uber_features,
)
from glvol.scene import ClipPlane, CropBox, MeshSpec, Scene
from glvol.shaders import active_source, assemble, evaluate_condition
from glvol.transfer import TransferFunction

from .helpers import blob_scene, require_module

# ------------------------------------------------------------------ evaluator


@pytest.mark.parametrize(
    "expr, value",
    [
        ("MODE == MODE_DVR", 1),
        ("MODE == MODE_MIP || MODE == MODE_MINIP", 0),
        ("CLIP_PLANES > 0 && !UBER", 1),
        ("SHADOWS || OCCLUSION", 0),
        ("(A + 2) * 3 == 15 && A % 2 == 1", 1),
        ("defined(A) && !defined B", 1),
        ("-A < 0 && A >= 3 && A <= 3 && A != 4", 1),
        ("1 || 0 && 0", 1),  # && binds tighter than ||
        ("A  // a comment", 3),
    ],
)
def test_condition_evaluator(expr, value):
    defines = {
        "MODE": 0,
        "MODE_DVR": 0,
        "MODE_MIP": 1,
        "MODE_MINIP": 2,
        "CLIP_PLANES": 2,
        "UBER": 0,
        "SHADOWS": 0,
        "OCCLUSION": 0,
        "A": 3,
    }
    assert evaluate_condition(expr, defines) == value


@pytest.mark.parametrize("expr", ["UNDEFINED_NAME", "A +", "(A", "A A", "A $ 2"])
def test_condition_evaluator_rejects_what_it_cannot_evaluate(expr):
    with pytest.raises(ShaderError):
        evaluate_condition(expr, {"A": 1})


def test_active_source_keeps_exactly_the_taken_branches(tmp_path: Path):
    (tmp_path / "root.frag").write_text(
        "#version 450 core\n"
        '#include "lib/x.glsl"\n'
        "#if MODE == MODE_MIP\nmip();\n#elif MODE == MODE_DVR\ndvr();\n"
        "#if JITTER\njitter();\n#else\nno_jitter();\n#endif\n"
        '#else\n#error "unknown MODE"\n#endif\n'
        "#if SHADOWS\nshadows();\n#endif\nend();\n"
    )
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "x.glsl").write_text(
        "#ifndef GLVOL_LIB_X\n#define GLVOL_LIB_X\nx();\n#endif\n"
    )
    text = active_source(assemble("root.frag", Features(mode="dvr"), root=tmp_path))
    body = [line for line in text.splitlines() if not line.startswith("#define")]
    assert body == [
        "#version 450 core",
        "// ---- lib/x.glsl",
        "x();",
        "dvr();",
        "no_jitter();",
        "end();",
    ]
    # an active #error is an error; an inactive one was skipped above
    (tmp_path / "root.frag").write_text(
        "#version 450 core\n#if MODE == MODE_ISO\nok();\n#else\n#error no\n#endif\n"
    )
    with pytest.raises(ShaderError, match="#error"):
        active_source(assemble("root.frag", Features(mode="dvr"), root=tmp_path))


# ------------------------------------------------------------------ active code per feature

# What each effect leaves in the program: identifiers that exist only with it.
TRACES = {
    "clip_planes": ("u_clip_planes",),
    "shadows": ("shadow_transmittance", "u_shadow_light"),
    "shadow_volume": ("u_shadow_volume",),
    "occlusion": ("ambient_occlusion", "u_occlusion_radius"),
    "mesh": ("u_mesh_color", "u_mesh_s", "mesh_composite"),
    "uber": ("u_effects", "u_clip_count"),
}
ON = {
    "clip_planes": {"clip_planes": 3},
    "shadows": {"shadows": True},
    "occlusion": {"occlusion": True},
    "mesh": {"mesh": True},
    "uber": {"uber": True},
    "shadow_volume": {"shadows": True, "shadow_volume": True},
}


def _active(features: Features) -> str:
    """The program's code without comments (fragment and vertex stage)."""
    text = active_source(assemble("raycast.frag", features)) + active_source(
        assemble("raycast.vert", features)
    )
    return re.sub(r"//[^\n]*", "", text)


@pytest.mark.parametrize("effect", sorted(TRACES))
def test_an_effect_exists_in_the_program_only_when_on(effect):
    off = _active(Features())
    on = _active(dataclasses.replace(Features(), **ON[effect]))
    for name in TRACES[effect]:
        assert not re.search(rf"\b{name}\b", off), f"{name} in a program without {effect}"
        assert re.search(rf"\b{name}\b", on), f"{name} missing with {effect} on"
    # no other effect's code came along
    for other, names in TRACES.items():
        if other != effect:
            assert not any(re.search(rf"\b{n}\b", on) for n in names), (effect, other)


def test_specialized_programs_have_no_runtime_switches():
    """Only the uber-shader tests uniforms to turn effects off."""
    text = _active(Features(shadows=True, occlusion=True, clip_planes=2))
    assert "u_effects" not in text and "#if" not in text and "#ifdef" not in text
    assert "u_effects" in _active(uber_features(Features()))


def test_a_scene_without_lighting_has_no_gradient_fetches():
    code = [line for line in _active(features_for(blob_scene())).splitlines() if not line.startswith("#define")]
    assert not re.search(r"gradient|shade|u_light", "\n".join(code), re.I), "lighting code in an unlit program"


def test_features_derived_from_a_scene():
    scene = blob_scene()
    # skipping = "auto" resolves on the occupancy: the blobs fill every brick
    # (seen from a few voxels per brick), so none; under a TF that hides the
    # low values they fill over half, so the proxy
    assert brick_occupied_lower_bound(scene, Features(skipping="segments")) > AUTO_NONE_MIN_OCCUPANCY
    assert features_for(scene) == Features(mode="dvr", skipping="none")
    compact = scene.replace(transfer=TransferFunction(((0.0, 0, 0, 0, 0), (0.3, 0.2, 0.5, 1, 0), (1.0, 1, 1, 1, 0.8))))
    assert AUTO_SEGMENTS_MAX_OCCUPANCY < brick_occupied_fraction(compact, Features(skipping="segments")) < 0.9
    assert features_for(compact) == Features(mode="dvr", skipping="proxy")
    clipped = scene.replace(
        clips=(ClipPlane((1, 0, 0), 0.0),), crop=CropBox((-1, -1, -1), (1, 1, 1))
    )
    assert features_for(clipped).clip_planes == 7
    assert features_for(scene.with_render(shadows=True)).shadows
    assert not features_for(scene.with_render(shadows=True)).shadow_volume
    assert features_for(scene.with_render(shadows=True, shadow_method="volume")).shadow_volume
    assert not features_for(scene.with_render(shadow_method="volume")).shadow_volume
    assert features_for(scene.with_render(occlusion=True)).occlusion
    # shadows and occlusion are dvr effects: mip compiles neither
    mip = features_for(scene.with_render(mode="mip", shadows=True, occlusion=True))
    assert not mip.shadows and not mip.occlusion
    uber = uber_features(features_for(scene))
    assert uber.uber and uber.clip_planes == MAX_CLIP_PLANES and uber.shadows and uber.occlusion


def test_feature_counts_are_checked():
    with pytest.raises(ValueError, match="clip_planes"):
        Features(clip_planes=MAX_CLIP_PLANES + 1)
    with pytest.raises(ValueError, match="clip_planes"):
        Features(clip_planes=True)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="shadow_volume: needs shadows"):
        Features(shadow_volume=True)


def test_cli_print_shader_shows_active_or_full_source(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text(
        '[volume]\nsynthetic = "sphere"\nsize = 8\n[transfer]\npoints = [[0.0, 0, 0, 0, 0], [1.0, 1, 1, 1, 1]]\n'
        "[render]\nshadows = true\n[[clip]]\nnormal = [1, 0, 0]\noffset = 0.5\n"
    )
    assert cli.main(["render", str(scene), "--print-shader"]) == 0
    active = capsys.readouterr().out
    assert (
        active.startswith("// features: mode=dvr")
        and "clip_planes=1" in active
        and "shadows" in active
    )
    assert (
        "#if" not in active
        and "shadow_transmittance" in active
        and "ambient_occlusion" not in active
    )
    assert cli.main(["render", str(scene), "--print-shader", "full"]) == 0
    full = capsys.readouterr().out
    assert "#if OCCLUSION" in full and "ambient_occlusion" in full


# ------------------------------------------------------------------ scene keys

BASE = """
[volume]
synthetic = "sphere"
size = 8
[transfer]
points = [[0.0, 0, 0, 0, 0], [1.0, 1, 1, 1, 1]]
"""


def _load(tmp_path: Path, extra: str) -> Scene:
    path = tmp_path / "scene.toml"
    path.write_text(BASE + extra)
    return Scene.load(path)


def test_effect_keys_parse(tmp_path):
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    scene = _load(
        tmp_path,
        (
            "[render]\nshadows = true\nocclusion = true\nocclusion_radius = 2.5\n"
            "[crop]\nmin = [-1, -2, -3]\nmax = [1, 2, 3]\n"
            "[[clip]]\nnormal = [0, 0, 2]\noffset = 1.0\n"
            '[[mesh]]\npath = "m.obj"\ncolor = [1, 0, 0]\nshading = false\n'
            "transform = [[2, 0, 0, 1], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]]\n"
        ),
    )
    assert scene.render.occlusion and scene.render.occlusion_radius == 2.5
    assert scene.crop == CropBox((-1.0, -2.0, -3.0), (1.0, 2.0, 3.0))
    assert len(scene.all_clip_planes) == 7 and scene.all_clip_planes[0].normal == (0.0, 0.0, 2.0)
    assert scene.meshes[0].transform[0] == (2.0, 0.0, 0.0, 1.0) and not scene.meshes[0].shading


@pytest.mark.parametrize(
    "extra, expected",
    [
        ("[render]\nocclusion = 1\n", "[render] occlusion: expected true or false"),
        ("[render]\nocclusion_radius = 0\n", "[render] occlusion_radius"),
        (
            '[render]\nshadow_method = "map"\n',
            "[render] shadow_method: expected one of 'rays', 'volume'",
        ),
        ("[crop]\nmin = [0, 0, 0]\nmax = [1, 0, 1]\n", "min < max along y"),
        ("[crop]\nmin = [0, 0, 0]\n", "[crop] max: required"),
        ("[crop]\nmin = [0, 0, 0]\nmax = [1, 1, 1]\nmaxx = 1\n", "[crop]: unknown key 'maxx'"),
        ("[crop]\nmin = [0, 0]\nmax = [1, 1, 1]\n", "[crop] min: expected 3"),
        (
            '[[mesh]]\npath = "m.obj"\ntransform = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n',
            "[[mesh]] transform",
        ),
        (
            '[[mesh]]\npath = "m.obj"\ntransform = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[1,0,0,1]]\n',
            "last row",
        ),
        (
            '[[mesh]]\npath = "m.obj"\ntransform = [[0,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n',
            "singular",
        ),
        ("[[clip]]\nnormal = [0, 0, 0]\n", "[[clip]] normal: must not be the zero vector"),
        ("[crop]\nmin = [0, 0, 0]\nmax = [1, 1, 1]\n" + "[[clip]]\n" * 9, "at most 14 planes"),
    ],
)
def test_bad_effect_keys_are_one_line_errors(tmp_path, extra, expected):
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(SceneError) as info:
        _load(tmp_path, extra)
    message = str(info.value)
    assert expected in message and "scene.toml" in message and "\n" not in message


def test_a_missing_mesh_extra_is_an_error_naming_it(tmp_path, monkeypatch):
    from glvol.mesh import load_mesh

    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    monkeypatch.setitem(sys.modules, "trimesh", None)  # import trimesh -> ImportError
    with pytest.raises(GlvolError, match=r"'mesh' extra .*glvol\[mesh\]"):
        load_mesh(MeshSpec(tmp_path / "m.obj"))


def test_a_bad_mesh_file_is_an_error_naming_it(tmp_path):
    require_module("trimesh")
    from glvol.mesh import load_mesh

    (tmp_path / "empty.obj").write_text("# nothing\n")
    with pytest.raises(SceneError, match="empty.obj"):
        load_mesh(MeshSpec(tmp_path / "empty.obj"))


@pytest.mark.gl
def test_bench_effects_quick_smoke(tmp_path):
    """The suite runs end to end and writes one row per effect (timings are not checked).

    In a subprocess: the suite makes and releases its own context, which
    must not disturb the session's renderer.
    """
    import csv
    import subprocess

    from tests.conftest import get_renderer

    get_renderer("egl")  # skip (or fail in CI) like every GL test when there is no context
    done = subprocess.run(
        [sys.executable, "-m", "glvol.cli", "bench", "effects", "--quick", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(tmp_path / "effects.csv")))
    effects_measured = {row["effect"] for row in rows}
    assert {"clip plane", "crop box", "shadows", "occlusion"} <= effects_measured
    for row in rows:
        assert float(row["specialized_on_ms"]) > 0 and float(row["uber_on_ms"]) > 0


def test_the_effects_example_scene_loads_with_every_effect():
    scene = Scene.load(Path(__file__).resolve().parent.parent / "examples" / "effects.toml")
    features = features_for(scene)
    assert features.clip_planes == 7 and features.mesh and features.shadows and features.occlusion
