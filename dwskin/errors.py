"""Errors dwskin raises: one class, one line for the user (file, what is wrong, what to do)."""

from __future__ import annotations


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
        """The single line shown to the user."""
        text = self.message
        if self.path:
            text = f"{self.path}: {text}"
        if self.hint:
            text = f"{text} ({self.hint})"
        return " ".join(text.split())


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
