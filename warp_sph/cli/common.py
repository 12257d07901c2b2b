"""What every sub-command of the command line shares: strict JSON, KEY=VALUE options, the progress default,
human formatting of values, warnings on stderr."""

from __future__ import annotations

import json
import sys

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

import numpy as np

from ..base.errors import InputError
from ..io.atomic import jsonable


def print_json(obj) -> None:
    """Strict JSON on stdout: NaN and infinities as null, numpy values as numbers, nested objects as objects."""
    print(json.dumps(jsonable(obj), indent=1, allow_nan=False))


def parse_sets(items, flag: str = "--set") -> dict:
    """The one parser of KEY=VALUE options (run, study, stability): keys with '-' read as '_', values kept as
    text for the parameter's declaration to convert (its type, range and choices decide)."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise InputError(f"{flag} expects KEY=VALUE, got {item!r} (for example {flag} cfl=0.2)")
        k, v = item.split("=", 1)
        k = k.strip().replace("-", "_")
        if not k:
            raise InputError(f"{flag} expects KEY=VALUE, got {item!r}: the key is empty")
        out[k] = v.strip()
    return out


def progress_default(args) -> bool:
    if getattr(args, "progress", None) is not None:
        return bool(args.progress)
    return not getattr(args, "json", False) and sys.stderr.isatty()


def fmt(v) -> str:
    """A value for human output: numbers with 6 significant digits, mappings as 'k = v, ...', lists joined."""
    if isinstance(v, dict):
        return ", ".join(f"{k} = {fmt(x)}" for k, x in v.items()) if v else "(none)"
    if isinstance(v, (list, tuple)):
        return ", ".join(fmt(x) for x in v) if v else "(none)"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.6g}"
    if v is None:
        return "-"
    return str(v)


def show_warning(message, category, filename, lineno, file=None, line=None):
    sys.stderr.write(f"warp-sph: warning: {message}\n")


def param_entry(p) -> dict:
    return {"default": p.default, "description": p.description, "accepts": p.describe()}


def load_toml(path):
    """A TOML file as a dict (bad input where it is missing or not TOML)."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(f"config file {path!r} not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"config file {path!r} is not valid TOML: {exc}") from None
