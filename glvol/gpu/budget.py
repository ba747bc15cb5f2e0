"""What a render will allocate, checked before anything is allocated.

The budget:

- host memory: every render reads its outputs back into numpy arrays and
  builds its tables on the host; on a software rasterizer (llvmpipe,
  softpipe, swrast) GPU memory *is* host memory, so the GPU bytes count
  against the host too.  The budget is :data:`HOST_SHARE` of the memory
  the kernel reports available (``MemAvailable`` in /proc/meminfo, else
  physical memory);
- GPU memory: where the driver reports it (``GL_NVX_gpu_memory_info``,
  ``GL_ATI_meminfo``), :data:`GPU_SHARE` of what is currently free.

Over budget is a one-line :class:`~glvol.errors.GlvolError` saying how
many bytes are needed and how many are available.
"""

from __future__ import annotations

import ctypes
import os
from dataclasses import dataclass

import moderngl

from ..errors import GlvolError
from ..features import Features
from ..scene import Scene
from .targets import target_bytes

HOST_SHARE = 0.5  # of available host memory one render may use
GPU_SHARE = 0.9  # of the free GPU memory the driver reports

SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "lavapipe")

_GL_GPU_MEMORY_INFO_CURRENT_AVAILABLE_VIDMEM_NVX = 0x9049  # kB
_GL_TEXTURE_FREE_MEMORY_ATI = 0x87FC  # kB, first of 4


def available_host_bytes() -> int:
    """Host memory the kernel says is available (bytes)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 1 << 62


def _gl_get_integer(ctx: moderngl.Context, pname: int) -> int | None:
    """glGetIntegerv(pname) through the driver (None where it cannot be asked)."""
    for name in ("libGL.so.1", "libOpenGL.so.0"):
        try:
            lib = ctypes.CDLL(name)
            fn = lib.glGetIntegerv
        except (OSError, AttributeError):
            continue
        value = (ctypes.c_int * 4)()
        fn(ctypes.c_uint(pname), value)
        if ctx.error != "GL_NO_ERROR":
            return None
        return int(value[0])
    return None


def available_gpu_bytes(ctx: moderngl.Context) -> int | None:
    """Free GPU memory the driver reports, or None (software rasterizer, or no extension)."""
    extensions = ctx.extensions
    if "GL_NVX_gpu_memory_info" in extensions:
        kb = _gl_get_integer(ctx, _GL_GPU_MEMORY_INFO_CURRENT_AVAILABLE_VIDMEM_NVX)
    elif "GL_ATI_meminfo" in extensions:
        kb = _gl_get_integer(ctx, _GL_TEXTURE_FREE_MEMORY_ATI)
    else:
        return None
    return None if kb is None or kb <= 0 else kb * 1024


@dataclass(frozen=True)
class Need:
    """Bytes one render allocates: ``gpu`` in textures and buffers, ``host`` in numpy arrays."""

    gpu: int
    host: int


def render_need(scene: Scene, features: Features, resident_gpu: int = 0) -> Need:
    """Bytes the render of ``scene`` with ``features`` needs (``resident_gpu``: of that, already held)."""
    settings = scene.render
    pixels = settings.width * settings.height
    volume = scene.volume
    voxels = int(volume.size_xyz[0]) * int(volume.size_xyz[1]) * int(volume.size_xyz[2])
    gpu = target_bytes(settings.width, settings.height, features)
    gpu += voxels * (4 if features.filter == "cubic" else volume.data.dtype.itemsize)
    gpu += 2 * settings.tf_resolution * 16
    if features.shadow_volume:
        gpu += voxels * 4
    if features.mesh:
        gpu += pixels * (16 + 4 + 4 + 4)
    if features.skipping == "proxy":
        gpu += pixels * 16
    elif features.skipping == "segments":
        gpu += pixels * (1 + 4 + 4) + 16 * 4 * pixels
    if features.preintegrated:
        gpu += 256 * 256 * 16
    if features.transfer_2d:  # the node table and its max-opacity row (glvol/gpu/transfer2d.py)
        ng, nv, _ = scene.transfer2d.nodes.shape
        gpu += (ng + 1) * nv * 16
    # host: the read-back outputs (and their flipped copies), the TF table,
    # and the coefficient or texel copy uploaded
    outputs = 4 + (1 if features.depth_output else 0) + (1 if features.aov_steps else 0) + (
        4 if features.aov_normal else 0) + (12 if features.aov_error else 0)
    host = 2 * 4 * pixels * outputs + 2 * settings.tf_resolution * 16
    if features.filter == "cubic":
        host += voxels * 8
    return Need(gpu=max(gpu - resident_gpu, 0), host=host)


def check_budget(ctx: moderngl.Context, scene: Scene, features: Features, *, resident_gpu: int = 0) -> Need:
    """Raise :class:`GlvolError` if the render needs more than the budget; return the need."""
    need = render_need(scene, features, resident_gpu)
    software = any(name in ctx.info["GL_RENDERER"].lower() for name in SOFTWARE_RENDERERS)
    host_need = need.host + (need.gpu if software else 0)
    host_budget = int(HOST_SHARE * available_host_bytes())
    settings = scene.render
    what = f"{settings.width}x{settings.height} image, {'x'.join(map(str, scene.volume.size_xyz))} volume"
    if host_need > host_budget:
        raise GlvolError(
            f"render: needs {host_need:,} bytes of host memory ({what}) but {host_budget:,} are available "
            f"({HOST_SHARE:.0%} of available memory{', GPU memory is host memory here' if software else ''})"
        )
    if not software:
        free = available_gpu_bytes(ctx)
        if free is not None and need.gpu > GPU_SHARE * free:
            raise GlvolError(
                f"render: needs {need.gpu:,} bytes of GPU memory ({what}) but {int(GPU_SHARE * free):,} are "
                f"available ({GPU_SHARE:.0%} of the free memory the driver reports)"
            )
    return need
