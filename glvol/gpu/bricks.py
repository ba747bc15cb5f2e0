"""Bricked rendering on the GPU: one texture per resident brick (an LRU cache
within ``[render] memory_budget``), one draw per brick in visibility order,
the ray's mode state kept between draws in three rgba32f images, then one
full-screen resolve pass that writes the outputs.  docs/bricks.md.

Every draw uses the single-pass program's code (glsl/raycast.frag with
``BRICKS`` = march / resolve), so the pieces, their sample points, the
opacity correction and early termination are the single texture's: the
image equals it (tests/test_bricks.py).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import moderngl
import numpy as np

from .. import bricks, cubic
from ..constants import BRICK_STATE_IMAGE_UNIT
from ..errors import UnsupportedError, VolumeError
from ..features import Features, brick_occupancy
from ..scene import Scene, parse_bytes
from ..skipping import CATMULL_ROM_OVERSHOOT, BrickRanges
from ..stores import LazyVolume, StoredChunks, chunk_presence, counted_reads
from ..volume import Volume, _texels
from .base import Resource, collect_gl_objects, release_objects, set_uniforms, texture3d
from .programs import Programs
from .raycast import RAYCAST_FILES, RaycastPass
from .targets import read_texture
from .volume import _HARDWARE_LINEAR

_BYTES = {"f1": 1, "nu2": 2, "f4": 4}


def memory_budget(scene: Scene) -> int:
    """``[render] memory_budget`` in bytes, or :data:`glvol.bricks.DEFAULT_MEMORY_BUDGET`."""
    text = scene.render.memory_budget
    return bricks.DEFAULT_MEMORY_BUDGET if text is None else parse_bytes("[render] memory_budget", text)


def brick_apron(scene: Scene) -> int:
    """Apron voxels of ``scene``'s bricks (:func:`glvol.bricks.apron_for`): its filter, gradients
    for shading and iso, and iso's and pre-integration's samples up to 1.5 steps beyond a brick."""
    settings = scene.render
    iso = settings.mode == "iso"
    dvr = settings.mode == "dvr"
    reaching = iso or (dvr and settings.preintegrated)
    step_voxels = scene.world_step / min(scene.volume.spacing)
    return bricks.apron_for(settings.filter, gradient=iso or (dvr and settings.shading),
                            sample_reach=1.5 * step_voxels if reaching else 0.0)


def brick_size_for(scene: Scene, max_texture_size: int) -> int | None:
    """Core voxels per brick for ``scene``, or None for the single texture."""
    if scene.render.brick_size is not None:
        return scene.render.brick_size
    if max(scene.volume.size_xyz) > max_texture_size:
        return bricks.auto_brick_size(max_texture_size, brick_apron(scene))
    return None


def state_images(features: Features) -> tuple[int, ...]:
    """Which of the four images of a ray's state between bricks a program uses
    (glsl/lib/bricks.glsl: BRICK_STATE1..3)."""
    mode = features.mode
    used = [0]
    if mode in ("dvr", "average", "iso"):
        used.append(1)
    log = features.accumulation == "log"
    if mode == "iso" or (mode == "dvr" and (features.compensation or log)):
        used.append(2)
    if mode == "dvr" and (log or features.preintegrated):
        used.append(3)
    return tuple(used)


STATE_IMAGES = 4

# Skipping kinds a brick's draw runs inside the brick (the single texture's
# structures, glvol/gpu/skipping.py); the others skip whole bricks only.
IN_BRICK_SKIPPING = ("hierarchy", "segments")


def march_features(features: Features) -> Features:
    """The features of a brick's draw: ``features`` marching one brick, with the skipping
    of :data:`IN_BRICK_SKIPPING` inside it (no skipping by value floor: glvol.features.value_skipping)."""
    inside = features.skipping if features.skipping in IN_BRICK_SKIPPING else "none"
    return dataclasses.replace(features, bricks="march", skipping=inside)


@dataclasses.dataclass
class RangePass:
    """An unfinished range pass (``BrickPass._occupancy`` with a budget): for which volume and
    brick grid (``key``), its steps (:func:`glvol.bricks.brick_value_ranges_steps`) and the
    fraction of the volume ``done``."""

    key: Any
    volume: Volume
    steps: bricks.RangeSteps
    done: float = 0.0


class BrickPass(Resource):
    """The brick cache, the state images, and the draws of one bricked render."""

    # iso, a sort-last region's render: its rays take the sample in front of the region
    # (glsl/raycast.frag: region_previous_sample); False only to measure what that fixes (tests).
    region_previous = True

    def __init__(self, ctx: moderngl.Context, programs: Programs, raycast: RaycastPass) -> None:
        super().__init__(ctx)
        self._programs = programs  # shared, not owned
        self._raycast = raycast    # its box buffers and vertex arrays draw the bricks; shared, not owned
        self.clear()
        self.last: dict[str, Any] = {}

    def clear(self) -> None:
        self.states: tuple[moderngl.Texture, ...] = ()
        self.state_zeros: moderngl.Buffer | None = None
        self.state_size: tuple[int, int] | None = None
        self.cache: bricks.BrickCache | None = None
        self.cache_key: tuple | None = None
        self.cache_volume: Volume | None = None
        self.slot_bytes = 0
        self.ranges: tuple[Any, BrickRanges] | None = None
        self.ranges_volume: Volume | None = None
        # an unfinished range pass: (key, volume, its steps, fraction done)
        self.ranging: RangePass | None = None
        self.reader: tuple[Volume, Any] | None = None

    def gl_objects(self) -> list[Any]:
        slots = list(self.cache.slots.values()) if self.cache is not None else []
        return collect_gl_objects([list(self.states), self.state_zeros, slots])

    def release(self) -> None:
        if self.cache is not None:
            self.cache.release()
        release_objects([list(self.states), self.state_zeros])
        self.clear()

    # ------------------------------------------------------------------ pieces

    def _states(self, width: int, height: int, seed: list[np.ndarray] | None = None) -> None:
        if self.state_size != (width, height):
            release_objects([list(self.states), self.state_zeros])
            self.states = tuple(self.ctx.texture((width, height), 4, dtype="f4") for _ in range(STATE_IMAGES))
            self.state_zeros = self.ctx.buffer(np.zeros(width * height * 4, np.float32).tobytes())
            self.state_size = (width, height)
        if seed is None:
            self.states[0].write(self.state_zeros)  # flag 0: the others are read only where a brick stored
        else:  # sort-last's second round: the state in front (glvol/sortlast.py:seed_states)
            for tex, image in zip(self.states, seed, strict=False):
                tex.write(np.ascontiguousarray(image[::-1], dtype=np.float32).tobytes())
        for i, tex in enumerate(self.states):
            tex.bind_to_image(BRICK_STATE_IMAGE_UNIT + i, read=True, write=True)

    def _cache(self, volume: Volume, grid: bricks.BrickGrid, budget: int, coefficients: bool) -> bricks.BrickCache:
        """``coefficients``: bricks of the cubic B-spline's coefficients (float32 texel units)."""
        storage = volume.storage
        key = (id(volume), grid, budget, coefficients)
        if self.cache is not None and self.cache_key == key and self.cache_volume is volume:
            return self.cache
        if self.cache is not None:
            self.cache.release()
        dtype = "f4" if coefficients else storage.moderngl_dtype
        if coefficients:  # refused for a lazily read volume (cubic.texture_coefficients)
            source, convert = cubic.texture_coefficients(volume), (lambda block: block)
        else:
            source, convert = self._reader(volume), _texels
        tx, ty, tz = grid.texture
        slot_bytes = tx * ty * tz * _BYTES[dtype]
        if slot_bytes > budget:
            raise UnsupportedError(f"[render] memory_budget: {budget:,} bytes hold no brick of "
                                   f"{tx}x{ty}x{tz} texels ({slot_bytes:,} bytes); raise it or lower brick_size")

        def make() -> list:
            return [texture3d(self.ctx, None, grid.texture, 1, None, dtype, moderngl.LINEAR), None]

        def fill(slot: list, index: tuple[int, int, int]) -> None:
            slot[0].write(grid.texels(source, index, convert), alignment=1)
            slot[1] = index

        self.cache = bricks.BrickCache(budget // slot_bytes, make, fill, lambda slot: slot[0].release())
        self.cache_key = key
        self.cache_volume = volume
        self.slot_bytes = slot_bytes
        return self.cache

    def _reader(self, volume: Volume) -> Any:
        """What bricks are read from: a sparse zarr store's stored chunks (each read once while
        the bricks that share it are filled, :class:`glvol.stores.StoredChunks`), else the data."""
        if self.reader is not None and self.reader[0] is volume:
            return self.reader[1]
        presence = chunk_presence(volume.data) if isinstance(volume, LazyVolume) else None
        reader = counted_reads(volume.data) if presence is None or presence.present.mean() >= 0.5 else \
            StoredChunks(volume.data, presence)
        self.reader = (volume, reader)
        return reader

    def _occupancy(self, scene: Scene, features: Features, grid: bricks.BrickGrid, alpha: np.ndarray,
                   region: Any = None, seconds: float | None = None, steps: int | None = None
                   ) -> np.ndarray | None:
        """The occupied bricks (nbz, nby, nbx), after the range pass over the volume.  With
        ``seconds`` or ``steps`` the pass runs for about that long or that many reads (at least
        one) and None is returned while it is unfinished: the viewer resumes it between frames
        (``ranging``: its progress)."""
        volume = scene.volume
        key = (id(volume), grid, features.filter, None if region is None else region.key)
        if self.ranges is None or self.ranges[0] != key or self.ranges_volume is not volume:
            if self.ranging is None or self.ranging.key != key or self.ranging.volume is not volume:
                self._stop_ranging()
                self.ranging = RangePass(key, volume, self._range_steps(scene, features, grid, alpha, region))
            ranging = self.ranging
            start, done_steps = time.perf_counter(), 0
            try:
                while True:
                    ranging.done = next(ranging.steps)
                    done_steps += 1
                    out_of_budget = (seconds is not None and time.perf_counter() - start >= seconds) or \
                        (steps is not None and done_steps >= steps)
                    if out_of_budget and ranging.done < 1.0:  # at 1.0 only the return is left
                        return None
            except StopIteration as done:
                lo, hi = done.value
            except BaseException:  # the pass ended with an error: the next call starts it again
                self.ranging = None
                raise
            self.ranging = None
            if features.filter == "catmull-rom":  # the kernel's overshoot (glvol.skipping)
                spread = CATMULL_ROM_OVERSHOOT * (hi - lo)
                lo, hi = lo - spread, hi + spread
            bad = ~(np.isfinite(lo) & np.isfinite(hi))
            if bad.any():  # a lazy volume is checked here, in the same pass
                bz, by, bx = (int(v) for v in np.argwhere(bad)[0])
                raise VolumeError(f"{volume.name}: non-finite voxels (NaN or inf) in brick [bx, by, bz] = "
                                  f"{[bx, by, bz]} (voxels from {list(grid.texel_origin((bx, by, bz)))} + 1)")
            self.ranges = (key, BrickRanges(lo=lo, hi=hi, brick=grid.brick, size_xyz=grid.size_xyz))
            self.ranges_volume = volume
        if features.mode == "average":  # every sample is part of the mean: no brick is empty
            occupied = np.ones(self.ranges[1].lo.shape, dtype=bool)
        else:
            # the brick draws' features: no bricks left out by the value floor (features.value_skipping),
            # which only a ray that has a sample elsewhere may skip
            occupied = brick_occupancy(scene, march_features(features), self.ranges[1], alpha)  # (nbz, nby, nbx)
        return occupied if region is None else occupied & region.mask(grid)

    def _range_steps(self, scene: Scene, features: Features, grid: bricks.BrickGrid, alpha: np.ndarray,
                     region: Any) -> bricks.RangeSteps:
        """The range pass of ``_occupancy`` as steps (:func:`glvol.bricks.brick_value_ranges_steps`)."""
        volume = scene.volume
        if features.filter == "cubic":  # convex weights on the coefficients (glvol.skipping)
            coefficients = cubic.texture_coefficients(volume)
            if region is not None:
                return region.value_ranges(coefficients, grid, 1.0, 0.0)
            return (yield from bricks.brick_value_ranges_steps(coefficients, grid, 1.0, 0.0))
        if region is not None:  # sort-last: only the region's bricks are read
            return region.value_ranges(volume.data, grid, volume.storage.scale, volume.storage.offset)
        reader = self._reader(volume)
        sparse = isinstance(reader, StoredChunks)  # one read of each stored chunk for ranges and uploads
        return (yield from bricks.brick_value_ranges_steps(
            reader, grid, volume.storage.scale, volume.storage.offset,
            presence=reader.presence if sparse else None, read_chunk=reader.read_chunk if sparse else None,
            on_brick=self._upload_while_reading(scene, features, grid, alpha) if sparse else None))

    def _stop_ranging(self) -> None:
        if self.ranging is not None:
            self.ranging.steps.close()
            self.ranging = None

    def _upload_while_reading(self, scene: Scene, features: Features, grid: bricks.BrickGrid,
                              alpha: np.ndarray) -> Any:
        """A sparse store's range pass calls this for each brick with stored chunks as soon as
        its range is known: an occupied brick is uploaded then, from the chunks just decoded
        (so each stored chunk is decoded once for the ranges and the uploads), while the cache
        has free slots (beyond them the draws upload in visibility order, as without it)."""
        cache = self.cache
        if cache is None or features.filter == "cubic":
            return None

        def on_brick(index: tuple[int, int, int], lo: float, hi: float) -> None:
            if len(cache) >= cache.capacity or index in cache.slots:
                return
            if features.filter == "catmull-rom":  # the kernel's overshoot, as in _occupancy
                spread = CATMULL_ROM_OVERSHOOT * (hi - lo)
                lo, hi = lo - spread, hi + spread
            if not (np.isfinite(lo) and np.isfinite(hi)):
                return  # _occupancy reports it
            one = BrickRanges(lo=np.full((1, 1, 1), lo), hi=np.full((1, 1, 1), hi), brick=grid.brick,
                              size_xyz=grid.size_xyz)
            if features.mode == "average" or brick_occupancy(scene, features, one, alpha)[0, 0, 0]:
                cache.get(index)

        return on_brick

    # ------------------------------------------------------------------ render

    def render(self, scene: Scene, features: Features, brick: int, *, uniforms: dict[str, Any],
               camera: Any, fbo: moderngl.Framebuffer, alpha: np.ndarray, max_texture_size: int,
               region: Any = None, resolve: bool = True, seed: list[np.ndarray] | None = None,
               skipping_uniforms: dict[str, Any] | None = None) -> None:
        """Draw every occupied brick, then resolve into ``fbo`` (cleared by the caller).

        ``uniforms``: the single pass's uniforms for ``features`` (the
        renderer's); ``camera``: its :class:`~glvol.gpu.uniforms.CameraUniforms`.
        ``region`` (sort-last, :class:`glvol.regions.Region`): draw only its
        bricks (``region.mask(grid)``; ``region.value_ranges`` reads only
        them); ``resolve=False`` leaves the rays' state in the state images
        (:meth:`read_states`) instead of resolving it.  ``seed``: the state images
        (:meth:`read_states`' layout, (H, W, 4) float32, row 0 at the top) the rays start from
        instead of none (sort-last's second round: a region continued from the state in front).
        ``skipping_uniforms``: with ``features.skipping`` in :data:`IN_BRICK_SKIPPING`, the uniforms
        of the single texture's structure for :func:`march_features` (bound by the caller).
        """
        volume = scene.volume
        settings = scene.render
        grid = bricks.BrickGrid(volume.size_xyz, brick, brick_apron(scene))
        if max(grid.texture) > max_texture_size:
            raise UnsupportedError(f"[render] brick_size = {brick}: its texture of {max(grid.texture)} texels a side "
                                   f"(core + apron, a power of two) exceeds the texture limit {max_texture_size}")
        budget = memory_budget(scene)
        cache = self._cache(volume, grid, budget, features.filter == "cubic")
        cache.reset_stats()
        occupied = self._occupancy(scene, features, grid, alpha, region)
        march = march_features(features)
        if (march.skipping != "none") != (skipping_uniforms is not None):
            raise ValueError(f"bricks: skipping {features.skipping!r} inside bricks needs its structure's uniforms "
                             "exactly when it is hierarchy or segments")
        resolving = dataclasses.replace(features, bricks="resolve", skipping="none")
        march_program = self._programs.graphics(*RAYCAST_FILES, march)
        resolve_program = self._programs.graphics(*RAYCAST_FILES, resolving)
        if seed is not None and [a.shape for a in seed] != [(settings.height, settings.width, 4)] * len(seed):
            raise ValueError(f"bricks: seed states of shapes {[a.shape for a in seed]}, expected "
                             f"({settings.height}, {settings.width}, 4) each")
        self._states(settings.width, settings.height, seed)
        ctx = self.ctx
        cam = scene.camera
        eye = None if cam.projection == "orthographic" else np.asarray(cam.eye, dtype=np.float64)
        f = np.asarray(cam.basis()[0], dtype=np.float64)
        margin = np.asarray(camera.proxy_half) - 0.5 * volume.extent
        spacing = np.asarray(volume.spacing, dtype=np.float64)
        grow = 1e-3 * spacing  # the brick's slab test: a fraction of a voxel (march_brick adds a piece)
        diag = float(np.linalg.norm(volume.extent))
        tx, ty, tz = grid.texture
        states = {f"u_brick_state{i}": BRICK_STATE_IMAGE_UNIT + i for i in state_images(features)}
        base = {**uniforms, **states, **(skipping_uniforms or {})}
        base.update(u_brick_count=grid.count, u_brick_size=float(grid.brick),
                    u_brick_inv_texture=(1.0 / tx, 1.0 / ty, 1.0 / tz))
        if features.mode == "iso":  # a region's rays take the sample in front (raycast.frag)
            base["u_brick_region"] = int(region is not None and self.region_previous)
        vao = self._raycast.vertex_array(march_program)
        linear = features.filter in _HARDWARE_LINEAR or features.filter == "cubic"  # cubic: linear fetches
        filter_ = (moderngl.LINEAR, moderngl.LINEAR) if linear else \
            (moderngl.NEAREST, moderngl.NEAREST)
        fbo.use()
        mask = fbo.color_mask
        attachments = len(fbo.color_attachments)
        fbo.color_mask = (False,) * 4 if attachments == 1 else ((False,) * 4,) * attachments
        ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
        ctx.enable(moderngl.CULL_FACE)
        ctx.front_face = "ccw"
        drawn = 0
        program = march_program.program
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        try:
            for group in grid.visibility_groups(eye, f, volume.spacing):
                group_drawn = 0
                for index in group:
                    bx, by, bz = index
                    if not occupied[bz, by, bx]:
                        continue
                    slot = cache.get(index)
                    texture = slot[0]
                    texture.filter = filter_
                    texture.use(uniforms["u_volume"])
                    lo, hi = grid.world_box(index, volume.spacing)
                    centre = 0.5 * (lo + hi)
                    half_proxy = 0.5 * (hi - lo) + margin
                    if eye is None:
                        back = float(((centre + signs * half_proxy - np.asarray(cam.eye)) @ f).min()) <= 1e-6 * diag
                    else:
                        back = float(np.linalg.norm(np.maximum(np.abs(eye - centre) - half_proxy, 0.0))) \
                            <= 1e-6 * diag
                    ctx.cull_face = "front" if back else "back"
                    values = {"u_brick_index": index, "u_brick_texel_origin": grid.texel_origin(index),
                              "u_brick_lo": tuple(lo - grow), "u_brick_hi": tuple(hi + grow),
                              "u_brick_centre": tuple(centre), "u_proxy_half": tuple(half_proxy)}
                    if drawn == 0:  # every uniform, checked; then only the brick's own
                        set_uniforms(march_program, {**base, **values})
                    else:
                        for name, value in values.items():
                            if name in program:
                                program[name].value = value
                    vao.render(moderngl.TRIANGLES)
                    drawn += 1
                    group_drawn += 1
                # no ray meets two bricks of a group: only the next group reads what this one wrote
                if group_drawn:
                    ctx.memory_barrier(moderngl.SHADER_IMAGE_ACCESS_BARRIER_BIT)
        finally:
            fbo.color_mask = mask
        ctx.disable(moderngl.CULL_FACE)
        if resolve:
            set_uniforms(resolve_program, {**uniforms, **states})
            self._raycast.vertex_array(resolve_program).render(moderngl.TRIANGLES, vertices=3)
        self.last = {
            "bricks": grid.total, "occupied": int(occupied.sum()), "drawn": drawn,
            "uploaded": cache.uploaded, "evicted": cache.evicted, "resident": len(cache),
            "resident_bytes": len(cache) * self.slot_bytes, "budget_bytes": budget,
            "brick_size": grid.brick, "texture_size": grid.texture,
        }

    def prefetch(self, scene: Scene, features: Features, brick: int, *, alpha: np.ndarray,
                 limit: int, seconds: float | None = None, steps: int | None = None) -> dict[str, Any]:
        """Upload up to ``limit`` of the occupied bricks not yet resident, column by column (z
        innermost: the order of a sparse store's range pass), without evicting any; the
        interactive viewer streams bricks between frames with it (glvol/viewer_streaming.py).
        Returns ``occupied``, ``resident``
        (occupied bricks resident), ``held`` (bricks resident), ``capacity`` (slots the
        budget holds) and ``ranges``, the fraction of the range pass done: with ``seconds`` or
        ``steps`` the pass runs that long per call (``_occupancy``) and no brick is uploaded
        here until it ends."""
        grid = bricks.BrickGrid(scene.volume.size_xyz, brick, brick_apron(scene))
        cache = self._cache(scene.volume, grid, memory_budget(scene), features.filter == "cubic")
        occupied = self._occupancy(scene, features, grid, alpha, seconds=seconds, steps=steps)
        if occupied is None:  # the range pass goes on at the next call
            return {"occupied": 0, "resident": 0, "held": len(cache), "capacity": cache.capacity,
                    "ranges": self.ranging.done if self.ranging is not None else 0.0}
        for by, bx, bz in np.argwhere(occupied.transpose(1, 2, 0)):
            index = (int(bx), int(by), int(bz))
            if limit <= 0 or len(cache) >= cache.capacity:
                break
            if index not in cache.slots:
                cache.get(index)
                limit -= 1
        resident = sum(1 for bx, by, bz in cache.slots if occupied[bz, by, bx])
        return {"occupied": int(occupied.sum()), "resident": resident, "held": len(cache), "capacity": cache.capacity,
                "ranges": 1.0}

    def read_states(self, features: Features) -> list[np.ndarray]:
        """The state images of the last render, those ``state_images(features)`` names in its
        order, each (H, W, 4) float32, row 0 at the top; layout in ``glsl/lib/bricks.glsl``."""
        self.ctx.memory_barrier(moderngl.TEXTURE_UPDATE_BARRIER_BIT)
        return [read_texture(self.states[i], 4) for i in state_images(features)]
