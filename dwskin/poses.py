"""Node and joint transforms per frame: (f, N, 4, 4) local/global, (f, J, 4, 4) joint matrices.

``G_n = G_parent(n) · L_n`` down the node hierarchy (glTF §3.5.3), and the joint matrix
``J_i = G_joint(i) · IBM_i`` (glTF §3.7.3.3; the paper's ``FM_i = OM_i · CM_i``, eq. 2–3),
so that a skinned vertex is ``v' = Σ_i w_i J_i v``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dwskin.animation import sample_local_trs
from dwskin.asset import Animation, Asset, Skin, SkinnedPrimitive
from dwskin.errors import InputError
from dwskin.transforms import trs_to_matrix


def local_matrices(asset: Asset, T: np.ndarray, R: np.ndarray, S: np.ndarray) -> np.ndarray:
    """(f, N, 4, 4) float64 local transforms ``T · R · S`` from (f, N, 3), (f, N, 4), (f, N, 3).

    Nodes given by ``matrix`` (``has_matrix``) use ``node.matrix`` at every frame.
    """
    local = trs_to_matrix(T, R, S)
    for node in asset.nodes:
        if node.has_matrix:
            local[:, node.index] = node.matrix
    return local


def node_levels(parents: np.ndarray) -> list[np.ndarray]:
    """Node indices level by level from the roots: ``levels[d]`` (k,) int64 are the nodes at depth d.

    ``parents`` (N,) int, -1 for roots. Breadth-first over a children table made with one
    argsort, so the cost is O(N) and one numpy step per level, whatever the tree's shape (the
    sweeps over all N nodes per level it replaces were O(N · depth): seconds for a 10^4-deep
    chain). A node no root reaches (a cycle) or an out-of-range parent is an InputError.
    """
    parents = np.asarray(parents, dtype=np.int64)
    n = parents.shape[0]
    if np.any((parents < -1) | (parents >= n)):
        raise InputError("node hierarchy has a parent index outside the node list")
    by_parent = np.argsort(parents, kind="stable")  # children grouped by parent, roots (-1) first
    first = np.searchsorted(parents[by_parent], np.arange(n), side="left")
    last = np.searchsorted(parents[by_parent], np.arange(n), side="right")
    level = by_parent[: int(np.count_nonzero(parents < 0))]
    levels, seen = [], 0
    while level.size:
        levels.append(level)
        seen += level.size
        if seen > n:  # pragma: no cover - a node reached twice would need two parents
            break
        counts = last[level] - first[level]
        if not counts.any():
            break
        # the children of every node of this level, in parent order then file order
        starts = np.repeat(first[level], counts)
        offsets = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
        level = by_parent[starts + offsets]
    if seen < n:
        reached = np.zeros(n, dtype=bool)
        reached[np.concatenate(levels)] = True
        bad = int(np.flatnonzero(~reached)[0])
        raise InputError(f"node hierarchy has a cycle through node {bad}")
    return levels


def topological_order(parents: np.ndarray) -> np.ndarray:
    """(N,) int64 node indices with every parent before its children: by depth, then by index.

    ``parents`` (N,) int, -1 for roots. A cycle or an out-of-range parent is an InputError.
    """
    parents = np.asarray(parents, dtype=np.int64)
    depth = np.empty(parents.shape[0], dtype=np.int64)
    for d, level in enumerate(node_levels(parents)):
        depth[level] = d
    return np.argsort(depth, kind="stable").astype(np.int64)


def global_matrices(parents: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(f, N, 4, 4) float64 global transforms ``G_n = G_parent(n) · L_n`` (roots: ``G = L``).

    Parameters
    ----------
    parents : (N,) int    parent node index, -1 for a root
    local : (f, N, 4, 4) float

    Vectorised over frames and over the nodes of one depth: one matrix product per level of
    the tree (not per node: a wide rig of 10^4 joints has a few levels).
    """
    local = np.asarray(local, dtype=np.float64)
    parents = np.asarray(parents, dtype=np.int64)
    if local.ndim != 4 or local.shape[1] != parents.shape[0] or local.shape[2:] != (4, 4):
        raise ValueError(f"local must be (f, {parents.shape[0]}, 4, 4), got {local.shape}")
    out = np.empty_like(local)
    levels = node_levels(parents)
    if levels:
        out[:, levels[0]] = local[:, levels[0]]
    for level in levels[1:]:
        out[:, level] = out[:, parents[level]] @ local[:, level]
    return out


def joint_matrices(world: np.ndarray, skin: Skin) -> np.ndarray:
    """(f, J, 4, 4) float64 joint matrices ``J_i = G_joint(i) · IBM_i`` (glTF §3.7.3.3).

    ``world`` (f, N, 4, 4) are global node transforms. The skinned mesh node's own
    transform is ignored, as glTF requires: skinned vertices land in world space.
    """
    world = np.asarray(world, dtype=np.float64)
    joints = np.asarray(skin.joints, dtype=np.int64)
    return world[:, joints] @ np.asarray(skin.inverse_bind, dtype=np.float64)[None]


def primitive_joint_matrices(world: np.ndarray, asset: Asset, prim: SkinnedPrimitive) -> np.ndarray:
    """(f, J, 4, 4) float64 the matrices ``prim.joints`` index, from global node transforms
    ``world`` (f, N, 4, 4): the one place a primitive's joint matrices are made.

    A skinned primitive: its skin's :func:`joint_matrices` (``J`` = the skin's joints). An
    unskinned one: its node's global matrix, ``J`` = 1, no inverse bind (its one
    pseudo-influence of weight 1), so it moves rigidly with its node as every viewer draws it.
    """
    world = np.asarray(world, dtype=np.float64)
    if not prim.skinned:
        return world[:, [prim.node]]
    return joint_matrices(world, asset.skins[prim.skin])


@dataclass
class Pose:
    """An asset posed at f times.

    times : (f,) float64              seconds
    translation : (f, N, 3) float64   local TRS per node (rest values where not animated)
    rotation : (f, N, 4) float64
    scale : (f, N, 3) float64
    local : (f, N, 4, 4) float64      local transforms (``node.matrix`` for has_matrix nodes)
    world : (f, N, 4, 4) float64      global transforms
    morph_weights : list[(f, t) float64]   per primitive, in ``asset.primitives``
                                      order: the node's ``weights`` channel, else the
                                      primitive's defaults (node.weights, else mesh.weights)
    """

    times: np.ndarray
    translation: np.ndarray
    rotation: np.ndarray
    scale: np.ndarray
    local: np.ndarray
    world: np.ndarray
    morph_weights: list[np.ndarray]

    def joint_matrices(self, skin: Skin) -> np.ndarray:
        """(f, J, 4, 4) joint matrices of ``skin`` in this pose."""
        return joint_matrices(self.world, skin)


def pose(asset: Asset, animation: Animation | None, times: np.ndarray) -> Pose:
    """Sample ``animation`` (an asset animation or a clip; None = rest) at ``times`` (f,) s."""
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    T, R, S, anim_weights = sample_local_trs(asset, animation, times)
    local = local_matrices(asset, T, R, S)
    world = global_matrices(asset.parents(), local)
    morph = []
    for prim in asset.primitives:
        count = len(prim.targets)
        if prim.node in anim_weights:
            w = anim_weights[prim.node]
            if w.shape[1] != count:
                raise InputError(f"weights channel on node {prim.node} has {w.shape[1]} values "
                                 f"per key, but its mesh {prim.mesh} has {count} morph targets")
        else:
            default = np.zeros(count)
            default[: min(count, prim.morph_weights.size)] = prim.morph_weights[:count]
            w = np.repeat(default[None], times.shape[0], axis=0)
        morph.append(np.asarray(w, dtype=np.float64))
    return Pose(times, T, R, S, local, world, morph)
