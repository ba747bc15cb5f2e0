"""Which scene and feature combinations glvol refuses: the one place that decides.

Both the GPU renderer (:meth:`glvol.renderer.Renderer.check_supported`) and
the reference integrator (:func:`glvol.reference.render_outputs`) call
:func:`check_supported`, so they refuse exactly the same scenes, with the
same one-line message.  The reference additionally lacks what
:func:`check_reference_supported` names (meshes).

Pure Python: imports no GL and nothing of the GPU side or the reference.
"""

from __future__ import annotations

from .errors import GlvolError, UnsupportedError
from .features import Features
from .scene import Scene

# What the reference integrator does not implement (the GPU does).
REFERENCE_LACKS = ("meshes",)


def check_supported(scene: Scene, features: Features) -> None:
    """Raise :class:`UnsupportedError` for a combination that is not implemented.

    ``features`` is what the scene is rendered with (:func:`glvol.features.features_for`,
    or a benchmark's variant); a variant inconsistent with the scene (fewer
    clip planes, a mesh pass without meshes) raises :class:`GlvolError`.
    """
    if scene.layers:
        check_layers_supported(scene, features)
        return
    settings = scene.render
    mode = features.mode
    if settings.accumulation == "log" and (settings.shadows or settings.occlusion):
        raise UnsupportedError("[render] accumulation = \"log\" with shadows or occlusion is not implemented yet")
    if settings.shading and mode not in ("dvr", "iso"):
        raise UnsupportedError(f"[render] shading = true: applies to mode dvr (iso is always shaded), not {mode!r}")
    if features.aov_normal and mode != "iso":
        raise UnsupportedError(f"[render] aov \"normal\": only mode iso has normals, not {mode!r}")
    if features.aov_error:
        check_error_supported(scene, features)
    for flag in ("shadows", "occlusion"):
        if getattr(settings, flag) and mode != "dvr":
            raise UnsupportedError(f"[render] {flag} = true: implemented for mode \"dvr\" only")
    if features.skipping != "none" and mode == "average":
        raise UnsupportedError(
            f"[render] skipping = {features.skipping!r} is not exact for mode 'average' "
            "(every sample is part of the mean); use 'none' or 'auto'"
        )
    if features.skipping != "none" and features.preintegrated:
        raise UnsupportedError(
            f"[render] skipping = {features.skipping!r} with preintegrated = true is not implemented "
            "(a piece after a skipped gap would pair with the sample before the gap); use 'none' or 'auto'"
        )
    check_transfer2d_supported(scene, features)
    if len(scene.all_clip_planes) > features.clip_planes:
        raise GlvolError(
            f"features: clip_planes = {features.clip_planes} but the scene has {len(scene.all_clip_planes)}"
        )
    if bool(scene.meshes) != features.mesh:
        raise GlvolError(f"features: mesh = {features.mesh} but the scene has {len(scene.meshes)} meshes")


def check_transfer2d_supported(scene: Scene, features: Features) -> None:
    """Raise :class:`UnsupportedError` for what the 2-D transfer function (``[transfer2d]``) lacks (yet)."""
    if scene.transfer2d is None:
        return
    settings = scene.render
    if features.mode != "dvr":
        raise UnsupportedError(f"[transfer2d]: implemented for mode \"dvr\" only, not {features.mode!r}")
    for flag, name in ((settings.preintegrated, "preintegrated = true"),
                       (settings.accumulation == "log", 'accumulation = "log"'),
                       (settings.shadows, "shadows = true"), (settings.occlusion, "occlusion = true"),
                       (features.skipping != "none", f"skipping = {features.skipping!r}")):
        if flag:
            raise UnsupportedError(f"[transfer2d] with [render] {name} is not implemented yet")


# --------------------------------------------------------------------------- several volumes
# What glsl/volumes.frag implements (docs/volumes.md); every other request is refused here.
LAYERS_MODES = ("dvr", "mip")
LAYERS_FILTERS = ("nearest", "linear")
LAYERS_BLENDS = {"dvr": ("mix", "additive", "max"), "mip": ("additive", "max")}


def check_layers_supported(scene: Scene, features: Features) -> None:
    """Raise :class:`UnsupportedError` for what several volumes ([[volume]] entries) do not implement (yet)."""
    settings = scene.render
    where = f"[[volume]] ({len(scene.layers)} volumes)"
    if features.mode not in LAYERS_MODES:
        raise UnsupportedError(f"{where}: mode {features.mode!r} is not implemented (only {', '.join(LAYERS_MODES)})")
    if features.blend not in LAYERS_BLENDS[features.mode]:
        raise UnsupportedError(f"{where}: [render] blend = {features.blend!r} does not apply to mode "
                               f"{features.mode!r} (use {' or '.join(map(repr, LAYERS_BLENDS[features.mode]))})")
    if features.filter not in LAYERS_FILTERS:
        raise UnsupportedError(f"{where}: filter {features.filter!r} is not implemented "
                               f"(only {', '.join(LAYERS_FILTERS)}; label volumes are always nearest)")
    if features.skipping not in ("none", "proxy") or (features.skipping == "proxy" and features.mode != "dvr"):
        allowed = "'none', 'auto' or 'proxy'" if features.mode == "dvr" else "'none' or 'auto'"
        raise UnsupportedError(f"{where}: skipping = {features.skipping!r} is not implemented for several volumes "
                               f"in mode {features.mode!r}; use {allowed}")
    if features.mode == "mip" and features.label_layers & ~features.mask_layers and any(
            layer.is_labels and layer.visible for layer in scene.layers):
        raise UnsupportedError(f"{where}: a visible label volume in mode mip (the maximum label means nothing); "
                               "set visible = false and use it as a mask, or use mode dvr")
    for flag, name in ((settings.shading, "shading"), (settings.shadows, "shadows"),
                       (settings.occlusion, "occlusion"), (settings.preintegrated, "preintegrated"),
                       (settings.adaptive, "adaptive"), (settings.accumulation != "plain", 'accumulation = "log"'),
                       (not settings.opacity_correction and features.mode == "dvr", "opacity_correction = false"),
                       (settings.brick_size is not None or settings.memory_budget is not None,
                        "brick_size / memory_budget (bricks)"),
                       (bool(scene.meshes), "[[mesh]]"), (features.depth_output, "depth output"),
                       (features.aov_normal, 'aov "normal"'), (features.aov_error, 'aov "error"'),
                       (features.uber, "the uber program"), (bool(scene.keyframes), "[[keyframe]]")):
        if flag:
            raise UnsupportedError(f"{where}: {name} is not implemented for several volumes")
    if len(scene.all_clip_planes) > features.clip_planes:
        raise GlvolError(
            f"features: clip_planes = {features.clip_planes} but the scene has {len(scene.all_clip_planes)}"
        )


def check_viewer_supported(scene: Scene) -> None:
    """``glvol view``: its slices, TF editor and presets edit one volume; several are refused."""
    if scene.layers:
        raise UnsupportedError(f"glvol view: [[volume]] ({len(scene.layers)} volumes) is not implemented in the "
                               "viewer (its slices and TF editor edit one volume); use glvol render")


# Modes with the coarser rules of AOV "error" (glsl/lib/coarse.glsl)
ERROR_MODES = ("dvr", "mip", "minip")


def check_error_supported(scene: Scene, features: Features) -> None:
    """Raise :class:`UnsupportedError` for what AOV ``error`` does not implement."""
    settings = scene.render
    where = '[render] aov "error"'
    if features.mode not in ERROR_MODES:
        raise UnsupportedError(f"{where}: mode {features.mode!r} is not implemented (only {', '.join(ERROR_MODES)})")
    if features.mode == "dvr" and not settings.opacity_correction:
        raise UnsupportedError(f"{where}: needs opacity_correction = true (without it the image does not "
                               "converge as the step shrinks, so step halving says nothing about its error)")
    if features.preintegrated:
        raise UnsupportedError(f"{where}: preintegrated = true is not implemented")
    if features.skipping != "none":
        raise UnsupportedError(f"{where}: skipping = {features.skipping!r} is not implemented "
                               "(the estimate needs every piece: the neighbours of each sample); use 'none' or 'auto'")
    if scene.meshes:
        raise UnsupportedError(f"{where}: [[mesh]] is not implemented")
    if features.transfer_2d:
        raise UnsupportedError(f"{where}: [transfer2d] is not implemented")


# What bricked rendering (glvol/gpu/bricks.py) implements; docs/bricks.md.
BRICKED_MODES = ("dvr", "mip", "minip", "average", "iso")
# Skipping kinds inside a bricked render: empty bricks are never drawn,
# whatever the kind (the occupied bricks' boxes are the proxy); hierarchy and
# segments also skip the single texture's empty 8-voxel bricks inside a brick.
BRICKED_SKIPPING = ("none", "proxy", "hierarchy", "segments")


def check_bricks_supported(scene: Scene, features: Features) -> None:
    """Raise :class:`UnsupportedError` for what bricked rendering does not implement.

    Shadows and occlusion read the volume beyond a brick.
    """
    settings = scene.render
    where = "bricked rendering ([render] brick_size, or an axis over the texture limit)"
    if features.mode not in BRICKED_MODES:
        raise UnsupportedError(f"{where}: mode {features.mode!r} is not implemented (only {', '.join(BRICKED_MODES)})")
    for flag, name in ((settings.shadows, "shadows"), (settings.occlusion, "occlusion")):
        if flag:
            raise UnsupportedError(f"{where}: {name} read the volume beyond a brick; not implemented")
    if features.skipping not in BRICKED_SKIPPING:
        raise UnsupportedError(f"{where}: skipping = {features.skipping!r} is not implemented "
                               f"(only {', '.join(BRICKED_SKIPPING)}: empty bricks are never drawn)")
    if features.uber:
        raise UnsupportedError(f"{where}: the uber program is not implemented")
    for flag, name in ((features.aov_error, 'aov "error"'), (features.transfer_2d, "[transfer2d]")):
        if flag:
            raise UnsupportedError(f"{where}: {name} is not implemented")


def check_reference_supported(scene: Scene, features: Features) -> None:
    """:func:`check_supported`, then what the reference integrator lacks (:data:`REFERENCE_LACKS`)."""
    check_supported(scene, features)
    if scene.meshes:
        raise UnsupportedError(f"reference: [[mesh]] is not implemented ({len(scene.meshes)} in the scene)")


# What sort-last rendering across workers (glvol/sortlast.py) composites exactly: docs/farm.md.
SORT_LAST_MODES = ("dvr", "mip", "minip", "average", "iso")


def check_sort_last_supported(scene: Scene, features: Features) -> None:
    """Raise :class:`UnsupportedError` for what does not decompose into regions composited in
    visibility order (``--workers`` on one frame), then what bricked rendering lacks.

    Shadows and occlusion read the volume beyond a region; the steps output
    is a count that early termination ends, which a region cannot know
    without the rays' state in front of it (the depth outputs, where a running
    value first crosses a threshold, are found by the seeded second round).
    """
    settings = scene.render
    where = "sort-last rendering (--workers on one frame)"
    if features.mode not in SORT_LAST_MODES:
        raise UnsupportedError(f"{where}: mode {features.mode!r} is not composited "
                               f"(only {', '.join(SORT_LAST_MODES)})")
    for flag, name in ((settings.shadows, "shadows"), (settings.occlusion, "occlusion")):
        if flag:
            raise UnsupportedError(f"{where}: {name} read the volume beyond a worker's region; not decomposable")
    if features.aov_steps or features.aov_normal or features.aov_error:
        raise UnsupportedError(f"{where}: AOVs are not composited")
    if scene.layers:
        raise UnsupportedError(f"{where}: [[volume]] entries (several volumes) are not implemented")
    for flag, name in ((settings.preintegrated, "preintegrated = true (a piece's front value lies in the "
                                                "region in front)"),
                       (settings.accumulation == "log", 'accumulation = "log" (the tiles would hold optical '
                                                        "depth, not opacity)")):
        if flag:
            raise UnsupportedError(f"{where}: {name} is not composited")
    check_bricks_supported(scene, features)
