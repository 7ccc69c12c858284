"""The weights copy: a loaded input asset written back as one .glb with new vertex attributes.

The copy is the input's own JSON (as `dwskin.gltf.read` loaded it) with every buffer's bytes
carried unchanged into the single BIN chunk, so everything the input had (materials,
extensions, animations, names, extras) is kept and every existing accessor decodes to
identical bytes; the new attributes are appended by `dwskin.gltf.accessors.BinChunk`.
"""

from __future__ import annotations

import io
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from dwskin.asset import Asset
from dwskin.atomic import atomic_file, check_output
from dwskin.errors import InputError, OutputError
from dwskin.gltf.accessors import WIDTH_TYPES, BinChunk
from dwskin.gltf.container import image_bytes, image_mime, used_document, write_container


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


def write_weights_copy(asset: Asset, output_path,
                       per_primitive_attributes: Mapping[tuple[int, int], Mapping[str, np.ndarray]],
                       extras: dict, *, force: bool = False, protect=(), edit=None) -> Path:
    """Write a loaded asset back as one .glb with new vertex attributes and asset extras.

    Everything the input had is kept: the JSON is the input's own dict (materials, textures,
    animations, extras, extensions, node.weights, names), and every buffer's bytes are copied
    unchanged into the single BIN buffer (buffers concatenated at 4-byte boundaries,
    bufferViews rebased), so every existing accessor decodes to identical bytes. Images
    stored as data URIs or as relative files are embedded as bufferViews (their bytes
    unchanged, mimeType set), so the copy is self-contained wherever it is written.

    Parameters
    ----------
    asset : Asset
        As `dwskin.gltf.load_asset` read it (a .glb, a .gltf with embedded buffers or with
        relative .bin/image files): its JSON and buffers are copied, nothing is read again
        but the image files it names.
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
    edit : callable or None
        ``edit(doc, chunk)`` after the attributes are placed and before the header is written:
        a writer that changes more than attributes (:mod:`dwskin.gltf.rigged`: nodes, skins,
        animations) adds its accessors through ``chunk`` (:class:`~dwskin.gltf.accessors.BinChunk`).

    Returns
    -------
    Path
    """
    loaded, name = asset.gltf, asset.path
    # why: a buffer or image nothing uses is neither read nor copied into the output
    doc, kept_images = used_document(loaded.json)
    for extension in ("EXT_meshopt_compression", "KHR_meshopt_compression"):
        if extension in doc.get("extensionsUsed", []):  # why: not required, but its views are compressed
            raise InputError(f"{extension} buffers cannot be repacked", path=name,
                             hint="decompress the file first (gltf-transform copy)")
    meshes = doc.get("meshes", [])
    plan = []
    for key in sorted(per_primitive_attributes):
        m, p = (int(k) for k in key)
        if not (0 <= m < len(meshes) and 0 <= p < len(meshes[m].get("primitives", []))):
            raise ValueError(f"per_primitive_attributes: no primitive {p} in mesh {m}")
        prim = meshes[m]["primitives"][p]
        count = doc["accessors"][prim["attributes"]["POSITION"]]["count"]
        for attribute in sorted(per_primitive_attributes[key]):
            values, _ = _attribute_values(attribute, per_primitive_attributes[key][attribute])
            if len(values) != count:
                raise ValueError(f"{attribute} of mesh {m} primitive {p}: {len(values)} rows, "
                                 f"POSITION has {count}")
            plan.append((prim, attribute, values))
    # the input and every file its load read (or its writers read: images)
    protect = [*protect, *asset.source_files]
    check_output(output_path, force, protect, kind="glb")  # before the copy is assembled
    chunk = BinChunk(io.BytesIO(), views=doc.get("bufferViews", []),
                     accessors=doc.get("accessors", []))
    starts = {i: chunk.raw(blob) for i, blob in enumerate(loaded.buffers) if blob is not None}
    # images checked before the views are rebased (an embedded one is read from its buffer)
    found = [image_bytes(name, loaded.buffers, doc, image, f"image {original}")
             for image, original in zip(doc.get("images", []), kept_images)]
    for view in chunk.views:
        view["byteOffset"] = starts[view["buffer"]] + view.get("byteOffset", 0)
        view["buffer"] = 0
    for image, original, (data, media) in zip(doc.get("images", []), kept_images, found):
        mime = image_mime(data, image.get("mimeType"), f"image {original}", name, media)
        if "uri" in image:
            del image["uri"]
            image["bufferView"] = chunk.view(data)
            image["mimeType"] = mime
    for prim, attribute, values in plan:
        prim["attributes"][attribute] = chunk.accessor(values)
    if edit is not None:
        edit(doc, chunk)
    header = doc.setdefault("asset", {"version": "2.0"})
    old = header.get("extras")
    header["extras"] = dict(old) if isinstance(old, dict) else (
        {} if old is None else {"value": old})
    header["extras"]["dwskin"] = extras
    if chunk.views:
        doc["bufferViews"] = chunk.views
    if chunk.accessors:
        doc["accessors"] = chunk.accessors
    chunk.align()
    first = loaded.json.get("buffers", [{}])[0] if loaded.json.get("buffers") else {}
    with atomic_file(output_path, force=force, protect=protect, kind="glb") as out:
        write_container(out, doc, chunk.length, chunk.sink.getvalue(),
                        buffer={k: v for k, v in first.items() if k in ("name", "extras")})
    return Path(output_path)

