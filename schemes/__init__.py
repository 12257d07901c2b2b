"""Built-in scheme plugins of warp-sph (installed as ``warp_sph_schemes``), registered through the
``warp_sph.schemes`` and ``warp_sph.cases`` entry-point groups like any outside plugin."""
