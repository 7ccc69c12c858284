"""A tiny glTF 2.0 document builder for tests: numpy arrays in, .glb / .gltf files out.

Independent of dwskin and of pygltflib: it writes the bytes the glTF 2.0 specification
describes (little-endian components, 4-byte aligned bufferViews, matrix columns padded to
4 bytes, byteStride for interleaving, sparse substitution, GLB chunks), so a loader's output
can be compared against the arrays that went in. Bytes the reader must skip (stride gaps,
column padding, accessor/bufferView offsets) are filled with ``FILL`` rather than zeros so a
reader that does not skip them gets visibly wrong numbers.

Example
-------
>>> b, truth = two_joint_strip()
>>> path = b.save(tmp_path, "strip", "glb")      # or "embedded", "separate"
"""

from __future__ import annotations

import base64
import copy
import json
import struct
from pathlib import Path

import numpy as np

BYTE, UNSIGNED_BYTE, SHORT, UNSIGNED_SHORT, UNSIGNED_INT, FLOAT = 5120, 5121, 5122, 5123, 5125, 5126
DTYPES = {
    BYTE: np.dtype("<i1"),
    UNSIGNED_BYTE: np.dtype("<u1"),
    SHORT: np.dtype("<i2"),
    UNSIGNED_SHORT: np.dtype("<u2"),
    UNSIGNED_INT: np.dtype("<u4"),
    FLOAT: np.dtype("<f4"),
}
#: accessor type -> (columns, rows)
SHAPES = {"SCALAR": (1, 1), "VEC2": (1, 2), "VEC3": (1, 3), "VEC4": (1, 4),
          "MAT2": (2, 2), "MAT3": (3, 3), "MAT4": (4, 4)}
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
POINTS, LINES, TRIANGLES, TRIANGLE_STRIP, TRIANGLE_FAN = 0, 1, 4, 5, 6

#: filler for bytes a reader must skip
FILL = 0xCD


def type_of(array: np.ndarray) -> str:
    """glTF accessor type of an array: (n,) SCALAR, (n, k) VECk, (n, k, k) MATk."""
    a = np.asarray(array)
    if a.ndim == 1:
        return "SCALAR"
    if a.ndim == 2:
        return "SCALAR" if a.shape[1] == 1 else f"VEC{a.shape[1]}"
    return f"MAT{a.shape[1]}"


def element_layout(component_type: int, type: str) -> tuple[int, int, int]:
    """(bytes per column, column stride, element size) with the spec's 4-byte column alignment."""
    cols, rows = SHAPES[type]
    column = rows * DTYPES[component_type].itemsize
    column_stride = column if cols == 1 else -(-column // 4) * 4
    return column, column_stride, column_stride * cols


def encode_elements(array: np.ndarray, component_type: int, type: str | None = None,
                    stride: int | None = None) -> bytes:
    """Bytes of ``array`` as glTF elements: matrices (n, r, c) go column by column.

    Each element takes ``stride`` bytes (default: its size); gaps and column padding are FILL.
    """
    type = type or type_of(array)
    cols, rows = SHAPES[type]
    a = np.asarray(array)
    count = a.shape[0]
    if cols > 1:
        a = np.swapaxes(a.reshape(count, rows, cols), 1, 2)  # column-major storage
    columns = np.ascontiguousarray(a.reshape(count, cols, rows).astype(DTYPES[component_type]))
    column, column_stride, size = element_layout(component_type, type)
    stride = size if stride is None else stride
    assert stride >= size, "stride smaller than the element"
    out = np.full((count, stride), FILL, dtype=np.uint8)
    padded = out[:, :size].reshape(count, cols, column_stride)
    padded[:, :, :column] = columns.view(np.uint8).reshape(count, cols, column)
    out[:, :size] = padded.reshape(count, size)
    return out.tobytes()


class GltfBuilder:
    """Builds a glTF 2.0 document (a plain JSON dict) with one binary buffer.

    ``gltf`` is the JSON dict: tests may edit it directly to make broken files.
    """

    def __init__(self):
        self.gltf: dict = {"asset": {"version": "2.0", "generator": "dwskin tests"}}
        self.blob = bytearray()

    def add(self, key: str, obj: dict) -> int:
        """Append ``obj`` to the top-level list ``key``; its index."""
        items = self.gltf.setdefault(key, [])
        items.append(obj)
        return len(items) - 1

    def add_view(self, data: bytes, byte_stride: int | None = None, target: int | None = None,
                 gap: int = 0) -> int:
        """A bufferView of ``data``, placed 4-byte aligned after ``gap`` FILL bytes."""
        self.blob += bytes([FILL]) * ((-len(self.blob)) % 4 + gap)
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if byte_stride is not None:
            view["byteStride"] = byte_stride
        if target is not None:
            view["target"] = target
        self.blob += data
        return self.add("bufferViews", view)

    def add_accessor(self, array: np.ndarray | None, component_type: int = FLOAT, *,
                     type: str | None = None, count: int | None = None, normalized: bool = False,
                     byte_stride: int | None = None, byte_offset: int = 0, view_gap: int = 0,
                     sparse: dict | None = None, min_max: bool = False,
                     target: int | None = None) -> int:
        """An accessor of ``array`` encoded as ``component_type``.

        Parameters
        ----------
        array : (n,), (n, k) or (n, k, k) array, or None
            The components as stored (integers for integer types); None makes an accessor
            without a bufferView (zeros, or the sparse values over zeros).
        byte_stride : int, optional
            The bufferView's byteStride (FILL bytes between elements).
        byte_offset : int
            The accessor's byteOffset inside its bufferView (FILL bytes before the data).
        view_gap : int
            FILL bytes before the bufferView in the buffer (a larger bufferView.byteOffset).
        sparse : dict, optional
            ``{"indices": (s,) ints, "values": (s, ...) array, "index_type": 5121|5123|5125}``.
        min_max : bool
            Write ``min`` / ``max`` of the final (sparse-applied) components.
        """
        if type is None:
            type = type_of(array if array is not None else sparse["values"])
        acc: dict = {"componentType": component_type, "type": type}
        if normalized:
            acc["normalized"] = True
        if array is not None:
            array = np.asarray(array)
            count = array.shape[0]
            data = bytes([FILL]) * byte_offset + encode_elements(array, component_type, type, byte_stride)
            acc["bufferView"] = self.add_view(data, byte_stride, target, view_gap)
            if byte_offset:
                acc["byteOffset"] = byte_offset
        acc["count"] = count
        cols, rows = SHAPES[type]
        final = (np.zeros((count, cols * rows)) if array is None
                 else np.asarray(array, dtype=np.float64).reshape(count, -1))
        if sparse is not None:
            index_type = sparse.get("index_type", UNSIGNED_SHORT)
            where = np.asarray(sparse["indices"])
            values = np.asarray(sparse["values"])
            acc["sparse"] = {
                "count": int(where.size),
                "indices": {"bufferView": self.add_view(encode_elements(where, index_type, "SCALAR")),
                            "componentType": index_type},
                "values": {"bufferView": self.add_view(encode_elements(values, component_type, type))},
            }
            final[where] = values.reshape(where.size, -1)
        if min_max:
            acc["min"] = final.min(axis=0).tolist()
            acc["max"] = final.max(axis=0).tolist()
        return self.add("accessors", acc)

    def add_interleaved(self, arrays: list[tuple[np.ndarray, int]], normalized: tuple = ()) -> list[int]:
        """Vertex attributes sharing one bufferView with byteStride (one element after another).

        ``arrays``: (array, component_type) pairs with the same count; each attribute's slot
        is padded to 4 bytes. ``normalized``: positions in ``arrays`` flagged normalized.
        """
        count = arrays[0][0].shape[0]
        sizes = [-(-element_layout(ct, type_of(a))[2] // 4) * 4 for a, ct in arrays]
        stride = sum(sizes)
        rows = np.full((count, stride), FILL, dtype=np.uint8)
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
        for (a, ct), off, size in zip(arrays, offsets, sizes):
            enc = np.frombuffer(encode_elements(a, ct, stride=size), np.uint8).reshape(count, size)
            rows[:, off:off + size] = enc
        view = self.add_view(rows.tobytes(), byte_stride=stride, target=ARRAY_BUFFER)
        out = []
        for k, ((a, ct), off) in enumerate(zip(arrays, offsets)):
            acc = {"bufferView": view, "byteOffset": int(off), "componentType": ct, "count": count,
                   "type": type_of(a)}
            if k in normalized:
                acc["normalized"] = True
            if type_of(a) == "VEC3" and ct == FLOAT:
                acc["min"] = np.asarray(a, float).min(0).tolist()
                acc["max"] = np.asarray(a, float).max(0).tolist()
            out.append(self.add("accessors", acc))
        return out

    def add_animation(self, channels: list[dict], name: str | None = None) -> int:
        """An animation; each channel dict: node, path, times, values, and optionally
        interpolation, component_type, normalized (values as stored)."""
        anim: dict = {"channels": [], "samplers": []}
        if name is not None:
            anim["name"] = name
        for ch in channels:
            times = self.add_accessor(np.asarray(ch["times"], dtype=np.float64), FLOAT, min_max=True)
            values = np.asarray(ch["values"])
            ct = ch.get("component_type", FLOAT)
            flat = values.reshape(-1) if ch["path"] == "weights" else values.reshape(-1, values.shape[-1])
            out = self.add_accessor(flat, ct, normalized=ch.get("normalized", False))
            anim["samplers"].append({"input": times, "output": out,
                                     "interpolation": ch.get("interpolation", "LINEAR")})
            anim["channels"].append({"sampler": len(anim["samplers"]) - 1,
                                     "target": {"node": ch["node"], "path": ch["path"]}})
        return self.add("animations", anim)

    # ------------------------------------------------------------------ output

    def document(self, form: str, bin_name: str = "data.bin") -> dict:
        """The JSON dict with its buffer set up for ``form`` (glb, embedded, separate)."""
        doc = copy.deepcopy(self.gltf)
        buffer: dict = {"byteLength": len(self.blob)}
        if form == "embedded":
            buffer["uri"] = ("data:application/octet-stream;base64,"
                             + base64.b64encode(bytes(self.blob)).decode("ascii"))
        elif form == "separate":
            buffer["uri"] = bin_name.replace(" ", "%20")
        elif form != "glb":
            raise ValueError(form)
        if self.blob:
            doc["buffers"] = [buffer]
        return doc

    def glb_bytes(self, doc: dict | None = None) -> bytes:
        """The GLB container: header, JSON chunk padded with spaces, BIN chunk padded with 0."""
        doc = self.document("glb") if doc is None else doc
        js = json.dumps(doc).encode("utf-8")
        js += b" " * (-len(js) % 4)
        chunks = struct.pack("<II", len(js), 0x4E4F534A) + js
        if self.blob:
            binary = bytes(self.blob) + b"\0" * (-len(self.blob) % 4)
            chunks += struct.pack("<II", len(binary), 0x004E4942) + binary
        return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks

    def save(self, folder, name: str, form: str = "glb", bin_name: str | None = None) -> Path:
        """Write ``folder/name.glb`` or ``folder/name.gltf`` (+ the .bin for "separate")."""
        folder = Path(folder)
        if form == "glb":
            path = folder / f"{name}.glb"
            path.write_bytes(self.glb_bytes())
            return path
        bin_name = bin_name or f"{name}.bin"
        path = folder / f"{name}.gltf"
        path.write_text(json.dumps(self.document(form, bin_name), indent=1))
        if form == "separate":
            (folder / bin_name).write_bytes(bytes(self.blob))
        return path


def two_joint_strip(segments: int = 3, mode: int = TRIANGLES, indexed: bool = True,
                    joints_type: int = UNSIGNED_SHORT, weights_type: int = FLOAT,
                    normals: bool = True, length: float = 2.0) -> tuple[GltfBuilder, dict]:
    """A ribbon of ``2·(segments+1)`` vertices along +Y skinned to two joints.

    Nodes: 0 root joint at the origin, 1 child joint at (0, length/2, 0) (a child of 0),
    2 the skinned mesh node (mesh 0, skin 0). Scene 0 = [0, 2]. Vertex ``2i`` is at
    x = −0.5 and ``2i+1`` at x = +0.5, y = i·length/segments; the weight on joint 1 grows
    linearly with y. Faces: two triangles per segment (TRIANGLES), or the same ribbon as one
    strip ``0, 1, 2, …`` (TRIANGLE_STRIP); TRIANGLE_FAN uses the indices ``0, 1, …`` as a fan.

    Returns the builder and the truth: positions, normals, joints, weights (as floats
    summing to 1), stored_weights (as encoded), indices, inverse_bind.
    """
    rows = segments + 1
    y = np.repeat(np.arange(rows) * length / segments, 2)
    x = np.tile([-0.5, 0.5], rows)
    positions = np.stack([x, y, np.zeros_like(x)], axis=1)
    n = positions.shape[0]
    normal = np.tile([0.0, 0.0, 1.0], (n, 1))
    w1 = y / length
    weights = np.zeros((n, 4))
    weights[:, 0], weights[:, 1] = 1.0 - w1, w1
    joints = np.zeros((n, 4), dtype=np.int64)
    joints[:, 1] = 1
    if weights_type == FLOAT:
        stored = weights.astype(np.float32)
    else:
        top = 2 ** (8 * DTYPES[weights_type].itemsize) - 1
        stored = np.zeros((n, 4), dtype=np.int64)
        stored[:, 1] = np.round(w1 * top).astype(np.int64)
        stored[:, 0] = top - stored[:, 1]
    if mode == TRIANGLES:
        quads = np.arange(segments) * 2
        indices = np.stack([quads, quads + 1, quads + 2, quads + 2, quads + 1, quads + 3], 1).reshape(-1)
    else:
        indices = np.arange(n)
    b = GltfBuilder()
    attrs = {"POSITION": b.add_accessor(positions, FLOAT, min_max=True, target=ARRAY_BUFFER),
             "JOINTS_0": b.add_accessor(joints, joints_type, target=ARRAY_BUFFER),
             "WEIGHTS_0": b.add_accessor(stored, weights_type, normalized=weights_type != FLOAT,
                                         target=ARRAY_BUFFER)}
    if normals:
        attrs["NORMAL"] = b.add_accessor(normal, FLOAT, target=ARRAY_BUFFER)
    primitive = {"attributes": attrs, "mode": mode}
    if indexed:
        primitive["indices"] = b.add_accessor(indices, UNSIGNED_SHORT, target=ELEMENT_ARRAY_BUFFER)
    half = length / 2
    inverse_bind = np.stack([np.eye(4), np.eye(4)])
    inverse_bind[1, 1, 3] = -half
    b.add("meshes", {"primitives": [primitive]})
    b.add("nodes", {"name": "root", "children": [1]})
    b.add("nodes", {"name": "child", "translation": [0.0, half, 0.0]})
    b.add("nodes", {"name": "skinned", "mesh": 0, "skin": 0})
    b.add("skins", {"joints": [0, 1], "inverseBindMatrices": b.add_accessor(inverse_bind, FLOAT)})
    b.gltf["scenes"] = [{"nodes": [0, 2]}]
    b.gltf["scene"] = 0
    truth = {"positions": positions, "normals": normal if normals else None, "joints": joints,
             "weights": weights, "stored_weights": stored,
             "indices": indices if indexed else None, "inverse_bind": inverse_bind}
    return b, truth
