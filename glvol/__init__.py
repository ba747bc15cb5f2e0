"""glvol: GPU volume ray casting in GLSL, driven from Python.

>>> import glvol
>>> scene = glvol.Scene.load("examples/demo.toml")
>>> with glvol.Renderer() as r:
...     rgba = r.render(scene)
>>> ref = glvol.reference.render(scene)
"""

import logging

from . import io, reference, synthetic
from .camera import Camera
from .context import create_context
from .errors import ContextError, GlvolError, SceneError, ShaderError, UnsupportedError, VolumeError
from .features import Features, features_for
from .image import Image, save_image, show
from .renderer import Renderer, RenderOutput
from .scene import ClipPlane, IsoSurface, Light, MeshSpec, RenderSettings, Scene
from .transfer import TransferFunction
from .volume import Volume

__version__ = "0.1.0"
logging.getLogger("glvol").addHandler(logging.NullHandler())  # quiet unless the caller configures logging

__all__ = [
    "Camera", "ClipPlane", "ContextError", "Features", "GlvolError", "Image", "IsoSurface", "Light",
    "MeshSpec", "RenderOutput", "RenderSettings", "Renderer", "Scene", "SceneError",
    "ShaderError", "TransferFunction", "UnsupportedError", "Volume", "VolumeError",
    "create_context", "features_for", "io", "reference", "save_image", "show", "synthetic",
]
