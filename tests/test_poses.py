"""Local, global and joint matrices against hand-multiplied transforms (glTF §3.5.3, §3.7.3)."""

import math
import os

import numpy as np
import pytest

from dwskin.asset import Animation, Asset, Channel, MorphTarget, Node, Skin, SkinnedPrimitive
from dwskin.errors import InputError
from dwskin.gltf import load_asset
from dwskin.poses import Pose, global_matrices, joint_matrices, local_matrices, pose, topological_order
from dwskin.animation import sample_local_trs

from tests.paths import ASSETS

RZ90 = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])   # written by hand: x -> y, y -> -x
RX90 = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])   # y -> z, z -> -y
H = math.sqrt(0.5)


def node(i, parent=-1, t=(0, 0, 0), r=(0, 0, 0, 1), s=(1, 1, 1), matrix=None, children=(), **kw):
    m = np.eye(4) if matrix is None else np.asarray(matrix, dtype=float)
    return Node(i, f"n{i}", parent, list(children), np.array(t, float), np.array(r, float),
                np.array(s, float), m, has_matrix=matrix is not None, **kw)


def affine(r3=np.eye(3), t=(0, 0, 0), s=1.0):
    m = np.eye(4)
    m[:3, :3] = r3 * s
    m[:3, 3] = t
    return m


def chain_asset():
    """Root (T=(1,0,0), Rz 90°) -> child (T=(0,2,0), Rx 90°, S=2) -> tip (T=(0,1,0)).

    Stored child-first (indices 0 = tip, 1 = child, 2 = root) so order matters.
    """
    nodes = [node(0, 1, t=(0, 1, 0)),
             node(1, 2, t=(0, 2, 0), r=(H, 0, 0, H), s=(2, 2, 2)),
             node(2, -1, t=(1, 0, 0), r=(0, 0, H, H))]
    for n in nodes:
        n.matrix = affine(t=n.translation)  # rest matrices are not what these tests read
    return Asset("chain", "", nodes, [], [], [], [2])


def rest_trs(asset):
    return sample_local_trs(asset, None, np.array([0.0]))[:3]


def test_global_matrices_of_a_chain_equal_hand_products():
    asset = chain_asset()
    L = local_matrices(asset, *rest_trs(asset))
    G = global_matrices(asset.parents(), L)[0]
    root = affine(RZ90, (1, 0, 0))
    child = affine(RX90, (0, 2, 0), 2.0)
    tip = affine(t=(0, 1, 0))
    np.testing.assert_allclose(G[2], root, atol=1e-12)
    np.testing.assert_allclose(G[1], root @ child, atol=1e-12)
    np.testing.assert_allclose(G[0], root @ child @ tip, atol=1e-12)
    # the tip's origin by hand: (0,1,0) -S2-> (0,2,0) -Rx-> (0,0,2) -+T-> (0,2,2)
    #                                         -Rz-> (-2,0,2) -+T-> (-1,0,2)
    np.testing.assert_allclose(G[0][:3, 3], [-1, 0, 2], atol=1e-12)


def test_global_matrices_vectorised_over_frames():
    rng = np.random.default_rng(2)
    parents = np.array([-1, 0, 1, 0])
    L = np.tile(np.eye(4), (5, 4, 1, 1))
    L[..., :3, :] = rng.normal(size=(5, 4, 3, 4))
    G = global_matrices(parents, L)
    for f in range(5):
        np.testing.assert_allclose(G[f, 2], L[f, 0] @ L[f, 1] @ L[f, 2], atol=1e-12)
        np.testing.assert_allclose(G[f, 3], L[f, 0] @ L[f, 3], atol=1e-12)


def test_topological_order_and_cycles():
    order = list(topological_order(np.array([3, -1, 0, 1])))
    assert all(order.index(p) < order.index(c) for c, p in enumerate([3, -1, 0, 1]) if p >= 0)
    with pytest.raises(InputError, match="cycle"):
        topological_order(np.array([1, 2, 0, -1]))
    with pytest.raises(InputError):
        topological_order(np.array([-1, 7]))


def test_matrix_nodes_keep_their_matrix():
    m = affine(RZ90, (3, 4, 5), 0.5)
    asset = Asset("m", "", [node(0, matrix=m), node(1, 0, t=(1, 0, 0))], [], [], [], [0])
    anim = Animation(0, "a", [Channel(0, "translation", "LINEAR", np.array([0.0, 1.0]),
                                      np.array([[9, 9, 9], [9, 9, 9.0]]))])
    p = pose(asset, anim, np.array([0.0, 1.0]))
    np.testing.assert_allclose(p.local[:, 0], [m, m])
    np.testing.assert_allclose(p.world[:, 1, :3, 3], [[3, 4.5, 5]] * 2, atol=1e-12)


def arm_asset():
    """Two-bone arm along +Y: upper (root, at origin) -> fore (at y=1) -> hand (at y=2).

    The skinned mesh node (3) has its own transform, which skinning must ignore; IBMs are
    the inverses of the rest globals.
    """
    nodes = [node(0, -1, children=[1]), node(1, 0, t=(0, 1, 0), children=[2]),
             node(2, 1, t=(0, 1, 0)), node(3, -1, t=(5, 5, 5), mesh=0, skin=0)]
    for n in nodes:
        n.matrix = affine(t=n.translation)
    ibm = np.stack([affine(t=(0, 0, 0)), affine(t=(0, -1, 0)), affine(t=(0, -2, 0))])
    skin = Skin(0, "arm", np.array([0, 1, 2]), ibm)
    prim = SkinnedPrimitive(3, 0, 0, 0, np.zeros((1, 3)), None, np.zeros((1, 1), int),
                            np.ones((1, 1)), np.zeros((0, 3), int),
                            targets=[MorphTarget(), MorphTarget()], morph_weights=np.array([0.25, 0.5]))
    return Asset("arm", "", nodes, [skin], [prim], [], [0, 3]), skin


def test_rest_joint_matrices_are_identity_and_keep_bind_positions():
    asset, skin = arm_asset()
    p = pose(asset, None, np.array([0.0, 1.0]))
    J = joint_matrices(p.world, skin)
    assert J.shape == (2, 3, 4, 4)
    np.testing.assert_allclose(J, np.tile(np.eye(4), (2, 3, 1, 1)), atol=1e-12)
    v = np.array([0.3, 1.4, -0.2, 1.0])
    np.testing.assert_allclose(J[0, 1] @ v, v, atol=1e-12)
    np.testing.assert_allclose(p.joint_matrices(skin), J)


def test_bent_forearm_moves_its_points_as_by_hand():
    asset, skin = arm_asset()
    anim = Animation(0, "bend", [Channel(1, "rotation", "LINEAR", np.array([0.0, 1.0]),
                                         np.array([[0, 0, 0, 1.0], [0, 0, H, H]]))])
    p = pose(asset, anim, np.array([0.0, 1.0]))
    J = p.joint_matrices(skin)
    # forearm point (0, 1.5, 0): 0.5 above the elbow; Rz 90° sends +Y to -X -> (-0.5, 1, 0)
    np.testing.assert_allclose(J[1, 1] @ [0, 1.5, 0, 1], [-0.5, 1, 0, 1], atol=1e-12)
    # the hand joint follows: (0, 2, 0) -> (-1, 1, 0); the upper arm does not move
    np.testing.assert_allclose(J[1, 2] @ [0, 2, 0, 1], [-1, 1, 0, 1], atol=1e-12)
    np.testing.assert_allclose(J[1, 0], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(J[0], np.tile(np.eye(4), (3, 1, 1)), atol=1e-12)


def test_pose_morph_weights_from_channel_else_defaults():
    asset, _ = arm_asset()
    p = pose(asset, None, np.array([0.0, 0.5]))
    assert isinstance(p, Pose)
    np.testing.assert_allclose(p.morph_weights[0], [[0.25, 0.5], [0.25, 0.5]])
    anim = Animation(0, "w", [Channel(3, "weights", "LINEAR", np.array([0.0, 1.0]),
                                      np.array([[0.0, 0.0], [1.0, 0.2]]))])
    p = pose(asset, anim, np.array([0.0, 0.5]))
    np.testing.assert_allclose(p.morph_weights[0], [[0, 0], [0.5, 0.1]])
    bad = Animation(0, "w", [Channel(3, "weights", "LINEAR", np.array([0.0]), np.array([[1.0, 2, 3]]))])
    with pytest.raises(InputError, match="morph targets"):
        pose(asset, bad, np.array([0.0]))


CESIUM = str(ASSETS / "CesiumMan" / "CesiumMan.glb")


def test_cesiumman_rest_joint_matrices_equal_the_mesh_node_transform():
    # CesiumMan's rest pose is its bind pose: every G_joint · IBM is the transform the
    # mesh had when bound, its skinned node's world matrix (a Z-up -> Y-up rotation), not I.
    if not os.path.exists(CESIUM):
        pytest.skip("CesiumMan not available")
    asset = load_asset(CESIUM)
    p = pose(asset, None, np.array([0.0]))
    skin = asset.skins[0]
    J = p.joint_matrices(skin)[0]
    mesh_world = p.world[0, asset.primitives[0].node]
    np.testing.assert_allclose(J, np.broadcast_to(mesh_world, J.shape), atol=1e-5)
    assert np.abs(mesh_world - np.eye(4)).max() > 0.5
    # and the walk at t = 0 moves the legs away from the bind pose
    walk = pose(asset, asset.animations[0], np.array([0.0]))
    assert np.abs(walk.joint_matrices(skin)[0] - J).max() > 1e-3
