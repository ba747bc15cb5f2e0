"""Time pygfx's volume ray caster (MIP) on the scene of ``glvol bench render``; save its image.

A peer, not part of the test suite: needs ``pip install pygfx`` (wgpu) and a
Vulkan driver; without a GPU that is Mesa's lavapipe (Debian
``mesa-vulkan-drivers``).  pygfx has no emission-absorption compositing
(its ray materials are mip, minip and iso), so only ``mip`` is timed.  Same
volume (a float32 ``.npy``), the TF of glvol.bench.render.BENCH_TF as pygfx's
colour map (256 entries over [0, 1]; pygfx's mip shows the map's colour
and ignores its alpha, so the map holds the premultiplied colour c·a: the
image over black that glvol and VTK write), trilinear, 512×512, the bench camera
(eye (0.9, 0.7, 1.6) × the box size, target the centre, 30° field of view,
+y up), glvol's box: voxel (i, j, k) centred at -E/2 + (i, j, k) + 0.5.

    python scripts/peers/pygfx_volume.py VOLUME.npy OUT_DIR [grey]

``grey``: glvol.bench.ess.GREY_TF instead (issue 15's sparse MIP case).

prints one JSON line (mode mip) with ms (best of 5, render and read-back)
and writes OUT_DIR/pygfx_mip.npy, the (H, W, 3) image in [0, 1], row 0 at
the top.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("XDG_RUNTIME_DIR", tempfile.mkdtemp(prefix="xdg-"))  # lavapipe asks for one

import pygfx as gfx  # noqa: E402
from rendercanvas.offscreen import RenderCanvas  # noqa: E402

BENCH_TF = ((0.0, 0, 0, 0, 0), (0.2, 0.1, 0.2, 0.8, 0.0), (0.5, 0.2, 0.6, 1.0, 0.02),
            (0.8, 1.0, 0.7, 0.2, 0.08), (1.0, 1.0, 1.0, 1.0, 0.2))
GREY_TF = ((0.0, 0, 0, 0, 0.05), (1.0, 1, 1, 1, 1.0))  # glvol.bench.ess.GREY_TF
SIZE = 512


def colour_map(tf: tuple, entries: int = 256) -> np.ndarray:
    """``tf`` at the texel centres of an ``entries``-texel map over [0, 1]: (c·a, 1), float32."""
    points = np.array(tf, dtype=np.float64)
    v = (np.arange(entries) + 0.5) / entries
    rgba = np.stack([np.interp(v, points[:, 0], points[:, c]) for c in range(1, 5)], axis=1)
    premultiplied = np.concatenate([rgba[:, :3] * rgba[:, 3:], np.ones((entries, 1))], axis=1)
    return premultiplied.astype(np.float32)


def main() -> int:
    data = np.ascontiguousarray(np.load(sys.argv[1]).astype(np.float32))
    out = Path(sys.argv[2])
    nz, ny, nx = data.shape
    extent = np.array([nx, ny, nz], dtype=float)
    canvas = RenderCanvas(size=(SIZE, SIZE), pixel_ratio=1)
    renderer = gfx.renderers.WgpuRenderer(canvas, pixel_scale=1, ppaa="none")  # 512² rays, as the others
    scene = gfx.Scene()
    scene.add(gfx.Background(None, gfx.BackgroundMaterial((0.0, 0.0, 0.0, 1.0))))
    tf = GREY_TF if sys.argv[3:] == ["grey"] else BENCH_TF
    cmap = gfx.TextureMap(gfx.Texture(colour_map(tf), dim=1), filter="linear")
    material = gfx.VolumeMipMaterial(clim=(0.0, 1.0), map=cmap, interpolation="linear")
    volume = gfx.Volume(gfx.Geometry(grid=gfx.Texture(data, dim=3)), material)
    volume.local.position = tuple(-extent / 2 + 0.5)
    scene.add(volume)
    size = float(extent.max())
    camera = gfx.PerspectiveCamera(30, 1)
    camera.local.position = (0.9 * size, 0.7 * size, 1.6 * size)
    camera.look_at((0.0, 0.0, 0.0))
    canvas.request_draw(lambda: renderer.render(scene, camera))
    np.asarray(canvas.draw())  # compile, upload
    times, image = [], None
    for _ in range(5):
        start = time.perf_counter()
        image = np.asarray(canvas.draw())
        times.append((time.perf_counter() - start) * 1e3)
    np.save(out / "pygfx_mip.npy", image[..., :3].astype(np.float32) / 255.0)
    info = renderer.device.adapter.info
    print(json.dumps({"peer": f"pygfx {gfx.__version__}", "mode": "mip", "ms": min(times),
                      "renderer": f"{info.get('device', '')} via {info.get('backend_type', '')}"}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
