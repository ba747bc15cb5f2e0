"""A bare moderngl MIP ray caster, and glvol's mip timed against it in one run.

The bare loop is what a minimal ray caster does per pixel: a full-screen
triangle, the ray-box slab test, then ``m = max(m, texture(volume, p))`` at
``t_near + (i + 0.5) dt``; the TF is applied once to the maximum.  It has
no partial pieces, jitter, skipping, depth or AOVs.  Same volume, camera,
TF and step as ``glvol bench render`` (blobs 256^3 float32, 512^2, one
sample per voxel), and again with a grey TF opaque from zero (every brick
occupied: the dense case of issue 15).

    .venv/bin/python scripts/peers/bare_loop.py [--size 256] [--image 512] [--repeats 5]

prints a table (best of interleaved rounds: wall ms/frame, samples/s, and
the process's CPU ms per frame, all of llvmpipe's threads: on a machine
shared with other work the CPU time is the steadier comparison) and writes
docs/mip_bare_llvmpipe.csv.  ``glvol ceiling``: the same march with no TF and
no compositing (glvol bench render), what the loop itself costs.  The images are compared too: the bare loop
places its samples like glvol's pieces except at the far end of each ray,
so they agree to the change of one sample there, not exactly.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

import moderngl
import numpy as np

import glvol
from glvol import synthetic
from glvol.bench.common import format_table, write_csv
from glvol.bench.render import BENCH_TF, bench_scene

# The dense case: a grey TF opaque from zero occupies every brick, so
# occupancy skipping cannot help mip.
GREY_TF = glvol.TransferFunction(((0.0, 0.0, 0.0, 0.0, 1.0), (1.0, 1.0, 1.0, 1.0, 1.0)))

VERTEX = """#version 450 core
void main() { gl_Position = vec4(gl_VertexID == 1 ? 3.0 : -1.0, gl_VertexID == 2 ? 3.0 : -1.0, 0.0, 1.0); }
"""

FRAGMENT = """#version 450 core
uniform sampler3D u_volume;
uniform sampler2D u_tf;          // (N, 1) rgba: the TF over [u_tf_range.x, u_tf_range.y]
uniform vec2 u_tf_range;
uniform vec3 u_eye, u_f, u_r, u_t, u_half;
uniform float u_tan_half_fov, u_aspect, u_step;
uniform vec2 u_viewport;
out vec4 out_color;
void main() {
    vec2 uv = (2.0 * gl_FragCoord.xy / u_viewport - 1.0) * vec2(u_aspect, 1.0) * u_tan_half_fov;
    vec3 dir = normalize(u_f + uv.x * u_r + uv.y * u_t);
    vec3 inv = 1.0 / dir;
    vec3 a = (-u_half - u_eye) * inv, b = (u_half - u_eye) * inv;
    vec3 lo = min(a, b), hi = max(a, b);
    float t0 = max(max(max(lo.x, lo.y), lo.z), 0.0), t1 = min(min(hi.x, hi.y), hi.z);
    if (t1 <= t0) { out_color = vec4(0.0); return; }
    int n = int(ceil((t1 - t0) / u_step));
    vec3 p = (u_eye + (t0 + 0.5 * u_step) * dir) / (2.0 * u_half) + 0.5;
    vec3 dp = dir * u_step / (2.0 * u_half);
    float m = -3.0e38;
    for (int i = 0; i < n; ++i) { m = max(m, texture(u_volume, p).r); p += dp; }
    vec4 c = texture(u_tf, vec2((m - u_tf_range.x) / (u_tf_range.y - u_tf_range.x), 0.5));
    out_color = vec4(c.rgb * c.a, c.a);
}
"""


class BareLoop:
    """The bare caster on its own context; ``render(scene)`` returns the (H, W, 4) image, row 0 on top."""

    def __init__(self, scene: glvol.Scene) -> None:
        self.ctx = moderngl.create_standalone_context(backend="egl", require=450)
        data = np.ascontiguousarray(scene.volume.data, dtype=np.float32)
        nz, ny, nx = data.shape
        self.volume = self.ctx.texture3d((nx, ny, nz), 1, data.tobytes(), dtype="f4")
        self.volume.repeat_x = self.volume.repeat_y = self.volume.repeat_z = False
        table = scene.transfer.table(scene.render.tf_resolution)  # raw alpha: mip applies a once
        self.tf = self.ctx.texture((table.shape[0], 1), 4, table.tobytes(), dtype="f4")
        self.tf.repeat_x = self.tf.repeat_y = False
        self.program = self.ctx.program(vertex_shader=VERTEX, fragment_shader=FRAGMENT)
        self.vao = self.ctx.vertex_array(self.program, [])
        width, height = scene.render.width, scene.render.height
        self.fbo = self.ctx.framebuffer([self.ctx.renderbuffer((width, height), 4, dtype="f4")])
        cam = scene.camera
        f, r, t = cam.basis()
        uniforms = {
            "u_volume": 0, "u_tf": 1, "u_tf_range": scene.transfer.value_range,
            "u_eye": tuple(cam.eye), "u_f": tuple(f), "u_r": tuple(r), "u_t": tuple(t),
            "u_half": tuple(0.5 * scene.volume.extent), "u_tan_half_fov": math.tan(math.radians(cam.fov) / 2),
            "u_aspect": width / height, "u_step": scene.world_step, "u_viewport": (float(width), float(height)),
        }
        for name, value in uniforms.items():
            self.program[name].value = value
        self.size = (width, height)

    def render(self) -> np.ndarray:
        with self.ctx:  # current on this thread (glvol's renderer has its own context)
            self.fbo.use()
            self.volume.use(0)
            self.tf.use(1)
            self.vao.render(moderngl.TRIANGLES, vertices=3)
            image = np.frombuffer(self.fbo.read(components=4, dtype="f4"), np.float32)
        return image.reshape(self.size[1], self.size[0], 4)[::-1]

    def release(self) -> None:
        with self.ctx:
            for obj in (self.vao, self.program, self.fbo, self.tf, self.volume):
                obj.release()
        self.ctx.release()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--image", type=int, default=512)
    parser.add_argument("--repeats", type=int, default=5)
    docs = Path(__file__).resolve().parents[2] / "docs"
    parser.add_argument("--out", type=Path, default=docs / "mip_bare_llvmpipe.csv")
    args = parser.parse_args()
    volume = glvol.Volume(synthetic.blobs(args.size), name=f"blobs {args.size}^3")
    rows = []
    renderer = glvol.Renderer()
    for tf_name, tf in (("bench", BENCH_TF), ("grey", GREY_TF)):
        scene = bench_scene(volume, "mip", 1.0, args.image).replace(transfer=tf)
        bare = BareLoop(scene)
        default = renderer.features_for(scene)
        none = dataclasses.replace(default, skipping="none")
        ceiling = dataclasses.replace(none, mode="ceiling")
        variants = {
            "bare loop": bare.render,
            "glvol ceiling (none)": lambda s=scene, f=ceiling: renderer.render_features(s, f).color,
            f"glvol mip ({default.skipping})": lambda s=scene, f=default: renderer.render_features(s, f).color,
            "glvol mip (none)": lambda s=scene, f=none: renderer.render_features(s, f).color,
        }
        images = {name: render() for name, render in variants.items()}  # compile, upload
        samples = float(renderer.render_features(scene, dataclasses.replace(none, aov_steps=True)).steps.sum())
        best = {name: math.inf for name in variants}
        cpu = {name: math.inf for name in variants}
        for _ in range(args.repeats):
            for name, render in variants.items():
                start, start_cpu = time.perf_counter(), time.process_time()
                render()
                best[name] = min(best[name], (time.perf_counter() - start) * 1e3)
                cpu[name] = min(cpu[name], (time.process_time() - start_cpu) * 1e3)
        for name, ms in best.items():
            rows.append({
                "renderer": name, "tf": tf_name, "volume": volume.name, "image": f"{args.image}^2", "step": 1.0,
                "ms_per_frame": round(ms, 1), "samples_per_s": f"{samples / ms * 1e3:.3g}",
                "vs_bare": round(ms / best["bare loop"], 3),
                "cpu_ms_per_frame": round(cpu[name], 1), "cpu_vs_bare": round(cpu[name] / cpu["bare loop"], 3),
                "max_abs_diff_vs_glvol_none": f"{float(np.abs(images[name] - images['glvol mip (none)']).max()):.2e}",
            })
        bare.release()
    renderer.release()
    print(format_table(rows))
    write_csv(args.out, rows)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
