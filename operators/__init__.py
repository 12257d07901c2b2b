"""Built-in gradient-operator plugins of warp-sph (installed as ``warp_sph_operators``).

Each module defines one ``OPERATOR`` (a :class:`warp_sph.OperatorSpec`) and is registered through the
``warp_sph.operators`` entry-point group, exactly as an outside package would register its own.
"""
