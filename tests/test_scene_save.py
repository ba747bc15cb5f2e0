"""Scene.save writes TOML that loads back to the same scene and the same render."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

import glvol
from glvol.camera import Camera
from glvol.scene import IsoSurface, Light, Scene
from glvol.scene_write import _toml_value

from .helpers import blob_scene, require_module


def _same(a: Scene, b: Scene) -> None:
    assert a.render == b.render
    assert a.camera == b.camera
    assert a.transfer == b.transfer
    assert (a.isos, a.lights, a.clips) == (b.isos, b.lights, b.clips)
    assert a.volume.spacing == b.volume.spacing
    np.testing.assert_array_equal(a.volume.data, b.volume.data)


def test_file_scene_round_trips(tmp_path):
    data = (np.arange(5 * 6 * 7, dtype=np.uint16).reshape(5, 6, 7) * 3).astype(">u2")
    (tmp_path / "vol").mkdir()
    data.tofile(tmp_path / "vol" / "v.raw")
    (tmp_path / "a.toml").write_text(
        '[volume]\npath = "vol/v.raw"\nshape = [5, 6, 7]\ndtype = "uint16"\nbyte_order = "big"\n'
        "spacing = [0.1, 0.25, 1e-3]\n"
        "[transfer]\npoints = [[0, 0, 0, 0, 0], [0.1, 0.3, 0.2, 0.1, 0.333333333333333314829616256247]]\n"
        'reference_step = 0.7\n[render]\nmode = "mip"\nwidth = 9\nheight = 7\nstep = 0.123456789\n'
        '[camera]\nprojection = "orthographic"\northo_height = 12.5\neye = [1, 2, 3]\nup = [0, 0, 1]\n'
        "[[light]]\ndirection = [1, -1, 0]\nintensity = 2.5\n"
    )
    a = Scene.load(tmp_path / "a.toml")
    out = tmp_path / "sub"
    out.mkdir()
    a.save(out / "b.toml")
    text = (out / "b.toml").read_text()
    assert 'path = "../vol/v.raw"' in text  # relative to the new file's folder
    _same(a, Scene.load(out / "b.toml"))


def test_code_scene_writes_its_array_beside_the_file(tmp_path):
    scene = blob_scene(size=12, image=16).replace(
        isos=(IsoSurface(0.4, (1.0, 0.5, 0.0), 0.75),),
        lights=(Light((0.0, 0.0, -1.0)),),
        camera=Camera(eye=(10.0, 20.0, 30.0), up=(0.0, 1.0, 0.0), fov=47.123),
    )
    scene.save(tmp_path / "s.toml")
    assert (tmp_path / "s.volume.npy").is_file()
    _same(scene, Scene.load(tmp_path / "s.toml"))


@pytest.mark.gl
def test_saved_scene_renders_identically(tmp_path, renderer):
    scene = Scene.load("examples/demo.toml").with_render(width=24, height=20, step=0.8)
    scene.save(tmp_path / "again.toml")
    again = Scene.load(tmp_path / "again.toml")
    np.testing.assert_array_equal(renderer.render(again), renderer.render(scene))


@pytest.mark.parametrize("value", [0.1, 1e-300, 1.7976931348623157e308, -2.5e-7, 3.0, 12345678901234567.0])
def test_floats_read_back_bit_exact(value):
    assert tomllib.loads(f"x = {_toml_value(value)}")["x"] == value


def test_strings_are_escaped():
    text = 'a "quoted" \\ path\twith\nnewline \x01'
    assert tomllib.loads(f"x = {_toml_value(text)}")["x"] == text


def test_non_finite_numbers_are_refused():
    with pytest.raises(glvol.SceneError, match="non-finite"):
        _toml_value(float("nan"))


# ------------------------------------------------------------------ every key the loader accepts
#
# The loader's schema is what it asks its tables for (scene_read._Table records
# every key into ``schema_log``); a key added to the loader without save
# support makes test_save_writes_every_key_the_loader_accepts fail.

MESH_PLY = ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
            "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")

COMMON = """
[transfer]
points = [[0.0, 0, 0, 0, 0], [0.5, 0.2, 0.4, 0.6, 0.3], [1.0, 1, 0.5, 0.25, 0.9]]
reference_step = 0.75

[render]
mode = "dvr"
width = 11
height = 7
step = 0.37
termination = 0.95
background = [0.1, 0.2, 0.3]
refine = 3
refine_method = "secant"
adaptive = true
filter = "cubic"
tf_resolution = 1000
opacity_correction = false
brick_size = 30
memory_budget = "64MiB"
preintegrated = false
accumulation = "log"
jitter = true
skipping = "segments"
shading = true
shadows = true
shadow_method = "volume"
occlusion = true
occlusion_radius = 2.5
aov = ["steps"]

[camera]
projection = "orthographic"
eye = [3, 4, 50]
target = [0.5, -0.25, 0.125]
up = [0, 0.9, 0.1]
ortho_height = 17.5

[[iso]]
value = 0.3
color = [0.9, 0.5, 0.1]
opacity = 0.6

[[light]]
direction = [1, -2, -3]
color = [1, 0.9, 0.8]
intensity = 1.5

[[clip]]
normal = [0, 1, 0.5]
offset = 1.25

[[mesh]]
path = "m.ply"
color = [0.2, 0.3, 0.4]
shading = false
transform = [[2, 0, 0, 1], [0, 0.5, 0, -2], [0, 0, 1.5, 3], [0, 0, 0, 1]]

[crop]
min = [-3, -2.5, -1]
max = [2, 3.5, 4]
"""


TF2D = "[transfer2d]\nvalue_range = [0.0, 1.0]\ngradient_range = [0.0, 0.5]\nreference_step = 0.75\n"


def _scenes(tmp_path: Path) -> dict[str, Path]:
    """Scenes that between them set every key the loader knows to a non-default value."""
    nrrd = require_module("nrrd")
    (tmp_path / "m.ply").write_text(MESH_PLY)
    (np.arange(3 * 4 * 5, dtype=">u2").reshape(3, 4, 5)).tofile(tmp_path / "v.dat")
    (tmp_path / "hdr").mkdir()
    (tmp_path / "data.raw").write_bytes(bytes(range(3 * 4 * 5)))
    nrrd.write(str(tmp_path / "hdr" / "v.nhdr"), np.zeros((5, 4, 3), np.uint8),
               {"space": "RAS", "space directions": np.diag([1.0, 2.0, 3.0]) @ _rotation(3.0), "encoding": "raw"},
               detached_header=True)
    text = (tmp_path / "hdr" / "v.nhdr").read_text()
    (tmp_path / "hdr" / "v.nhdr").write_text(
        "\n".join("data file: ../data.raw" if line.startswith("data file") else line for line in text.splitlines())
        + "\n")
    volumes = {
        "synthetic": '[volume]\nsynthetic = "blobs"\nsize = 9\nspacing = [0.5, 0.75, 1.25]\nnonfinite = "max"\n',
        "raw": '[volume]\npath = "v.dat"\nshape = [3, 4, 5]\ndtype = "uint16"\nbyte_order = "big"\nlazy = false\n',
        "nrrd": '[volume]\npath = "hdr/v.nhdr"\noblique = "nearest"\nallow_outside_data = true\n',
    }
    volumes["oriented"] = volumes["raw"] + 'orientation = "LPI"\n'
    np.save(tmp_path / "labels.npy", (np.arange(60).reshape(3, 4, 5) % 3).astype(np.int32))
    volumes["layers"] = LAYERS
    volumes["preset-view"] = volumes["synthetic"]
    volumes["window"] = volumes["synthetic"]
    volumes["tf2d-widgets"] = volumes["synthetic"]
    volumes["tf2d-table"] = volumes["synthetic"]
    np.save(tmp_path / "tf2d.npy", np.full((3, 4, 4), 0.25))
    np.save(tmp_path / "series.npy", np.arange(2 * 3 * 4 * 5, dtype=np.uint16).reshape(2, 3, 4, 5))
    for k in range(2):
        np.save(tmp_path / f"t{k}.npy", np.full((3, 4, 5), k, np.uint8))
    volumes["series"] = '[volume]\npath = "series.npy"\ntime = 1\norientation = "LPS"\n'
    volumes["series-paths"] = '[volume]\npaths = ["t0.npy", "t1.npy"]\ntime = 0\n'
    zarr = require_module("zarr")  # a store by URL ([volume] url, fsspec)
    zarr.create_array(str(tmp_path / "u.zarr"), shape=(3, 4, 5), chunks=(2, 2, 2), dtype="uint8")[:] = 7
    volumes["zarr-url"] = f'[volume]\nurl = "{(tmp_path / "u.zarr").as_uri()}"\nspacing = [1.0, 2.0, 0.5]\n'
    out = {}
    for name, volume in volumes.items():
        out[name] = tmp_path / f"{name}.toml"
        common = COMMON
        if name in ("synthetic", "preset-view", "window"):  # the perspective camera's key
            common = common.replace('projection = "orthographic"', 'projection = "perspective"')
            common = common.replace("ortho_height = 17.5", "fov = 41.5")
        transfer = common[common.index("[transfer]"):common.index("[render]")]
        camera = common[common.index("[camera]"):common.index("[[iso]]")]
        if name == "preset-view":  # a range-relative preset and a named view with every modifier
            common = common.replace(transfer, '[transfer]\npreset = "mri-head"\nrange = [0.1, 0.9]\n'
                                    'reference_step = 0.75\n\n')
            common = common.replace(camera, '[camera]\nview = "left"\ndistance = 40.0\nzoom = 1.5\n'
                                    'azimuth = 20.0\nelevation = -10.0\ntarget = [0.5, 0, 0]\nfov = 41.5\n\n')
        if name == "window":
            common = common.replace(transfer, "[transfer]\nwindow = [0.4, 0.5]\n\n")
        if name == "tf2d-widgets":  # [transfer2d] instead of [transfer]
            common = common.replace(transfer, TF2D + 'resolution = [9, 5]\n\n[[transfer2d.widget]]\n'
                                    'shape = "triangle"\nvalue = 0.5\nwidth = 0.25\ngradient = [0.0, 0.5]\n'
                                    'color = [1, 0.5, 0]\nopacity = 0.5\n\n')
        if name == "tf2d-table":
            common = common.replace(transfer, TF2D + 'table = "tf2d.npy"\n\n')
        if name == "layers":  # each [[volume]] has its own transfer; blend is for several volumes
            common = common.replace(transfer, "").replace('mode = "dvr"\n', 'mode = "dvr"\nblend = "additive"\n')
            common = common.replace('accumulation = "log"\n', "").replace("shadows = true\n", "")
        out[name].write_text(volume + common)
    return out


LAYERS = """[[volume]]
synthetic = "blobs"
size = 9
spacing = [0.5, 0.75, 1.25]
mask = 1
mask_labels = [2]
[volume.transfer]
preset = "ramp"
range = [0.1, 0.9]

[[volume]]
path = "labels.npy"
spacing = [2.0, 1.0, 1.0]
orientation = "LPS"
labels = true
label_opacity = 0.25
reference_step = 2.0
label_boundaries = "smooth"
visible = false
transform = [[0, -1, 0, 1], [1, 0, 0, 0], [0, 0, 1, 0.5], [0, 0, 0, 1]]
[[volume.label]]
value = 1
color = [0.1, 0.2, 0.3]
opacity = 0.75
visible = false
name = "liver"

[[volume]]
synthetic = "sphere"
size = 5
[volume.transfer]
points = [[0.0, 0, 0, 0, 0], [1.0, 0.5, 0.5, 1, 0.5]]
reference_step = 0.5
"""


def _rotation(degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


def _loader_schema(paths) -> set[tuple[str, str]]:
    from glvol.scene_read import _Table

    _Table.schema_log = set()
    try:
        for path in paths:
            Scene.load(path)
        return set(_Table.schema_log)
    finally:
        _Table.schema_log = None


def _keys_in(doc: dict) -> set[tuple[str, str]]:
    keys = set()
    for table, value in doc.items():
        if isinstance(value, list):  # array of tables
            keys |= {(f"[[{table}]]", k) for item in value for k in item}
            for item in value:  # [[volume]]'s [volume.transfer] and [[volume.label]]
                for k, sub in item.items():
                    for entry in sub if isinstance(sub, list) else [sub]:
                        if isinstance(entry, dict):
                            keys |= {(f"[[{table}]].{k}", kk) for kk in entry}
        else:
            keys |= {(f"[{table}]", k) for k in value}
    return keys


def _shared_tables(keys: set[tuple[str, str]]) -> set[tuple[str, str]]:
    """[[volume]] entries read and write the [volume] and [transfer] keys with the same code
    (scene_read._load_volume / _load_transfer, scene_write._volume_items / _transfer_toml): counted as those tables'."""
    from glvol.scene_read import _LAYER_KEYS

    out = set()
    for table, key in keys:
        if table == "[[volume]]" and key not in _LAYER_KEYS:
            table = "[volume]"
        elif table == "[[volume]].transfer":
            table = "[transfer]"
        out.add((table, key))
    return out


def test_save_writes_every_key_the_loader_accepts(tmp_path):
    scenes = _scenes(tmp_path)
    schema = _shared_tables(_loader_schema(scenes.values()))
    assert len(schema) > 50 and ("[crop]", "min") in schema and ("[[mesh]]", "transform") in schema
    written = set()
    (tmp_path / "saved").mkdir()
    for name, path in scenes.items():
        saved = Scene.load(path).save(tmp_path / "saved" / f"{name}.toml")
        written |= _keys_in(tomllib.loads(saved.read_text()))
    written = _shared_tables(written)
    assert schema - written == set(), f"keys the loader accepts but Scene.save never writes: {schema - written}"
    assert written - schema == set(), f"keys Scene.save writes that the loader does not know: {written - schema}"


@pytest.mark.parametrize("name", ["synthetic", "raw", "nrrd", "oriented", "preset-view", "window", "tf2d-widgets",
                                  "tf2d-table", "series", "series-paths", "layers", "zarr-url"])
def test_every_key_round_trips(tmp_path, name):
    path = _scenes(tmp_path)[name]
    a = Scene.load(path)
    (tmp_path / "saved").mkdir()
    b = Scene.load(a.save(tmp_path / "saved" / "s.toml"))
    for key in ("transfer", "render", "camera", "isos", "lights", "clips", "meshes", "crop", "transfer2d"):
        assert getattr(a, key) == getattr(b, key), key
    assert len(a.layers) == len(b.layers) == (3 if name == "layers" else 0)
    for la, lb in zip(a.layers, b.layers, strict=True):
        assert (la.transfer, la.transform, la.labels, la.mask, la.visible) == \
            (lb.transfer, lb.transform, lb.labels, lb.mask, lb.visible)
        np.testing.assert_array_equal(la.volume.data, lb.volume.data)
        assert la.volume.spacing == lb.volume.spacing
    assert a.crop is not None and a.meshes[0].transform[0] == (2.0, 0.0, 0.0, 1.0)
    assert a.volume.spacing == b.volume.spacing
    np.testing.assert_array_equal(a.volume.data, b.volume.data)
    assert a.source.options == b.source.options and a.source.nonfinite == b.source.nonfinite
    assert (a.source.synthetic, a.source.size, a.source.url) == (b.source.synthetic, b.source.size, b.source.url)
    assert Path(a.source.path or ".").resolve() == Path(b.source.path or ".").resolve()
    assert (a.source.time, a.source.steps) == (b.source.time, b.source.steps)
    assert [p.resolve() for p in a.source.paths or ()] == [p.resolve() for p in b.source.paths or ()]


def test_presets_windows_and_views_are_saved_as_written_while_they_still_resolve_the_same(tmp_path):
    """The file keeps the user's intent; once the TF or camera is changed in code, the values are written."""
    scenes = _scenes(tmp_path)
    (tmp_path / "saved").mkdir()
    a = Scene.load(scenes["preset-view"])
    text = a.save(tmp_path / "saved" / "a.toml").read_text()
    assert 'preset = "mri-head"' in text and 'view = "left"' in text and "eye" not in text
    moved = a.replace(camera=dataclasses.replace(a.camera, eye=(1.0, 2.0, 30.0)))
    text = moved.save(tmp_path / "saved" / "b.toml").read_text()
    assert "view = " not in text and "eye = [1.0, 2.0, 30.0]" in text
    assert Scene.load(tmp_path / "saved" / "b.toml").camera == moved.camera
    wider = a.with_render(width=23)  # a named view is fitted to the aspect: it would move, so the eye is written
    saved = Scene.load(wider.save(tmp_path / "saved" / "c.toml"))
    assert saved.camera == wider.camera
