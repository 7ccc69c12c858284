"""Sampling of glTF channels (Appendix C) and of node TRS, against hand-evaluated formulas."""

import math

import numpy as np
import pytest

from dwskin.animation import frame_times, sample_channel, sample_local_trs
from dwskin.asset import Animation, Asset, Channel, Node
from dwskin.errors import InputError, OptionError


def node(i, parent=-1, t=(0, 0, 0), r=(0, 0, 0, 1), s=(1, 1, 1), matrix=None):
    m = np.eye(4) if matrix is None else np.asarray(matrix, dtype=float)
    return Node(i, f"n{i}", parent, [], np.array(t, float), np.array(r, float),
                np.array(s, float), m, has_matrix=matrix is not None)


def axis_angle(axis, deg):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    h = math.radians(deg) / 2
    return np.array([*(axis * math.sin(h)), math.cos(h)])


def same_rotation(q, p, atol=1e-12):
    """q and p are the same rotation: |q·p| = 1."""
    np.testing.assert_allclose(np.abs(np.sum(np.asarray(q) * np.asarray(p), axis=-1)), 1.0, atol=atol)


V3 = np.array([[0.0, 1.0, 2.0], [10.0, 11.0, 12.0], [30.0, -5.0, 0.0]])
T3 = np.array([0.0, 1.0, 3.0])


def test_step_holds_previous_key_and_clamps():
    ch = Channel(0, "translation", "STEP", T3, V3)
    out = sample_channel(ch, np.array([-1.0, 0.0, 0.5, 0.999, 1.0, 2.9, 3.0, 7.0]))
    np.testing.assert_array_equal(out, V3[[0, 0, 0, 0, 1, 1, 2, 2]])


def test_linear_lerps_and_clamps():
    ch = Channel(0, "scale", "LINEAR", T3, V3)
    out = sample_channel(ch, np.array([-2.0, 0.25, 1.0, 2.0, 2.5, 9.0]))
    expect = [V3[0], 0.75 * V3[0] + 0.25 * V3[1], V3[1],
              [20.0, 3.0, 6.0], [25.0, -1.0, 3.0], V3[2]]
    np.testing.assert_allclose(out, expect, atol=1e-12)


def test_single_key_is_constant_for_every_interpolation():
    t = np.array([-1.0, 0.0, 0.5, 100.0])
    for interp, vals in [("STEP", [[1.0, 2.0, 3.0]]), ("LINEAR", [[1.0, 2.0, 3.0]]),
                         ("CUBICSPLINE", [[[9.0, 9, 9], [1.0, 2.0, 3.0], [-9.0, 7, 7]]])]:
        out = sample_channel(Channel(0, "translation", interp, np.array([0.5]), np.array(vals)), t)
        np.testing.assert_allclose(out, np.tile([1.0, 2.0, 3.0], (4, 1)))


def test_cubicspline_matches_hand_evaluated_hermite():
    # keys at t=1 and t=3 (t_d = 2); sample at t=1.5 -> u = 0.25
    a = np.array([[0.0, 0, 0], [1.0, -2.0, 0.5]])     # in-tangents
    v = np.array([[1.0, 2.0, 3.0], [5.0, 0.0, -1.0]])   # values
    b = np.array([[2.0, 1.0, -1.0], [0.0, 0, 0]])      # out-tangents
    ch = Channel(0, "translation", "CUBICSPLINE", np.array([1.0, 3.0]), np.stack([a, v, b], axis=1))
    # h00 = 2u^3-3u^2+1 = 0.84375, h10 = u^3-2u^2+u = 0.140625,
    # h01 = -2u^3+3u^2 = 0.15625, h11 = u^3-u^2 = -0.046875 (hand computed)
    expect = 0.84375 * v[0] + 0.140625 * 2 * b[0] + 0.15625 * v[1] - 0.046875 * 2 * a[1]
    out = sample_channel(ch, np.array([1.5, 0.0, 3.0, 4.0]))
    np.testing.assert_allclose(out[0], expect, atol=1e-12)
    np.testing.assert_allclose(out[1:], [v[0], v[1], v[1]], atol=1e-12)  # clamped to values, not tangents


def test_cubicspline_reproduces_a_cubic_with_its_derivatives_as_tangents():
    # A cubic Hermite segment with tangents = t_d * p'(t) reproduces any cubic exactly, so
    # unequal key spacing checks the t_d scaling of both tangents.
    def p(t):
        return np.stack([t**3 - 2 * t + 1, -0.5 * t**3 + t**2, 4 * t - 3], axis=-1)

    def dp(t):
        return np.stack([3 * t**2 - 2, -1.5 * t**2 + 2 * t, np.full_like(t, 4.0)], axis=-1)

    keys = np.array([0.0, 0.5, 2.0, 3.0])
    values = np.stack([dp(keys), p(keys), dp(keys)], axis=1)
    ch = Channel(0, "translation", "CUBICSPLINE", keys, values)
    t = np.random.default_rng(0).uniform(0, 3, 200)
    np.testing.assert_allclose(sample_channel(ch, t), p(t), atol=1e-12)


def test_linear_rotation_is_slerp_with_constant_angular_speed():
    q1 = axis_angle([1, 2, 2], 120.0)
    ch = Channel(0, "rotation", "LINEAR", np.array([0.0, 2.0]), np.array([[0, 0, 0, 1.0], q1]))
    out = sample_channel(ch, np.array([0.6, 1.0, 1.8]))
    for q, deg in zip(out, [36.0, 60.0, 108.0]):
        same_rotation(q, axis_angle([1, 2, 2], deg))


def test_slerp_takes_shorter_arc_between_q_and_minus_q():
    q90 = axis_angle([0, 0, 1], 90.0)
    ident = np.array([0, 0, 0, 1.0])
    ch = Channel(0, "rotation", "LINEAR", np.array([0.0, 1.0]), np.array([ident, -q90]))
    same_rotation(sample_channel(ch, np.array([0.5]))[0], axis_angle([0, 0, 1], 45.0))
    # q and -q as consecutive keys are one rotation: the sample never moves
    q = axis_angle([1, 0, 1], 70.0)
    ch = Channel(0, "rotation", "LINEAR", np.array([0.0, 1.0]), np.array([q, -q]))
    same_rotation(sample_channel(ch, np.linspace(0, 1, 7)), np.tile(q, (7, 1)))


@pytest.mark.parametrize("interp", ["LINEAR", "STEP", "CUBICSPLINE"])
def test_rotation_output_is_normalized(interp):
    rng = np.random.default_rng(1)
    q = rng.normal(size=(4, 4)) * 3.0  # deliberately not unit
    values = np.stack([q * 0.1, q, -q * 0.2], axis=1) if interp == "CUBICSPLINE" else q
    ch = Channel(0, "rotation", interp, np.array([0.0, 1.0, 2.0, 3.0]), values)
    out = sample_channel(ch, np.linspace(-1, 4, 41))
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-12)


def test_bad_channels_are_input_errors():
    with pytest.raises(InputError, match="interpolation"):
        sample_channel(Channel(3, "scale", "SMOOTH", T3, V3), np.array([0.0]))
    with pytest.raises(InputError, match="decreasing"):
        sample_channel(Channel(3, "scale", "LINEAR", T3[::-1], V3), np.array([0.0]))
    with pytest.raises(InputError, match="shape"):
        sample_channel(Channel(3, "scale", "CUBICSPLINE", T3, V3), np.array([0.0]))


def test_sample_local_trs_overrides_only_animated_paths():
    q_rest = axis_angle([0, 1, 0], 30.0)
    nodes = [node(0, matrix=np.diag([2.0, 2.0, 2.0, 1.0])),
             node(1, 0, t=(1, 2, 3), r=q_rest, s=(2, 2, 2)),
             node(2, 1, t=(0, 1, 0))]
    nodes[0].scale = np.array([2.0, 2.0, 2.0])
    q_end = axis_angle([1, 0, 0], 90.0)
    anim = Animation(0, "a", [
        Channel(1, "rotation", "LINEAR", np.array([0.0, 1.0]), np.array([[0, 0, 0, 1.0], q_end])),
        Channel(2, "translation", "STEP", np.array([0.0, 0.5]), np.array([[0, 5, 0], [0, 7, 0.0]])),
        Channel(0, "translation", "LINEAR", np.array([0.0, 1.0]), np.array([[9, 9, 9], [9, 9, 9.0]])),
        Channel(2, "weights", "LINEAR", np.array([0.0, 1.0]), np.array([[0.0, 1.0], [1.0, 0.0]])),
    ])
    asset = Asset("x", "", nodes, [], [], [anim], [0])
    times = np.array([0.0, 0.5, 1.0])
    T, R, S, W = sample_local_trs(asset, anim, times)
    assert T.shape == (3, 3, 3) and R.shape == (3, 3, 4) and S.shape == (3, 3, 3)
    np.testing.assert_allclose(T[:, 0], 0.0)                 # matrix node: its channel is ignored
    np.testing.assert_allclose(T[:, 1], [[1, 2, 3]] * 3)      # rest translation kept
    np.testing.assert_allclose(S[:, 1], [[2, 2, 2]] * 3)
    same_rotation(R[:, 1], [[0, 0, 0, 1.0], axis_angle([1, 0, 0], 45.0), q_end])
    same_rotation(R[:, 2], np.tile([0, 0, 0, 1.0], (3, 1)))
    np.testing.assert_allclose(T[:, 2], [[0, 5, 0], [0, 7, 0], [0, 7, 0]])
    assert set(W) == {2}
    np.testing.assert_allclose(W[2], [[0, 1], [0.5, 0.5], [1, 0]])
    # no animation: rest everywhere
    T0, R0, S0, W0 = sample_local_trs(asset, None, times)
    np.testing.assert_allclose(T0[:, 1], [[1, 2, 3]] * 3)
    same_rotation(R0[:, 1], np.tile(q_rest, (3, 1)))
    assert W0 == {}


def test_frame_times_include_both_ends():
    np.testing.assert_allclose(frame_times(0.0, 1.0, 3), [0, 1 / 3, 2 / 3, 1])
    np.testing.assert_allclose(frame_times(0.0, 0.5, 3), [0, 1 / 3])   # floor(1.5) = 1
    t = frame_times(0.0, 2.0, 30)
    assert t.size == 61 and t[-1] == 2.0
    t = frame_times(0.0, 0.29, 100)       # 0.29 * 100 = 28.999999999999996 in floats
    assert t.size == 30 and t[-1] == 0.29
    t = frame_times(0.5, 1.7, 10)
    assert t.size == 13 and t[0] == 0.5 and t[-1] == 1.7
    np.testing.assert_array_equal(frame_times(0.25, 0.25, 30), [0.25])


@pytest.mark.parametrize("frames, fps", [(125, 30), (251, 30), (7, 24), (1001, 60), (29, 100)])
def test_an_end_stored_as_float32_is_the_last_frame(frames, fps):
    # glTF key times are float32: an animation of `frames` frames ends at float32(frames / fps),
    # which may round below the frame's time; that frame is the clip's end (SPEC §3), not dropped
    end = float(np.float32(frames / fps))
    t = frame_times(0.0, end, fps)
    assert t.size == frames + 1 and t[-1] == end
    np.testing.assert_allclose(np.diff(t), 1 / fps, atol=2 ** -22 * end)  # the last step: within float32 rounding
    # a real half frame short is still short
    assert frame_times(0.0, (frames - 0.5) / fps, fps).size == frames


def test_frame_times_bad_values_are_option_errors():
    with pytest.raises(OptionError, match="fps"):
        frame_times(0, 1, 0)
    with pytest.raises(OptionError):
        frame_times(2, 1, 30)
