"""Numpy twins of ``glsl/lib/*.glsl``: one module per GLSL file, the same function names.

Lowest layer of the reference: these modules import nothing from
:mod:`glvol.reference` above ``lib`` (the march, the modes, ``raycast``).
"""
