"""Time VTK's GPU volume ray caster on the scene of ``glvol bench render``; save its images.

A peer, not part of the test suite: needs ``pip install vtk`` (the 9.x
wheels render offscreen through EGL when there is no display) and numpy.
Same volume (a float32 ``.npy``), same TF (glvol.bench.render.BENCH_TF:
linear colours, opacity per voxel of path), one sample per voxel, no
jitter, trilinear, 512×512, the bench camera (eye (0.9, 0.7, 1.6) × the box
size, target the centre, 30° vertical field of view, +y up).  The box is
glvol's: voxel (i, j, k) centred at -E/2 + (i, j, k) + 0.5.

    python scripts/peers/vtk_volume.py VOLUME.npy OUT_DIR [grey]

``grey``: glvol.bench.ess.GREY_TF instead (a grey ramp visible from 0, the
sparse MIP case of issue 15).

prints one JSON line per mode (dvr, mip) with ms (best of 5, render and
read-back) and writes OUT_DIR/vtk_<mode>.npy, the (H, W, 3) image in [0, 1],
row 0 at the top, composited over black (= premultiplied colour).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import vtk
from vtk.util import numpy_support

BENCH_TF = ((0.0, 0, 0, 0, 0), (0.2, 0.1, 0.2, 0.8, 0.0), (0.5, 0.2, 0.6, 1.0, 0.02),
            (0.8, 1.0, 0.7, 0.2, 0.08), (1.0, 1.0, 1.0, 1.0, 0.2))
# glvol.bench.ess.GREY_TF
GREY_TF = ((0.0, 0, 0, 0, 0.05), (1.0, 1, 1, 1, 1.0))
SIZE = 512


def read_back(window: vtk.vtkRenderWindow) -> np.ndarray:
    w, h = window.GetSize()
    pixels = vtk.vtkUnsignedCharArray()
    window.GetRGBACharPixelData(0, 0, w - 1, h - 1, 0, pixels)  # front buffer: the finished frame
    rgba = numpy_support.vtk_to_numpy(pixels).reshape(h, w, 4)
    return rgba[::-1, :, :3].astype(np.float32) / 255.0


def main() -> int:
    data = np.ascontiguousarray(np.load(sys.argv[1]).astype(np.float32))
    out = Path(sys.argv[2])
    nz, ny, nx = data.shape
    extent = np.array([nx, ny, nz], dtype=float)
    image = vtk.vtkImageData()
    image.SetDimensions(nx, ny, nz)
    image.SetSpacing(1.0, 1.0, 1.0)
    image.SetOrigin(*(-extent / 2 + 0.5))
    image.GetPointData().SetScalars(numpy_support.numpy_to_vtk(data.ravel(), deep=True))

    colour = vtk.vtkColorTransferFunction()
    opacity = vtk.vtkPiecewiseFunction()
    for v, r, g, b, a in GREY_TF if sys.argv[3:] == ["grey"] else BENCH_TF:
        colour.AddRGBPoint(v, r, g, b)
        opacity.AddPoint(v, a)
    prop = vtk.vtkVolumeProperty()
    prop.SetColor(colour)
    prop.SetScalarOpacity(opacity)
    prop.SetScalarOpacityUnitDistance(1.0)  # the TF's opacity is per voxel of path
    prop.SetInterpolationTypeToLinear()
    prop.ShadeOff()

    mapper = vtk.vtkGPUVolumeRayCastMapper()
    mapper.SetInputData(image)
    mapper.SetAutoAdjustSampleDistances(False)
    mapper.SetSampleDistance(1.0)
    mapper.SetUseJittering(False)
    volume = vtk.vtkVolume()
    volume.SetMapper(mapper)
    volume.SetProperty(prop)

    renderer = vtk.vtkRenderer()
    renderer.SetBackground(0, 0, 0)
    renderer.AddVolume(volume)
    camera = renderer.GetActiveCamera()
    size = float(extent.max())
    camera.SetPosition(0.9 * size, 0.7 * size, 1.6 * size)
    camera.SetFocalPoint(0.0, 0.0, 0.0)
    camera.SetViewUp(0.0, 1.0, 0.0)
    camera.SetViewAngle(30.0)
    renderer.ResetCameraClippingRange()
    window = vtk.vtkRenderWindow()
    window.SetOffScreenRendering(1)
    window.SetSize(SIZE, SIZE)
    window.AddRenderer(renderer)

    for mode in ("dvr", "mip"):
        if mode == "mip":
            mapper.SetBlendModeToMaximumIntensity()
        else:
            mapper.SetBlendModeToComposite()
        window.Render()  # compile, upload
        times = []
        for _ in range(5):
            start = time.perf_counter()
            window.Render()
            img = read_back(window)
            times.append((time.perf_counter() - start) * 1e3)
        np.save(out / f"vtk_{mode}.npy", img)
        print(json.dumps({"peer": f"VTK {vtk.vtkVersion.GetVTKVersion()}", "mode": mode, "ms": min(times),
                          "renderer": window.ReportCapabilities().split("\n")[0][:80]}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
