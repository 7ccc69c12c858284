"""JSON text for people and programs: objects a key a line, lists on one line.

``json.dumps(obj, indent=1)`` runs json's pure-Python encoder (an indent disables the C one):
40 ms for the manifest of a 240-frame bake, most of it in the per-frame lists. Here only the
outer objects are laid out by hand; every list, and every object inside a list, is encoded
by the C encoder on one line.
"""

from __future__ import annotations

import json

import numpy as np

_COMPACT = json.JSONEncoder(ensure_ascii=True, allow_nan=True, separators=(", ", ": "))


def readable_json(obj, indent: int = 1) -> str:
    """``obj`` as JSON: nested objects one key per line, lists (of numbers or of records) one
    line each, records of a list one per line. ``json.loads`` gives back ``obj``."""
    return _format(obj, 0, indent)


def _format(obj, depth: int, indent: int) -> str:
    pad, inner = " " * (indent * depth), " " * (indent * (depth + 1))
    if isinstance(obj, dict) and obj:
        items = [f"{inner}{_COMPACT.encode(str(k))}: {_format(v, depth + 1, indent)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, (list, tuple)) and obj and all(isinstance(x, dict) for x in obj):
        return "[\n" + ",\n".join(inner + _COMPACT.encode(x) for x in obj) + "\n" + pad + "]"
    return _COMPACT.encode(obj)


def rounded(x: float) -> float:
    """``x`` to 6 decimals for a manifest (a non-finite value, which JSON lacks, as 0)."""
    x = float(x)
    return round(x, 6) if np.isfinite(x) else 0.0
