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
    settings = scene.render
    mode = features.mode
    if settings.preintegrated and (settings.shading or settings.shadows or settings.occlusion):
        raise UnsupportedError(
            "[render] preintegrated = true with shading, shadows or occlusion is not implemented yet"
        )
    if settings.accumulation == "log" and (settings.shadows or settings.occlusion):
        raise UnsupportedError("[render] accumulation = \"log\" with shadows or occlusion is not implemented yet")
    if settings.shading and mode not in ("dvr", "iso"):
        raise UnsupportedError(f"[render] shading = true: applies to mode dvr (iso is always shaded), not {mode!r}")
    if features.aov_normal and mode != "iso":
        raise UnsupportedError(f"[render] aov \"normal\": only mode iso has normals, not {mode!r}")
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
    if len(scene.all_clip_planes) > features.clip_planes:
        raise GlvolError(
            f"features: clip_planes = {features.clip_planes} but the scene has {len(scene.all_clip_planes)}"
        )
    if bool(scene.meshes) != features.mesh:
        raise GlvolError(f"features: mesh = {features.mesh} but the scene has {len(scene.meshes)} meshes")


# What bricked rendering (glvol/gpu/bricks.py) implements; docs/bricks.md.
BRICKED_MODES = ("dvr", "mip", "minip", "average", "iso")
# Skipping kinds inside a bricked render: the occupied bricks' boxes are its
# proxy (empty bricks are never drawn, whatever the kind).
BRICKED_SKIPPING = ("none", "proxy")


def check_bricks_supported(scene: Scene, features: Features) -> None:
    """Raise :class:`UnsupportedError` for what bricked rendering does not implement.

    Shadows and occlusion read the volume beyond a brick; the hierarchy and
    segment lists are structures of the single texture.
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


def check_reference_supported(scene: Scene, features: Features) -> None:
    """:func:`check_supported`, then what the reference integrator lacks (:data:`REFERENCE_LACKS`)."""
    check_supported(scene, features)
    if scene.meshes:
        raise UnsupportedError(f"reference: [[mesh]] is not implemented ({len(scene.meshes)} in the scene)")
