"""Command line: ``glvol render | view | bench``.

``main(argv)`` returns the exit code: 0 on success, 2 with one line on
stderr for bad input (scene, files, flags).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from .errors import GlvolError, ShaderError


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
                             "normal=n.exr (iso normal at the first hit)")
    render.add_argument("--backend", default="egl", choices=("egl", "osmesa", "auto"))
    render.add_argument("--print-shader", nargs="?", const="active", choices=("active", "full"),
                        help="print this scene's fragment shader and exit: only the code the "
                             "scene's features keep (active, the default) or the full assembled "
                             "source with its defines (full)")
    render.add_argument("--reference", action="store_true",
                        help="render with the numpy reference integrator instead of the GPU")

    view = sub.add_parser("view", help="explore a scene in a GLFW window")
    view.add_argument("scene", type=Path)
    view.add_argument("--frames", type=int, default=None, help="render N frames and exit")
    view.add_argument("--screenshot", type=Path, default=None, help="save the last frame (PNG)")
    view.add_argument("--events", type=Path, default=None, help="scripted input events (JSON)")

    bench = sub.add_parser("bench", help="benchmarks (print a table, write CSV)")
    bench.add_argument("suite", help="which benchmark: render, ...")
    bench.add_argument("--out", type=Path, default=Path("bench-out"), help="output folder")
    bench.add_argument("--backend", default="egl", choices=("egl", "osmesa", "auto"))
    bench.add_argument("--quick", action="store_true", help="smaller sizes, for smoke tests")
    return parser


def _cmd_render(args: argparse.Namespace) -> int:
    from . import io
    from .features import features_for
    from .renderer import Renderer
    from .scene import Scene

    scene = Scene.load(args.scene)
    aovs: dict[str, Path] = {}
    for item in args.aov:
        name, sep, file = item.partition("=")
        if not sep or not file:
            raise GlvolError(f"--aov: expected NAME=FILE.exr, got {item!r}")
        if name not in ("steps", "normal"):
            raise GlvolError(f"--aov: unknown output {name!r} (expected steps or normal)")
        if Path(file).suffix.lower() != ".exr":
            raise GlvolError(f"--aov {name}: output must be an .exr file, got {file}")
        aovs[name] = Path(file)
    if args.print_shader:
        from .shaders import active_source, assemble

        # the features render() uses (skipping = "auto" resolved on the occupancy, in numpy)
        features = features_for(scene, depth=args.depth is not None, aov=tuple(aovs))
        source = assemble("raycast.frag", features)
        print(f"// features: {features.summary()}")
        print(active_source(source) if args.print_shader == "active" else source.text, end="")
        return 0
    if args.output is None:
        raise GlvolError("glvol render: -o/--output is required")
    if args.output.suffix.lower() not in io.IMAGE_EXTENSIONS:
        raise GlvolError(f"{args.output}: output must end in .png or .exr")
    if args.depth is not None and args.depth.suffix.lower() != ".exr":
        raise GlvolError(f"{args.depth}: depth output must be an .exr file")
    if args.reference:
        from . import reference

        ref = reference.render_outputs(scene)
        color, depth, steps, normal = ref.color, ref.depth, ref.steps, ref.normal
    else:
        with Renderer(args.backend) as renderer:
            out = renderer.render_outputs(scene, depth=args.depth is not None, aov=tuple(aovs))
        color, depth, steps, normal = out.color, out.depth, out.steps, out.normal
    io.write_image(args.output, color)
    if args.depth is not None:
        io.write_depth(args.depth, depth)
    if "steps" in aovs:
        io.write_depth(aovs["steps"], steps)
    if "normal" in aovs:
        if normal is None:
            raise GlvolError(f"--aov normal: only mode iso has normals, not {scene.render.mode!r}")
        io.write_normals(aovs["normal"], normal)
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    from . import viewer

    return viewer.run(args.scene, frames=args.frames, screenshot=args.screenshot, events=args.events)


def _cmd_bench(args: argparse.Namespace) -> int:
    from . import bench

    return bench.run(args.suite, out=args.out, backend=args.backend, quick=args.quick)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``glvol`` command; returns the exit code."""
    try:
        args = _build_parser().parse_args(argv)
        command = {"render": _cmd_render, "view": _cmd_view, "bench": _cmd_bench}[args.command]
        return command(args)
    except ShaderError as exc:  # a bug in glsl/, not user input: keep the numbered source
        print(f"glvol: error: {exc}", file=sys.stderr)
        return 2
    except GlvolError as exc:
        print("glvol: error: " + " | ".join(str(exc).splitlines()), file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"glvol: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
