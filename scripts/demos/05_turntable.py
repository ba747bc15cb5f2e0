"""A turntable animation: the camera circles the volume, one frame per step.

Nothing is recompiled between frames: the camera is a set of uniforms, so
each frame costs one draw of the box and one read-back.  The camera turns
about the scene's up vector with the viewer's own turntable rotation
(``glvol.navigation.rotate``), so an animation and a viewer session agree.
Frames are written as PNGs and, if ``imageio-ffmpeg`` is installed, as an
MP4; the progress bar needs ``tqdm`` (the ``progress`` extra).

You should see:
- ``frames/frame_000.png`` ... one per step of 360/N degrees, and
  ``05_turntable.mp4`` when imageio-ffmpeg is available;
- a line with the frame count and the mean time per frame, e.g.
  ``24 frames 160x160, 36.3 ms per frame`` on llvmpipe (2 shared cores).
"""

from __future__ import annotations

import time

import numpy as np
from _common import demo_scene, output, parser, run, side_by_side, view

import glvol
from glvol import io
from glvol.navigation import rotate


def progress(iterable, total: int):  # type: ignore[no-untyped-def]
    try:
        from tqdm import tqdm
    except ImportError:
        print("(no progress bar: pip install 'glvol[progress]' for tqdm)")
        return iterable
    return tqdm(iterable, total=total, unit="frame")


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--frames", type=int, default=36, help="frames in one full turn")
    p.add_argument("--fps", type=int, default=24, help="MP4 frame rate")
    args = p.parse_args(argv)
    if args.frames < 1:
        raise glvol.GlvolError(f"--frames: expected an integer >= 1, got {args.frames}")
    scene, name = demo_scene(args, step=0.5, background=(0.02, 0.02, 0.03))
    frames_dir = output(args, "frames")
    frames_dir.mkdir(exist_ok=True)
    up = np.asarray(scene.camera.up)
    eye0 = np.asarray(scene.camera.eye)
    writer = None
    try:
        import imageio_ffmpeg

        size = (args.image + args.image % 2, args.image + args.image % 2)  # H.264 wants even sizes
        writer = imageio_ffmpeg.write_frames(str(output(args, "05_turntable.mp4")), size, fps=args.fps,
                                             macro_block_size=1)
        writer.send(None)
    except ImportError:
        pass
    times, keyframes = [], []
    with glvol.Renderer() as renderer:
        for index in progress(range(args.frames), args.frames):
            eye = rotate(eye0, up, 360.0 * index / args.frames)
            frame = scene.replace(camera=glvol.Camera(eye=tuple(eye), target=scene.camera.target,
                                                      up=scene.camera.up, fov=scene.camera.fov))
            start = time.perf_counter()
            image = renderer.render(frame)
            times.append(time.perf_counter() - start)
            io.write_image(frames_dir / f"frame_{index:03d}.png", image)
            if index in (0, args.frames // 4, args.frames // 2, 3 * args.frames // 4):
                keyframes.append(image)
            if writer is not None:
                pixels = io.to_png_pixels(image)[..., :3]
                pad = np.zeros((size[1], size[0], 3), np.uint8)
                pad[: pixels.shape[0], : pixels.shape[1]] = pixels
                writer.send(np.ascontiguousarray(pad))
    if writer is not None:
        writer.close()
    io.write_image(output(args, "05_turntable.png"), side_by_side(*keyframes))
    mean_ms = 1000 * float(np.mean(times[1:] if len(times) > 1 else times))
    print(f"05 {name}: {args.frames} frames {args.image}x{args.image}, {mean_ms:.1f} ms per frame "
          f"(mean, first excluded), mp4 {'yes' if writer is not None else 'no (pip install imageio-ffmpeg)'}")
    view(scene, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main))
