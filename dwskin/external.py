"""What an input file may make dwskin read: the one place that resolves and reads its URIs.

A glTF file from anywhere names the files it wants read (``buffers[i].uri``,
``images[i].uri``), so the rules are applied here, once, for the loader (`dwskin.gltf.read`) and
the writers (`dwskin.gltf.write`, `dwskin.gltf.copy`) alike:

* a relative URI is percent-decoded and resolved with its symlinks (``os.path.realpath``); it
  must land inside the asset's folder (the realpath of the folder holding the .gltf). An
  absolute path, a ``../`` escape (plain or ``%2E%2E%2F``), a symlink to outside, a scheme
  other than ``data:``, a NUL byte or a backslash-absolute path is refused with one line that
  names the file and the URI and says nothing of the target (the same line whether it exists
  or not);
* only regular files are read (a FIFO cannot hang, ``/dev/zero`` cannot fill memory), and
  never more than the ``byteLength`` the document declares, checked against the memory limit
  (`dwskin.limits`) before a byte is read; data URIs are bounded the same way;
* only what the document uses is read: a buffer that no used bufferView references, an image
  no texture uses (`used_buffers`, `used_images`).

`files_of` lists every file a load of a parsed document would read, so outputs can be kept
from replacing or containing any of them (`dwskin.gltf.container.referenced_files` parses the
document's JSON for it: the container's bytes are the glTF layer's).
"""

from __future__ import annotations

import base64
import binascii
import io
import os
import re
import stat
import urllib.parse
from pathlib import Path
from typing import Any, Callable

from dwskin import errors
from dwskin.errors import InputError
from dwskin.limits import check_limit

#: a URI scheme (RFC 3986 §3.1); ``C:`` of a Windows path matches too, and is refused the same way
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")

#: what a refused URI's line tells the user to do
_INSIDE_HINT = "dwskin reads only files inside the asset's folder; copy the file next to the .gltf"

#: longest URI shown in an error line (data URIs are megabytes long)
_SHOWN = 80


def printable(text: str, limit: int = _SHOWN) -> str:
    """``text`` quoted, terminal-safe (`dwskin.errors.printable`), cut at ``limit`` characters.

    Names and URIs come from the file; printed raw, an escape sequence in one reaches the
    user's terminal, and a data URI is megabytes long.
    """
    text = str(text)
    return f"'{errors.printable(text[:limit])}{'...' if len(text) > limit else ''}'"


def asset_folder(path: str | os.PathLike) -> str:
    """The realpath of the folder holding the input file: the only folder its URIs may reach."""
    return os.path.realpath(os.path.dirname(os.path.abspath(os.fspath(path))))


def resolve_uri(uri: Any, folder: str, name: str, what: str) -> str:
    """The realpath of the file a relative URI names inside ``folder``, or InputError.

    Parameters
    ----------
    uri : the document's ``uri`` value (not a ``data:`` URI)
    folder : `asset_folder` of the input
    name : the input file, for the error line
    what : e.g. ``"buffer 1"`` or ``"image 0"``
    """
    if not isinstance(uri, str) or not uri:
        raise InputError(f"{what} has a uri that is not a non-empty string", name)
    refused = InputError(f"{what} uri {printable(uri)} is refused: it is not a relative path "
                         "inside the asset's folder", name, hint=_INSIDE_HINT)
    if "\x00" in uri or _SCHEME.match(uri):
        raise refused
    decoded = urllib.parse.unquote(uri)
    # why: a URI has no backslashes; Windows exporters write them as separators, so they are
    # read as separators (``textures\skin.png`` works, ``\etc\passwd`` is absolute)
    decoded = decoded.replace("\\", "/")
    if "\x00" in decoded or decoded.startswith("/") or _SCHEME.match(decoded):
        raise refused
    target = os.path.realpath(os.path.join(folder, decoded))
    if os.path.commonpath([folder, target]) != folder or target == folder:
        raise refused
    return target


def read_regular(target: str, length: int | None, name: str, what: str,
                 shown: str | None = None, head: Callable[[bytes], Any] | None = None,
                 most: int | None = None) -> bytearray:
    """Exactly ``length`` bytes from the start of the regular file ``target`` (all when None).

    Opened without following a final symlink and without blocking (a FIFO or a device is
    refused by ``fstat`` before any read), the length checked against the memory limit before
    reading, and read by a bounded loop: a longer file is not read past ``length``, a shorter
    one is an InputError.

    Parameters
    ----------
    target : an already resolved path (`resolve_uri`), or the input file the user named
    length : bytes the document declares (``byteLength``), or None for the whole file
    name : the input file, for the error line
    what : e.g. ``"buffer 1 (uri 'data.bin')"``, or ``"the file"`` for the input itself
    shown : how the error lines name it (default ``what``)
    head : called with the file's first 32 bytes before the rest is read (an image's magic
        is checked before a huge file is read whole)
    most : the most bytes a whole file (``length`` None) may have, e.g. a clip file's
    """
    shown = shown or what
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    if target != name:
        flags |= getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(target, flags)
    except OSError as exc:
        raise InputError(f"{shown} cannot be read ({exc.strerror or exc})", name,
                         hint="check the path and the file's permissions") from exc
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        raise InputError(f"{shown} is not a regular file", name,
                         hint="dwskin reads only regular files, not devices, pipes or folders")
    with io.FileIO(fd, "rb", closefd=True) as handle:
        if head is not None:
            head(os.pread(fd, 32, 0))
        if length is None:
            length = info.st_size
            if most is not None and length > most:
                raise InputError(f"{shown} has {length} bytes, more than the {most} it may have",
                                 name)
        check_limit("memory", length, f"reading {what}", path=name)
        try:
            data = bytearray(length)
        except MemoryError:
            raise InputError(f"{shown} needs {length} bytes, more memory than this process "
                             "can have", name) from None
        view = memoryview(data)
        got = 0
        while got < length:
            try:
                step = handle.readinto(view[got:])
            except OSError as exc:
                raise InputError(f"{shown} cannot be read ({exc.strerror or exc})", name) from exc
            if not step:
                break
            got += step
        view.release()
    if got < length:
        raise InputError(f"{shown} is shorter than its declared byteLength ({length} bytes; "
                         f"the file has {got} bytes)", name,
                         hint="the file is truncated or belongs to another export")
    return data


def data_uri(uri: str, length: int | None, name: str, what: str) -> tuple[str, bytes]:
    """(media type, bytes) of a ``data:`` URI, base64 or percent-encoded.

    With a ``length`` (a buffer's byteLength) only that many bytes are decoded and a shorter
    payload is an InputError; without one (an image) the decoded size is checked against the
    memory limit first.
    """
    head, comma, payload = uri[5:].partition(",")
    if not comma:
        raise InputError(f"{what} has a data URI without a comma", name)
    media = head.split(";")[0]
    base64_coded = head.endswith(";base64")
    estimate = len(payload) * 3 // 4 if base64_coded else len(payload)
    if length is None:
        check_limit("memory", estimate, f"decoding the data URI of {what}", path=name)
    try:
        if base64_coded:
            # why: decoding only the characters byteLength needs; exporters do not wrap base64,
            # and a payload with whitespace in it is decoded whole (it is in memory already)
            needed = payload if length is None else payload[: -(-length // 3) * 4]
            data = base64.b64decode(needed)
            if length is not None and len(data) < length and len(needed) < len(payload):
                data = base64.b64decode(payload)
        else:
            data = urllib.parse.unquote_to_bytes(payload)
    except (binascii.Error, ValueError) as exc:
        raise InputError(f"{what} has a broken data URI ({exc})", name) from exc
    if length is not None:
        if len(data) < length:
            raise InputError(f"{what}: its data URI is shorter than its declared byteLength "
                             f"({length} bytes; the data has {len(data)} bytes)", name)
        data = data[:length]
    return media, data


def read_uri(uri: Any, folder: str, name: str, what: str, length: int | None = None,
             head: Callable[[bytes], Any] | None = None) -> tuple[str | None, bytes | bytearray]:
    """(media type or None, bytes) of a buffer's or image's URI under the module's rules.

    Parameters
    ----------
    uri : the document's ``uri``
    folder : `asset_folder` of the input
    name : the input file, for error lines
    what : e.g. ``"buffer 1"``
    length : the declared byteLength (buffers); None reads a whole file (images)
    head : for a file, called with its first bytes before it is read (`read_regular`)
    """
    if isinstance(uri, str) and uri.startswith("data:"):
        return data_uri(uri, length, name, what)
    target = resolve_uri(uri, folder, name, what)
    shown = f"{what} (uri {printable(uri)})"
    return None, read_regular(target, length, name, shown, shown, head)


def read_input(path: str | os.PathLike) -> bytearray:
    """The bytes of the input file the user named: a regular file, within the memory limit."""
    name = os.fspath(path)
    return read_regular(name, None, name, "the file", "the file")


# --------------------------------------------------------------------------- what is used


def _index(value: Any) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else None


def used_images(doc: dict) -> set[int]:
    """Images a texture uses (``texture.source`` or an extension's ``source``, e.g. WebP, KTX2)."""
    used = set()
    for texture in doc.get("textures") or []:
        if not isinstance(texture, dict):
            continue
        sources = [texture.get("source")]
        extensions = texture.get("extensions")
        if isinstance(extensions, dict):
            sources += [e.get("source") for e in extensions.values() if isinstance(e, dict)]
        used.update(i for i in map(_index, sources) if i is not None)
    return used


def used_views(doc: dict) -> set[int]:
    """bufferViews something uses: any ``bufferView`` field outside unused images.

    Accessors (and their sparse parts), used images and extensions (e.g. a Draco primitive's
    ``bufferView``) all refer to bufferViews by that one field name.
    """
    images = used_images(doc)
    stack = [value for key, value in doc.items() if key not in ("images", "bufferViews", "buffers")]
    stack += [image for i, image in enumerate(doc.get("images") or []) if i in images]
    used = set()
    while stack:  # why: iterative; a file can nest JSON deeper than Python's recursion limit
        item = stack.pop()
        if isinstance(item, dict):
            view = _index(item.get("bufferView"))
            if view is not None:
                used.add(view)
            stack.extend(item.values())
        elif isinstance(item, list):
            stack.extend(item)
    return used


def used_buffers(doc: dict) -> set[int]:
    """Buffers a used bufferView (`used_views`) lies in; the others are never read."""
    views = doc.get("bufferViews") or []
    used = set()
    for v in used_views(doc):
        if v < len(views) and isinstance(views[v], dict):
            buffer = _index(views[v].get("buffer"))
            if buffer is not None:
                used.add(buffer)
    return used


def external_uris(doc: dict) -> list[tuple[str, str]]:
    """(what, uri) of every file URI the document's used buffers and images name (no data URIs)."""
    found = []
    for kind, items, used in (("buffer", doc.get("buffers") or [], used_buffers(doc)),
                              ("image", doc.get("images") or [], used_images(doc))):
        for i in sorted(used):
            item = items[i] if i < len(items) else None
            uri = item.get("uri") if isinstance(item, dict) else None
            if uri is not None and not (isinstance(uri, str) and uri.startswith("data:")):
                found.append((f"{kind} {i}", uri))
    return found


def files_of(doc: dict, name: str) -> list[Path]:
    """The realpath of ``name`` and of every file its parsed JSON ``doc`` has read
    (`external_uris`, resolved by `resolve_uri`), each once, in that order."""
    folder = asset_folder(name)
    files = [Path(os.path.realpath(name))]
    for what, uri in external_uris(doc):
        target = Path(resolve_uri(uri, folder, name, what))
        if target not in files:
            files.append(target)
    return files
