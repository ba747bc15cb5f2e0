"""Figure "skipping": samples per pixel for each kind of empty-space skipping, with its speed-up.

Top row: each panel is the ``steps`` AOV of a GPU render
(:meth:`Renderer.render_outputs`) with ``skipping = none | proxy |
hierarchy | segments`` on one colour scale, its measured time and speed-up
under it: the median wall time of ``repeats`` renders of each kind after
one warm-up render (which builds the kind's structures), in interleaved
rounds, on this machine, against ``none``.  Skipping is exact: the images
are compared with ``none`` too.

Bottom row: what each kind pays besides samples, from the renderer's own
structures (:mod:`.skip_trace`): the samples the hierarchy saves over the
proxy, the share of the box the proxy's one interval covers (the proxy
texture read back), the pyramid nodes the hierarchy walk visits (its twin
on the uploaded pyramid; the tests check its steps against the GPU's), and
the length of each pixel's segment list (read back from the GPU).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import SceneError
from ..renderer import Renderer, RenderOutput
from ..scene import Scene
from . import skip_trace
from .common import display, pyplot

NAME = "skipping"
SUMMARY = ("samples-per-pixel heat maps for skipping none/proxy/hierarchy/segments with measured speed-ups, "
           "and what each kind pays besides samples")
DEFAULT_SCENE = "layers"
KINDS = ("none", "proxy", "hierarchy", "segments")
REPEATS = 5


@dataclass
class Skipping:
    scene: Scene
    repeats: int
    outputs: dict[str, RenderOutput] = field(default_factory=dict)
    ms: dict[str, float] = field(default_factory=dict)           # median wall ms per render
    proxy_share: np.ndarray | None = None    # (H, W) proxy interval / box interval (NaN: no box)
    node_visits: np.ndarray | None = None    # (H, W) hierarchy nodes visited (twin); None for mip/minip
    list_lengths: np.ndarray | None = None   # (H, W) segment-list entries (GPU)

    def samples(self, kind: str) -> float:
        return float(self.outputs[kind].steps.sum())

    def per_pixel(self, kind: str) -> float:
        r = self.scene.render
        return self.samples(kind) / (r.width * r.height)

    def speedup(self, kind: str) -> float:
        return self.ms["none"] / self.ms[kind]

    def image_difference(self, kind: str) -> float:
        return float(np.abs(self.outputs[kind].color - self.outputs["none"].color).max())

    def lines(self) -> list[str]:
        r = self.scene.render
        out = [f"{r.width}x{r.height}, median of {self.repeats} renders (ms, wall, this machine):"]
        for kind in self.outputs:
            out.append(f"{kind:9s}: {self.samples(kind):.0f} samples ({self.per_pixel(kind):.1f} "
                       f"per pixel, {100 * self.samples(kind) / max(self.samples('none'), 1):.1f} % of none), "
                       f"{self.ms[kind]:.1f} ms, speed-up {self.speedup(kind):.2f}x, "
                       f"image max |diff| vs none {self.image_difference(kind):.2g}")
        share = self.proxy_share[np.isfinite(self.proxy_share)]
        out.append(f"proxy interval: mean {100 * share.mean() if share.size else 0:.1f} % of the box interval "
                   "over the pixels whose ray meets the box")
        if self.node_visits is not None:
            out.append(f"hierarchy: {self.node_visits.sum():.0f} node visits "
                       f"({self.node_visits.sum() / (r.width * r.height):.1f} per pixel, max {self.node_visits.max()})")
        out.append(f"segments: {self.list_lengths.sum():.0f} list entries "
                   f"({self.list_lengths.sum() / (r.width * r.height):.1f} per pixel, max {self.list_lengths.max()})")
        return out


def compute(renderer: Renderer, scene: Scene, repeats: int = REPEATS) -> Skipping:
    if scene.render.mode not in ("dvr", "mip", "minip", "iso"):
        raise SceneError(f"teach {NAME}: mode {scene.render.mode!r} has no exact skipping (dvr, mip, minip, iso)")
    if repeats < 1:
        raise SceneError(f"teach {NAME}: repeats: expected >= 1, got {repeats}")
    skip_trace.check_unbricked(renderer, scene, NAME)
    scene = scene.with_render(samples=1)
    result = Skipping(scene, repeats)
    variants = {kind: scene.with_render(skipping=kind) for kind in KINDS}
    rays = skip_trace.pixel_rays(scene)
    shape = (scene.render.height, scene.render.width)
    for kind, variant in variants.items():  # also the warm-up: compiles, builds the structures
        result.outputs[kind] = renderer.render_outputs(variant, aov=("steps",))
        if kind == "none":
            continue
        structures = skip_trace.structures(renderer, variant)
        if kind == "proxy":
            some, a, b = skip_trace.proxy_interval(structures.proxy, rays)
            length = np.where(rays.hit, rays.s_far - rays.s_near, np.nan)
            with np.errstate(invalid="ignore", divide="ignore"):
                share = np.where(some, (np.minimum(b, rays.s_far) - np.maximum(a, rays.s_near)) / length, 0.0)
            result.proxy_share = np.where(rays.hit, np.clip(share, 0.0, 1.0), np.nan).reshape(shape)
        elif kind == "hierarchy" and scene.render.mode in ("dvr", "iso"):
            walk = skip_trace.walk_hierarchy(variant, rays, structures.pyramid, structures.uniforms)
            result.node_visits = walk.visits(rays.count).reshape(shape)
        elif kind == "segments":
            result.list_lengths = skip_trace.list_lengths(structures)
    times: dict[str, list[float]] = {kind: [] for kind in KINDS}
    for _ in range(repeats):  # interleaved rounds: a load change on the machine hits every kind alike
        for kind, variant in variants.items():
            start = time.perf_counter()
            renderer.render(variant)
            times[kind].append(time.perf_counter() - start)
    result.ms = {kind: 1000.0 * float(np.median(t)) for kind, t in times.items()}
    return result


def draw(result: Skipping) -> Any:
    plt = pyplot()
    from matplotlib.colors import PowerNorm

    kinds = list(result.outputs)
    fig, axes = plt.subplots(2, len(kinds) + 1, figsize=(3.7 * (len(kinds) + 1) + 1.2, 9.4), layout="constrained")
    top, bottom = axes
    top[0].imshow(display(result.outputs["none"].color), interpolation="nearest")
    top[0].set_title("the scene (GPU render)")
    vmax = max(1.0, max(float(o.steps.max()) for o in result.outputs.values()))
    for ax, kind in zip(top[1:], kinds, strict=True):
        im = ax.imshow(result.outputs[kind].steps, cmap="inferno", norm=PowerNorm(0.5, vmin=0, vmax=vmax),
                       interpolation="nearest")
        ax.set_title(f"skipping = {kind}: steps AOV\n{result.per_pixel(kind):.1f} samples/pixel "
                     f"({100 * result.samples(kind) / max(result.samples('none'), 1):.1f} % of none)", fontsize=10)
        ax.set_xlabel(f"x (pixels)\n{result.ms[kind]:.1f} ms per frame, speed-up {result.speedup(kind):.2f}x",
                      fontsize=10)
    fig.colorbar(im, ax=top[1:], label="samples per pixel (steps AOV, square-root scale)", shrink=0.85)
    saved = result.outputs["proxy"].steps - result.outputs["hierarchy"].steps
    lim = max(1.0, float(np.abs(saved).max()))
    im = bottom[0].imshow(saved, cmap="RdBu_r", vmin=-lim, vmax=lim, interpolation="nearest")
    fig.colorbar(im, ax=bottom[0], label="samples per pixel", shrink=0.8)
    bottom[0].set_title("proxy − hierarchy samples: the empty\nspace between structures", fontsize=10)
    bottom[1].axis("off")
    bottom[1].text(0.0, 1.0, _explain(result), va="top", fontsize=9, transform=bottom[1].transAxes, wrap=True)
    im = bottom[2].imshow(result.proxy_share * 100, cmap="viridis", vmin=0, vmax=100, interpolation="nearest")
    fig.colorbar(im, ax=bottom[2], label="% of the box interval", shrink=0.8)
    bottom[2].set_title("proxy: its one interval [first entry,\nlast exit] (proxy texture read back)", fontsize=10)
    if result.node_visits is not None:
        im = bottom[3].imshow(result.node_visits, cmap="magma", vmin=0, interpolation="nearest")
        fig.colorbar(im, ax=bottom[3], label="pyramid nodes visited per pixel", shrink=0.8)
        bottom[3].set_title("hierarchy: nodes the walk visits\n(twin of lib/hierarchy.glsl)", fontsize=10)
    else:
        bottom[3].axis("off")
        bottom[3].text(0.5, 0.5, "mip/minip walks skip by value too:\nnot traced", ha="center", va="center")
    im = bottom[4].imshow(result.list_lengths, cmap="magma", vmin=0, interpolation="nearest")
    fig.colorbar(im, ax=bottom[4], label="list entries (box-face crossings) per pixel", shrink=0.8)
    bottom[4].set_title("segments: each pixel's list\n(read back from the GPU)", fontsize=10)
    for ax in (*top, bottom[0], *bottom[2:]):
        if ax.axison:
            if not ax.get_xlabel():
                ax.set_xlabel("x (pixels)")
            ax.set_ylabel("y (pixels)")
    fig.suptitle(f"Empty-space skipping: samples per pixel, measured speed-up against none (median of "
                 f"{result.repeats}, wall ms on this machine), and what each kind pays besides samples")
    return fig


def _explain(result: Skipping) -> str:
    import textwrap

    text = ("none marches the whole box. proxy marches one interval per pixel, from the first entry into "
            "an occupied brick to the last exit: the empty space between structures stays in. hierarchy and "
            "segments march only the occupied bricks (the same samples); the hierarchy pays per pyramid node "
            "in the ray loop, segments per list entry (a rasterized box face) and a sort.")
    return "\n".join(textwrap.wrap(text, 38))
