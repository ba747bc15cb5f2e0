"""Design (b), the brick-atlas prototype of ``glvol bench atlas`` (docs/bricks.md,
"Design (b) measured"), renders the single texture's picture, so that the
benchmark times the right image."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from glvol import cli, synthetic
from glvol.bench.atlas import DENSE_TF, SPARSE_TF, AtlasRenderer
from glvol.errors import UnsupportedError
from glvol.scene import Camera, RenderSettings, Scene
from glvol.transfer import TransferFunction
from glvol.volume import Volume

pytestmark = pytest.mark.gl

# Slots of 8 texels: cores of 6 voxels, so that 40^3 and 36^3 end in partial bricks.
SLOT = 8
# The bound for bricked images (issue 16, per channel of premultiplied RGBA).
# Hardware trilinear in the atlas reads at (u - brick origin) + slot origin, scaled
# by 1 / atlas size: two float32 roundings of a coordinate of up to ~100 texels
# (~1e-5 of a texel), where the single texture reads at u.  Measured <= 2e-6.
LINEAR_TOLERANCE = 1e-5


def _scene(volume: Volume, tf, mode: str, filter_: str) -> Scene:
    n = max(volume.extent)
    camera = Camera(eye=(0.8 * n, 0.6 * n, 2.0 * n), target=(0, 0, 0), fov=35.0)
    return Scene(volume=volume, transfer=tf, camera=camera,
                 render=RenderSettings(mode=mode, width=40, height=40, step=0.7, filter=filter_, jitter=True))


VOLUMES = {
    "dense": (lambda: Volume(synthetic.blobs(40), name="blobs"), DENSE_TF),
    "sparse": (lambda: Volume(synthetic.scattered(36, count=12, radius=2.0), name="scattered"), SPARSE_TF),
}
# minip shows the low values: visible from 0, transparent from 0.4 up
MINIP_TF = TransferFunction(((0.0, 0.2, 0.5, 1.0, 0.6), (0.2, 1.0, 0.6, 0.2, 0.2), (0.4, 0, 0, 0, 0),
                             (1.0, 0, 0, 0, 0)))


@pytest.mark.parametrize(("kind", "mode"), [("dense", "dvr"), ("dense", "mip"), ("dense", "minip"),
                                            ("sparse", "dvr"), ("sparse", "mip")])
@pytest.mark.parametrize("filter_", ["linear", "linear-exact"])
def test_atlas_image_equals_the_single_texture(renderer, kind, mode, filter_):
    make, tf = VOLUMES[kind]
    scene = _scene(make(), MINIP_TF if mode == "minip" else tf, mode, filter_)
    single = renderer.render(scene)
    assert single[..., 3].max() > 0.3  # a picture, not an empty frame
    atlas = AtlasRenderer(renderer, scene, SLOT)
    try:
        assert atlas.atlas.identity == (kind == "dense")  # sparse: some bricks empty, packed slots
        variants = (["identity"] if atlas.atlas.identity else []) + ["per sample", "per brick"]
        images = {pages: atlas.render(pages)[0] for pages in variants}
        if filter_ == "linear":  # runs step through the slot's coordinates (linear only)
            images["per run"] = atlas.render("per run")[0]
    finally:
        atlas.release()
    for pages, image in images.items():
        diff = float(np.abs(image - single).max())
        if filter_ == "linear-exact":
            # the single texture's texel indices, clamped to the volume, and float32
            # weights from the same u: the same sample values, the same image
            assert diff == 0.0, pages
        else:
            assert diff <= LINEAR_TOLERANCE, (pages, diff)
        if pages != "per run":  # how the slot is found does not change what is read
            assert np.array_equal(image, images[variants[0]]), pages


def test_atlas_skips_empty_bricks_and_counts_page_reads(renderer):
    make, tf = VOLUMES["sparse"]
    scene = _scene(make(), tf, "dvr", "linear")
    plain = renderer.render_outputs(scene.with_render(skipping="none"), aov=("steps",)).steps
    atlas = AtlasRenderer(renderer, scene, SLOT)
    try:
        assert 0 < atlas.atlas.resident < atlas.atlas.grid.total
        _, samples = atlas.render("per sample", "samples")
        _, per_sample = atlas.render("per sample", "pages")
        _, per_brick = atlas.render("per brick", "pages")
        _, run_samples = atlas.render("per run", "samples")
        _, per_run = atlas.render("per run", "pages")
        with pytest.raises(UnsupportedError, match="identity layout"):
            atlas.render("identity")
    finally:
        atlas.release()
    # the empty bricks' samples are not taken ...
    assert samples.sum() < 0.8 * plain.sum()
    # ... and every sample taken read its page, plus a read per empty brick crossed
    assert per_sample.sum() > samples.sum()
    # a read only where the brick changes: fewer than one per sample
    assert per_brick.sum() < 0.5 * per_sample.sum()
    # runs take the same samples, with a read per brick a ray's whole pieces cross
    assert np.array_equal(run_samples, samples) and per_run.sum() <= per_brick.sum()


def test_atlas_refuses_what_the_prototype_lacks_in_one_line(renderer):
    make, tf = VOLUMES["dense"]
    scene = _scene(make(), tf, "dvr", "linear").with_render(shading=True)
    with pytest.raises(UnsupportedError, match="shading") as info:
        AtlasRenderer(renderer, scene, SLOT)
    assert "\n" not in str(info.value)


def test_bench_atlas_quick_writes_csv(tmp_path, renderer):
    assert cli.main(["bench", "atlas", "--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "atlas.csv")))
    designs = {(r["case"].split()[0], r["design"]) for r in rows}
    assert ("dense", "(b) atlas, identity") in designs and ("sparse", "(b) atlas, per brick") in designs
    assert ("sparse", "(b) atlas, identity") not in designs  # the sparse volume has empty bricks
    for r in rows:
        assert float(r["ms_per_frame"]) > 0
        assert float(r["max_diff"]) <= LINEAR_TOLERANCE, r
        if r["design"] == "(a) bricked":
            assert int(r["draws"]) == int(r["resident"]) > 1 and int(r["state_bytes"]) > 0
        if r["design"].startswith("(b)"):
            assert int(r["draws"]) == 1
        if r["filter"] == "linear-exact" and r["design"].startswith("(b)"):
            assert float(r["max_diff"]) == 0.0
