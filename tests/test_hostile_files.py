"""Hostile files (issue 12): devices, pipes, huge or forged headers, bombs,
detached data outside the header's folder.  Each is refused before its body
is read, with one line that says what the file declares and the limit."""

from __future__ import annotations

import gzip
import os
import struct
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from glvol import cli, io
from glvol.errors import SceneError, VolumeError
from glvol.formats import checks
from glvol.scene import MAX_SCENE_BYTES, Scene

from .helpers import require_module

TF = "[transfer]\npoints = [[0.0, 0, 0, 0, 0], [1.0, 1, 1, 1, 1]]\n[render]\nwidth = 4\nheight = 4\n"


def _scene(tmp_path: Path, volume: str) -> Path:
    path = tmp_path / "scene.toml"
    path.write_text(f"[volume]\n{volume}\n{TF}")
    return path


def _cli_error(capsys, scene: Path, tmp_path: Path, *needles: str) -> str:
    code = cli.main(["render", str(scene), "-o", str(tmp_path / "o.exr"), "--reference"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("glvol: error: ") and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, (needle, err)
    assert not (tmp_path / "o.exr").exists()
    return err


# ------------------------------------------------------------------ scene files


def test_scene_from_a_device_is_refused_without_reading(tmp_path, capsys):
    with pytest.raises(SceneError, match=r"^/dev/zero: a character device, not a scene file$"):
        Scene.load("/dev/zero")
    _cli_error(capsys, Path("/dev/zero"), tmp_path, "/dev/zero: a character device")


def test_scene_from_a_pipe_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    with pytest.raises(SceneError, match="a named pipe, not a scene file"):
        Scene.load(fifo)  # opening a FIFO with no writer would block forever


def test_scene_folder_is_refused(tmp_path):
    with pytest.raises(SceneError, match="a folder, not a scene file"):
        Scene.load(tmp_path)


def test_scene_larger_than_the_limit_is_refused_reading_at_most_the_limit(tmp_path, capsys):
    path = tmp_path / "big.toml"
    with open(path, "wb") as fh:  # sparse: 1 byte over the limit
        fh.truncate(MAX_SCENE_BYTES + 1)
    tracemalloc.start()
    try:
        with pytest.raises(SceneError, match=r"big\.toml: scene file is larger than 16 MiB"):
            Scene.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 2 * MAX_SCENE_BYTES + (1 << 20)
    _cli_error(capsys, path, tmp_path, "larger than 16 MiB")
    with open(path, "r+b") as fh:  # at the limit it is read (and here is not valid UTF-8/TOML)
        fh.truncate(MAX_SCENE_BYTES)
    with pytest.raises(SceneError, match="invalid TOML"):
        Scene.load(path)


def test_scene_that_is_not_utf8_says_so(tmp_path):
    path = tmp_path / "s.toml"
    path.write_bytes(b"[volume]\npath = \"\xff\"\n")
    with pytest.raises(SceneError, match="not UTF-8"):
        Scene.load(path)


# ------------------------------------------------------------------ volume paths


def test_device_as_volume_says_what_it_is(tmp_path, capsys):
    scene = _scene(tmp_path, 'path = "/dev/zero"')
    with pytest.raises(VolumeError, match="/dev/zero: a character device, not a volume file"):
        Scene.load(scene)
    _cli_error(capsys, scene, tmp_path, "character device")


def test_empty_volume_path_is_refused_not_read_as_a_dicom_folder(tmp_path, capsys):
    for value in ('""', '"  "'):
        scene = _scene(tmp_path, f"path = {value}")
        with pytest.raises(SceneError, match=r"\[volume\] path: empty path"):
            Scene.load(scene)
        _cli_error(capsys, scene, tmp_path, "[volume] path: empty path")
    with pytest.raises(SceneError, match="empty path"):
        io.read_volume("")


@pytest.mark.parametrize("name", ["v.dat", "v.bin", "v", "v.img.raw"])
def test_raw_volumes_may_have_any_name(tmp_path, name):
    data = np.arange(2 * 3 * 4, dtype=np.uint16).reshape(2, 3, 4)
    data.tofile(tmp_path / name)
    scene = _scene(tmp_path, f'path = "{name}"\nshape = [2, 3, 4]\ndtype = "uint16"')
    np.testing.assert_array_equal(Scene.load(scene).volume.data, data)


def test_shape_is_still_refused_for_formats_with_a_header(tmp_path):
    np.save(tmp_path / "v.npy", np.zeros((2, 2, 2), np.uint8))
    with pytest.raises(SceneError, match="shape/dtype are only for raw files"):
        Scene.load(_scene(tmp_path, 'path = "v.npy"\nshape = [2, 2, 2]\ndtype = "uint8"'))


def test_device_as_mesh_is_refused(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text('[volume]\nsynthetic = "sphere"\nsize = 4\n' + TF + '[[mesh]]\npath = "/dev/zero"\n')
    with pytest.raises(SceneError, match=r"scene\.toml: \[\[mesh\]\]\[0\] path: /dev/zero is a character device"):
        Scene.load(path)


# ------------------------------------------------------------------ NIfTI

nibabel = require_module("nibabel")


def _nifti_bytes(dims, datatype=16, bitpix=32, pixdim=(1.0, 1.0, 1.0, 1.0), body=b"", sform=1) -> bytes:
    """A NIfTI-1 single file written byte by byte (nibabel refuses to write the bad ones)."""
    header = bytearray(352)
    struct.pack_into("<i", header, 0, 348)
    struct.pack_into("<8h", header, 40, *(list(dims) + [1] * (8 - len(dims))))
    struct.pack_into("<hh", header, 70, datatype, bitpix)
    struct.pack_into("<8f", header, 76, *(list(pixdim) + [1.0] * (8 - len(pixdim))))
    struct.pack_into("<f", header, 108, 352.0)  # vox_offset
    struct.pack_into("<f", header, 112, 1.0)  # scl_slope
    struct.pack_into("<hh", header, 252, 0, sform)  # qform_code, sform_code
    for row in range(3):  # srow_x/y/z = identity
        values = [0.0] * 4
        values[row] = 1.0
        struct.pack_into("<4f", header, 280 + 16 * row, *values)
    header[344:348] = b"n+1\0"
    return bytes(header) + body


def test_nifti_control_reads(tmp_path):
    body = np.arange(24, dtype=np.float32).tobytes()
    (tmp_path / "ok.nii").write_bytes(_nifti_bytes([3, 2, 3, 4], body=body))
    data, spacing = io.read_volume(tmp_path / "ok.nii")
    np.testing.assert_array_equal(data, np.arange(24, dtype=np.float32).reshape(4, 3, 2))
    assert spacing == (1.0, 1.0, 1.0)


@pytest.mark.parametrize("dims, needle", [
    ([3, 4, 0, 4], "dim[2] = 0: expected a size >= 1"),
    ([3, 4, -4, 4], "dim[2] = -4: expected a size >= 1"),
    ([0, 4, 4, 4], "dim[0] = 0"),
    ([-3, 4, 4, 4], "dim[0] = -3"),
])
def test_nifti_bad_dims_name_the_field(tmp_path, dims, needle):
    (tmp_path / "v.nii").write_bytes(_nifti_bytes(dims, body=b"\0" * 256))
    with pytest.raises(VolumeError) as info:
        io.read_volume(tmp_path / "v.nii")
    assert needle in str(info.value) and "v.nii" in str(info.value)


def test_nifti_header_claiming_27_gib_is_refused_before_reading(tmp_path, monkeypatch):
    monkeypatch.setattr(checks, "available_memory", lambda: 16 * 2**30)
    (tmp_path / "v.nii").write_bytes(_nifti_bytes([3, 1920, 1920, 1920], body=b"\0" * 64))
    tracemalloc.start()
    try:
        with pytest.raises(VolumeError, match=r"v\.nii: header claims 26\.4 GiB of voxels .* \(8\.0 GiB\)"):
            io.read_volume(tmp_path / "v.nii")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1 << 20


def test_nifti_truncated_body_is_refused_with_the_sizes(tmp_path):
    (tmp_path / "v.nii").write_bytes(_nifti_bytes([3, 4, 4, 4], body=b"\0" * 100))
    with pytest.raises(VolumeError,
                       match="truncated NIfTI: dim x datatype declare 256 bytes at offset 352, the file has 100"):
        io.read_volume(tmp_path / "v.nii")


def test_nifti_gz_declaring_more_than_deflate_can_hold_is_refused(tmp_path):
    """A 1 kB .nii.gz claiming 64 MiB: deflate cannot expand it that far (1032:1)."""
    raw = _nifti_bytes([3, 256, 256, 256], body=b"\0" * 1024)
    (tmp_path / "v.nii.gz").write_bytes(gzip.compress(raw))
    size = (tmp_path / "v.nii.gz").stat().st_size
    with pytest.raises(VolumeError, match=rf"declares 67108864 bytes of voxels, but {size} bytes of gzip data"):
        io.read_volume(tmp_path / "v.nii.gz")


def test_nifti_gz_that_fits_deflate_reads(tmp_path):
    body = np.zeros((32, 32, 32), np.float32)
    (tmp_path / "v.nii.gz").write_bytes(gzip.compress(_nifti_bytes([3, 32, 32, 32], body=body.tobytes())))
    data, _ = io.read_volume(tmp_path / "v.nii.gz")  # 128 kB in ~200 bytes: within 1032:1
    assert data.shape == (32, 32, 32)


@pytest.mark.parametrize("pixdim, needle", [
    ((1.0, 0.0, 1.0, 1.0), "pixdim[1] = 0.0"),
    ((1.0, 1.0, -2.0, 1.0), "pixdim[2] = -2.0"),
    ((1.0, 1.0, 1.0, float("nan")), "pixdim[3] = nan"),
    ((1.0, float("inf"), 1.0, 1.0), "pixdim[1] = inf"),
])
def test_nifti_bad_pixdim_names_the_field(tmp_path, pixdim, needle):
    (tmp_path / "v.nii").write_bytes(_nifti_bytes([3, 2, 2, 2], pixdim=pixdim, body=b"\0" * 32, sform=0))
    with pytest.raises(VolumeError) as info:
        io.read_volume(tmp_path / "v.nii")
    assert needle in str(info.value) and "expected a finite number > 0" in str(info.value)


# ------------------------------------------------------------------ NRRD

nrrd = require_module("nrrd")


def _nrrd(path: Path, fields: str, body: bytes = b"") -> Path:
    if "endian" not in fields:
        fields += "endian: little\n"
    path.write_bytes(b"NRRD0004\n" + fields.encode() + b"\n" + body)
    return path


def test_nrrd_header_claiming_too_much_is_refused_before_reading(tmp_path, monkeypatch):
    monkeypatch.setattr(checks, "available_memory", lambda: 16 * 2**30)
    path = _nrrd(tmp_path / "v.nrrd", "type: float\ndimension: 3\nsizes: 2048 2048 2048\nencoding: gzip\n",
                 gzip.compress(b"\0" * 1000))
    with pytest.raises(VolumeError, match=r"header claims 32\.0 GiB of voxels .* \(8\.0 GiB\)"):
        io.read_volume(path)


def test_nrrd_gzip_declaring_more_than_deflate_can_hold_is_refused(tmp_path):
    path = _nrrd(tmp_path / "v.nrrd", "type: float\ndimension: 3\nsizes: 256 256 256\nencoding: gzip\n",
                 gzip.compress(b"\0" * 1000))
    with pytest.raises(VolumeError, match="deflate's 1032:1 limit"):
        io.read_volume(path)


def test_nrrd_gzip_bomb_is_decoded_only_to_the_declared_size(tmp_path):
    """A 4x4x4 header over 64 MiB of gzipped zeros: refused after decoding 257 bytes, not 64 MiB."""
    bomb = gzip.compress(b"\0" * (64 << 20), compresslevel=9)
    path = _nrrd(tmp_path / "v.nrrd", "type: float\ndimension: 3\nsizes: 4 4 4\nencoding: gzip\n", bomb)
    tracemalloc.start()
    try:
        with pytest.raises(VolumeError, match="NRRD with extra data: the gzip data decodes to more than the 256 bytes"):
            io.read_volume(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 8 << 20


@pytest.mark.parametrize("encoding, compress", [("raw", bytes), ("gzip", gzip.compress)])
def test_nrrd_truncated_and_control(tmp_path, encoding, compress):
    values = np.arange(24, dtype="<f4")
    fields = f"type: float\ndimension: 3\nsizes: 4 3 2\nencoding: {encoding}\nendian: little\n"
    data, _ = io.read_volume(_nrrd(tmp_path / "ok.nrrd", fields, compress(values.tobytes())))
    np.testing.assert_array_equal(data, values.reshape(2, 3, 4))
    with pytest.raises(VolumeError, match="truncated NRRD: sizes x type declare 96 bytes"):
        io.read_volume(_nrrd(tmp_path / "cut.nrrd", fields, compress(values.tobytes()[:50])))


@pytest.mark.parametrize("fields, needle", [
    ("sizes: 4 0 4", "sizes[1] = 0: expected a size >= 1"),
    ("sizes: 4 -4 4", "sizes[1] = -4"),
    ("sizes: 4 4 4\nspacings: 1 0 1", "spacings[1] = 0.0: expected a finite number > 0"),
    ("sizes: 4 4 4\nspacings: 1 -1 1", "spacings[1] = -1.0"),
    ("sizes: 4 4 4\nspacings: 1 nan 1", "spacings[1] = nan"),
    ("sizes: 4 4 4\nspace: RAS\nspace directions: (1,0,0) (0,0,0) (0,0,1)", "space directions[1] is the zero vector"),
    ("sizes: 4 4 4\nspace: RAS\nspace directions: (1,0,0) (0,nan,0) (0,0,1)", "space directions"),
    ("sizes: 4 4 4\nbyte skip: -2", "byte skip = -2"),
])
def test_nrrd_bad_header_fields_name_the_field(tmp_path, fields, needle):
    path = _nrrd(tmp_path / "v.nrrd", f"type: float\ndimension: 3\n{fields}\nencoding: raw\n", b"\0" * 256)
    with pytest.raises(VolumeError) as info:
        io.read_volume(path)
    assert needle in str(info.value) and "v.nrrd" in str(info.value) and "\n" not in str(info.value)


def test_nrrd_extra_raw_data_is_refused(tmp_path):
    path = _nrrd(tmp_path / "v.nrrd", "type: uint8\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n", b"\0" * 9)
    with pytest.raises(VolumeError, match="NRRD with extra data: sizes x type declare 8 bytes, the data file has 9"):
        io.read_volume(path)


def _detached(tmp_path: Path, data_file: str) -> Path:
    (tmp_path / "hdr").mkdir(exist_ok=True)
    return _nrrd(tmp_path / "hdr" / "v.nhdr",
                 f"type: uint8\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: {data_file}\n")


@pytest.mark.parametrize("data_file", ["../../../../../../../../etc/passwd", "/etc/passwd", "../outside.raw"])
def test_detached_data_outside_the_header_folder_needs_the_scene_key(tmp_path, capsys, data_file):
    (tmp_path / "outside.raw").write_bytes(bytes(range(8)))
    header = _detached(tmp_path, data_file)
    with pytest.raises(VolumeError, match="is outside the header's folder .* allow_outside_data = true"):
        io.read_volume(header)
    scene = _scene(tmp_path, 'path = "hdr/v.nhdr"')
    with pytest.raises(VolumeError, match="outside the header's folder"):
        Scene.load(scene)
    _cli_error(capsys, scene, tmp_path, "allow_outside_data")
    if data_file == "../outside.raw":
        scene = _scene(tmp_path, 'path = "hdr/v.nhdr"\nallow_outside_data = true')
        np.testing.assert_array_equal(Scene.load(scene).volume.data.ravel(), np.arange(8))
    else:  # opted in, /etc/passwd is still not 8 bytes of voxels
        with pytest.raises(VolumeError, match="NRRD with extra data"):
            io.read_volume(header, allow_outside_data=True)


def test_detached_data_inside_the_folder_and_a_symlink_out_of_it(tmp_path):
    header = _detached(tmp_path, "v.raw")
    (tmp_path / "hdr" / "v.raw").write_bytes(bytes(range(8)))
    np.testing.assert_array_equal(io.read_volume(header)[0].ravel(), np.arange(8))
    (tmp_path / "hdr" / "v.raw").unlink()
    (tmp_path / "secret.raw").write_bytes(bytes(range(8)))
    os.symlink(tmp_path / "secret.raw", tmp_path / "hdr" / "v.raw")  # resolved before the check
    with pytest.raises(VolumeError, match="outside the header's folder"):
        io.read_volume(header)


def test_detached_data_that_is_a_device_is_refused(tmp_path):
    with pytest.raises(VolumeError, match="is a character device"):
        io.read_volume(_detached(tmp_path, "/dev/zero"), allow_outside_data=True)


def test_allow_outside_data_is_only_for_nrrd(tmp_path):
    np.save(tmp_path / "v.npy", np.zeros((2, 2, 2), np.uint8))
    with pytest.raises(SceneError, match="allow_outside_data is only for NRRD"):
        Scene.load(_scene(tmp_path, 'path = "v.npy"\nallow_outside_data = true'))
    with pytest.raises(SceneError, match=r"\[volume\] allow_outside_data: expected true or false"):
        Scene.load(_scene(tmp_path, 'path = "v.npy"\nallow_outside_data = 1'))


# ------------------------------------------------------------------ TIFF and DICOM


def test_tiff_zero_resolution_is_refused_not_defaulted(tmp_path):
    tifffile = require_module("tifffile")
    data = np.zeros((3, 4, 5), np.uint8)
    tifffile.imwrite(tmp_path / "ok.tif", data, photometric="minisblack", resolution=(2.0, 4.0))
    _, spacing = io.read_volume(tmp_path / "ok.tif")
    assert spacing == (0.5, 0.25, 1.0)
    tifffile.imwrite(tmp_path / "v.tif", data, photometric="minisblack", resolution=((0, 1), (1, 1)))
    with pytest.raises(VolumeError, match=r"v\.tif: XResolution = 0/1: expected a resolution > 0"):
        io.read_volume(tmp_path / "v.tif")


def test_tiff_declaring_more_than_memory_is_refused(tmp_path, monkeypatch):
    tifffile = require_module("tifffile")
    tifffile.imwrite(tmp_path / "v.tif", np.zeros((4, 64, 64), np.uint16), photometric="minisblack")
    monkeypatch.setattr(checks, "available_memory", lambda: 2 * 4 * 64 * 64 * 2 - 2)
    with pytest.raises(VolumeError, match=r"v\.tif: header claims .* more than half the memory"):
        io.read_volume(tmp_path / "v.tif")


@pytest.mark.parametrize("spacing, needle", [
    ((0.0, 0.5), "PixelSpacing[0] = 0.0"),
    ((0.75, -0.5), "PixelSpacing[1] = -0.5"),
])
def test_dicom_bad_pixel_spacing_names_the_field(tmp_path, spacing, needle):
    require_module("pydicom")
    from .test_formats import _dicom_slice

    (tmp_path / "s").mkdir()
    for k in range(2):
        _dicom_slice(tmp_path / "s" / f"{k}.dcm", np.zeros((3, 4)), (0, 0, k), spacing=spacing)
    with pytest.raises(VolumeError) as info:
        io.read_volume(tmp_path / "s")
    assert needle in str(info.value) and "expected a finite number > 0" in str(info.value)


# ------------------------------------------------------------------ names


def test_nul_in_a_volume_path_is_one_line(tmp_path, capsys):
    scene = _scene(tmp_path, 'path = "a\\u0000b.npy"')
    with pytest.raises(VolumeError, match="contains a NUL character"):
        Scene.load(scene)
    _cli_error(capsys, scene, tmp_path, "NUL character")


def test_control_characters_in_names_are_escaped_in_the_message(tmp_path, capsys):
    name = tmp_path / "a\x1b[31mred\rb\nc.toml"
    code = cli.main(["render", str(name), "-o", str(tmp_path / "o.exr")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "\x1b" not in err and "\r" not in err, err
    assert "a\\x1b[31mred\\rb | c.toml: scene file not found" in err


def test_a_name_longer_than_the_file_system_allows_is_one_line(tmp_path, capsys):
    name = tmp_path / ("s" * 300 + ".toml")
    with pytest.raises(SceneError, match="File name too long"):
        Scene.load(name)
    _cli_error(capsys, name, tmp_path, "File name too long")


@pytest.mark.parametrize("value", ["[" * 200_000 + "]" * 200_000, "{a=" * 50_000 + "1" + "}" * 50_000])
def test_deeply_nested_toml_is_one_line_not_a_recursion_error(tmp_path, capsys, value):
    path = tmp_path / "deep.toml"
    path.write_text(f"x = {value}\n")
    with pytest.raises(SceneError, match="nested too deeply for the TOML reader"):
        Scene.load(path)
    _cli_error(capsys, path, tmp_path, "nested too deeply")


def test_dicom_single_slice_of_zero_thickness_is_refused_not_defaulted(tmp_path):
    pydicom = require_module("pydicom")
    from .test_formats import _dicom_slice

    (tmp_path / "s").mkdir()
    _dicom_slice(tmp_path / "s" / "0.dcm", np.zeros((3, 4)), (0, 0, 0))
    ds = pydicom.dcmread(tmp_path / "s" / "0.dcm")
    ds.SliceThickness = 2.5
    ds.save_as(tmp_path / "s" / "0.dcm")
    assert io.read_volume(tmp_path / "s")[1][2] == 2.5
    ds.SliceThickness = 0
    ds.save_as(tmp_path / "s" / "0.dcm")
    with pytest.raises(VolumeError, match=r"0\.dcm: SliceThickness\[0\] = 0\.0: expected a finite number > 0"):
        io.read_volume(tmp_path / "s")
