"""Command line: ``glvol render | view | bench``.

``main(argv)`` returns the exit code: 0 on success, 2 with one line on
stderr for bad input (scene, files, flags).
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .errors import GlvolError, ShaderError
from .stopwatch import Stopwatch


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad flag as one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise GlvolError(f"{self.prog}: {message}")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="glvol", description="GPU volume ray casting (GLSL) from Python.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    render = sub.add_parser("render", help="render a scene file to an image")
    render.add_argument("scene", type=Path, help="scene file (TOML)")
    render.add_argument("-o", "--output", type=Path, help="output image: .png (8-bit sRGB) or .exr (linear float)")
    render.add_argument("--depth", type=Path, help="also write the depth image (.exr, one channel Z)")
    render.add_argument("--aov", action="append", default=[], metavar="NAME=FILE.exr",
                        help="extra output, e.g. steps=steps.exr (samples per pixel), "
                             "normal=n.exr (iso normal at the first hit), "
                             "error=err.exr (estimated abs error per pixel of the march against its limit "
                             "as the step shrinks, with the scene's filter; docs/accuracy.md)")
    render.add_argument("--backend", default="egl", choices=("egl", "osmesa", "auto"))
    render.add_argument("--print-shader", nargs="?", const="active", choices=("active", "full"),
                        help="print this scene's fragment shader and exit: only the code the "
                             "scene's features keep (active, the default) or the full assembled "
                             "source with its defines (full)")
    render.add_argument("--reference", action="store_true",
                        help="render with the numpy reference integrator instead of the GPU")
    render.add_argument("--overlay", action="append", default=[], choices=("colorbar", "scalebar"),
                        help="draw a TF colour bar / a scale bar in world units onto the image (repeatable)")
    render.add_argument("--workers", type=int, default=None,
                        help="render this frame sort-last across N local worker processes (Dask; the farm extra)")
    render.add_argument("--scheduler", default=None,
                        help="render this frame sort-last on an existing Dask cluster (tcp://HOST:PORT)")
    render.add_argument("--timings", action="store_true",
                        help="print the time of each start-up stage to stderr (renders a second frame)")

    view = sub.add_parser("view", help="explore a scene in a GLFW window")
    view.add_argument("scene", type=Path)
    view.add_argument("--frames", type=int, default=None, help="render N frames and exit")
    view.add_argument("--screenshot", type=Path, default=None, help="save the last frame (PNG)")
    view.add_argument("--events", type=Path, default=None, help="scripted input events (JSON)")

    tune = sub.add_parser("tune", help="the fastest settings that render a scene within an error budget")
    tune.add_argument("scene", type=Path, help="scene file (TOML)")
    tune.add_argument("--max-error", type=float, required=True, help="error budget in the metric's units")
    tune.add_argument("--metric", default="rmse", choices=("rmse", "max", "p99", "flip"))
    tune.add_argument("-o", "--output", type=Path, required=True, help="the tuned scene file to write (.toml)")
    tune.add_argument("--plot", type=Path, default=None, help="also plot the Pareto front (PNG, needs matplotlib)")
    tune.add_argument("--csv", type=Path, default=None, help="also write every searched setting as CSV")
    tune.add_argument("--preview", type=int, default=None, help="preview size: longest side in pixels (160)")
    tune.add_argument("--quick", action="store_true", help="a small grid, for smoke tests")
    tune.add_argument("--backend", default="egl", choices=("egl", "osmesa", "auto"))

    bench = sub.add_parser("bench", help="benchmarks (print a table, write CSV)")
    bench.add_argument("suite", help="which benchmark: render, ...")
    bench.add_argument("--out", type=Path, default=Path("bench-out"), help="output folder")
    bench.add_argument("--backend", default="egl", choices=("egl", "osmesa", "auto"))
    bench.add_argument("--quick", action="store_true", help="smaller sizes, for smoke tests")
    bench.add_argument("--scratch", type=Path, default=None,
                       help="folder for the temporary files a suite writes (bricks: its zarr stores; default /tmp)")
    sub.add_parser("presets", help="list the transfer-function presets and the data each suits")

    _add_render_many(sub)
    _add_teach(sub)

    animate = sub.add_parser("animate", help="render a turntable or the scene's [[keyframe]]s to a video or frames")
    animate.add_argument("scene", type=Path)
    which = animate.add_mutually_exclusive_group(required=True)
    which.add_argument("--turntable", type=int, metavar="N", help="N frames turning the camera once about its up axis")
    which.add_argument("--frames", type=int, metavar="N", help="N frames evenly spaced over the [[keyframe]]s")
    which.add_argument("--time", action="store_true",
                       help="one frame per time step of the scene's [volume] time series (frame k = step k)")
    animate.add_argument("-o", "--output", type=Path, required=True,
                         help="out.mp4 (video extra), out.gif, or numbered frames such as frames/%%04d.png")
    animate.add_argument("--fps", type=float, default=24.0, help="frames per second (video; default 24)")
    animate.add_argument("--backend", default="egl", choices=("egl", "osmesa", "auto"))
    animate.add_argument("--overlay", action="append", default=[], choices=("colorbar", "scalebar"),
                         help="draw a TF colour bar / a scale bar onto every frame (repeatable)")
    animate.add_argument("--workers", type=int, default=None,
                         help="render the frames on N local worker processes (Dask; the farm extra)")
    animate.add_argument("--scheduler", default=None, metavar="ADDR",
                         help="render the frames on an existing Dask cluster (tcp://HOST:PORT)")
    animate.add_argument("--resume", action="store_true",
                         help="numbered frames on workers: skip frames already complete")
    return parser


def _add_render_many(sub: Any) -> None:
    many = sub.add_parser("render-many", help="render many scene files on a Dask cluster (frame farm)")
    many.add_argument("scenes", type=Path, nargs="+", help="scene files (TOML); output name = scene stem")
    many.add_argument("--out", type=Path, required=True, help="output folder (made if its parent exists)")
    many.add_argument("--workers", type=int, default=None,
                      help="local worker processes, one thread each (default 1)")
    many.add_argument("--scheduler", default=None, metavar="ADDR",
                      help="use an existing Dask scheduler (tcp://HOST:PORT) instead of local workers")
    many.add_argument("--resume", action="store_true", help="skip frames whose output is already complete")
    many.add_argument("--format", default="png", choices=("png", "exr"), help="output format (default png)")
    many.add_argument("--backend", default="egl", choices=("egl", "osmesa", "auto"))


def _cmd_render_many(args: argparse.Namespace) -> int:
    from . import farm

    outputs = farm.outputs_for(args.scenes, args.out, args.format)
    if not args.out.is_dir():
        if not args.out.parent.is_dir():
            raise GlvolError(f"--out {args.out}: folder {args.out.parent} does not exist")
        args.out.mkdir(exist_ok=True)
    farm.render_files(args.scenes, outputs, workers=args.workers, scheduler=args.scheduler,
                      resume=args.resume, backend=args.backend)
    return 0


def _add_teach(sub: Any) -> None:
    teach = sub.add_parser("teach", help="a teaching figure from the real pipeline (matplotlib, the plot extra)")
    teach.add_argument("name", nargs="?", help="which figure (--list shows them)")
    teach.add_argument("scene", nargs="?", help="scene file (TOML) or a built-in scene name; default: the figure's")
    teach.add_argument("-o", "--output", type=Path, help="the figure to write (.png)")
    teach.add_argument("--list", action="store_true", help="list the figures and the built-in scenes")
    teach.add_argument("--size", type=int, default=None, help="longer image side in pixels (default: the scene's)")
    teach.add_argument("--pixel", type=int, nargs=2, metavar=("X", "Y"), default=None,
                       help="one-ray, isosurface: the pixel (column, row from the top); default: the figure's choice")
    teach.add_argument("--backend", default="egl", choices=("egl", "osmesa", "auto"))


def _cmd_teach(args: argparse.Namespace) -> int:
    from . import teach
    from .renderer import Renderer

    if args.list:
        print(teach.describe())
        print("built-in scenes: " + ", ".join(teach.builtin_names()))
        return 0
    if args.name is None or args.output is None:
        raise GlvolError("glvol teach: expected NAME [SCENE] -o FIGURE.png (or --list)")
    module = teach.figure(args.name)
    teach.common.check_output(args.output)
    options = {}
    if args.pixel is not None:
        if not teach.takes_pixel(module):
            raise GlvolError(f"glvol teach: --pixel belongs to figures {', '.join(teach.PIXEL_FIGURES)}, "
                             f"not {args.name}")
        options["pixel"] = tuple(args.pixel)
    teach.common.pyplot()  # the plot extra, before any rendering
    scene = teach.scene_for(args.name, args.scene, args.size)
    with Renderer(args.backend) as renderer:
        result = teach.make(renderer, args.name, scene, args.output, **options)
    for line in result.lines():
        print(line)
    print(f"wrote {args.output}")
    return 0


def _cmd_animate(args: argparse.Namespace) -> int:
    from . import animate
    from .renderer import Renderer
    from .scene import Scene

    animate.check_output(args.output)
    scene = Scene.load(args.scene)
    if args.time:
        scenes = animate.time_scenes(scene)
        if args.workers is not None or args.scheduler is not None:
            raise GlvolError("glvol animate --time: not on workers yet (each step would be sent from memory)")
    else:
        count = args.turntable if args.turntable is not None else args.frames
        if count < 1:
            raise GlvolError(f"glvol animate: expected N >= 1 frames, got {count}")
        scenes = animate.turntable(scene, count) if args.turntable is not None else \
            animate.keyframe_scenes(scene, count)
    if args.workers is not None or args.scheduler is not None:
        return _animate_on_workers(args, scenes)
    if args.resume:
        raise GlvolError("glvol animate: --resume needs --workers or --scheduler")
    with Renderer(args.backend) as renderer:
        frames = animate.render_animation(scenes, renderer)
        if args.overlay:
            from . import overlay

            frames = (overlay.draw(f, s, args.overlay) for f, s in zip(frames, scenes, strict=True))
        animate.write_frames(args.output, frames, fps=args.fps)
    return 0


def _animate_on_workers(args: argparse.Namespace, scenes: list) -> int:
    """The frames on a Dask cluster (glvol.farm): numbered PNGs straight to their files;
    a video (or overlays) through EXR frames in a temporary folder beside the output."""
    import tempfile

    from . import animate, farm, image_files

    if args.workers is not None and args.scheduler is not None:
        raise GlvolError("glvol animate: give --workers or --scheduler, not both")
    if args.workers is not None and args.workers < 1:
        raise GlvolError(f"--workers: expected N >= 1, got {args.workers}")
    numbered = animate.is_numbered(args.output)
    if args.resume and (not numbered or args.overlay):
        raise GlvolError("glvol animate: --resume is for numbered frames without overlays (frames/%04d.png)")
    cluster = dict(workers=args.workers, scheduler=args.scheduler, backend=args.backend)
    if numbered and not args.overlay:
        outputs = [args.output.with_name(args.output.name % i) for i in range(len(scenes))]
        farm.render_scenes(scenes, outputs, resume=args.resume, **cluster)
        return 0
    folder = args.output.parent if str(args.output.parent) else Path(".")
    with tempfile.TemporaryDirectory(prefix=".glvol-frames-", dir=folder) as tmp:
        outputs = [Path(tmp) / f"{i:06d}.exr" for i in range(len(scenes))]
        farm.render_scenes(scenes, outputs, **cluster)
        frames = (image_files.read_image(p) for p in outputs)
        if args.overlay:
            from . import overlay

            frames = (overlay.draw(f, s, args.overlay) for f, s in zip(frames, scenes, strict=True))
        animate.write_frames(args.output, frames, fps=args.fps)
    return 0


def _cmd_presets(args: argparse.Namespace) -> int:
    from . import presets

    print(presets.describe())
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    import numpy as np

    from . import image_files
    from .features import features_for
    from .progress import reading
    from .renderer import Renderer
    from .scene import Scene

    timer = Stopwatch(enabled=args.timings)
    with timer("scene load"):
        scene = Scene.load(args.scene)
    aovs: dict[str, Path] = {}
    for item in args.aov:
        name, sep, file = item.partition("=")
        if not sep or not file:
            raise GlvolError(f"--aov: expected NAME=FILE.exr, got {item!r}")
        if name not in ("steps", "normal", "error"):
            raise GlvolError(f"--aov: unknown output {name!r} (expected steps, normal or error)")
        if Path(file).suffix.lower() != ".exr":
            raise GlvolError(f"--aov {name}: output must be an .exr file, got {file}")
        if name in aovs:
            raise GlvolError(f"--aov {name}: given twice ({aovs[name]} and {file})")
        aovs[name] = Path(file)
    if args.print_shader:
        from .shaders import active_source, assemble

        # the features render() uses (skipping = "auto" resolved on the occupancy, in numpy)
        features = features_for(scene, depth=args.depth is not None, aov=tuple(aovs))
        source = assemble("volumes.frag" if features.volume_count else "raycast.frag", features)  # [[volume]]
        print(f"// features: {features.summary()}")
        print(active_source(source) if args.print_shader == "active" else source.text, end="")
        return 0
    if args.output is None:
        raise GlvolError("glvol render: -o/--output is required")
    if args.output.suffix.lower() not in image_files.IMAGE_EXTENSIONS:
        raise GlvolError(f"{args.output}: output must end in .png or .exr")
    if args.depth is not None and args.depth.suffix.lower() != ".exr":
        raise GlvolError(f"{args.depth}: depth output must be an .exr file")
    if "normal" in aovs and scene.render.mode != "iso":
        raise GlvolError(f"--aov normal: only mode iso has normals, not {scene.render.mode!r}")
    outputs = [("-o", args.output)] + ([("--depth", args.depth)] if args.depth is not None else [])
    outputs += [(f"--aov {name}", file) for name, file in aovs.items()]
    image_files.check_distinct_outputs(outputs)
    for _, file in outputs:
        image_files.check_output_path(file)
    if args.workers is not None or args.scheduler is not None:
        color, depth = _render_sort_last(args, scene, depth=args.depth is not None, aov=tuple(aovs))
        steps = normal = None
    elif args.reference:
        from . import reference

        ref = reference.render_outputs(scene, aov=tuple(aovs))
        color, depth, steps, normal, error = ref.color, ref.depth, ref.steps, ref.normal, ref.error
    else:
        with timer("context"):
            renderer = Renderer(args.backend)
        with renderer, reading():  # a bar on a terminal when a lazy volume's reads are slow
            renderer.stage_times = timer.stages if args.timings else None
            out = renderer.render_outputs(scene, depth=args.depth is not None, aov=tuple(aovs))
            if args.timings:  # the same frame again: what the first one spent on JIT and caches
                renderer.stage_times = None
                with timer("frame again"):
                    renderer.render_outputs(scene, depth=args.depth is not None, aov=tuple(aovs))
        color, depth, steps, normal, error = out.color, out.depth, out.steps, out.normal, out.error
    if args.overlay:
        from . import overlay

        color = overlay.draw(color, scene, args.overlay)
    # All or nothing: every output is encoded to a temporary first, and the
    # temporaries are renamed only when all of them were written.
    with timer("write"), image_files.StagedOutputs() as staged:
        staged.add(args.output, *image_files.image_pixels(args.output, color))
        if args.depth is not None:
            staged.add(args.depth, depth.astype(np.float32), ["Z"])
        if "steps" in aovs:
            staged.add(aovs["steps"], steps.astype(np.float32), ["Z"])
        if "normal" in aovs:
            staged.add(aovs["normal"], normal.astype(np.float32), ["X", "Y", "Z"])
        if "error" in aovs:
            staged.add(aovs["error"], error.astype(np.float32), ["Z"])
        staged.commit()
    timer.report()
    return 0


def _render_sort_last(args: argparse.Namespace, scene: Any, *, depth: bool, aov: tuple[str, ...]) -> Any:
    """``glvol render --workers N | --scheduler ADDR``: one frame across workers (glvol.sortlast)."""
    from . import sortlast

    for flag, name in ((args.reference, "--reference"), (args.timings, "--timings")):
        if flag:
            raise GlvolError(f"glvol render: {name} is not for a frame rendered across workers")
    if args.workers is not None and args.scheduler is not None:
        raise GlvolError("glvol render: give --workers or --scheduler, not both")
    if args.workers is not None and args.workers < 1:
        raise GlvolError(f"--workers: expected N >= 1, got {args.workers}")
    sortlast.prepare(scene, args.workers or 1, depth=depth, aov=aov)  # refused before a cluster starts
    result = sortlast.render(scene, workers=args.workers, scheduler=args.scheduler, backend=args.backend, depth=depth)
    return result.color, result.depth


def _cmd_view(args: argparse.Namespace) -> int:
    from . import viewer

    return viewer.run(args.scene, frames=args.frames, screenshot=args.screenshot, events=args.events)


def _cmd_tune(args: argparse.Namespace) -> int:
    from . import tune
    from .bench.common import format_table, write_csv
    from .renderer import Renderer
    from .scene import Scene

    if args.output.suffix.lower() != ".toml":
        raise GlvolError(f"{args.output}: the tuned scene must be a .toml file")
    scene = Scene.load(args.scene)
    side = tune.PREVIEW_SIDE if args.preview is None else args.preview
    if not 8 <= side <= 4096:
        raise GlvolError(f"--preview: expected a side of 8..4096 pixels, got {side}")
    with Renderer(args.backend) as renderer:
        result = tune.tune(renderer, scene, max_error=args.max_error, metric=args.metric, quick=args.quick,
                           preview_side=side)
    print(format_table(result.table()))
    for line in tune.describe(result):
        print(line)
    tune.tuned_scene(scene, result).save(args.output)
    print(f"wrote {args.output}")
    if args.csv is not None:
        write_csv(args.csv, [{"setting": s.label, "preview_ms": s.ms, **dict(s.errors)} for s in result.settings])
    if args.plot is not None:
        tune.plot(result, args.plot)
        print(f"wrote {args.plot}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from . import bench

    return bench.run(args.suite, out=args.out, backend=args.backend, quick=args.quick, scratch=args.scratch)


class _Notes(logging.Handler):
    """Collects the package's log warnings (what a reader assumed) during one command;
    :meth:`flush_to_stderr` prints them as ``glvol: note: ...`` lines.  A failed
    command drops them, so its error stays the only line."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append("glvol: note: " + " | ".join(record.getMessage().splitlines()))

    def flush_to_stderr(self) -> None:
        for line in self.lines:
            print(line, file=sys.stderr)
        self.lines.clear()


def _printable(message: str) -> str:
    """One line without control characters (a file name may hold any byte but / and NUL)."""
    return "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in message)


class _Terminated(BaseException):
    """SIGTERM, turned into an exception so that ``finally``/``with`` blocks
    remove temporary outputs on the way out."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise _Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``glvol`` command; returns the exit code.

    SIGTERM and SIGINT end it with 143 and 130 after removing any temporary
    output file (outputs are all-or-nothing, see :class:`glvol.image_files.StagedOutputs`).
    """
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: leave signals alone
        pass
    try:
        return _main(argv)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main(argv: Sequence[str] | None) -> int:
    notes = _Notes()
    logging.getLogger("glvol").addHandler(notes)  # for this command only: the API stays quiet
    try:
        args = _build_parser().parse_args(argv)
        command = {"render": _cmd_render, "view": _cmd_view, "tune": _cmd_tune, "bench": _cmd_bench,
                   "presets": _cmd_presets, "animate": _cmd_animate, "render-many": _cmd_render_many,
                   "teach": _cmd_teach}[args.command]
        code = command(args)
        notes.flush_to_stderr()
        return code
    except ShaderError as exc:  # a bug in glsl/, not user input: keep the numbered source
        print(f"glvol: error: {exc}", file=sys.stderr)
        return 2
    except GlvolError as exc:
        print("glvol: error: " + " | ".join(_printable(line) for line in str(exc).split("\n")), file=sys.stderr)
        return 2
    except OSError as exc:
        print(_printable(f"glvol: error: {exc.filename or ''}: {exc.strerror or exc}"), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except _Terminated:
        print("glvol: error: terminated (SIGTERM); temporary outputs removed", file=sys.stderr)
        return 128 + signal.SIGTERM
    finally:
        # only a command that imported it can have temporaries
        image_files = sys.modules.get(f"{__package__}.image_files")
        if image_files is not None:
            image_files.remove_temporaries()
        logging.getLogger("glvol").removeHandler(notes)


if __name__ == "__main__":
    sys.exit(main())
