"""glvol: GPU volume ray casting in GLSL, driven from Python.

>>> import glvol
>>> scene = glvol.Scene.load("examples/demo.toml")
>>> with glvol.Renderer() as r:
...     rgba = r.render(scene)
>>> ref = glvol.reference.render(scene)

The names below are imported on first use (PEP 562): ``import glvol`` and
``glvol --help`` load neither numpy's users nor moderngl nor the numpy
reference until something asks for them (``glvol bench startup``).
"""

import importlib
import logging

__version__ = "0.1.0"
logging.getLogger("glvol").addHandler(logging.NullHandler())  # quiet unless the caller configures logging

# public name -> (module, attribute; None for the module itself)
_LAZY: dict[str, tuple[str, str | None]] = {
    "io": (".io", None),
    "reference": (".reference", None),
    "synthetic": (".synthetic", None),
    "Camera": (".camera", "Camera"),
    "create_context": (".context", "create_context"),
    "Features": (".features", "Features"),
    "features_for": (".features", "features_for"),
    "Image": (".image", "Image"),
    "save_image": (".image", "save_image"),
    "show": (".image", "show"),
    "Renderer": (".renderer", "Renderer"),
    "RenderOutput": (".renderer", "RenderOutput"),
    "ClipPlane": (".scene", "ClipPlane"),
    "IsoSurface": (".scene", "IsoSurface"),
    "Light": (".scene", "Light"),
    "MeshSpec": (".scene", "MeshSpec"),
    "RenderSettings": (".scene", "RenderSettings"),
    "Scene": (".scene", "Scene"),
    "TransferFunction": (".transfer", "TransferFunction"),
    "Volume": (".volume", "Volume"),
}
_ERRORS = ("ContextError", "GlvolError", "SceneError", "ShaderError", "UnsupportedError", "VolumeError")
for _name in _ERRORS:
    _LAZY[_name] = (".errors", _name)

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'glvol' has no attribute {name!r}")
    module_name, attribute = _LAZY[name]
    module = importlib.import_module(module_name, __name__)
    value = module if attribute is None else getattr(module, attribute)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
