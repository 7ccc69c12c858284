"""glTF accessors both ways: decoding a file's (glTF 2.0 §3.6.2, §3.11) and encoding a writer's.

Decoding follows the specification by two small tables, componentType → dtype and type →
(columns, rows), with `np.frombuffer` and `as_strided` (byteStride, the 4-byte column
alignment of matrices, sparse substitution): no Python loop over elements. Encoding
(`BinChunk`) appends each array as its own 4-byte aligned bufferView, vertex attributes
padded to a 4-byte stride as glTF requires. The reader and every writer share these tables.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.lib.stride_tricks import as_strided

from dwskin.errors import InputError
from dwskin.gltf.container import VALIDATOR_HINT, Budget
from dwskin.limits import current_limits

#: glTF componentType -> little-endian numpy dtype (glTF 2.0 §3.6.2.2)
COMPONENT_DTYPES = {
    5120: np.dtype("<i1"),  # BYTE
    5121: np.dtype("<u1"),  # UNSIGNED_BYTE
    5122: np.dtype("<i2"),  # SHORT
    5123: np.dtype("<u2"),  # UNSIGNED_SHORT
    5125: np.dtype("<u4"),  # UNSIGNED_INT
    5126: np.dtype("<f4"),  # FLOAT
}
FLOAT = 5126

#: glTF accessor type -> (columns, rows); vectors are one column, matrices are column-major
TYPE_SHAPES = {
    "SCALAR": (1, 1),
    "VEC2": (1, 2),
    "VEC3": (1, 3),
    "VEC4": (1, 4),
    "MAT2": (2, 2),
    "MAT3": (3, 3),
    "MAT4": (4, 4),
}
#: components per element for each accessor type
TYPE_COUNTS = {name: cols * rows for name, (cols, rows) in TYPE_SHAPES.items()}
#: most elements of an accessor without a bufferView (all zeros but sparse ones): 16.7 M
MAX_ZERO_ELEMENTS = 1 << 24

#: bufferView targets: vertex attributes, indices
ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963
#: numpy dtype -> glTF componentType
DTYPE_COMPONENTS = {dt: ct for ct, dt in COMPONENT_DTYPES.items()}
#: components per element -> accessor type of a vector or scalar a writer stores
WIDTH_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


def decode_components(raw: np.ndarray, component_type: int, normalized: bool) -> np.ndarray:
    """Accessor components to numbers (glTF 2.0 §3.11).

    Parameters
    ----------
    raw : (...) array of the component dtype
    component_type : int
        glTF componentType of ``raw``.
    normalized : bool
        The accessor's ``normalized`` flag.

    Returns
    -------
    (...) float64 for FLOAT and normalized integers, int64 for plain integers. Normalized
    unsigned ``c`` of n bits gives ``c / (2^n − 1)``; signed gives ``max(c / (2^(n−1) − 1), −1)``.
    """
    if component_type == FLOAT:
        # why: a file's bytes may hold signalling NaNs, whose cast warns; every caller checks
        # the decoded values for NaN and infinity and names the file itself
        with np.errstate(invalid="ignore"):
            return raw.astype(np.float64)
    if not normalized:
        return raw.astype(np.int64)
    bits = 8 * COMPONENT_DTYPES[component_type].itemsize
    if COMPONENT_DTYPES[component_type].kind == "i":
        return np.maximum(raw.astype(np.float64) / (2.0 ** (bits - 1) - 1.0), -1.0)
    return raw.astype(np.float64) / (2.0**bits - 1.0)


# --------------------------------------------------------------------------- decoding



class AccessorReader:
    """Decodes accessors of one document; knows the file name for error lines.

    Each accessor is decoded once (a later use gets the same read-only array: 8 skins or 30
    channels sharing one accessor cost its memory once), and what each decode allocates is
    checked against the load's memory `Budget` before it is allocated.
    """

    def __init__(self, name: str, document: Any, buffers: list[np.ndarray | None],
                 budget: Budget | None = None):
        self.name = name
        self.doc = document
        self.buffers = buffers
        self.budget = budget or Budget(name, current_limits())
        self.decoded: dict[int, np.ndarray] = {}

    def fail(self, message: str, hint: str = VALIDATOR_HINT):
        raise InputError(message, self.name, hint=hint)

    def item(self, items: list, index: Any, kind: str, what: str) -> Any:
        """``items[index]`` with a clear error when ``index`` is not one of them."""
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(items):
            self.fail(f"{what} refers to {kind} {index!r}, but the file has {len(items)} {kind}s")
        return items[index]

    def accessor(self, index: Any, what: str, types: tuple[str, ...] | None = None,
                 expected: tuple[int, str] | None = None) -> np.ndarray:
        """Decoded accessor ``index``: (count,) SCALAR, (count, n) VECn, (count, r, c) MATn.

        float64 for FLOAT and normalized integers, int64 for plain integers. Sparse values
        are substituted over the base view, or over zeros when there is no bufferView.
        """
        acc, what = self._checked(index, what, types, expected)
        ctype, atype, count = acc.componentType, acc.type, acc.count
        cols, rows = TYPE_SHAPES[atype]
        if index in self.decoded:
            return self.decoded[index]
        components = count * cols * rows
        stored = components * COMPONENT_DTYPES[ctype].itemsize
        # the stored components, their copy when sparse values are substituted over a
        # bufferView's, and the float64 / int64 result, counted before any is allocated; only
        # the result is kept
        copied = acc.sparse is not None and acc.bufferView is not None
        self.budget.need(stored * (2 if copied else 1) + 8 * components,
                         f"decoding {what} ({count} {atype} elements)", keep=False)
        self.budget.need(8 * components, f"decoding {what} ({count} {atype} elements)")
        raw = self._components(acc, what)
        values = decode_components(raw, ctype, bool(acc.normalized))
        del raw
        if atype == "SCALAR":
            values = values.reshape(count)
        elif cols == 1:
            values = values.reshape(count, rows)
        else:
            values = values.transpose(0, 2, 1)  # why: stored column by column; M[row, col]
        # why: shared by every use of the accessor, so no use may change it for the others
        values.flags.writeable = False
        self.decoded[index] = values
        return values

    def stored(self, index: Any, what: str) -> np.ndarray:
        """(count, components) accessor ``index`` as stored, in its componentType's dtype
        (sparse values substituted): what a writer copies unchanged (a TEXCOORD_n, a COLOR_n)."""
        acc, what = self._checked(index, what)
        count = acc.count
        cols, rows = TYPE_SHAPES[acc.type]
        stored = count * cols * rows * COMPONENT_DTYPES[acc.componentType].itemsize
        copied = acc.sparse is not None and acc.bufferView is not None
        self.budget.need(stored * (2 if copied else 1), f"reading {what} ({count} {acc.type} elements)",
                         keep=False)
        return self._components(acc, what).reshape(count, cols * rows)

    def _checked(self, index: Any, what: str, types: tuple[str, ...] | None = None,
                 expected: tuple[int, str] | None = None) -> tuple[Any, str]:
        """(the accessor's JSON, ``what`` naming it) once its fields are known to be usable."""
        acc = self.item(self.doc.accessors, index, "accessor", what)
        what = f"{what} (accessor {index})"
        ctype, atype, count = acc.componentType, acc.type, acc.count
        if ctype not in COMPONENT_DTYPES:
            self.fail(f"{what} has unknown componentType {ctype!r}")
        if atype not in TYPE_SHAPES:
            self.fail(f"{what} has unknown type {atype!r}")
        if types is not None and atype not in types:
            self.fail(f"{what} is {atype}, expected {' or '.join(types)}")
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            self.fail(f"{what} has no valid count")
        if expected is not None and count != expected[0]:
            # why: before decoding, so a tiny file cannot make us allocate its declared count
            self.fail(f"{what} has {count} elements, {expected[1]} has {expected[0]}")
        if acc.bufferView is None and count > MAX_ZERO_ELEMENTS:
            self.fail(f"{what} has no bufferView but a count of {count} (more than {MAX_ZERO_ELEMENTS})")
        return acc, what

    def _components(self, acc: Any, what: str) -> np.ndarray:
        """(count, cols, rows) stored components of a checked accessor, sparse values substituted."""
        ctype, atype, count = acc.componentType, acc.type, acc.count
        cols, rows = TYPE_SHAPES[atype]
        if acc.bufferView is None:
            raw = np.zeros((count, cols, rows), dtype=COMPONENT_DTYPES[ctype])
        else:
            stride = self.item(self.doc.bufferViews, acc.bufferView, "bufferView", what).byteStride
            raw = self._elements(acc.bufferView, acc.byteOffset or 0, count, ctype, atype, stride, what)
        if acc.sparse is not None:
            # zeros of our own are written in place; a bufferView's elements may be a view
            raw = self._apply_sparse(raw, acc.sparse, ctype, atype, what, acc.bufferView is None)
        return raw

    def _elements(self, view_index: int, offset: int, count: int, ctype: int, atype: str,
                  stride: int | None, what: str) -> np.ndarray:
        """(count, cols, rows) raw components of ``count`` elements from a bufferView.

        Element k starts at ``view.byteOffset + offset + k·stride``; a matrix column starts
        every ``ceil(rows·size / 4)·4`` bytes (the spec's column alignment), and the last
        column's padding may be absent at the very end.
        """
        view = self.item(self.doc.bufferViews, view_index, "bufferView", what)
        buffer = self.item(self.buffers, view.buffer, "buffer", f"bufferView {view_index}")
        if buffer is None:  # pragma: no cover - every bufferView an accessor uses is loaded
            self.fail(f"bufferView {view_index} lies in buffer {view.buffer}, which was not read")
        dtype = COMPONENT_DTYPES[ctype]
        cols, rows = TYPE_SHAPES[atype]
        column = rows * dtype.itemsize
        column_stride = column if cols == 1 else -(-column // 4) * 4
        packed = column_stride * cols
        step = packed if stride is None else stride
        view_start, view_length = view.byteOffset or 0, view.byteLength
        if not isinstance(view_length, int) or view_length < 0:
            self.fail(f"bufferView {view_index} has no valid byteLength")
        if step < packed:
            self.fail(f"bufferView {view_index} has byteStride {step}, smaller than the "
                      f"{packed}-byte elements of {what}")
        if view_start + view_length > buffer.size:
            self.fail(f"bufferView {view_index} ends at byte {view_start + view_length}, past the "
                      f"end of buffer {view.buffer} ({buffer.size} bytes)")
        needed = offset + step * (count - 1) + column_stride * (cols - 1) + column if count else 0
        if offset < 0 or needed > view_length:
            self.fail(f"{what} needs {needed} bytes of bufferView {view_index}, which has "
                      f"{view_length}")
        start = view_start + offset
        data = buffer[start:start + max(needed - offset, 0)]
        strided = as_strided(data, shape=(count, cols, column), strides=(step, column_stride, 1),
                             writeable=False)
        # why: copying to contiguous bytes first makes unaligned offsets and strides safe
        return np.ascontiguousarray(strided).view(dtype).reshape(count, cols, rows)

    def _apply_sparse(self, raw: np.ndarray, sparse: Any, ctype: int, atype: str,
                      what: str, owned: bool = False) -> np.ndarray:
        """Substitute ``sparse.values`` at ``sparse.indices`` (glTF 2.0 §3.6.2.3)."""
        count = sparse.count
        if isinstance(count, bool) or not isinstance(count, int) or not 0 <= count <= len(raw):
            self.fail(f"{what} has sparse.count {count!r} for {len(raw)} elements")
        index_type = sparse.indices.componentType
        if index_type not in (5121, 5123, 5125):
            self.fail(f"{what} has sparse indices of componentType {index_type!r}")
        where = self._elements(sparse.indices.bufferView, sparse.indices.byteOffset or 0, count,
                               index_type, "SCALAR", None, f"sparse indices of {what}")
        where = where.reshape(count).astype(np.int64)
        values = self._elements(sparse.values.bufferView, sparse.values.byteOffset or 0, count,
                                ctype, atype, None, f"sparse values of {what}")
        if count and where.max() >= len(raw):
            self.fail(f"{what} has sparse index {int(where.max())} past its {len(raw)} elements")
        out = raw if owned else raw.copy()
        out[where] = values
        return out


# --------------------------------------------------------------------------- encoding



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
        """Append an accessor (its own bufferView) for (count,) or (count, width) ``values``;
        (count, 4, 4) matrices are a MAT4 accessor of each matrix's 16 values in the order given
        (glTF stores them column-major: pass the transposes).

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
