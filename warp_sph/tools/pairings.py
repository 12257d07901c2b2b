"""Operator pairings of a study: operator sets whose slots vary together, parsed from their text forms
('a/b' in the scheme's slot order, 'slot=name,slot=name', or dicts) and checked against a scheme's slots."""

from __future__ import annotations

from ..base.errors import InputError
from ..ops.spec import operator_info


def parse_pairing(pairing) -> dict | list:
    """One pairing as given: 'a/b' (names for the scheme's slots in their declared order, e.g. wcsph
    divergence/pressure_gradient), 'slot=name,slot=name' or a {slot: name} dict. Returns a list of names for the
    positional form (its slots are the scheme's, see :func:`pairing_slots`) or a {slot: name} dict."""
    if isinstance(pairing, dict):
        out = {str(k): str(v) for k, v in pairing.items()}
    elif isinstance(pairing, str) and "=" in pairing:
        out = {}
        for item in pairing.split(","):
            slot, _, name = item.partition("=")
            slot, name = slot.strip(), name.strip()
            if not slot or not name or "=" in name:
                raise InputError(f"pairing {pairing!r}: expected slot=name,slot=name (for example "
                                 f"divergence=classic,pressure_gradient=conservative), got {item!r}")
            if slot in out:
                raise InputError(f"pairing {pairing!r} names slot {slot!r} twice")
            out[slot] = name
    elif isinstance(pairing, str):
        names = [n.strip() for n in pairing.split("/")]
        if not all(names):
            raise InputError(f"pairing {pairing!r}: expected operator names separated by '/' (for example "
                             f"classic/conservative), one per operator slot of the scheme")
        return names
    else:
        raise InputError(f"a pairing is 'a/b', 'slot=name,slot=name' or a {{slot: name}} dict, got {pairing!r}")
    if not out:
        raise InputError("a pairing names at least one slot")
    return out


def pairing_slots(scheme, parsed) -> tuple[dict, str | None]:
    """({slot: name}, None) of a parsed pairing for one scheme, or ({}, reason) where it does not fit the scheme
    (a positional pairing longer than its slots, a slot it does not have): that row is refused. A positional
    pairing of k names sets the scheme's first k slots in their declared order (wcsph: divergence,
    pressure_gradient, then any later slot); the others keep their defaults."""
    slots = list(scheme.slots)
    if isinstance(parsed, list):
        if len(parsed) > len(slots):
            return {}, (f"pairing {'/'.join(parsed)!r} names {len(parsed)} operator(s) but scheme {scheme.name!r} "
                        f"has {len(slots)} slot(s) ({'/'.join(slots) or 'none'}): give at most one name per slot in "
                        f"this order, or slot=name pairs")
        return dict(zip(slots, parsed)), None  # the first len(parsed) slots; the others keep their defaults
    unknown = [k for k in parsed if k not in scheme.slots]
    if unknown:
        return {}, (f"pairing {','.join(f'{k}={v}' for k, v in parsed.items())!r}: scheme {scheme.name!r} has no "
                    f"slot {', '.join(map(repr, unknown))} (its slots: {', '.join(slots) or 'none'})")
    return dict(parsed), None


def check_pairing_names(scheme, ops: dict) -> None:
    """Unknown plugin names are bad input (refused before anything runs), looked up in each slot's registry."""
    lookup = getattr(scheme, "slot_spec", None)
    for slot, name in ops.items():
        if lookup is not None and slot in scheme.slots:
            lookup(slot, name)
        else:
            operator_info(name)


def pairing_label(scheme, ops: dict) -> str:
    """The operators of the slots a row sets, in the scheme's slot order, joined by '/'."""
    return "/".join(ops[s] for s in scheme.slots if s in ops) or ",".join(f"{k}={v}" for k, v in sorted(ops.items()))
