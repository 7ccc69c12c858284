"""How much work and memory one input may ask for, checked before the work is done.

A small file can declare a huge job (a 2^24-element accessor, ``--fps 1e9``, 10^5 joints), so
every stage estimates what an input will need from the numbers it declares and refuses, with
the numbers and the option that raises the limit, what exceeds one. The defaults fit the
machines dwskin is built on (2 cores, 24 GiB); a limit is raised with the group option
(``dwskin --max-memory 16GiB bake …``) or its environment variable (``DWSKIN_MAX_MEMORY``),
which batch worker processes inherit. numpy-free, so the CLI can import it at once.

Example
-------
>>> limits = current_limits()
>>> check_limit("memory", 3 * 2**30, "decoding its accessors", limits)   # doctest: +SKIP
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, fields

from dwskin.errors import LimitError


def _default_memory() -> int:
    """8 GiB, or half the machine's memory where that is less."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        total = 16 << 30
    return int(min(8 << 30, total // 2))


@dataclass(frozen=True)
class Limits:
    """The limits in force (see the module docstring for how to raise them).

    Attributes
    ----------
    memory : int
        Bytes of arrays one input may need at once (decoded accessors, frame buffers).
    frames : int
        Frames of one clip.
    nodes : int
        Nodes of one file (every joint is a node).
    keys : int
        Keyframes of one clip or animation, all channels together.
    depth : int
        Deepest node chain (a root is depth 1).
    """

    memory: int = _default_memory()
    frames: int = 100_000
    nodes: int = 10_000
    keys: int = 1_000_000
    depth: int = 10_000


#: limit name -> (group option, environment variable, what it counts)
LIMIT_OPTIONS = {
    "memory": ("--max-memory", "DWSKIN_MAX_MEMORY", "bytes of memory"),
    "frames": ("--max-frames", "DWSKIN_MAX_FRAMES", "frames"),
    "nodes": ("--max-nodes", "DWSKIN_MAX_NODES", "nodes"),
    "keys": ("--max-keys", "DWSKIN_MAX_KEYS", "keyframes"),
    "depth": ("--max-depth", "DWSKIN_MAX_DEPTH", "levels of node nesting"),
}

_UNITS = {"": 1, "k": 10**3, "m": 10**6, "g": 10**9, "t": 10**12,
          "ki": 2**10, "mi": 2**20, "gi": 2**30, "ti": 2**40}


def parse_size(text: str) -> int:
    """Bytes of ``"8GiB"``, ``"512M"``, ``"2e9"``, ``"1.5 gib"`` (a trailing ``B`` is optional).

    Raises ValueError for anything else, or a value that is not positive.
    """
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:e[0-9]+)?)\s*([kmgt]i?)?b?\s*", str(text).lower())
    if not match:
        raise ValueError(f"{text!r} is not a size (e.g. 8GiB, 512M, 2e9)")
    value = float(match.group(1)) * _UNITS[match.group(2) or ""]
    if not value >= 1:
        raise ValueError(f"{text!r} is not a positive size")
    return int(value)


def parse_count(text: str) -> int:
    """A positive whole count of ``"100000"`` or ``"1e5"``; ValueError otherwise."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"{text!r} is not a number") from None
    if not (value >= 1 and value == int(value)):
        raise ValueError(f"{text!r} is not a positive whole number")
    return int(value)


def current_limits() -> Limits:
    """The defaults, with each limit whose environment variable is set replaced by its value.

    Raises
    ------
    LimitError
        An environment variable that is not a valid size or count.
    """
    values = {}
    for f in fields(Limits):
        option, variable, _ = LIMIT_OPTIONS[f.name]
        text = os.environ.get(variable)
        if text is None or not text.strip():
            continue
        try:
            values[f.name] = parse_size(text) if f.name == "memory" else parse_count(text)
        except ValueError as exc:
            raise LimitError(f"{variable}={text}: {exc}", hint=f"set it like {option}") from None
    return Limits(**values)


def format_amount(name: str, value: float) -> str:
    """``"3.2 GiB"`` for memory, ``"2,000,000 frames"`` for counts."""
    if name == "memory":
        if not value < 2**60:
            return f"{value / 2**40:.3g} TiB"
        for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
            if value >= size:
                return f"{value / size:.1f} {unit}"
        return f"{int(value)} bytes"
    if not value < 1e15:  # astronomically many (or infinitely many, from --fps 1e308): no 300-digit number
        return f"{value:.3g} {LIMIT_OPTIONS[name][2]}"
    return f"{int(value):,} {LIMIT_OPTIONS[name][2]}"


def check_limit(name: str, needed: float, what: str, limits: Limits | None = None,
                path: str | None = None, hint: str | None = None) -> None:
    """Raise LimitError when ``needed`` exceeds the limit ``name`` (a field of :class:`Limits`).

    Parameters
    ----------
    name : "memory", "frames", "nodes", "keys" or "depth"
    needed : the amount the work would take (bytes for memory)
    what : the work, e.g. ``"decoding accessor 3"`` or ``"the clip (--fps 1e7)"``
    limits : the limits in force (default :func:`current_limits`)
    path : the input file, for the error line
    hint : what else the user can change (e.g. ``"lower --fps"``); the option that raises
        the limit is always named
    """
    limits = limits or current_limits()
    limit = getattr(limits, name)
    if needed <= limit:
        return
    option, variable, _ = LIMIT_OPTIONS[name]
    raise_it = f"raise the limit with dwskin {option} or {variable}"
    raise LimitError(
        f"{what} needs {format_amount(name, needed)}, over the limit of {format_amount(name, limit)}",
        path=path, hint=f"{hint}, or {raise_it}" if hint else raise_it)
