"""One camera ray of the reference integrator, recorded sample by sample (mode dvr).

The ray is the pixel's ray of :func:`.raycast.camera_rays`, marched by the
same :func:`.march.march` and ``modes/dvr`` hooks as a whole image, one
piece per step (``chunk = 1``) with an observer that copies the mode's state
after each piece.  So the per-piece opacity and the accumulated colour and
opacity are the integrator's own numbers, not a re-derivation; the teaching
figures (:mod:`glvol.teach`) plot them.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from .. import limits
from ..errors import SceneError, UnsupportedError
from ..features import features_for
from ..scene import Scene
from ..support import check_reference_supported
from .march import Pieces, Rays, march
from .modes import MODULES
from .raycast import camera_rays, volume_sampler


@dataclass(frozen=True)
class RayTrace:
    """The pieces of one ray, front first; distances in world units from the ray origin.

    ``t`` where each piece was sampled, ``sa``/``sb`` its ends, ``piece`` its
    length; ``value`` the sampled data value; ``tf`` the TF's straight RGBA
    there (``a`` per ``reference_step``); ``alpha`` the piece's opacity as
    composited (after opacity correction; 0 for a piece not composited);
    ``color`` / ``opacity`` the accumulated premultiplied colour and A after
    the piece; ``used`` the pieces the GPU's step counter counts.
    ``entry``/``exit`` bound the interval; ``terminated`` is the distance at
    which early termination stopped the ray (None if it ran to the exit).
    ``final`` is the pixel's RGBA (the background composited, as rendered).
    """

    pixel: tuple[int, int]
    t: np.ndarray
    sa: np.ndarray
    sb: np.ndarray
    piece: np.ndarray
    value: np.ndarray
    tf: np.ndarray
    alpha: np.ndarray
    color: np.ndarray
    opacity: np.ndarray
    used: np.ndarray
    entry: float
    exit: float
    terminated: float | None
    final: np.ndarray


def trace_ray(scene: Scene, px: int, py: int, *, step: float | None = None) -> RayTrace:
    """Trace pixel ``(px, py)`` (column, row; row 0 at the top) of ``scene`` in mode dvr.

    With ``[render] samples`` > 1 (jittered passes averaged) this is pass 0's ray.
    """
    settings = scene.render
    if settings.mode != "dvr":
        raise UnsupportedError(f"trace: a ray is traced in mode dvr only, the scene has mode {settings.mode!r}")
    if not (0 <= px < settings.width and 0 <= py < settings.height):
        raise SceneError(f"trace: pixel ({px}, {py}) lies outside the {settings.width}x{settings.height} image")
    check_reference_supported(scene, features_for(scene))
    mode = MODULES["dvr"]
    dt = (settings.step if step is None else step) * float(min(scene.volume.spacing))
    rays = camera_rays(scene, dt)
    index = py * settings.width + px
    one = _subset(rays, slice(index, index + 1))
    sample = volume_sampler(scene)
    state = mode.mode_begin(scene, one, sample)
    rows: list[tuple] = []

    def observe(pieces: Pieces, values: np.ndarray, done: np.ndarray, used: np.ndarray) -> None:
        s = mode.sample_position(state, pieces)[0, 0]
        if pieces.in_range[0, 0]:  # march's last step looks one piece past the range
            rows.append((s, pieces.sa[0, 0], pieces.sb[0, 0], pieces.piece[0, 0], values[0, 0], bool(used[0, 0]),
                         state.color[0].copy(), float(state.transmittance[0]), bool(done[0])))

    march(one, mode, state, sample, 1, observe)
    offset = float(one.t_offset[0])
    n = len(rows)
    column = [np.array([r[i] for r in rows]) for i in range(6)] if n else [np.zeros(0)] * 6
    s, sa, sb, piece, value, used = column
    color = np.array([r[6] for r in rows]).reshape(n, 3)
    transmittance = np.array([r[7] for r in rows])
    before = np.concatenate([[1.0], transmittance[:-1]])
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = np.where(before > 0, 1.0 - transmittance / before, 0.0)
    stopped = [i for i, r in enumerate(rows) if r[8]]
    rgba, _ = mode.mode_end(state)
    final = rgba[0].copy()
    if settings.background is not None:  # raycast.finish: the background composited last
        final[:3] += (1.0 - final[3]) * np.asarray(settings.background)
        final[3] = 1.0
    hit = bool(one.hit[0])
    return RayTrace(
        pixel=(px, py), t=offset + s, sa=offset + sa, sb=offset + sb, piece=piece, value=value,
        tf=scene.transfer.evaluate(value).reshape(n, 4), alpha=alpha, color=color, opacity=1.0 - transmittance,
        used=used.astype(bool), entry=offset + float(one.s_near[0]) if hit else float("nan"),
        exit=offset + float(one.s_far[0]) if hit else float("nan"),
        terminated=offset + float(sb[stopped[0]]) if stopped else None, final=final,
    )


@dataclass(frozen=True)
class CompositedPieces:
    """Some rays' pieces as composited (mode dvr): ``alpha`` (rays, n) and premultiplied ``emitted``
    (rays, n, 3), the piece's own ``alpha_i c_i`` (0 past a ray's last piece), front first;
    ``front_to_back`` the reference's own accumulated RGBA per ray (rays, 4), before the background."""

    alpha: np.ndarray
    emitted: np.ndarray
    front_to_back: np.ndarray


PIECES_BLOCK_BYTES = 1 << 27  # what one block of recorded pieces may hold (128 MiB)


def composited_pieces(scene: Scene, rows: slice | None = None) -> CompositedPieces:
    """The pieces of the rays ``rows`` (all pixels, row-major; default all), recorded from the
    reference's march (``chunk = 1``).

    Each piece's opacity is ``1 - T_after / T_before`` and its premultiplied
    colour ``(C_after - C_before) / T_before``, read from the mode's state.
    """
    rays, sample = _dvr_rays(scene)
    part = _subset(rays, slice(0, rays.count) if rows is None else rows)
    n = _max_pieces(part)
    alpha = np.zeros((part.count, n))
    emitted = np.zeros((part.count, n, 3))
    mode = MODULES["dvr"]
    state = mode.mode_begin(scene, part, sample)
    march(part, mode, state, sample, 1, _PieceRecorder(state, alpha, emitted))
    return CompositedPieces(alpha, emitted, mode.mode_end(state)[0])


def back_to_front(pieces: CompositedPieces) -> np.ndarray:
    """The same pieces composited back to front: ``C = alpha_i c_i + (1 - alpha_i) C``, last piece first."""
    count, n = pieces.alpha.shape
    color, opacity = np.zeros((count, 3)), np.zeros(count)
    for i in range(n - 1, -1, -1):
        a = pieces.alpha[:, i]
        color = pieces.emitted[:, i] + (1.0 - a)[:, None] * color
        opacity = a + (1.0 - a) * opacity
    return np.concatenate([color, opacity[:, None]], axis=1)


def both_orders(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Every pixel's ray composited front to back (the reference's own sum) and back to front
    (:func:`back_to_front` of its recorded pieces): two (rays, 4) arrays, before the background.

    Rays are recorded in blocks of at most :data:`PIECES_BLOCK_BYTES`, so the
    memory does not grow with the image.  With ``[render] samples`` > 1, pass 0's rays.
    """
    rays, _ = _dvr_rays(scene)
    per_ray = 32 * _max_pieces(rays)  # alpha and emitted, float64
    block = max(1, min(rays.count, PIECES_BLOCK_BYTES // per_ray))
    f2b, b2f = np.zeros((rays.count, 4)), np.zeros((rays.count, 4))
    for start in range(0, rays.count, block):
        rows = slice(start, min(rays.count, start + block))
        pieces = composited_pieces(scene, rows)
        f2b[rows], b2f[rows] = pieces.front_to_back, back_to_front(pieces)
    return f2b, b2f


def _dvr_rays(scene: Scene) -> tuple[Rays, Any]:
    if scene.render.mode != "dvr":
        raise UnsupportedError(f"trace: pieces are recorded in mode dvr only, the scene has mode {scene.render.mode!r}")
    check_reference_supported(scene, features_for(scene))
    limits.check_reference(scene)
    return camera_rays(scene, scene.world_step), volume_sampler(scene)


def _max_pieces(rays: Rays) -> int:
    pieces = np.where(rays.hit, rays.n_last - rays.n_first + 1, 0)
    return int(pieces.max(initial=0)) + 1  # march's last step looks one piece past the range


class _PieceRecorder:
    """A march observer: each step's opacity and premultiplied colour per ray, from the state's change."""

    def __init__(self, state: Any, alpha: np.ndarray, emitted: np.ndarray) -> None:
        self.state, self.alpha, self.emitted, self.step = state, alpha, emitted, 0
        self.t, self.c = state.transmittance.copy(), state.color.copy()

    def __call__(self, pieces: Pieces, values: np.ndarray, done: np.ndarray, used: np.ndarray) -> None:
        ids = pieces.rays
        before_t, before_c = self.t[ids], self.c[ids]
        after_t, after_c = self.state.transmittance[ids], self.state.color[ids]
        with np.errstate(divide="ignore", invalid="ignore"):
            self.alpha[ids, self.step] = np.where(before_t > 0, 1.0 - after_t / before_t, 0.0)
            self.emitted[ids, self.step] = np.where(before_t[:, None] > 0, (after_c - before_c) / before_t[:, None],
                                                    0.0)
        self.t[ids], self.c[ids] = after_t, after_c
        self.step += 1


def _subset(rays: Rays, rows: slice) -> Rays:
    return Rays(**{f.name: (getattr(rays, f.name) if f.name == "dt" else getattr(rays, f.name)[rows])
                   for f in fields(Rays)})
