#!/usr/bin/env python3
"""What one transfer-function table read costs per sample, by read method.

A bare ray loop (glsl/bench/tf_read.frag) samples a float32 blobs volume
with hardware trilinear filtering and then reads a 4096-entry RGBA32F table
at the sample's value, in one of several ways; ``none`` is the volume fetch
alone.  ``extra`` is (ms - ms_none) / ms_none: the read's cost in units of
the fetch-bound loop; ``max_diff_vs_imageLoad`` checks that each method
read the same table (the lerping ones agree to float32 rounding).  On llvmpipe every read is a gather on the CPU's SIMD
lanes, which is why dvr cannot reach the fetch-bound ceiling there (see
README, "Core loop"); on a GPU the table sits in the texture cache.

    .venv/bin/python scripts/tf_read_cost.py --out bench-out   # writes tf_read.csv
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import moderngl
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from glvol import synthetic  # noqa: E402
from glvol.bench.common import format_table, time_interleaved, write_csv  # noqa: E402
from glvol.context import create_context  # noqa: E402
from glvol.shaders import glsl_dir  # noqa: E402

METHODS = {  # name -> TF_READ value in tf_read.frag
    "none": 0, "texelFetch x2 + lerp": 1, "imageLoad x2 + lerp": 2,
    "imageLoad x1 (nearest)": 3, "texture() GL_LINEAR": 4, "storage buffer x2 + lerp": 5,
    "textureGather x2 + lerp": 6,
}
TABLE_ENTRIES = 4096
VERTEX = "#version 450 core\nin vec2 in_xy;\nvoid main() { gl_Position = vec4(in_xy, 0.0, 1.0); }\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=128, help="volume edge in voxels (default 128)")
    parser.add_argument("--image", type=int, default=256, help="image edge in pixels (default 256)")
    parser.add_argument("--repeats", type=int, default=7, help="interleaved rounds (default 7)")
    parser.add_argument("--out", type=Path, help="folder for tf_read.csv")
    args = parser.parse_args(argv)
    for name in ("size", "image", "repeats"):
        if getattr(args, name) < 2:
            parser.error(f"--{name}: must be at least 2, got {getattr(args, name)}")

    source = (glsl_dir() / "bench" / "tf_read.frag").read_text()
    with create_context("egl") as headless:
        ctx = headless.ctx
        field = synthetic.blobs(args.size).astype(np.float32)
        field = (field - field.min()) / max(float(np.ptp(field)), 1e-30)  # values span the table
        volume = ctx.texture3d(field.shape[::-1], 1, field.tobytes(), dtype="f4")
        volume.filter = (moderngl.LINEAR, moderngl.LINEAR)
        volume.repeat_x = volume.repeat_y = volume.repeat_z = False
        table = np.random.default_rng(0).random((TABLE_ENTRIES, 4), dtype=np.float32)
        table_texture = ctx.texture((TABLE_ENTRIES, 1), 4, table.tobytes(), dtype="f4")
        table_buffer = ctx.buffer(table.tobytes())
        rows = np.ascontiguousarray(table[:, [3, 0, 1, 2]].T)  # rows a, r, g, b
        table_rows = ctx.texture((TABLE_ENTRIES, 4), 1, rows.tobytes(), dtype="f4")
        table_rows.filter = (moderngl.NEAREST, moderngl.NEAREST)
        color = ctx.texture((args.image, args.image), 4, dtype="f4")
        fbo = ctx.framebuffer(color_attachments=[color])
        quad = ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], np.float32).tobytes())
        programs, vaos = [], {}
        for name, value in METHODS.items():
            text = source.replace("#version 450 core\n", f"#version 450 core\n#define TF_READ {value}\n", 1)
            program = ctx.program(vertex_shader=VERTEX, fragment_shader=text)
            for uniform, v in (("u_volume", 0), ("u_tf", 1), ("u_tf_rows", 2), ("u_steps", args.size),
                               ("u_viewport", (args.image, args.image)), ("u_tf_last", TABLE_ENTRIES - 1)):
                if uniform in program:
                    program[uniform].value = v
            programs.append(program)
            vaos[name] = ctx.vertex_array(program, [(quad, "2f", "in_xy")])

        def render(name: str) -> None:
            volume.use(0)
            table_texture.filter = ((moderngl.LINEAR, moderngl.LINEAR) if METHODS[name] == 4
                                    else (moderngl.NEAREST, moderngl.NEAREST))
            table_texture.use(1)
            table_rows.use(2)
            table_texture.bind_to_image(1, read=True, write=False)
            table_buffer.bind_to_storage_buffer(1)
            fbo.use()
            vaos[name].render(moderngl.TRIANGLE_STRIP)

        times = time_interleaved({name: (lambda n=name: render(n)) for name in METHODS}, ctx,
                                 repeats=args.repeats)
        images = {}
        for name in METHODS:  # what each read returns, against glvol's own
            render(name)
            images[name] = np.frombuffer(color.read(), np.float32)
        base = times["none"]
        rows = [{"method": name, "ms": ms, "extra_over_volume_fetch": (ms - base) / base,
                 "max_diff_vs_imageLoad": float(np.abs(images[name] - images["imageLoad x2 + lerp"]).max()),
                 "device": ctx.info["GL_RENDERER"]} for name, ms in times.items()]
        for obj in [*vaos.values(), *programs, quad, fbo, color, table_buffer, table_texture, table_rows, volume]:
            obj.release()
    print(f"{args.size}^3 float32 volume, {args.image}^2 image, {args.size} samples per pixel, "
          f"{TABLE_ENTRIES}-entry RGBA32F table; best of {args.repeats} interleaved rounds")
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in rows]))
    print(f"device: {rows[0]['device']}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        write_csv(args.out / "tf_read.csv", rows)
        print(f"wrote {args.out / 'tf_read.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
