"""Procedural and JSON clips, checked by what they do to a hand-built two-bone arm."""

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dwskin.animation import frame_times, sample_local_trs
from dwskin.asset import Animation, Asset, Channel, Node
from dwskin.clips import (CLIP_NAMES, Clip, bend_axis, euler_xyz_to_quat, parse_clip,
                          procedural_bend_angles, procedural_clip, procedural_schedule,
                          procedural_twist_angles, resolve_clip)
from dwskin.errors import OptionError
from dwskin.poses import pose

H = math.sqrt(0.5)
REST_FORE = Rotation.from_euler("xyz", [10, 20, -30], degrees=True).as_quat()


def node(i, name, parent=-1, t=(0, 0, 0), r=(0, 0, 0, 1), children=()):
    return Node(i, name, parent, list(children), np.array(t, float), np.array(r, float),
                np.ones(3), np.eye(4))


def arm(hand_at=(0, 1, 0)):
    """upper (0) -> fore (1, at y=1, rest rotation REST_FORE) -> hand (2, at ``hand_at``)."""
    nodes = [node(0, "upper", children=[1]), node(1, "fore", 0, (0, 1, 0), REST_FORE, [2]),
             node(2, "hand", 1, hand_at)]
    anims = [Animation(0, "Walk", [Channel(0, "translation", "LINEAR", np.array([0.5, 1.5]),
                                           np.zeros((2, 3)))]),
             Animation(1, "anim:1", [])]
    return Asset("arm.glb", "", nodes, [], [], anims, [0])


def delta_matrices(asset, clip, times, joint=1):
    """(f, 3, 3) rotation of the joint relative to its rest rotation, ``R_rest⁻¹ R(t)``, via scipy."""
    _, R, _, _ = sample_local_trs(asset, clip, times)
    rest = Rotation.from_quat(asset.nodes[joint].rotation)
    return (rest.inv() * Rotation.from_quat(R[:, joint])).as_matrix()


def signed_angle(p, q, axis):
    """Degrees from p to q about unit axis (both ⊥ axis), unwrapped over frames."""
    return np.degrees(np.unwrap(np.arctan2(np.cross(p, q) @ axis, q @ p)))


def perpendicular(a):
    p = np.cross(a, [0.3, -0.2, 0.9])
    return p / np.linalg.norm(p)


def test_clip_names():
    assert CLIP_NAMES == ("twist90", "twist150", "twist180", "bend45", "bend90", "bend135",
                          "bend90-twist180")


def test_bend_axis_is_the_most_perpendicular_of_x_and_z():
    np.testing.assert_allclose(bend_axis([0, 1, 0]), [1, 0, 0])   # tie -> X
    np.testing.assert_allclose(bend_axis([1, 0, 0]), [0, 0, 1])
    np.testing.assert_allclose(bend_axis([0, 0, -1]), [1, 0, 0])
    a = np.array([0.6, 0.8, 0.0])
    np.testing.assert_allclose(bend_axis(a), [0, 0, 1])
    a = np.array([0.6, 0.0, 0.8])
    b = bend_axis(a)                                              # X made perpendicular
    np.testing.assert_allclose(b, [0.8, 0, -0.6], atol=1e-12)


def test_twist180_has_segments_under_180_and_ends_at_a_half_turn():
    a = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    asset = arm(hand_at=tuple(a * 0.8))
    clip = procedural_clip("twist180", asset, [1], {1: a}, duration=2.0, keys=2)
    assert isinstance(clip, Clip) and clip.start == 0.0 and clip.end == 2.0
    assert clip.channels[0].times.size == 3                       # raised from 2 keys
    times = frame_times(0.0, 2.0, 30)
    M = delta_matrices(asset, clip, times)
    np.testing.assert_allclose(M @ a, np.tile(a, (times.size, 1)), atol=1e-12)   # the axis stays
    p = perpendicular(a)
    np.testing.assert_allclose(M[-1] @ p, -p, atol=1e-12)                       # a half turn
    np.testing.assert_allclose(M[times.size // 2] @ p, np.cross(a, p), atol=1e-12)  # 90° mid-way
    np.testing.assert_allclose(signed_angle(p, M @ p, a), 90.0 * times, atol=1e-9)
    np.testing.assert_allclose(procedural_twist_angles(clip, times), 90.0 * times, atol=1e-12)
    np.testing.assert_allclose(procedural_bend_angles(clip, times), 0.0)
    # the hand joint sits on the bone axis: twisting never moves it
    world = pose(asset, clip, times).world
    np.testing.assert_allclose(world[:, 2, :3, 3], np.tile(world[0, 2, :3, 3], (times.size, 1)), atol=1e-12)


@pytest.mark.parametrize("name,deg", [("twist90", 90), ("twist150", 150)])
def test_twist_clips_reach_their_angle(name, deg):
    a = np.array([0.0, 1.0, 0.0])
    asset = arm()
    clip = procedural_clip(name, asset, [1], {1: a}, duration=1.0, keys=2)
    M = delta_matrices(asset, clip, np.array([1.0]))[0]
    r = math.radians(deg)
    # about +Y: x -> (cos, 0, -sin)
    np.testing.assert_allclose(M @ [1, 0, 0], [math.cos(r), 0, -math.sin(r)], atol=1e-12)


@pytest.mark.parametrize("name,deg", [("bend45", 45), ("bend90", 90), ("bend135", 135)])
def test_bend_clips_turn_a_y_bone_about_x(name, deg):
    asset = arm()
    clip = procedural_clip(name, asset, [1], {1: np.array([0, 1.0, 0])}, duration=1.0)
    times = np.linspace(0, 1, 9)
    M = delta_matrices(asset, clip, times)
    r = np.radians(deg * times)
    np.testing.assert_allclose(M @ [0, 1, 0], np.stack([0 * r, np.cos(r), np.sin(r)], 1), atol=1e-12)
    np.testing.assert_allclose(M @ [1, 0, 0], np.tile([1.0, 0, 0], (9, 1)), atol=1e-12)
    np.testing.assert_allclose(procedural_bend_angles(clip, times), deg * times, atol=1e-12)


def test_bend90_twist180_keeps_the_bend_while_twisting():
    a = np.array([0.0, 1.0, 0.0])
    asset = arm()
    clip = procedural_clip("bend90-twist180", asset, [1], {1: a}, duration=2.0, keys=5)
    t_keys, phi, theta = procedural_schedule("bend90-twist180", 2.0, 5)
    np.testing.assert_allclose(t_keys, [0, 0.5, 1, 1.5, 2])
    np.testing.assert_allclose(phi, [0, 45, 90, 90, 90])
    np.testing.assert_allclose(theta, [0, 0, 0, 90, 180])
    times = frame_times(0.0, 2.0, 30)
    M = delta_matrices(asset, clip, times)
    first, second = times <= 1.0, times >= 1.0
    bent = np.array([0.0, 0.0, 1.0])              # +Y bent 90° about X
    # first half: a pure bend about X, growing linearly to 90°
    np.testing.assert_allclose(M[first] @ [1, 0, 0], np.tile([1.0, 0, 0], (first.sum(), 1)), atol=1e-12)
    np.testing.assert_allclose(signed_angle(np.array([0, 1.0, 0]), M[first] @ a, np.array([1.0, 0, 0])),
                               90.0 * times[first], atol=1e-9)
    # second half: the bone stays bent while the limb turns 0 -> 180° about the bent bone
    np.testing.assert_allclose(M[second] @ a, np.tile(bent, (second.sum(), 1)), atol=1e-12)
    x_start = M[second][0] @ [1, 0, 0]
    np.testing.assert_allclose(signed_angle(x_start, M[second] @ [1, 0, 0], bent),
                               180.0 * (times[second] - 1.0), atol=1e-9)
    np.testing.assert_allclose(M[-1] @ [1, 0, 0], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(procedural_twist_angles(clip, times),
                               np.clip(180.0 * (times - 1.0), 0, None), atol=1e-12)


def test_procedural_clip_option_errors():
    asset = arm()
    axes = {1: np.array([0, 1.0, 0])}
    with pytest.raises(OptionError, match="keys"):
        procedural_clip("twist90", asset, [1], axes, keys=1)
    with pytest.raises(OptionError, match="duration"):
        procedural_clip("twist90", asset, [1], axes, duration=0.0)
    with pytest.raises(OptionError, match="--joint"):
        procedural_clip("twist90", asset, [], axes)
    with pytest.raises(OptionError, match="twist180"):
        procedural_clip("twist360", asset, [1], axes)


def test_euler_xyz_matches_scipy_and_hand_values():
    rng = np.random.default_rng(3)
    e = rng.uniform(-180, 180, size=(20, 3))
    q = euler_xyz_to_quat(e)
    ref = Rotation.from_euler("xyz", e, degrees=True).as_quat()
    np.testing.assert_allclose(np.abs(np.sum(q * ref, axis=1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(euler_xyz_to_quat([0, 0, 90]), [0, 0, H, H], atol=1e-12)
    m = Rotation.from_quat(euler_xyz_to_quat([90, 90, 0])).as_matrix()
    np.testing.assert_allclose(m @ [1, 0, 0], [0, 0, -1], atol=1e-12)   # Rx leaves x, Ry: x -> -z
    np.testing.assert_allclose(m @ [0, 1, 0], [1, 0, 0], atol=1e-12)    # Rx: y -> z, Ry: z -> x


def test_json_clip_euler_equals_quaternion_clip():
    asset = arm()
    e = [30.0, -45.0, 60.0]
    q = Rotation.from_euler("xyz", e, degrees=True).as_quat()
    by_euler = parse_clip({"joints": {"fore": [{"time": 1.0, "euler": e},
                                               {"time": 0.0, "euler": [0, 0, 0]}]}}, asset)
    by_quat = parse_clip({"joints": {"1": [{"time": 0, "rotation": [0, 0, 0, 2]},
                                           {"time": 1, "rotation": list(q)}]}}, asset)
    times = np.linspace(-0.5, 1.5, 11)
    _, r1, _, _ = sample_local_trs(asset, by_euler, times)
    _, r2, _, _ = sample_local_trs(asset, by_quat, times)
    np.testing.assert_allclose(np.abs(np.sum(r1[:, 1] * r2[:, 1], axis=1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(r2[-1, 1] @ q), 1.0, atol=1e-12)
    assert by_euler.channels[0].node == 1 and by_euler.channels[0].times.tolist() == [0.0, 1.0]


def test_json_clip_translation_scale_duration_and_relative():
    asset = arm()
    clip = parse_clip({"duration": 3.0, "interpolation": "STEP", "relative": True,
                       "joints": {"fore": [{"time": 0.5, "translation": [1, 0, 0], "scale": [2, 2, 2],
                                            "euler": [0, 90, 0]}]}}, asset)
    assert (clip.start, clip.end) == (0.0, 3.0)
    T, R, S, _ = sample_local_trs(asset, clip, np.array([1.0]))
    np.testing.assert_allclose(T[0, 1], [1, 1, 0])            # added to the rest (0, 1, 0)
    np.testing.assert_allclose(S[0, 1], [2, 2, 2])
    expect = (Rotation.from_quat(REST_FORE) * Rotation.from_euler("y", 90, degrees=True)).as_quat()
    np.testing.assert_allclose(abs(R[0, 1] @ expect), 1.0, atol=1e-12)


@pytest.mark.parametrize("doc,match", [
    ({}, "joints"),
    ({"joints": {"elbow": [{"time": 0, "euler": [0, 0, 0]}]}}, "elbow"),
    ({"joints": {"fore": [{"euler": [0, 0, 0]}]}}, "time"),
    ({"joints": {"fore": [{"time": 0, "euler": [0, 0]}]}}, "3 numbers"),
    ({"joints": {"fore": [{"time": 0, "rotation": [0, 0, 0, 0]}]}}, "zero"),
    ({"joints": {"fore": [{"time": 0, "euler": [0, 0, 0], "rotation": [0, 0, 0, 1]}]}}, "both"),
    ({"joints": {"fore": [{"time": 0}]}}, "gives no"),
    ({"duration": -1, "joints": {"fore": [{"time": 0, "euler": [0, 0, 0]}]}}, "duration"),
])
def test_json_clip_errors(doc, match):
    with pytest.raises(OptionError, match=match):
        parse_clip(doc, arm(), path="c.json")


def test_resolve_clip_by_name_index_file_and_unknown(tmp_path):
    asset = arm()
    axes = {1: np.array([0, 1.0, 0])}
    clip = resolve_clip(asset, "twist180", [1], axes, 2.0, 5)
    assert isinstance(clip, Clip) and clip.name == "twist180"
    assert resolve_clip(asset, "Walk", [1], axes) is asset.animations[0]
    assert resolve_clip(asset, "anim:0", [1], axes) is asset.animations[0]
    assert resolve_clip(asset, "anim:1", [1], axes) is asset.animations[1]
    path = tmp_path / "wave.json"
    path.write_text(json.dumps({"joints": {"fore": [{"time": 0, "euler": [0, 0, 0]},
                                                    {"time": 2, "euler": [0, 0, 45]}]}}))
    clip = resolve_clip(asset, str(path), [1], axes)
    assert clip.source == "file" and (clip.start, clip.end) == (0.0, 2.0)
    with pytest.raises(OptionError, match="2 animation"):
        resolve_clip(asset, "anim:7", [1], axes)
    with pytest.raises(OptionError) as err:
        resolve_clip(asset, "jump", [1], axes)
    line = err.value.line()
    assert "jump" in line and "twist180" in line and "Walk" in line and "anim:0" in line
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(OptionError, match="not valid JSON"):
        resolve_clip(asset, str(bad), [1], axes)
    with pytest.raises(OptionError, match="cannot read"):
        resolve_clip(asset, str(tmp_path / "missing.json"), [1], axes)


def test_angles_are_none_for_non_procedural_clips():
    asset = arm()
    assert procedural_twist_angles(asset.animations[0], np.array([0.0])) is None
    assert procedural_bend_angles(asset.animations[0], np.array([0.0])) is None
