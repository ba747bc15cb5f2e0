"""Time vispy's first image of a volume, for ``glvol bench first`` (docs/first-image.md).

A peer comparison, not part of the test suite (needs vispy, glfw, PyOpenGL
and a display: ``xvfb-run -a``).  Same 512x512 image, one sample per voxel,
translucent, glvol.bench.render.BENCH_TF as a vispy colormap (as in
vispy_volume.py).  ``first`` is from the canvas to the first read-back
image (context, upload, compile, frame); vispy uploads on the first draw.

    xvfb-run -a .venv/bin/python scripts/peers/vispy_first.py dense512_float32.npy
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

start = time.perf_counter()
import vispy  # noqa: E402

vispy.use(app="glfw")
from vispy import scene  # noqa: E402
from vispy.color import Colormap  # noqa: E402

IMPORT_S = time.perf_counter() - start
BENCH_TF = ((0.0, 0, 0, 0, 0), (0.2, 0.1, 0.2, 0.8, 0.0), (0.5, 0.2, 0.6, 1.0, 0.02),
            (0.8, 1.0, 0.7, 0.2, 0.08), (1.0, 1.0, 1.0, 1.0, 0.2))


def main() -> int:
    start = time.perf_counter()
    data = np.load(sys.argv[1])
    read_s = time.perf_counter() - start
    top = 1.0 if data.dtype == np.float32 else float(np.iinfo(data.dtype).max)
    n = data.shape[0]
    cmap = Colormap(colors=[p[1:] for p in BENCH_TF], controls=[p[0] for p in BENCH_TF])
    start, cpu = time.perf_counter(), time.process_time()
    canvas = scene.SceneCanvas(size=(512, 512), show=False)
    view = canvas.central_widget.add_view()
    scene.visuals.Volume(data, parent=view.scene, method="translucent", cmap=cmap, relative_step_size=1.0,
                         clim=(0.0, top))
    view.camera = scene.cameras.TurntableCamera(parent=view.scene, fov=30.0, elevation=22, azimuth=30,
                                                distance=1.96 * n)
    view.camera.center = (n / 2, n / 2, n / 2)
    image = canvas.render()
    first_s, first_cpu_s = time.perf_counter() - start, time.process_time() - cpu
    later, later_cpu = [], []
    for _ in range(3):
        t, c = time.perf_counter(), time.process_time()
        canvas.render()
        later.append((time.perf_counter() - t) * 1e3)
        later_cpu.append((time.process_time() - c) * 1e3)
    print(f"vispy {vispy.__version__}, {n}^3 {data.dtype}, 512^2: import {IMPORT_S:.2f} s, read {read_s:.2f} s, "
          f"first image {first_s:.2f} s ({first_cpu_s:.2f} s CPU; canvas to read-back), "
          f"later {statistics.median(later):.0f} ms ({statistics.median(later_cpu):.0f} ms CPU), "
          f"image mean {image[..., :3].mean():.1f}")
    canvas.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
