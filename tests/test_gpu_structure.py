"""The GPU side's structure (issues 12 and 13): strict uniforms, one features_for,
threads, deterministic ownership, memory checked before allocating."""

from __future__ import annotations

import dataclasses
import gc
import threading

import moderngl
import numpy as np
import pytest

import glvol
import glvol.gpu.base as gpu_base
from glvol.camera import Camera
from glvol.features import features_for, uber_features
from glvol.scene import ClipPlane, CropBox, IsoSurface, Light, MeshSpec, RenderSettings, Scene
from glvol.transfer import TransferFunction

from .helpers import blob_scene
from .test_effects_gpu import _trimesh

pytestmark = pytest.mark.gl

LIGHT = (Light(direction=(-1.0, -0.5, -1.0), color=(1.0, 0.9, 0.8)),)


def _sparse(mode: str = "dvr", **render: object) -> Scene:
    volume = glvol.Volume(glvol.synthetic.scattered(24, count=4, radius=1.5), name="scattered")
    tf = TransferFunction(((0.0, 0, 0, 0, 0), (0.25, 0, 0, 0, 0), (0.5, 1, 0.6, 0.2, 0.3), (1.0, 1, 1, 1, 0.9)))
    isos = (IsoSurface(value=0.3, color=(1.0, 0.8, 0.5), opacity=0.4),) if mode == "iso" else ()
    return Scene(volume=volume, transfer=tf, camera=Camera(eye=(25, 20, 50), fov=40.0), isos=isos,
                 render=RenderSettings(mode=mode, width=16, height=16, **render))  # type: ignore[arg-type]


def _sphere_iso(**render: object) -> Scene:
    return Scene(volume=glvol.Volume(glvol.synthetic.sphere(16)), transfer=None, camera=Camera(eye=(14, 10, 30)),
                 isos=(IsoSurface(value=0.0, color=(1, 0.8, 0.5), opacity=1.0),),
                 render=RenderSettings(mode="iso", width=16, height=16, **render))  # type: ignore[arg-type]


def _mesh_file(tmp_path):
    sphere = _trimesh().creation.icosphere(subdivisions=1, radius=4.0)
    path = tmp_path / "sphere.ply"
    sphere.export(path)
    return path


def _variants(tmp_path) -> list[tuple[Scene, dict]]:
    """A scene for every feature the program has (mode, filter, skipping kind, effect, output)."""
    mesh = MeshSpec(_mesh_file(tmp_path), color=(0.2, 0.8, 0.4))
    blob = lambda **r: blob_scene(size=16, image=16, **r)  # noqa: E731
    return [
        (blob(skipping="none"), dict(depth=True, aov=("steps",))),
        (blob(filter="nearest", background=(0.1, 0.2, 0.3), jitter=True), {}),
        (blob(filter="cubic", shading=True, skipping="none").replace(lights=LIGHT), {}),
        (blob(filter="catmull-rom", shading=True, skipping="none"), {}),
        (blob(preintegrated=True, step=2.0), dict(depth=True)),
        (blob(accumulation="log", step=0.1, skipping="none"), dict(depth=True)),
        (blob(mode="mip"), dict(depth=True)),
        (blob(mode="minip", skipping="none"), {}),
        (blob(mode="average", termination=1.0), {}),
        (_sphere_iso(skipping="none"), dict(depth=True, aov=("normal",))),
        (_sphere_iso(refine_method="secant", adaptive=True, filter="linear-exact"), {}),
        (_sparse(skipping="proxy"), {}),
        (_sparse(skipping="segments"), {}),
        (_sparse(skipping="hierarchy"), {}),
        (_sparse("iso", skipping="segments"), {}),
        (blob().replace(clips=(ClipPlane((1, 0.2, 0), 1.0),), crop=CropBox((-6, -7, -5), (7, 5, 6))), {}),
        (blob(skipping="none").replace(meshes=(mesh,)), dict(depth=True)),
        (blob(shadows=True, skipping="none").replace(lights=LIGHT), {}),
        (blob(shadows=True, shadow_method="volume", skipping="none"), {}),
        (blob(occlusion=True, shading=True), {}),
    ]


# ------------------------------------------------------------------ uniforms


def test_every_uniform_set_is_declared_and_every_declared_one_is_set(renderer, tmp_path, monkeypatch):
    """For every feature variant: the names each pass sets are exactly the uniforms
    its program's active code declares, and every uniform the driver kept is among them."""
    calls: list[tuple[gpu_base.CompiledProgram, frozenset[str]]] = []
    original = gpu_base.set_uniforms

    def recording(compiled, values):
        calls.append((compiled, frozenset(values)))
        return original(compiled, values)

    for module in ("glvol.gpu.raycast", "glvol.gpu.skipping", "glvol.gpu.mesh", "glvol.gpu.light", "glvol.slicer"):
        monkeypatch.setattr(f"{module}.set_uniforms", recording)
    for scene, outputs in _variants(tmp_path):
        out = renderer.render_outputs(scene, **outputs)
        assert np.isfinite(out.color).all()
        features = renderer.last_features
        if features.mode == "dvr":
            for variant in (uber_features(features), dataclasses.replace(features, mode="ceiling", skipping="none")):
                if not variant.preintegrated:
                    renderer.render_features(scene, variant)
    passes = {compiled.name for compiled, _ in calls}
    assert {"raycast.vert + raycast.frag", "faces.vert + proxy.frag", "faces.vert + segments.frag",
            "mesh.vert + mesh.frag", "shadow_volume.comp"} <= passes
    with renderer.current():
        for compiled, names in calls:
            assert names == compiled.required, (compiled.name, compiled.features.summary())
            assert compiled.active() <= names, (compiled.name, compiled.features.summary())


def test_a_misspelt_or_missing_uniform_is_an_error(renderer):
    scene = blob_scene(size=8, image=8)
    renderer.render(scene)
    compiled = renderer.program(renderer.last_features)
    with renderer.current():
        with pytest.raises(glvol.GlvolError, match="sets uniform u_stpe .* does not declare"):
            gpu_base.set_uniforms(compiled, {**{n: 0 for n in compiled.required}, "u_stpe": 1.0})
        with pytest.raises(glvol.GlvolError, match="uniform u_step declared .* but not set"):
            gpu_base.set_uniforms(compiled, {n: 0 for n in compiled.required if n != "u_step"})
        # declared only under other features: still an error, and says so
        with pytest.raises(glvol.GlvolError, match="u_background .*declared under other features"):
            gpu_base.set_uniforms(compiled, {**{n: 0 for n in compiled.required}, "u_background": (0, 0, 0)})


# ------------------------------------------------------------------ one features_for


def _very_sparse() -> Scene:
    """Scattered blobs in 6 % of the bricks (glvol bench ess): auto takes segment lists (at 48²:
    a smaller image would not earn the brick ranges back on its first frame, glvol.first_frame)."""
    from glvol.bench.ess import SPARSE_TF, scene_for, sparse_volume

    return scene_for(sparse_volume(64), SPARSE_TF, "dvr", 48)


def _compact() -> Scene:
    """The blobs under a TF that hides their low values: over half the bricks occupied, auto takes the proxy."""
    return blob_scene(size=32, image=48).replace(
        transfer=TransferFunction(((0.0, 0, 0, 0, 0), (0.3, 0.2, 0.5, 1, 0), (1.0, 1, 1, 1, 0.8))))


@pytest.mark.parametrize("make", [_very_sparse, _compact, lambda: blob_scene(size=16, image=16)],
                         ids=["sparse", "compact", "dense"])
def test_one_features_for(renderer, make):
    scene = make()
    """skipping = "auto" resolves in glvol.features.features_for; the renderer's cached
    occupancy gives the same features, and render() uses them."""
    assert scene.render.skipping == "auto"
    expected = features_for(scene)
    assert renderer.features_for(scene) == expected
    renderer.render(scene)
    assert renderer.last_features == expected


def test_auto_resolves_to_every_kind():
    assert features_for(_very_sparse()).skipping == "segments"
    assert features_for(_compact()).skipping == "proxy"
    assert features_for(blob_scene(size=16, image=16)).skipping == "none"  # every brick occupied


# ------------------------------------------------------------------ threads


def test_render_from_another_thread_equals_the_creating_thread(renderer):
    scene = blob_scene(size=16, image=24)
    expected = renderer.render(scene)
    results: dict[str, object] = {}

    def work() -> None:
        try:
            results["image"] = renderer.render(scene)
        except Exception as exc:  # reported below
            results["error"] = exc

    thread = threading.Thread(target=work, name="second")
    thread.start()
    thread.join()
    assert "error" not in results, results
    np.testing.assert_array_equal(results["image"], expected)
    np.testing.assert_array_equal(renderer.render(scene), expected)  # and back on this thread


def test_concurrent_renders_from_two_threads(renderer):
    scenes = [blob_scene(size=16, image=20), blob_scene(size=16, image=20, mode="mip")]
    expected = [renderer.render(s) for s in scenes]
    failures: list[str] = []

    def work(index: int) -> None:
        for _ in range(5):
            try:
                image = renderer.render(scenes[index])
            except Exception as exc:
                failures.append(f"thread {index}: {exc}")
                return
            if not np.array_equal(image, expected[index]):
                failures.append(f"thread {index}: a different image")

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert failures == []


def test_a_context_current_in_another_thread_is_a_clear_error(renderer):
    scene = blob_scene(size=8, image=8)
    renderer.render(scene)
    ready, done = threading.Event(), threading.Event()

    def hold() -> None:  # makes the context current and keeps it, outside any renderer call
        renderer.make_current()
        ready.set()
        done.wait(10)
        renderer._owned.release_current()

    holder = threading.Thread(target=hold, name="holder")
    holder.start()
    ready.wait(10)
    try:
        with pytest.raises(glvol.GlvolError, match="cannot make the context current in thread 'MainThread'"):
            renderer.render(scene)
    finally:
        done.set()
        holder.join()
    assert np.isfinite(renderer.render(scene)).all()


def test_a_handed_in_context_refuses_other_threads():
    owned = glvol.create_context("egl")
    try:
        r = glvol.Renderer(ctx=owned.ctx)
        scene = blob_scene(size=8, image=8)
        errors: list[Exception] = []
        thread = threading.Thread(target=lambda: _catch(errors, r.render, scene), name="other")
        thread.start()
        thread.join()
        assert len(errors) == 1 and "cannot be used from thread 'other'" in str(errors[0])
        r.release()
    finally:
        owned.release()


def _catch(errors: list[Exception], fn, *args) -> None:
    try:
        fn(*args)
    except glvol.GlvolError as exc:
        errors.append(exc)


# ------------------------------------------------------------------ ownership


def test_an_animated_mesh_transform_uploads_nothing(renderer, tmp_path):
    """The transform is a uniform: 40 frames with 40 transforms hold the same GL objects
    (before: one set of buffers per distinct transform)."""
    spec = MeshSpec(_mesh_file(tmp_path), color=(0.2, 0.8, 0.4))
    scene = blob_scene(size=16, image=16, skipping="none").replace(meshes=(spec,))
    renderer.render(scene)
    before = {id(o) for o in renderer.gl_objects()}
    for k in range(40):
        t = ((1, 0, 0, 0.1 * k), (0, 1, 0, 0), (0, 0, 1, -0.05 * k), (0, 0, 0, 1))
        renderer.render(scene.replace(meshes=(dataclasses.replace(spec, transform=t),)))
    assert {id(o) for o in renderer.gl_objects()} == before
    assert len(renderer.meshes.geometry) == 1


def test_a_translated_mesh_is_drawn_where_the_transform_puts_it(renderer, tmp_path):
    """Moving the mesh by +x moves its footprint on an orthographic image by the same pixels."""
    spec = MeshSpec(_mesh_file(tmp_path), color=(0.2, 0.8, 0.4), shading=False)
    cam = Camera(eye=(0, 0, 50), projection="orthographic", ortho_height=32.0)
    base = blob_scene(size=16, image=32, skipping="none").replace(camera=cam)
    opacity0 = TransferFunction(((0.0, 0, 0, 0, 0), (1.0, 0, 0, 0, 0)))
    base = base.replace(transfer=opacity0)
    shift = ((1, 0, 0, 8.0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1))  # 8 world units = 8 pixels
    here = renderer.render(base.replace(meshes=(spec,)))[..., 3]
    there = renderer.render(base.replace(meshes=(dataclasses.replace(spec, transform=shift),)))[..., 3]
    assert here.sum() > 20
    np.testing.assert_array_equal(np.roll(here, 8, axis=1), there)


def test_a_dropped_renderer_releases_its_context():
    r = glvol.Renderer("egl")
    r.render(blob_scene(size=8, image=8))
    owned = r._owned
    del r
    gc.collect()
    assert owned._released


def test_release_is_safe_twice_and_use_after_is_an_error():
    r = glvol.Renderer("egl")
    r.release()
    r.release()
    with pytest.raises(glvol.GlvolError, match="used after release"):
        r.render(blob_scene(size=8, image=8))


# ------------------------------------------------------------------ memory


def test_a_render_over_the_memory_budget_is_refused_before_allocating(renderer, monkeypatch):
    scene = blob_scene(size=16, image=64)
    before = len(renderer.gl_objects())
    monkeypatch.setattr("glvol.gpu.budget.available_host_bytes", lambda: 100_000)
    with pytest.raises(glvol.GlvolError) as info:
        renderer.render(scene.with_render(width=4096, height=4096))
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("render: needs ") and "bytes of host memory" in message
    assert "50,000 are available" in message
    assert len(renderer.gl_objects()) == before


def test_the_largest_image_is_refused_or_rendered_never_a_traceback(renderer):
    """16384 x 16384 (the documented maximum side): on this machine over budget, one line."""
    scene = blob_scene(size=8, image=8).with_render(width=16384, height=16384)
    try:
        image = renderer.render(scene)
    except glvol.GlvolError as exc:
        assert "\n" not in str(exc) and "bytes" in str(exc)
    else:
        assert image.shape == (16384, 16384, 4)


def test_a_gl_failure_inside_a_pass_is_one_line_naming_the_pass(renderer, monkeypatch):
    scene = blob_scene(size=8, image=40, skipping="none")

    def fail(*args, **kwargs):
        raise moderngl.Error("GL_OUT_OF_MEMORY")

    monkeypatch.setattr(renderer.target.ctx, "texture", fail, raising=False)
    with pytest.raises(glvol.GlvolError, match=r"^upload: OpenGL failed: GL_OUT_OF_MEMORY$"):
        renderer.render(scene)
    monkeypatch.undo()
    assert np.isfinite(renderer.render(scene)).all()
