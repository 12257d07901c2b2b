"""The one version string of warp-sph (pyproject.toml reads it too), and the source revision it was built from."""

#: the version of warp-sph (PEP 440)
__version__ = "0.1.0"


def git_revision() -> str | None:
    """The git commit this copy of warp-sph comes from: recorded at build time (``warp_sph/_build_info.py``,
    written by setup.py's build step into wheels and non-editable installs), else asked of git for a source
    checkout (an editable install; "-dirty" when tracked files have uncommitted changes), else the commit of the
    installed distribution's direct_url.json (``pip install git+...``), else None."""
    global _REVISION
    if _REVISION is not _UNSET:
        return _REVISION
    _REVISION = _find_revision()
    return _REVISION


_UNSET = object()
_REVISION = _UNSET


def _find_revision():
    try:
        from ._build_info import GIT_REVISION  # type: ignore[import-not-found]

        if GIT_REVISION:
            return GIT_REVISION
    except ImportError:
        pass
    import os
    import subprocess

    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(here)
    if os.path.exists(os.path.join(root, "pyproject.toml")) and os.path.exists(os.path.join(root, ".git")):
        try:
            def git(*args):
                return subprocess.run(["git", *args], capture_output=True, text=True, timeout=5, cwd=root)

            rev = git("rev-parse", "HEAD").stdout.strip()
            if rev:
                dirty = git("status", "--porcelain", "--untracked-files=no").stdout.strip()
                return rev + ("-dirty" if dirty else "")
        except (OSError, subprocess.SubprocessError):
            pass
    try:
        import importlib.metadata
        import json

        text = importlib.metadata.distribution("warp-sph").read_text("direct_url.json")
        if text:
            vcs = json.loads(text).get("vcs_info") or {}
            return vcs.get("commit_id") or None
    except Exception:  # noqa: BLE001 - no distribution metadata: nothing more to find
        pass
    return None
