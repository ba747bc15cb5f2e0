"""Figure "isosurface": the first crossing along one ray, its refinement, and depth error maps per refine count.

The ray's samples are the reference iso mode's own (``glvol.reference.modes.iso``
marched by :func:`glvol.reference.march.march` with an observer); the
bracket of the first sign change is refined with the reference's
:func:`~glvol.reference.modes.iso.iso_refine`, by bisection and by secant, for
0..8 steps.  The depth maps are GPU depth outputs (``render_outputs(depth=True)``)
at ``refine`` 0, 1, 2, 4 against the reference's converged depth, in voxels.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import reference
from ..errors import SceneError
from ..reference.march import march
from ..reference.modes import iso as iso_mode
from ..reference.raycast import camera_rays, volume_sampler
from ..reference.trace import _subset
from ..renderer import Renderer
from ..scene import Scene
from .common import display, pyplot

NAME = "isosurface"
SUMMARY = "one ray's first crossing refined by bisection and secant; depth error maps for refine 0, 1, 2, 4 (voxels)"
DEFAULT_SCENE = "marschner-lobb"
REFINES = (0, 1, 2, 4)
STEPS_SHOWN = 8


@dataclass
class RayCrossing:
    pixel: tuple[int, int]
    t: np.ndarray               # the iso mode's samples along the ray (world distance from the origin)
    v: np.ndarray
    entry: float
    exit: float
    iso: float | None           # the iso value first crossed (None: no crossing)
    bracket: tuple[float, float] | None
    exact: float | None         # the converged hit
    estimates: dict[str, np.ndarray] = field(default_factory=dict)    # method -> t after 0..STEPS_SHOWN steps
    evaluated: dict[str, np.ndarray] = field(default_factory=dict)    # method -> t where the field was sampled


@dataclass
class Isosurface:
    scene: Scene
    image: np.ndarray
    exact_depth: np.ndarray                     # reference, converged
    depths: dict[int, np.ndarray]               # refine -> GPU depth
    ray: RayCrossing
    voxel: float                                # world units per voxel (smallest spacing)

    def error(self, refine: int) -> np.ndarray:
        """|GPU depth - converged depth| in voxels; NaN where either has no hit."""
        both = np.isfinite(self.depths[refine]) & np.isfinite(self.exact_depth)
        with np.errstate(invalid="ignore"):
            return np.where(both, np.abs(self.depths[refine] - self.exact_depth) / self.voxel, np.nan)

    def lines(self) -> list[str]:
        out = []
        r = self.ray
        if r.bracket is not None:
            out.append(f"pixel {r.pixel}: first crossing of {r.iso:g} between t = {r.bracket[0]:.4f} and "
                       f"{r.bracket[1]:.4f}, converged hit t = {r.exact:.6f} (world units)")
            for method, est in r.estimates.items():
                errs = " ".join(f"{abs(e - r.exact) / self.voxel:.2g}" for e in est)
                out.append(f"{method}: |error| after 0..{len(est) - 1} steps (voxels): {errs}")
        else:
            out.append(f"pixel {r.pixel}: no crossing along the ray")
        for k in self.depths:
            e = self.error(k)
            out.append(f"refine {k}: depth error mean {np.nanmean(e):.3g}, max {np.nanmax(e):.3g} voxels "
                       f"over {int(np.sum(np.isfinite(e)))} pixels")
        return out


def trace_crossing(scene: Scene, px: int, py: int) -> RayCrossing:
    """The iso mode's samples along pixel ``(px, py)``'s ray and the refinement of its first crossing."""
    settings = scene.render
    if not (0 <= px < settings.width and 0 <= py < settings.height):
        raise SceneError(f"teach {NAME}: pixel ({px}, {py}) lies outside the {settings.width}x{settings.height} image")
    rays = camera_rays(scene, scene.world_step)
    index = py * settings.width + px
    one = _subset(rays, slice(index, index + 1))
    sample = volume_sampler(scene)
    state = iso_mode.mode_begin(scene, one, sample, refine=0)
    seen_s: list[float] = []
    seen_v: list[float] = []

    def observe(pieces: Any, values: np.ndarray, done: np.ndarray, used: np.ndarray) -> None:
        ok = state.sample_ok[0]
        seen_s.extend(state.sample_s[0][ok])
        seen_v.extend(values[0][ok])

    march(one, iso_mode, state, sample, 1, observe)
    offset = float(one.t_offset[0])
    s, v = np.array(seen_s), np.array(seen_v)
    hit = bool(one.hit[0])
    crossing = RayCrossing((px, py), offset + s, v, offset + float(one.s_near[0]) if hit else float("nan"),
                           offset + float(one.s_far[0]) if hit else float("nan"), None, None, None)
    isos = np.array([i.value for i in scene.isos])
    above = v[:, None] >= isos[None, :]
    change = above[:-1] != above[1:]
    if not change.any():
        return crossing
    j, k = (int(x[0]) for x in np.nonzero(change))  # first pair in ray order (then the first iso)
    iso = float(isos[k])
    a, b = np.array([s[j]]), np.array([s[j + 1]])
    va, vb = np.array([v[j]]), np.array([v[j + 1]])
    direction, origin = one.direction[0], one.origin[0]

    def value_at(x: np.ndarray) -> np.ndarray:
        return sample(origin[None, :] + x[:, None] * direction[None, :])

    exact = iso_mode.iso_refine(value_at, a, va, b, vb, np.array([iso]), 60, "bisection")[0]
    crossing.iso, crossing.bracket, crossing.exact = iso, (offset + s[j], offset + s[j + 1]), offset + exact
    for method in ("bisection", "secant"):
        crossing.estimates[method] = offset + np.array([
            iso_mode.iso_refine(value_at, a, va, b, vb, np.array([iso]), n, method)[0]
            for n in range(STEPS_SHOWN + 1)])
        points: list[float] = []

        def recording(x: np.ndarray, points: list[float] = points) -> np.ndarray:
            points.extend(x)
            return value_at(x)

        iso_mode.iso_refine(recording, a, va, b, vb, np.array([iso]), STEPS_SHOWN, method)
        crossing.evaluated[method] = offset + np.array(points)
    return crossing


def default_pixel(depth0: np.ndarray, exact: np.ndarray, step: float) -> tuple[int, int]:
    """A hit whose crossing lies well inside its bracket (refine-0 error between a quarter and three
    quarters of half a step), nearest the image centre; else the centre pixel."""
    both = np.isfinite(depth0) & np.isfinite(exact)
    with np.errstate(invalid="ignore"):
        err = np.where(both, np.abs(depth0 - exact), np.nan)
    inside = both & (err > 0.125 * step) & (err < 0.375 * step)
    h, w = exact.shape
    y, x = np.mgrid[0:h, 0:w]
    distance = np.where(inside, (x - w / 2) ** 2 + (y - h / 2) ** 2, np.inf)
    if not np.isfinite(distance).any():
        return w // 2, h // 2
    py, px = np.unravel_index(int(np.argmin(distance)), distance.shape)
    return int(px), int(py)


def compute(renderer: Renderer, scene: Scene, pixel: tuple[int, int] | None = None,
            refines: tuple[int, ...] = REFINES) -> Isosurface:
    if scene.render.mode != "iso":
        raise SceneError(f"teach {NAME}: needs [render] mode = \"iso\", the scene has {scene.render.mode!r}")
    scene = scene.with_render(adaptive=False, jitter=False)
    voxel = float(min(scene.volume.spacing))
    image = renderer.render(scene)
    exact = reference.render_outputs(scene).depth.astype(np.float64)
    depths = {k: renderer.render_outputs(scene.with_render(refine=k), depth=True).depth.astype(np.float64)
              for k in refines}
    if pixel is None:
        pixel = default_pixel(depths[0] if 0 in depths else depths[refines[0]], exact, scene.world_step)
    return Isosurface(scene, image, exact, depths, trace_crossing(scene, *pixel), voxel)


def draw(result: Isosurface) -> Any:
    plt = pyplot()
    from matplotlib.colors import LogNorm

    r, voxel = result.ray, result.voxel
    n = len(result.depths)
    fig = plt.figure(figsize=(4.2 * max(n, 4), 9.5), layout="constrained")
    grid = fig.add_gridspec(2, 4 * n)
    top = [fig.add_subplot(grid[0, i * (4 * n // 4):(i + 1) * (4 * n // 4)]) for i in range(4)]
    img, along, zoom, conv = top
    img.imshow(display(result.image), interpolation="nearest")
    img.plot([r.pixel[0]], [r.pixel[1]], marker="+", color="red", markersize=16, markeredgewidth=2)
    img.set_title(f"GPU render (refine {result.scene.render.refine}),\npixel {r.pixel} marked")
    img.set_xlabel("x (pixels)")
    img.set_ylabel("y (pixels)")
    sample = volume_sampler(result.scene)
    rays = camera_rays(result.scene, result.scene.world_step)
    i = r.pixel[1] * result.scene.render.width + r.pixel[0]
    origin, direction, offset = rays.origin[i], rays.direction[i], rays.t_offset[i]

    def field_at(t: np.ndarray) -> np.ndarray:
        return sample(origin[None, :] + (t - offset)[:, None] * direction[None, :])

    if np.isfinite(r.entry):
        t = np.linspace(r.entry, r.exit, 1500)
        along.plot(t, field_at(t), color="0.6", lw=1, label="field (reference reconstruction)")
    along.plot(r.t, r.v, ".", color="k", markersize=4,
               label=f"the iso mode's samples (step {result.scene.render.step:g})")
    for value in {i.value for i in result.scene.isos}:
        along.axhline(value, color="tab:orange", ls="--", lw=1)
    if r.bracket is not None:
        along.axvspan(*r.bracket, color="tab:red", alpha=0.25, label="first sign change")
    along.set_xlabel("t along the ray (world units)")
    along.set_ylabel("value (data units)")
    along.set_title("field along the ray (dashed: iso value);\nthe march stops at the first hit")
    along.legend(fontsize=8, loc="best")
    if r.bracket is not None:
        a, b = r.bracket
        t = np.linspace(a, b, 400)
        zoom.plot(t, field_at(t), color="0.5", lw=1.2)
        zoom.axhline(r.iso, color="tab:orange", ls="--", lw=1)
        zoom.axvline(r.exact, color="k", lw=1, label="converged hit")
        for method, colour, marker in (("bisection", "tab:blue", "o"), ("secant", "tab:green", "s")):
            pts = r.evaluated[method]
            zoom.plot(pts, field_at(pts), marker, color=colour, markersize=5, ls="none", label=f"{method} samples")
            for k, x in enumerate(pts[:5]):
                zoom.annotate(str(k + 1), (x, float(field_at(np.array([x]))[0])), fontsize=7, color=colour,
                              xytext=(3, 3), textcoords="offset points")
        zoom.set_xlim(a, b)
        zoom.set_xlabel("t (world units), the first bracket")
        zoom.set_ylabel("value (data units)")
        zoom.set_title("zoom on the bracket:\nwhere each method samples (numbered)")
        zoom.legend(fontsize=8)
        steps = np.arange(STEPS_SHOWN + 1)
        for method, colour in (("bisection", "tab:blue"), ("secant", "tab:green")):
            err = np.maximum(np.abs(r.estimates[method] - r.exact) / voxel, 1e-12)
            conv.semilogy(steps, err, "o-", color=colour, label=method)
        conv.semilogy(steps, (b - a) / voxel / 2.0 ** (steps + 1), ":", color="tab:blue", label="bracket / 2^(k+1)")
        conv.set_xlabel("refinement steps k")
        conv.set_ylabel("|hit − converged hit| (voxels)")
        conv.set_title("convergence of the hit\n(reference iso_refine)")
        conv.legend(fontsize=8)
        conv.grid(alpha=0.3, which="both")
    else:
        zoom.axis("off")
        conv.axis("off")
    errors = {k: result.error(k) for k in result.depths}
    finite = np.concatenate([e[np.isfinite(e)] for e in errors.values()])
    vmax = max(float(finite.max()) if len(finite) else 1.0, 1e-6)
    norm = LogNorm(vmin=max(vmax * 1e-5, 1e-7), vmax=vmax)
    for col, (k, e) in enumerate(errors.items()):
        ax = fig.add_subplot(grid[1, col * 4:(col + 1) * 4])
        im = ax.imshow(np.maximum(e, norm.vmin), norm=norm, cmap="magma", interpolation="nearest")
        ax.set_title(f"refine {k} ({result.scene.render.refine_method}): depth error\n"
                     f"mean {np.nanmean(e):.3g}, max {np.nanmax(e):.3g} voxels")
        ax.set_xlabel("x (pixels)")
        ax.set_ylabel("y (pixels)")
    fig.colorbar(im, ax=fig.axes[-n:], label="|GPU depth − converged reference depth| (voxels, log)", shrink=0.9)
    fig.suptitle("Isosurfaces: the first sign change, refined; depth error against the converged hit")
    return fig
