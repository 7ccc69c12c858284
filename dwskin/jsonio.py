"""JSON text for people and programs: objects a key a line, lists on one line.

``json.dumps(obj, indent=1)`` runs json's pure-Python encoder (an indent disables the C one),
slow on a manifest's long per-frame lists. Here only the outer objects are laid out by hand;
every list, and every object inside a list, is encoded by the C encoder on one line.
"""

from __future__ import annotations

import json
import math

import numpy as np

_COMPACT = json.JSONEncoder(ensure_ascii=True, allow_nan=False, separators=(", ", ": "))


def readable_json(obj, indent: int = 1) -> str:
    """``obj`` as JSON: nested objects one key per line, lists (of numbers or of records) one
    line each, records of a list one per line. ``json.loads`` gives back ``obj``, except that a
    float that is not finite (``NaN``, ``Infinity``: not JSON) is written as ``null``; the
    metrics say why beside such a value, this is the net under them."""
    try:
        return _format(obj, 0, indent)
    except ValueError:  # allow_nan=False: a NaN or infinity somewhere
        return _format(_finite(obj), 0, indent)


def _finite(obj):
    """A copy of ``obj`` with every non-finite float replaced by None (iterative: trees can be deep)."""
    root = [obj]
    stack = [(root, 0)]
    while stack:
        parent, key = stack.pop()
        value = parent[key]
        if isinstance(value, float) and not math.isfinite(value):
            parent[key] = None
        elif isinstance(value, dict):
            parent[key] = copy = dict(value)
            stack.extend((copy, k) for k in copy)
        elif isinstance(value, (list, tuple)):
            parent[key] = copy = list(value)
            stack.extend((copy, i) for i in range(len(copy)))
    return root[0]


def _format(obj, depth: int, indent: int) -> str:
    pad, inner = " " * (indent * depth), " " * (indent * (depth + 1))
    if isinstance(obj, dict) and obj:
        items = [f"{inner}{_COMPACT.encode(str(k))}: {_format(v, depth + 1, indent)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, (list, tuple)) and obj and all(isinstance(x, dict) for x in obj):
        return "[\n" + ",\n".join(inner + _compact(x) for x in obj) + "\n" + pad + "]"
    return _compact(obj)


def _compact(obj) -> str:
    """``obj`` on one line: the C encoder, or for nesting deeper than it recurses (a joint tree
    of a 2000-deep chain) :func:`_compact_iterative`, which writes the same text."""
    try:
        return _COMPACT.encode(obj)
    except RecursionError:
        return _compact_iterative(obj)


def _compact_iterative(obj) -> str:
    """:data:`_COMPACT`'s text of ``obj`` with an explicit stack instead of recursion."""
    out: list[str] = []
    stack: list = [obj]
    while stack:
        item = stack.pop()
        if isinstance(item, _Token):
            out.append(item.text)
        elif isinstance(item, dict) and item:
            parts: list = [_Token("{")]
            for n, (k, v) in enumerate(item.items()):
                parts += [_Token((", " if n else "") + _COMPACT.encode(str(k)) + ": "), v]
            stack.extend(reversed(parts + [_Token("}")]))
        elif isinstance(item, (list, tuple)) and item:
            parts = [_Token("[")]
            for n, v in enumerate(item):
                parts += ([_Token(", ")] if n else []) + [v]
            stack.extend(reversed(parts + [_Token("]")]))
        else:
            out.append(_COMPACT.encode(item))
    return "".join(out)


class _Token:
    """Literal text on :func:`_compact_iterative`'s stack (a str would be encoded as a value)."""

    __slots__ = ("text",)

    def __init__(self, text: str):
        self.text = text


def rounded(x: float) -> float | None:
    """``x`` to 6 decimals for a manifest; None (JSON ``null``) for a value that is not finite,
    which JSON lacks (the caller writes the reason beside it)."""
    x = float(x)
    return round(x, 6) if np.isfinite(x) else None
