"""Plain arrays of a skinned glTF 2.0 asset: nodes, skins, mesh primitives, animations.

Everything here is numpy arrays and built-in types; pygltflib never leaks past
`dwskin.gltf`. Conventions (glTF): column vectors, quaternions as (x, y, z, w),
metres, seconds. Matrices are float64 (4, 4) with ``M @ [x, y, z, 1]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: glTF animation target paths
PATHS = ("translation", "rotation", "scale", "weights")


@dataclass
class Node:
    """One glTF node.

    index : int             position in ``gltf.nodes``
    name : str              node name, or ``"node{index}"`` when the file has none
    parent : int            parent node index, -1 for a root
    children : list[int]    child node indices in file order
    translation : (3,) float64   rest translation (decomposed from ``matrix`` if given)
    rotation : (4,) float64      rest rotation quaternion (x, y, z, w), unit
    scale : (3,) float64         rest scale
    matrix : (4, 4) float64      rest local transform (``matrix`` if given, else T·R·S)
    has_matrix : bool            the node was given by ``matrix`` (not animatable per spec)
    mesh : int or None           mesh index
    skin : int or None           skin index
    weights : (t,) float64 or None   the node's morph target weights
    """

    index: int
    name: str
    parent: int
    children: list[int]
    translation: np.ndarray
    rotation: np.ndarray
    scale: np.ndarray
    matrix: np.ndarray
    has_matrix: bool = False
    mesh: int | None = None
    skin: int | None = None
    weights: np.ndarray | None = None


@dataclass
class Skin:
    """One glTF skin.

    index : int
    name : str
    joints : (J,) int64               node index of each joint, in skin order
    inverse_bind : (J, 4, 4) float64  inverse bind matrices (identity when absent)
    skeleton : int or None            the skin's ``skeleton`` node, if given
    """

    index: int
    name: str
    joints: np.ndarray
    inverse_bind: np.ndarray
    skeleton: int | None = None


@dataclass
class MorphTarget:
    """Deltas of one morph target; each (n, 3) float64 or None when the target lacks it."""

    positions: np.ndarray | None = None
    normals: np.ndarray | None = None


@dataclass
class SkinnedPrimitive:
    """One primitive of a mesh drawn by a node of the scene, decoded to arrays.

    A skinned primitive (``skinned``) is drawn by a node with ``mesh`` and ``skin``; an
    unskinned one by a node with a mesh and no skin (a robot's part on a joint node, a prop
    on a hand): it moves rigidly with its node's global matrix, and is held as one
    pseudo-influence of weight 1 on that node (``skin = -1``, ``joints`` zeros, ``weights``
    ones, (n, 1)), so every method skins it with the one matrix
    :func:`dwskin.poses.primitive_joint_matrices` gives it.

    node : int                 the mesh node
    mesh : int                 mesh index
    primitive : int            index in ``mesh.primitives``
    skin : int                 skin index, −1 when unskinned
    positions : (n, 3) float64 POSITION at rest, before morphing
    normals : (n, 3) float64 or None    NORMAL, None when the primitive has none
    joints : (n, k) int64      skin-local joint indices of all JOINTS_i sets side by side
                               ((n, 1) zeros when unskinned: the node itself)
    weights : (n, k) float64   matching weights, normalized to sum 1 per vertex
    faces : (m, 3) int64       triangles (from indices or implicit, strips/fans unrolled)
    indices : (q,) int64 or None   the original index buffer, None when non-indexed
    mode : int                 glTF primitive mode (4 = TRIANGLES)
    material : int or None
    targets : list[MorphTarget]
    morph_weights : (t,) float64    default morph weights (node.weights, else mesh.weights, else 0)
    twist_joints : (n, k2) int64 or None    ``_JOINTS_TWIST_0`` if the file carries it
    twist_weights : (n, k2) float64 or None ``_WEIGHTS_TWIST_0`` if the file carries it
    curvature : (n,) float64 or None        ``_CURVATURE`` if the file carries it
    skinned : bool             drawn by a skinned node (False: it follows its node rigidly)
    weld_inverse : (n,) int64  the welded vertex of each vertex (seams merged by position),
                               and ``welded_faces`` (m, 3) int64 = ``weld_inverse[faces]``: both
                               made once by the loader (:func:`dwskin.weld.weld_mesh`), for
                               curvature, the rotation weights, the metrics and the normals;
                               None only in a primitive built by hand without them
    """

    node: int
    mesh: int
    primitive: int
    skin: int
    positions: np.ndarray
    normals: np.ndarray | None
    joints: np.ndarray
    weights: np.ndarray
    faces: np.ndarray
    indices: np.ndarray | None = None
    mode: int = 4
    material: int | None = None
    targets: list[MorphTarget] = field(default_factory=list)
    morph_weights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    twist_joints: np.ndarray | None = None
    twist_weights: np.ndarray | None = None
    curvature: np.ndarray | None = None
    skinned: bool = True
    weld_inverse: np.ndarray | None = None
    welded_faces: np.ndarray | None = None

    @property
    def vertex_count(self) -> int:
        return int(self.positions.shape[0])


@dataclass
class Channel:
    """One animation channel with its sampler, decoded.

    node : int
    path : str                 one of PATHS
    interpolation : str        "LINEAR", "STEP" or "CUBICSPLINE"
    times : (k,) float64       keyframe times, seconds, non-decreasing
    values : (k, c) float64    keyframe values (c = 3, 4, or the morph target count);
                               for CUBICSPLINE (k, 3, c): in-tangent, value, out-tangent
    """

    node: int
    path: str
    interpolation: str
    times: np.ndarray
    values: np.ndarray


@dataclass
class Animation:
    """index : int; name : str (the glTF name, ``"animation{index}"`` when unnamed); channels."""

    index: int
    name: str
    channels: list[Channel]

    @property
    def start(self) -> float:
        return float(min(c.times[0] for c in self.channels)) if self.channels else 0.0

    @property
    def end(self) -> float:
        return float(max(c.times[-1] for c in self.channels)) if self.channels else 0.0


@dataclass
class Asset:
    """A loaded skinned glTF 2.0 asset.

    path : str                        where it was read from
    sha256 : str                      of the file's bytes (the .gltf/.glb itself)
    nodes : list[Node]
    skins : list[Skin]
    primitives : list[SkinnedPrimitive]   every drawn mesh primitive: the mesh nodes (skinned,
                                      and unskinned ones in the default scene) in node-index
                                      order, each node's primitives in order (a mesh used by
                                      two nodes appears twice): the order of positions.npy
    animations : list[Animation]
    scene_roots : list[int]           root nodes of the default scene
    extras : dict                     the file's ``asset.extras`` when it is an object, else
                                      {}; ``extras["dwskin"]`` is what ``dwskin weights`` recorded
    gltf : Any                        the file as loaded (`dwskin.gltf.read.Loaded`: its JSON,
                                      buffers, document), for the writers; only ``dwskin.gltf``
                                      may look inside
    source_files : list[Path]         realpaths of the input and of every external file it
                                      uses (buffers read by the load, images the writers
                                      read): no output may replace one
    mesh_names : list[str]            per mesh, its name (``"mesh{index}"`` when unnamed)
    """

    path: str
    sha256: str
    nodes: list[Node]
    skins: list[Skin]
    primitives: list[SkinnedPrimitive]
    animations: list[Animation]
    scene_roots: list[int]
    extras: dict = field(default_factory=dict)
    gltf: Any = None
    source_files: list = field(default_factory=list)
    mesh_names: list = field(default_factory=list)

    @property
    def vertex_count(self) -> int:
        """Total vertices over all primitives, skinned or not (the second axis of positions.npy)."""
        return int(sum(p.vertex_count for p in self.primitives))

    @property
    def skinned_primitives(self) -> list[SkinnedPrimitive]:
        """The primitives drawn by skinned nodes, in ``primitives`` order."""
        return [p for p in self.primitives if p.skinned]

    def mesh_name(self, mesh: int) -> str:
        return self.mesh_names[mesh] if mesh < len(self.mesh_names) else f"mesh{mesh}"

    def joint_name(self, node: int) -> str:
        return self.nodes[node].name

    def parents(self) -> np.ndarray:
        """(nodes,) int64 parent index per node, -1 for roots."""
        return np.array([n.parent for n in self.nodes], dtype=np.int64)

    def rest_local_matrices(self) -> np.ndarray:
        """(nodes, 4, 4) float64 rest local transforms."""
        if not self.nodes:
            return np.zeros((0, 4, 4))
        return np.stack([n.matrix for n in self.nodes])

    def vertex_offsets(self) -> np.ndarray:
        """(len(primitives) + 1,) int64 start of each primitive in the concatenation."""
        counts = [p.vertex_count for p in self.primitives]
        return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
