"""Metrics against closed forms: a tube twisted by hand, a box's volume, a known jump."""

import numpy as np
import pytest

from dwskin.metrics.measures import (
    collapse_ratio,
    enclosed_volume,
    frame_steps,
    limb_slabs,
    pop,
)


def tube(rings=81, segments=32, length=2.0, radius=0.1):
    x = np.linspace(0, length, rings)
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    X, P = np.meshgrid(x, phi, indexing="ij")
    return np.stack([X, radius * np.cos(P), radius * np.sin(P)], -1).reshape(-1, 3)


def twist_about_x(points, angles):
    """Rotate each point about the x axis by its own angle (hand-written, not dwskin's)."""
    c, s = np.cos(angles), np.sin(angles)
    y, z = points[..., 1], points[..., 2]
    return np.stack([points[..., 0], c * y - s * z, s * y + c * z], -1)


CHAIN = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])


#: every test runs with the fused numba kernels and with the numpy reference (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("kernels")


@pytest.mark.parametrize("theta_deg", [0, 60, 120, 180])
def test_collapse_ratio_of_lbs_ring_is_cos_half_angle(theta_deg):
    rest = tube()
    theta = np.radians(theta_deg)
    # LBS of a 0.5/0.5 ring between identity and a twist by θ: the midpoint of the two images
    w = np.clip((rest[:, 0] - 0.5), 0, 1)  # linear ramp 0 at x=0.5 .. 1 at x=1.5: 0.5 at the joint
    lbs = (1 - w)[:, None] * rest + w[:, None] * twist_about_x(rest, np.full(len(rest), theta))
    limb = limb_slabs(rest, CHAIN, np.ones(len(rest), bool))
    ratio, where = collapse_ratio(lbs[None], CHAIN[None], limb)
    # the joint ring (w = 0.5) keeps |cos(θ/2)| of its radius; its slab is centred on the joint
    np.testing.assert_allclose(ratio[0], abs(np.cos(theta / 2)), atol=1e-9)
    if theta_deg:
        assert abs(where[0]) < 2.0 / 64


def test_collapse_ratio_of_a_rigid_twist_is_one():
    rest = tube()
    twisted = twist_about_x(rest, np.radians(170) * np.clip(rest[:, 0] - 0.5, 0, 1))
    limb = limb_slabs(rest, CHAIN, np.ones(len(rest), bool))
    ratio, _ = collapse_ratio(twisted[None], CHAIN[None], limb)
    np.testing.assert_allclose(ratio, 1.0, atol=1e-9)


def test_collapse_ratio_follows_a_bent_chain():
    rest = tube()
    # bend the child segment 90° about z at the joint, rigidly: radii about the posed lines hold
    x = rest.copy()
    child = x[:, 0] > 1.0
    d = x[child] - CHAIN[1]
    x[child] = CHAIN[1] + np.stack([-d[:, 1], d[:, 0], d[:, 2]], -1)
    posed = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 1.0, 0]])
    limb = limb_slabs(rest, CHAIN, np.ones(len(rest), bool))
    ratio, _ = collapse_ratio(x[None], posed[None], limb)
    np.testing.assert_allclose(ratio, 1.0, atol=1e-9)


def test_enclosed_volume_of_a_box():
    import trimesh

    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    assert enclosed_volume(box.vertices, box.faces) == pytest.approx(6.0)


def test_volume_and_steps_of_frames_agree_with_the_closed_forms():
    import trimesh

    from dwskin.metrics.measures import enclosed_volume_frames

    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    frames = np.stack([box.vertices * s for s in (1.0, 2.0, 0.5)]).astype(np.float32)
    np.testing.assert_allclose(enclosed_volume_frames(frames, box.faces), [6.0, 48.0, 0.75], rtol=1e-6)
    previous = frames[0] - np.array([0.0, 0.0, 0.25], dtype=np.float32)
    steps = frame_steps(frames, previous)
    corner = np.linalg.norm(box.vertices, axis=1).max()  # the farthest vertex moves most under scaling
    np.testing.assert_allclose(steps, [0.25, corner, 1.5 * corner], rtol=1e-6)


def test_pop_finds_a_jump():
    f = 30
    frames = np.zeros((f, 4, 3))
    frames[:, :, 0] = np.arange(f)[:, None] * 0.01  # steady motion of 0.01 a frame
    frames[15:, 2, 1] += 0.5  # one vertex jumps at frame 15
    steps = frame_steps(frames)
    assert steps[0] == 0
    np.testing.assert_allclose(steps[1], 0.01)
    worst, ratios = pop(steps)
    assert np.argmax(ratios) == 15
    expected_mean = (0.01 * 28 + np.hypot(0.01, 0.5)) / 29
    assert worst == pytest.approx(np.hypot(0.01, 0.5) / expected_mean)


def test_bend_distances_count_each_joint_s_region_in_its_bend_frames_only():
    # bend fidelity (SPEC §4): per twist joint, the largest |p - p_lbs| over its region's
    # vertices in the frames its motion is a bend, 0 in the others
    from dwskin.metrics.accumulate import bend_distances

    lbs = np.zeros((3, 4, 3), np.float32)
    other = lbs.copy()
    other[2, 0] = [0.25, 0.0, 0.0]  # vertex 0 (joint 0's region) moved in frame 2
    other[1, 3] = [0.0, 0.3, 0.4]  # vertex 3 (joint 1's region) moved 0.5 in frame 1
    other[0, 2] = [9.0, 0.0, 0.0]  # vertex 2 is in no region: never counted
    regions = [np.array([0, 1]), np.array([3])]
    bends = np.array([[True, True], [False, True], [True, False]])
    np.testing.assert_allclose(bend_distances(other, lbs, regions, bends), [[0.0, 0.0, 0.25], [0.0, 0.5, 0.0]],
                               rtol=1e-6)
    assert not bend_distances(other, lbs, regions, np.zeros((3, 2), bool)).any()  # no bend frame: 0


@pytest.mark.parametrize("method", ["lbs", "dqs", "dw", "dw-twist"])
def test_split_volume_equals_the_direct_sum(method):
    """Faces on one joint in closed form plus the rest evaluated: the same volume as every face."""
    from pathlib import Path

    from dwskin.deform import skin_chunk
    from dwskin.gltf import load_asset
    from dwskin.metrics.measures import enclosed_volume_frames, rigid_faces, split_volume
    from dwskin.plan import plan_clip
    from dwskin.poses import joint_matrices
    from dwskin.weights import single_influence
    from dwskin.weld import first_copies

    arm = Path(__file__).resolve().parents[1] / "samples" / "arm.glb"
    plan = plan_clip(load_asset(arm), "bend90-twist180", fps=10)
    pr = plan.rig.primitives[0]
    frames = skin_chunk(plan.rig, plan.pose, plan.motion, method, slice(0, len(plan.times)))[0][0]
    faces = first_copies(pr.weld_inverse)[pr.welded_faces]
    a = single_influence(pr.prim.joints, pr.prim.weights)
    b = single_influence(pr.rot_joints, pr.rot_weights)
    single = np.where(a == b, a, -1)  # alone on one joint in both weight sets
    split = rigid_faces(pr.prim.positions, faces, single)
    assert 0 < len(split.faces) < 0.5 * len(faces)  # most faces are rigid on the arm
    mats = joint_matrices(plan.pose.world, plan.asset.skins[0])
    np.testing.assert_allclose(split_volume(split, frames, mats), enclosed_volume_frames(frames, faces),
                               rtol=1e-5)


def test_lbs_cubic_volume_equals_the_direct_sum(kernels):
    """The volume of an LBS mesh as a cubic form in the joint matrices: the per-face sum, for
    random weights over four joints and matrices with shear and scale (no rigid motion assumed)."""
    import trimesh

    from dwskin.metrics.measures import enclosed_volume, lbs_volume, lbs_volume_form

    if kernels == "numpy":
        pytest.skip("the cubic form is built by the numba kernels only (numpy evaluates the faces)")
    sphere = trimesh.creation.icosphere(subdivisions=3)
    x, faces = sphere.vertices, sphere.faces
    rng = np.random.default_rng(7)
    n = len(x)
    joints = np.stack([rng.permutation(4)[:3] for _ in range(n)])
    weights = rng.random((n, 3)) * (rng.random((n, 3)) < 0.7)
    weights[:, 0] += 0.05
    weights /= weights.sum(axis=1, keepdims=True)
    mats = np.tile(np.eye(4), (5, 4, 1, 1))
    mats[:, :, :3, :] += 0.3 * rng.normal(size=(5, 4, 3, 4))
    blended = np.einsum("nk,fnkij->fnij", weights, mats[:, joints])  # Σ_i w_i M_i per vertex
    skinned = np.einsum("fnij,nj->fni", blended[..., :3, :], np.c_[x, np.ones(n)])
    form = lbs_volume_form(x, joints, weights, faces)
    assert form is not None and len(form.triples) <= 4 ** 3
    np.testing.assert_allclose(lbs_volume(form, mats) / 6.0, enclosed_volume(skinned, faces), rtol=1e-10)


def test_the_joint_ring_stays_on_the_parent_segment_under_rounding(kernels):
    # the ring at the joint is equally near both segments: a tie, which stays on the parent's
    # bone however the rest positions round (float32 files, float64 rest poses)
    rest = tube()
    ring = np.isclose(rest[:, 0], 1.0)
    rng = np.random.default_rng(3)
    for scale in (0.0, 1e-7, 1e-7):
        noisy = rest + scale * rng.normal(size=rest.shape)
        limb = limb_slabs(noisy, CHAIN, np.ones(len(rest), bool))
        seg = np.empty(len(rest), np.int64)
        seg[limb.vertices] = limb.segment
        assert ring.sum() == 32 and np.all(seg[ring] == 0)
        assert np.all(seg[rest[:, 0] < 0.99] == 0) and np.all(seg[rest[:, 0] > 1.01] == 1)


def test_largest_differences_over_some_frames_and_vertices(kernels):
    """Bend fidelity's distance: per listed frame the largest |a − b| over the listed vertices."""
    from dwskin.metrics.measures import largest_differences

    rng = np.random.default_rng(5)
    a = rng.normal(size=(6, 50, 3)).astype(np.float32)
    b = a.copy()
    b[2, 7] += np.float32([0.0, 3.0, 4.0])  # 5 away, in frame 2 at vertex 7
    b[4, 9] += np.float32([1.0, 0.0, 0.0])  # outside the vertices asked for
    frames, vertices = np.array([0, 2, 4]), np.array([1, 7, 8])
    np.testing.assert_allclose(largest_differences(a, b, frames, vertices), [0.0, 5.0, 0.0], atol=1e-6)
    b[4, 8] += np.float32([0.0, 0.0, -2.0])
    np.testing.assert_allclose(largest_differences(a, b, frames, vertices), [0.0, 5.0, 2.0], atol=1e-6)
    assert largest_differences(a, b, np.array([], int), vertices).shape == (0,)
