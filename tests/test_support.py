"""The GPU renderer and the reference refuse exactly the same scenes (glvol/support.py).

Every combination of mode, shading, shadows, occlusion, pre-integration,
accumulation, skipping and the normal AOV that the scene schema accepts:
where the reference raises UnsupportedError the GPU renderer's render()
raises the same message; where the reference renders, the renderer's own
check (with its own ``features_for``, which resolves skipping "auto" on the
occupancy) accepts it.  Meshes are the one thing only the reference lacks.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import glvol
from glvol import reference
from glvol.camera import Camera
from glvol.errors import SceneError, UnsupportedError
from glvol.scene import IsoSurface, MeshSpec, RenderSettings, Scene
from glvol.support import REFERENCE_LACKS, check_supported

from .helpers import smooth_tf

SIZE = 8
VOLUME = glvol.Volume(glvol.synthetic.blobs(SIZE))
KNOBS = {
    "mode": ("dvr", "mip", "minip", "average", "iso"),
    "shading": (False, True),
    "shadows": (False, True),
    "occlusion": (False, True),
    "preintegrated": (False, True),
    "accumulation": ("plain", "log"),
    "skipping": ("none", "auto", "proxy"),
    "aov": ((), ("normal",)),
}


def combinations() -> list[tuple[dict, Scene]]:
    out = []
    for values in itertools.product(*KNOBS.values()):
        knobs = dict(zip(KNOBS, values, strict=True))
        try:
            settings = RenderSettings(width=4, height=4, tf_resolution=64, **knobs)
        except SceneError:
            continue  # the schema refuses it (e.g. preintegrated outside dvr): not a support question
        scene = Scene(volume=VOLUME, transfer=smooth_tf(), render=settings,
                      camera=Camera(eye=(0, 0, 3 * SIZE), fov=30.0), isos=(IsoSurface(0.5),))
        out.append((knobs, scene))
    return out


COMBINATIONS = combinations()


def reference_refusal(scene: Scene) -> str | None:
    try:
        reference.render_outputs(scene)
    except UnsupportedError as exc:
        return str(exc)
    return None


def test_the_grid_has_both_outcomes():
    refused = [reference_refusal(scene) for _, scene in COMBINATIONS]
    assert len(COMBINATIONS) > 300
    assert sum(r is None for r in refused) > 50 and sum(r is not None for r in refused) > 50


def test_gpu_and_reference_refuse_the_same_combinations(renderer):
    mismatches = []
    for knobs, scene in COMBINATIONS:
        expected = reference_refusal(scene)
        if expected is None:
            try:
                renderer.check_supported(scene, renderer.features_for(scene))
            except UnsupportedError as exc:
                mismatches.append(f"{knobs}: reference renders, GPU refuses: {exc}")
        else:
            try:
                renderer.render_outputs(scene)
            except UnsupportedError as exc:
                if str(exc) != expected:
                    mismatches.append(f"{knobs}: messages differ: GPU {exc} / reference {expected}")
            else:
                mismatches.append(f"{knobs}: GPU renders, reference refuses: {expected}")
    assert not mismatches, "\n".join(mismatches[:20])


def test_refusals_are_one_line_and_name_the_setting():
    for _, scene in COMBINATIONS:
        message = reference_refusal(scene)
        if message is not None:
            assert "\n" not in message and message.startswith("[render] "), message


def test_support_rules_are_pure_python():
    # check_supported needs neither a GL context nor the reference: the same call both sides make
    knobs, scene = next((k, s) for k, s in COMBINATIONS if k["mode"] == "average" and k["skipping"] == "proxy")
    with pytest.raises(UnsupportedError, match="not exact for mode 'average'"):
        check_supported(scene, glvol.features.features_for(scene))


def test_the_reference_lacks_only_meshes(tmp_path):
    assert REFERENCE_LACKS == ("meshes",)
    mesh = tmp_path / "tri.obj"
    mesh.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    _, scene = COMBINATIONS[0]
    with pytest.raises(UnsupportedError, match=r"reference: \[\[mesh\]\]"):
        reference.render_outputs(scene.replace(meshes=(MeshSpec(mesh),)))
    assert np.all(np.isfinite(reference.render(scene)))
