"""Sphinx configuration of the warp-sph documentation site: the Markdown pages of docs/ (MyST) and the API
reference of the two public faces, ``warp_sph`` and ``warp_sph.plugin``, from their docstrings (autodoc, napoleon).

Build (the test suite does the same, tests/test_docs_site.py; the extra: ``pip install ".[docs]"``)::

    python -m sphinx -W --keep-going -b html docs build/docs

Nothing here reaches the network (no intersphinx): references to numpy, Warp or the standard library are not
resolved and are listed in ``nitpick_ignore_regex`` below; every other broken reference is an error.
"""

import importlib.util
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "_ext"))

import warp_sph  # noqa: E402

project = "warp-sph"
author = "warp-sph maintainers"
copyright = "warp-sph maintainers"
release = version = warp_sph.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "warp_sph_api",  # docs/_ext/warp_sph_api.py: the API pages' directives, the CLI page, the public-name check
]

# -- sources: the Markdown files of docs/ are the pages (index.md: the landing page, the README, and the tables of
# contents; api/: the reference). The scripts, figures and data beside them are not pages (only .md is read); a
# page that links one (spheric2.py, a .png, a .csv) gets it as a download, as does the README's link to
# bench/README.md (docs/_ext/warp_sph_api.py), so a link to a file that exists is never a warning, and a link to
# one that does not is.
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_ext", "spheric2", "tgv3d"]

# -- MyST: the pages are GitHub Markdown with $...$ / $$...$$ math (theory.md); headings up to #### get anchors, so
# that `theory.md#23-...` links resolve as they do on GitHub
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 4

# -- autodoc and napoleon
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_preserve_defaults = True
autoclass_content = "both"
napoleon_google_docstring = True
napoleon_numpy_docstring = True
napoleon_use_rtype = False

# -- every reference must resolve (`-W` makes a warning an error), except to outside projects (no intersphinx)
nitpicky = True
nitpick_ignore_regex = [
    # numpy, Warp and the other libraries the signatures name, and the standard library
    ("py:.*", r"(np|numpy|wp|warp|h5py|meshio|dask|distributed|matplotlib|enum|argparse|pathlib|os|concurrent)"
              r"(\..*)?"),
]
nitpick_ignore = [
    ("py:class", "array"),  # Warp's array annotation of a wp.func parameter (q: wp.array(dtype=Any))
    # the type vocabulary of numpy-style docstrings ("array_like, optional"), not classes
    *(("py:class", word) for word in ("array_like", "optional", "sequence", "callable", "iterable", "mapping")),
]

# -- output
html_theme = "furo" if importlib.util.find_spec("furo") else "alabaster"  # furo: the docs extra; alabaster: Sphinx's
html_title = f"warp-sph {release}"
html_static_path = []
html_show_sourcelink = False
