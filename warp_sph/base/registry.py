"""Registries of named plugins.

One :class:`Registry` type serves operators, Laplacians, smoothing kernels, schemes and cases. A registry fills
itself from an entry-point group the first time it is read, so a plugin of an installed package (built-in ones
included) registers exactly as a third party's would; :meth:`Registry.add` registers at run time and
:meth:`Registry.remove` takes a name out again. Registering compiles nothing: kernels are built on demand."""

from __future__ import annotations

import importlib.metadata

from .errors import InputError, unknown_name


class Registry:
    """Named specs of one kind, filled from an entry-point group on first use.

    kind: what the specs are, for messages ("operator"); group: the entry-point group (None: runtime only);
    spec_type: the class every entry must be; named: each entry point's name must equal its spec's name."""

    def __init__(self, kind: str, group: str | None, spec_type: type, named: bool = True):
        self.kind, self.group, self.spec_type, self.named = kind, group, spec_type, named
        self._specs: dict = {}
        self._sources: dict = {}
        self._loaded = group is None

    def _load(self) -> None:
        if not self._loaded:
            self._loaded = True
            self.refresh()

    def refresh(self) -> None:
        """Read the entry-point group again and add what is new (a package installed after the first read)."""
        if self.group is None:
            return
        for ep in importlib.metadata.entry_points(group=self.group):
            try:
                obj = ep.load()
                if callable(obj) and not isinstance(obj, (self.spec_type, list, tuple)):
                    obj = obj()
            except Exception as exc:
                raise InputError(f"{self.kind} plugin {ep.name!r} ({ep.value}) failed to load: {exc}") from exc
            objs = list(obj) if isinstance(obj, (list, tuple)) else [obj]
            if not objs or not all(isinstance(o, self.spec_type) for o in objs):
                raise InputError(f"{self.kind} plugin {ep.name!r} ({ep.value}) does not provide "
                                 f"{self.spec_type.__name__} objects")
            for o in objs:
                if self.named and o.name != ep.name:
                    raise InputError(f"{self.kind} plugin {ep.value} registers {o.name!r} under entry point "
                                     f"{ep.name!r}")
                if o.name not in self._specs:
                    self._specs[o.name] = o
                    self._sources[o.name] = f"entry point {ep.value}"

    def add(self, spec, source: str = "runtime"):
        """Register `spec`; registering the same object again is a no-op, another one under a taken name is
        refused."""
        if not isinstance(spec, self.spec_type):
            raise InputError(f"a {self.kind} must be a {self.spec_type.__name__}, got {type(spec).__name__}")
        self._load()
        old = self._specs.get(spec.name)
        if old is not None and old is not spec:
            raise InputError(f"a {self.kind} named {spec.name!r} is already registered (from "
                             f"{self._sources[spec.name]})")
        self._specs[spec.name] = spec
        self._sources[spec.name] = source
        return spec

    def remove(self, name: str) -> None:
        """Take a name out (entry-point specs come back in a new process)."""
        self._load()
        self._specs.pop(name, None)
        self._sources.pop(name, None)

    def get(self, name):
        self._load()
        try:
            return self._specs[name]
        except (KeyError, TypeError):
            raise unknown_name(self.kind, name, self._specs) from None

    def names(self) -> list:
        self._load()
        return sorted(self._specs)

    def values(self) -> list:
        return [self._specs[n] for n in self.names()]

    def source(self, name: str) -> str:
        self.get(name)
        return self._sources[name]

    def __contains__(self, name) -> bool:
        self._load()
        return name in self._specs
