"""The rigged copy: the input written back as one .glb with twist helper joints.

Built on the weights copy (:func:`dwskin.gltf.copy.write_weights_copy`: the input's own JSON
and buffers, everything kept), with these changes made to the document before it is written:

* nodes appended: per twist joint its 2N helpers (children of ``p`` or ``c``) and, when c's
  bind-local matrix is no uniform TRS, one anchor node under ``p`` holding it as ``matrix``;
* skins: the helpers appended to the joints of every skin holding both ``p`` and ``c``, with a
  new inverseBindMatrices accessor (the old rows, then ``T(−d a) · IBM_c`` per helper);
* JOINTS_n / WEIGHTS_n of every rigged primitive replaced (as many sets as the input had);
  dwskin's own ``_JOINTS_TWIST_0`` / ``_WEIGHTS_TWIST_0`` / ``_CURVATURE`` removed (they index
  the old weights);
* animations: each input animation gains a rotation sampler and channel per helper it drives;
  each added clip becomes a new animation (its channels, then the helpers').

No extension is used or required. Only this module knows the JSON layout; the arrays come
from :mod:`dwskin.twist_helpers`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dwskin.asset import Asset, Channel
from dwskin.gltf.accessors import BinChunk
from dwskin.gltf.copy import write_weights_copy

#: dwskin's own attributes, which index the input's weights (the rigged weights replace them)
DWSKIN_ATTRIBUTES = ("_JOINTS_TWIST_0", "_WEIGHTS_TWIST_0", "_CURVATURE")


@dataclass
class RiggedNode:
    """A node to append: ``parent`` (node index), name, and its TRS or matrix (4, 4)."""

    parent: int
    name: str
    translation: np.ndarray | None = None
    rotation: np.ndarray | None = None
    scale: np.ndarray | None = None
    matrix: np.ndarray | None = None


@dataclass
class RiggedDocument:
    """What the rigged copy changes, as arrays.

    nodes : list[RiggedNode]                appended in order (index = input node count + i)
    skin_joints : {skin: (h,) int}          node indices appended to that skin's joints
    skin_inverse_bind : {skin: (J + h, 4, 4)}   the skin's whole new inverseBindMatrices
    influences : {(mesh, primitive): ((n, k) int, (n, k) float)}   new JOINTS_n / WEIGHTS_n
    animation_channels : {animation index: [Channel]}   channels added to an input animation
    clips : [(name, [Channel])]             new animations
    """

    nodes: list = field(default_factory=list)
    skin_joints: dict = field(default_factory=dict)
    skin_inverse_bind: dict = field(default_factory=dict)
    influences: dict = field(default_factory=dict)
    animation_channels: dict = field(default_factory=dict)
    clips: list = field(default_factory=list)


def _floats(values) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=np.float64).reshape(-1)]


def _node_json(node: RiggedNode) -> dict:
    entry: dict = {"name": node.name}
    if node.matrix is not None:
        # glTF matrices are column-major
        entry["matrix"] = _floats(np.asarray(node.matrix, dtype=np.float32).T)
        return entry
    if node.translation is not None and np.any(node.translation != 0):
        entry["translation"] = _floats(np.asarray(node.translation, dtype=np.float32))
    if node.rotation is not None:
        entry["rotation"] = _floats(np.asarray(node.rotation, dtype=np.float32))
    if node.scale is not None and np.any(node.scale != 1):
        entry["scale"] = _floats(np.asarray(node.scale, dtype=np.float32))
    return entry


def _sampler(chunk: BinChunk, channel: Channel) -> dict:
    times = np.asarray(channel.times, dtype="<f4")
    values = np.asarray(channel.values, dtype=np.float64)
    if channel.path == "rotation":
        values = values / np.linalg.norm(values, axis=-1, keepdims=True)
    values = values.reshape(len(times) * (3 if channel.interpolation == "CUBICSPLINE" else 1), -1)
    return {"input": chunk.accessor(times, target=None, bounds=True),
            "output": chunk.accessor(values.astype("<f4"), target=None),
            "interpolation": channel.interpolation}


def _add_channels(chunk: BinChunk, animation: dict, channels: list[Channel]) -> None:
    samplers = animation.setdefault("samplers", [])
    targets = animation.setdefault("channels", [])
    for ch in channels:
        samplers.append(_sampler(chunk, ch))
        targets.append({"sampler": len(samplers) - 1, "target": {"node": int(ch.node), "path": ch.path}})


def _edit(plan: RiggedDocument):
    def edit(doc: dict, chunk: BinChunk) -> None:
        nodes = doc.setdefault("nodes", [])
        for node in plan.nodes:
            nodes.append(_node_json(node))
            parent = nodes[node.parent]
            parent["children"] = list(parent.get("children", [])) + [len(nodes) - 1]
        for s, added in sorted(plan.skin_joints.items()):
            skin = doc["skins"][s]
            skin["joints"] = list(skin["joints"]) + [int(j) for j in added]
            # glTF matrices are column-major (§3.6.2.4): the transposes' rows
            skin["inverseBindMatrices"] = chunk.accessor(
                np.transpose(np.asarray(plan.skin_inverse_bind[s], dtype="<f4"), (0, 2, 1)), target=None)
        for mesh in doc.get("meshes", []):
            for prim in mesh.get("primitives", []):
                for name in DWSKIN_ATTRIBUTES:
                    prim.get("attributes", {}).pop(name, None)
        animations = doc.get("animations", [])
        for a, channels in sorted(plan.animation_channels.items()):
            _add_channels(chunk, animations[a], channels)
        for name, channels in plan.clips:
            animation = {"name": name}
            _add_channels(chunk, animation, channels)
            doc.setdefault("animations", []).append(animation)
    return edit


def influence_attributes(joints: np.ndarray, weights: np.ndarray) -> dict[str, np.ndarray]:
    """``{"JOINTS_0": (n, 4), "WEIGHTS_0": (n, 4), "JOINTS_1": …}`` of (n, k) influences, k a
    multiple of 4. Joints are stored as uint8 or uint16 (JOINTS_n allows only those)."""
    joints = np.asarray(joints)
    weights = np.asarray(weights, dtype=np.float64)
    if joints.max(initial=0) > 0xFFFF:
        raise ValueError("more than 65536 joints in a skin: JOINTS_n cannot index them")
    out = {}
    for s in range(joints.shape[1] // 4):
        part = slice(4 * s, 4 * s + 4)
        out[f"JOINTS_{s}"] = joints[:, part].astype(np.uint16 if joints.max(initial=0) > 0xFF else np.uint8)
        out[f"WEIGHTS_{s}"] = weights[:, part].astype(np.float32)
    return out


def write_rigged_copy(asset: Asset, output_path, plan: RiggedDocument, extras: dict, *, force: bool = False,
                      protect=()) -> Path:
    """Write the rigged copy of ``asset`` (see the module docstring) atomically to ``output_path``.

    ``extras`` is written as ``asset.extras.dwskin`` (the helpers' record that ``bake``,
    ``compare`` and ``inspect`` read back). Returns the output's Path.
    """
    attributes = {key: influence_attributes(j, w) for key, (j, w) in plan.influences.items()}
    return write_weights_copy(asset, output_path, attributes, extras, force=force, protect=protect,
                              edit=_edit(plan))
