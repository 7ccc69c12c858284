"""Bone directions, swing/twist angles, the bend/twist/rest test, blend factors, twist removal."""

from __future__ import annotations

import numpy as np

from dwskin.motion import (bone_directions, classify_motion, joint_swing_twist,
                           remove_twist, twist_axis_world, twist_fraction)
from dwskin.transforms import (quat_from_axis_angle, quat_multiply, quat_to_matrix3,
                               rotation_about_axis_matrix, trs_to_matrix)
from dwskin.twist import TwistJoint

X, Y, Z = np.eye(3)


def tj_x(joint=1):
    return TwistJoint(joint=joint, name="fore", parent=0, axis_child=2, axis_local=X.copy(), reason="--joint")


def test_bone_directions_apply_the_joint_rotation():
    q = quat_from_axis_angle(np.tile(Z, (3, 1)), np.radians([0, 90, 180]))
    g = np.tile(np.eye(4), (3, 3, 1, 1))
    g[:, 1, :3, :3] = quat_to_matrix3(q)
    np.testing.assert_allclose(bone_directions(g, tj_x()), [X, Y, -X], atol=1e-12)


def test_swing_and_twist_of_a_composed_rotation():
    rng = np.random.default_rng(3)
    rest = quat_from_axis_angle(rng.normal(size=3), np.array(0.7))
    swing_axes = np.stack([np.zeros(5), np.cos(np.arange(5)), np.sin(np.arange(5))], 1)  # ⟂ x
    swing_deg = np.array([0, 10, 40, 90, 120.0])
    twist_deg = np.array([0, -30, 70, 150, 179.0])
    q = quat_multiply(rest, quat_multiply(quat_from_axis_angle(swing_axes, np.radians(swing_deg)),
                                          quat_from_axis_angle(np.tile(X, (5, 1)), np.radians(twist_deg))))
    swing, twist = joint_swing_twist(q, rest, X)
    np.testing.assert_allclose(np.degrees(swing), swing_deg, atol=1e-9)
    np.testing.assert_allclose(np.degrees(twist), twist_deg, atol=1e-9)
    # the twist removed: the same swing is left, no twist
    q_sw = remove_twist(q, rest, X)
    s2, t2 = joint_swing_twist(q_sw, rest, X)
    np.testing.assert_allclose(np.degrees(s2), swing_deg, atol=1e-9)
    np.testing.assert_allclose(t2, 0, atol=1e-9)


def bend_then_twist():
    """10 bend frames (5° each about z), 10 twist frames (10° each), 5 still frames."""
    bend = np.radians(5.0 * np.arange(1, 11))
    dirs = np.stack([np.cos(bend), np.sin(bend), np.zeros(10)], 1)
    dirs = np.concatenate([dirs, np.tile(dirs[-1], (15, 1))])
    twist = np.concatenate([np.zeros(10), np.radians(10.0 * np.arange(1, 11)), np.full(5, np.radians(100))])
    return dirs, twist


def test_classify_bend_then_twist_then_rest():
    dirs, twist = bend_then_twist()
    classes, use = classify_motion(dirs, twist, rest_direction=X)
    assert list(classes) == ["bend"] * 10 + ["twist"] * 10 + ["rest"] * 5
    assert list(use) == [False] * 10 + [True] * 15


def test_rest_frames_keep_the_previous_choice():
    dirs = np.array([X, X, [np.cos(0.1), np.sin(0.1), 0], [np.cos(0.1), np.sin(0.1), 0],
                     [np.cos(0.1), np.sin(0.1), 0], [np.cos(0.1), np.sin(0.1), 0]])
    twist = np.radians([0, 0, 0, 0, 20, 20])
    classes, use = classify_motion(dirs, twist, rest_direction=X)
    assert list(classes) == ["rest", "rest", "bend", "rest", "twist", "rest"]
    assert list(use) == [False, False, False, False, True, True]
    # without a rest direction frame 0 compares with itself
    classes, use = classify_motion(dirs[2:], twist[2:])
    assert list(classes) == ["rest", "rest", "twist", "rest"] and list(use) == [False, False, True, True]


def test_twist_change_is_wrapped_and_tolerances_apply():
    dirs = np.tile(X, (3, 1))
    classes, _ = classify_motion(dirs, np.radians([179.0, -179.0, -178.8]), rest_direction=X,
                                 rest_twist=np.radians(179.0))
    assert list(classes) == ["rest", "twist", "rest"]  # 2° across ±180, then 0.2° < 0.5°
    tiny = np.array([X, [np.cos(0.005), np.sin(0.005), 0]])  # 0.29° < 0.5°
    assert list(classify_motion(tiny, np.zeros(2), rest_direction=X)[0]) == ["rest", "rest"]


def test_twist_axis_restores_full_pose():
    # two joints: p at origin rotated, c at (1,0,0) in p's frame with a swing and a twist
    rest_c = quat_from_axis_angle(Z, np.array(0.3))
    q = quat_multiply(rest_c, quat_multiply(quat_from_axis_angle(Y, np.array(0.4)),
                                            quat_from_axis_angle(X, np.array(1.2))))[None]
    gp = trs_to_matrix(np.array([0.2, 0, 0]), quat_from_axis_angle(Z, np.array(0.5)), np.ones(3))
    t = np.array([1.0, 0, 0])
    g_full = np.stack([gp, gp @ trs_to_matrix(t, q[0], np.ones(3))])[None]
    g_sw = np.stack([gp, gp @ trs_to_matrix(t, remove_twist(q, rest_c, X)[0], np.ones(3))])[None]
    _, theta = joint_swing_twist(q, rest_c, X)
    origin, direction = twist_axis_world(g_sw, tj_x())
    rot = rotation_about_axis_matrix(origin[0], direction[0], theta[0])
    np.testing.assert_allclose(rot @ g_sw[0, 1], g_full[0, 1], atol=1e-12)
    # the swing-only bone points the same way as the full one
    np.testing.assert_allclose(bone_directions(g_full, tj_x()), direction, atol=1e-12)
    np.testing.assert_allclose(theta, [1.2], atol=1e-12)


def test_twist_fraction_sums_weights_on_subtree():
    j = np.array([[0, 1, 2, 0], [0, 3, 0, 0], [2, 1, 0, 0]])
    w = np.array([[0.5, 0.3, 0.2, 0.0], [0.6, 0.4, 0, 0], [0.7, 0.3, 0, 0]])
    np.testing.assert_allclose(twist_fraction(j, w, tj_x(), np.array([1, 2])), [0.5, 0.0, 1.0])
