"""``glvol bench atlas``: design (b) of docs/bricks.md measured against (a) and the single texture.

Design (b) is a benchmark prototype here, not a production path:
glsl/bench/brick_atlas.frag runs raycast.frag's single pass (dvr, mip,
minip) over a brick pool, :class:`BrickAtlas`: the bricks of
:class:`glvol.bricks.BrickGrid` (``slot - 2`` core voxels and a one-voxel
apron, a slot of ``slot`` texels a side) that the TF leaves non-empty, in one
3-D atlas texture, and a page table (one RGBA16UI texel per brick: the
slot's first atlas texel, and whether it is resident).  The sample grid,
opacity correction and early termination are the single pass's; a sample
in an empty brick is not taken (the ray jumps over the brick).

For each volume, mode and slot size, interleaved in one run (best of N):

- ``single``: the single texture, the scene's own skipping (``auto``), and
  ``skipping none`` where that is another kind;
- ``(a) bricked``: ``[render] brick_size = slot - 2`` (one draw per brick,
  the ray state in images between draws; all bricks resident);
- ``(b) atlas, identity``: every brick resident in grid order, its slot
  found by arithmetic (no page table; only where no brick is empty): what
  (b) costs without its indirection;
- ``(b) atlas, per sample``: one page-table read per sample;
- ``(b) atlas, per brick``: a page-table read only when the sample's brick
  changes along the ray;
- ``(b) atlas, per run``: the whole pieces brick by brick, a page-table read
  and the run of pieces in the brick, then the single pass's loop stepping
  through the slot's coordinates;
- and, at the middle slot size, ``linear-exact`` (8 texel fetches, float32
  weights): the single texture and the atlas per sample.

Columns: ``ms_per_frame`` wall time and ``cpu_ms_per_frame`` this process's
CPU time (llvmpipe's threads included; the minimum over the rounds of
each); ``vs_single`` the CPU time over the single texture's of the same
round, minus 1; ``max_diff``, the largest per-channel difference from the
single texture (premultiplied RGBA); ``samples_per_ray`` and
``page_reads_per_ray`` (means over the rays that meet the box, from the
steps output); ``fragments`` shaded per frame (an occlusion query; (a): the
brick draws' fragments, each loading its state and, where it marched,
storing it; the resolve pass's are not counted); ``state_bytes``, (a)'s
upper bound of the state traffic (fragments x images x 16 bytes, loaded
and stored); ``extra_ns`` per ``unit`` (CPU time): (b), the time over
``identity`` per page-table read; (a), the time over ``single`` per brick
fragment; ``gpu_mib``: texture bytes resident; ``build_ms``: making the
atlas (ranges, packing, upload) or (a)'s first frame; ``load``: the
machine's 1-minute load average after the round.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Any

import moderngl
import numpy as np

from .. import synthetic
from ..bricks import APRON, BrickGrid, brick_value_ranges
from ..errors import UnsupportedError
from ..features import Features, brick_occupancy
from ..gpu.base import CompiledProgram, compile_program, set_uniforms
from ..gpu.bricks import state_images
from ..gpu.uniforms import camera_uniforms
from ..renderer import Renderer
from ..scene import Camera, RenderSettings, Scene
from ..shaders import Source, assemble
from ..skipping import BrickRanges
from ..transfer import TransferFunction
from ..volume import Volume, _texels
from .common import format_table, write_csv

ATLAS_FILES = ("raycast.vert", "bench/brick_atlas.frag")
# Texture units of the atlas and the page table (free while the atlas program draws).
ATLAS_UNIT = 6
PAGE_UNIT = 7
# How the atlas program finds a slot: ATLAS_PAGES in glsl/bench/brick_atlas.frag.
PAGES = {"identity": 0, "per sample": 1, "per brick": 2, "per run": 3}
SLOT_SIZES = (32, 64, 128)
QUICK_SLOT_SIZES = (8, 16)
MODES = ("dvr", "mip", "minip")
FILTERS = ("linear", "linear-exact")
# (a) with every brick resident: the price of bricking, not of streaming.
BRICKED_BUDGET = "4GiB"
# Page-table entries are 16-bit atlas texel offsets.
MAX_PAGE_OFFSET = 65535

DENSE_TF = TransferFunction(((0.0, 0, 0, 0, 0.0), (0.3, 0.2, 0.5, 1.0, 0.02), (0.7, 1.0, 0.6, 0.2, 0.2),
                             (1.0, 1, 1, 1, 0.6)))  # glvol bench bricks' TF
SPARSE_TF = TransferFunction(((0.0, 0, 0, 0, 0), (0.2, 0.2, 0.5, 1.0, 0.0), (0.45, 1.0, 0.6, 0.2, 0.4),
                              (1.0, 1, 1, 1, 0.9)))  # glvol bench ess' sparse TF


def check_atlas_supported(features: Features) -> None:
    """One line for what the prototype does not do (glsl/bench/brick_atlas.frag's #error)."""
    if features.mode not in MODES:
        raise UnsupportedError(f"brick atlas: [render] mode = {features.mode!r}; the prototype has "
                               f"{', '.join(MODES)}")
    if features.filter not in FILTERS:
        raise UnsupportedError(f"brick atlas: [render] filter = {features.filter!r}; the prototype has "
                               f"{', '.join(FILTERS)}")
    missing = [name for name in ("preintegrated", "shading", "transfer_2d", "mesh", "depth_output", "aov_normal",
                                 "aov_error", "shadows", "occlusion", "uber") if getattr(features, name)]
    if features.volume_count:
        missing.append("[[volume]] layers")
    if missing:
        raise UnsupportedError(f"brick atlas: the prototype has no {', '.join(missing)}")


def atlas_features(renderer: Renderer, scene: Scene) -> Features:
    """The single pass's features for ``scene``, without a skipping structure (the page table skips)."""
    features = dataclasses.replace(renderer.features_for(scene), skipping="none")
    check_atlas_supported(features)
    return features


def _slot_layout(count: int, slot: tuple[int, int, int], max_size: int) -> tuple[int, int, int]:
    """Slots per atlas axis (x, y, z) for ``count`` bricks: near a cube, each axis within ``max_size``."""
    limit = [max_size // s for s in slot]
    if min(limit) < 1:
        raise UnsupportedError(f"brick atlas: a slot of {slot} texels exceeds the texture limit {max_size}")
    sx = min(limit[0], max(1, int(np.ceil(count ** (1 / 3)))))
    sy = min(limit[1], max(1, int(np.ceil(np.sqrt(count / sx)))))
    sz = -(-count // (sx * sy))
    if sz > limit[2]:
        raise UnsupportedError(f"brick atlas: {count} slots of {slot} texels do not fit one texture of "
                               f"{max_size} texels a side")
    return sx, sy, sz


class BrickAtlas:
    """The brick pool of one volume: the atlas texture and the page table (owned; :meth:`release`).

    ``occupied`` (nbz, nby, nbx): the bricks to store.  All of them: the
    slots are the brick grid itself (``identity``: slot origin = brick x
    slot size).  Otherwise the occupied ones are packed in z-y-x order.
    """

    def __init__(self, ctx: moderngl.Context, volume: Volume, grid: BrickGrid, occupied: np.ndarray,
                 max_texture_size: int) -> None:
        self.ctx = ctx
        self.grid = grid
        self.slot = grid.texture
        self.identity = bool(occupied.all())
        self.resident = int(occupied.sum())
        layout = grid.count if self.identity else _slot_layout(max(self.resident, 1), self.slot, max_texture_size)
        size = tuple(n * s for n, s in zip(layout, self.slot, strict=True))
        if max(size) > max_texture_size:  # the identity layout of a grid too big for one texture
            raise UnsupportedError(f"brick atlas: an atlas of {size} texels exceeds the texture limit "
                                   f"{max_texture_size}")
        if max(size) > MAX_PAGE_OFFSET + 1:
            raise UnsupportedError(f"brick atlas: atlas offsets up to {max(size)} do not fit the 16-bit page table")
        self.size = size
        dtype = volume.storage.moderngl_dtype
        self.texel_bytes = {"f1": 1, "nu2": 2, "f4": 4}[dtype]
        self.atlas = None
        self.page_table = None
        try:
            self.atlas = ctx.texture3d(size, 1, None, dtype=dtype, alignment=1)
            self.atlas.repeat_x = self.atlas.repeat_y = self.atlas.repeat_z = False
            self.atlas.filter = (moderngl.LINEAR, moderngl.LINEAR)
            nbx, nby, nbz = grid.count
            pages = np.zeros((nbz, nby, nbx, 4), np.uint16)
            k = 0
            for index in grid.indices():
                bx, by, bz = index
                if not occupied[bz, by, bx]:
                    continue
                if self.identity:
                    position = index
                else:
                    position = (k % layout[0], (k // layout[0]) % layout[1], k // (layout[0] * layout[1]))
                origin = tuple(p * s for p, s in zip(position, self.slot, strict=True))
                self.atlas.write(grid.texels(volume.data, index, _texels), viewport=(*origin, *self.slot),
                                 alignment=1)
                pages[bz, by, bx] = (*origin, 1)
                k += 1
            self.page_table = ctx.texture3d(grid.count, 4, pages.tobytes(), dtype="u2", alignment=1)
            self.page_table.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self.page_table.repeat_x = self.page_table.repeat_y = self.page_table.repeat_z = False
        except BaseException:
            self.release()
            raise

    @property
    def nbytes(self) -> int:
        """Texture bytes of the atlas and the page table."""
        ax, ay, az = self.size
        nbx, nby, nbz = self.grid.count
        return ax * ay * az * self.texel_bytes + nbx * nby * nbz * 8

    def uniforms(self) -> dict[str, Any]:
        return {"u_atlas": ATLAS_UNIT, "u_page_table": PAGE_UNIT,
                "u_atlas_inv_size": tuple(1.0 / n for n in self.size), "u_atlas_count": self.grid.count,
                "u_atlas_brick": float(self.grid.brick),
                "u_atlas_inv_brick": 1.0 / self.grid.brick, "u_atlas_apron": float(self.grid.apron),
                "u_atlas_slot": tuple(float(s) for s in self.slot)}

    def bind(self) -> None:
        self.atlas.use(ATLAS_UNIT)
        self.page_table.use(PAGE_UNIT)

    def release(self) -> None:
        for obj in (self.atlas, self.page_table):
            if obj is not None:
                obj.release()
        self.atlas = self.page_table = None


class AtlasRenderer:
    """Design (b) for one scene and slot size, drawn with a :class:`~glvol.renderer.Renderer`'s
    passes (its TF table, render target, box buffers and the single pass's uniforms); owns the
    atlas and its programs (:meth:`release`)."""

    def __init__(self, renderer: Renderer, scene: Scene, slot: int) -> None:
        self.renderer = renderer
        self.scene = scene
        self.programs: dict[tuple[int, bool], CompiledProgram] = {}
        with renderer.current() as ctx:
            self.features = atlas_features(renderer, scene)
            renderer.transfer.update(scene, self.features)
            volume = scene.volume
            grid = BrickGrid(volume.size_xyz, slot - 2 * APRON, APRON)
            lo, hi = brick_value_ranges(volume.data, grid, volume.storage.scale, volume.storage.offset)
            ranges = BrickRanges(lo=lo, hi=hi, brick=grid.brick, size_xyz=grid.size_xyz)
            occupied = brick_occupancy(scene, self.features, ranges, renderer.transfer.alpha)
            self.atlas = BrickAtlas(ctx, volume, grid, occupied, renderer.max_3d_texture_size)

    def program(self, pages: str, count: str = "") -> CompiledProgram:
        """The atlas program finding slots by ``pages`` (:data:`PAGES`); ``count``: "" (no
        output but colour), "samples" or "pages" (the steps output counts page-table reads)."""
        key = (PAGES[pages], count)
        if key not in self.programs:
            features = dataclasses.replace(self.features, aov_steps=True) if count else self.features
            vertex = assemble(ATLAS_FILES[0], features)
            fragment = assemble(ATLAS_FILES[1], features)
            first, rest = fragment.text.split("\n", 1)  # the defines go right after #version
            defines = f"#define ATLAS_PAGES {PAGES[pages]}\n#define ATLAS_COUNT_PAGES {int(count == 'pages')}\n"
            sources = {"vertex": vertex, "fragment": Source(f"{first}\n{defines}{rest}", fragment.files)}
            self.programs[key] = compile_program(self.renderer.ctx, sources, features, " + ".join(ATLAS_FILES))
        return self.programs[key]

    def render(self, pages: str, count: str = "") -> tuple[np.ndarray, np.ndarray | None]:
        """The image (H, W, 4) premultiplied RGBA, row 0 at the top, and with ``count`` the
        steps output: samples or page-table reads per pixel (:meth:`program`)."""
        if pages == "identity" and not self.atlas.identity:
            raise UnsupportedError("brick atlas: the identity layout needs every brick resident")
        renderer, scene = self.renderer, self.scene
        settings = scene.render
        with renderer.current() as ctx:
            compiled = self.program(pages, count)
            features = compiled.features
            tf_map = renderer.transfer.update(scene, features)
            renderer.target.update(settings.width, settings.height, features)
            camera = camera_uniforms(scene)
            uniforms = renderer._uniforms(scene, features, camera, tf_map)
            if features.jitter:
                uniforms["u_jitter_pass"] = 0
            uniforms.update(self.atlas.uniforms())
            renderer.transfer.bind()
            self.atlas.bind()
            vao = renderer.raycast.vertex_array(compiled)
            set_uniforms(compiled, uniforms)
            renderer.target.clear_outputs(settings.background)
            ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
            ctx.enable(moderngl.CULL_FACE)
            ctx.front_face = "ccw"
            ctx.cull_face = "front" if camera.back_faces else "back"
            vao.render(moderngl.TRIANGLES)
            ctx.disable(moderngl.CULL_FACE)
            color = renderer.target.read("color")
            counts = renderer.target.read("steps")[..., 0] if features.aov_steps else None
            return color, counts

    def release(self) -> None:
        with self.renderer.current():
            for compiled in self.programs.values():
                self.renderer.raycast.forget(compiled)
                compiled.release()
            self.programs = {}
            self.atlas.release()


# ---------------------------------------------------------------------- the benchmark

def _scene(volume: Volume, tf: TransferFunction, mode: str, image: int) -> Scene:
    n = max(volume.extent)
    camera = Camera(eye=(0.8 * n, 0.6 * n, 2.0 * n), target=(0, 0, 0), fov=35.0)  # glvol bench bricks' view
    return Scene(volume=volume, transfer=tf, camera=camera,
                 render=RenderSettings(mode=mode, width=image, height=image, step=1.0))


def _time_interleaved(renders: dict[str, Any], ctx: moderngl.Context, repeats: int) -> dict[str, tuple[float, float]]:
    """Best (wall ms, CPU ms) of each render over ``repeats`` interleaved rounds after one warm-up
    round (:func:`glvol.bench.common.time_interleaved`, with this process's CPU time too:
    llvmpipe's threads included, less sensitive than wall time to other processes' load)."""
    for render in renders.values():
        render()
    ctx.finish()
    best = {name: (float("inf"), float("inf")) for name in renders}
    for _ in range(repeats):
        for name, render in renders.items():
            wall, cpu = time.perf_counter(), time.process_time()
            render()
            ctx.finish()
            wall, cpu = (time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3
            best[name] = (min(best[name][0], wall), min(best[name][1], cpu))
    return best


def _fragments(query: Any, ctx: moderngl.Context, render: Any) -> int:
    """Fragments that ``render()`` shades: ``query`` (samples passed) over all its draws.
    (moderngl 5 has no release for a query: one per run, freed with the renderer's context.)"""
    with query:
        render()
    ctx.finish()
    return int(query.samples)


def _cases(quick: bool) -> list[tuple[str, Volume, TransferFunction, int, tuple[str, ...]]]:
    """(name, volume, TF, image edge, modes); ``quick`` (the test suite's): 48^3, one mode each."""
    if quick:
        return [("dense blobs 48^3", Volume(synthetic.blobs(48), name="blobs"), DENSE_TF, 48, ("dvr",)),
                ("sparse scattered 48^3", Volume(synthetic.scattered(48, count=20, radius=2.0), name="scattered"),
                 SPARSE_TF, 48, ("mip",))]
    return [("dense blobs 512^3", Volume(synthetic.blobs(512), name="blobs"), DENSE_TF, 256, ("dvr", "mip")),
            ("sparse scattered 256^3", Volume(synthetic.scattered(256), name="scattered"), SPARSE_TF, 256,
             ("dvr", "mip"))]


def _case_rows(renderer: Renderer, name: str, volume: Volume, tf: TransferFunction, mode: str, image: int,
               slots: tuple[int, ...], repeats: int, query: Any, exact_slot: int) -> list[dict[str, Any]]:
    ctx = renderer.ctx
    scene = _scene(volume, tf, mode, image)
    single = renderer.render(scene)
    single_kind = renderer.last_features.skipping
    plain = scene.with_render(skipping="none")
    plain_out = renderer.render_outputs(plain, aov=("steps",))
    rays = max(int((plain_out.steps > 0).sum()), 1)  # pixels whose ray meets the box (and the volume's samples)
    single_samples = float(renderer.render_outputs(scene, aov=("steps",)).steps.sum())
    single_fragments = _fragments(query, ctx, lambda: renderer.render(scene))
    volume_mib = volume.data.nbytes / 2**20
    rows: list[dict[str, Any]] = []

    def row(design: str, slot: Any, best: dict[str, tuple[float, float]], key: str, single_key: str = "single",
            **values: Any) -> None:
        wall, cpu = best[key]
        base = {"case": name, "mode": mode, "filter": "linear", "design": design, "slot": slot, "bricks": "",
                "resident": "", "draws": 1, "ms_per_frame": wall, "cpu_ms_per_frame": cpu,
                "vs_single": cpu / best[single_key][1] - 1.0, "max_diff": "", "samples_per_ray": "",
                "page_reads_per_ray": "", "fragments": "", "state_bytes": "", "extra_ns": "", "unit": "",
                "gpu_mib": "", "build_ms": "", "load": os.getloadavg()[0]}
        base.update(values)
        rows.append(base)

    def extra_ns(best: dict[str, tuple[float, float]], key: str, over: str, units: float) -> float:
        return (best[key][1] - best[over][1]) * 1e6 / max(units, 1.0)  # CPU ms -> ns per unit

    for slot in slots:
        core = slot - 2 * APRON
        bricked = scene.with_render(brick_size=core, memory_budget=BRICKED_BUDGET)
        start = time.perf_counter()
        image_a = renderer.render(bricked)
        renderer.finish()
        first_a = (time.perf_counter() - start) * 1e3
        stats = dict(renderer.last_bricks)
        features_a = renderer.last_features
        # the resolve pass' fragments (one per pixel) are not brick draws'
        fragments_a = _fragments(query, ctx, lambda s=bricked: renderer.render(s)) - image * image
        start = time.perf_counter()
        atlas = AtlasRenderer(renderer, scene, slot)
        build_b = (time.perf_counter() - start) * 1e3
        try:
            variants = (["identity"] if atlas.atlas.identity else []) + ["per sample", "per brick", "per run"]
            checks = {}
            for pages in variants:
                color, samples = atlas.render(pages, "samples")
                _, reads = atlas.render(pages, "pages")
                fragments = _fragments(query, ctx, lambda p=pages, a=atlas: a.render(p))
                checks[pages] = (float(np.abs(color - single).max()), float(samples.sum()), float(reads.sum()),
                                 fragments)
            renders: dict[str, Any] = {"single": lambda: renderer.render(scene)}
            if single_kind != "none":
                renders["single, skipping none"] = lambda: renderer.render(plain)
            renders["(a)"] = lambda s=bricked: renderer.render(s)
            for pages in variants:
                renders[pages] = lambda p=pages, a=atlas: a.render(p)
            best = _time_interleaved(renders, ctx, repeats)
            print(f"  {name} {mode} slot {slot}: " + ", ".join(f"{k} {v[1]:.0f}" for k, v in best.items())
                  + " CPU ms", flush=True)
        finally:
            atlas.release()
        row(f"single (skipping {single_kind})", "", best, "single", max_diff=0.0,
            samples_per_ray=single_samples / rays, fragments=single_fragments, gpu_mib=volume_mib)
        if "single, skipping none" in best:
            row("single (skipping none)", "", best, "single, skipping none",
                max_diff=float(np.abs(plain_out.color - single).max()),
                samples_per_ray=float(plain_out.steps.sum()) / rays, gpu_mib=volume_mib)
        row("(a) bricked", slot, best, "(a)", bricks=stats["bricks"], resident=stats["resident"],
            draws=stats["drawn"], max_diff=float(np.abs(image_a - single).max()), fragments=fragments_a,
            state_bytes=fragments_a * len(state_images(features_a)) * 16 * 2,
            extra_ns=extra_ns(best, "(a)", "single", fragments_a), unit="brick fragment over single",
            gpu_mib=stats["resident_bytes"] / 2**20, build_ms=first_a)
        for pages in variants:
            diff, samples, reads, fragments = checks[pages]
            values: dict[str, Any] = {}
            if pages != "identity" and "identity" in best:
                values = {"extra_ns": extra_ns(best, pages, "identity", reads), "unit": "page read over identity"}
            row(f"(b) atlas, {pages}", slot, best, pages, bricks=atlas.atlas.grid.total,
                resident=atlas.atlas.resident, max_diff=diff, samples_per_ray=samples / rays,
                page_reads_per_ray=reads / rays, fragments=fragments, gpu_mib=atlas.atlas.nbytes / 2**20,
                build_ms=build_b, **values)

    # linear-exact (8 texel fetches, float32 weights): the atlas' addressing is then integer
    exact = scene.with_render(filter="linear-exact")
    single_exact = renderer.render(exact)
    atlas = AtlasRenderer(renderer, exact, exact_slot)
    try:
        diff = float(np.abs(atlas.render("per sample")[0] - single_exact).max())
        best = _time_interleaved({"single": lambda: renderer.render(exact),
                                  "per sample": lambda: atlas.render("per sample")}, ctx, repeats)
    finally:
        atlas.release()
    row(f"single (skipping {renderer.last_features.skipping})", "", best, "single", filter="linear-exact",
        max_diff=0.0, gpu_mib=volume_mib)
    row("(b) atlas, per sample", exact_slot, best, "per sample", filter="linear-exact", max_diff=diff,
        bricks=atlas.atlas.grid.total, resident=atlas.atlas.resident, gpu_mib=atlas.atlas.nbytes / 2**20)
    return rows


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict[str, Any]]:
    slots = QUICK_SLOT_SIZES if quick else SLOT_SIZES
    repeats = 1 if quick else 3
    rows: list[dict[str, Any]] = []
    load_before = os.getloadavg()
    with Renderer(backend) as renderer:
        device = renderer.ctx.info["GL_RENDERER"]
        with renderer.current():
            query = renderer.ctx.query(samples=True)
            for name, volume, tf, image, modes in _cases(quick):
                for mode in modes:
                    rows += _case_rows(renderer, name, volume, tf, mode, image, slots, repeats, query,
                                       exact_slot=slots[len(slots) // 2])
    load_after = os.getloadavg()
    print(f"glvol bench atlas: design (a) one draw per brick vs (b) one pass over a brick atlas; "
          f"best of {repeats} interleaved rounds (vs_single and extra_ns from CPU time); {device}")
    print(format_table(rows))
    print(f"load average (1, 5, 15 min): before {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f}, "
          f"after {load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f}")
    write_csv(out / "atlas.csv", rows)
    return rows
