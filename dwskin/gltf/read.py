"""Skinned glTF 2.0 files (.glb, .gltf with data URIs or external .bin) to `dwskin.asset.Asset`.

The file is parsed once: its container and buffers by `dwskin.gltf.container`, its accessors
by `dwskin.gltf.accessors`, its JSON walked as a document of pygltflib's object model
(`dwskin.gltf.model`: pygltflib's classes as data, so a command need not import pygltflib).
What the writers copy from the input (its JSON as read, its buffers) is kept on the Asset as
`Loaded`, so no writer reads the file again. Every problem the file can have is raised as one
`InputError` line naming the file, what is wrong and what to do; an extension the file
requires is checked first (`dwskin.gltf.extensions`).

A file from anywhere is read within bounds: its external files only through `dwskin.external`
(inside its folder, regular files, never past byteLength, only buffers something uses), each
accessor decoded once, and what it declares (bytes to decode, nodes, nesting, keyframes)
checked against `dwskin.limits` before the work is done.
"""

from __future__ import annotations

import hashlib
import json
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dwskin import external
from dwskin.asset import PATHS, Animation, Asset, Channel, MorphTarget, Node, Skin, SkinnedPrimitive
from dwskin.errors import InputError, LimitError
from dwskin.external import printable
from dwskin.gltf.accessors import AccessorReader
from dwskin.gltf.container import VALIDATOR_HINT, Budget, load_buffers, parse_container
from dwskin.gltf.extensions import check_required_extensions
from dwskin.gltf.model import gltf_document
from dwskin.kernel_switch import kernel_module, one_pass_kernels
from dwskin.limits import check_limit, current_limits
from dwskin.poses import node_levels
from dwskin.transforms import decompose_matrix, quat_normalize, trs_to_matrix

#: the largest float32 (3.4028e38): node values past it are refused (:func:`_finite_array`)
FLOAT32_MAX = float(np.finfo(np.float32).max)

#: primitive modes that make triangles
TRIANGLES, TRIANGLE_STRIP, TRIANGLE_FAN = 4, 5, 6
#: components per keyframe value for each animation path (weights: the morph target count)
PATH_WIDTHS = {"translation": 3, "rotation": 4, "scale": 3}
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")

#: dwskin's application-specific vertex attributes (written by ``dwskin weights``)
TWIST_JOINTS = "_JOINTS_TWIST_"
TWIST_WEIGHTS = "_WEIGHTS_TWIST_"
CURVATURE = "_CURVATURE"

#: shortest quaternion taken as a rotation (a zero one has no direction; the smallest step of
#: a normalized 16-bit component is 3e-5)
MIN_QUATERNION = 1e-6

@dataclass
class Loaded:
    """The file as it was read, for the writers; only `dwskin.gltf` looks inside.

    json : dict                         the parsed glTF JSON, untouched
    buffers : list[(byteLength,) uint8 or None]   each buffer's bytes (read-only); None for a
                                        buffer no used bufferView lies in (never read)
    document : dwskin.gltf.model GLTF2  the document model the reader walked (pygltflib's shape)
    """

    json: dict
    buffers: list
    document: Any


def load_asset(path: str | os.PathLike) -> Asset:
    """Read a skinned glTF 2.0 file into plain arrays.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.glb``, or a ``.gltf`` whose buffers are data URIs or files relative to it.

    Returns
    -------
    Asset
        Nodes, skins, every primitive of every mesh node (node-index order; skinned ones
        with weights normalized to sum 1, unskinned ones of the default scene as one
        pseudo-influence on their node), animations, the default scene's roots, the
        file's ``asset.extras``, the sha256 of its bytes, and what the writers copy from it
        (``Asset.gltf``, a `Loaded`).

    Raises
    ------
    InputError
        For anything that keeps the file from being a usable skinned glTF 2.0 asset; an
        unexpected failure while parsing is wrapped too, so no raw exception escapes.
    """
    name = os.fspath(path)
    try:
        return _load(Path(name), name)
    except (InputError, LimitError):
        raise
    except Exception as exc:  # why: a malformed file must give one line, never a traceback
        raise InputError(
            f"cannot be read as a glTF 2.0 asset ({type(exc).__name__}: {exc})",
            name,
            hint=VALIDATOR_HINT,
        ) from exc



def triangles_from_indices(indices: np.ndarray, mode: int) -> np.ndarray:
    """(m, 3) int64 triangles of a vertex index sequence (glTF 2.0 §3.7.2.1 topology).

    Parameters
    ----------
    indices : (q,) int
        The index buffer, or ``arange(n)`` for non-indexed geometry.
    mode : int
        4 TRIANGLES ``p_i = {v_3i, v_3i+1, v_3i+2}``; 5 TRIANGLE_STRIP
        ``p_i = {v_i, v_i+(1+i%2), v_i+(2−i%2)}``; 6 TRIANGLE_FAN ``p_i = {v_i+1, v_i+2, v_0}``.
        Points and lines (0–3) have no triangles: (0, 3).
    """
    v = np.asarray(indices, dtype=np.int64).reshape(-1)
    if mode == TRIANGLES:
        return v[: v.size - v.size % 3].reshape(-1, 3)
    i = np.arange(max(v.size - 2, 0))
    if mode == TRIANGLE_STRIP:
        return np.stack([v[i], v[i + 1 + i % 2], v[i + 2 - i % 2]], axis=1)
    if mode == TRIANGLE_FAN:
        return np.stack([v[i + 1], v[i + 2], np.full(i.size, v[0] if v.size else 0)], axis=1)
    return np.zeros((0, 3), dtype=np.int64)


def read_accessor(asset: Asset, index: int) -> np.ndarray:
    """Decode any accessor of a loaded asset (e.g. TEXCOORD_0 for rendering).

    Returns (count,) SCALAR, (count, n) VECn or (count, r, c) MATn (``M[row, col]``);
    float64 for FLOAT and normalized integers, int64 for plain integers.
    """
    return loaded_reader(asset).accessor(index, "the requested accessor")


def primitive_attribute(asset: Asset, primitive: SkinnedPrimitive, name: str) -> np.ndarray | None:
    """The vertex attribute ``name`` (e.g. ``"TEXCOORD_0"``) of a skinned primitive, None if absent.

    (n, k) or (n,) like `read_accessor`; its count must match the primitive's vertices.
    """
    attrs = primitive_attributes(asset, primitive)
    if name not in attrs:
        return None
    reader = loaded_reader(asset)
    what = f"mesh {primitive.mesh} primitive {primitive.primitive}"
    values = reader.accessor(attrs[name], f"{name} of {what}")
    if len(values) != primitive.vertex_count:
        reader.fail(f"{name} of {what} has {len(values)} elements, POSITION has "
                    f"{primitive.vertex_count}")
    return values


def loaded_reader(asset: Asset) -> AccessorReader:
    """An accessor reader over the buffers ``asset`` was loaded with (nothing is read again)."""
    return AccessorReader(asset.path, asset.gltf.document, asset.gltf.buffers)


def primitive_attributes(asset: Asset, primitive: SkinnedPrimitive) -> dict[str, int]:
    """Attribute name -> accessor index of a loaded primitive (custom ones included)."""
    return _attributes(asset.gltf.document.meshes[primitive.mesh].primitives[primitive.primitive].attributes)


# --------------------------------------------------------------------------- the file


def _load(path: Path, name: str) -> Asset:
    data = external.read_input(name)  # why: a regular file within the memory limit only
    # the digest is computed on a thread while the file is decoded (hashlib releases the GIL)
    hasher = ThreadPoolExecutor(max_workers=1, thread_name_prefix="dwskin-sha256")
    try:
        digest = hasher.submit(lambda: hashlib.sha256(data).hexdigest())
        asset = _decode(data, path, name)
        asset.sha256 = digest.result()
        return asset
    finally:
        hasher.shutdown(wait=True)


def _decode(data: bytes, path: Path, name: str) -> Asset:
    """The Asset of a file's bytes (its ``sha256`` left for the caller)."""
    raw, bin_chunk = parse_container(data, path, name)
    _check_version(raw, name)
    check_required_extensions(raw, name)
    _check_shapes(raw, GLTF_SHAPES, "", name)
    limits = current_limits()
    # why: before an object is built per node
    check_limit("nodes", len(raw.get("nodes") or []), "the file's node list", limits, name)
    document = gltf_document(raw)
    budget = Budget(name, limits, len(data))
    buffers = load_buffers(raw, name, bin_chunk, budget)
    # why: images are read by the writers, but a refused image uri fails every command here
    source_files = external.files_of(raw, name)
    reader = AccessorReader(name, document, buffers, budget)
    nodes = _read_nodes(reader, raw.get("nodes") or [])
    skins = _read_skins(reader, nodes)
    scene_roots = _scene_roots(reader, nodes)
    primitives = _read_primitives(reader, nodes, skins, _in_scene(nodes, scene_roots))
    if not any(p.skinned for p in primitives):
        reader.fail("has no skinned mesh (no node with both a mesh and a skin)",
                    "export the mesh together with its armature / skin")
    animations = _read_animations(reader, nodes)
    _check_joints_in_scene(reader, nodes, skins, scene_roots)
    return Asset(
        path=name,
        sha256="",
        nodes=nodes,
        skins=skins,
        primitives=primitives,
        animations=animations,
        scene_roots=scene_roots,
        extras=_asset_extras(raw),
        gltf=Loaded(json=raw, buffers=buffers, document=document),
        source_files=source_files,
        mesh_names=[m.name if isinstance(m.name, str) and m.name else f"mesh{i}"
                    for i, m in enumerate(reader.doc.meshes or [])],
    )


def _asset_extras(raw: dict) -> dict:
    """The file's ``asset.extras`` when it is an object, else {} (e.g. ``["dwskin"]``, the
    record ``dwskin weights`` wrote)."""
    extras = raw["asset"].get("extras")
    return extras if isinstance(extras, dict) else {}


def _check_version(raw: dict, name: str) -> None:
    asset = raw.get("asset")
    version = asset.get("version") if isinstance(asset, dict) else None
    if not isinstance(version, str):
        raise InputError("is not a glTF 2.0 file (no asset.version)", name,
                         hint="give a .glb or .gltf file exported as glTF 2.0")
    if not version.startswith("2."):
        raise InputError(f"is glTF {version}; dwskin reads glTF 2.0 only", name,
                         hint="convert it to glTF 2.0, e.g. re-export it from Blender")


#: what each JSON field the loader reads must be (glTF 2.0 JSON schema, the parts dwskin uses):
#: "index" a non-negative integer, "number" a number, "string", [spec] a list of spec,
#: {"*": spec} an object of spec, {field: spec} an object with those fields
_INDEX, _NUMBER, _STRING = "index", "number", "string"
_SPARSE = {"count": _INDEX, "indices": {"bufferView": _INDEX, "byteOffset": _INDEX, "componentType": _INDEX},
           "values": {"bufferView": _INDEX, "byteOffset": _INDEX}}
_TEXTURE = {"index": _INDEX, "texCoord": _INDEX, "scale": _NUMBER, "strength": _NUMBER}
GLTF_SHAPES = {
    "scene": _INDEX,
    "scenes": [{"nodes": [_INDEX]}],
    "nodes": [{"children": [_INDEX], "mesh": _INDEX, "skin": _INDEX, "matrix": [_NUMBER],
               "translation": [_NUMBER], "rotation": [_NUMBER], "scale": [_NUMBER],
               "weights": [_NUMBER], "name": _STRING}],
    "skins": [{"joints": [_INDEX], "inverseBindMatrices": _INDEX, "skeleton": _INDEX}],
    "meshes": [{"primitives": [{"required": ("attributes",), "attributes": {"*": _INDEX}, "indices": _INDEX, "mode": _INDEX,
                                "material": _INDEX, "targets": [{"*": _INDEX}]}],
                "weights": [_NUMBER]}],
    "accessors": [{"bufferView": _INDEX, "byteOffset": _INDEX, "componentType": _INDEX,
                   "count": _INDEX, "type": _STRING, "sparse": _SPARSE, "min": [_NUMBER],
                   "max": [_NUMBER]}],
    "bufferViews": [{"buffer": _INDEX, "byteOffset": _INDEX, "byteLength": _INDEX,
                     "byteStride": _INDEX, "target": _INDEX}],
    "buffers": [{"uri": _STRING, "byteLength": _INDEX}],
    "animations": [{"channels": [{"sampler": _INDEX, "target": {"node": _INDEX, "path": _STRING}}],
                    "samplers": [{"input": _INDEX, "output": _INDEX, "interpolation": _STRING}]}],
    "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [_NUMBER], "metallicFactor": _NUMBER,
                                            "roughnessFactor": _NUMBER, "baseColorTexture": _TEXTURE,
                                            "metallicRoughnessTexture": _TEXTURE},
                   "normalTexture": _TEXTURE, "occlusionTexture": _TEXTURE, "emissiveTexture": _TEXTURE,
                   "emissiveFactor": [_NUMBER], "alphaMode": _STRING, "alphaCutoff": _NUMBER}],
    **{key: [{}] for key in ("textures", "images", "samplers", "cameras")},
}


def _check_shapes(value: Any, spec: Any, where: str, name: str) -> None:
    """Fail with the JSON path of the first field whose type is not what ``spec`` says."""
    def bad(expected: str) -> None:
        shown = json.dumps(value)
        shown = shown if len(shown) <= 40 else shown[:37] + "..."
        raise InputError(f"{where or 'the JSON'} is {shown}, not {expected}", name, hint=VALIDATOR_HINT)

    if spec == _INDEX:
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**53:
            bad("a non-negative integer")
    elif spec == _NUMBER:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            bad("a number")
    elif spec == _STRING:
        if not isinstance(value, str):
            bad("a string")
    elif isinstance(spec, list):
        if not isinstance(value, list):
            bad("a list")
        for i, item in enumerate(value):
            _check_shapes(item, spec[0], f"{where}[{i}]", name)
    elif isinstance(value, dict):
        missing = [key for key in spec.get("required", ()) if key not in value]
        if missing:
            raise InputError(f"{where} has no {missing[0]}", name, hint=VALIDATOR_HINT)
        for key, item in value.items():
            inner = spec.get("*", spec.get(key))
            if inner is not None and key != "required":
                _check_shapes(item, inner, f"{where}.{key}" if where else key, name)
    else:
        bad("an object")


# --------------------------------------------------------------------------- nodes, skins


def _read_nodes(reader: AccessorReader, raw_nodes: list) -> list[Node]:
    """Nodes with parents, names and rest transforms; one parent each, no cycles."""
    gltf_nodes = reader.doc.nodes
    count = len(gltf_nodes)
    parent = np.full(count, -1, dtype=np.int64)
    for i, node in enumerate(gltf_nodes):
        for child in node.children or []:
            reader.item(gltf_nodes, child, "node", f"the children of node {i}")
            if child == i:
                reader.fail(f"node {i} is its own child (a cycle in the node graph)")
            if parent[child] >= 0:
                reader.fail(f"node {child} has two parents (nodes {parent[child]} and {i}); "
                            "glTF nodes form a forest")
            parent[child] = i
    cyclic = _nodes_in_cycles(parent)
    if cyclic.size:
        reader.fail(f"the node graph has a cycle (through node {int(cyclic[0])})")
    levels = node_levels(parent)  # a root is at depth 1; no chain is too deep for its walk
    if levels:
        check_limit("depth", len(levels), f"the node tree (down to node {int(levels[-1][0])})",
                    reader.budget.limits, reader.name)
    nodes = []
    for i, node in enumerate(gltf_nodes):
        raw = raw_nodes[i] if i < len(raw_nodes) and isinstance(raw_nodes[i], dict) else {}
        nodes.append(_read_node(reader, i, node, int(parent[i]), raw.get("weights")))
    return nodes


def _nodes_in_cycles(parent: np.ndarray) -> np.ndarray:
    """Indices of nodes that never reach a root by walking up ``parent`` (pointer doubling)."""
    n = parent.size
    up = np.append(np.where(parent >= 0, parent, n), n)  # why: n is a sentinel root above all
    for _ in range(max(n, 1).bit_length() + 1):
        up = up[up]
    return np.flatnonzero(up[:n] != n)


def _read_node(reader: AccessorReader, index: int, node: Any, parent: int, weights: Any) -> Node:
    what = f"node {index}"
    if node.matrix is not None:
        m = _finite_array(reader, node.matrix, (16,), f"the matrix of {what}")
        matrix = m.reshape(4, 4).T  # why: glTF stores matrices column by column
        t, r, s = decompose_matrix(matrix)
    else:
        t = _finite_array(reader, node.translation if node.translation is not None else [0, 0, 0],
                          (3,), f"the translation of {what}")
        r = _finite_array(reader, node.rotation if node.rotation is not None else [0, 0, 0, 1],
                          (4,), f"the rotation of {what}")
        if not np.linalg.norm(r) > MIN_QUATERNION:
            # why: normalizing it would silently make it the identity
            reader.fail(f"the rotation of {what} ({printable(node.name or '')}) is "
                        f"{r.tolist()}, a zero quaternion, not a rotation",
                        "re-export the node's rotation (the identity is [0, 0, 0, 1])")
        r = quat_normalize(r)
        s = _finite_array(reader, node.scale if node.scale is not None else [1, 1, 1], (3,),
                          f"the scale of {what}")
        matrix = trs_to_matrix(t, r, s)
    for kind, ref, items in (("mesh", node.mesh, reader.doc.meshes), ("skin", node.skin, reader.doc.skins)):
        if ref is not None:
            reader.item(items, ref, kind, what)
    return Node(
        index=index,
        name=node.name or f"node{index}",
        parent=parent,
        children=[int(c) for c in node.children or []],
        translation=t,
        rotation=r,
        scale=s,
        matrix=matrix,
        has_matrix=node.matrix is not None,
        mesh=node.mesh,
        skin=node.skin,
        weights=None if weights is None else _finite_array(reader, weights, None, f"the weights of {what}"),
    )


def _finite_array(reader: AccessorReader, values: Any, shape: tuple | None, what: str) -> np.ndarray:
    try:
        a = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        reader.fail(f"{what} is not a list of numbers")
    if (shape is not None and a.shape != shape) or (shape is None and a.ndim != 1):
        reader.fail(f"{what} has {a.size} numbers, expected {shape[0] if shape else 'a list'}")
    if not np.all(np.isfinite(a)):
        reader.fail(f"{what} contains NaN or infinity")
    if np.any(np.abs(a) > FLOAT32_MAX):
        # why: the geometry is float32; a transform past its range only overflows what it moves
        big = float(a.ravel()[np.argmax(np.abs(a.ravel()))])
        reader.fail(f"{what} contains {big:g}, past float32's range (±{FLOAT32_MAX:.4g})")
    return a


def _read_skins(reader: AccessorReader, nodes: list[Node]) -> list[Skin]:
    """Skins with joint node indices and (J, 4, 4) inverse bind matrices (identity if absent)."""
    skins = []
    for k, skin in enumerate(reader.doc.skins):
        what = f"skin {k}"
        joints = np.asarray(skin.joints or [], dtype=np.int64).reshape(-1)
        if joints.size == 0:
            reader.fail(f"{what} has no joints")
        bad = joints[(joints < 0) | (joints >= len(nodes))]
        if bad.size:
            reader.fail(f"{what} lists joint {int(bad[0])}, which is not a node "
                        f"(the file has {len(nodes)} nodes)")
        if skin.inverseBindMatrices is None:
            inverse_bind = np.broadcast_to(np.eye(4), (joints.size, 4, 4)).copy()
        else:
            m = reader.accessor(skin.inverseBindMatrices, f"the inverseBindMatrices of {what}", ("MAT4",))
            if len(m) < joints.size:
                reader.fail(f"{what} has {joints.size} joints but only {len(m)} inverse bind matrices")
            inverse_bind = m[: joints.size]
            if not np.all(np.isfinite(inverse_bind)):
                reader.fail(f"the inverse bind matrices of {what} contain NaN or infinity")
            # singular values of the linear part: a zero one means no bind pose exists
            sv = np.linalg.svd(inverse_bind[:, :3, :3], compute_uv=False)
            singular = np.flatnonzero(~(sv[:, -1] > 1e-9 * sv[:, 0]))
            if singular.size:
                j = int(joints[singular[0]])
                reader.fail(f"the inverse bind matrix of joint {j} ({nodes[j].name}) in {what} is singular",
                            "re-export the skin with its bind pose")
        if skin.skeleton is not None:
            reader.item(nodes, skin.skeleton, "node", f"the skeleton of {what}")
        skins.append(Skin(index=k, name=skin.name or f"skin{k}", joints=joints,
                          inverse_bind=inverse_bind, skeleton=skin.skeleton))
    return skins


def _in_scene(nodes: list[Node], roots: list[int]) -> np.ndarray:
    """(N,) bool: the nodes at or below a root of the default scene (the ones a viewer draws)."""
    reached = np.zeros(len(nodes), dtype=bool)
    stack = list(roots)
    while stack:  # why: a walk over nodes (hundreds), not vertices
        i = stack.pop()
        reached[i] = True
        stack.extend(nodes[i].children)
    return reached


def _check_joints_in_scene(reader: AccessorReader, nodes: list[Node], skins: list[Skin], roots: list[int]) -> None:
    """Every skin joint must hang below a root of the default scene, or no pose reaches it."""
    reached = _in_scene(nodes, roots)
    for skin in skins:
        outside = skin.joints[~reached[skin.joints]]
        if outside.size:
            j = int(outside[0])
            reader.fail(f"skin {skin.index} joint {j} ({nodes[j].name}) is not in the default scene "
                        f"(its roots are nodes {roots})",
                        "export the armature in the same scene as the mesh")


def _scene_roots(reader: AccessorReader, nodes: list[Node]) -> list[int]:
    """Root nodes of the default scene (scene 0 when unset; every root when no scenes)."""
    scenes = reader.doc.scenes
    if not scenes:
        return [n.index for n in nodes if n.parent < 0]
    scene = reader.item(scenes, reader.doc.scene if reader.doc.scene is not None else 0,
                        "scene", "the default scene")
    roots = []
    for r in scene.nodes or []:
        reader.item(nodes, r, "node", "the default scene")
        if nodes[r].parent >= 0:
            reader.fail(f"the default scene lists node {r}, which is not a root "
                        f"(its parent is node {nodes[r].parent})")
        roots.append(int(r))
    return roots


# --------------------------------------------------------------------------- primitives


def _attributes(attributes: Any) -> dict[str, int]:
    """Attribute name -> accessor index of an :class:`~dwskin.gltf.model.Attributes` object or target dict."""
    if attributes is None:
        return {}
    items = attributes.items() if isinstance(attributes, dict) else vars(attributes).items()
    return {k: v for k, v in items if v is not None}


def _read_primitives(reader: AccessorReader, nodes: list[Node], skins: list[Skin],
                     in_scene: np.ndarray) -> list[SkinnedPrimitive]:
    """Every primitive of every mesh node, in node-index order (SPEC §3, positions.npy).

    A node with a mesh and a skin gives skinned primitives; a node with a mesh and no skin
    gives unskinned ones (they follow the node rigidly) when it is in the default scene
    (``in_scene`` (N,) bool): a mesh node no scene root reaches is not drawn.
    """
    out = []
    for node in nodes:
        if node.mesh is None or (node.skin is None and not in_scene[node.index]):
            continue
        mesh = reader.doc.meshes[node.mesh]
        skin = None if node.skin is None else skins[node.skin]
        for p, primitive in enumerate(mesh.primitives or []):
            out.append(_read_primitive(reader, node, mesh, p, primitive, skin))
    return out


def _read_primitive(reader: AccessorReader, node: Node, mesh: Any, p: int, primitive: Any,
                    skin: Skin | None) -> SkinnedPrimitive:
    """One primitive of ``node``'s mesh; ``skin`` None for an unskinned node: one
    pseudo-influence on the node itself (its JOINTS_n / WEIGHTS_n and dwskin's attributes,
    meaningless without a skin, are not read)."""
    what = f"mesh {node.mesh} primitive {p}"
    attrs = _attributes(primitive.attributes)
    if "POSITION" not in attrs:
        reader.fail(f"{what} has no POSITION")
    positions = _vertex_attribute(reader, attrs, "POSITION", what, ("VEC3",), None)
    n = len(positions)
    if not np.all(np.isfinite(positions)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(positions), axis=1))[0])
        reader.fail(f"{what} has NaN or infinite positions (first at vertex {bad})")
    normals = _vertex_attribute(reader, attrs, "NORMAL", what, ("VEC3",), n)
    if normals is not None and not np.all(np.isfinite(normals)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(normals), axis=1))[0])
        reader.fail(f"{what} has NaN or infinite normals (first at vertex {bad})",
                    "re-export the mesh with its normals, or without them")
    twist_joints = twist_weights = curvature = None
    if skin is None:
        joints, weights = np.zeros((n, 1), dtype=np.int64), np.ones((n, 1))
    else:
        if "JOINTS_0" not in attrs or "WEIGHTS_0" not in attrs:
            reader.fail(f"{what} is drawn by skinned node {node.index} but has no JOINTS_0/WEIGHTS_0",
                        "export the mesh with its vertex groups / skin weights")
        joints, weights = _influences(reader, attrs, "JOINTS_", "WEIGHTS_", n, skin, what)
        if f"{TWIST_JOINTS}0" in attrs or f"{TWIST_WEIGHTS}0" in attrs:
            twist_joints, twist_weights = _influences(reader, attrs, TWIST_JOINTS, TWIST_WEIGHTS, n,
                                                      skin, what)
        curvature = _vertex_attribute(reader, attrs, CURVATURE, what, ("SCALAR",), n)
        if curvature is not None and not np.all(np.isfinite(curvature)):
            reader.fail(f"{what} has NaN or infinite {CURVATURE} values",
                        "recompute them with `dwskin weights`")
    mode = TRIANGLES if primitive.mode is None else primitive.mode
    if mode not in range(7):
        reader.fail(f"{what} has unknown mode {mode!r}")
    indices = _indices(reader, primitive.indices, n, what)
    faces = _faces(reader, np.arange(n) if indices is None else indices, mode, what)
    targets = [_morph_target(reader, target, t, n, what) for t, target in enumerate(primitive.targets or [])]
    from dwskin.weld import weld_mesh  # why: here, so importing the reader imports no scipy

    weld_inverse, welded_faces = weld_mesh(positions, faces)
    return SkinnedPrimitive(
        node=node.index,
        mesh=node.mesh,
        primitive=p,
        skin=-1 if skin is None else skin.index,
        positions=positions,
        normals=normals,
        joints=joints,
        weights=weights,
        faces=faces,
        indices=indices,
        mode=int(mode),
        material=primitive.material,
        targets=targets,
        morph_weights=_morph_weights(reader, node, mesh, len(targets), what),
        twist_joints=twist_joints,
        twist_weights=twist_weights,
        curvature=curvature,
        skinned=skin is not None,
        weld_inverse=weld_inverse,
        welded_faces=welded_faces,
    )


def _vertex_attribute(reader: AccessorReader, attrs: dict, key: str, what: str, types: tuple[str, ...],
                      n: int | None) -> np.ndarray | None:
    """The attribute ``key`` as float64, None when absent; its count must be ``n``."""
    if key not in attrs:
        return None
    expected = None if n is None else (n, "POSITION")
    return reader.accessor(attrs[key], f"{key} of {what}", types, expected).astype(np.float64, copy=False)


def _influences(reader: AccessorReader, attrs: dict, joints_key: str, weights_key: str, n: int,
                skin: Skin, what: str) -> tuple[np.ndarray, np.ndarray]:
    """(n, k) int64 joints and (n, k) float64 weights of all sets side by side, normalized.

    Weights are divided by their per-vertex sum (as three.js does). Joint slots with zero
    weight that point past the skin are set to 0: they have no effect, and that keeps every
    joint index usable as an index into the skin.
    """
    joint_sets, weight_sets = [], []
    s = 0
    while f"{joints_key}{s}" in attrs or f"{weights_key}{s}" in attrs:
        jk, wk = f"{joints_key}{s}", f"{weights_key}{s}"
        if jk not in attrs or wk not in attrs:
            reader.fail(f"{what} has {jk if jk in attrs else wk} without "
                        f"{wk if jk in attrs else jk}")
        j = reader.accessor(attrs[jk], f"{jk} of {what}", ("VEC4",), (n, "POSITION"))
        if j.dtype.kind == "f":
            reader.fail(f"{jk} of {what} is not an integer accessor")
        w = reader.accessor(attrs[wk], f"{wk} of {what}", ("VEC4",), (n, "POSITION")).astype(np.float64, copy=False)
        for key, values in ((jk, j), (wk, w)):
            if len(values) != n:
                reader.fail(f"{key} of {what} has {len(values)} elements, POSITION has {n}")
        joint_sets.append(j)
        weight_sets.append(w)
        s += 1
    joints = np.concatenate(joint_sets, axis=1) if len(joint_sets) > 1 else joint_sets[0]
    weights = np.concatenate(weight_sets, axis=1) if len(weight_sets) > 1 else weight_sets[0]
    # one numba pass from KERNEL_VERTICES on (below, numba's start-up costs more than numpy's
    # checks); numpy does the same checks and words the errors
    kernels = kernel_module("dwskin._kernels") if one_pass_kernels(n) else None
    if kernels is not None:
        # one pass over the influences; only bad ones go on to the numpy checks below, for the message
        fast_j, fast_w, status = kernels.checked_influences(np.ascontiguousarray(joints),
                                                             np.ascontiguousarray(weights), skin.joints.size)
        if status == 0:
            # numba's dtypes are equal to numpy's but not the same objects ("q" for "l"): views with
            # numpy's own keep np.asarray(..., dtype) from copying them later
            return fast_j.view(np.int64), fast_w.view(np.float64)
    joints = joints.astype(np.int64)
    label = f"{weights_key}n of {what}"
    if not np.all(np.isfinite(weights)):
        reader.fail(f"{label} contain NaN or infinity (first at vertex "
                    f"{int(np.flatnonzero(~np.all(np.isfinite(weights), axis=1))[0])})",
                    "repaint or re-export the skin weights")
    if np.any(weights < 0):
        reader.fail(f"{label} contain negative weights (first at vertex "
                    f"{int(np.flatnonzero(np.any(weights < 0, axis=1))[0])})",
                    "repaint or re-export the skin weights")
    total = weights.sum(axis=1)
    if np.any(total <= 0):
        zero = np.flatnonzero(total <= 0)
        reader.fail(f"{label} are all zero at {zero.size} vertices (first at vertex {int(zero[0])})",
                    "assign every vertex to at least one joint")
    outside = (joints < 0) | (joints >= skin.joints.size)
    used_outside = outside & (weights > 0)
    if np.any(used_outside):
        v, slot = np.argwhere(used_outside)[0]
        reader.fail(f"{joints_key}n of {what} uses joint {int(joints[v, slot])} at vertex {int(v)}, "
                    f"but skin {skin.index} has {skin.joints.size} joints",
                    "re-export the mesh with its skin")
    joints = np.where(outside, 0, joints)
    return joints, weights / total[:, None]




def _indices(reader: AccessorReader, index: Any, n: int, what: str) -> np.ndarray | None:
    """(q,) int64 index buffer, None for non-indexed geometry; every index below ``n``."""
    if index is None:
        return None
    indices = reader.accessor(index, f"the indices of {what}", ("SCALAR",))
    if indices.dtype.kind == "f":
        reader.fail(f"the indices of {what} are not integers")
    if indices.size and (indices.min() < 0 or indices.max() >= n):
        reader.fail(f"the indices of {what} reach vertex {int(indices.max())}, but it has {n} "
                    "vertices")
    return indices.astype(np.int64, copy=False)


def _faces(reader: AccessorReader, indices: np.ndarray, mode: int, what: str) -> np.ndarray:
    q = indices.size
    if mode == TRIANGLES and q % 3:
        reader.fail(f"{what} has {q} vertex indices, not a multiple of 3 for TRIANGLES")
    if mode in (TRIANGLE_STRIP, TRIANGLE_FAN) and q < 3:
        reader.fail(f"{what} has {q} vertex indices, fewer than 3 for a triangle strip or fan")
    return triangles_from_indices(indices, mode)


def _morph_target(reader: AccessorReader, target: Any, t: int, n: int, what: str) -> MorphTarget:
    attrs = _attributes(target)
    label = f"morph target {t} of {what}"
    deltas = {key: _vertex_attribute(reader, attrs, key, label, ("VEC3",), n)
              for key in ("POSITION", "NORMAL")}
    for key, values in deltas.items():
        if values is not None and not np.all(np.isfinite(values)):
            reader.fail(f"{key} of {label} contains NaN or infinity")
    return MorphTarget(positions=deltas["POSITION"], normals=deltas["NORMAL"])


def _morph_weights(reader: AccessorReader, node: Node, mesh: Any, targets: int, what: str) -> np.ndarray:
    """(t,) default morph weights: node.weights, else mesh.weights, else zeros (glTF §3.7.2.2)."""
    if node.weights is not None:
        weights, source = node.weights, f"node {node.index}"
    elif mesh.weights:
        weights, source = _finite_array(reader, mesh.weights, None, f"the weights of mesh {node.mesh}"), \
            f"mesh {node.mesh}"
    else:
        return np.zeros(targets)
    if weights.size != targets:
        reader.fail(f"{source} has {weights.size} morph weights but {what} has {targets} morph targets")
    return weights


# --------------------------------------------------------------------------- animations


def _read_animations(reader: AccessorReader, nodes: list[Node]) -> list[Animation]:
    """Every animation; channels without a node or with a path outside PATHS are skipped."""
    animations = []
    for a, animation in enumerate(reader.doc.animations):
        # why: the keyframes its samplers declare, counted from the JSON before any is decoded
        declared = 0
        for sampler in animation.samplers or []:
            accessor = sampler.input
            if isinstance(accessor, int) and 0 <= accessor < len(reader.doc.accessors):
                count = reader.doc.accessors[accessor].count
                declared += count if isinstance(count, int) else 0
        check_limit("keys", declared, f"animation {a} ({printable(animation.name or '')})",
                    reader.budget.limits, reader.name)
        channels = []
        for c, channel in enumerate(animation.channels or []):
            target = channel.target
            if target is None or target.node is None or target.path not in PATHS:
                continue  # why: extensions (e.g. KHR_animation_pointer) target other things
            what = f"animation {a} channel {c}"
            reader.item(nodes, target.node, "node", what)
            sampler = reader.item(animation.samplers or [], channel.sampler, "sampler", what)
            channels.append(_read_channel(reader, nodes[target.node], target.path, sampler, what))
        animations.append(Animation(index=a, name=animation.name or f"animation{a}", channels=channels))
    return animations


def _read_channel(reader: AccessorReader, node: Node, path: str, sampler: Any, what: str) -> Channel:
    interpolation = sampler.interpolation or "LINEAR"
    if interpolation not in INTERPOLATIONS:
        reader.fail(f"{what} has unknown interpolation {interpolation!r}")
    # why: copy=False keeps the one decoded array of an accessor that 30 channels share
    times = reader.accessor(sampler.input, f"the keyframe times of {what}",
                            ("SCALAR",)).astype(np.float64, copy=False)
    if times.size == 0:
        reader.fail(f"{what} has no keyframes")
    if not np.all(np.isfinite(times)):
        reader.fail(f"the keyframe times of {what} contain NaN or infinity", "re-export the animation")
    if np.any(np.diff(times) < 0):
        k = int(np.flatnonzero(np.diff(times) < 0)[0])
        reader.fail(f"the keyframe times of {what} decrease ({times[k]:g} s then {times[k + 1]:g} s "
                    f"at key {k + 1})", "re-export the animation")
    if path == "weights":
        if node.mesh is None:
            reader.fail(f"{what} animates the morph weights of node {node.index}, which has no mesh")
        primitives = reader.doc.meshes[node.mesh].primitives or []
        width = len(primitives[0].targets or []) if primitives else 0
    else:
        width = PATH_WIDTHS[path]
    values = reader.accessor(sampler.output, f"the keyframe values of {what}").astype(np.float64,
                                                                                       copy=False)
    shape = (times.size, 3, width) if interpolation == "CUBICSPLINE" else (times.size, width)
    if values.size != int(np.prod(shape)):
        reader.fail(f"{what} ({path}, {interpolation}) has {values.size} output numbers, "
                    f"expected {int(np.prod(shape))} for {times.size} keyframes")
    values = values.reshape(shape)
    if not np.all(np.isfinite(values)):
        reader.fail(f"the keyframe values of {what} contain NaN or infinity", "re-export the animation")
    if path == "rotation":
        keys = values[:, 1] if interpolation == "CUBICSPLINE" else values  # not the tangents
        zero = np.flatnonzero(~(np.linalg.norm(keys, axis=-1) > MIN_QUATERNION))
        if zero.size:
            reader.fail(f"{what} (rotation of node {node.index}) has a zero quaternion at key "
                        f"{int(zero[0])} ({keys[zero[0]].tolist()}), not a rotation",
                        "re-export the animation")
    return Channel(node=node.index, path=path, interpolation=interpolation, times=times, values=values)
