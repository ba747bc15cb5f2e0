"""Every example scene loads (the MRI ones read the head the setup installs)."""

from __future__ import annotations

from pathlib import Path

import pytest

from glvol.scene import Scene

from .helpers import missing

EXAMPLES = sorted((Path(__file__).resolve().parent.parent / "examples").glob("*.toml"))
HEAD = Path("/usr/share/mricron/templates/ch2.nii.gz")


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_loads(path):
    if "ch2.nii.gz" in path.read_text() and not HEAD.is_file():
        missing(f"{HEAD} is not installed (scripts/setup.sh installs mricron)")
    scene = Scene.load(path)
    assert scene.render.width > 0


def test_demo_is_the_shaded_clipped_head():
    scene = Scene.load(EXAMPLES[0].parent / "demo.toml")
    assert scene.render.shading and scene.clips and scene.source.path == HEAD
