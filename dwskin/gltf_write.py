"""Writers of binary glTF 2.0 (.glb): static frame meshes, the streamed morph-target bake, and
the weights copy of an input asset.

Every writer assembles the GLB container itself from a JSON dict and BIN bytes (a 12-byte
header, the JSON chunk padded with spaces, the BIN chunk padded with zeros, every bufferView
4-byte aligned): pygltflib 1.16.5 writes ``"byteOffset": 0`` on accessors without a
bufferView and drops ``node.weights``, which the Khronos glTF-Validator and viewers reject.
Output is a pure function of the inputs (no timestamps, stable ordering, compact JSON), and
every file goes through `dwskin.atomic` (temporary name, renamed when complete).

Raw glTF JSON is read here too (`read_raw`): the copy writer works on the input's own JSON
dict so that nothing it had is lost.
"""

from __future__ import annotations

import copy
import io
import json
import os
import re
import shutil
import struct
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dwskin import __version__, external
from dwskin.asset import SkinnedPrimitive
from dwskin.atomic import atomic_file, check_output, cleanup_on_failure, protected_files
from dwskin.errors import InputError, OutputError
from dwskin.limits import check_limit

GENERATOR = f"dwskin {__version__}"

GLB_MAGIC = 0x46546C67  # b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963

#: glTF accessor componentType -> numpy dtype (little endian)
COMPONENT_DTYPES = {
    5120: np.dtype("<i1"),
    5121: np.dtype("<u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
#: numpy dtype -> glTF componentType
DTYPE_COMPONENTS = {dt: ct for ct, dt in COMPONENT_DTYPES.items()}
#: accessor type -> components per element
TYPE_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
WIDTH_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}

#: vertex attributes a frame mesh borrows from its input unchanged: they do not move with
#: skinning (TANGENT does, so it is dropped; viewers derive tangents when a normal map needs them)
STATIC_ATTRIBUTE = re.compile(r"^(TEXCOORD|COLOR)_\d+$")

#: the image kinds a GLB may embed, by their first bytes
IMAGE_MAGIC = (
    (b"\x89PNG\r\n\x1a\n", "image/png"),
    (b"\xff\xd8\xff", "image/jpeg"),
    (b"\xabKTX 20\xbb", "image/ktx2"),
)


# --------------------------------------------------------------------------- reading raw glTF


@dataclass
class RawGltf:
    """An input file as its own JSON dict and the bytes of each of its buffers.

    path : Path
    doc : dict                 the parsed glTF JSON, untouched
    buffers : list[bytes | None]   ``doc["buffers"][i]`` resolved (GLB BIN chunk, data URI,
                               file inside the folder), exactly byteLength long; None for a
                               buffer no used bufferView lies in (never read)
    """

    path: Path
    doc: dict
    buffers: list[bytes | bytearray | memoryview | None]

    @property
    def folder(self) -> str:
        """The realpath of the input's folder, the only one its URIs may reach."""
        return external.asset_folder(self.path)


def _parse_glb(data: bytes, path: Path) -> tuple[dict, bytes | None]:
    """(JSON dict, BIN chunk or None) of a GLB file's bytes."""
    if len(data) < 20:
        raise InputError("too short to be a GLB file", path=str(path))
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != GLB_MAGIC or version != 2:
        raise InputError("not a glTF 2.0 binary (.glb) file", path=str(path))
    offset, doc, binary = 12, None, None
    while offset + 8 <= min(length, len(data)):
        size, kind = struct.unpack_from("<II", data, offset)
        chunk = data[offset + 8 : offset + 8 + size]
        if kind == CHUNK_JSON and doc is None:
            doc = _parse_json(chunk, path)
        elif kind == CHUNK_BIN and binary is None:
            binary = chunk
        offset += 8 + size
    if doc is None:
        raise InputError("the GLB file has no JSON chunk", path=str(path))
    return doc, binary


def _parse_json(text: bytes, path: Path) -> dict:
    try:
        doc = json.loads(text.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"the glTF JSON cannot be parsed ({exc})", path=str(path)) from exc
    if not isinstance(doc, dict):
        raise InputError("the glTF JSON is not an object", path=str(path))
    return doc


def read_uri(uri: str, folder, path: Path, what: str = "a uri",
             length: int | None = None) -> tuple[str | None, bytes | bytearray]:
    """(media type or None, bytes) of a buffer or image URI: a data URI or a file inside
    ``folder`` (``RawGltf.folder``), read under the rules of `dwskin.external`."""
    return external.read_uri(uri, os.fspath(folder), str(path), what, length)


def read_raw(path) -> RawGltf:
    """Read a .glb, an embedded .gltf or a .gltf with external files as JSON + buffer bytes.

    Only the buffers a used bufferView lies in are read (`dwskin.external.used_buffers`),
    each exactly its byteLength. Raises InputError when the file cannot be read or a buffer
    is missing, short or refused.
    """
    path = Path(path)
    data = external.read_input(path)
    if data[:4] == b"glTF":
        doc, binary = _parse_glb(data, path)
    else:
        doc, binary = _parse_json(data, path), None
    used = external.used_buffers(doc)
    folder = external.asset_folder(path)
    buffers = []
    for i, buf in enumerate(doc.get("buffers", [])):
        length = buf.get("byteLength") if isinstance(buf, dict) else None
        if not isinstance(length, int) or isinstance(length, bool) or length < 0:
            raise InputError(f"buffer {i} has no valid byteLength", path=str(path))
        if i not in used:
            buffers.append(None)  # why: never read, never copied
            continue
        if "uri" in buf:
            blob = read_uri(buf["uri"], folder, path, f"buffer {i}", length)[1]
        elif i == 0 and binary is not None:
            blob = binary
        else:
            raise InputError(f"buffer {i} has no data", path=str(path))
        if len(blob) < length:
            raise InputError(
                f"buffer {i} holds {len(blob)} bytes, less than its byteLength {length}",
                path=str(path),
            )
        buffers.append(blob[:length])
    return RawGltf(path=path, doc=doc, buffers=buffers)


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


def decode_accessor(raw: RawGltf, index: int) -> np.ndarray:
    """(count, width) array of an accessor's stored values, in its componentType's dtype.

    Follows byteStride and sparse substitution; an accessor without a bufferView is zeros.
    Matrix accessors' column padding is not handled (only vertex attributes are read here).
    """
    try:
        acc = raw.doc["accessors"][index]
        dtype = COMPONENT_DTYPES[acc["componentType"]]
        width, count = TYPE_WIDTHS[acc["type"]], int(acc["count"])
    except (KeyError, IndexError, TypeError, ValueError):
        raise InputError(f"accessor {index} is not a valid accessor", path=str(raw.path)) from None
    check_limit("memory", count * width * dtype.itemsize, f"decoding accessor {index}",
                path=str(raw.path))
    out = np.zeros((count, width), dtype=dtype)
    if "bufferView" in acc:
        out[:] = _read_elements(raw, acc["bufferView"], acc.get("byteOffset", 0), count,
                                dtype, width)
    sparse = acc.get("sparse")
    if sparse:
        n = int(sparse["count"])
        idx = sparse["indices"]
        where = _read_elements(raw, idx["bufferView"], idx.get("byteOffset", 0), n,
                               COMPONENT_DTYPES[idx["componentType"]], 1)[:, 0]
        val = sparse["values"]
        if n and not 0 <= int(where.max()) < count:
            raise InputError(f"accessor {index} has sparse index {int(where.max())} past its "
                             f"{count} elements", path=str(raw.path))
        out[where.astype(np.int64)] = _read_elements(
            raw, val["bufferView"], val.get("byteOffset", 0), n, dtype, width)
    return out


def _read_elements(raw: RawGltf, view_index: int, offset: int, count: int, dtype,
                   width: int) -> np.ndarray:
    """(count, width) elements of a bufferView, following its byteStride."""
    view = raw.doc["bufferViews"][view_index]
    blob = raw.buffers[view["buffer"]]
    if blob is None:  # pragma: no cover - an accessor's view makes its buffer used
        raise InputError(f"bufferView {view_index} lies in a buffer that was not read",
                         path=str(raw.path))
    element = dtype.itemsize * width
    stride = view.get("byteStride") or element
    start = view.get("byteOffset", 0) + offset
    if count == 0:
        return np.zeros((0, width), dtype=dtype)
    span = stride * (count - 1) + element
    if start + span > len(blob):
        raise InputError(f"bufferView {view_index} runs past the end of its buffer",
                         path=str(raw.path))
    rows = np.lib.stride_tricks.as_strided(np.frombuffer(blob, np.uint8, span, start),
                                           shape=(count, element), strides=(stride, 1))
    return rows.copy().view(dtype).reshape(count, width)


# --------------------------------------------------------------------------- the GLB container


class BinChunk:
    """The BIN chunk under construction, written to a binary file object as it grows.

    Every bufferView starts on a 4-byte boundary; ``views`` and ``accessors`` are the JSON
    entries made so far (a copy writer may start them from the input's own lists).
    """

    def __init__(self, sink, views: list | None = None, accessors: list | None = None):
        self.sink = sink
        self.length = 0
        self.views = [] if views is None else views
        self.accessors = [] if accessors is None else accessors

    def align(self) -> None:
        pad = -self.length % 4
        if pad:
            self.sink.write(b"\0" * pad)
            self.length += pad

    def raw(self, data) -> int:
        """Append bytes at a 4-byte boundary; returns their offset."""
        self.align()
        start = self.length
        self.sink.write(data)
        self.length += len(data)
        return start

    def view(self, data, target: int | None = None, stride: int | None = None) -> int:
        """Append one bufferView holding ``data``; returns its index."""
        start = self.raw(data)
        entry = {"buffer": 0, "byteOffset": start, "byteLength": len(data)}
        if stride:
            entry["byteStride"] = stride
        if target:
            entry["target"] = target
        self.views.append(entry)
        return len(self.views) - 1

    def accessor(self, values: np.ndarray, target: int | None = ARRAY_BUFFER,
                 normalized: bool = False, bounds: bool = False) -> int:
        """Append an accessor (its own bufferView) for (count,) or (count, width) ``values``.

        The dtype must be a glTF component type. Vertex attribute elements are padded to a
        multiple of 4 bytes (a byteStride) as glTF requires. ``bounds`` writes min/max, taken
        from the stored values themselves so they match exactly.
        """
        values = np.ascontiguousarray(values)
        dtype = values.dtype.newbyteorder("<")
        component = DTYPE_COMPONENTS[dtype]
        matrix = values.reshape(len(values), -1).astype(dtype, copy=False)
        count, width = matrix.shape
        element = dtype.itemsize * width
        stride = None
        data = matrix.tobytes()
        if target == ARRAY_BUFFER and element % 4:
            stride = element + (-element % 4)
            rows = np.zeros((count, stride), dtype=np.uint8)
            rows[:, :element] = np.frombuffer(data, dtype=np.uint8).reshape(count, element)
            data = rows.tobytes()
        entry = {
            "bufferView": self.view(data, target, stride),
            "componentType": component,
            "count": count,
            "type": WIDTH_TYPES[width],
        }
        if normalized:
            entry["normalized"] = True
        if bounds and count:
            cast = float if dtype.kind == "f" else int
            entry["min"] = [cast(v) for v in matrix.min(axis=0)]
            entry["max"] = [cast(v) for v in matrix.max(axis=0)]
        self.accessors.append(entry)
        return len(self.accessors) - 1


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
    out.write(struct.pack("<III", GLB_MAGIC, 2, total))
    out.write(struct.pack("<II", len(text), CHUNK_JSON))
    out.write(text)
    if bin_length:
        out.write(struct.pack("<II", bin_length + bin_pad, CHUNK_BIN))
        if isinstance(bin_source, (bytes, bytearray, memoryview)):
            out.write(bin_source[:bin_length])
        else:
            shutil.copyfileobj(bin_source, out, 1 << 20)
        out.write(b"\0" * bin_pad)


def _image_mime(data, declared: str | None, what: str, path=None, media: str | None = None) -> str:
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


def _extension_names(tree) -> set[str]:
    """Names of every extension used anywhere inside a JSON subtree."""
    found: set[str] = set()
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            if isinstance(node.get("extensions"), dict):
                found.update(node["extensions"])
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)
    return found


# --------------------------------------------------------------------------- frame meshes


@dataclass
class FrameSource:
    """What a frame mesh borrows from its input asset (read once, reused for every frame).

    materials, textures, samplers : list[dict]    the input's JSON entries, indices unchanged
    images : list[tuple[dict, bytes, str]]        (JSON entry less uri/bufferView, bytes, mime)
    attributes : dict[(mesh, primitive), dict[str, tuple[ndarray, bool]]]
        TEXCOORD_n / COLOR_n of each input primitive: ((n, w) stored values, normalized)
    node_names : list[str]                        every input node's name (``node{i}`` if none)
    extensions_used, extensions_required : list[str]   the input's, for the copied parts
    """

    materials: list = field(default_factory=list)
    textures: list = field(default_factory=list)
    samplers: list = field(default_factory=list)
    images: list = field(default_factory=list)
    attributes: dict = field(default_factory=dict)
    node_names: list = field(default_factory=list)
    extensions_used: list = field(default_factory=list)
    extensions_required: list = field(default_factory=list)


def read_frame_source(path) -> FrameSource:
    """Materials (with textures, samplers, images) and static attributes of an input file."""
    raw = read_raw(path)
    doc, kept = used_document(raw.doc)  # why: images no texture uses are neither read nor copied
    images = []
    for image, original in zip(doc.get("images", []), kept):
        entry = {k: v for k, v in image.items() if k not in ("uri", "bufferView", "mimeType")}
        what = f"image {original}"
        data, media = _image_bytes(raw, doc, image, what)
        images.append((entry, data, _image_mime(data, image.get("mimeType"), what, raw.path, media)))
    attributes = {}
    for m, mesh in enumerate(doc.get("meshes", [])):
        for p, prim in enumerate(mesh.get("primitives", [])):
            found = {}
            for name in sorted(prim.get("attributes", {})):
                if STATIC_ATTRIBUTE.match(name):
                    index = prim["attributes"][name]
                    found[name] = (decode_accessor(raw, index),
                                   bool(doc["accessors"][index].get("normalized", False)))
            attributes[(m, p)] = found
    return FrameSource(
        materials=copy.deepcopy(doc.get("materials", [])),
        textures=doc.get("textures", []),
        samplers=copy.deepcopy(doc.get("samplers", [])),
        images=images,
        attributes=attributes,
        node_names=[n.get("name") or f"node{i}" for i, n in enumerate(doc.get("nodes", []))],
        extensions_used=list(doc.get("extensionsUsed", [])),
        extensions_required=list(doc.get("extensionsRequired", [])),
    )


def _image_bytes(raw: RawGltf, doc: dict, image: dict, what: str) -> tuple[bytes, str | None]:
    """(bytes, data URI media type or None) of a used image of ``doc`` (`used_document`)."""
    if "bufferView" in image:
        try:
            view = doc["bufferViews"][image["bufferView"]]
            start = view.get("byteOffset", 0)
            blob = raw.buffers[view["buffer"]]
            data = blob[start : start + view["byteLength"]]
        except (KeyError, IndexError, TypeError):
            raise InputError(f"{what} refers to a bufferView that is not there",
                             path=str(raw.path)) from None
        return data, None
    if "uri" in image:
        def magic(head: bytes) -> None:  # why: refused before a huge non-image file is read
            _image_mime(head, image.get("mimeType"), what, raw.path)

        media, data = external.read_uri(image["uri"], raw.folder, str(raw.path), what, head=magic)
        return data, media
    raise InputError(f"{what} has neither uri nor bufferView", path=str(raw.path))


def _as_source(materials_source) -> FrameSource | None:
    if materials_source is None or isinstance(materials_source, FrameSource):
        return materials_source
    return read_frame_source(materials_source)


def _per_primitive(primitives, arrays, name: str, optional: bool = False) -> list:
    """Split ``arrays`` into one float32 (n_i, 3) array (or None) per primitive.

    ``arrays`` is a sequence with one entry per primitive, or one (V, 3) array of all
    primitives' rows concatenated in order (a positions.npy frame).
    """
    counts = [p.vertex_count for p in primitives]
    if arrays is None:
        if optional:
            return [None] * len(primitives)
        raise ValueError(f"{name}: required")
    if isinstance(arrays, np.ndarray):
        if arrays.shape != (sum(counts), 3):
            raise ValueError(f"{name}: shape {arrays.shape}, expected ({sum(counts)}, 3)")
        arrays = np.split(arrays, np.cumsum(counts)[:-1])
    if len(arrays) != len(primitives):
        raise ValueError(f"{name}: {len(arrays)} arrays for {len(primitives)} primitives")
    out = []
    for i, (a, n) in enumerate(zip(arrays, counts)):
        if a is None:
            if not optional:
                raise ValueError(f"{name}[{i}]: required")
            out.append(None)
            continue
        a = np.asarray(a)
        if a.shape != (n, 3):
            raise ValueError(f"{name}[{i}]: shape {a.shape}, expected ({n}, 3)")
        if not np.isfinite(a).all():
            raise OutputError(f"{name} of primitive {i} hold NaN or infinity",
                              hint="the skinning produced invalid values")
        out.append(a.astype(np.float32))
    return out


def unit_normals(normals: np.ndarray) -> np.ndarray:
    """(n, 3) float32 ``n / |n|``; a zero normal becomes +Z (the validator requires unit length)."""
    n64 = np.asarray(normals, dtype=np.float64)
    length = np.linalg.norm(n64, axis=1, keepdims=True)
    out = np.where(length > 0, n64 / np.where(length > 0, length, 1.0), [0.0, 0.0, 1.0])
    return out.astype(np.float32)


def _index_array(indices: np.ndarray, vertex_count: int) -> np.ndarray:
    indices = np.asarray(indices, dtype=np.int64)
    if indices.size and (indices.min() < 0 or indices.max() >= vertex_count):
        raise ValueError(f"indices outside 0..{vertex_count - 1}")
    # 65535 is the primitive-restart value of a uint16 index buffer, so it forces uint32
    wide = indices.size and indices.max() >= 65535
    return indices.astype(np.uint32 if wide else np.uint16)


def _static_document(primitives, positions, normals, source: FrameSource | None,
                     node_names, chunk: BinChunk) -> tuple[dict, list[tuple[int, int]]]:
    """The JSON of a static world-space scene: one mesh node per mesh node of the input (skinned or not).

    Returns the document (without bufferViews/accessors/buffers, which live in ``chunk``)
    and, per primitive, (mesh index, primitive index) in the written file.
    """
    doc: dict = {"asset": {"version": "2.0", "generator": GENERATOR}}
    if source is not None:
        _add_materials(doc, source, chunk)
    groups: dict[int, list[int]] = {}
    for i, prim in enumerate(primitives):
        groups.setdefault(prim.node, []).append(i)
    names = node_names if node_names is not None else (source.node_names if source else None)
    nodes, meshes, where = [], [], [None] * len(primitives)
    for node, members in groups.items():
        name = names[node] if names is not None and node < len(names) else f"node{node}"
        written = []
        for i in members:
            prim = primitives[i]
            attributes = {"POSITION": chunk.accessor(positions[i], bounds=True)}
            if normals[i] is not None:
                attributes["NORMAL"] = chunk.accessor(unit_normals(normals[i]))
            if source is not None:
                for key, (values, normalized) in source.attributes.get(
                        (prim.mesh, prim.primitive), {}).items():
                    if len(values) == prim.vertex_count:
                        attributes[key] = chunk.accessor(values, normalized=normalized)
            entry: dict = {"attributes": attributes}
            if prim.indices is not None:
                entry["indices"] = chunk.accessor(
                    _index_array(prim.indices, prim.vertex_count), ELEMENT_ARRAY_BUFFER)
            if source is not None and prim.material is not None:
                entry["material"] = int(prim.material)
            if prim.mode != 4:
                entry["mode"] = int(prim.mode)
            where[i] = (len(meshes), len(written))
            written.append(entry)
        meshes.append({"name": name, "primitives": written})
        nodes.append({"name": name, "mesh": len(meshes) - 1})
    doc["scene"] = 0
    doc["scenes"] = [{"nodes": list(range(len(nodes)))}]
    doc["nodes"] = nodes
    doc["meshes"] = meshes
    return doc, where


def _add_materials(doc: dict, source: FrameSource, chunk: BinChunk) -> None:
    """Copy the input's materials, textures, samplers and images (embedded as bufferViews)."""
    parts = {"materials": source.materials, "textures": source.textures,
             "samplers": source.samplers}
    images = []
    for entry, data, mime in source.images:
        image = dict(entry)
        image["bufferView"] = chunk.view(data)
        image["mimeType"] = mime
        images.append(image)
    used = _extension_names([parts, images])
    extensions = [e for e in source.extensions_used if e in used]
    if extensions:
        doc["extensionsUsed"] = extensions
        required = [e for e in source.extensions_required if e in used]
        if required:
            doc["extensionsRequired"] = required
    for key, value in parts.items():
        if value:
            doc[key] = copy.deepcopy(value)
    if images:
        doc["images"] = images


def _finish(doc: dict, chunk: BinChunk) -> dict:
    """Put the chunk's bufferViews and accessors into the document (stable key order)."""
    if chunk.accessors:
        doc["accessors"] = chunk.accessors
    if chunk.views:
        doc["bufferViews"] = chunk.views
    return doc


def write_frame_glb(path, primitives: Sequence[SkinnedPrimitive], positions, normals=None, *,
                    materials_source=None, node_names: Sequence[str] | None = None,
                    force: bool = False, protect=(), sync: bool = True) -> Path:
    """Write one frame as a static, unskinned, world-space .glb.

    One mesh node per input mesh node (in the order of ``primitives``), each primitive
    with its original vertex order, index buffer (``prim.indices``, or none) and mode.

    Parameters
    ----------
    path : str or Path
        The .glb to write (atomically; an existing one only with ``force``).
    primitives : sequence of SkinnedPrimitive
        ``Asset.primitives`` (only node, mesh, primitive, indices, mode, material are read).
    positions : (V, 3) float, or sequence of (n_i, 3) float
        World-space skinned positions, metres: one array per primitive or all concatenated.
    normals : None, (V, 3) float, or sequence of (n_i, 3) float or None
        Skinned normals; written normalized (a zero one as +Z). None: no NORMAL.
    materials_source : None, str, Path or FrameSource
        The input asset (or its `read_frame_source`, to read it once for many frames): its
        materials, textures, samplers and images are copied, images embedded, and each
        primitive gets its input's TEXCOORD_n / COLOR_n (TANGENT is dropped). None: no
        materials (viewers show their default).
    node_names : sequence of str, optional
        Names by input node index (default: the source's node names, else ``node{i}``).
    force, protect : as for `dwskin.atomic.check_output` (only a GLB is replaced)
    sync : bool
        fsync the file (False inside a bake, which syncs its whole folder once).

    Returns
    -------
    Path
    """
    check_output(path, force, protect, kind="glb")  # before any work
    source = _as_source(materials_source)
    positions = _per_primitive(primitives, positions, "positions")
    normals = _per_primitive(primitives, normals, "normals", optional=True)
    chunk = BinChunk(io.BytesIO())
    doc, _ = _static_document(primitives, positions, normals, source, node_names, chunk)
    chunk.align()
    with atomic_file(path, force=force, protect=protect, kind="glb", sync=sync) as out:
        write_container(out, _finish(doc, chunk), chunk.length, chunk.sink.getvalue())
    return Path(path)


# --------------------------------------------------------------------------- baked morph file


def exact_delta(target: np.ndarray, base: np.ndarray) -> np.ndarray:
    """float32 ``d`` with ``float32(base + d) == target`` wherever float32 allows it.

    ``d = target - base`` rounded to float32, then nudged by one ulp where the float32 sum a
    viewer computes (``base + 1.0 * d``) misses ``target``; the nudge is kept only where it
    does not increase the error.
    """
    target = np.asarray(target, dtype=np.float32)
    base = np.asarray(base, dtype=np.float32)
    delta = (target.astype(np.float64) - base).astype(np.float32)
    for _ in range(2):
        miss = (base + delta) - target.astype(np.float64)
        if not np.any(miss):
            break
        step = np.nextafter(delta, np.where(miss > 0, -np.inf, np.inf).astype(np.float32))
        better = np.abs((base + step) - target.astype(np.float64)) < np.abs(miss)
        delta = np.where(better, step, delta)
    return delta


class BakedGlbWriter:
    """Stream a bake into one .glb: the rest mesh, one morph target per frame, an animation.

    Frame ``k``'s target holds ``positions_k - rest`` (and ``normals_k - rest_normals``) per
    primitive; an animation of each mesh node's morph ``weights`` with keyframe times
    ``k / fps`` and one-hot weights (1 on target ``k``) plays the bake in any viewer, so the
    file played at time ``k / fps`` shows exactly ``positions[k]``. With LINEAR interpolation
    the positions between two frames are their linear blend; with STEP, the earlier frame.

    Frames go to an unnamed temporary BIN file in the output's folder as they arrive (memory
    stays one frame; the kernel drops it however the process ends); `close` writes header +
    JSON + BIN through `dwskin.atomic.atomic_file` (checked writes, synced, renamed when
    complete).

    Parameters
    ----------
    path : str or Path
        The .glb to write (checked before any work: exists without ``force`` -> OutputError).
    primitives : sequence of SkinnedPrimitive
    rest_positions : (V, 3) float, or sequence of (n_i, 3) float
        The base mesh, world space, metres.
    frame_count : int
        Number of `add_frame` calls that will follow (>= 1).
    fps : float
        Frames per second; frame ``k`` is keyed at ``k / fps`` seconds.
    rest_normals : None, (V, 3) or sequence of (n_i, 3) or None
        Base normals (written normalized); primitives with them get NORMAL deltas per frame.
    materials_source, node_names
        As for `write_frame_glb`.
    interpolation : "LINEAR" or "STEP"
    force, protect : as for `dwskin.atomic.check_output` (only a GLB is replaced)
    animation_name : str
    sync : bool
        fsync the file (False inside a bake, which syncs its whole folder once).

    Example
    -------
    >>> with BakedGlbWriter("baked.glb", prims, rest, len(frames), 30) as out:  # doctest: +SKIP
    ...     for p, n in frames:
    ...         out.add_frame(p, n)
    """

    def __init__(self, path, primitives: Sequence[SkinnedPrimitive], rest_positions,
                 frame_count: int, fps: float, *, rest_normals=None, materials_source=None,
                 node_names: Sequence[str] | None = None, interpolation: str = "LINEAR",
                 force: bool = False, protect=(), animation_name: str = "bake", sync: bool = True):
        if interpolation not in ("LINEAR", "STEP"):
            raise ValueError(f"interpolation: {interpolation!r} is not LINEAR or STEP")
        if int(frame_count) < 1 or not fps > 0:
            raise ValueError("frame_count must be >= 1 and fps > 0")
        self.path = Path(path)
        target = check_output(self.path, force, protect, kind="glb")
        self._output = (force, tuple(protect), sync)
        self.primitives = list(primitives)
        self.frame_count = int(frame_count)
        self.fps = float(fps)
        self.interpolation = interpolation
        self.animation_name = animation_name
        self.frames_added = 0
        source = _as_source(materials_source)
        self._rest = _per_primitive(self.primitives, rest_positions, "rest_positions")
        normals = _per_primitive(self.primitives, rest_normals, "rest_normals", optional=True)
        self._rest_normals = [None if n is None else unit_normals(n) for n in normals]
        self._targets: list[list[dict]] = [[] for _ in self.primitives]
        self._closed = False
        try:
            # O_TMPFILE: no name anyone could plant a link at, nothing left after a SIGKILL
            self._bin = tempfile.TemporaryFile(dir=target.parent)
            self._chunk = BinChunk(self._bin)
            self._doc, self._where = _static_document(
                self.primitives, self._rest, self._rest_normals, source, node_names,
                self._chunk)
        except BaseException as exc:
            self.abort()
            if isinstance(exc, OSError):
                raise OutputError(f"cannot write: {exc.strerror or exc}", path=str(path)) from exc
            raise

    def __enter__(self) -> BakedGlbWriter:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()

    def add_frame(self, positions, normals=None) -> None:
        """Append frame ``frames_added``: morph target = these minus the rest arrays.

        positions : (V, 3) float or sequence of (n_i, 3) float, world space, metres
        normals : like positions, or None; required where ``rest_normals`` was given
        """
        if self._closed:
            raise ValueError("add_frame after close")
        if self.frames_added >= self.frame_count:
            raise ValueError(f"more than frame_count={self.frame_count} frames")
        with cleanup_on_failure(self.path, self.abort):
            positions = _per_primitive(self.primitives, positions, "positions")
            normals = _per_primitive(self.primitives, normals, "normals", optional=True)
            for i, (rest, rest_n) in enumerate(zip(self._rest, self._rest_normals)):
                target = {"POSITION": self._chunk.accessor(exact_delta(positions[i], rest),
                                                           bounds=True)}
                if rest_n is not None:
                    if normals[i] is None:
                        raise ValueError(f"normals[{i}]: required (rest_normals were given)")
                    target["NORMAL"] = self._chunk.accessor(
                        exact_delta(unit_normals(normals[i]), rest_n))
                self._targets[i].append(target)
            self._bin.flush()  # the frame is on disk, not in a growing buffer
        self.frames_added += 1

    def _animation(self) -> None:
        count = self.frame_count
        times = (np.arange(count, dtype=np.float64) / self.fps).astype(np.float32)
        time_acc = self._chunk.accessor(times, target=None, bounds=True)
        # one-hot rows written one at a time: the (frames, frames) matrix is never held
        start = self._chunk.raw(b"")
        row = np.zeros(count, dtype=np.float32)
        for k in range(count):
            row[k] = 1.0
            self._chunk.sink.write(row.tobytes())
            row[k] = 0.0
        size = 4 * count * count
        self._chunk.length += size
        self._chunk.views.append({"buffer": 0, "byteOffset": start, "byteLength": size})
        self._chunk.accessors.append({"bufferView": len(self._chunk.views) - 1,
                                      "componentType": 5126, "count": count * count,
                                      "type": "SCALAR"})
        weight_acc = len(self._chunk.accessors) - 1
        names = [f"frame_{k:04d}" for k in range(count)]
        samplers, channels = [], []
        for node_index, mesh in enumerate(self._doc["meshes"]):
            mesh["weights"] = [0.0] * count
            mesh["extras"] = {"targetNames": names}
            samplers.append({"input": time_acc, "interpolation": self.interpolation,
                             "output": weight_acc})
            channels.append({"sampler": len(samplers) - 1,
                             "target": {"node": node_index, "path": "weights"}})
        self._doc["animations"] = [{"name": self.animation_name, "channels": channels,
                                    "samplers": samplers}]

    def close(self) -> Path:
        """Write the file (all ``frame_count`` frames must have been added); returns its path."""
        if self._closed:
            return self.path
        if self.frames_added != self.frame_count:
            self.abort()
            raise ValueError(f"{self.frames_added} frames added, frame_count={self.frame_count}")
        with cleanup_on_failure(self.path, self.abort):
            for i, (m, p) in enumerate(self._where):
                self._doc["meshes"][m]["primitives"][p]["targets"] = self._targets[i]
            self._animation()
            self._chunk.align()
            self._bin.flush()
            self._bin.seek(0)
            force, protect, sync = self._output
            with atomic_file(self.path, force=force, protect=protect, kind="glb", sync=sync) as out:
                write_container(out, _finish(self._doc, self._chunk), self._chunk.length,
                                self._bin)
            self._bin.close()
        self._closed = True
        return self.path

    def abort(self) -> None:
        """Drop everything written so far; no file is left behind."""
        self._closed = True
        bin_file = getattr(self, "_bin", None)
        if bin_file is not None and not bin_file.closed:
            bin_file.close()


# --------------------------------------------------------------------------- weights copy


def _attribute_values(name: str, values) -> tuple[np.ndarray, str]:
    """Stored array and glTF type for a new vertex attribute.

    Integers: the smallest unsigned type holding them (uint8, uint16, uint32); floats:
    float32. ``_JOINTS_*`` / ``_WEIGHTS_*`` with fewer than 4 columns are padded with zeros
    (joint 0, weight 0) to VEC4 like JOINTS_n / WEIGHTS_n.
    """
    values = np.asarray(values)
    if values.ndim == 1:
        values = values[:, None]
    if values.ndim != 2 or not 1 <= values.shape[1] <= 4:
        raise ValueError(f"{name}: shape {values.shape}, expected (n,) or (n, 1..4)")
    if re.match(r"^_(JOINTS|WEIGHTS)_", name) and values.shape[1] < 4:
        values = np.pad(values, ((0, 0), (0, 4 - values.shape[1])))
    if values.dtype.kind in "iub":
        if values.size and values.min() < 0:
            raise ValueError(f"{name}: negative integers")
        top = int(values.max()) if values.size else 0
        kind = np.uint8 if top <= 0xFF else np.uint16 if top <= 0xFFFF else np.uint32
        return values.astype(kind), WIDTH_TYPES[values.shape[1]]
    if values.dtype.kind != "f":
        raise ValueError(f"{name}: dtype {values.dtype} is neither integer nor float")
    stored = values.astype(np.float32)
    if not np.isfinite(stored).all():
        raise OutputError(f"{name} holds NaN or infinity")
    return stored, WIDTH_TYPES[values.shape[1]]


def write_weights_copy(input_path, output_path,
                       per_primitive_attributes: Mapping[tuple[int, int], Mapping[str, np.ndarray]],
                       extras: dict, *, force: bool = False, protect=()) -> Path:
    """Write the input asset back as one .glb with new vertex attributes and asset extras.

    Everything the input had is kept: the JSON is the input's own dict (materials, textures,
    animations, extras, extensions, node.weights, names), and every buffer's bytes are copied
    unchanged into the single BIN buffer (buffers concatenated at 4-byte boundaries,
    bufferViews rebased), so every existing accessor decodes to identical bytes. Images
    stored as data URIs or as relative files are embedded as bufferViews (their bytes
    unchanged, mimeType set), so the copy is self-contained wherever it is written.

    Parameters
    ----------
    input_path : str or Path
        .glb, .gltf with embedded (data URI) buffers, or .gltf with relative .bin/image files.
    output_path : str or Path
        The .glb to write (``-``: standard output); never the input or a file it reads; an
        existing GLB only with ``force``.
    per_primitive_attributes : mapping (mesh index, primitive index) -> {name: array}
        New attributes per mesh primitive (one entry even if two skinned nodes use the mesh):
        ``_JOINTS_TWIST_0`` (n, <=4) int -> uint8/uint16 VEC4, ``_WEIGHTS_TWIST_0`` (n, <=4)
        float -> float32 VEC4, ``_CURVATURE`` (n,) float -> float32 SCALAR; any name is
        written the same way. ``n`` must be the primitive's POSITION count. An attribute the
        primitive already has (a re-run) is pointed at the new accessor.
    extras : dict
        JSON-serializable; written as ``asset.extras.dwskin`` (other asset extras are kept;
        a non-object ``asset.extras`` is kept under ``asset.extras.value``).
    protect : iterable of str or Path
        Other files the output may not be, replace or contain (the input and every file it
        reads are always protected).

    Returns
    -------
    Path
    """
    raw = read_raw(input_path)
    # why: a buffer or image nothing uses is neither read nor copied into the output
    doc, kept_images = used_document(raw.doc)
    for name in ("EXT_meshopt_compression", "KHR_meshopt_compression"):
        if name in doc.get("extensionsUsed", []):
            raise InputError(f"{name} buffers cannot be repacked", path=str(raw.path),
                             hint="decompress the file first (gltf-transform copy)")
    meshes = doc.get("meshes", [])
    plan = []
    for key in sorted(per_primitive_attributes):
        m, p = (int(k) for k in key)
        if not (0 <= m < len(meshes) and 0 <= p < len(meshes[m].get("primitives", []))):
            raise ValueError(f"per_primitive_attributes: no primitive {p} in mesh {m}")
        prim = meshes[m]["primitives"][p]
        count = doc["accessors"][prim["attributes"]["POSITION"]]["count"]
        for name in sorted(per_primitive_attributes[key]):
            values, _ = _attribute_values(name, per_primitive_attributes[key][name])
            if len(values) != count:
                raise ValueError(f"{name} of mesh {m} primitive {p}: {len(values)} rows, "
                                 f"POSITION has {count}")
            plan.append((prim, name, values))
    protect = [*protect, *protected_files([raw.path])]
    check_output(output_path, force, protect, kind="glb")  # before the copy is assembled
    chunk = BinChunk(io.BytesIO(), views=doc.get("bufferViews", []),
                     accessors=doc.get("accessors", []))
    starts = {i: chunk.raw(blob) for i, blob in enumerate(raw.buffers) if blob is not None}
    # images checked before the views are rebased (an embedded one is read from its buffer)
    found = [_image_bytes(raw, doc, image, f"image {original}")
             for image, original in zip(doc.get("images", []), kept_images)]
    for view in chunk.views:
        view["byteOffset"] = starts[view["buffer"]] + view.get("byteOffset", 0)
        view["buffer"] = 0
    for image, original, (data, media) in zip(doc.get("images", []), kept_images, found):
        mime = _image_mime(data, image.get("mimeType"), f"image {original}", raw.path, media)
        if "uri" in image:
            del image["uri"]
            image["bufferView"] = chunk.view(data)
            image["mimeType"] = mime
    for prim, name, values in plan:
        prim["attributes"][name] = chunk.accessor(values)
    asset = doc.setdefault("asset", {"version": "2.0"})
    old = asset.get("extras")
    asset["extras"] = dict(old) if isinstance(old, dict) else (
        {} if old is None else {"value": old})
    asset["extras"]["dwskin"] = extras
    if chunk.views:
        doc["bufferViews"] = chunk.views
    if chunk.accessors:
        doc["accessors"] = chunk.accessors
    chunk.align()
    first = raw.doc.get("buffers", [{}])[0] if raw.doc.get("buffers") else {}
    with atomic_file(output_path, force=force, protect=protect, kind="glb") as out:
        write_container(out, doc, chunk.length, chunk.sink.getvalue(),
                        buffer={k: v for k, v in first.items() if k in ("name", "extras")})
    return Path(output_path)
