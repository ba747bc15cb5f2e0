"""A lazy volume's reads counted, with a bar when forced or on a terminal (glvol.progress.reading):
the count is the store's own tally of the chunks read (issue 16, progress for slow reads)."""

from __future__ import annotations

import io as stdio
import os
import subprocess
import sys

import numpy as np
import pytest

import glvol
from glvol.progress import reading
from glvol.stores import LazyVolume, chunk_presence, open_npy

from .helpers import blob_scene, require_module, sparse_zarr
from .test_bricks import _CountingStore


def _store(tmp_path, fill_all: bool):
    """A 32^3 float32 zarr v3 store in 8^3 chunks: every chunk written, or only those of one blob."""
    zarr = require_module("zarr")
    data = glvol.synthetic.blobs(32).astype(np.float32)
    if not fill_all:
        data[:, :, 16:] = 0.0
        data[:16] = 0.0
    sparse_zarr(tmp_path / "s.zarr", data, 8, fill_all=fill_all)
    store = _CountingStore(tmp_path / "s.zarr")
    return LazyVolume(zarr.open_array(store=store, mode="r"), name="s.zarr"), type(store)


@pytest.mark.gl
@pytest.mark.parametrize("fill_all", [False, True], ids=["sparse", "dense"])
def test_the_bar_counts_the_chunks_read(renderer, tmp_path, fill_all):
    volume, counting = _store(tmp_path, fill_all)
    scene = blob_scene(32, 32, brick_size=8).replace(volume=volume)
    sink = stdio.StringIO()
    with glvol.Renderer() as fresh, reading(enabled=True, file=sink, delay=0) as count:
        fresh.render(scene)
    stored = [key for key in counting.reads]
    assert count.count == len(stored) > 0  # every chunk the store was asked for, no more
    if not fill_all:  # the stored chunks only, each once (all fit the decoded-chunk LRU)
        assert len(set(stored)) == len(stored) < 64
    assert f"reading chunks: {count.count} chunks" in sink.getvalue()  # the final count drawn, then cleared


@pytest.mark.gl
def test_silent_when_not_a_terminal_and_outside_a_reading_block(tmp_path, capsys):
    np.save(tmp_path / "v.npy", glvol.synthetic.blobs(16))
    scene = blob_scene(16, 16, brick_size=8).replace(volume=LazyVolume(open_npy(tmp_path / "v.npy")))
    sink = stdio.StringIO()
    with glvol.Renderer() as fresh:
        with reading(file=sink, delay=0) as count:
            fresh.render(scene)
        # a memory map has no chunks: one per block read (the range pass' two slabs of a brick
        # layer each, then the occupied bricks' blocks)
        assert count.count == 2 + fresh.last_bricks["uploaded"] and sink.getvalue() == ""
        fresh.render(scene.with_render(width=20))  # outside a block: not counted, nothing printed
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out == ""


def test_glvol_render_of_a_lazy_volume_prints_no_bar_into_a_pipe(tmp_path):
    np.save(tmp_path / "v.npy", glvol.synthetic.blobs(16))
    (tmp_path / "s.toml").write_text('[volume]\npath = "v.npy"\nspacing = [1, 1, 1]\n'
                                     '[transfer]\npoints = [[0, 1, 1, 1, 0], [1, 1, 1, 1, 0.5]]\n'
                                     '[render]\nwidth = 16\nheight = 16\nbrick_size = 8\n')
    result = subprocess.run([sys.executable, "-m", "glvol.cli", "render", "s.toml", "-o", "out.png"],
                            cwd=tmp_path, capture_output=True, text=True, timeout=120,
                            env={k: v for k, v in os.environ.items()})
    assert result.returncode == 0, result.stderr
    assert "chunks" not in result.stderr and (tmp_path / "out.png").is_file()


@pytest.mark.gl
def test_a_sparse_store_decodes_each_chunk_once_for_ranges_and_uploads(tmp_path, monkeypatch):
    """Bricks of 6 (8 voxels with the apron) over chunks of 8: each brick straddles 2 chunks an
    axis.  With a decoded-chunk LRU of 20 of the 27 stored chunks, the range pass (bricks
    column by column, z innermost) and the uploads of the occupied bricks right after their
    ranges (from the chunks just decoded) ask the store for each stored chunk once; uploading
    in the draws' visibility order instead asks for some again."""
    zarr = require_module("zarr")
    from glvol.gpu.bricks import BrickPass

    data = np.zeros((48, 48, 48), np.float32)
    data[16:40, 16:40, 16:40] = glvol.synthetic.blobs(24)  # 3^3 = 27 of the 216 chunks stored
    z = sparse_zarr(tmp_path / "s.zarr", data, 8)
    stored = int(chunk_presence(z).present.sum())
    assert stored == 27  # sparse: the reader of stored chunks is used
    monkeypatch.setattr(glvol.stores, "STORED_CHUNKS_BYTES", 20 * 8 ** 3 * 4)
    scene = blob_scene(48, 32, brick_size=6)
    expected = None
    for fused in (True, False):
        if not fused:
            monkeypatch.setattr(BrickPass, "_upload_while_reading", lambda self, *args: None)
        store = _CountingStore(tmp_path / "s.zarr")
        lazy = scene.replace(volume=LazyVolume(zarr.open_array(store=store, mode="r"), name="s.zarr"))
        with glvol.Renderer() as fresh:
            image = fresh.render(lazy)
            stats = fresh.last_bricks
        reads = type(store).reads
        assert stats["uploaded"] == stats["occupied"] > 8 and stats["evicted"] == 0
        if fused:
            assert len(reads) == len(set(reads)) == stored, reads
            expected = image
        else:
            assert len(reads) > len(set(reads)) == stored  # the same chunks, some decoded twice
            np.testing.assert_array_equal(image, expected)
