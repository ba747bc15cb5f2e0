"""One exception family for everything glvol reports to a user.

Every message says what was expected, what was got, and where (file, key,
index).  The CLI prints ``str(error)`` as one line on stderr and exits 2.
"""

from __future__ import annotations


class GlvolError(Exception):
    """Base class of all errors glvol raises on purpose."""


class SceneError(GlvolError, ValueError):
    """A scene file or scene object is invalid (unknown key, wrong type, range)."""


class VolumeError(GlvolError, ValueError):
    """A volume array or volume file cannot be used (dtype, shape, NaN, format)."""


class ContextError(GlvolError, RuntimeError):
    """No OpenGL 4.5 core context could be made with the requested backend."""


class ShaderError(GlvolError, RuntimeError):
    """A shader failed to assemble or compile; the message carries the features."""


class UnsupportedError(GlvolError, ValueError):
    """The scene asks for something this build does not implement."""
