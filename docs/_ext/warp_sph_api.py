"""The local Sphinx extension of the warp-sph docs site (docs/conf.py).

* ``.. public-names:: MODULE``: the reference of every name of ``MODULE.__all__``, in its order, under the group
  comments of ``__all__`` (as rubrics). A name that :mod:`warp_sph` already documents is linked to that entry
  instead of being documented twice (``warp_sph.plugin`` re-exports the contracts).
* ``.. cli-help::``: ``warp-sph --help`` and every subcommand's help, from :func:`warp_sph.cli.build_parser` at build
  time, one section per subcommand.
* A constant re-exported by a face (``from .base.failures import BLOCK``) takes its ``#:`` doc comment from the
  module that defines it (autodoc reads doc comments only in the module being documented).
* A reference to a public object by another path (``warp_sph.neighbours.CellOrder``, or ``OperatorSpec`` inside
  ``warp_sph.plugin``) resolves to the entry where the object is documented; a path that names no documented object
  stays broken (and fails the build under ``-W``).
* Napoleon parses the docstrings of functions and classes (numpy or Google sections), not those of attributes,
  properties and constants: it would read their first ``X: Y`` as ``type: description``.
* An included Markdown file keeps its relative links (the README's ``docs/...`` and ``bench/...``): see
  :func:`_include_links`.
* :func:`undocumented` lists the public names without a docstring: each is a build warning, so an error under
  ``-W`` (and tests/test_docs_site.py asks it too, before building).
"""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import inspect
import io
import os
import re
import sys
import tokenize

from docutils import nodes
from sphinx.pycode import ModuleAnalyzer
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective

logger = logging.getLogger(__name__)

#: the public faces, the user's first: a name of a later face that an earlier one exports is documented there
FACES = ("warp_sph", "warp_sph.plugin")


# ------------------------------------------------------------------------------------------------ the faces

def face_groups(modname: str) -> list[tuple[str, list[str]]]:
    """``(comment, names)`` of ``MODULE.__all__`` in source order: each ``# comment`` line inside the list starts
    a group (names before the first comment form a group with an empty title)."""
    mod = importlib.import_module(modname)
    source = inspect.getsource(mod)
    groups: list[tuple[str, list[str]]] = [("", [])]
    inside = False
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if not inside:
            inside = tok.type == tokenize.NAME and tok.string == "__all__" and tok.start[1] == 0
            continue
        if tok.type == tokenize.COMMENT:
            groups.append((tok.string.lstrip("# ").strip(), []))
        elif tok.type == tokenize.STRING:
            groups[-1][1].append(ast.literal_eval(tok.string))
        elif tok.type == tokenize.OP and tok.string == "]":
            break
    names = [n for _, group in groups for n in group]
    assert names == list(mod.__all__), f"{modname}.__all__ is not one literal list"
    return [(title, group) for title, group in groups if group]


def defining_module(modname: str, name: str) -> str:
    """The module a face's name comes from: the ``from .x import name`` of the face's source, else the face."""
    mod = importlib.import_module(modname)
    for node in ast.parse(inspect.getsource(mod)).body:
        if isinstance(node, ast.ImportFrom) and any((a.asname or a.name) == name for a in node.names):
            return importlib.util.resolve_name("." * node.level + (node.module or ""), mod.__package__)
    return modname


def data_doc(modname: str, name: str) -> str:
    """The ``#:`` doc comment (or the string after the assignment) of a face's constant, where it is defined."""
    source = defining_module(modname, name)
    docs = ModuleAnalyzer.for_module(source).find_attr_docs()
    return "\n".join(docs.get(("", name), [])).strip()


def _is_code(obj) -> bool:
    return inspect.isclass(obj) or callable(obj)


def docstring(modname: str, name: str) -> str:
    """The docstring a face's name has of its own: a class's own (not a base class's, nor the signature a
    dataclass writes when it has none), a function's, a constant's doc comment."""
    obj = getattr(importlib.import_module(modname), name)
    if not _is_code(obj):
        return data_doc(modname, name)
    doc = obj.__dict__.get("__doc__") if inspect.isclass(obj) else getattr(obj, "__doc__", None)
    doc = (doc or "").strip()
    if inspect.isclass(obj) and doc.startswith(obj.__name__ + "("):  # dataclass's generated signature
        return ""
    return doc


def _undocumented_members(cls) -> list[str]:
    """The public methods and properties a class defines itself (not inherited ones) without a docstring."""
    out = []
    for key, value in vars(cls).items():
        if key.startswith("_"):
            continue
        value = value.__func__ if isinstance(value, (staticmethod, classmethod)) else value
        if (inspect.isfunction(value) or isinstance(value, property)) and not (value.__doc__ or "").strip():
            out.append(key)
    return out


def undocumented(faces=FACES) -> list[str]:
    """``MODULE.NAME`` of every public name of the faces that has no docstring of its own, and
    ``MODULE.CLASS.MEMBER`` of every public method or property of their classes that has none."""
    out = []
    for m in faces:
        mod = importlib.import_module(m)
        for n in mod.__all__:
            if not docstring(m, n):
                out.append(f"{m}.{n}")
            obj = getattr(mod, n)
            if inspect.isclass(obj) and documented_in(n, m) == m:
                out += [f"{m}.{n}.{k}" for k in _undocumented_members(obj)]
    return out


def documented_in(name: str, modname: str, faces=FACES) -> str:
    """The face whose entry documents ``modname.name``: the first face that exports the same object."""
    obj = getattr(importlib.import_module(modname), name)
    for face in faces:
        mod = importlib.import_module(face)
        if name in mod.__all__ and getattr(mod, name) is obj:
            return face
    return modname


# ------------------------------------------------------------------------------------------------ directives

def _directive_for(modname: str, name: str) -> list[str]:
    obj = getattr(importlib.import_module(modname), name)
    full = f"{modname}.{name}"
    if inspect.isclass(obj):
        return [f".. autoclass:: {full}", "   :members:"]
    if callable(obj):  # functions, lru_cache'd factories and Warp functions (wp.func: they carry __wrapped__)
        return [f".. autofunction:: {full}"]
    lines = [f".. autodata:: {full}"]
    if not isinstance(obj, (int, float, str, tuple)):
        lines.append("   :no-value:")
    return lines


class PublicNames(SphinxDirective):
    """``.. public-names:: MODULE``: every name of MODULE.__all__ (see the module docstring)."""

    required_arguments = 1

    def run(self):
        modname = self.arguments[0]
        rst = [f".. automodule:: {modname}", "   :no-members:", ""]
        for title, names in face_groups(modname):
            rst += [f".. rubric:: {title[0].upper() + title[1:]}" if title else "", ""]
            shared = [n for n in names if documented_in(n, modname) != modname]
            for name in names:
                if name not in shared:
                    rst += _directive_for(modname, name) + [""]
            if shared:
                links = ", ".join(f":obj:`~{documented_in(n, modname)}.{n}`" for n in shared)
                rst += [f"Also here, documented with the user's API: {links}.", ""]
        self.env.note_dependency(inspect.getsourcefile(importlib.import_module(modname)))
        return self.parse_text_to_nodes("\n".join(rst))


def _subcommands(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices
    return {}


class CliHelp(SphinxDirective):
    """``.. cli-help::``: ``warp-sph --help`` and a section per subcommand with its ``--help``."""

    def _section(self, title: str, text: str):
        section = nodes.section(ids=[nodes.make_id("cli " + title)])
        section += nodes.title(text=title)
        section += nodes.literal_block(text, text, language="text")
        self.state.document.note_implicit_target(section)
        return section

    def run(self):
        from warp_sph.cli import build_parser

        old = os.environ.get("COLUMNS")
        os.environ["COLUMNS"] = "100"  # argparse wraps to the terminal: the same width on every machine
        try:
            parser = build_parser()
            out = [nodes.literal_block(text := parser.format_help(), text, language="text")]
            out += [self._section(f"warp-sph {name}", sub.format_help())
                    for name, sub in _subcommands(parser).items()]
        finally:
            if old is None:
                os.environ.pop("COLUMNS", None)
            else:
                os.environ["COLUMNS"] = old
        return out


# ------------------------------------------------------------------------------------------------ events

def _fill_data_doc(app, what, name, obj, options, lines):
    modname, _, attr = name.rpartition(".")
    if what == "data" and modname in FACES:  # not the docstring of the value's type
        lines[:] = data_doc(modname, attr).splitlines()


#: the docstrings of attributes, properties and constants, kept from napoleon (see _keep_prose)
_PROSE: dict[str, list[str]] = {}


def _keep_prose(app, what, name, obj, options, lines):
    """Before napoleon: keep an attribute's, property's or constant's docstring as written. Napoleon reads the
    first ``X: Y`` of such a docstring as Google style's ``type: description``; this project writes them as prose
    ("Whether vjp supports it: not with ..."), which would become a broken type reference."""
    if what in ("attribute", "property", "data"):
        _PROSE[name] = list(lines)


def _restore_prose(app, what, name, obj, options, lines):
    """After napoleon: put back what :func:`_keep_prose` kept."""
    if what in ("attribute", "property", "data") and name in _PROSE:
        lines[:] = _PROSE.pop(name)


def _public_entries(env) -> dict[int, tuple[str, str]]:
    """id(object) -> (documented name, py object type) of every documented public name."""
    objects = env.get_domain("py").objects
    out = {}
    for face in FACES:
        mod = sys.modules.get(face)
        for name in getattr(mod, "__all__", ()):
            full = f"{face}.{name}"
            if full in objects:
                out.setdefault(id(getattr(mod, name)), (full, objects[full].objtype))
    return out


def _lookup(path: str, context: str | None):
    """The object a dotted path names among the imported modules (nothing is imported here: a deprecated
    0.1 path must stay a broken reference), tried in the module of the reference, then at the top."""
    for prefix in ([context] if context else []) + [""]:
        full = f"{prefix}.{path}" if prefix else path
        parts = full.split(".")
        for i in range(len(parts), 0, -1):
            obj = sys.modules.get(".".join(parts[:i]))
            if obj is None:
                continue
            try:
                for attr in parts[i:]:
                    obj = getattr(obj, attr)
            except AttributeError:
                break
            return obj
    return None


def _resolve_public(app, env, node, contnode):
    if node.get("refdomain") != "py":
        return None
    obj = _lookup(node["reftarget"].lstrip("~."), node.get("py:module"))
    entry = _public_entries(env).get(id(obj)) if obj is not None else None
    if entry is None:
        return None
    node = node.deepcopy()
    node["reftarget"], node["reftype"] = entry[0], "obj"
    return env.get_domain("py").resolve_xref(env, node["refdoc"], app.builder, "obj", entry[0], node, contnode)


_LINK = re.compile(r"(\]\()([^)\s]+)")
_SCHEME = re.compile(r"[A-Za-z][A-Za-z0-9+.-]*:")


def _include_links(app, relative_path, parent_docname, content):
    """An included Markdown file (the README on the landing page) keeps its relative links and images pointing
    where they point from its own folder: each is rewritten relative to the including page. A page of the site
    stays a page, any other file of the repository becomes a download, a missing one stays a broken link."""
    src = os.path.join(app.srcdir, str(relative_path))
    here = os.path.dirname(str(app.env.doc2path(app.env.docname)))

    def fix(m):
        dest = m.group(2)
        if dest.startswith(("#", "/")) or _SCHEME.match(dest):
            return m.group(0)
        path, sep, anchor = dest.partition("#")
        target = os.path.normpath(os.path.join(os.path.dirname(src), path))
        new = os.path.relpath(target, here).replace(os.sep, "/")
        if os.path.isfile(target) and os.path.relpath(target, app.srcdir).startswith(".."):
            new = "path:" + new  # a file outside the site (bench/README.md): a download, not a missing page
        return m.group(1) + new + sep + anchor

    content[0] = _LINK.sub(fix, content[0])


def _check_docstrings(app, env):
    for full in undocumented():
        logger.warning("public name %s has no docstring", full, type="warp_sph", subtype="undocumented")


def setup(app):
    app.add_directive("public-names", PublicNames)
    app.add_directive("cli-help", CliHelp)
    app.connect("autodoc-process-docstring", _fill_data_doc, priority=100)
    app.connect("autodoc-process-docstring", _keep_prose, priority=400)  # napoleon's runs at 500
    app.connect("autodoc-process-docstring", _restore_prose, priority=600)
    app.connect("missing-reference", _resolve_public)
    app.connect("include-read", _include_links)
    app.connect("env-check-consistency", _check_docstrings)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
