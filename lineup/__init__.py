"""Lineup: design line-ups by mesh style transfer.

The library has no web or queue imports: ``lineup.meshio`` reads and checks meshes,
``lineup.spectral`` implements eigenspace mixing, ``lineup.neural`` the MeshNet
stylization, ``lineup.gltf`` assembles line-up GLBs and ``lineup.cars`` generates the
built-in car family.
"""

__version__ = "0.1.0"
