"""Headless OpenGL 4.5 core contexts: EGL (default) and OSMesa.

``create_context(backend)`` is the one factory.  The caller owns the
returned :class:`HeadlessContext` and releases it (``release()`` is safe to
call twice, and it is a context manager).

A headless context may be used from any thread, one thread at a time:
:meth:`HeadlessContext.make_current` binds it to the calling thread and
checks that the driver did (EGL refuses a context current in another
thread), :meth:`HeadlessContext.release_current` unbinds it again so that
another thread can take it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import threading
from dataclasses import dataclass, field

import moderngl

from .errors import ContextError

GL_VERSION_REQUIRED = 450
BACKENDS = ("egl", "osmesa", "auto")

# Debian packages that provide each backend's system library.
_PACKAGE_HINT = {
    "egl": "libegl-mesa0 and libgl1-mesa-dri (apt-get install libegl-mesa0 libgl1-mesa-dri)",
    "osmesa": "libosmesa6 (apt-get install libosmesa6)",
}

# OSMesa constants (GL/osmesa.h)
_OSMESA_FORMAT = 0x22
_OSMESA_RGBA = 0x1908
_OSMESA_DEPTH_BITS = 0x30
_OSMESA_STENCIL_BITS = 0x31
_OSMESA_ACCUM_BITS = 0x32
_OSMESA_PROFILE = 0x33
_OSMESA_CORE_PROFILE = 0x34
_OSMESA_CONTEXT_MAJOR_VERSION = 0x36
_OSMESA_CONTEXT_MINOR_VERSION = 0x37
_GL_UNSIGNED_BYTE = 0x1401


class _OSMesaLoader:
    """Creates a core 4.5 OSMesa context and resolves GL entry points for moderngl."""

    def __init__(self) -> None:
        path = ctypes.util.find_library("OSMesa")
        candidates = [p for p in (path, "libOSMesa.so.8", "libOSMesa.so.6") if p]
        self._lib = None
        for name in candidates:
            try:
                self._lib = ctypes.CDLL(name)
                break
            except OSError:
                continue
        if self._lib is None:
            raise ContextError(f"osmesa: libOSMesa not found; install {_PACKAGE_HINT['osmesa']}")
        lib = self._lib
        lib.OSMesaCreateContextAttribs.restype = ctypes.c_void_p
        lib.OSMesaCreateContextAttribs.argtypes = [ctypes.POINTER(ctypes.c_int), ctypes.c_void_p]
        lib.OSMesaMakeCurrent.restype = ctypes.c_int
        lib.OSMesaMakeCurrent.argtypes = [
            ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_int
        ]
        lib.OSMesaGetProcAddress.restype = ctypes.c_void_p
        lib.OSMesaGetProcAddress.argtypes = [ctypes.c_char_p]
        lib.OSMesaDestroyContext.restype = None
        lib.OSMesaDestroyContext.argtypes = [ctypes.c_void_p]
        attribs = [
            _OSMESA_FORMAT, _OSMESA_RGBA,
            _OSMESA_DEPTH_BITS, 24,
            _OSMESA_STENCIL_BITS, 0,
            _OSMESA_ACCUM_BITS, 0,
            _OSMESA_PROFILE, _OSMESA_CORE_PROFILE,
            _OSMESA_CONTEXT_MAJOR_VERSION, 4,
            _OSMESA_CONTEXT_MINOR_VERSION, 5,
            0,
        ]
        arr = (ctypes.c_int * len(attribs))(*attribs)
        self._ctx = lib.OSMesaCreateContextAttribs(arr, None)
        if not self._ctx:
            raise ContextError("osmesa: OSMesaCreateContextAttribs failed for a 4.5 core context")
        # OSMesa needs a bound colour buffer; glvol renders into its own FBOs.
        self._buffer = (ctypes.c_ubyte * (4 * 4 * 4))()
        if not lib.OSMesaMakeCurrent(self._ctx, self._buffer, _GL_UNSIGNED_BYTE, 4, 4):
            lib.OSMesaDestroyContext(self._ctx)
            self._ctx = None
            raise ContextError("osmesa: OSMesaMakeCurrent failed")

    def __enter__(self) -> None:
        """Make this context current (moderngl calls this from ``with ctx:``)."""
        if self._ctx and not self._lib.OSMesaMakeCurrent(self._ctx, self._buffer, _GL_UNSIGNED_BYTE, 4, 4):
            raise ContextError("osmesa: OSMesaMakeCurrent failed")

    def is_current(self) -> bool:
        self._lib.OSMesaGetCurrentContext.restype = ctypes.c_void_p
        return bool(self._ctx) and self._lib.OSMesaGetCurrentContext() == self._ctx

    def release_current(self) -> None:
        """Unbind whatever OSMesa context is current in this thread."""
        self._lib.OSMesaMakeCurrent(None, None, 0, 0, 0)

    def __exit__(self, *exc: object) -> None:
        pass

    def load_opengl_function(self, name: str) -> int:
        return self._lib.OSMesaGetProcAddress(name.encode()) or 0

    def release(self) -> None:
        """Destroy the OSMesa context; moderngl calls this from ``Context.release``."""
        if self._ctx:
            self._lib.OSMesaDestroyContext(self._ctx)
            self._ctx = None


@dataclass
class HeadlessContext:
    """A moderngl context plus what is needed to tear it down.

    Attributes
    ----------
    ctx : moderngl.Context
        The GL context; valid until :meth:`release`.
    backend : str
        ``"egl"`` or ``"osmesa"``, the backend that made it.
    """

    ctx: moderngl.Context
    backend: str
    _osmesa: _OSMesaLoader | None = field(default=None, repr=False)
    _egl_handle: int | None = field(default=None, repr=False)
    _released: bool = field(default=False, repr=False)

    def make_current(self) -> None:
        """Make the context current in the calling thread.

        Raises :class:`ContextError` naming the thread if the driver did not
        (the context is current in another thread that has not released it).
        """
        self.ctx.__enter__()
        if self._osmesa is not None:
            ok = self._osmesa.is_current()
        elif self._egl_handle is not None:
            ok = _egl().eglGetCurrentContext() == self._egl_handle
        else:
            ok = True
        if not ok:
            raise ContextError(
                f"{self.backend}: cannot make the context current in thread "
                f"{threading.current_thread().name!r}: it is current in another thread"
            )

    def release_current(self) -> None:
        """Unbind the context from the calling thread (if it is current there)."""
        if self._osmesa is not None:
            if self._osmesa.is_current():
                self._osmesa.release_current()
        elif self._egl_handle is not None:
            egl = _egl()
            if egl.eglGetCurrentContext() == self._egl_handle:
                egl.eglMakeCurrent(egl.eglGetCurrentDisplay(), None, None, None)

    def release(self) -> None:
        """Release the GL context (idempotent; made current in the calling thread first)."""
        if self._released:
            return
        self._released = True
        try:
            self.make_current()
        except ContextError:
            pass  # current in another thread: let the driver free it when that thread lets go
        self.ctx.release()
        if self._osmesa is not None:
            self._osmesa.release()

    def __enter__(self) -> HeadlessContext:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


_EGL: ctypes.CDLL | None = None


def _egl() -> ctypes.CDLL:
    """libEGL (the one moderngl's EGL backend loaded), for the current-context calls."""
    global _EGL
    if _EGL is None:
        lib = ctypes.CDLL("libEGL.so.1")
        lib.eglGetCurrentContext.restype = ctypes.c_void_p
        lib.eglGetCurrentDisplay.restype = ctypes.c_void_p
        lib.eglMakeCurrent.argtypes = [ctypes.c_void_p] * 4
        lib.eglMakeCurrent.restype = ctypes.c_uint
        _EGL = lib
    return _EGL


def _create_egl() -> HeadlessContext:
    try:
        ctx = moderngl.create_context(standalone=True, backend="egl", require=GL_VERSION_REQUIRED)
    except Exception as exc:  # moderngl raises plain Exception subclasses
        raise ContextError(
            f"egl: no OpenGL {GL_VERSION_REQUIRED // 100}.{GL_VERSION_REQUIRED // 10 % 10} core "
            f"context ({exc}); install {_PACKAGE_HINT['egl']}"
        ) from None
    ctx.__enter__()
    try:
        handle = _egl().eglGetCurrentContext() or None
    except OSError:
        handle = None
    return HeadlessContext(ctx=ctx, backend="egl", _egl_handle=handle)


def _create_osmesa() -> HeadlessContext:
    loader = _OSMesaLoader()
    try:
        moderngl.init_context(loader)
        ctx = moderngl.get_context()
    except Exception as exc:
        loader.release()
        raise ContextError(f"osmesa: moderngl could not load GL ({exc})") from None
    if ctx.version_code < GL_VERSION_REQUIRED:
        version = ctx.version_code
        ctx.release()
        loader.release()
        raise ContextError(f"osmesa: got OpenGL {version}, need {GL_VERSION_REQUIRED}")
    return HeadlessContext(ctx=ctx, backend="osmesa", _osmesa=loader)


# EGL (libEGL_mesa) and OSMesa (libOSMesa) are two builds of Mesa sharing
# one GL dispatch table (libglapi): switching the current context between
# them corrupts driver state (seen here as GL errors, then a segfault).  A
# process therefore uses one of the two; the first context made decides.
_process_family: str | None = None


def _claim(backend: str) -> None:
    global _process_family
    if _process_family is None:
        _process_family = backend
    elif _process_family != backend:
        raise ContextError(
            f"{backend}: this process already uses {_process_family} contexts; EGL and OSMesa "
            "share Mesa's dispatch table and cannot be mixed in one process (use a subprocess)"
        )


def create_context(backend: str = "egl") -> HeadlessContext:
    """Create a headless OpenGL 4.5 core context.

    Parameters
    ----------
    backend : {"egl", "osmesa", "auto"}
        ``"auto"`` tries EGL, then OSMesa, and reports every failure.
    """
    if backend in ("egl", "osmesa"):
        _claim(backend)
        return _create_egl() if backend == "egl" else _create_osmesa()
    if backend == "auto":
        failures = []
        for name, make in (("egl", _create_egl), ("osmesa", _create_osmesa)):
            if _process_family not in (None, name):
                failures.append(f"{name}: skipped, this process uses {_process_family}")
                continue
            try:
                context = make()
            except ContextError as exc:
                failures.append(str(exc))
                continue
            _claim(name)
            return context
        raise ContextError("no headless OpenGL context: tried " + "; ".join(failures))
    raise ContextError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
