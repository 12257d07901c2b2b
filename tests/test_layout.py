"""The house's layout as it is declared (docs/architecture.md): floors whose imports run one way, no import cycle, no
function-level import of the core inside the core, plugins on `warp_sph.plugin` only, the 0.1 module paths kept as
deprecated shims, importing the library leaves Warp's configuration alone, and the size limits."""

import ast
import pathlib
import subprocess
import sys
import warnings

import pytest

import warp_sph

ROOT = pathlib.Path(__file__).resolve().parents[1]
CORE = ROOT / "warp_sph"

#: the floors of the core, bottom first: a module imports only from its own floor or below
FLOORS = {"_version": 0, "_build_info": 0, "base": 1, "kernels": 2, "particles": 2, "neighbours": 2, "io": 2, "ops": 3,
          "run": 4, "tools": 5, "cli": 6, "plugin": 7, "__init__": 7, "__main__": 7, "_legacy": 7}

#: files allowed over MAX_LINES, with the reason (kernel factories: a Warp kernel's closures are one unit)
MAX_LINES = 400
LONG_FILES = {}
#: functions allowed over MAX_FUNCTION (outside kernel factories: functions that define wp.func / wp.kernel inside)
MAX_FUNCTION = 80
LONG_FUNCTIONS = {}


def _module_name(path: pathlib.Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _core_imports(path: pathlib.Path):
    """(imported module, line, at top level) for every import of a warp_sph module in a core file."""
    tree = ast.parse(path.read_text())
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    top = {id(n) for n in tree.body}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
                mods = [mod] if node.module else [mod + "." + a.name for a in node.names]
            else:
                mods = [node.module] if node.module and node.module.split(".")[0] == "warp_sph" else []
        elif isinstance(node, ast.Import):
            mods = [a.name for a in node.names if a.name.split(".")[0] == "warp_sph"]
        else:
            continue
        for m in mods:
            out.append((m, node.lineno, id(node) in top))
    return out


def _floor(module: str) -> int:
    parts = module.split(".")
    return FLOORS[parts[1] if len(parts) > 1 else "__init__"]


def _core_files():
    return sorted(CORE.rglob("*.py"))


def test_imports_run_down_the_floors():
    bad = []
    for path in _core_files():
        here = _module_name(path)
        for mod, line, _ in _core_imports(path):
            if _floor(mod) > _floor(here) and here.split(".")[1:2] != mod.split(".")[1:2]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {mod} (floor {_floor(mod)} above "
                           f"{_floor(here)})")
    assert not bad, "\n".join(bad)


def test_no_function_level_import_of_the_core_inside_the_core():
    bad = [f"{p.relative_to(ROOT)}:{line} imports {mod} inside a function"
           for p in _core_files() for mod, line, top in _core_imports(p)
           if not top and mod != "warp_sph._build_info"]
    assert not bad, "\n".join(bad)


def test_no_import_cycle_in_the_core():
    graph = {}
    for path in _core_files():
        here = _module_name(path)
        deps = set()
        for mod, _, top in _core_imports(path):
            # `from .x import name` names a module x or a name of the package: keep what is a module file
            for cand in (mod, mod.rsplit(".", 1)[0]):
                f = ROOT / pathlib.Path(*cand.split("."))
                if f.with_suffix(".py").exists() or (f / "__init__.py").exists():
                    deps.add(cand)
                    break
        graph[here] = deps - {here}
    # packages import their submodules and vice versa only through __init__ re-exports, which is not a cycle of
    # definitions: drop the edges from a package's __init__ to its own submodules
    for mod in list(graph):
        graph[mod] = {d for d in graph[mod] if not d.startswith(mod + ".")}
    seen, stack, cycles = set(), [], []

    def visit(m):
        if m in stack:
            cycles.append(stack[stack.index(m):] + [m])
            return
        if m in seen:
            return
        seen.add(m)
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            visit(d)
        stack.pop()

    for m in sorted(graph):
        visit(m)
    assert not cycles, "\n".join(" -> ".join(c) for c in cycles)


def _plugin_files():
    files = sorted((ROOT / "schemes").rglob("*.py")) + sorted((ROOT / "operators").rglob("*.py"))
    return files + [ROOT / "tests" / "outside_scheme.py"]


def test_plugins_import_the_core_only_through_the_plugin_face():
    bad = []
    for path in _plugin_files():
        for node in ast.walk(ast.parse(path.read_text())):
            mods = []
            if isinstance(node, ast.ImportFrom) and not node.level and node.module:
                mods = [node.module]
            elif isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            for m in mods:
                if m.split(".")[0] == "warp_sph" and m not in ("warp_sph", "warp_sph.plugin"):
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno} imports {m}")
    assert not bad, "\n".join(bad)


def test_schemes_do_not_import_each_other():
    # what two schemes share lives in schemes/tank (not a scheme); a scheme package imports no other scheme
    schemes = {p.parent.name for p in (ROOT / "schemes").glob("*/__init__.py")} - {"tank"}
    bad = []
    for path in (ROOT / "schemes").rglob("*.py"):
        own = path.relative_to(ROOT / "schemes").parts[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                text = ("." * node.level) + (node.module or "")
                for s in schemes - {own}:
                    if f"warp_sph_schemes.{s}" in text or text.startswith(f"..{s}"):
                        bad.append(f"{path.relative_to(ROOT)}:{node.lineno} imports {text}")
    assert not bad, "\n".join(bad)


def test_the_plugin_face_holds_what_it_lists():
    import warp_sph.plugin as face

    missing = [n for n in face.__all__ if not hasattr(face, n)]
    assert not missing and len(face.__all__) == len(set(face.__all__))


@pytest.mark.parametrize("old, name", [("simulation", "simulate"), ("registry", "OperatorSpec"),
                                       ("factory", "gradient_kernel"), ("timestep", "DeviceClock"),
                                       ("laplacian", "weight_func"), ("study", "cost_at_accuracy")])
def test_the_old_module_paths_are_deprecated_shims(old, name, monkeypatch):
    mod_name = f"warp_sph.{old}"
    if hasattr(warp_sph, old):  # the face's function of that name comes back after the test
        monkeypatch.setattr(warp_sph, old, getattr(warp_sph, old))
    sys.modules.pop(mod_name, None)
    with pytest.warns(DeprecationWarning, match=f"warp_sph.{old} is deprecated since warp-sph 0.2"):
        mod = __import__(mod_name, fromlist=[name])
    assert getattr(mod, name) is not None
    # where the old name is also a function of the user face, the face still calls it after the import
    if old in ("study", "laplacian"):
        assert getattr(warp_sph, old) is mod and callable(mod)
    sys.modules.pop(mod_name, None)


def test_importing_the_library_leaves_warps_configuration_alone():
    code = ("import warp as wp; before = dict(vars(wp.config)); import warp_sph, warp_sph.plugin; "
            "after = dict(vars(wp.config)); assert after == before, set(after.items()) ^ set(before.items())")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def _long(paths):
    files, functions = [], []
    for path in paths:
        text = path.read_text()
        rel = str(path.relative_to(ROOT))
        n = len(text.splitlines())
        if n > MAX_LINES and rel not in LONG_FILES:
            files.append(f"{rel}: {n} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                factory = any(isinstance(c, ast.FunctionDef) and c is not node and
                              any("wp." in ast.unparse(d) for d in c.decorator_list) for c in ast.walk(node))
                key = f"{rel}:{node.name}"
                if length > MAX_FUNCTION and not factory and key not in LONG_FUNCTIONS:
                    functions.append(f"{key}: {length} lines")
    return files, functions


def test_files_and_functions_stay_small():
    paths = _core_files() + sorted((ROOT / "schemes").rglob("*.py")) + sorted((ROOT / "operators").rglob("*.py"))
    files, functions = _long(paths)
    assert not files and not functions, "\n".join(files + functions)


def test_no_module_reads_a_legacy_path_without_a_warning():
    # the shims are the only thing the legacy finder serves: a new module path is never shadowed
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        import warp_sph.ops.spec  # noqa: F401
        import warp_sph.run.simulate  # noqa: F401


def test_the_generated_tables_are_current():
    # README.md's and docs/'s operator, Laplacian, scheme and case tables and docs/parameters.md are generated from
    # the registries: a plugin or parameter changed without `warp-sph docs --write` fails here, naming the files
    from warp_sph.tools import docs

    stale = docs.stale(str(ROOT))
    assert not stale, f"stale generated tables in {sorted(stale)}: run `warp-sph docs --write`"
    # and the generator fills every table it knows (a block it does not know is refused, not left empty)
    for name, make in docs.TABLES.items():
        assert make().count("\n") > 2, name
    with pytest.raises(KeyError, match="unknown generated block 'nonsense'"):
        docs.regenerate("<!-- generated: nonsense -->\nx\n<!-- end generated -->")
