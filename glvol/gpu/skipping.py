"""Empty-space skipping on the GPU: occupancy, its structures and their per-frame passes.

The CPU builders live in :mod:`glvol.skipping` (pure numpy); this resource
caches what they return and uploads it:

- brick ranges once per volume and reconstruction kernel, occupancy once per
  classification (TF table, mode, iso values);
- ``proxy``: the boundary faces of the occupied bricks, rasterized per frame
  into per-pixel crossings (``proxy.frag``, MIN blending);
- ``segments``: box faces rasterized into per-pixel linked lists
  (``segments.frag``), copied into integer textures for the ray caster;
- ``hierarchy``: the occupancy pyramid as a 3D image read in the ray loop.
"""

from __future__ import annotations

from typing import Any

import moderngl
import numpy as np

from .. import skipping, tile_lists
from ..constants import (
    BIG,
    HIERARCHY_BOUND_IMAGE_UNIT,
    HIERARCHY_IMAGE_UNIT,
    MAX_PYRAMID_LEVELS,
    PROXY_UNIT,
    SEGMENT_COUNTER_BUFFER,
    SEGMENT_END,
    SEGMENT_HEADS_BUFFER,
    SEGMENT_HEADS_UNIT,
    SEGMENT_NODES_BUFFER,
    SEGMENT_NODES_UNIT,
    SEGMENT_ROW,
    VALUE_LIST_LIMIT,
    VALUE_LIST_WIDTH,
    VALUE_LISTS_IMAGE_UNIT,
    VALUE_TILE,
)
from ..errors import GlvolError
from ..features import Features, brick_occupancy, sampled_ranges, value_skipping
from ..scene import Scene
from .base import Resource, collect_gl_objects, gl_pass, release_objects, set_uniforms, texture3d
from .programs import Programs
from .tables import TransferTable
from .uniforms import CameraUniforms

OCCUPANCIES_KEPT = 4  # classifications cached at once
FACE_FILES = {"proxy": ("faces.vert", "proxy.frag"), "segments": ("faces.vert", "segments.frag")}


class SkippingStructures(Resource):
    """Occupancy and the structures of every kind built so far (one set per renderer)."""

    def __init__(self, ctx: moderngl.Context, programs: Programs) -> None:
        super().__init__(ctx)
        self._programs = programs  # shared, not owned
        self.segment_capacity = 0  # list nodes the buffer holds (grows to fit; tests force it small)
        self.max_texture_size = int(ctx.info["GL_MAX_TEXTURE_SIZE"])  # rows of the lists' image
        self.clear()

    def clear(self) -> None:
        self.ranges_key: tuple | None = None
        self.ranges: skipping.BrickRanges | None = None
        self.occupancy_key: tuple | None = None
        self.occupancy: np.ndarray | None = None
        self.occupancy_version = 0
        self.occupancies: dict[tuple, tuple[np.ndarray, int]] = {}  # classification key -> (occupancy, version)
        self.versions = 0
        self.sampled_key: tuple | None = None  # "auto"'s lower bound (features.sampled_ranges)
        self.sampled: skipping.BrickRanges | None = None
        self.sampled_occupancy_of: tuple[tuple, np.ndarray] | None = None  # (classification key, occupancy)
        self.built: dict[str, int] = {}
        self.faces: dict[str, dict[str, Any]] = {}  # kind -> vbo, vao, count
        self.stats: dict[str, dict[str, Any]] = {}
        self.hierarchy_texture: moderngl.Texture3D | None = None
        self.hierarchy_uniforms: dict[str, Any] = {}
        self.bounds_texture: moderngl.Texture3D | None = None  # mip/minip: per-node value bounds
        self.bounds_key: tuple | None = None
        self.brick_bounds_texture: moderngl.Texture3D | None = None  # mip/minip by value: per-brick bounds
        self.brick_bounds_key: tuple | None = None
        self.brick_bounds: np.ndarray | None = None
        self.half_bounds_key: tuple | None = None  # the lists' half bricks (skipping.half_bounds)
        self.half_bounds: np.ndarray | None = None
        self.half_bounds_asked: tuple | None = None  # the key a first frame asked for (then without)
        self.brick_halves_key: tuple | None = None
        self.brick_halves: np.ndarray | None = None  # (2, bricks) uint32: tile_lists.half_offsets
        self.list_order: np.ndarray | None = None  # the bricks above -inf in decreasing order of bound
        self.brick_halves_version = 0  # counts their builds: the lists' key
        self.value_lists: moderngl.Texture | None = None  # the seeded march's per-tile lists (rgba32ui)
        self.value_lists_key: tuple | None = None
        self.targets: dict[str, tuple[tuple[int, int], dict[str, Any]]] = {}
        self.segment_nodes: moderngl.Buffer | None = None
        self.segment_nodes_texture: moderngl.Texture | None = None
        self.last: dict[str, Any] = {}

    def gl_objects(self) -> list[Any]:
        return collect_gl_objects([self.faces, self.hierarchy_texture, self.bounds_texture, self.brick_bounds_texture,
                                   self.value_lists, [t for _, t in self.targets.values()],
                                   self.segment_nodes, self.segment_nodes_texture])

    def release(self) -> None:
        release_objects(self.gl_objects())
        self.clear()

    # ------------------------------------------------------------ occupancy and structures

    def update_occupancy(self, scene: Scene, features: Features, tf: TransferTable,
                         read_box: tuple[tuple[int, int], ...] | None = None) -> np.ndarray:
        """Brick ranges (once per volume, kernel and ``read_box``) and occupancy (once per
        classification).  ``read_box``: a lazily read volume's voxels a sort-last region reads
        (skipping.reconstruction_ranges' ``box``)."""
        volume = scene.volume
        ranges_key = (volume, skipping.RANGE_KIND[features.filter], read_box)
        if ranges_key != self.ranges_key or self.ranges is None:
            self.ranges = skipping.reconstruction_ranges(volume, features.filter, box=read_box)
            self.ranges_key = ranges_key
            self.occupancy_key = None
            self.occupancies = {}
        key = self._classification_key(scene, features, tf)
        if key != self.occupancy_key:
            if key not in self.occupancies:  # kinds with and without skipping by value alternate in benchmarks
                if len(self.occupancies) >= OCCUPANCIES_KEPT:
                    del self.occupancies[next(iter(self.occupancies))]
                self.versions += 1
                self.occupancies[key] = (brick_occupancy(scene, features, self.ranges, tf.alpha), self.versions)
            self.occupancy, self.occupancy_version = self.occupancies[key]
            self.occupancy_key = key
        assert self.occupancy is not None
        return self.occupancy

    def sampled_occupancy(self, scene: Scene, features: Features, tf: TransferTable) -> np.ndarray:
        """features.brick_sampled_occupancy, cached per volume and classification: no pass
        over the volume (a few voxels per brick), so that "auto" can see dense data cheaply
        and estimate what skipping would save on a first frame."""
        sampled = self.sampled_ranges(scene)
        key = self._classification_key(scene, features, tf)
        if self.sampled_occupancy_of is None or self.sampled_occupancy_of[0] != key:
            self.sampled_occupancy_of = (key, brick_occupancy(scene, features, sampled, tf.alpha))
        return self.sampled_occupancy_of[1]

    def sampled_ranges(self, scene: Scene) -> skipping.BrickRanges:
        """features.sampled_ranges, cached per volume (also the seeded march's cost model's input)."""
        if self.sampled_key != (scene.volume,) or self.sampled is None:
            self.sampled = sampled_ranges(scene)
            self.sampled_key = (scene.volume,)
            self.sampled_occupancy_of = None
        return self.sampled

    def occupied_lower_bound(self, scene: Scene, features: Features, tf: TransferTable) -> float:
        """features.brick_occupied_lower_bound, cached (:meth:`sampled_occupancy`)."""
        return float(self.sampled_occupancy(scene, features, tf).mean())

    def has_ranges(self, scene: Scene, features: Features) -> bool:
        """Whether the brick ranges that ``features.filter`` needs for this volume are built."""
        return self.ranges is not None and \
            self.ranges_key == (scene.volume, skipping.RANGE_KIND[features.filter], None)

    @staticmethod
    def _classification_key(scene: Scene, features: Features, tf: TransferTable) -> tuple:
        if features.mode == "iso":
            return ("iso", tuple(iso.value for iso in scene.isos), scene.volume.storage)
        by_value = (features.mode, features.filter) if value_skipping(features) else None
        return (skipping.RULE_FOR_MODE.get(features.mode), tf.key, tf.tf_map, by_value)

    def update(self, scene: Scene, features: Features, tf: TransferTable,
               read_box: tuple[tuple[int, int], ...] | None = None) -> dict[str, Any]:
        """Occupancy and the structure of ``features.skipping`` up to date; returns statistics."""
        occupancy = self.update_occupancy(scene, features, tf, read_box)
        kind = features.skipping
        if self.built.get(kind) != self.occupancy_version:
            with gl_pass(f"skipping {kind}: upload"):
                self._build(kind, scene)
            self.built[kind] = self.occupancy_version
        self.last = {"bricks": int(occupancy.size), "occupied": int(occupancy.sum()), **self.stats.get(kind, {})}
        return self.last

    def _face_buffer(self, kind: str, vertices: np.ndarray) -> None:
        """(Re-)upload the face vertices of ``kind`` and make its vertex array."""
        entry = self.faces.setdefault(kind, {})
        old_vao = entry.pop("vao", None)
        if old_vao is not None:
            old_vao.release()
        entry["count"] = len(vertices)
        if len(vertices) == 0:
            return
        data = vertices.astype(np.float32).tobytes()
        vbo = entry.get("vbo")
        if vbo is not None and vbo.size >= len(data):
            vbo.write(data)
        else:
            if vbo is not None:
                vbo.release()
            vbo = entry["vbo"] = self.ctx.buffer(data)
        program = self._programs.graphics(*FACE_FILES[kind], Features()).program
        entry["vao"] = self.ctx.vertex_array(program, [(vbo, skipping.FACE_FORMAT, *skipping.FACE_ATTRIBUTES)])

    def _build(self, kind: str, scene: Scene) -> None:
        ranges, occupancy = self.ranges, self.occupancy
        spacing = scene.volume.spacing
        if kind == "proxy":
            faces = skipping.boundary_faces(occupancy, ranges, spacing)
            self._face_buffer("proxy", faces)
            self.stats["proxy"] = {"faces": len(faces) // 6}
        elif kind == "segments":
            boxes = skipping.occupancy_boxes(occupancy)
            self._face_buffer("segments", skipping.box_faces(boxes, ranges, spacing))
            self.stats["segments"] = {"boxes": len(boxes)}
        elif kind == "hierarchy":
            pyr = skipping.pyramid(occupancy)
            packed, offsets = pyr.packed()
            if pyr.levels > MAX_PYRAMID_LEVELS:
                raise GlvolError(f"skipping: {pyr.levels} pyramid levels exceed the shader's {MAX_PYRAMID_LEVELS}")
            z, y, x = packed.shape[:3]
            self.hierarchy_texture = texture3d(self.ctx, self.hierarchy_texture, (x, y, z), 2, packed, "f1",
                                               moderngl.NEAREST)
            grid = pyr.any[0].shape[::-1]
            self.hierarchy_uniforms = {
                "u_levels": pyr.levels,
                "u_level_offset": tuple(offsets) + (0,) * (MAX_PYRAMID_LEVELS - len(offsets)),
                "u_grid_size": tuple(int(g) for g in grid),
                "u_skip_budget": 4 * int(sum(grid)) + 4 * pyr.levels + 16,
            }
            self.stats["hierarchy"] = {"levels": pyr.levels}
        else:
            raise GlvolError(f"skipping: unknown kind {kind!r}")

    # ------------------------------------------------------------ per frame

    def _target(self, width: int, height: int, kind: str, live_fbo: moderngl.Framebuffer) -> dict[str, Any]:
        """The per-pixel target of the proxy or segment-list pass (one per kind, re-made on resize)."""
        cached = self.targets.get(kind)
        if cached is not None and cached[0] == (width, height):
            return cached[1]
        ctx = self.ctx
        # moderngl re-binds the framebuffer bound before it makes a new one:
        # bind the live render target so that no released one is re-bound.
        live_fbo.use()
        if kind == "proxy":
            tex = ctx.texture((width, height), 4, dtype="f4")
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        else:
            tex = ctx.texture((width, height), 1, dtype="f1")
        target: dict[str, Any] = {"tex": tex, "fbo": ctx.framebuffer(color_attachments=[tex])}
        if kind == "segments":
            target["heads"] = ctx.buffer(reserve=4 * width * height)
            target["heads_tex"] = ctx.texture((width, height), 1, dtype="u4")
            target["heads_tex"].filter = (moderngl.NEAREST, moderngl.NEAREST)
            target["heads_clear"] = np.full(width * height, SEGMENT_END, np.uint32).tobytes()
            target["counter"] = ctx.buffer(reserve=8)
        if cached is not None:
            release_objects(cached[1])
        self.targets[kind] = ((width, height), target)
        return target

    def frame(self, scene: Scene, features: Features, tf: TransferTable, camera: CameraUniforms,
              live_fbo: moderngl.Framebuffer, read_box: tuple[tuple[int, int], ...] | None = None
              ) -> dict[str, Any]:
        """Per frame: structures up to date, then the proxy or segment-list pass; returns the
        ray caster's skipping uniforms.  ``read_box``: :meth:`update_occupancy`'s."""
        self.update(scene, features, tf, read_box)
        kind = features.skipping
        volume = scene.volume
        by_value = value_skipping(features)
        if kind == "hierarchy" and not by_value:
            n = np.array(volume.size_xyz, dtype=np.float64)
            uniforms = {**self.hierarchy_uniforms, "u_brick_scale": tuple(n / skipping.BRICK),
                        "u_skip_epsilon": 1e-3 * min(volume.spacing), "u_occupancy": HIERARCHY_IMAGE_UNIT}
            if features.mode in skipping.VALUE_SIGN:
                self._update_bounds(features)
                uniforms["u_node_bound"] = HIERARCHY_BOUND_IMAGE_UNIT
            return uniforms
        if kind != "hierarchy":
            with gl_pass(f"skipping {kind} pass"):
                self._pass(scene, kind, camera, live_fbo)
        uniforms: dict[str, Any] = {}
        if by_value:
            floor = skipping.value_floor(self.ranges, features.mode, features.filter)
            uniforms["u_value_floor"] = floor if floor is not None else skipping.VALUE_SIGN[features.mode] * -np.inf
            self._update_brick_bounds(features)  # lib/skipping.glsl: value_march
            if features.value_lists:
                signed = -np.inf if floor is None else skipping.VALUE_SIGN[features.mode] * floor
                uniforms.update(self._update_value_lists(scene, features, camera, signed))
            n = np.array(volume.size_xyz, dtype=np.float64)
            uniforms.update({"u_brick_bound": HIERARCHY_BOUND_IMAGE_UNIT, "u_grid_size": self.ranges.counts_xyz,
                             "u_brick_scale": tuple(n / skipping.BRICK),
                             "u_skip_epsilon": 1e-3 * min(volume.spacing)})
        if kind == "hierarchy":
            return uniforms
        if kind == "proxy":
            return {**uniforms, "u_proxy": PROXY_UNIT,
                    "u_start_occupied": int(self._start_occupied(scene, camera))}
        return {**uniforms, "u_segment_heads": SEGMENT_HEADS_UNIT, "u_segment_nodes": SEGMENT_NODES_UNIT}

    def _start_occupied(self, scene: Scene, camera: CameraUniforms) -> bool:
        """Whether rays may start inside the occupied set where the proxy's order of crossings
        cannot tell (lib/skipping.glsl, u_start_occupied): the eye inside the box and in, or
        within the faces' growth of, an occupied brick; any orthographic camera inside the box
        (its rays start at different points: taken as inside, which only marches more)."""
        if not camera.back_faces:
            return False  # rays start on the box, where its grown entry faces come first
        if scene.camera.projection == "orthographic":
            return True
        planes = skipping.brick_planes(self.ranges.size_xyz, self.ranges.brick, scene.volume.spacing)
        reach = 2.0 * camera.face_margin + 1e-4 * float(max(scene.volume.extent))
        near = [np.flatnonzero((p[:-1] - reach <= e) & (e <= p[1:] + reach))
                for p, e in zip(planes, scene.camera.eye, strict=True)]
        return bool(self.occupancy[np.ix_(near[2], near[1], near[0])].any())

    def _pass(self, scene: Scene, kind: str, camera: CameraUniforms, live_fbo: moderngl.Framebuffer) -> None:
        width, height = scene.render.width, scene.render.height
        target = self._target(width, height, kind, live_fbo)
        compiled = self._programs.graphics(*FACE_FILES[kind], Features())
        set_uniforms(compiled, {**camera.ray, "u_view_projection": camera.view_projection,
                                "u_face_margin": camera.face_margin})
        ctx = self.ctx
        fbo = target["fbo"]
        fbo.use()
        fbo.viewport = (0, 0, width, height)
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        entry = self.faces.get(kind, {})
        vao = entry.get("vao")
        # The buffer may be larger than this structure (re-used in place): draw only its faces.
        count = entry.get("count", 0)
        if kind == "proxy":
            fbo.clear(BIG, BIG, BIG, BIG)
            if vao is not None:
                ctx.enable(moderngl.BLEND)
                ctx.blend_func = moderngl.ONE, moderngl.ONE
                ctx.blend_equation = moderngl.MIN
                vao.render(moderngl.TRIANGLES, vertices=count)
                ctx.blend_equation = moderngl.FUNC_ADD
                ctx.disable(moderngl.BLEND)
            return
        # segments: per-pixel linked lists; grow the node buffer until it fits
        ctx.disable(moderngl.BLEND)
        row = int(SEGMENT_ROW)
        if self.segment_capacity == 0:
            self.segment_capacity = max(row, 4 * width * height)
        used = 0
        while True:
            capacity = -(-self.segment_capacity // row) * row
            if self.segment_nodes is None or self.segment_nodes.size < 16 * capacity:
                release_objects([self.segment_nodes, self.segment_nodes_texture])
                self.segment_nodes = ctx.buffer(reserve=16 * capacity)
                self.segment_nodes_texture = ctx.texture((row, capacity // row), 4, dtype="u4")
                self.segment_nodes_texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
            target["heads"].write(target["heads_clear"])
            target["counter"].write(np.array([0, capacity], np.uint32).tobytes())
            if vao is None:
                break
            target["heads"].bind_to_storage_buffer(SEGMENT_HEADS_BUFFER)
            self.segment_nodes.bind_to_storage_buffer(SEGMENT_NODES_BUFFER)
            target["counter"].bind_to_storage_buffer(SEGMENT_COUNTER_BUFFER)
            vao.render(moderngl.TRIANGLES, vertices=count)
            ctx.memory_barrier()
            used = int(np.frombuffer(target["counter"].read(4), np.uint32)[0])
            if used <= capacity:
                break
            self.segment_capacity = 1 << (used - 1).bit_length()
        self.last["segment_nodes"] = used
        # The ray caster reads the lists as textures (lib/segments.glsl says why).
        target["heads_tex"].write(target["heads"])
        if used:
            self.segment_nodes_texture.write(self.segment_nodes, viewport=(0, 0, row, -(-used // row)))

    def _update_bounds(self, features: Features) -> None:
        """The pyramid's value bounds (skipping.value_pyramid), once per brick ranges, mode and tie rule."""
        exact_ties = features.filter in skipping.EXACT_TIE_FILTERS
        key = (self.ranges_key, features.mode, exact_ties)
        if key != self.bounds_key or self.bounds_texture is None:
            bounds = skipping.value_pyramid(self.ranges, features.mode, exact_ties=exact_ties)
            z, y, x = bounds.shape[:3]
            self.bounds_texture = texture3d(self.ctx, self.bounds_texture, (x, y, z), 2, bounds, "f4",
                                            moderngl.NEAREST)
            self.bounds_key = key

    def _update_brick_bounds(self, features: Features) -> None:
        """The seeded march's per-brick bounds (skipping.value_brick_bounds), once per
        classification, mode and tie rule."""
        exact_ties = features.filter in skipping.EXACT_TIE_FILTERS
        key = (self.occupancy_version, features.mode, exact_ties)
        if key != self.brick_bounds_key or self.brick_bounds_texture is None:
            bounds = skipping.value_brick_bounds(self.ranges, self.occupancy, features.mode, exact_ties)
            self.brick_bounds = bounds
            z, y, x = bounds.shape
            self.brick_bounds_texture = texture3d(self.ctx, self.brick_bounds_texture, (x, y, z), 1, bounds, "f4",
                                                  moderngl.NEAREST)
            self.brick_bounds_key = key

    def _half_bounds(self, scene: Scene, features: Features) -> np.ndarray | None:
        """skipping.half_bounds for this volume, kernel and mode (6 floats a brick, kept, so a TF
        edit reads no voxel), or None: on the first frame that asks for them, as the brick ranges
        themselves come from a volume's second frame on where a first frame would not earn them
        (glvol.first_frame), since they are one more pass over the volume; and for a lazily read
        volume or a sort-last region's box, where that pass would read the store again."""
        from ..stores import LazyVolume

        assert self.ranges_key is not None
        if isinstance(scene.volume, LazyVolume) or self.ranges_key[2] is not None:
            return None
        exact_ties = features.filter in skipping.EXACT_TIE_FILTERS
        key = (self.ranges_key, features.mode, exact_ties)
        if key == self.half_bounds_key:
            return self.half_bounds
        if key != self.half_bounds_asked:
            self.half_bounds_asked = key
            return None
        self.half_bounds = None  # before the pass: one set at a time
        half_ranges = skipping.reconstruction_ranges(scene.volume, features.filter, brick=skipping.BRICK // 2)
        self.half_bounds = skipping.half_bounds(half_ranges, features.mode, exact_ties)
        self.half_bounds_key = key
        return self.half_bounds

    def _update_brick_halves(self, scene: Scene, features: Features, floor: float) -> None:
        """The lists' half bounds of every brick (skipping.value_half_bounds, as
        tile_lists.half_offsets) and the bricks in decreasing order of bound, once per brick
        bounds and :meth:`_half_bounds`; without those, each half is its brick (nothing is cut).
        ``floor``: the running extreme's signed floor (tile_lists.half_offsets)."""
        halves = self._half_bounds(scene, features)
        assert self.brick_bounds is not None
        key = (self.brick_bounds_key, self.ranges_key, halves is not None, floor)
        if key == self.brick_halves_key and self.brick_halves is not None:
            return
        self.list_order = tile_lists.bricks_by_bound(self.brick_bounds)
        self.brick_halves = tile_lists.half_offsets(skipping.value_half_bounds(self.brick_bounds, halves),
                                                    self.brick_bounds, floor)
        self.brick_halves_key = key
        self.brick_halves_version += 1

    def _update_value_lists(self, scene: Scene, features: Features, camera: CameraUniforms,
                            floor: float) -> dict[str, Any]:
        """The seeded march's per-tile brick lists (tile_lists.tile_lists) for this camera
        and image size, rebuilt when they or the bounds change; returns their uniforms.
        ``floor``: the running extreme's signed floor (-inf: none)."""
        width, height = scene.render.width, scene.render.height
        volume = scene.volume
        self._update_brick_halves(scene, features, floor)
        key = (self.brick_halves_version, tuple(sorted(camera.ray.items())), width, height, VALUE_LIST_LIMIT)
        tiles_x = -(-width // VALUE_TILE)
        if key != self.value_lists_key or self.value_lists is None:
            assert self.brick_halves is not None and self.brick_bounds is not None
            texels = tile_lists.tile_lists(self.brick_bounds, camera.ray, volume.size_xyz, volume.extent,
                                           width, height, self.list_order, limit=VALUE_LIST_LIMIT,
                                           halves=self.brick_halves)
            rows = -(-len(texels) // VALUE_LIST_WIDTH)
            if rows > self.max_texture_size:
                raise GlvolError(f"skipping: the seeded march's lists take {len(texels):,} texels, more than "
                                 f"{VALUE_LIST_WIDTH} x GL_MAX_TEXTURE_SIZE = {self.max_texture_size}")
            if self.value_lists is None or self.value_lists.height < rows:
                if self.value_lists is not None:
                    self.value_lists.release()
                self.value_lists = self.ctx.texture((VALUE_LIST_WIDTH, max(rows, 16)), 4, dtype="u4")
            padded = np.zeros((rows * VALUE_LIST_WIDTH, 4), np.uint32)
            padded[:len(texels)] = texels
            self.value_lists.write(padded, viewport=(0, 0, VALUE_LIST_WIDTH, rows))
            self.value_lists_key = key
            self.stats["value_lists"] = {"entries": len(texels) - tiles_x * -(-height // VALUE_TILE)}
        return {"u_tiles_x": tiles_x, "u_value_lists": VALUE_LISTS_IMAGE_UNIT}

    def bind(self, features: Features) -> None:
        kind = features.skipping
        target = self.targets[kind][1] if kind in self.targets else {}
        if value_skipping(features):
            self.brick_bounds_texture.bind_to_image(HIERARCHY_BOUND_IMAGE_UNIT, read=True, write=False)
            if features.value_lists:
                self.value_lists.bind_to_image(VALUE_LISTS_IMAGE_UNIT, read=True, write=False)
        if kind == "proxy":
            target["tex"].use(PROXY_UNIT)
        elif kind == "hierarchy" and not value_skipping(features):
            self.hierarchy_texture.bind_to_image(HIERARCHY_IMAGE_UNIT, read=True, write=False)
            if features.mode in skipping.VALUE_SIGN:
                self.bounds_texture.bind_to_image(HIERARCHY_BOUND_IMAGE_UNIT, read=True, write=False)
        elif kind == "segments":
            target["heads_tex"].use(SEGMENT_HEADS_UNIT)
            self.segment_nodes_texture.use(SEGMENT_NODES_UNIT)
