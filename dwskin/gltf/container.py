"""The glTF container as bytes: GLB chunks, the JSON, the buffers, embedded images.

One layer for the reader (`dwskin.gltf.read`) and every writer (`dwskin.gltf.write`,
`dwskin.gltf.copy`): a GLB is a 12-byte header, a JSON chunk padded with spaces and a BIN
chunk padded with zeros (glTF 2.0 §4.4); a .gltf is the JSON alone, its buffers data URIs or
files beside it, read only through `dwskin.external` (inside its folder, regular files, never
past byteLength, only buffers something uses). Every allocation a file asks for is counted by
a `Budget` against `dwskin.limits` before it is made.
"""

from __future__ import annotations

import copy
import json
import os
import shutil
import stat
import struct
from pathlib import Path
from typing import TYPE_CHECKING

from dwskin import external
from dwskin.errors import InputError, OutputError
from dwskin.limits import Limits, check_limit

if TYPE_CHECKING:  # numpy is imported where buffers are read (load_buffers)
    import numpy as np

GLB_MAGIC = b"glTF"
GLB_CHUNK_JSON = 0x4E4F534A
GLB_CHUNK_BIN = 0x004E4942

VALIDATOR_HINT = "check it with the Khronos glTF-Validator and re-export it"


# --------------------------------------------------------------------------- reading


def parse_json(data: bytes | bytearray, name: str) -> dict:
    """The glTF JSON dict of a .glb's or .gltf's bytes (InputError when it is neither)."""
    return parse_container(data, Path(name), name)[0]


def parse_container(data: bytes, path: Path, name: str) -> tuple[dict, memoryview | None]:
    """(raw JSON dict, GLB binary chunk or None) of a .glb or .gltf file's bytes."""
    if data[:4] == GLB_MAGIC:
        text, bin_chunk = _parse_glb(data, name)
    elif path.suffix.lower() == ".glb":
        raise InputError(f"is not a GLB file (it starts with {data[:4]!r}, not the magic b'glTF')",
                         name, hint="give a .glb or .gltf file exported as glTF 2.0")
    else:
        text, bin_chunk = data, None
    try:
        raw = json.loads(text.decode("utf-8-sig"))
    except UnicodeDecodeError as exc:
        raise InputError(f"is not a glTF file (its JSON is not UTF-8 text: {exc.reason})", name,
                         hint="give a .glb or .gltf file exported as glTF 2.0") from exc
    except json.JSONDecodeError as exc:
        raise InputError(f"is not a glTF file (invalid JSON at line {exc.lineno} column "
                         f"{exc.colno}: {exc.msg})", name,
                         hint="give a .glb or .gltf file exported as glTF 2.0") from exc
    if not isinstance(raw, dict):
        raise InputError("is not a glTF file (its JSON is not an object)", name,
                         hint="give a .glb or .gltf file exported as glTF 2.0")
    return raw, bin_chunk


def _parse_glb(data: bytes, name: str) -> tuple[bytes, memoryview | None]:
    """(JSON chunk, BIN chunk (a view into ``data``) or None) of a GLB container (glTF 2.0 §4.4)."""
    truncated = "re-export or re-download it; the file is cut short"
    if len(data) < 12:
        raise InputError(f"is a truncated GLB ({len(data)} bytes, shorter than its header)", name,
                         hint=truncated)
    _, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise InputError(f"is a GLB container of version {version}; dwskin reads glTF 2.0 only",
                         name, hint="convert it to glTF 2.0")
    if length > len(data):
        raise InputError(f"is a truncated GLB (its header says {length} bytes, the file has "
                         f"{len(data)})", name, hint=truncated)
    chunks = []
    offset = 12
    view = memoryview(data)  # why: the chunks as views; slicing the bytes copied the BIN chunk
    while offset < length:
        if offset + 8 > length:
            raise InputError(f"is a truncated GLB (chunk header at byte {offset} runs past the "
                             f"end, {length})", name, hint=truncated)
        chunk_length, chunk_type = struct.unpack_from("<II", data, offset)
        offset += 8
        if offset + chunk_length > length:
            raise InputError(f"is a truncated GLB (chunk {len(chunks)} of {chunk_length} bytes "
                             f"at byte {offset} runs past the end, {length})", name, hint=truncated)
        chunks.append((chunk_type, view[offset:offset + chunk_length]))
        offset += chunk_length
    if not chunks or chunks[0][0] != GLB_CHUNK_JSON:
        raise InputError("is not a valid GLB (its first chunk is not JSON)", name, hint=VALIDATOR_HINT)
    bins = [chunk for kind, chunk in chunks[1:] if kind == GLB_CHUNK_BIN]
    # why: some exporters pad the JSON chunk with NUL instead of spaces
    return bytes(chunks[0][1]).rstrip(b"\x00 "), (bins[0] if bins else None)


class Budget:
    """Bytes of buffers and decoded arrays one load holds, checked before each allocation.

    A file of kilobytes can declare gigabytes (a 2^24-element accessor of zeros, a huge
    byteLength), so every allocation the file asks for is added here first and refused by
    `dwskin.limits.check_limit` when the total would pass ``limits.memory``.
    """

    def __init__(self, name: str, limits: Limits, used: int = 0):
        self.name = name
        self.limits = limits
        self.used = int(used)

    def need(self, nbytes: int, what: str, keep: bool = True) -> None:
        """Refuse ``what`` when ``nbytes`` more would pass the limit; count them when ``keep``."""
        check_limit("memory", self.used + nbytes, what, self.limits, self.name,
                    hint="the file declares more data than it is likely to hold")
        if keep:
            self.used += int(nbytes)


def load_buffers(raw: dict, name: str, bin_chunk: memoryview | None,
                 budget: Budget) -> list[np.ndarray | None]:
    """(byteLength,) uint8 of every used buffer, None for the others.

    A buffer is the GLB chunk, a data URI, or a file inside the .gltf's folder
    (`dwskin.external`); a buffer no used bufferView lies in is not read at all.
    """
    import numpy as np  # here: a batch's parent reads inputs' JSON through this module, numpy-free

    used = external.used_buffers(raw)
    folder = external.asset_folder(name)
    buffers: list[np.ndarray | None] = []
    for i, buffer in enumerate(raw.get("buffers") or []):
        uri, declared = buffer.get("uri"), buffer.get("byteLength")
        if not isinstance(declared, int) or isinstance(declared, bool) or declared < 0:
            raise InputError(f"buffer {i} has no valid byteLength", name, hint=VALIDATOR_HINT)
        if i not in used:
            buffers.append(None)  # why: never read, so an unused uri cannot reach any file
            continue
        if uri is None:
            if i != 0 or bin_chunk is None:
                raise InputError(f"buffer {i} has no uri and there is no GLB binary chunk for it",
                                 name, hint=VALIDATOR_HINT)
            if len(bin_chunk) < declared:
                raise InputError(f"buffer {i} (the GLB binary chunk) has {len(bin_chunk)} bytes, "
                                 f"the file declares {declared}", name,
                                 hint="the file is truncated or belongs to another export")
            data = bin_chunk[:declared]
        else:
            budget.need(declared, f"reading buffer {i}")  # why: refused before a byte is read
            _, data = external.read_uri(uri, folder, name, f"buffer {i}", declared)
        array = np.frombuffer(data, dtype=np.uint8)
        array.flags.writeable = False
        buffers.append(array)
    return buffers


# --------------------------------------------------------------------------- what a copy carries


def used_document(doc: dict) -> tuple[dict, list[int]]:
    """A copy of ``doc`` without what nothing uses, and the input index of each image kept.

    Images no texture uses are dropped (texture sources renumbered), and so are the
    bufferViews of buffers nothing uses (every ``bufferView`` field renumbered), so a copy
    built from it neither reads nor carries them.
    """
    doc = copy.deepcopy(doc)
    used_images = external.used_images(doc)
    images = doc.get("images") or []
    kept = [i for i in range(len(images)) if i in used_images]
    if "images" in doc:
        new_image = {old: new for new, old in enumerate(kept)}
        doc["images"] = [images[i] for i in kept]
        for texture in doc.get("textures") or []:
            if not isinstance(texture, dict):
                continue
            holders = [texture] + [e for e in (texture.get("extensions") or {}).values()
                                   if isinstance(e, dict)]
            for holder in holders:
                if holder.get("source") in new_image:
                    holder["source"] = new_image[holder["source"]]
        if not doc["images"]:
            del doc["images"]
    used_buffers = external.used_buffers(doc)
    views = doc.get("bufferViews") or []
    buffer_count = len(doc.get("buffers") or [])
    new_view, kept_views = {}, []
    for v, view in enumerate(views):
        buffer = view.get("buffer") if isinstance(view, dict) else None
        if buffer in used_buffers:
            if not isinstance(buffer, int) or buffer >= buffer_count:
                raise InputError(f"bufferView {v} refers to buffer {buffer!r}, but the file has "
                                 f"{buffer_count} buffers")
            new_view[v] = len(kept_views)
            kept_views.append(view)
    if len(kept_views) != len(views):
        doc["bufferViews"] = kept_views
        stack = [value for key, value in doc.items() if key not in ("bufferViews", "buffers")]
        while stack:  # why: iterative; extensions may nest bufferView fields anywhere
            item = stack.pop()
            if isinstance(item, dict):
                if item.get("bufferView") in new_view and not isinstance(item.get("bufferView"), bool):
                    item["bufferView"] = new_view[item["bufferView"]]
                stack.extend(item.values())
            elif isinstance(item, list):
                stack.extend(item)
    return doc, kept


# --------------------------------------------------------------------------- writing


def json_bytes(doc: dict) -> bytes:
    """Compact UTF-8 JSON of a glTF document (stable: insertion order, no NaN)."""
    try:
        text = json.dumps(doc, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    except ValueError as exc:
        raise OutputError(f"the glTF JSON would hold a NaN or infinity ({exc})") from exc
    return text.encode("utf-8")


def write_container(out, doc: dict, bin_length: int, bin_source=None, buffer: dict | None = None):
    """Write a GLB: header, JSON chunk (space padded), BIN chunk (zero padded).

    Parameters
    ----------
    out : binary file object
    doc : dict
        The glTF JSON; its ``buffers`` is set to the one GLB buffer (``buffer`` gives that
        entry's other fields, e.g. the input's name or extras).
    bin_length : int
        Bytes of BIN data.
    bin_source : bytes, or a binary file object positioned at the start of the BIN data
    """
    if bin_length:
        entry = dict(buffer or {})
        entry.pop("uri", None)
        entry["byteLength"] = bin_length
        doc["buffers"] = [entry]
    else:
        doc.pop("buffers", None)
    text = json_bytes(doc)
    text += b" " * (-len(text) % 4)
    bin_pad = -bin_length % 4
    total = 12 + 8 + len(text) + (8 + bin_length + bin_pad if bin_length else 0)
    if total >= 2**32:
        raise OutputError("the file would exceed the 4 GiB limit of a GLB",
                          hint="write fewer frames per file")
    out.write(struct.pack("<4sII", GLB_MAGIC, 2, total))
    out.write(struct.pack("<II", len(text), GLB_CHUNK_JSON))
    out.write(text)
    if bin_length:
        out.write(struct.pack("<II", bin_length + bin_pad, GLB_CHUNK_BIN))
        if isinstance(bin_source, (bytes, bytearray, memoryview)):
            out.write(bin_source[:bin_length])
        else:
            shutil.copyfileobj(bin_source, out, 1 << 20)
        out.write(b"\0" * bin_pad)


# --------------------------------------------------------------------------- images

IMAGE_MAGIC = (
    (b"\x89PNG\r\n\x1a\n", "image/png"),
    (b"\xff\xd8\xff", "image/jpeg"),
    (b"\xabKTX 20\xbb", "image/ktx2"),
)


def image_mime(data, declared: str | None, what: str, path=None, media: str | None = None) -> str:
    """The mime type of an image's bytes, by their magic: PNG, JPEG, WebP or KTX2.

    An image's bytes must be the kind it claims: its ``mimeType`` (or its data URI's
    ``image/…`` media type) must be the kind found, and bytes of no image kind (text, an
    archive, someone's ``/etc/passwd``) are refused, so no output embeds them.
    """
    found = None
    for magic, mime in IMAGE_MAGIC:
        if bytes(data[: len(magic)]) == magic:
            found = mime
    if bytes(data[:4]) == b"RIFF" and bytes(data[8:12]) == b"WEBP":
        found = "image/webp"
    if declared is None and media and media.startswith("image/"):
        declared = media
    name = None if path is None else str(path)
    if found is None:
        raise InputError(f"{what} is not a PNG, JPEG, WebP or KTX2 image"
                         f"{f' (it is declared {declared})' if declared else ''}", name,
                         hint="re-export its texture as PNG or JPEG")
    if declared and declared != found:
        raise InputError(f"{what} is declared {external.printable(declared, 40)} but holds "
                         f"{found}", name, hint="fix its mimeType or re-export the texture")
    return found


def image_bytes(name: str, buffers: list, doc: dict, image: dict, what: str) -> tuple[bytes, str | None]:
    """(bytes, data URI media type or None) of a used image of ``doc`` (`dwskin.gltf.copy.used_document`).

    ``name`` is the input file (its folder is the only one a uri may reach) and ``buffers``
    its loaded buffers (`load_buffers`), indexed as ``doc["buffers"]``.
    """
    if "bufferView" in image:
        try:
            view = doc["bufferViews"][image["bufferView"]]
            start = view.get("byteOffset", 0)
            blob = buffers[view["buffer"]]
            data = blob[start : start + view["byteLength"]]
        except (KeyError, IndexError, TypeError):
            raise InputError(f"{what} refers to a bufferView that is not there",
                             path=name) from None
        return data, None
    if "uri" in image:
        def magic(head: bytes) -> None:  # why: refused before a huge non-image file is read
            image_mime(head, image.get("mimeType"), what, name)

        media, data = external.read_uri(image["uri"], external.asset_folder(name), name, what,
                                         head=magic)
        return data, media
    raise InputError(f"{what} has neither uri nor bufferView", path=name)


def _json_part(name: str) -> bytes | bytearray:
    """A .gltf's bytes, or a .glb's header and JSON chunk only: the BIN chunk (most of a GLB)
    is not read to list what the file refers to."""
    if not _starts_as_glb(name):
        return external.read_input(name)  # a .gltf, or not a glTF at all: the parser says which
    try:
        start = external.read_regular(name, 20, name, "the file")
    except InputError:
        return external.read_input(name)  # shorter than a GLB header: the parser words the error
    json_length = struct.unpack_from("<I", start, 12)[0]
    data = external.read_regular(name, 20 + json_length, name, "the file")
    # the header's total set to what was read, so the GLB parser takes the JSON chunk alone
    struct.pack_into("<I", data, 8, len(data))
    return data


def _starts_as_glb(name: str) -> bool:
    try:
        with open(name, "rb", buffering=0, opener=lambda p, f: os.open(p, f | getattr(os, "O_NONBLOCK", 0))) as fh:
            return stat.S_ISREG(os.fstat(fh.fileno()).st_mode) and fh.read(4) == b"glTF"
    except OSError:
        return False


def referenced_files(path: str | os.PathLike) -> list[Path]:
    """The input's realpath and the realpath of every external file a load of it reads.

    From the JSON alone (no buffer is read): the used buffers' and images' URIs, resolved
    under :mod:`dwskin.external`'s rules.

    Raises
    ------
    InputError
        The file cannot be read or parsed, or one of its URIs is refused.
    """
    name = os.fspath(path)
    return external.files_of(parse_json(_json_part(name), name), name)
