"""The documentation site (issue 40): docs/ and the docstrings of the two public faces build with Sphinx with
warnings as errors (a broken cross-reference, bad markup in a docstring, a page outside the tables of contents), and
every public name of ``warp_sph`` and ``warp_sph.plugin`` has a docstring (docs/_ext/warp_sph_api.py checks both,
the build fails on either). Needs the docs extra (``pip install ".[docs]"``); skipped without it."""

import importlib.util
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
MISSING = [m for m in ("sphinx", "myst_parser") if importlib.util.find_spec(m) is None]
needs_sphinx = pytest.mark.skipif(bool(MISSING), reason=f"the docs extra is not installed ({', '.join(MISSING)} "
                                                         f"missing): pip install '.[docs]'")


@needs_sphinx
def test_every_public_name_has_a_docstring():
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        import warp_sph_api
    finally:
        sys.path.remove(str(DOCS / "_ext"))
    missing = warp_sph_api.undocumented()
    assert not missing, "public names without a docstring (write one: docs/_ext/warp_sph_api.py):\n" + \
        "\n".join(missing)


@needs_sphinx
def test_the_docs_site_builds_without_warnings(tmp_path):
    # the one command of docs/conf.py, into a fresh folder (an incremental build would not re-read the pages)
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-j", "1", "-b", "html",
           "-d", str(tmp_path / "doctrees"), str(DOCS), str(tmp_path / "html")]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"the docs build failed ({' '.join(cmd[1:])}):\n{proc.stderr[-6000:]}"
    html = tmp_path / "html"
    for page in ("index", "api/warp_sph", "api/plugin", "api/cli", "theory", "choosing-an-operator"):
        assert (html / f"{page}.html").is_file(), page
    user = (html / "api" / "warp_sph.html").read_text()
    assert 'id="warp_sph.simulate"' in user and 'id="warp_sph.Particles"' in user
    plugin = (html / "api" / "plugin.html").read_text()
    assert 'id="warp_sph.plugin.gather_kernel"' in plugin and 'href="warp_sph.html#warp_sph.OperatorSpec"' in plugin
    assert "usage: warp-sph run" in (html / "api" / "cli.html").read_text()
