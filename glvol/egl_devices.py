"""EGL devices: list them and make a context on a chosen one.

``CUDA_VISIBLE_DEVICES`` does not select the device EGL renders on: a
headless EGL display is opened on one *EGL device*
(``EGL_EXT_device_enumeration``: ``eglQueryDevicesEXT``, then
``eglGetPlatformDisplayEXT(EGL_PLATFORM_DEVICE_EXT, device)``).  This
module lists those devices through ctypes, with what each one says about
itself (its extensions, its DRM node, and its CUDA ordinal where the driver
has ``EGL_NV_device_cuda``), and creates a glvol context on the device of a
given index.  The index is the position in ``eglQueryDevicesEXT``'s list,
the same list glcontext (moderngl's EGL loader) opens its ``device_index``
from, so the two agree within one process.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from dataclasses import dataclass

import moderngl

from .context import GL_VERSION_REQUIRED, HeadlessContext, _claim
from .errors import ContextError

_EGL_EXTENSIONS = 0x3055
_EGL_DRM_DEVICE_FILE_EXT = 0x3233
_EGL_CUDA_DEVICE_NV = 0x323A
_EGL_RENDERER_EXT = 0x335F
_EGL_SUCCESS = 0x3000
_MAX_DEVICES = 64


@dataclass(frozen=True)
class EglDevice:
    """One EGL device as ``eglQueryDevicesEXT`` lists it.

    index : position in the list (what :func:`create_device_context` takes)
    extensions : the device's own extension names
    drm_path : its DRM node (``/dev/dri/card0``) or None (software devices have none)
    cuda_ordinal : its CUDA device number (``EGL_NV_device_cuda``) or None
    renderer : the device's name (``EGL_EXT_device_query_name``) or None
    """

    index: int
    extensions: tuple[str, ...]
    drm_path: str | None
    cuda_ordinal: int | None
    renderer: str | None

    @property
    def software(self) -> bool:
        """True for Mesa's software rasterizer device (llvmpipe)."""
        return "EGL_MESA_device_software" in self.extensions


def _libegl() -> ctypes.CDLL:
    names = [n for n in (ctypes.util.find_library("EGL"), "libEGL.so.1", "libEGL.so") if n]
    for name in names:
        try:
            return ctypes.CDLL(name)
        except OSError:
            continue
    raise ContextError("egl: libEGL not found; install libegl1 (apt-get install libegl1 libegl-mesa0)")


def _proc(lib: ctypes.CDLL, name: str, restype: object, argtypes: list) -> object:
    lib.eglGetProcAddress.restype = ctypes.c_void_p
    lib.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    address = lib.eglGetProcAddress(name.encode())
    if not address:
        raise ContextError(f"egl: {name} is not available (the EGL library lacks EGL_EXT_device_enumeration)")
    return ctypes.CFUNCTYPE(restype, *argtypes)(address)


def query_devices() -> list[EglDevice]:
    """Every EGL device of this process's EGL library, in ``eglQueryDevicesEXT`` order."""
    lib = _libegl()
    lib.eglQueryString.restype = ctypes.c_char_p
    lib.eglQueryString.argtypes = [ctypes.c_void_p, ctypes.c_int]
    client = (lib.eglQueryString(None, _EGL_EXTENSIONS) or b"").decode().split()
    if "EGL_EXT_device_enumeration" not in client and "EGL_EXT_device_base" not in client:
        raise ContextError("egl: the EGL library has no EGL_EXT_device_enumeration (cannot choose a device)")
    query_devices_ext = _proc(lib, "eglQueryDevicesEXT", ctypes.c_uint,
                              [ctypes.c_int, ctypes.POINTER(ctypes.c_void_p), ctypes.POINTER(ctypes.c_int)])
    query_string = _proc(lib, "eglQueryDeviceStringEXT", ctypes.c_char_p, [ctypes.c_void_p, ctypes.c_int])
    query_attrib = _proc(lib, "eglQueryDeviceAttribEXT", ctypes.c_uint,
                         [ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(ctypes.c_ssize_t)])
    handles = (ctypes.c_void_p * _MAX_DEVICES)()
    count = ctypes.c_int(0)
    if not query_devices_ext(_MAX_DEVICES, handles, ctypes.byref(count)):
        lib.eglGetError.restype = ctypes.c_int
        raise ContextError(f"egl: eglQueryDevicesEXT failed (0x{lib.eglGetError():x})")
    devices = []
    for index in range(count.value):
        handle = handles[index]
        extensions = tuple((query_string(handle, _EGL_EXTENSIONS) or b"").decode().split())
        drm = query_string(handle, _EGL_DRM_DEVICE_FILE_EXT) if "EGL_EXT_device_drm" in extensions else None
        name = query_string(handle, _EGL_RENDERER_EXT) if "EGL_EXT_device_query_name" in extensions else None
        cuda = None
        if "EGL_NV_device_cuda" in extensions:
            value = ctypes.c_ssize_t(-1)
            if query_attrib(handle, _EGL_CUDA_DEVICE_NV, ctypes.byref(value)):
                cuda = int(value.value)
        devices.append(EglDevice(index=index, extensions=extensions, drm_path=drm.decode() if drm else None,
                                 cuda_ordinal=cuda, renderer=name.decode() if name else None))
    return devices


def device_for_cuda(cuda_ordinal: int, devices: list[EglDevice] | None = None) -> EglDevice:
    """The EGL device whose ``EGL_CUDA_DEVICE_NV`` is ``cuda_ordinal``.

    CUDA ordinals are the driver's (``nvidia-smi``) order, before any
    ``CUDA_VISIBLE_DEVICES`` renumbering of a CUDA process.
    """
    devices = query_devices() if devices is None else devices
    for device in devices:
        if device.cuda_ordinal == cuda_ordinal:
            return device
    known = [d.cuda_ordinal for d in devices if d.cuda_ordinal is not None]
    raise ContextError(
        f"egl: no EGL device has CUDA ordinal {cuda_ordinal} (EGL_NV_device_cuda reports {known or 'none'})"
    )


def hardware_devices(devices: list[EglDevice] | None = None) -> list[EglDevice]:
    """The devices that are not software rasterizers, CUDA-numbered ones in CUDA order first."""
    devices = query_devices() if devices is None else devices
    hardware = [d for d in devices if not d.software]
    return sorted(hardware, key=lambda d: (d.cuda_ordinal is None, d.cuda_ordinal or 0, d.index))


def create_device_context(index: int) -> HeadlessContext:
    """A headless OpenGL 4.5 core EGL context on the EGL device ``index``.

    The caller owns it (``release()``).  An index outside the device list is
    a one-line :class:`~glvol.errors.ContextError` naming the devices there are.
    """
    devices = query_devices()
    if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(devices):
        listing = ", ".join(f"{d.index}: {d.renderer or d.drm_path or ('software' if d.software else '?')}"
                            for d in devices)
        raise ContextError(f"egl: device {index!r} does not exist; this host has {len(devices)} ({listing})")
    _claim("egl")
    try:
        ctx = moderngl.create_context(standalone=True, backend="egl", require=GL_VERSION_REQUIRED,
                                      device_index=index)
    except Exception as exc:  # moderngl/glcontext raise plain Exception subclasses
        raise ContextError(f"egl: no OpenGL 4.5 core context on EGL device {index} ({exc})") from None
    ctx.__enter__()  # as context.create_context does: keep the EGL handle for its current-thread checks
    lib = _libegl()
    lib.eglGetCurrentContext.restype = ctypes.c_void_p
    return HeadlessContext(ctx=ctx, backend="egl", _egl_handle=lib.eglGetCurrentContext() or None)
