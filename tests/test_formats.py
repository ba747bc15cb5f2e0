"""Volume readers for NRRD, NIfTI, TIFF and DICOM, each against files written by
that format's own library, with spacing and orientation; malformed files are
errors that name the file.

Each test builds the volume it expects in glvol's convention, ``W[z, y, x]``
with world axes RAS, then writes it in a *different* index order and
orientation (permuted, flipped, in the format's own space) and checks that
reading gives back exactly ``W`` and its spacing.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from glvol import io
from glvol.errors import GlvolError, SceneError, VolumeError
from glvol.scene import Scene

from .helpers import missing, require_module

nrrd = require_module("nrrd")
nibabel = require_module("nibabel")
tifffile = require_module("tifffile")
pydicom = require_module("pydicom")

SPACING = (0.5, 0.75, 2.0)  # (sx, sy, sz)
NZ, NY, NX = 4, 5, 6


@pytest.fixture
def world() -> np.ndarray:
    """W[z, y, x], every voxel distinct, so any wrong flip or transpose shows."""
    return (np.arange(NZ * NY * NX, dtype=np.uint16).reshape(NZ, NY, NX) * 7 + 3).astype(np.uint16)


def _file_layout(world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """F[a, b, c] with a along -z, b along +x, c along -y; and its RAS axes (columns)."""
    f = world[::-1, ::-1, :].transpose(0, 2, 1)
    sx, sy, sz = SPACING
    axes = np.column_stack([(0.0, 0.0, -sz), (sx, 0.0, 0.0), (0.0, -sy, 0.0)])
    return np.ascontiguousarray(f), axes


# --------------------------------------------------------------------------- orient()


def test_orient_identity_and_spacing_order():
    data = np.arange(24).reshape(2, 3, 4)  # [i, j, k]
    out, spacing = io.orient(data, np.diag([1.0, 2.0, 3.0]), "x")
    np.testing.assert_array_equal(out, data.transpose(2, 1, 0))
    assert spacing == (1.0, 2.0, 3.0)


def test_orient_oblique_is_an_error_unless_nearest():
    angle = np.radians(10.0)
    rot = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    axes = rot @ np.diag([1.0, 2.0, 3.0])
    data = np.arange(24).reshape(2, 3, 4)
    with pytest.raises(VolumeError, match=r"oblique orientation: index axis \d is 10 degrees"):
        io.orient(data, axes, "f.nii")
    out, spacing = io.orient(data, axes, "f.nii", oblique="nearest")
    np.testing.assert_array_equal(out, data.transpose(2, 1, 0))
    np.testing.assert_allclose(spacing, (1.0, 2.0, 3.0))


def test_orient_rejects_degenerate_axes():
    with pytest.raises(VolumeError, match="voxel size 0"):
        io.orient(np.zeros((2, 2, 2)), np.diag([1.0, 0.0, 1.0]), "f")


# --------------------------------------------------------------------------- NRRD


@pytest.mark.parametrize("space, to_space", [
    ("left-posterior-superior", np.diag([-1.0, -1.0, 1.0])),
    ("right-anterior-superior", np.eye(3)),
    ("left-anterior-superior", np.diag([-1.0, 1.0, 1.0])),
])
def test_nrrd_space_directions_permuted_and_flipped(tmp_path, world, space, to_space):
    data, axes = _file_layout(world)
    header = {"space": space, "space directions": (to_space @ axes).T, "encoding": "gzip"}
    nrrd.write(str(tmp_path / "v.nrrd"), data, header, index_order="F")
    out, spacing = io.read_volume(tmp_path / "v.nrrd")
    np.testing.assert_array_equal(out, world)
    assert out.dtype == np.uint16
    np.testing.assert_allclose(spacing, SPACING)


def test_nrrd_spacings_without_directions(tmp_path, world):
    nrrd.write(str(tmp_path / "v.nrrd"), world.astype(np.float32), {"spacings": list(SPACING)}, index_order="C")
    out, spacing = io.read_volume(tmp_path / "v.nrrd")
    np.testing.assert_array_equal(out, world)
    assert spacing == SPACING


def test_nrrd_detached_header_big_endian_int16(tmp_path, world):
    data = (world.astype(np.int16) - 200).astype(">i2")
    nrrd.write(str(tmp_path / "v.nhdr"), data, {"endian": "big", "encoding": "raw"},
               detached_header=True, index_order="C")
    out, _ = io.read_volume(tmp_path / "v.nhdr")
    assert out.dtype == np.int16 and out.dtype.isnative
    np.testing.assert_array_equal(out, world.astype(np.int16) - 200)


def test_nrrd_malformed(tmp_path):
    header = b"NRRD0004\ntype: float\ndimension: 3\nsizes: 4 4 4\nencoding: raw\n\n"
    (tmp_path / "bad.nrrd").write_bytes(header + b"\0" * 10)
    with pytest.raises(VolumeError, match=r"bad\.nrrd: malformed NRRD"):
        io.read_volume(tmp_path / "bad.nrrd")
    (tmp_path / "junk.nrrd").write_bytes(b"this is not a nrrd file")
    with pytest.raises(VolumeError, match="malformed NRRD"):
        io.read_volume(tmp_path / "junk.nrrd")
    nrrd.write(str(tmp_path / "flat.nrrd"), np.zeros((3, 4), np.float32))
    with pytest.raises(VolumeError, match="expected a 3-D scalar NRRD, got dimension 2"):
        io.read_volume(tmp_path / "flat.nrrd")


# --------------------------------------------------------------------------- NIfTI


@pytest.mark.parametrize("form", ["sform", "qform"])
def test_nifti_affine_permuted_and_flipped(tmp_path, world, form):
    data, axes = _file_layout(world)
    affine = np.eye(4)
    affine[:3, :3] = axes
    affine[:3, 3] = (10.0, -20.0, 30.0)  # the origin is dropped: the box is centred
    image = nibabel.Nifti1Image(data, None)
    if form == "sform":
        image.set_sform(affine, code=2)
        image.set_qform(None, code=0)
    else:
        image.set_qform(affine, code=1)
        image.set_sform(None, code=0)
    nibabel.save(image, tmp_path / "v.nii.gz")
    out, spacing = io.read_volume(tmp_path / "v.nii.gz")
    np.testing.assert_array_equal(out, world)
    np.testing.assert_allclose(spacing, SPACING, rtol=1e-6)


def test_nifti_without_orientation_uses_pixdim_and_no_flip(tmp_path, world):
    image = nibabel.Nifti1Image(world.transpose(2, 1, 0), None)
    image.header.set_zooms(SPACING)
    image.set_qform(None, code=0)
    image.set_sform(None, code=0)
    nibabel.save(image, tmp_path / "v.nii")
    out, spacing = io.read_volume(tmp_path / "v.nii")
    np.testing.assert_array_equal(out, world)
    assert spacing == pytest.approx(SPACING)


def test_nifti_scaling_gives_data_units(tmp_path, world):
    image = nibabel.Nifti1Image(world.transpose(2, 1, 0).astype(np.int16), np.diag(SPACING + (1.0,)))
    image.header.set_slope_inter(0.5, -10.0)
    nibabel.save(image, tmp_path / "v.nii")
    out, _ = io.read_volume(tmp_path / "v.nii")
    assert out.dtype in (np.float32, np.float64)
    np.testing.assert_allclose(out, world * 0.5 - 10.0)


def test_nifti_oblique_needs_the_scene_key(tmp_path, world):
    angle = np.radians(5.0)
    affine = np.eye(4)
    affine[:3, :3] = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]])
    nibabel.save(nibabel.Nifti1Image(world.transpose(2, 1, 0), affine), tmp_path / "v.nii")
    scene = tmp_path / "s.toml"
    scene.write_text('[volume]\npath = "v.nii"\n[transfer]\npoints = [[0, 0, 0, 0, 0], [1, 1, 1, 1, 1]]\n')
    with pytest.raises(VolumeError, match=r"s\.toml.*oblique orientation.*oblique = \"nearest\""):
        Scene.load(scene)
    scene.write_text('[volume]\npath = "v.nii"\noblique = "nearest"\n'
                     '[transfer]\npoints = [[0, 0, 0, 0, 0], [1, 1, 1, 1, 1]]\n')
    loaded = Scene.load(scene)
    np.testing.assert_array_equal(loaded.volume.data, world)
    assert loaded.source is not None and ("oblique", "nearest") in loaded.source.options


def test_oblique_key_is_refused_for_formats_without_orientation(tmp_path, world):
    np.save(tmp_path / "v.npy", world)
    with pytest.raises(SceneError, match="oblique is only for"):
        io.read_volume(tmp_path / "v.npy", oblique="nearest")


def test_nifti_malformed(tmp_path, world):
    (tmp_path / "junk.nii").write_bytes(b"\0" * 400)
    with pytest.raises(VolumeError, match=r"junk\.nii: malformed NIfTI"):
        io.read_volume(tmp_path / "junk.nii")
    nibabel.save(nibabel.Nifti1Image(np.zeros((3, 3, 3, 2), np.float32), np.eye(4)), tmp_path / "4d.nii")
    with pytest.raises(VolumeError, match="expected a 3-D volume, got shape"):
        io.read_volume(tmp_path / "4d.nii")
    good = tmp_path / "cut.nii"
    nibabel.save(nibabel.Nifti1Image(world.transpose(2, 1, 0), np.eye(4)), good)
    good.write_bytes(good.read_bytes()[:-50])
    with pytest.raises(VolumeError, match=r"cut\.nii: truncated NIfTI: dim x datatype declare 240 bytes"):
        io.read_volume(good)


# --------------------------------------------------------------------------- TIFF


def test_tiff_stack_spacing_and_row_order(tmp_path, world):
    sx, sy, sz = SPACING
    pages = np.ascontiguousarray(world[:, ::-1, :])  # page row 0 = top = highest y
    tifffile.imwrite(tmp_path / "v.tif", pages, imagej=True, resolution=(1 / sx, 1 / sy),
                     metadata={"spacing": sz, "unit": "um", "axes": "ZYX"})
    out, spacing = io.read_volume(tmp_path / "v.tif")
    np.testing.assert_array_equal(out, world)
    np.testing.assert_allclose(spacing, SPACING, rtol=1e-6)


def test_tiff_plain_multipage_float(tmp_path, world):
    pages = np.ascontiguousarray(world[:, ::-1, :].astype(np.float32) / 7)
    tifffile.imwrite(tmp_path / "v.tiff", pages, photometric="minisblack")
    out, spacing = io.read_volume(tmp_path / "v.tiff")
    np.testing.assert_array_equal(out, world.astype(np.float32) / 7)
    assert spacing == (1.0, 1.0, 1.0)


def test_tiff_malformed(tmp_path):
    (tmp_path / "junk.tif").write_bytes(b"II*\0garbage")
    with pytest.raises(VolumeError, match=r"junk\.tif: malformed TIFF"):
        io.read_volume(tmp_path / "junk.tif")
    tifffile.imwrite(tmp_path / "one.tif", np.zeros((8, 9), np.uint8))
    with pytest.raises(VolumeError, match="expected a stack of greyscale pages"):
        io.read_volume(tmp_path / "one.tif")
    tifffile.imwrite(tmp_path / "rgb.tif", np.zeros((3, 8, 9, 3), np.uint8), photometric="rgb")
    with pytest.raises(VolumeError, match="expected a stack of greyscale pages"):
        io.read_volume(tmp_path / "rgb.tif")
    tifffile.imwrite(tmp_path / "planar.tif", np.zeros((3, 8, 9), np.uint8), photometric="rgb",
                     planarconfig="separate")
    with pytest.raises(VolumeError, match="expected a stack of greyscale pages"):
        io.read_volume(tmp_path / "planar.tif")


# --------------------------------------------------------------------------- DICOM


def _dicom_slice(path: Path, pixels: np.ndarray, position, *, series="1.2.3.4", slope=1.0,
                 intercept=-1024.0, orientation=(1, 0, 0, 0, 1, 0), spacing=(0.75, 0.5)) -> None:
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.2"  # CT Image Storage
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = meta.MediaStorageSOPClassUID
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.Modality = "CT"
    ds.SeriesInstanceUID = series
    ds.Rows, ds.Columns = pixels.shape
    ds.BitsAllocated = ds.BitsStored = 16
    ds.HighBit = 15
    ds.PixelRepresentation = 0
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.ImageOrientationPatient = list(orientation)
    if position is not None:
        ds.ImagePositionPatient = list(position)
    ds.PixelSpacing = list(spacing)  # (between rows, between columns)
    ds.RescaleSlope = slope
    ds.RescaleIntercept = intercept
    ds.PixelData = pixels.astype("<u2").tobytes()
    ds.save_as(path, enforce_file_format=True)


def test_dicom_series_sorted_by_position_rescaled_to_hu(tmp_path, world):
    # stored[k][row, col] = world[z, y, x] seen through LPS: column index i
    # runs along +L = -x, row index j along +P = -y, slices along +S = +z.
    stored = world[:, ::-1, ::-1]
    sx, sy, sz = SPACING
    order = [2, 0, 3, 1]  # file names do not follow the slice order
    for name, k in enumerate(order):
        _dicom_slice(tmp_path / f"{name:02d}.dcm", stored[k], (0.0, 0.0, 40.0 + k * sz),
                     spacing=(sy, sx))
    out, spacing = io.read_volume(tmp_path)
    assert out.dtype == np.int16
    np.testing.assert_array_equal(out, world.astype(np.int16) - 1024)
    np.testing.assert_allclose(spacing, SPACING)


def test_dicom_fractional_slope_gives_float32(tmp_path, world):
    stored = world[:, ::-1, ::-1]
    for k in range(NZ):
        _dicom_slice(tmp_path / f"{k}.dcm", stored[k], (0.0, 0.0, -k * 2.0), slope=0.5, intercept=1.0)
    out, spacing = io.read_volume(tmp_path)
    assert out.dtype == np.float32
    # positions decrease with k: the sort puts the last file first
    np.testing.assert_allclose(out, world[::-1] * 0.5 + 1.0)
    assert spacing[2] == pytest.approx(2.0)


def test_dicom_malformed_series(tmp_path, world):
    stored = world[:, ::-1, ::-1]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(VolumeError, match="empty folder"):
        io.read_volume(empty)

    mixed = tmp_path / "mixed"
    mixed.mkdir()
    _dicom_slice(mixed / "a.dcm", stored[0], (0, 0, 0))
    (mixed / "notes.txt").write_text("not dicom")
    with pytest.raises(VolumeError, match=r"notes\.txt: not a readable DICOM file"):
        io.read_volume(mixed)

    two = tmp_path / "two"
    two.mkdir()
    _dicom_slice(two / "a.dcm", stored[0], (0, 0, 0), series="1.2.3")
    _dicom_slice(two / "b.dcm", stored[1], (0, 0, 1), series="1.2.4")
    with pytest.raises(VolumeError, match="2 DICOM series in one folder"):
        io.read_volume(two)

    nopos = tmp_path / "nopos"
    nopos.mkdir()
    _dicom_slice(nopos / "a.dcm", stored[0], (0, 0, 0))
    _dicom_slice(nopos / "b.dcm", stored[1], None)
    with pytest.raises(VolumeError, match=r"b\.dcm: DICOM attribute ImagePositionPatient is missing"):
        io.read_volume(nopos)

    gaps = tmp_path / "gaps"
    gaps.mkdir()
    for k, z in enumerate((0.0, 1.0, 2.0, 4.0)):
        _dicom_slice(gaps / f"{k}.dcm", stored[k], (0, 0, z))
    with pytest.raises(VolumeError, match="slice spacing varies from 1 to 2 mm"):
        io.read_volume(gaps)

    same = tmp_path / "same"
    same.mkdir()
    _dicom_slice(same / "a.dcm", stored[0], (0, 0, 3))
    _dicom_slice(same / "b.dcm", stored[1], (0, 0, 3))
    with pytest.raises(VolumeError, match="two slices at the same position"):
        io.read_volume(same)

    (tmp_path / "junk.dcm").write_bytes(b"\0" * 200)
    with pytest.raises(VolumeError, match=r"junk\.dcm: not a readable DICOM file"):
        io.read_volume(tmp_path / "junk.dcm")


# --------------------------------------------------------------------------- missing extras


@pytest.mark.parametrize("module, suffix", [("nrrd", ".nrrd"), ("nibabel", ".nii"), ("tifffile", ".tif"),
                                            ("pydicom", ".dcm")])
def test_missing_extra_names_it(tmp_path, monkeypatch, module, suffix):
    path = tmp_path / f"v{suffix}"
    path.write_bytes(b"x")
    monkeypatch.setitem(sys.modules, module, None)  # import now raises ImportError
    with pytest.raises(GlvolError, match=r"part of the 'formats' extra: pip install 'glvol\[formats\]'"):
        io.read_volume(path)


# --------------------------------------------------------------------------- real files


def test_mricron_ch2_full_head():
    path = Path("/usr/share/mricron/templates/ch2.nii.gz")
    if not path.is_file():
        missing("mricron-data is not installed (scripts/setup.sh installs it)")
    data, spacing = io.read_volume(path)
    assert data.shape == (181, 217, 181) and data.dtype == np.uint8
    assert spacing == (1.0, 1.0, 1.0)
    raw = np.asanyarray(nibabel.load(path).dataobj)  # RAS+ already (identity sform)
    np.testing.assert_array_equal(data, raw.transpose(2, 1, 0))


def test_nibabel_big_endian_anatomical_with_flipped_x():
    from nibabel.testing import data_path

    path = Path(data_path) / "anatomical.nii"
    image = nibabel.load(path)
    assert image.get_data_dtype().byteorder == ">" and image.affine[0, 0] < 0
    data, spacing = io.read_volume(path)
    assert data.dtype == np.int16 and data.dtype.isnative
    expected = np.asanyarray(image.dataobj)[::-1].transpose(2, 1, 0)  # x flipped to RAS+
    np.testing.assert_array_equal(data, expected)
    assert spacing == (2.0, 2.0, 2.0)


def test_pydicom_ct_slice_in_hounsfield_units():
    from pydicom.data import get_testdata_file

    path = Path(get_testdata_file("CT_small.dcm"))
    ds = pydicom.dcmread(path)
    data, spacing = io.read_volume(path)
    expected = (ds.pixel_array.astype(np.int32) * int(ds.RescaleSlope) + int(ds.RescaleIntercept))
    np.testing.assert_array_equal(data[0], expected[::-1, ::-1])  # LPS rows/columns -> RAS
    assert spacing == pytest.approx((0.661468, 0.661468, 5.0))


def test_pydicom_multiframe_dose_volume():
    from pydicom.data import get_testdata_file

    path = Path(get_testdata_file("rtdose.dcm"))
    ds = pydicom.dcmread(path)
    data, spacing = io.read_volume(path)
    assert data.shape == (15, 10, 10) and data.dtype == np.float32
    expected = ds.pixel_array * float(ds.DoseGridScaling)  # offsets increase: frame order kept
    np.testing.assert_allclose(data, expected[:, ::-1, ::-1], rtol=1e-6)
    assert spacing == pytest.approx((10.0, 10.0, 5.0))


@pytest.mark.parametrize("values, dtype", [
    ((0, 200), np.uint8), ((-5, 1000), np.int16), ((0, 60000), np.uint16), ((-1, 100000), np.float32),
])
def test_wide_integer_types_map_to_storable_ones_without_loss(tmp_path, values, dtype):
    data = np.zeros((3, 4, 5), np.int32)
    data[0, 0, 0], data[-1, -1, -1] = values
    nibabel.save(nibabel.Nifti1Image(data, np.eye(4)), tmp_path / "v.nii")
    out, _ = io.read_volume(tmp_path / "v.nii")
    assert out.dtype == dtype
    np.testing.assert_array_equal(out, data.transpose(2, 1, 0))


def test_integers_beyond_float32_precision_are_refused(tmp_path):
    data = np.zeros((3, 4, 5), np.int32)
    data[0, 0, 0] = 2**25 + 1
    nibabel.save(nibabel.Nifti1Image(data, np.eye(4)), tmp_path / "v.nii")
    with pytest.raises(VolumeError, match="do not fit uint16/int16 or float32 exactly"):
        io.read_volume(tmp_path / "v.nii")


def test_dicomdir_index_is_ignored(tmp_path, world):
    stored = world[:, ::-1, ::-1]
    for k in range(NZ):
        _dicom_slice(tmp_path / f"{k}.dcm", stored[k], (0.0, 0.0, k * 2.0))
    (tmp_path / "DICOMDIR").write_bytes(b"index")
    out, _ = io.read_volume(tmp_path)
    np.testing.assert_array_equal(out, world.astype(np.int16) - 1024)
