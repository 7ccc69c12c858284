"""Writers of binary glTF 2.0 (.glb) from a loaded asset: static frame meshes and the
streamed morph-target bake (the weights copy is `dwskin.gltf.copy`).

Every writer assembles the GLB container itself (`dwskin.gltf.container.write_container`,
accessors and bufferViews by `dwskin.gltf.accessors.BinChunk`): pygltflib 1.16.5 writes
``"byteOffset": 0`` on accessors without a bufferView and drops ``node.weights``, which the
Khronos glTF-Validator and viewers reject. What a frame borrows from its input (materials,
images, texture coordinates) comes from the asset as it was loaded (`frame_source`), never
from a second read of the file. Output is a pure function of the inputs (no timestamps,
stable ordering, compact JSON), and every file goes through `dwskin.atomic` (temporary name,
renamed when complete).
"""

from __future__ import annotations

import copy
import io
import re
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from dwskin import __version__
from dwskin.asset import Asset, SkinnedPrimitive
from dwskin.atomic import atomic_file, check_output, cleanup_on_failure, start_writeback
from dwskin.errors import OutputError
from dwskin.gltf.accessors import ELEMENT_ARRAY_BUFFER, BinChunk
from dwskin.gltf.container import image_bytes, image_mime, used_document, write_container
from dwskin.gltf.read import loaded_reader
from dwskin.kernel_switch import kernel_module

GENERATOR = f"dwskin {__version__}"


def _kernels():
    """:mod:`dwskin.gltf._kernels` (one pass per frame, the same bytes as the numpy here),
    imported when one first runs; None when numba is off or missing."""
    return kernel_module("dwskin.gltf._kernels")

#: vertex attributes a frame mesh borrows from its input unchanged: they do not move with
#: skinning (TANGENT does, so it is dropped; viewers derive tangents when a normal map needs them)
STATIC_ATTRIBUTE = re.compile(r"^(TEXCOORD|COLOR)_\d+$")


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
    image_uris : list[str] or None
        Where each image was written (`external_images`), relative to the .glb files that
        refer to it; None: images are embedded in each file's BIN chunk
    """

    materials: list = field(default_factory=list)
    textures: list = field(default_factory=list)
    samplers: list = field(default_factory=list)
    images: list = field(default_factory=list)
    attributes: dict = field(default_factory=dict)
    node_names: list = field(default_factory=list)
    extensions_used: list = field(default_factory=list)
    extensions_required: list = field(default_factory=list)
    image_uris: list | None = None


#: file name ending of each image kind `image_mime` finds
IMAGE_SUFFIX = {"image/png": "png", "image/jpeg": "jpg", "image/webp": "webp", "image/ktx2": "ktx2"}
#: the folder beside a bake's frames that holds their images, once per method
TEXTURES = "textures"


def external_images(source: FrameSource, folder: Path) -> FrameSource:
    """``source`` with its images written once into ``folder/textures/imageN.EXT`` (created
    exclusively) and referred to by the relative URI ``textures/imageN.EXT``: the .glb files
    written into ``folder`` then carry their geometry only (a GLB may name external images,
    glTF 2.0 §3.6.2.1). ``source`` itself when it has no images. The names are dwskin's own
    (never the input's, which could hold anything); the index is the image's in the output.
    """
    if not source.images:
        return source
    textures = Path(folder) / TEXTURES
    textures.mkdir()
    uris = []
    for i, (_, data, mime) in enumerate(source.images):
        name = f"image{i}.{IMAGE_SUFFIX[mime]}"
        with open(textures / name, "xb") as out:  # why: the bake's private temporary folder, synced with it
            out.write(data)
        uris.append(f"{TEXTURES}/{name}")
    return replace(source, image_uris=uris)


def frame_source(asset: Asset) -> FrameSource:
    """Materials (with textures, samplers, images) and static attributes of a loaded asset:
    what every frame of it borrows, gathered once (images read, attributes decoded)."""
    loaded = asset.gltf
    doc, kept = used_document(loaded.json)  # why: images no texture uses are neither read nor copied
    images = []
    for image, original in zip(doc.get("images", []), kept):
        entry = {k: v for k, v in image.items() if k not in ("uri", "bufferView", "mimeType")}
        what = f"image {original}"
        data, media = image_bytes(asset.path, loaded.buffers, doc, image, what)
        images.append((entry, data, image_mime(data, image.get("mimeType"), what, asset.path, media)))
    reader = loaded_reader(asset)
    attributes = {}
    for prim in asset.primitives:
        key = (prim.mesh, prim.primitive)
        if key in attributes:
            continue  # why: a mesh two nodes draw is decoded once
        gltf_prim = doc["meshes"][prim.mesh]["primitives"][prim.primitive]
        what = f"mesh {prim.mesh} primitive {prim.primitive}"
        attributes[key] = {
            name: (reader.stored(index, f"{name} of {what}"),
                   bool(doc["accessors"][index].get("normalized", False)))
            for name, index in sorted(gltf_prim["attributes"].items()) if STATIC_ATTRIBUTE.match(name)}
    return FrameSource(
        materials=copy.deepcopy(doc.get("materials", [])),
        textures=doc.get("textures", []),
        samplers=copy.deepcopy(doc.get("samplers", [])),
        images=images,
        attributes=attributes,
        node_names=[node.name for node in asset.nodes],
        extensions_used=list(doc.get("extensionsUsed", [])),
        extensions_required=list(doc.get("extensionsRequired", [])),
    )


def _as_source(materials_source) -> FrameSource | None:
    """The FrameSource of ``materials_source``: None, a FrameSource, or the Asset to take it from."""
    if materials_source is None or isinstance(materials_source, FrameSource):
        return materials_source
    return frame_source(materials_source)


def require_finite(values: np.ndarray, name: str, primitive: int) -> None:
    """OutputError unless every entry of ``values`` (one primitive's rows, any shape) is finite."""
    if not np.isfinite(values).all():
        raise OutputError(f"{name} of primitive {primitive} hold NaN or infinity",
                          hint="the skinning produced invalid values")


def _per_primitive(primitives, arrays, name: str, optional: bool = False, checked: bool = False) -> list:
    """Split ``arrays`` into one float32 (n_i, 3) array (or None) per primitive.

    ``arrays`` is a sequence with one entry per primitive, or one (V, 3) array of all
    primitives' rows concatenated in order (a positions.npy frame). ``checked``: the caller
    has seen them finite (`require_finite`, a bake once per chunk), so they are not read again.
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
        if not checked:
            require_finite(a, name, i)
        out.append(a.astype(np.float32, copy=False))  # why: a kernel's float32 rows are written as they are
    return out


def unit_normals(normals: np.ndarray) -> np.ndarray:
    """(n, 3) float32 ``n / |n|``; a zero normal becomes +Z (the validator requires unit length).

    The length is ``sqrt((x² + y²) + z²)`` in float64, the sum in that order: bit for bit what
    ``np.linalg.norm(axis=1)`` gives, at a third of its cost (no generic reduction over 3).
    """
    fast = _kernels()
    if fast is not None and isinstance(normals, np.ndarray) and normals.dtype == np.float32 and normals.ndim == 2:
        return fast.unit_normals(np.ascontiguousarray(normals))
    n64 = np.asarray(normals, dtype=np.float64)
    sq = n64 * n64
    length = np.sqrt((sq[:, 0] + sq[:, 1]) + sq[:, 2])[:, None]
    zero = length == 0
    out = n64 / np.where(zero, 1.0, length)
    if zero.any():
        out[zero[:, 0]] = (0.0, 0.0, 1.0)
    return out.astype(np.float32)


def column_bounds(matrix: np.ndarray) -> tuple[list[float], list[float]]:
    """(min, max) per column of a finite (count, width) float32 ``matrix``, as Python floats: what
    ``matrix.min(axis=0)`` / ``.max(axis=0)`` give (an accessor's bounds), at a fifth of the cost.

    The columns are reduced as contiguous rows of the transposed copy (numpy's reduction over
    axis 0 of a narrow array is ~10× slower). A bound's value is unique except for the sign
    of a zero, which depends on the order of the reduction: where a bound is zero and the
    column holds zeros of both signs, the original reduction decides, so the written bytes
    never depend on this shortcut.
    """
    fast = _kernels()
    if fast is not None and matrix.dtype == np.float32 and matrix.shape[1:] == (3,) and len(matrix):
        low, high = fast.bounds3(np.ascontiguousarray(matrix))
        column = lambda c: matrix[:, c]  # noqa: E731 - read only where a bound is zero
    else:
        columns = np.ascontiguousarray(matrix.T)
        low, high = columns.min(axis=1), columns.max(axis=1)
        column = columns.__getitem__
    for bound in (low, high):
        for c in np.flatnonzero(bound == 0):
            values = column(c)
            signs = np.signbit(values[values == 0])
            if signs.all() == signs.any():
                bound[c] = -0.0 if signs[0] else 0.0
            else:
                reference = matrix.min(axis=0) if bound is low else matrix.max(axis=0)
                bound[c] = reference[c]
    return [float(v) for v in low], [float(v) for v in high]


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
    """Copy the input's materials, textures, samplers and images (embedded as bufferViews, or
    by the URIs `external_images` wrote them under)."""
    parts = {"materials": source.materials, "textures": source.textures,
             "samplers": source.samplers}
    images = []
    for i, (entry, data, mime) in enumerate(source.images):
        image = dict(entry)
        if source.image_uris is not None:
            image["uri"] = source.image_uris[i]
        else:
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
    materials_source : None, Asset or FrameSource
        The loaded input asset (or its `frame_source`, to gather it once for many frames): its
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
    positions = _per_primitive(primitives, positions, "positions")
    normals = _per_primitive(primitives, normals, "normals", optional=True)
    frames = FrameWriter(primitives, [n is not None for n in normals], materials_source, node_names)
    return frames.write(path, positions, normals, force=force, protect=protect, sync=sync)


class FrameWriter:
    """Frame meshes of one asset, each written into a container prepared once.

    Every frame of a bake has the same document but for its POSITION bounds, and the same
    BIN chunk but for its positions and normals: the document, the index buffers, the
    borrowed attributes and images are laid out once here (by `_static_document`, so a
    frame's bytes are those `write_frame_glb` always wrote), and `write` only puts a
    frame's float32 rows into their places and its bounds into the JSON.

    primitives : sequence of SkinnedPrimitive
    with_normals : sequence of bool, one per primitive: whether its frames carry NORMAL
    materials_source, node_names : as for `write_frame_glb`
    """

    def __init__(self, primitives: Sequence[SkinnedPrimitive], with_normals: Sequence[bool],
                 materials_source=None, node_names: Sequence[str] | None = None):
        self.primitives = list(primitives)
        self.with_normals = [bool(w) for w in with_normals]
        if len(self.with_normals) != len(self.primitives):
            raise ValueError(f"with_normals: {len(self.with_normals)} flags for {len(self.primitives)} primitives")
        zeros = [np.zeros((p.vertex_count, 3), np.float32) for p in self.primitives]
        chunk = BinChunk(io.BytesIO())
        doc, where = _static_document(self.primitives, zeros,
                                      [z if w else None for z, w in zip(zeros, self.with_normals)],
                                      _as_source(materials_source), node_names, chunk)
        chunk.align()
        self._doc = _finish(doc, chunk)
        self._length = chunk.length
        self._bin = bytearray(chunk.sink.getvalue())
        # per primitive: (its POSITION accessor's JSON entry, the byte ranges of its rows)
        self._slots = []
        for m, p in where:
            attributes = doc["meshes"][m]["primitives"][p]["attributes"]
            position = doc["accessors"][attributes["POSITION"]]
            spans = [self._span(doc, attributes[name]) if name in attributes else None
                     for name in ("POSITION", "NORMAL")]
            self._slots.append((position, spans))

    @staticmethod
    def _span(doc: dict, accessor: int) -> slice:
        """The bytes of an accessor's bufferView (tightly packed float32 VEC3: no byteStride)."""
        view = doc["bufferViews"][doc["accessors"][accessor]["bufferView"]]
        return slice(view["byteOffset"], view["byteOffset"] + view["byteLength"])

    def write(self, path, positions, normals=None, *, force: bool = False, protect=(),
              sync: bool = True, unit: bool = False) -> Path:
        """Write one frame (arguments as for `write_frame_glb`); ``unit``: the normals are
        `unit_normals` already (a bake normalizes them once for the frame and baked.glb)."""
        check_output(path, force, protect, kind="glb")  # before any work
        rows = self._fill(positions, normals, unit, checked=False)
        with atomic_file(path, force=force, protect=protect, kind="glb", sync=sync) as out:
            write_container(out, self._doc, self._length, _Spliced(self._bin, rows))
        return Path(path)

    def write_new(self, path, positions, normals=None, *, unit: bool = False, checked: bool = False) -> Path:
        """Write one frame as a new file of a private folder: a bake's temporary folder
        (`dwskin.atomic.atomic_directory`: made exclusively, synced and renamed into place
        whole), so the file needs no temporary of its own. Created exclusively; its writeback
        is started, so the folder's one sync waits for the last frames only. ``unit`` as for
        `write`; ``checked``: the rows were seen finite (`require_finite`)."""
        rows = self._fill(positions, normals, unit, checked)
        with cleanup_on_failure(path, lambda: Path(path).unlink(missing_ok=True)):
            with open(path, "xb") as out:
                write_container(out, self._doc, self._length, _Spliced(self._bin, rows))
                out.flush()
                start_writeback(out.fileno(), 0, 0)
        return Path(path)

    def _fill(self, positions, normals, unit: bool, checked: bool) -> list[tuple[slice, memoryview]]:
        """Put one frame's POSITION bounds into the prepared document; return its rows as
        (byte range in the BIN chunk, bytes) for `_Spliced`."""
        positions = _per_primitive(self.primitives, positions, "positions", checked=checked)
        normals = _per_primitive(self.primitives, normals, "normals", optional=True, checked=checked)
        out = []
        for i, ((position, (rows, normal_rows)), p, n) in enumerate(zip(self._slots, positions, normals)):
            out.append((rows, memoryview(np.ascontiguousarray(p, dtype="<f4")).cast("B")))
            if len(p):
                position["min"], position["max"] = column_bounds(p)
            if (normal_rows is None) != (n is None):
                raise ValueError(f"normals[{i}]: {'given' if normal_rows is None else 'required'} "
                                 "(this writer was made with_normals=" f"{self.with_normals[i]})")
            if normal_rows is not None:
                n = n if unit else unit_normals(n)
                out.append((normal_rows, memoryview(np.ascontiguousarray(n, dtype="<f4")).cast("B")))
        return out


class _Spliced:
    """A BIN chunk as `write_container` reads a file: the prepared bytes, with each of a
    frame's (range, bytes) read in place of that range; the rows are written from the
    caller's arrays, never copied into the prepared bytes first."""

    def __init__(self, prepared: bytearray, rows: list[tuple[slice, memoryview]]):
        whole, at, self._parts = memoryview(prepared), 0, []
        for span, data in sorted(rows, key=lambda r: r[0].start):
            self._parts += [whole[at:span.start], data]
            at = span.stop
        self._parts.append(whole[at:])
        self._parts.reverse()  # popped from the end

    def read(self, size: int = -1) -> memoryview | bytes:
        """The next bytes, at most ``size`` (all of the next part when negative); b"" at the end."""
        while self._parts and not len(self._parts[-1]):
            self._parts.pop()
        if not self._parts:
            return b""
        part = self._parts.pop()
        if 0 <= size < len(part):
            self._parts.append(part[size:])
            part = part[:size]
        return part


# --------------------------------------------------------------------------- baked morph file


def exact_delta(target: np.ndarray, base: np.ndarray) -> np.ndarray:
    """float32 ``d`` with ``float32(base + d) == target`` wherever float32 allows it.

    ``d = target - base`` rounded to float32, then nudged by one ulp where the float32 sum a
    viewer computes (``base + 1.0 * d``) misses ``target``; the nudge is kept only where it
    does not increase the error.
    """
    target = np.asarray(target, dtype=np.float32)
    base = np.asarray(base, dtype=np.float32)
    fast = _kernels()
    if fast is not None and target.shape == base.shape:
        # the same steps entry by entry, in one pass (numpy's below take ~10 over the misses)
        flat = fast.exact_delta(np.ascontiguousarray(target).reshape(-1), np.ascontiguousarray(base).reshape(-1))
        return flat.reshape(target.shape)
    delta = np.subtract(target, base, dtype=np.float64).astype(np.float32)
    # why: a float32 sum misses iff it differs from the target, so the misses are found in
    # float32 over every entry, and the float64 work (the error, the nudge, the second
    # comparison) runs over the missed entries alone; the others keep their delta unchanged
    flat_delta, flat_base, flat_target = delta.reshape(-1), base.reshape(-1), target.reshape(-1)
    where = np.flatnonzero((base + delta) != target)
    for _ in range(2):
        if not where.size:
            break
        b, t64, d = flat_base[where], flat_target[where].astype(np.float64), flat_delta[where]
        miss = (b + d) - t64
        step = np.nextafter(d, np.where(miss > 0, -np.inf, np.inf).astype(np.float32))
        better = np.abs((b + step) - t64) < np.abs(miss)
        flat_delta[where] = np.where(better, step, d)
        where = where[(b + flat_delta[where]) != flat_target[where]]
    return delta


class _WritebackAsWritten:
    """A binary file whose writes are sent to disk every ``step`` bytes as they are written
    (:func:`dwskin.atomic.start_writeback`): baked.glb is copied into place at the end of a
    bake, and the bake's one sync then waits for its last part only."""

    def __init__(self, out, step: int = 32 << 20):
        self.out, self.step, self.unsent = out, step, 0

    def write(self, data) -> int:
        n = self.out.write(data)
        self.unsent += len(data)
        if self.unsent >= self.step:
            self.out.flush()
            start_writeback(self.out.fileno(), 0, 0)
            self.unsent = 0
        return n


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

    def add_frame(self, positions, normals=None, unit: bool = False, checked: bool = False) -> None:
        """Append frame ``frames_added``: morph target = these minus the rest arrays.

        positions : (V, 3) float or sequence of (n_i, 3) float, world space, metres
        normals : like positions, or None; required where ``rest_normals`` was given
        unit : the normals are `unit_normals` already (normalized once for frames and baked.glb)
        checked : the arrays were seen finite (`require_finite`, a bake once per chunk)
        """
        if self._closed:
            raise ValueError("add_frame after close")
        if self.frames_added >= self.frame_count:
            raise ValueError(f"more than frame_count={self.frame_count} frames")
        with cleanup_on_failure(self.path, self.abort):
            positions = _per_primitive(self.primitives, positions, "positions", checked=checked)
            normals = _per_primitive(self.primitives, normals, "normals", optional=True, checked=checked)
            for i, (rest, rest_n) in enumerate(zip(self._rest, self._rest_normals)):
                delta = exact_delta(positions[i], rest)
                target = {"POSITION": self._chunk.accessor(delta)}
                if len(delta):
                    # the bounds of the stored float32 values (set after: the key order BinChunk writes)
                    entry = self._chunk.accessors[-1]
                    entry["min"], entry["max"] = column_bounds(delta)
                if rest_n is not None:
                    if normals[i] is None:
                        raise ValueError(f"normals[{i}]: required (rest_normals were given)")
                    n = normals[i] if unit else unit_normals(normals[i])
                    target["NORMAL"] = self._chunk.accessor(exact_delta(n, rest_n))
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
                write_container(out if sync else _WritebackAsWritten(out), _finish(self._doc, self._chunk),
                                self._chunk.length, self._bin)
            self._bin.close()
        self._closed = True
        return self.path

    def abort(self) -> None:
        """Drop everything written so far; no file is left behind."""
        self._closed = True
        bin_file = getattr(self, "_bin", None)
        if bin_file is not None and not bin_file.closed:
            bin_file.close()


