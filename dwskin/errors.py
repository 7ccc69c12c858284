"""Errors dwskin raises: one class, one line for the user (file, what is wrong, what to do)."""

from __future__ import annotations

import re

#: characters a terminal may act on: C0 controls, DEL, C1 controls (ESC, CSI, OSC … start
#: escape sequences), and the bidi embeddings/overrides/isolates that reorder what is shown
_UNSAFE = re.compile("[\x00-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")


def _escape(match: re.Match) -> str:
    code = ord(match.group())
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"


def printable(text, newlines: bool = False) -> str:
    """``text`` safe to print on a terminal: every control character and bidi override escaped.

    Node, mesh, skin and animation names and URIs come from the file, and an escape sequence
    in one would reach the user's terminal (retitle it, recolour it, reorder the line). Each
    C0 control, DEL, C1 control and U+202A–U+202E / U+2066–U+2069 is written as ``\\x1b`` or
    ``\\u202e``; everything else is kept. ``newlines=True`` keeps ``"\\n"`` (for several lines
    of the program's own layout). JSON output needs none of this (it is JSON-escaped).

    >>> printable("a\\x1b[31mb\\u202e")
    'a\\\\x1b[31mb\\\\u202e'
    """
    text = str(text)
    if newlines:
        return "\n".join(_UNSAFE.sub(_escape, line) for line in text.split("\n"))
    return _UNSAFE.sub(_escape, text)


class DwskinError(Exception):
    """A failure the user can act on.

    Parameters
    ----------
    message : str
        What is wrong, in one sentence without a trailing period.
    path : str or None
        The file the problem is in, if any.
    hint : str or None
        What to do about it.
    """

    def __init__(self, message: str, path: str | None = None, hint: str | None = None):
        self.message = message
        self.path = None if path is None else str(path)
        self.hint = hint
        super().__init__(self.line())

    def line(self) -> str:
        """The single line shown to the user, safe for a terminal (:func:`printable`): names from
        the file are escaped, runs of spaces become one."""
        text = self.message
        if self.path:
            text = f"{self.path}: {text}"
        if self.hint:
            text = f"{text} ({self.hint})"
        # escaped before spaces are squeezed: a newline in a name shows as \x0a, not a break
        return re.sub(" {2,}", " ", printable(text)).strip()


class InputError(DwskinError):
    """The input file is not a usable skinned glTF 2.0 asset."""


class OptionError(DwskinError):
    """An option names something that does not exist (a clip, a joint) or has a bad value."""


class OutputError(DwskinError):
    """An output cannot be written (exists without --force, unwritable, bad extension)."""


class RenderError(DwskinError):
    """No offscreen GL context could be created, or rendering failed."""


class LimitError(DwskinError):
    """The work an input asks for exceeds a limit of :mod:`dwskin.limits` (refused before it starts)."""
