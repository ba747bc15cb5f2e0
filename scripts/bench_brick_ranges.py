"""How to build the brick ranges before a first frame: the options of issue 21, measured.

    python scripts/bench_brick_ranges.py [--sizes 256,512] [--out docs/first_ranges_llvmpipe.csv]

On the dense bench field (glvol.bench.first.bench_data), per size and dtype, best of 3
(wall and process CPU seconds):

- ``numpy``: ``skipping.brick_ranges``, one pass, one thread (what glvol does);
- ``numpy, 2 threads``: the same per-layer work split between two threads (numpy
  releases the GIL in its reductions);
- ``upload`` and ``upload + ranges fused``: ``Volume.write_texture``'s slab loop alone,
  and with each slab's brick layers reduced right after it is written (the data read
  once, while in cache), against ``upload`` + ``numpy``;
- ``compute pass, z only``: a GL compute shader reducing each brick layer's slices of
  the uploaded texture along z (one invocation per column): only the first of the
  three reductions, a lower bound of what a compute pass would cost.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

import glvol
from glvol import skipping
from glvol.bench.common import write_csv
from glvol.bench.first import bench_data
from glvol.context import create_context

BRICK, APRON = skipping.BRICK, 1
COMPUTE_Z = """
#version 430
layout(local_size_x = 64) in;
uniform sampler3D u_volume;
layout(r32f, binding = 0) writeonly uniform image3D u_lo;
layout(r32f, binding = 1) writeonly uniform image3D u_hi;
uniform int u_nz;
void main() {
    ivec3 id = ivec3(gl_GlobalInvocationID);  // x, y, brick layer
    float lo = 3.0e38, hi = -3.0e38;
    for (int z = max(id.z * 8 - 1, 0); z < min(id.z * 8 + 9, u_nz); ++z) {
        float v = texelFetch(u_volume, ivec3(id.xy, z), 0).r;
        lo = min(lo, v);
        hi = max(hi, v);
    }
    imageStore(u_lo, id, vec4(lo));
    imageStore(u_hi, id, vec4(hi));
}
"""


def layer_ranges(texels: np.ndarray, layers: range, lo: np.ndarray, hi: np.ndarray) -> None:
    """skipping._slab_ranges' loop body for some brick layers (z, then y; x in :func:`finish`)."""
    nz, ny, nx = texels.shape
    plane_lo, plane_hi = np.empty((ny, nx), texels.dtype), np.empty((ny, nx), texels.dtype)
    rows = max(1, skipping.RANGES_CHUNK_BYTES // (texels.itemsize * nx * (BRICK + 2 * APRON)))
    for bz in layers:
        slab = texels[max(0, bz * BRICK - APRON) : min(nz, (bz + 1) * BRICK + APRON)]
        for y0 in range(0, ny, rows):
            np.minimum.reduce(slab[:, y0 : y0 + rows], axis=0, out=plane_lo[y0 : y0 + rows])
            np.maximum.reduce(slab[:, y0 : y0 + rows], axis=0, out=plane_hi[y0 : y0 + rows])
        lo[bz] = skipping._reduce_axis(plane_lo, 0, BRICK, np.minimum, APRON)
        hi[bz] = skipping._reduce_axis(plane_hi, 0, BRICK, np.maximum, APRON)


def finish(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The x reduction and the conversion brick_ranges ends with, for the options that split its loop."""
    return (skipping._reduce_axis(lo, 2, BRICK, np.minimum, APRON).astype(np.float64),
            skipping._reduce_axis(hi, 2, BRICK, np.maximum, APRON).astype(np.float64))


def best(fn, ctx, repeats: int = 3) -> tuple[float, float]:
    times = []
    for _ in range(repeats):
        ctx.finish()
        wall, cpu = time.perf_counter(), time.process_time()
        fn()
        ctx.finish()
        times.append((time.perf_counter() - wall, time.process_time() - cpu))
    return min(times)


def measure(ctx, compute, pool: ThreadPoolExecutor, n: int, dtype: str) -> list[dict]:
    """The rows of one size and dtype."""
    volume = glvol.Volume(bench_data(n, dtype), copy=False)
    data = volume.data
    nbz = -(-n // BRICK)
    lo, hi = np.empty((nbz, nbz, n), data.dtype), np.empty((nbz, nbz, n), data.dtype)
    texture = ctx.texture3d((n, n, n), 1, dtype=volume.storage.moderngl_dtype)
    texture_lo = ctx.texture3d((n, n, nbz), 1, dtype="f4")
    texture_hi = ctx.texture3d((n, n, nbz), 1, dtype="f4")
    slab_slices = max(BRICK, (glvol.volume.UPLOAD_SLAB_BYTES // (n * n * data.itemsize)) // BRICK * BRICK)

    def fused():
        for z0 in range(0, n, slab_slices):
            texture.write(data[z0 : z0 + slab_slices], viewport=(0, 0, z0, n, n, min(slab_slices, n - z0)),
                          alignment=1)
            layer_ranges(data, range(z0 // BRICK, -(-min(z0 + slab_slices, n) // BRICK)), lo, hi)
        finish(lo, hi)

    def threads():
        list(pool.map(lambda part: layer_ranges(data, part, lo, hi), [range(0, nbz, 2), range(1, nbz, 2)]))
        finish(lo, hi)

    def compute_z():
        texture.use(0)
        compute["u_volume"], compute["u_nz"] = 0, n
        texture_lo.bind_to_image(0, read=False, write=True)
        texture_hi.bind_to_image(1, read=False, write=True)
        compute.run(n // 64, n, nbz)

    options = {"numpy": lambda: skipping.brick_ranges(data), "numpy, 2 threads": threads,
               "upload": lambda: volume.write_texture(texture), "upload + ranges fused": fused,
               "compute pass, z only": compute_z}
    rows = []
    for name, fn in options.items():
        wall, cpu = best(fn, ctx)
        rows.append({"volume": f"{n}^3", "dtype": dtype, "option": name, "wall_s": round(wall, 4),
                     "cpu_s": round(cpu, 4), "ns_per_voxel": round(wall / n**3 * 1e9, 3)})
        print(" | ".join(str(v) for v in rows[-1].values()), flush=True)
    for obj in (texture, texture_lo, texture_hi):
        obj.release()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="256,512")
    parser.add_argument("--out", type=Path, default=Path("docs/first_ranges_llvmpipe.csv"))
    args = parser.parse_args()
    context = create_context("egl")
    ctx = context.ctx
    compute = ctx.compute_shader(COMPUTE_Z)
    pool = ThreadPoolExecutor(2)
    rows = [row for n in (int(s) for s in args.sizes.split(",")) for dtype in ("float32", "uint16", "uint8")
            for row in measure(ctx, compute, pool, n, dtype)]
    device = ctx.info["GL_RENDERER"]
    compute.release()
    context.release()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_csv(args.out, rows)
    print(f"device: {device}; wrote {args.out}")


if __name__ == "__main__":
    main()
