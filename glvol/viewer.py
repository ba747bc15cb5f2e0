"""The interactive viewer: ``glvol view SCENE.toml``.

A GLFW window (OpenGL 4.5 core, made with EGL where possible so that it
can share a process with headless EGL renderers; GLX otherwise) whose
moderngl context is handed to a
:class:`~glvol.renderer.Renderer`; the renderer draws the scene into its own
float framebuffer exactly as ``glvol render`` does, and a small display
pass (``glsl/display.vert`` / ``display.frag``) shows that image in the
window, composited over black and sRGB-encoded like the PNG writer.

Camera: a **turntable** around the target: horizontal drags turn about the
scene's ``up`` vector, vertical drags change the elevation (stopping 1
degree short of the poles, so ``up`` stays valid).  Left drag orbits,
right drag (or shift + left) pans in the image plane, the wheel (or middle
drag) zooms: the distance to the target (perspective) or the ortho height
scales by 0.9 per wheel notch.  Progressive quality: while the camera moves
(and for 0.2 s after) frames use twice the step and half the resolution.

Keys (also printed by ``H``)::

    1..5 / M   mode dvr, mip, minip, average, iso / cycle modes
    + / -      step size x 1/1.25 / x 1.25 (smaller step = finer)
    [ / ]      iso value down / up by 2 % of the data range
    T          next transfer-function preset (scene TF first)
    K          next empty-space-skipping setting
    L          toggle gradient shading (dvr)
    R          reset the camera
    F / V      teach mode: the next lecture figure of this scene (glvol teach) / back to the view
    P          screenshot: glvol-shot-NNN.png in the working folder
    S          save the view as a scene: glvol-view-NNN.toml
    H          print this help;  Q / Esc  close

A setting this build cannot render (``UnsupportedError``) is undone and
its message shown in the title.

Bricked volumes (``[render] brick_size``, or an axis over the texture limit):
until every brick the classification occupies is resident on the GPU, the
window shows a coarse level in one texture (:func:`glvol.levels.preview_level`:
the store's OME-Zarr pyramid or one built by 2x downsampling) and its title
says ``coarse level k``; between frames up to STREAM_BRICKS bricks are
uploaded (within ``[render] memory_budget``), and once they are all resident
(or the budget is full) the full level is drawn.  The streaming is
:class:`glvol.viewer_streaming.BrickStream`; docs/viewer.md.

Scripted runs (tests, demos): ``run(scene, frames=N, screenshot=PNG,
events=JSON)`` opens a real window, renders N frames, saves the window's
pixels of the last one and exits.  The events file is a JSON list of
objects applied before the frame they name, through the same handlers the
GLFW callbacks call::

    {"frame": 2, "type": "key", "key": "M"}               # key name as in GLFW (KEY_M)
    {"frame": 3, "type": "drag", "from": [10, 10], "to": [50, 10],
     "button": "left", "mods": ["shift"]}                 # press, move, release
    {"frame": 4, "type": "scroll", "dy": 1.0}
    {"frame": 5, "type": "resize", "size": [80, 60]}      # window size, screen coords
    {"frame": 6, "type": "close"}

In scripted runs the clock is virtual (frame / 30 s), so the progressive
quality switches at the same frame every time.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import moderngl
import numpy as np

from . import image_files, levels, presets
from .errors import GlvolError
from .navigation import orbit, pan, zoom
from .renderer import Renderer
from .scene import MODES, SKIPPING, IsoSurface, Scene
from .shaders import glsl_dir
from .support import check_viewer_supported
from .viewer_events import BUTTONS, MODS, Event, load_events
from .viewer_streaming import SCRIPT_RANGE_STEPS, STREAM_BRICKS, STREAM_SECONDS, BrickStream, level_scene

__all__ = ["PROGRESSIVE_PASSES", "SCRIPT_RANGE_STEPS", "STREAM_BRICKS", "STREAM_SECONDS", "Viewer",
           "figure_pixels", "level_scene", "run"]

ZOOM_PER_PIXEL = 0.01       # middle drag: notches per pixel (down = closer)
STEP_FACTOR = 1.25
ISO_FRACTION = 0.02
SETTLE_SECONDS = 0.2        # full quality once the camera rests this long
COARSE_STEP = 2.0           # while moving: step x 2 ...
COARSE_SCALE = 0.5          # ... and resolution x 1/2
PROGRESSIVE_PASSES = 8      # jitter on and still: refine to this many passes (or [render] samples)
TEACH_SIZE = 128            # teach mode: the figures' renders, longer image side in pixels
MIN_FIGURE_DPI = 24         # teach mode: smallest dpi a figure is drawn at (fonts stay valid)
SCRIPT_FPS = 30.0

HELP = __doc__.split("Keys (also printed by ``H``)::")[1].split("A setting this")[0]


def figure_pixels(fig: Any, width: int, height: int) -> np.ndarray:
    """A matplotlib figure drawn to fit ``width`` x ``height`` pixels with its own aspect and
    layout (the dpi scales, down to MIN_FIGURE_DPI: a smaller window shows the figure's
    centre), centred on black: (height, width, 3) uint8 sRGB.  Closes it."""
    from .teach.common import pyplot

    try:
        w_in, h_in = fig.get_size_inches()
        fig.set_dpi(max(MIN_FIGURE_DPI, min(width / w_in, height / h_in)))
        fig.canvas.draw()
        drawn = np.asarray(fig.canvas.buffer_rgba())[..., :3]
    finally:
        pyplot().close(fig)
    h, w = min(drawn.shape[0], height), min(drawn.shape[1], width)
    sy, sx = (drawn.shape[0] - h) // 2, (drawn.shape[1] - w) // 2
    out = np.zeros((height, width, 3), np.uint8)
    y0, x0 = (height - h) // 2, (width - w) // 2
    out[y0:y0 + h, x0:x0 + w] = drawn[sy:sy + h, sx:sx + w]
    return out


_GL_TYPES = tuple(
    getattr(moderngl, name)
    for name in ("Buffer", "Texture", "Texture3D", "TextureArray", "TextureCube", "Framebuffer",
                 "Renderbuffer", "Program", "VertexArray", "Sampler", "Query", "ComputeShader", "Scope")
    if hasattr(moderngl, name)
)


def _release_leftovers(ctx: moderngl.Context) -> int:
    """Release and count GL objects of ``ctx`` that are still alive (a leak).

    Looks at every live moderngl object of this context, plus those
    dropped without ``release()`` (``gc_mode = "context_gc"`` collects
    them in ``ctx.objects``); framebuffer 0 (the window) is not an object.
    """
    import gc

    gc.collect()
    leaked = 0
    for obj in gc.get_objects():
        if isinstance(obj, _GL_TYPES) and getattr(obj, "ctx", None) is ctx:
            if type(obj.mglo).__name__ != "InvalidObject" and getattr(obj, "glo", 1) != 0:
                leaked += 1
                obj.release()
    for mglo in list(ctx.objects):
        if type(mglo).__name__ != "InvalidObject":
            leaked += 1
            mglo.release()
    ctx.objects.clear()
    return leaked


class _GlfwLoader:
    """moderngl's loader for the window context: GL entry points from GLFW
    (eglGetProcAddress for an EGL window context), and ``with ctx:`` /
    ``ctx.__enter__()`` (what Renderer.make_current calls) makes the window's
    context current."""

    def __init__(self, glfw: Any, window: Any) -> None:
        self._glfw = glfw
        self._window = window

    def load_opengl_function(self, name: str) -> int:
        return self._glfw.get_proc_address(name) or 0

    def __enter__(self) -> None:
        if self._window is not None:
            self._glfw.make_context_current(self._window)

    def __exit__(self, *exc: object) -> None:
        pass

    def release(self) -> None:
        """The window owns the context; GLFW destroys it with the window."""
        self._window = None


class Viewer:
    """One window, its GL context, a :class:`Renderer` on it and the display pass.

    ``release()`` frees every GL object (display program, vertex array,
    texture, the renderer's objects), then the context and the window; it is
    safe to call twice.
    """

    def __init__(self, scene: Scene, *, title: str = "glvol", scripted: bool = False) -> None:
        import glfw

        self._glfw = glfw
        self._window = None
        self._released = False
        # Errors are read with glfw.get_error() and reported as GlvolError,
        # not printed as Python warnings.
        glfw.ERROR_REPORTING = "ignore"
        if not glfw.init():
            description = glfw.get_error()[1] if hasattr(glfw, "get_error") else None
            if isinstance(description, bytes):
                description = description.decode(errors="replace")
            raise GlvolError(
                "viewer: cannot initialise GLFW (no display? set DISPLAY or run under xvfb-run)"
                + (f": {description}" if description else "")
            )
        try:
            glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 4)
            glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 5)
            glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
            glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
            glfw.window_hint(glfw.DOUBLEBUFFER, True)
            # EGL first: a process may also hold headless EGL renderers, and
            # under Mesa a GLX context cannot be made current after EGL was
            # used (X error BadAccess).  Native (GLX) if EGL gives no window.
            window = None
            for api in (glfw.EGL_CONTEXT_API, glfw.NATIVE_CONTEXT_API):
                glfw.window_hint(glfw.CONTEXT_CREATION_API, api)
                window = glfw.create_window(scene.render.width, scene.render.height, title, None, None)
                if window:
                    break
            if not window:
                raise GlvolError("viewer: cannot create a window with an OpenGL 4.5 core context")
            self._window = window
            glfw.make_context_current(window)
            glfw.swap_interval(0 if scripted else 1)
            moderngl.init_context(_GlfwLoader(glfw, window))
            self.ctx = moderngl.get_context()
            if self.ctx.version_code < 450:
                raise GlvolError(f"viewer: got OpenGL {self.ctx.version_code}, need 450 (4.5 core)")
            # Objects dropped without release() are collected here, so
            # release() can prove that nothing was leaked.
            self.ctx.gc_mode = "context_gc"
            self.renderer = Renderer(ctx=self.ctx)
            root = glsl_dir()
            self._program = self.ctx.program(
                vertex_shader=(root / "display.vert").read_text(encoding="utf-8"),
                fragment_shader=(root / "display.frag").read_text(encoding="utf-8"),
            )
            self._vao = self.ctx.vertex_array(self._program, [])
            self._texture: moderngl.Texture | None = None
        except BaseException:
            self.release()
            raise

        self.scripted = scripted
        self.brick_stream = BrickStream(self.renderer, scripted=scripted)  # a bricked volume's bricks, coarse level
        self.initial = scene
        self.scene = scene            # what the user asked for
        self.good = scene             # the last scene that rendered
        self.up = np.asarray(scene.camera.up, dtype=np.float64)
        self.message = ""             # the last note or refusal (UnsupportedError)
        self.status = ""              # the last file written
        self.frame_index = 0
        self.frame_ms = 0.0
        self.full_quality = False     # did the last render use the full settings?
        self.passes = 0               # jittered passes in the displayed full-quality image
        self._mean: np.ndarray | None = None
        self._shown: np.ndarray | None = None
        self.figure: str | None = None  # teach mode: the glvol.teach figure shown instead of the view
        self.last_motion = -math.inf
        self.dirty = True
        self.closing = False
        self.screenshot_requests: list[Path] = []
        self.saved: list[Path] = []
        self._buttons: set[int] = set()
        self._mods = 0
        self._cursor: tuple[float, float] | None = None
        scene_tf = scene.transfer is not None or scene.transfer2d is not None
        self._tf_names = (("scene",) if scene_tf else ()) + presets.NAMES
        self._tf_index = 0
        self._skip_index = SKIPPING.index(scene.render.skipping)
        self._counters = {"shot": 0, "view": 0}

        glfw.set_key_callback(window, self.on_key)
        glfw.set_mouse_button_callback(window, self.on_mouse_button)
        glfw.set_cursor_pos_callback(window, self.on_cursor_pos)
        glfw.set_scroll_callback(window, self.on_scroll)
        glfw.set_framebuffer_size_callback(window, self.on_framebuffer_size)
        glfw.set_window_refresh_callback(window, lambda w: self._mark_dirty())
        width, height = glfw.get_framebuffer_size(window)
        self.on_framebuffer_size(window, width, height)

    # ------------------------------------------------------------------ lifetime

    def release(self) -> int:
        """Release every GL object, the context and the window.

        Returns the number of GL objects that were found unreleased (and
        released now): 0 unless there is a bug.
        """
        if self._released:
            return 0
        self._released = True
        leaked = 0
        if self._window is not None:
            self._glfw.make_context_current(self._window)  # release in our own context
        if hasattr(self, "ctx"):
            for name in ("_texture", "_vao", "_program"):
                obj = getattr(self, name, None)
                if obj is not None:
                    obj.release()
                    setattr(self, name, None)
            if hasattr(self, "renderer"):
                self.renderer.release()  # never releases the context it was handed
            leaked = _release_leftovers(self.ctx)
            self.ctx.release()
        if self._window is not None:
            self._glfw.destroy_window(self._window)
            self._window = None
        self._glfw.terminate()
        return leaked

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    # ------------------------------------------------------------------ state

    def now(self) -> float:
        """Seconds: virtual (frame / 30) in scripted runs, wall clock otherwise."""
        return self.frame_index / SCRIPT_FPS if self.scripted else time.monotonic()

    def _mark_dirty(self) -> None:
        self.dirty = True

    def _moved(self) -> None:
        self.last_motion = self.now()
        self.dirty = True

    def set_scene(self, scene: Scene, note: str = "") -> None:
        self.scene = scene
        self.message = note
        self.dirty = True

    @property
    def window_size(self) -> tuple[int, int]:
        return self._glfw.get_window_size(self._window)

    @property
    def moving(self) -> bool:
        return bool(self._buttons) or self.now() - self.last_motion < SETTLE_SECONDS

    # ------------------------------------------------------------------ input

    def on_key(self, window: Any, key: int, scancode: int, action: int, mods: int) -> None:
        glfw = self._glfw
        if action not in (glfw.PRESS, glfw.REPEAT):
            return
        s = self.scene
        r = s.render
        if key in (glfw.KEY_ESCAPE, glfw.KEY_Q):
            self.closing = True
        elif glfw.KEY_1 <= key <= glfw.KEY_5:
            self.set_mode(MODES[key - glfw.KEY_1])
        elif key == glfw.KEY_M:
            self.set_mode(MODES[(MODES.index(r.mode) + 1) % len(MODES)])
        elif key in (glfw.KEY_EQUAL, glfw.KEY_KP_ADD):
            self.set_scene(s.with_render(step=r.step / STEP_FACTOR))
        elif key in (glfw.KEY_MINUS, glfw.KEY_KP_SUBTRACT):
            self.set_scene(s.with_render(step=r.step * STEP_FACTOR))
        elif key in (glfw.KEY_LEFT_BRACKET, glfw.KEY_RIGHT_BRACKET):
            self.move_iso(-1 if key == glfw.KEY_LEFT_BRACKET else 1)
        elif key == glfw.KEY_T:
            self.next_preset()
        elif key == glfw.KEY_K:
            self._skip_index = (self._skip_index + 1) % len(SKIPPING)
            self.set_scene(s.with_render(skipping=SKIPPING[self._skip_index]))
        elif key == glfw.KEY_L:
            self.set_scene(s.with_render(shading=not r.shading))
        elif key == glfw.KEY_R:
            self.set_scene(s.replace(camera=self.initial.camera), "camera reset")
            self._moved()
        elif key == glfw.KEY_P:
            self._counters["shot"] += 1
            self.screenshot_requests.append(Path(f"glvol-shot-{self._counters['shot']:03d}.png"))
            self.dirty = True
        elif key == glfw.KEY_S:
            self._counters["view"] += 1
            path = Path(f"glvol-view-{self._counters['view']:03d}.toml")
            self.save_view(path)
        elif key == glfw.KEY_F:
            self.next_figure()
        elif key == glfw.KEY_V and self.figure is not None:
            self.figure = None
            self.dirty = True
        elif key == glfw.KEY_H:
            print(HELP, file=sys.stderr)

    def on_mouse_button(self, window: Any, button: int, action: int, mods: int) -> None:
        if action == self._glfw.PRESS:
            self._buttons.add(button)
            self._mods = mods
            self._cursor = self._glfw.get_cursor_pos(window) if not self.scripted else self._cursor
        else:
            self._buttons.discard(button)
        self._moved()

    def on_cursor_pos(self, window: Any, x: float, y: float) -> None:
        previous, self._cursor = self._cursor, (x, y)
        if previous is None or not self._buttons:
            return
        dx, dy = x - previous[0], y - previous[1]
        camera = self.scene.camera
        shift = bool(self._mods & MODS["shift"])
        if 1 in self._buttons or (0 in self._buttons and shift):
            camera = pan(camera, dx, dy, self.window_size[1])
        elif 0 in self._buttons:
            camera = orbit(camera, dx, dy, self.up)
        elif 2 in self._buttons:
            camera = zoom(camera, dy * ZOOM_PER_PIXEL)
        self.scene = self.scene.replace(camera=camera)
        self._moved()

    def on_scroll(self, window: Any, dx: float, dy: float) -> None:
        self.scene = self.scene.replace(camera=zoom(self.scene.camera, dy))
        self._moved()

    def on_framebuffer_size(self, window: Any, width: int, height: int) -> None:
        if width > 0 and height > 0:  # 0 x 0 while minimised
            self.scene = self.scene.with_render(width=width, height=height)
            self.good = self.good.with_render(width=width, height=height)
            self.dirty = True

    # ------------------------------------------------------------------ actions

    def set_mode(self, mode: str) -> None:
        s = self.scene
        if mode == "iso" and not s.isos:
            lo, hi = s.volume.value_range
            s = s.replace(isos=(IsoSurface(value=0.5 * (lo + hi)),))
        if mode != "iso" and s.transfer is None and s.transfer2d is None:
            s = s.replace(transfer=presets.preset("ramp", s.volume))
        self.set_scene(s.with_render(mode=mode))

    def move_iso(self, direction: int) -> None:
        s = self.scene
        lo, hi = s.volume.value_range
        delta = direction * ISO_FRACTION * (hi - lo if hi > lo else 1.0)
        if s.isos:
            first = replace(s.isos[0], value=s.isos[0].value + delta)
            isos = (first, *s.isos[1:])
        else:
            isos = (IsoSurface(value=0.5 * (lo + hi) + delta),)
        self.set_scene(s.replace(isos=isos))

    def next_preset(self) -> None:
        self._tf_index = (self._tf_index + 1) % len(self._tf_names)
        name = self._tf_names[self._tf_index]
        if name == "scene":  # the scene's own TF: [transfer] or [transfer2d]
            scene = self.scene.replace(transfer=self.initial.transfer, transfer2d=self.initial.transfer2d)
        else:
            scene = self.scene.replace(transfer=presets.preset(name, self.scene.volume), transfer2d=None)
        self.set_scene(scene, f"tf {name}")

    def save_view(self, path: Path) -> Path:
        """Save the current view (camera and settings, full quality) as a scene file."""
        size = self.scene.render
        scene = self.good.replace(camera=self.scene.camera).with_render(width=size.width, height=size.height)
        scene.save(path)
        self.saved.append(path)
        self.status = f"saved {path}"
        self.dirty = True
        return path

    # ------------------------------------------------------------------ drawing

    def _render_scene(self, scene: Scene) -> np.ndarray:
        return self.renderer.render(self.brick_stream.frame_scene(scene))  # type: ignore[return-value]

    # ------------------------------------------------------------------ streaming bricks (BrickStream)

    @property
    def shown_level(self) -> levels.Level | None:
        """The level drawn in the last frame (None: the full level)."""
        return self.brick_stream.shown_level

    @property
    def stream(self) -> dict[str, Any] | None:
        """The last :meth:`BrickPass.prefetch` counts of the current scene's bricks."""
        return self.brick_stream.stream

    @property
    def range_budget(self) -> dict[str, Any]:
        """How long the range pass of a bricked volume runs between two frames."""
        return self.brick_stream.range_budget

    @range_budget.setter
    def range_budget(self, budget: dict[str, Any]) -> None:
        self.brick_stream.range_budget = budget

    @property
    def streaming(self) -> bool:
        """A coarse level is shown and bricks are still to stream in."""
        return self.brick_stream.streaming

    def stream_step(self) -> None:
        """Between frames: stream more bricks while a coarse level is shown; once all are
        resident, the next frame draws the full level."""
        try:
            if self.brick_stream.step(self.good):
                self.dirty = True
        except GlvolError:  # e.g. a budget that holds no brick: keep the coarse level, say why
            self.message = self.brick_stream.error

    def render_frame(self) -> None:
        """Render (if anything changed) and display one frame; swap buffers."""
        glfw = self._glfw
        glfw.make_context_current(self._window)  # another context may have been used meanwhile
        start = time.perf_counter()
        coarse = self.moving
        # a still jittered view is refined pass by pass instead of being rendered again
        still_jittered = self.full_quality and not self.dirty and not coarse and self.scene.render.jitter
        need = self.dirty or (not coarse and not self.full_quality) or (self.scripted and not still_jittered)
        if not need and self.refining:
            self._refine()
            need = True
        elif need:
            scene = self.scene
            if coarse:
                r = scene.render
                scene = scene.with_render(
                    step=r.step * COARSE_STEP,
                    width=max(1, round(r.width * COARSE_SCALE)),
                    height=max(1, round(r.height * COARSE_SCALE)),
                )
            try:
                if self.figure is not None and not coarse:
                    width, height = glfw.get_framebuffer_size(self._window)
                    try:
                        image = self.figure_image(width, height)
                    except GlvolError as exc:  # e.g. a figure for another mode: say so, show the view
                        self.message = f"teach {self.figure}: " + " ".join(str(exc).split())
                        self.figure = None
                        image = self._render_scene(scene)
                else:
                    image = self._render_scene(scene)
                self.good = self.scene
            except GlvolError as exc:  # UnsupportedError among others: undo the change
                if self.scene is self.good:
                    raise
                self.message = " ".join(str(exc).split())
                self.scene = self.good = self.good.replace(camera=self.scene.camera)
                self.dirty = True
                return self.render_frame()
            self._upload(image)
            self._shown = image
            self.full_quality = not coarse
            self.passes = 0 if coarse else self.scene.render.samples
            self._mean = None
            self.dirty = False
        width, height = glfw.get_framebuffer_size(self._window)
        screen = self.ctx.screen
        screen.use()
        screen.viewport = (0, 0, width, height)
        self.ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND | moderngl.CULL_FACE)
        screen.clear(0.0, 0.0, 0.0, 1.0)
        if self._texture is not None:
            self._texture.use(0)
            self._program["u_image"].value = 0
            self._vao.render(moderngl.TRIANGLES, vertices=3)
        for path in self.screenshot_requests:
            self.write_screenshot(path)
        self.screenshot_requests.clear()
        self.ctx.finish()
        if need:
            self.frame_ms = 1000.0 * (time.perf_counter() - start)
        glfw.swap_buffers(self._window)
        self._update_title(coarse)
        error = self.ctx.error
        if error != "GL_NO_ERROR":
            raise GlvolError(f"viewer: OpenGL error after a frame: {error}")

    def next_figure(self) -> None:
        """Teach mode: step to the next figure of :data:`glvol.teach.FIGURES` (after the last, the view)."""
        from . import teach

        names = list(teach.FIGURES)
        index = names.index(self.figure) + 1 if self.figure is not None else 0
        self.figure = names[index] if index < len(names) else None
        self.dirty = True

    def figure_image(self, width: int, height: int) -> np.ndarray:
        """The current teach figure of this scene, drawn at ``width`` x ``height`` pixels by the
        same code as ``glvol teach`` (renders at TEACH_SIZE), as premultiplied linear RGBA."""
        from . import teach
        from .transfer import srgb_to_linear

        module = teach.figure(self.figure)
        result = module.compute(self.renderer, teach.scene_for(self.figure, self.scene, TEACH_SIZE))
        pixels = figure_pixels(module.draw(result), width, height).astype(np.float64) / 255.0
        rgba = np.ones(pixels.shape[:2] + (4,), np.float32)
        rgba[..., :3] = srgb_to_linear(pixels)  # the display pass encodes sRGB again
        return rgba

    @property
    def refining(self) -> bool:
        """A still, full-quality, jittered view that has not yet all its passes."""
        r = self.scene.render
        return (self.full_quality and not self.dirty and not self.moving and r.jitter and self.figure is None
                and self.shown_level is None and self.passes < max(r.samples, PROGRESSIVE_PASSES))

    def _refine(self) -> None:
        """Progressive refinement: one more jittered pass, averaged into the shown image
        (after n passes it is exactly the ``samples = n`` render)."""
        scene = self.scene.with_render(samples=1)
        image = self.renderer.render_outputs(scene, first_pass=self.passes).color.astype(np.float64)
        if self._mean is None:
            self._mean = self._shown.astype(np.float64)
        self._mean = (self._mean * self.passes + image) / (self.passes + 1)
        self.passes += 1
        self._upload(self._mean.astype(np.float32))

    def _upload(self, image: np.ndarray) -> None:
        height, width = image.shape[:2]
        tex = self._texture
        if tex is None or tex.size != (width, height):
            if tex is not None:
                tex.release()
            tex = self.ctx.texture((width, height), 4, dtype="f4")
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = False
            self._texture = tex
        tex.write(np.ascontiguousarray(image, dtype=np.float32).tobytes())

    def window_pixels(self) -> np.ndarray:
        """The window's back buffer as (H, W, 3) uint8 sRGB, row 0 at the top.

        Read with plain ``glReadPixels`` from framebuffer 0 / ``GL_BACK``:
        moderngl's ``screen.read`` selects a colour attachment as read
        buffer, which the default framebuffer rejects (GL_INVALID_OPERATION).
        """
        width, height = self._glfw.get_framebuffer_size(self._window)
        gl = self._gl_functions()
        pixels = np.zeros((height, width, 3), dtype=np.uint8)
        gl["glBindFramebuffer"](0x8CA8, 0)  # GL_READ_FRAMEBUFFER
        gl["glReadBuffer"](0x0405)  # GL_BACK
        gl["glPixelStorei"](0x0D05, 1)  # GL_PACK_ALIGNMENT
        gl["glReadPixels"](0, 0, width, height, 0x1907, 0x1401, pixels.ctypes.data)  # GL_RGB, UNSIGNED_BYTE
        return np.ascontiguousarray(pixels[::-1])  # GL rows run bottom-up

    def _gl_functions(self) -> dict[str, Any]:
        import ctypes

        if not hasattr(self, "_gl"):
            u, i, p = ctypes.c_uint, ctypes.c_int, ctypes.c_void_p
            signatures = {
                "glBindFramebuffer": (u, u),
                "glReadBuffer": (u,),
                "glPixelStorei": (u, i),
                "glReadPixels": (i, i, i, i, u, u, p),
            }
            self._gl = {}
            for name, args in signatures.items():
                address = self._glfw.get_proc_address(name)
                if not address:
                    raise GlvolError(f"viewer: the GL context has no {name}")
                self._gl[name] = ctypes.CFUNCTYPE(None, *args)(address)
        return self._gl

    def write_screenshot(self, path: Path) -> None:
        image_files.write_png8(path, self.window_pixels())
        self.status = f"wrote {path}"

    def _update_title(self, coarse: bool) -> None:
        r = self.scene.render
        parts = [f"glvol {r.mode}", f"{r.width}x{r.height}", f"step {r.step:.3g}"]
        parts.append(f"tf {self._tf_names[self._tf_index]}")
        if r.mode == "iso" and self.scene.isos:
            parts.append(f"iso {self.scene.isos[0].value:.4g}")
        parts += [f"skip {r.skipping}", f"shading {'on' if r.shading else 'off'}",
                  f"{self.frame_ms:.1f} ms" + (" (coarse)" if coarse else "")]
        if r.jitter and not coarse:
            parts.append(f"pass {self.passes}/{max(r.samples, PROGRESSIVE_PASSES)}")
        if self.figure is not None:
            parts = [f"glvol teach {self.figure} (F next, V view)"]
        title = " | ".join(parts + [m for m in (self.brick_stream.notice, self.message, self.status) if m])
        self.title = title
        self._glfw.set_window_title(self._window, title)

    # ------------------------------------------------------------------ scripted input

    def apply(self, event: Event) -> None:
        """Feed one scripted event through the GLFW callback handlers."""
        glfw, w, d = self._glfw, self._window, event.data
        mods = sum(MODS[m] for m in d.get("mods", []))
        if event.kind == "key":
            key = getattr(glfw, "KEY_" + d["key"].upper())
            self.on_key(w, key, 0, glfw.PRESS, mods)
            self.on_key(w, key, 0, glfw.RELEASE, mods)
        elif event.kind == "drag":
            button = BUTTONS[d.get("button", "left")]
            (x0, y0), (x1, y1) = d["from"], d["to"]
            steps = d.get("steps", 4)
            self._cursor = (float(x0), float(y0))
            self.on_mouse_button(w, button, glfw.PRESS, mods)
            for n in range(1, steps + 1):
                self.on_cursor_pos(w, x0 + (x1 - x0) * n / steps, y0 + (y1 - y0) * n / steps)
            self.on_mouse_button(w, button, glfw.RELEASE, mods)
        elif event.kind == "scroll":
            self.on_scroll(w, float(d.get("dx", 0.0)), float(d.get("dy", 0.0)))
        elif event.kind == "resize":
            width, height = (int(v) for v in d["size"])
            glfw.set_window_size(w, width, height)
            deadline = time.monotonic() + 2.0
            while tuple(glfw.get_window_size(w)) != (width, height) and time.monotonic() < deadline:
                glfw.wait_events_timeout(0.01)
            glfw.poll_events()
            fb = glfw.get_framebuffer_size(w)
            self.on_framebuffer_size(w, *fb)  # the callback may come later than the poll
        elif event.kind == "close":
            self.closing = True

    def loop(
        self, frames: int | None = None, events: list[Event] | None = None, screenshot: Path | None = None
    ) -> int:
        """Run until closed, or for ``frames`` frames; returns the frames shown.

        ``screenshot``: save the window's pixels of the last frame there.
        """
        glfw = self._glfw
        pending = list(events or [])
        while not self.closing and not glfw.window_should_close(self._window):
            if frames is not None and self.frame_index >= frames:
                break
            if frames is None and not self.dirty and not self.moving and self.full_quality and not self.refining \
                    and not self.streaming:
                glfw.wait_events_timeout(0.1)
            else:
                glfw.poll_events()
            while pending and pending[0].frame <= self.frame_index:
                self.apply(pending.pop(0))
            last = self.closing or (frames is not None and self.frame_index == frames - 1)
            if last and screenshot is not None:
                self.screenshot_requests.append(screenshot)
            if self.closing and screenshot is None:
                break
            self.render_frame()
            if self.closing:
                self.frame_index += 1
                break
            self.stream_step()
            self.frame_index += 1
        return self.frame_index


def run(
    scene_path: str | Path,
    frames: int | None = None,
    screenshot: str | Path | None = None,
    events: str | Path | None = None,
) -> int:
    """``glvol view``: open the viewer on a scene file; returns the exit code.

    With ``frames`` it renders that many frames and exits; ``screenshot``
    saves the window's pixels of the last frame as a PNG; ``events`` is a
    scripted event list (JSON).  Prints one summary line when scripted.
    """
    if frames is not None and frames < 1:
        raise GlvolError(f"--frames: expected an integer >= 1, got {frames}")
    if screenshot is not None and Path(screenshot).suffix.lower() != ".png":
        raise GlvolError(f"{screenshot}: --screenshot must be a .png file")
    script = load_events(events) if events is not None else []
    scene = Scene.load(scene_path)
    check_viewer_supported(scene)
    scripted = frames is not None
    viewer = Viewer(scene, title=f"glvol {Path(scene_path).name}", scripted=scripted)
    try:
        shown = viewer.loop(frames, script, Path(screenshot) if screenshot is not None else None)
        title = viewer.title if hasattr(viewer, "title") else ""
    finally:
        leaked = viewer.release()
    if scripted:
        print(f"viewer: {shown} frames, title: {title}, leaked GL objects: {leaked}")
    if leaked:
        raise GlvolError(f"viewer: {leaked} GL object(s) were not released")
    return 0
