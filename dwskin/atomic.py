"""Atomic outputs: build under a temporary sibling name, rename over the target when complete.

A failed or interrupted run (any exception, KeyboardInterrupt included) leaves no partial
file and no temporary behind; an existing output is replaced only with ``force``; a path
that is one of the run's inputs is never replaced, ``force`` or not.

Example
-------
>>> with atomic_output("out.glb", force=False) as tmp:   # doctest: +SKIP
...     tmp.write_bytes(data)
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from dwskin.errors import OutputError


def temporary_sibling(path: Path, kind: str = "tmp") -> Path:
    """``DIR/.NAME.KIND-PID`` beside ``path`` (same file system, so the rename is atomic)."""
    return path.with_name(f".{path.name}.{kind}-{os.getpid()}")


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_output(path, force: bool = False, protect: Iterable = ()) -> None:
    """Raise OutputError unless ``path`` may be written: folder exists, not an input, and
    not already there (unless ``force``)."""
    path = Path(path)
    for source in protect:
        if _same_file(path, Path(source)) or path.resolve() == Path(source).resolve():
            raise OutputError(
                "the output would replace the input", path=str(path), hint="choose another -o"
            )
    if not path.parent.is_dir():
        raise OutputError(
            "the output's folder does not exist", path=str(path), hint="create it first"
        )
    if path.exists() and not force:
        raise OutputError("already exists", path=str(path), hint="use --force to replace it")


def remove_path(path) -> None:
    """Delete a file or a folder tree; no error when it is already gone."""
    path = Path(path)
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        try:
            path.unlink()
        except FileNotFoundError:
            pass


@contextmanager
def cleanup_on_failure(path, cleanup: Callable[[], None]) -> Iterator[None]:
    """Run ``cleanup`` if the body raises anything (Ctrl-C included); an OSError becomes OutputError.

    The one place where a failed write of ``path`` turns into the user's one-line error.
    """
    try:
        yield
    except OSError as exc:
        cleanup()
        raise OutputError(f"cannot write: {exc.strerror or exc}", path=str(path)) from exc
    except BaseException:
        cleanup()
        raise


@contextmanager
def atomic_output(path, force: bool = False, protect: Iterable = ()) -> Iterator[Path]:
    """Yield a temporary path for one output file; rename it over ``path`` on success.

    Parameters
    ----------
    path : str or Path
        The final output file.
    force : bool
        Replace an existing ``path``. Checked before the body runs, so no work is wasted.
    protect : iterable of str or Path
        Input files: ``path`` may never be one of them (raises OutputError even with force).

    Yields
    ------
    Path
        ``DIR/.NAME.tmp-PID``; the body writes the complete file there.

    Raises
    ------
    OutputError
        ``path`` exists without ``force``, is an input, its folder is missing, or writing
        failed (an OSError in the body). On any exception the temporary is removed.
    """
    path = Path(path)
    check_output(path, force, protect)
    if path.is_dir():
        raise OutputError("is a folder, not a file", path=str(path), hint="choose another -o")
    tmp = temporary_sibling(path)
    remove_path(tmp)  # a stale one from a killed run that had the same PID
    with cleanup_on_failure(path, lambda: remove_path(tmp)):
        yield tmp
        if not tmp.is_file():
            raise OutputError("nothing was written", path=str(path))
        os.replace(tmp, path)


@contextmanager
def atomic_directory(path, force: bool = False, protect: Iterable = ()) -> Iterator[Path]:
    """Yield a temporary folder for one output folder; put it at ``path`` on success.

    With ``force`` an existing ``path`` is moved aside only once the new folder is complete,
    then deleted; if the final rename fails the old one is put back.

    Parameters
    ----------
    path : str or Path
        The final output folder.
    force : bool
        Replace an existing ``path`` (checked before the body runs).
    protect : iterable of str or Path
        Input files that must not lie inside ``path`` (their folder is never replaced).

    Yields
    ------
    Path
        ``PARENT/.NAME.tmp-PID``, an empty folder already created.
    """
    path = Path(path)
    check_output(path, force, ())
    for source in protect:
        source = Path(source).resolve()
        if path.resolve() == source or path.resolve() in source.parents:
            raise OutputError(
                "the output folder would replace the input", path=str(path),
                hint="choose another -o",
            )
    tmp = temporary_sibling(path)
    old = temporary_sibling(path, "old")
    remove_path(tmp)
    with cleanup_on_failure(path, lambda: remove_path(tmp)):
        tmp.mkdir()
        yield tmp
        if path.exists() or path.is_symlink():
            remove_path(old)
            os.replace(path, old)
            try:
                os.replace(tmp, path)
            except BaseException:
                os.replace(old, path)
                raise
            remove_path(old)
        else:
            os.replace(tmp, path)
