"""Figures of docs/skipping.md: the sparse scene and its samples per pixel.

    .venv/bin/python scripts/skipping_figures.py [--size 256] [--out docs/images]

Renders examples/sparse.toml with skipping none / proxy / hierarchy /
segments, checks that every image equals the one without skipping, and
writes the colour image and one "samples per pixel" image per kind (the
``steps`` AOV, all on the scale of the largest count without skipping:
black = 0, white = that maximum).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import glvol
from glvol import io

ROOT = Path(__file__).resolve().parent.parent


def heat(steps: np.ndarray, top: float) -> np.ndarray:
    """Samples per pixel as an RGBA image: a dark-blue -> orange -> white ramp, linear values."""
    x = np.clip(steps / top, 0.0, 1.0)[..., None]
    stops = np.array([[0.0, 0.0, 0.0], [0.05, 0.1, 0.5], [0.9, 0.35, 0.05], [1.0, 1.0, 1.0]])
    pos = x * (len(stops) - 1)
    i = np.minimum(np.floor(pos).astype(int), len(stops) - 2)
    f = pos - i
    rgb = stops[i[..., 0]] * (1 - f) + stops[i[..., 0] + 1] * f
    rgb = np.where(steps[..., None] > 0, rgb, 0.0)
    return np.concatenate([rgb, np.ones_like(x)], axis=-1).astype(np.float32)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    scene = glvol.Scene.load(ROOT / "examples" / "sparse.toml")
    outputs = {}
    with glvol.Renderer() as renderer:
        for kind in ("none", "proxy", "hierarchy", "segments"):
            outputs[kind] = renderer.render_outputs(scene.with_render(skipping=kind), aov=("steps",))
            diff = float(np.abs(outputs[kind].color - outputs["none"].color).max())
            hit = outputs["none"].steps > 0
            print(f"{kind}: {outputs[kind].steps[hit].mean():.1f} samples per ray, max diff {diff:.2g}")
            assert diff <= 1e-5, kind
    top = float(outputs["none"].steps.max())
    io.write_image(args.out / "skipping_sparse.png", outputs["none"].color)
    for kind, out in outputs.items():
        io.write_image(args.out / f"skipping_steps_{kind}.png", heat(out.steps, top))
    print(f"wrote {args.out}; steps scale 0..{top:.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
