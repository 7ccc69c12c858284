"""Twist helper joints (dwskin.twist_helpers) against hand-computed truths.

The truths here build skinning matrices by hand (numpy only): a parent joint p at the origin,
its child c one unit along +X, helpers as the module docstring defines them, written out
again here from the formulas (not from the module), and LBS ``v' = Σ w_k M_k v``.
"""

from __future__ import annotations

import numpy as np
import pytest

from dwskin.asset import Animation, Channel
from dwskin.errors import OptionError
from dwskin.params import check_twist_bones
from dwskin.twist_helpers import (KEY_TOLERANCE_DEG, helper_fractions, helper_inverse_bind, helper_key_times,
                                  plan_helpers, transfer_weights, twist_keep_ratio, with_recorded_helpers)

N = 3
P, C = 0, 1                      # skin-local indices of p and c
HP = np.array([2, 4, 6])         # P_1..P_3
HC = np.array([3, 5, 7])         # C_1..C_3
FRACTION = {P: 0.0, C: 1.0, **{int(j): (i + 1) / 4 for i, j in enumerate(HP)},
            **{int(j): (i + 1) / 4 for i, j in enumerate(HC)}}


def rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    m = np.eye(4)
    m[1:3, 1:3] = [[c, -s], [s, c]]
    return m


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    m = np.eye(4)
    m[0:2, 0:2] = [[c, -s], [s, c]]
    return m


def shift(x: float) -> np.ndarray:
    m = np.eye(4)
    m[0, 3] = x
    return m


def skinning_matrices(theta: float, bend: float) -> np.ndarray:
    """(8, 4, 4): p fixed, c bent by ``bend`` about Z at x = 1 then twisted by θ about its X axis;
    P_i = G_p · L_bind · twist(f_i θ), C_i = G_c · twist((f_i − 1) θ); IBMs of the bind pose."""
    ibm_p, ibm_c = np.eye(4), shift(-1.0)
    g_p = np.eye(4)
    g_c = shift(1.0) @ rot_z(bend) @ rot_x(theta)
    m = np.zeros((8, 4, 4))
    m[P], m[C] = g_p @ ibm_p, g_c @ ibm_c
    for i, f in enumerate(helper_fractions(N)):
        m[HP[i]] = g_p @ shift(1.0) @ rot_x(f * theta) @ ibm_c
        m[HC[i]] = g_c @ rot_x((f - 1.0) * theta) @ ibm_c
    return m


def lbs(points, joints, weights, mats):
    h = np.concatenate([points, np.ones((len(points), 1))], axis=1)
    per = np.einsum("vkij,vj->vki", mats[joints], h)[..., :3]
    return np.sum(weights[..., None] * per, axis=1)


def ring(x: float, count: int = 32, radius: float = 0.1) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, count, endpoint=False)
    return np.stack([np.full(count, x), radius * np.cos(a), radius * np.sin(a)], axis=1)


def test_fractions_and_the_issue_bound():
    np.testing.assert_allclose(helper_fractions(3), [0.25, 0.5, 0.75])
    assert twist_keep_ratio(180.0, 3) == pytest.approx(np.cos(np.pi / 8))
    assert round(twist_keep_ratio(180.0, 3), 2) == 0.92


@pytest.mark.parametrize("tau,expected", [
    # (τ, {joint: weight}) for w_p = w_c = 0.5, by the bracket rule written out by hand
    (0.5, {HP[1]: 0.5, HC[1]: 0.5}),                                   # s = 2, α = 0
    (0.6, {HP[1]: 0.3, HP[2]: 0.2, HC[1]: 0.3, HC[2]: 0.2}),           # s = 2.4
    (0.1, {P: 0.3, HP[0]: 0.2, HC[0]: 0.5}),                           # a = 0: no C_0
    (0.95, {HP[2]: 0.5, HC[2]: 0.1, C: 0.4}),                          # a = 3: no P_4
])
def test_weight_transfer_by_hand(tau, expected):
    joints = np.array([[P, C, 0, 0]])
    weights = np.array([[0.5, 0.5, 0.0, 0.0]])
    j, w, stats = transfer_weights(joints, weights, np.array([tau]), np.array([True]), P, C, HP, HC, 4)
    got = {int(a): float(b) for a, b in zip(j[0], w[0]) if b > 0}
    assert got.keys() == {int(k) for k in expected}
    for key, value in expected.items():
        assert got[int(key)] == pytest.approx(value)
    assert stats == {"moved": 1, "nearest": 0}


def test_other_joints_keep_their_weights_and_unmoved_vertices_are_untouched():
    joints = np.array([[P, C, 9, 0], [P, C, 9, 0]])
    weights = np.array([[0.4, 0.4, 0.2, 0.0], [0.4, 0.4, 0.2, 0.0]])
    j, w, _ = transfer_weights(joints, weights, np.array([0.6, 0.6]), np.array([True, False]), P, C, HP, HC, 8)
    assert dict(zip(j[0].tolist(), w[0].tolist()))[9] == pytest.approx(0.2)
    assert w[0].sum() == pytest.approx(1.0)
    np.testing.assert_array_equal(j[1, :4], joints[1])
    np.testing.assert_array_equal(w[1, :4], weights[1])


def test_a_vertex_without_room_takes_the_nearest_fraction():
    # p, c and two other joints fill k = 4: the bracket's four helpers cannot fit
    joints = np.array([[P, C, 9, 10]])
    weights = np.array([[0.4, 0.4, 0.1, 0.1]])
    j, w, stats = transfer_weights(joints, weights, np.array([0.6]), np.array([True]), P, C, HP, HC, 4)
    assert stats["nearest"] == 1
    # s = 2.4 rounds to 2: p's weight on P_2, c's on C_2, the others untouched, nothing dropped
    assert dict(zip(j[0].tolist(), w[0].tolist())) == pytest.approx({int(HP[1]): 0.4, int(HC[1]): 0.4, 9: 0.1, 10: 0.1})
    # at the ends: s = 0.4 → P_0 = p and C_1; s = 3.8 → P_3 and C_4 = c
    j, w, _ = transfer_weights(joints, weights, np.array([0.1]), np.array([True]), P, C, HP, HC, 4)
    assert dict(zip(j[0].tolist(), w[0].tolist()))[P] == pytest.approx(0.4)
    assert dict(zip(j[0].tolist(), w[0].tolist()))[int(HC[0])] == pytest.approx(0.4)
    j, w, _ = transfer_weights(joints, weights, np.array([0.95]), np.array([True]), P, C, HP, HC, 4)
    assert dict(zip(j[0].tolist(), w[0].tolist()))[int(HP[2])] == pytest.approx(0.4)
    assert dict(zip(j[0].tolist(), w[0].tolist()))[C] == pytest.approx(0.4)


def test_every_pair_a_vertex_blends_differs_by_at_most_one_step():
    rng = np.random.default_rng(3)
    n = 500
    w_c = rng.uniform(0, 1, n)
    joints = np.tile([P, C, 0, 0], (n, 1))
    weights = np.stack([1 - w_c, w_c, np.zeros(n), np.zeros(n)], axis=1)
    tau = np.clip(w_c + rng.uniform(-0.2, 0.2, n), 0, 1)
    j, w, _ = transfer_weights(joints, weights, tau, np.ones(n, bool), P, C, HP, HC, 4)
    for row_j, row_w in zip(j, w):
        f = [FRACTION[int(a)] for a, b in zip(row_j, row_w) if b > 0]
        assert max(f) - min(f) <= 1 / (N + 1) + 1e-12
    np.testing.assert_allclose(w.sum(axis=1), 1.0)


def test_lbs_of_a_half_half_ring_keeps_cos_of_a_step_at_180_degrees():
    """The worst τ (the middle of a bracket) keeps exactly cos(θ/(2(N+1))); the original skin 0."""
    theta = np.pi
    points = ring(1.0)
    n = len(points)
    joints = np.tile([P, C, 0, 0], (n, 1))
    weights = np.tile([0.5, 0.5, 0.0, 0.0], (n, 1))
    mats = skinning_matrices(theta, 0.0)
    before = lbs(points, joints, weights, mats)
    assert np.max(np.hypot(before[:, 1], before[:, 2])) < 1e-12
    worst = 1.0
    for tau in np.linspace(0, 1, 41):
        j, w, _ = transfer_weights(joints, weights, np.full(n, tau), np.ones(n, bool), P, C, HP, HC, 4)
        after = lbs(points, j, w, mats)
        worst = min(worst, np.hypot(after[:, 1], after[:, 2]).min() / 0.1)
    assert worst == pytest.approx(np.cos(theta / (2 * (N + 1))), abs=1e-9)


@pytest.mark.parametrize("bend", [np.radians(45), np.radians(90), np.radians(135)])
def test_a_pure_bend_is_the_original_lbs(bend):
    rng = np.random.default_rng(5)
    points = np.concatenate([ring(x) for x in np.linspace(0.5, 1.5, 11)])
    n = len(points)
    w_c = np.clip((points[:, 0] - 0.8) / 0.4, 0, 1)
    joints = np.tile([P, C, 0, 0], (n, 1))
    weights = np.stack([1 - w_c, w_c, np.zeros(n), np.zeros(n)], axis=1)
    tau = np.clip(w_c + rng.uniform(-0.3, 0.3, n), 0, 1)
    j, w, _ = transfer_weights(joints, weights, tau, np.ones(n, bool), P, C, HP, HC, 4)
    mats = skinning_matrices(0.0, bend)
    np.testing.assert_allclose(lbs(points, j, w, mats), lbs(points, joints, weights, mats), atol=1e-12)


def test_helper_matrices_at_bind_are_the_identity_and_follow_the_formulas():
    """plan_helpers' TRS and IBMs give G_h · IBM_h = G_c · twist((f−1)θ) · IBM_c (twist side) and
    G_p · L_bind · twist(fθ) · IBM_c (parent side), for a uniform bind and a non-uniform one."""
    from dwskin.transforms import trs_to_matrix

    axis = np.array([1.0, 0.0, 0.0])
    for bind_local, anchored in ((shift(1.0) @ rot_z(0.3), False),
                                 (shift(1.0) @ np.diag([1.0, 2.0, 1.0, 1.0]), True)):
        ibm_p = np.eye(4)
        ibm_c = np.linalg.inv(bind_local) @ ibm_p  # L_bind = IBM_p · IBM_c⁻¹
        helpers, anchor = plan_helpers(7, "c", axis, bind_local, N, half_length=0.2)
        assert (anchor is not None) == anchored
        assert len(helpers) == 2 * N
        theta = 1.1
        g_p = rot_z(0.2)
        g_c = g_p @ bind_local @ rot_x(theta)  # c twisted by θ from its bind rotation
        for h in helpers:
            q = h.rotation(np.array([theta]))[0]
            local = trs_to_matrix(h.translation, q, h.scale)
            if h.side == "parent":
                g_h = g_p @ (anchor if anchored else np.eye(4)) @ local
                want = g_p @ bind_local @ rot_x(h.fraction * theta) @ ibm_c
            else:
                g_h = g_c @ local
                want = g_c @ rot_x((h.fraction - 1) * theta) @ ibm_c
            np.testing.assert_allclose(g_h @ helper_inverse_bind(h, ibm_c), want, atol=1e-12)


def _slerp(q0, q1, u):
    """glTF Appendix C slerp, written out (shorter arc)."""
    d = np.dot(q0, q1)
    if d < 0:
        q1, d = -q1, -d
    a = np.arccos(min(d, 1.0))
    if a < 1e-12:
        return q0
    return (np.sin((1 - u) * a) * q0 + np.sin(u * a) * q1) / np.sin(a)


def _axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.append(axis * np.sin(angle / 2), np.cos(angle / 2))


def _twist_about_x(q):
    """Twist angle about +X of unit q (x, y, z, w), unwrapped by the caller."""
    return 2 * np.arctan2(q[0], q[3])


def test_keys_of_a_pure_twist_are_the_channel_keys():
    times = np.array([0.0, 1.0, 2.0])
    values = np.array([_axis_angle([1, 0, 0], a) for a in np.radians([0, 90, 180])])
    t, theta, interp = helper_key_times(Channel(1, "rotation", "LINEAR", times, values),
                                        np.array([0, 0, 0, 1.0]), np.array([1.0, 0, 0]))
    np.testing.assert_allclose(t, times)
    np.testing.assert_allclose(theta, np.radians([0, 90, 180]), atol=1e-12)
    assert interp == "LINEAR"


def test_keys_of_a_swinging_twist_stay_within_the_tolerance_under_slerp():
    """c turns 170° about a tilted axis per segment: its twist about X is not linear in time.
    The helper (fraction 0.75 of the twist) played by slerp between the written keys stays
    within KEY_TOLERANCE_DEG of 0.75 · θ(t) on a dense grid."""
    times = np.array([0.0, 1.0, 2.0])
    axis = np.array([1.0, 0.8, 0.3])
    values = np.array([_axis_angle(axis, a) for a in np.radians([0, 170, 340])])
    channel = Channel(1, "rotation", "LINEAR", times, values)
    t, theta, _ = helper_key_times(channel, np.array([0, 0, 0, 1.0]), np.array([1.0, 0, 0]))
    assert len(t) > 3
    keys = np.array([_axis_angle([1, 0, 0], 0.75 * a) for a in theta])
    worst = 0.0
    previous = None
    for i in range(len(t) - 1):
        for u in np.linspace(0, 1, 60):
            time = t[i] + u * (t[i + 1] - t[i])
            seg = min(int(time), 1)
            exact_q = _slerp(values[seg], values[seg + 1], time - seg)
            # the exact twist of c about X, unwrapped along the grid
            raw = _twist_about_x(exact_q)
            exact = raw if previous is None else previous + (raw - previous + np.pi) % (2 * np.pi) - np.pi
            previous = exact
            played = _slerp(keys[i], keys[i + 1], u)
            got = 2 * np.arctan2(played[0], played[3])
            err = abs((got - 0.75 * exact + np.pi) % (2 * np.pi) - np.pi)
            worst = max(worst, np.degrees(err))
    assert worst <= KEY_TOLERANCE_DEG


def test_step_keys_are_kept_and_the_twist_unwraps_past_180():
    angles = np.radians([0, 100, 200, 300, 350])
    values = np.array([_axis_angle([1, 0, 0], a) for a in angles])
    times = np.arange(5.0)
    for interp in ("STEP", "LINEAR"):
        t, theta, got = helper_key_times(Channel(1, "rotation", interp, times, values),
                                         np.array([0, 0, 0, 1.0]), np.array([1.0, 0, 0]))
        assert got == interp
        # continuous through ±180°: 350°, not −10°
        assert theta[-1] == pytest.approx(angles[-1])
        assert np.all(np.diff(theta) > 0)
    t, _, _ = helper_key_times(Channel(1, "rotation", "STEP", times, values), np.array([0, 0, 0, 1.0]),
                               np.array([1.0, 0, 0]))
    np.testing.assert_array_equal(t, times)


def test_a_file_without_helpers_gets_its_animation_back_unchanged():
    class Bare:
        extras = {}
        nodes = []

    anim = Animation(0, "a", [Channel(0, "rotation", "LINEAR", np.array([0.0, 1.0]), np.tile([0, 0, 0, 1.0], (2, 1)))])
    assert with_recorded_helpers(Bare(), anim) is anim


@pytest.mark.parametrize("value", [0, -1, 17, 2.5, "x", float("nan")])
def test_twist_bones_must_be_a_small_whole_number(value):
    with pytest.raises(OptionError):
        check_twist_bones(value)
    assert check_twist_bones(3) == 3


def test_cubic_spline_keys_become_linear_keys_within_the_tolerance():
    """A CUBICSPLINE twist (zero tangents: an ease in and out between 0° and 170°) is not linear
    in time: the helper's LINEAR keys are refined until slerp between them is within the
    tolerance of the exact twist, evaluated here by the glTF Hermite formula (Appendix C)."""
    q0, q1 = _axis_angle([1, 0, 0], 0.0), _axis_angle([1, 0, 0], np.radians(170))
    zero = np.zeros(4)
    values = np.stack([np.stack([zero, q0, zero]), np.stack([zero, q1, zero])])  # (k, 3, 4)
    channel = Channel(1, "rotation", "CUBICSPLINE", np.array([0.0, 1.0]), values)
    t, theta, interp = helper_key_times(channel, np.array([0, 0, 0, 1.0]), np.array([1.0, 0, 0]))
    assert interp == "LINEAR" and len(t) > 2
    for u in np.linspace(0, 1, 2001):
        h = (2 * u**3 - 3 * u**2 + 1) * q0 + (-2 * u**3 + 3 * u**2) * q1
        h = h / np.linalg.norm(h)
        exact = 2 * np.arctan2(h[0], h[3])
        played = np.interp(u, t, theta)  # slerp about one axis: the angle is linear between keys
        assert abs(np.degrees(played - exact)) <= KEY_TOLERANCE_DEG
