"""GPU resources and passes of the ray caster, one small class per resource.

Each has the same life cycle (:mod:`glvol.gpu.base`): ``update`` from the
scene, ``bind`` to its units (:mod:`glvol.constants`), ``release``, and
``gl_objects`` for leak checks.  :class:`glvol.Renderer` orchestrates them.

- :mod:`~glvol.gpu.programs`: compiled programs per (stage files, features)
- :mod:`~glvol.gpu.volume`: the volume texture and cubic coefficients
- :mod:`~glvol.gpu.tables`: the TF and pre-integration tables
- :mod:`~glvol.gpu.targets`: render targets and the one image flip
- :mod:`~glvol.gpu.skipping`: empty-space skipping structures and passes
- :mod:`~glvol.gpu.light`: the light volume (``shadow_method = "volume"``)
- :mod:`~glvol.gpu.mesh`: the mesh pass
- :mod:`~glvol.gpu.raycast`: the ray-casting pass
- :mod:`~glvol.gpu.uniforms`: camera and shading uniforms
- :mod:`~glvol.gpu.budget`: memory a render needs, checked before allocating
"""
