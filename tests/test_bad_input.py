"""Bad input: every scene field, every file problem.  Each case must give a
one-line error naming the key or file, exit code 2 from the CLI, no
traceback, and no output file.  Table-driven over every key of every table.
(NRRD/NIfTI/TIFF/DICOM header errors belong to the readers' own tests.)"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import glvol
from glvol import cli, image_files, io
from glvol.errors import GlvolError, SceneError, VolumeError
from glvol.scene import Scene

from .helpers import missing

BASE = {
    "volume": 'synthetic = "sphere"\nsize = 8',
    "transfer": "points = [[0.0, 0, 0, 0, 0], [1.0, 1, 1, 1, 1]]",
    "render": "width = 8\nheight = 8",
    "camera": "eye = [0, 0, 40]",
}


def scene_text(tables: dict[str, str], extra: str = "") -> str:
    return "".join(f"[{name}]\n{body}\n\n" for name, body in tables.items()) + extra


def with_key(table: str, line: str, drop: tuple[str, ...] = ()) -> dict[str, str]:
    """BASE with ``line`` added to ``[table]`` (and keys in ``drop`` removed)."""
    tables = dict(BASE)
    body = "\n".join(x for x in tables.get(table, "").splitlines() if x.split(" =")[0] not in drop)
    tables[table] = (body + "\n" + line).strip()
    return tables


def expect_error(tmp_path: Path, capsys, text: str, *needles: str, error=SceneError) -> str:
    path = tmp_path / "scene.toml"
    path.write_text(text)
    out = tmp_path / "out.png"
    with pytest.raises(error) as info:
        Scene.load(path)
    message = str(info.value)
    assert "\n" not in message
    for needle in (str(path), *needles):
        assert needle in message, (needle, message)
    code = cli.main(["render", str(path), "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("glvol: error: ") and all(n in err for n in needles), err
    assert not out.exists() and not list(tmp_path.glob(".out.*"))
    return message


# ------------------------------------------------------------------ scene fields

# (table, TOML line, what the message must contain); every key of every table
FIELD_CASES = [
    # [volume]
    ("volume", "spacing = [1, -1, 1]", "[volume] spacing"),
    ("volume", "spacing = [1, 0, 1]", "[volume] spacing"),
    ("volume", "spacing = [1, 1]", "[volume] spacing"),
    ("volume", 'spacing = "1"', "[volume] spacing"),
    ("volume", "spacing = [1, inf, 1]", "[volume] spacing"),
    ("volume", "spacing = [1, nan, 1]", "[volume] spacing"),
    ("volume", 'nonfinite = "drop"', "[volume] nonfinite"),
    ("volume", "nonfinite = 0", "[volume] nonfinite"),
    ("volume", "size = 0", "[volume] size"),
    ("volume", "size = 2000", "[volume] size"),
    ("volume", "size = 8.5", "[volume] size"),
    ("volume", 'synthetic = "cube"', "[volume] synthetic"),
    ("volume", "colour = 1", "unknown key 'colour'"),
    # [transfer]
    ("transfer", "reference_step = 0", "[transfer] reference_step"),
    ("transfer", "reference_step = -1", "[transfer] reference_step"),
    ("transfer", 'reference_step = "1"', "[transfer] reference_step"),
    ("transfer", "reference_step = inf", "[transfer] reference_step"),
    ("transfer", "opacity = 1", "unknown key 'opacity'"),
    # [render]
    ("render", 'mode = "xray"', "[render] mode"),
    ("render", "mode = 1", "[render] mode"),
    ("render", "width = 0", "[render] width"),
    ("render", "width = 8.0", "[render] width"),
    ("render", "width = true", "[render] width"),
    ("render", "height = -3", "[render] height"),
    ("render", "height = 100000", "[render] height"),
    ("render", "step = 0", "[render] step"),
    ("render", "step = -0.5", "[render] step"),
    ("render", "step = nan", "[render] step"),
    ("render", "step = inf", "[render] step"),
    ("render", 'step = "fine"', "[render] step"),
    ("render", "termination = 0", "[render] termination"),
    ("render", "termination = 1.5", "[render] termination"),
    ("render", "background = [2, 0, 0]", "[render] background"),
    ("render", "background = [-0.1, 0, 0]", "[render] background"),
    ("render", "background = [0, 0]", "[render] background"),
    ("render", 'background = "black"', "[render] background"),
    ("render", "refine = -1", "[render] refine"),
    ("render", "refine = 1.5", "[render] refine"),
    ("render", 'filter = "bicubic"', "[render] filter"),
    ("render", "tf_resolution = 1", "[render] tf_resolution"),
    ("render", "tf_resolution = 1e6", "[render] tf_resolution"),
    ("render", "opacity_correction = 1", "[render] opacity_correction"),
    ("render", 'preintegrated = "yes"', "[render] preintegrated"),
    ("render", "jitter = 0", "[render] jitter"),
    ("render", 'skipping = "octree"', "[render] skipping"),
    ("render", "shading = 1", "[render] shading"),
    ("render", "shadows = []", "[render] shadows"),
    ("render", 'aov = ["depth"]', "[render] aov"),
    ("render", 'aov = "steps"', "[render] aov"),
    ("render", "stepp = 1.0", "unknown key 'stepp'"),
    # [camera]
    ("camera", "fov = 0", "[camera] fov"),
    ("camera", "fov = 180", "[camera] fov"),
    ("camera", "fov = -10", "[camera] fov"),
    ("camera", 'fov = "wide"', "[camera] fov"),
    ("camera", "target = [0, 0, 40]", "same point"),
    ("camera", "up = [0, 0, 1]", "parallel"),
    ("camera", "up = [0, 0, -3]", "parallel"),
    ("camera", "up = [0, 0, 0]", "[camera] up"),
    ("camera", "up = [0, 1]", "[camera] up"),
    ("camera", 'target = ["a", 0, 0]', "[camera] target"),
    ("camera", 'projection = "fisheye"', "[camera] projection"),
    ("camera", "ortho_height = 10", "[camera] ortho_height"),
    ("camera", "dolly = 2", "unknown key 'dolly'"),
]


@pytest.mark.parametrize(
    "table, line, needle", FIELD_CASES, ids=[f"{t}:{x}" for t, x, _ in FIELD_CASES]
)
def test_bad_scene_field(tmp_path, capsys, table, line, needle):
    key = line.split(" =")[0]
    text = scene_text(with_key(table, line, drop=(key,)))
    expect_error(tmp_path, capsys, text, needle)


def test_eye_key_errors_are_named(tmp_path, capsys):
    for line, needle in (
        ("eye = [0, 0]", "[camera] eye"),
        ('eye = "here"', "[camera] eye"),
        ("eye = [0, 0, inf]", "[camera] eye"),
    ):
        expect_error(tmp_path, capsys, scene_text(with_key("camera", line, drop=("eye",))), needle)


def test_orthographic_needs_ortho_height_and_rejects_fov(tmp_path, capsys):
    ortho = with_key("camera", 'projection = "orthographic"')
    expect_error(tmp_path, capsys, scene_text(ortho), "[camera] ortho_height")
    expect_error(
        tmp_path,
        capsys,
        scene_text(with_key("camera", 'projection = "orthographic"\northo_height = 0')),
        "[camera] ortho_height",
    )
    expect_error(
        tmp_path,
        capsys,
        scene_text(with_key("camera", 'projection = "orthographic"\northo_height = 5\nfov = 30')),
        "[camera] fov",
    )


TF_CASES = [
    ("points = []", "at least one"),
    ("points = [[0.5, 0, 0, 0, 0], [0.2, 1, 1, 1, 1]]", "sorted"),
    ("points = [[0.0, 1.5, 0, 0, 0]]", "r must be in [0, 1]"),
    ("points = [[0.0, 0, -0.1, 0, 0]]", "g must be in [0, 1]"),
    ("points = [[0.0, 0, 0, 2, 0]]", "b must be in [0, 1]"),
    ("points = [[0.0, 0, 0, 0, 1.0000001]]", "a must be in [0, 1]"),
    ("points = [[0.0, 0, 0, 0]]", "points[0]"),
    ("points = [[0.0, 0, 0, 0, 0, 0]]", "points[0]"),
    ("points = [[nan, 0, 0, 0, 0]]", "points[0]"),
    ("points = [[inf, 0, 0, 0, 0]]", "points[0]"),
    ('points = [["a", 0, 0, 0, 0]]', "points[0]"),
    ("points = [0.0, 0, 0, 0, 0]", "points[0]"),
    ("points = 1", "[transfer] points"),
    ("points = [[0.0, 0, 0, 0, nan]]", "points[0]"),
]


@pytest.mark.parametrize("line, needle", TF_CASES, ids=[c[0] for c in TF_CASES])
def test_bad_transfer_points(tmp_path, capsys, line, needle):
    expect_error(
        tmp_path,
        capsys,
        scene_text(with_key("transfer", line, drop=("points",))),
        "[transfer]",
        needle,
    )


TABLE_CASES = [
    ("[sky]\ncolor = 1\n", "unknown table [sky]"),
    ("[[light]]\ndirection = [0, 0, 0]\n", "[[light]] direction"),
    ("[[light]]\ncolor = [1, 2, 1]\n", "[[light]] color"),
    ("[[light]]\nintensity = -1\n", "[[light]] intensity"),
    ("[[light]]\nintensity = inf\n", ("[[light]]", "intensity")),
    ("[[light]]\nposition = [0, 0, 1]\n", "unknown key 'position'"),
    ("[light]\ndirection = [0, 0, 1]\n", "[[light]]"),
    ("[[clip]]\nnormal = [0, 0, 0]\n", "[[clip]] normal"),
    ("[[clip]]\noffset = nan\n", ("[[clip]]", "offset")),
    ('[[clip]]\noffset = "x"\n', ("[[clip]]", "offset")),
    ("[[mesh]]\ncolor = [1, 1, 1]\n", "[[mesh]][0] path"),
    ('[[mesh]]\npath = "missing.ply"\n', "missing.ply"),
    ("[[iso]]\nvalue = nan\n", "[[iso]]"),
    ("[[iso]]\nvalue = 0.5\nopacity = 2\n", "[[iso]] opacity"),
    ("[[iso]]\nvalue = 0.5\ncolor = [0, 0, 5]\n", "[[iso]] color"),
    ("[[iso]]\ncolor = [1, 1, 1]\n", "value"),
    ("[[iso]]\nvalue = 0.5\nshine = 1\n", "unknown key 'shine'"),
]


@pytest.mark.parametrize(
    "extra, needle",
    TABLE_CASES,
    ids=[c[0].split("\n")[0] + c[0].split("\n")[1] for c in TABLE_CASES],
)
def test_bad_array_tables(tmp_path, capsys, extra, needle):
    needles = needle if isinstance(needle, tuple) else (needle,)
    expect_error(tmp_path, capsys, scene_text(BASE, extra), *needles)


def test_structural_errors(tmp_path, capsys):
    expect_error(
        tmp_path, capsys, scene_text({k: v for k, v in BASE.items() if k != "volume"}), "[volume]"
    )
    expect_error(
        tmp_path,
        capsys,
        scene_text({k: v for k, v in BASE.items() if k != "transfer"}),
        "[transfer]",
    )
    expect_error(tmp_path, capsys, scene_text(with_key("render", 'mode = "iso"')), "[[iso]]")
    expect_error(
        tmp_path,
        capsys,
        scene_text(with_key("volume", 'path = "v.npy"')),
        "exactly one of path or synthetic",
    )
    expect_error(tmp_path, capsys, "volume = 5\n", "[volume]")
    expect_error(tmp_path, capsys, scene_text(BASE) + "[render\n", "invalid TOML")


# ------------------------------------------------------------------ files


def npy_scene(tmp_path: Path, name: str = "v.npy", extra: str = "") -> str:
    return scene_text(
        with_key(
            "volume",
            f'path = "{name}"' + (f"\n{extra}" if extra else ""),
            drop=("synthetic", "size"),
        )
    )


def test_missing_volume_file(tmp_path, capsys):
    expect_error(
        tmp_path,
        capsys,
        npy_scene(tmp_path, "nothing.npy"),
        "nothing.npy",
        "not found",
        error=VolumeError,
    )


def test_truncated_npy(tmp_path, capsys):
    np.save(tmp_path / "v.npy", np.zeros((8, 8, 8), np.float32))
    data = (tmp_path / "v.npy").read_bytes()
    (tmp_path / "v.npy").write_bytes(data[: len(data) - 100])
    expect_error(tmp_path, capsys, npy_scene(tmp_path), "v.npy", "truncated", error=VolumeError)
    (tmp_path / "v.npy").write_bytes(data[:40])  # cut inside the header
    expect_error(tmp_path, capsys, npy_scene(tmp_path), "v.npy", error=VolumeError)
    (tmp_path / "v.npy").write_bytes(b"not an npy file at all")
    expect_error(
        tmp_path, capsys, npy_scene(tmp_path), "v.npy", "not a valid .npy", error=VolumeError
    )


def test_pickled_npy_is_refused_without_unpickling(tmp_path, capsys):
    """An object array would run arbitrary code when unpickled; the header
    is read first and the file refused (the payload is never loaded)."""
    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    arr = np.empty((1, 1, 1), dtype=object)
    arr[0, 0, 0] = Payload()
    np.save(tmp_path / "v.npy", arr, allow_pickle=True)
    expect_error(tmp_path, capsys, npy_scene(tmp_path), "v.npy", "pickled", error=VolumeError)
    assert not marker.exists()


def _npy_header_only(path: Path, shape: tuple[int, ...], dtype: str = "<f4") -> None:
    header = {"descr": dtype, "fortran_order": False, "shape": shape}
    with open(path, "wb") as fh:
        np.lib.format.write_array_header_1_0(fh, header)
        fh.write(b"\0" * 64)


def test_npy_header_claiming_more_than_memory_is_refused_before_allocating(tmp_path, capsys):
    import tracemalloc

    _npy_header_only(tmp_path / "v.npy", (100000, 100000, 100000))
    tracemalloc.start()
    with pytest.raises(VolumeError, match="GiB"):
        io.read_volume(tmp_path / "v.npy")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 1 << 20, peak
    expect_error(tmp_path, capsys, npy_scene(tmp_path), "v.npy", "header claims", error=VolumeError)


def test_raw_size_must_match_shape_times_dtype(tmp_path, capsys):
    np.zeros((4, 5, 6), np.uint16).tofile(tmp_path / "v.raw")
    ok = npy_scene(tmp_path, "v.raw", 'shape = [4, 5, 6]\ndtype = "uint16"')
    assert Scene.load(_write(tmp_path, ok)).volume.shape == (4, 5, 6)
    expect_error(
        tmp_path,
        capsys,
        npy_scene(tmp_path, "v.raw", 'shape = [4, 5, 7]\ndtype = "uint16"'),
        "v.raw",
        "240 bytes",
        error=VolumeError,
    )
    expect_error(
        tmp_path,
        capsys,
        npy_scene(tmp_path, "v.raw", 'shape = [4, 5, 6]\ndtype = "float32"'),
        "v.raw",
        error=VolumeError,
    )
    expect_error(
        tmp_path, capsys, npy_scene(tmp_path, "v.raw", "shape = [4, 5, 6]"), "v.raw", "dtype"
    )
    expect_error(
        tmp_path,
        capsys,
        npy_scene(tmp_path, "v.raw", 'shape = [4, 5]\ndtype = "uint16"'),
        "[volume] shape",
    )
    expect_error(
        tmp_path,
        capsys,
        npy_scene(tmp_path, "v.raw", 'shape = [4, 0, 6]\ndtype = "uint16"'),
        "[volume] shape",
    )
    expect_error(
        tmp_path,
        capsys,
        npy_scene(tmp_path, "v.raw", 'shape = [4, 5, 6]\ndtype = "int64"'),
        "[volume] dtype",
    )
    expect_error(
        tmp_path,
        capsys,
        npy_scene(tmp_path, "v.raw", 'shape = [4, 5, 6]\ndtype = "uint16"\nbyte_order = "middle"'),
        "[volume] byte_order",
    )
    expect_error(
        tmp_path,
        capsys,
        npy_scene(tmp_path, "v.raw", 'shape = [100000, 100000, 100000]\ndtype = "uint16"'),
        "v.raw",
        "header claims",
        error=VolumeError,
    )
    np.save(tmp_path / "v.npy", np.zeros((2, 2, 2), np.float32))
    expect_error(
        tmp_path, capsys, npy_scene(tmp_path, "v.npy", "shape = [2, 2, 2]"), "only for raw files"
    )


def test_big_endian_raw_and_npy_read_as_the_same_numbers(tmp_path):
    data = (np.arange(60, dtype=np.float32) - 30.5).reshape(3, 4, 5)
    data.astype(">f4").tofile(tmp_path / "v.raw")
    scene = Scene.load(
        _write(
            tmp_path,
            npy_scene(
                tmp_path, "v.raw", 'shape = [3, 4, 5]\ndtype = "float32"\nbyte_order = "big"'
            ),
        )
    )
    np.testing.assert_array_equal(scene.volume.data, data)
    np.save(tmp_path / "b.npy", data.astype(">f4"))
    np.testing.assert_array_equal(
        Scene.load(_write(tmp_path, npy_scene(tmp_path, "b.npy"))).volume.data, data
    )
    np.save(tmp_path / "i.npy", data.astype(">i2"))
    np.testing.assert_array_equal(
        Scene.load(_write(tmp_path, npy_scene(tmp_path, "i.npy"))).volume.data,
        data.astype(np.int16),
    )


@pytest.mark.parametrize(
    "array, needle",
    [
        (np.zeros((2, 2, 2, 2, 2), np.float32), "3-D"),  # 4-D is a time series (tests/test_time_series.py)
        (np.zeros((4, 4), np.float32), "3-D"),
        (np.zeros((0, 4, 4), np.float32), "empty"),
        (np.zeros((4, 0, 0), np.uint8), "empty"),
        (np.zeros((2, 2, 2), np.complex64), "dtype"),
        (np.zeros((2, 2, 2), np.bool_), "dtype"),
        (np.zeros((2, 2, 2), np.int64), "dtype"),
        (np.zeros((2, 2, 2), np.float16), "dtype"),
        (np.zeros((2, 2, 2), [("a", "<f4"), ("b", "<f4")]), "dtype"),
        (np.float32(3.0), "3-D"),
        (np.full((2, 2, 2), 1e300), "float32 range"),
    ],
    ids=[
        "5-D",
        "2-D",
        "0-size",
        "0-size-2",
        "complex",
        "bool",
        "int64",
        "float16",
        "structured",
        "0-d",
        "f64-overflow",
    ],
)
def test_unusable_arrays_in_npy_files(tmp_path, capsys, array, needle):
    np.save(tmp_path / "v.npy", array)
    expect_error(tmp_path, capsys, npy_scene(tmp_path), "v.npy", needle, error=VolumeError)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_voxels_are_an_error_unless_a_policy_is_set(tmp_path, capsys, bad):
    data = np.linspace(-2.0, 3.0, 27, dtype=np.float32).reshape(3, 3, 3)
    data[2, 1, 0] = bad
    data[2, 2, 2] = np.nan
    np.save(tmp_path / "v.npy", data)
    expect_error(
        tmp_path,
        capsys,
        npy_scene(tmp_path),
        "v.npy",
        "2 non-finite",
        "[2, 1, 0]",
        "nonfinite",
        error=VolumeError,
    )
    finite = data[np.isfinite(data)]
    for policy, fill in (("zero", 0.0), ("min", finite.min()), ("max", finite.max())):
        volume = Scene.load(
            _write(tmp_path, npy_scene(tmp_path, extra=f'nonfinite = "{policy}"'))
        ).volume
        assert volume.data[2, 1, 0] == fill and volume.data[2, 2, 2] == fill
        assert np.all(np.isfinite(volume.data))
    data[...] = np.nan
    np.save(tmp_path / "v.npy", data)
    expect_error(
        tmp_path,
        capsys,
        npy_scene(tmp_path, extra='nonfinite = "zero"'),
        "every voxel",
        error=VolumeError,
    )


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scene.toml"
    path.write_text(text)
    return path


# ------------------------------------------------------------------ nothing partial left behind


def test_failed_image_write_leaves_no_file_and_keeps_an_old_one(tmp_path, monkeypatch):
    import OpenImageIO as oiio

    target = tmp_path / "out.png"
    target.write_bytes(b"old image")
    real_create = oiio.ImageOutput.create

    class Failing:
        def __init__(self, inner):
            self.inner = inner

        def open(self, *args):
            return self.inner.open(*args)

        def write_image(self, pixels):
            self.inner.write_image(pixels[: len(pixels) // 2])  # half written, then failure
            return False

        def close(self):
            return self.inner.close()

        def geterror(self):
            return "disk full (simulated)"

    monkeypatch.setattr(oiio.ImageOutput, "create", lambda name: Failing(real_create(name)))
    with pytest.raises(GlvolError, match="disk full"):
        io.write_image(target, np.zeros((4, 4, 4), np.float32))
    assert target.read_bytes() == b"old image"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.png"]


def test_exception_during_write_leaves_no_temporary(tmp_path, monkeypatch):
    import OpenImageIO as oiio

    def boom(name):
        raise KeyboardInterrupt

    monkeypatch.setattr(oiio.ImageOutput, "create", boom)
    with pytest.raises(KeyboardInterrupt):
        io.write_image(tmp_path / "x.exr", np.zeros((2, 2, 4), np.float32))
    assert list(tmp_path.iterdir()) == []


def test_failed_render_writes_no_output(tmp_path, capsys):
    """The scene loads, the render fails (volume too large for the GL
    implementation's 3-D textures, so bricked, memory-mapped, with the error
    AOV, which bricks do not implement): exit 2, one line, no image, no depth,
    no AOV."""
    path = tmp_path / "scene.toml"
    np.save(tmp_path / "v.npy", np.zeros((1, 1, 20000), np.uint8))
    path.write_text(npy_scene(tmp_path, extra="lazy = true"))
    code = cli.main(["render", str(path), "-o", str(tmp_path / "o.exr"), "--depth", str(tmp_path / "d.exr"),
                     "--aov", f"error={tmp_path / 'e.exr'}"])
    err = capsys.readouterr().err
    if "no OpenGL" in err or "EGL" in err and "context" in err:
        missing(err)
    assert code == 2 and err.count("\n") == 1 and "over the texture limit" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml", "v.npy"]


def test_output_folder_missing_and_unwritable(tmp_path, capsys, monkeypatch):
    path = _write(tmp_path, scene_text(BASE))
    code = cli.main(["render", str(path), "-o", str(tmp_path / "nowhere" / "o.png"), "--reference"])
    err = capsys.readouterr().err
    assert code == 2 and "nowhere" in err and err.count("\n") == 1
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):  # root writes anywhere: make the OS say no

            def refuse(*args, dir=None, **kwargs):
                raise PermissionError(13, "Permission denied", str(dir))

            monkeypatch.setattr(image_files.tempfile, "mkstemp", refuse)
        code = cli.main(["render", str(path), "-o", str(locked / "o.png"), "--reference"])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and "Traceback" not in err and "locked" in err, (
            err
        )
        assert list(locked.iterdir()) == []
    finally:
        locked.chmod(0o700)


def test_cli_flags(tmp_path, capsys):
    path = _write(tmp_path, scene_text(BASE))
    for argv, needle in (
        (["render"], "scene"),
        (["render", str(path)], "-o/--output"),
        (["render", str(path), "-o", str(tmp_path / "o.jpg")], ".png or .exr"),
        (
            [
                "render",
                str(path),
                "-o",
                str(tmp_path / "o.png"),
                "--depth",
                str(tmp_path / "d.png"),
            ],
            "depth",
        ),
        (["render", str(path), "-o", str(tmp_path / "o.png"), "--aov", "normals=n.exr"], "--aov"),
        (["render", str(path), "-o", str(tmp_path / "o.png"), "--aov", "steps"], "--aov"),
        (["render", str(path), "-o", str(tmp_path / "o.png"), "--backend", "vulkan"], "backend"),
        (["paint", str(path)], "paint"),
    ):
        code = cli.main(argv)
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and needle in err and "Traceback" not in err, (
            argv,
            err,
        )
    assert not any(p.suffix in (".png", ".jpg", ".exr") for p in tmp_path.iterdir())


def test_valid_scene_still_renders_to_a_file(tmp_path, capsys):
    """The positive control of this file: BASE itself is valid."""
    path = _write(tmp_path, scene_text(BASE))
    assert cli.main(["render", str(path), "-o", str(tmp_path / "o.exr"), "--reference"]) == 0
    image = io.read_image(tmp_path / "o.exr")
    assert image.shape == (8, 8, 4) and image[..., 3].max() > 0.1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.exr", "scene.toml"]
    assert isinstance(glvol.Scene.load(path), Scene)
