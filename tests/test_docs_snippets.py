"""Every code block of README.md and docs/*.md runs as written (issue 40): each ```python block as a script, each
```bash block with bash -e, in a copy of the repository's docs/ and bench/ (so that nothing tracked is overwritten),
with WARP_SPH_SMOKE=2 (runs stop after two steps, studies and stability maps keep two resolutions or values:
warp_sph.base.smoke). A block that cannot run here says why in an HTML comment just above it,
``<!-- not run: REASON -->`` (an install, a GPU run): those are listed, never silently skipped."""

import os
import pathlib
import re
import shutil
import subprocess
import sys
import textwrap

import pytest

from conftest import CPU_COMPILER, NO_CPU_COMPILER

ROOT = pathlib.Path(__file__).resolve().parents[1]
FILES = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))
FENCE = re.compile(r"```(python|bash)\n(.*?)```", re.S)
NOT_RUN = re.compile(r"<!--\s*not run:\s*(.+?)\s*-->\s*$")


def _blocks():
    out = []
    for path in FILES:
        text = path.read_text()
        for m in FENCE.finditer(text):
            line = text[:m.start()].count("\n") + 1
            before = text[:m.start()].rstrip("\n").splitlines()
            reason = NOT_RUN.search(before[-1]) if before else None
            out.append(pytest.param(path, line, m.group(1), m.group(2), reason.group(1) if reason else None,
                                    id=f"{path.relative_to(ROOT)}:{line}"))
    return out


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    # a copy of what the snippets read (configs, scripts, reference data); what they write stays in the copy
    w = tmp_path_factory.mktemp("docs")
    shutil.copytree(ROOT / "docs", w / "docs")
    shutil.copytree(ROOT / "bench", w / "bench", ignore=shutil.ignore_patterns("results"))
    shutil.copy(ROOT / "README.md", w / "README.md")
    # the command as the snippets call it, also where the package was installed without its console script
    # (pip install --target): `python -m warp_sph` under the name `warp-sph`
    bin_dir = tmp_path_factory.mktemp("bin")
    shim = bin_dir / "warp-sph"
    shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m warp_sph "$@"\n')
    shim.chmod(0o755)
    return w, bin_dir


@pytest.mark.parametrize("path, line, lang, code, reason", _blocks())
def test_every_code_block_runs(path, line, lang, code, reason, workdir, tmp_path):
    if reason:
        assert len(reason) > 10, f"{path.name}:{line}: say why the block is not run"
        pytest.skip(f"not run: {reason}")
    if not CPU_COMPILER:
        pytest.skip(f"{NO_CPU_COMPILER} (the snippets run on the default device, the CPU)")
    work, bin_dir = workdir
    env = dict(os.environ, WARP_SPH_SMOKE="2", MPLBACKEND="Agg",
               PATH=os.pathsep.join([os.path.dirname(sys.executable), str(bin_dir), os.environ.get("PATH", "")]))
    cwd = tmp_path / "run"
    shutil.copytree(work, cwd)
    code = textwrap.dedent(code)  # a block indented inside a list item
    if lang == "python":
        script = cwd / "snippet.py"
        script.write_text(code)
        cmd = [sys.executable, "-W", "ignore", str(script)]
    else:
        cmd = ["bash", "-e", "-o", "pipefail", "-c", code]
    proc = subprocess.run(cmd, cwd=str(cwd), env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, (f"{path.relative_to(ROOT)}:{line} ({lang}) failed with {proc.returncode}:\n"
                                  f"{code}\n--- stderr ---\n{proc.stderr[-3000:]}\n--- stdout ---\n{proc.stdout[-1500:]}")
