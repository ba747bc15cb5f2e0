"""Time vispy's Volume visual on the same scene as ``glvol bench render``.

A peer comparison, not part of the test suite: it needs vispy, glfw and
PyOpenGL (``pip install vispy glfw PyOpenGL``, in any environment) and a
display (``xvfb-run -a``), because vispy's EGL backend does not start on
a surfaceless Mesa here.  Same volume (blobs 256³ float32), same transfer
function (glvol.bench.render.BENCH_TF as a vispy Colormap), one sample per
voxel, 512×512, turntable camera at the distance and field of view of the
glvol bench camera (1.96 box sizes, 30°).

    .venv/bin/python -c "import numpy, glvol; numpy.save('blobs256.npy', glvol.synthetic.blobs(256))"
    xvfb-run -a python scripts/peers/vispy_volume.py blobs256.npy
"""

from __future__ import annotations

import sys
import time

import numpy as np
import vispy

vispy.use(app="glfw")
from vispy import scene  # noqa: E402
from vispy.color import Colormap  # noqa: E402

# glvol.bench.render.BENCH_TF: (value, r, g, b, a)
BENCH_TF = ((0.0, 0, 0, 0, 0), (0.2, 0.1, 0.2, 0.8, 0.0), (0.5, 0.2, 0.6, 1.0, 0.02),
            (0.8, 1.0, 0.7, 0.2, 0.08), (1.0, 1.0, 1.0, 1.0, 0.2))


def best_ms(canvas: scene.SceneCanvas, repeats: int = 5) -> float:
    canvas.render()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        canvas.render()
        times.append(time.perf_counter() - start)
    return min(times) * 1e3


def main() -> int:
    data = np.load(sys.argv[1]).astype(np.float32)
    n = data.shape[0]
    cmap = Colormap(colors=[p[1:] for p in BENCH_TF], controls=[p[0] for p in BENCH_TF])
    canvas = scene.SceneCanvas(size=(512, 512), show=False)
    view = canvas.central_widget.add_view()
    volume = scene.visuals.Volume(data, parent=view.scene, method="translucent", cmap=cmap,
                                  relative_step_size=1.0, clim=(0.0, 1.0))
    view.camera = scene.cameras.TurntableCamera(parent=view.scene, fov=30.0, elevation=22, azimuth=30,
                                                distance=1.96 * n)
    view.camera.center = (n / 2, n / 2, n / 2)
    translucent = best_ms(canvas)
    volume.method = "mip"
    mip = best_ms(canvas)
    print(f"vispy {vispy.__version__}, {n}^3 float32, 512^2, step 1 voxel: "
          f"translucent {translucent:.0f} ms, mip {mip:.0f} ms (best of 5)")
    canvas.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
