"""Clips to bake: procedural twist/bend clips on twist joints, asset animations, JSON clip files.

Every clip is an ``Animation`` (rotation/translation/scale channels on nodes), so the
sampler of ``dwskin.animation`` plays all of them the same way (SPEC §1.5, §3 Clips).

Procedural clips (the paper's figures 5–8), per twist joint j with rest rotation r_j and
unit bone axis a_j (in j's LOCAL frame, the frame its children's translations live in):

- ``twistA``: local rotation ``r_j · q(a_j, θ)``, θ from 0 to A degrees;
- ``bendA``: ``r_j · q(b_j, φ)``, φ from 0 to A degrees, about the bend axis b_j: of the
  local X and Z axes the one most perpendicular to a_j (X on a tie, e.g. a +Y bone),
  made exactly perpendicular to a_j (Gram–Schmidt);
- ``bend90-twist180``: the first half of the time bends φ 0→90° (θ = 0), the second half
  keeps φ = 90° and twists θ 0→180°: ``r_j · q(b_j, φ) · q(a_j, θ)``, so the twist turns
  the bent bone about its own axis.

The clips and their angles are the table :data:`dwskin.params.CLIPS` (name -> bend°, twist°),
read by the CLI's ``--clip`` too: a new procedural clip is one entry there.

Keys are LINEAR rotation channels at evenly spaced times. Slerp takes the shorter arc, so
a segment of 180° or more would turn the wrong way (or be undefined): each phase gets at
least ``ceil(A / 90) + 1`` keys, so every segment is at most 90°. Because consecutive keys
differ by a rotation about one fixed axis, slerp between them is exact: θ and φ are
piecewise-linear in time through the keys, and ``procedural_twist_angles`` /
``procedural_bend_angles`` give them per frame (degrees) from the keys alone.
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field

import numpy as np

from dwskin.asset import Animation, Asset, Channel
from dwskin.errors import InputError, OptionError
from dwskin.external import read_regular
from dwskin.limits import check_limit
from dwskin.params import CLIP_DEFAULTS, CLIP_NAMES, CLIPS, MAX_SEGMENT_DEG, check_keys, check_positive
from dwskin.transforms import quat_from_axis_angle, quat_multiply, quat_normalize

_INTERPOLATIONS = ("LINEAR", "STEP")


@dataclass
class Clip(Animation):
    """An Animation built in memory (``index`` -1 unless it is an asset animation).

    source : str                     "procedural" or "file"
    span : (start, end) or None      the clip's time range when it is not first..last key
                                     (a JSON clip with "duration" plays 0..duration)
    key_times : (k,) float64 or None     procedural: key times, seconds
    twist_deg : (k,) float64 or None     procedural: twist angle θ at each key, degrees
    bend_deg : (k,) float64 or None      procedural: bend angle φ at each key, degrees
    axes : dict[int, (3,)]           procedural: unit twist (bone) axis per joint that the
                                     rotations turn about (local frame, after the scale)
    bend_axes : dict[int, (3,)]      procedural: unit bend axis per joint (local frame)
    """

    source: str = "file"
    span: tuple[float, float] | None = None
    key_times: np.ndarray | None = None
    twist_deg: np.ndarray | None = None
    bend_deg: np.ndarray | None = None
    axes: dict[int, np.ndarray] = field(default_factory=dict)
    bend_axes: dict[int, np.ndarray] = field(default_factory=dict)

    @property
    def start(self) -> float:
        return float(self.span[0]) if self.span is not None else Animation.start.fget(self)

    @property
    def end(self) -> float:
        return float(self.span[1]) if self.span is not None else Animation.end.fget(self)


def bend_axis(axis: np.ndarray) -> np.ndarray:
    """(3,) unit bend axis for a bone along unit ``axis`` (3,) in the joint's local frame.

    Of local X and Z, the one with the smaller |dot| with the bone axis (X on a tie),
    minus its component along the bone, normalized. Its norm before normalizing is at
    least 1/√2, so the choice is always well defined.
    """
    a = _unit(axis)
    x, z = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
    e = z if abs(a[2]) < abs(a[0]) - 1e-12 else x
    e = e - np.dot(e, a) * a
    return e / np.linalg.norm(e)


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(3)
    n = np.linalg.norm(v)
    if not (np.isfinite(n) and n > 1e-12):
        raise ValueError(f"bone axis {v} has no direction")
    return v / n


def _phase_keys(angle: float, keys: int) -> int:
    """Keys of one phase turning by ``angle`` degrees: at least ``ceil(angle/90) + 1``."""
    return max(int(keys), int(math.ceil(angle / MAX_SEGMENT_DEG - 1e-9)) + 1, 2)


def procedural_key_count(name: str, keys: int) -> int:
    """Keys per channel :func:`procedural_schedule` makes for ``keys``, counted without making them."""
    bend, twist = CLIPS[name]
    keys = int(keys)
    if bend and twist:
        n_twist = max(_phase_keys(twist, 2), (keys + 2) // 2)
        return max(_phase_keys(bend, 2), keys + 1 - n_twist) + n_twist - 1
    return _phase_keys(max(bend, twist), keys)


def procedural_schedule(name: str, duration: float, keys: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Key times (k,) s, bend φ (k,) degrees and twist θ (k,) degrees of a procedural clip.

    Single-motion clips: ``k = max(keys, ceil(A/90) + 1)`` evenly spaced keys over
    ``[0, duration]``. ``bend90-twist180``: the keys are split between the halves (the
    twist half gets ``max(ceil((keys+1)/2), 3)``, the bend half the rest, at least 2; they
    share the middle key), so ``keys = 5`` gives φ = 0, 45, 90, 90, 90 and θ = 0, 0, 0, 90, 180.
    """
    bend, twist = CLIPS[name]
    if bend and twist:
        n_twist = max(_phase_keys(twist, 2), (int(keys) + 2) // 2)
        n_bend = max(_phase_keys(bend, 2), int(keys) + 1 - n_twist)
        half = 0.5 * duration
        t = np.concatenate([np.linspace(0.0, half, n_bend), np.linspace(half, duration, n_twist)[1:]])
        phi = np.concatenate([np.linspace(0.0, bend, n_bend), np.full(n_twist - 1, bend)])
        theta = np.concatenate([np.zeros(n_bend), np.linspace(0.0, twist, n_twist)[1:]])
        return t, phi, theta
    k = _phase_keys(max(bend, twist), keys)
    t = np.linspace(0.0, duration, k)
    return t, np.linspace(0.0, bend, k), np.linspace(0.0, twist, k)


def procedural_clip(
    name: str,
    asset: Asset,
    joints: list[int],
    axes: dict[int, np.ndarray],
    duration: float = CLIP_DEFAULTS["duration"],
    keys: int = CLIP_DEFAULTS["keys"],
) -> Clip:
    """A procedural clip (one of ``CLIP_NAMES``) on the given twist joints.

    Parameters
    ----------
    name : str               one of CLIP_NAMES
    asset : Asset
    joints : list[int]       node indices of the twist joints it moves
    axes : dict[int, (3,)]   bone axis of each joint in its local frame, the direction
                             of its child's translation (``twist.bone_axis``); the
                             rotation axis is ``normalize(S · a)`` with S the joint's
                             rest scale (the same axis unless the scale is non-uniform)
    duration : float         seconds, > 0
    keys : int               keyframes, >= 2 (raised so no segment exceeds 90°)

    Returns
    -------
    Clip
        One LINEAR rotation channel per joint with values ``r_j · q(b_j, φ_k) · q(a_j, θ_k)``
        (see the module docstring); ``index`` -1, ``name`` the clip name.
    """
    if name not in CLIPS:
        raise OptionError(f"unknown procedural clip {name!r}", hint="choose one of " + ", ".join(CLIP_NAMES))
    check_positive(duration, "--duration")
    check_keys(keys)
    if not joints:
        raise OptionError(f"clip {name} needs at least one twist joint",
                          hint="name one with --joint")
    check_limit("keys", procedural_key_count(name, keys) * len(joints),
                f"clip {name} (--keys {keys} on {len(joints)} joint(s))", path=asset.path, hint="lower --keys")
    t, phi, theta = procedural_schedule(name, float(duration), int(keys))
    channels, bone_axes, bend_axes = [], {}, {}
    for j in joints:
        j = int(j)
        if not 0 <= j < len(asset.nodes):
            raise OptionError(f"joint node {j} does not exist (the asset has {len(asset.nodes)} nodes)")
        node = asset.nodes[j]
        if node.has_matrix:
            raise OptionError(f"joint {node.name!r} is given by a matrix, which glTF does not animate",
                              path=asset.path, hint="give that joint translation/rotation/scale instead")
        if j not in axes:
            raise ValueError(f"no bone axis given for joint {j}")
        # The delta rotation acts after the joint's scale (T·R·Δ·S), where the child sits
        # at S·t_child: turning about S·a keeps the bone on its axis under any scale.
        scaled = np.asarray(node.scale, dtype=np.float64) * _unit(axes[j])
        # a zero-scale joint (legal glTF: it hides what it carries) turns about its own axis
        a = _unit(scaled if np.linalg.norm(scaled) > 1e-12 else axes[j])
        b = bend_axis(a)
        q_bend = quat_from_axis_angle(np.broadcast_to(b, (t.size, 3)), np.radians(phi))
        q_twist = quat_from_axis_angle(np.broadcast_to(a, (t.size, 3)), np.radians(theta))
        rest = quat_normalize(node.rotation)
        values = quat_multiply(rest[None], quat_multiply(q_bend, q_twist))
        channels.append(Channel(j, "rotation", "LINEAR", t.copy(), values))
        bone_axes[j], bend_axes[j] = a, b
    return Clip(-1, name, channels, source="procedural", key_times=t, twist_deg=theta,
                bend_deg=phi, axes=bone_axes, bend_axes=bend_axes)


def procedural_twist_angles(clip: Animation, times: np.ndarray) -> np.ndarray | None:
    """(f,) float64 target twist angle θ in degrees at ``times`` (f,) s, or None.

    None for anything but a procedural Clip. Linear through the keys and clamped outside
    them, which is exactly what LINEAR slerp plays (consecutive keys differ by a
    rotation of at most 90° about the one bone axis).
    """
    if not isinstance(clip, Clip) or clip.source != "procedural":
        return None
    return np.interp(np.asarray(times, dtype=np.float64), clip.key_times, clip.twist_deg)


def procedural_bend_angles(clip: Animation, times: np.ndarray) -> np.ndarray | None:
    """(f,) float64 target bend angle φ in degrees at ``times`` (f,) s, or None (as above)."""
    if not isinstance(clip, Clip) or clip.source != "procedural":
        return None
    return np.interp(np.asarray(times, dtype=np.float64), clip.key_times, clip.bend_deg)


def euler_xyz_to_quat(degrees: np.ndarray) -> np.ndarray:
    """(..., 4) quaternion of Euler angles (..., 3) in degrees, XYZ order.

    Rotate about X, then Y, then Z, each about the fixed axes of the parent frame
    (extrinsic): ``R = Rz · Ry · Rx``, ``q = qz * qy * qx``. This is Blender's "XYZ"
    Euler mode and ``scipy.spatial.transform.Rotation.from_euler("xyz", ..., degrees=True)``.
    """
    rad = np.radians(np.asarray(degrees, dtype=np.float64))
    eye = np.eye(3)
    qx, qy, qz = (quat_from_axis_angle(np.broadcast_to(eye[i], rad.shape), rad[..., i]) for i in range(3))
    return quat_multiply(qz, quat_multiply(qy, qx))


def _number_list(value, size: int, what: str, path: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (size,) or not np.all(np.isfinite(arr)):
        raise OptionError(f"{what} must be a list of {size} numbers, got {value!r}", path=path)
    return arr


def _find_node(asset: Asset, key: str, path: str, by_name: dict[str, int] | None = None) -> int:
    """The node a clip's joint key names: a node name (the first node of that name), else an index.
    ``by_name`` (:func:`_node_names`) when several keys are looked up."""
    by_name = _node_names(asset) if by_name is None else by_name
    if key in by_name:
        return by_name[key]
    if re.fullmatch(r"\d+", key.strip()) and int(key) < len(asset.nodes):
        return int(key)
    names = ", ".join(n.name for n in asset.nodes[:12]) + (", ..." if len(asset.nodes) > 12 else "")
    raise OptionError(f"clip names joint {key!r}, which is no node of the asset", path=path,
                      hint=f"use a node name or index: {names}")


_KEY_FIELDS = frozenset({"time", "rotation", "euler", "translation", "scale"})


def _collect_keys(key, frames: list, path: str) -> dict[str, tuple[list, list, list]]:
    """Per channel path, the keys' (times, raw values, key index) of one clip joint, checked field
    by field; ``euler`` keys join ``rotation`` (their raw value is tagged to be converted)."""
    per_path: dict[str, tuple[list, list, list]] = {}
    for i, frame in enumerate(frames):
        if not isinstance(frame, dict):
            raise OptionError(f"clip joint {key!r} key {i} must be an object", path=path)
        t = frame.get("time")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            raise OptionError(f'clip joint {key!r} key {i} needs a "time" in seconds', path=path)
        if "rotation" in frame and "euler" in frame:
            raise OptionError(f'clip joint {key!r} key {i} gives both "rotation" and "euler"', path=path)
        if not frame.keys() <= _KEY_FIELDS:
            unknown = ", ".join(sorted(set(frame) - _KEY_FIELDS))
            raise OptionError(f"clip joint {key!r} key {i} has unknown field(s) {unknown}", path=path)
        for field_name in ("rotation", "euler", "translation", "scale"):
            if field_name in frame:
                entry = per_path.setdefault("rotation" if field_name == "euler" else field_name, ([], [], []))
                entry[0].append(float(t))
                entry[1].append((field_name, frame[field_name]))
                entry[2].append(i)
    return per_path


def _key_values(key, p: str, raw: list, rows: list, path: str) -> np.ndarray:
    """(k, 4) unit quaternions or (k, 3) vectors of one channel's raw key values, converted in bulk
    (a per-key numpy call made a 10^6-key clip take minutes); the first bad key is named."""
    kinds = [kind for kind, _ in raw]
    values = [value for _, value in raw]
    out = np.empty((len(values), 4 if p == "rotation" else 3))
    for kind, size in ((("rotation", 4), ("euler", 3)) if p == "rotation" else ((p, 3),)):
        sel = [n for n, k in enumerate(kinds) if k == kind]
        if not sel:
            continue
        try:
            arr = np.asarray([values[n] for n in sel], dtype=np.float64)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape != (len(sel), size) or not np.all(np.isfinite(arr)):
            for n in sel:  # the first bad key, in the message it always had
                _number_list(values[n], size, f"clip joint {key!r} key {rows[n]} {kind}", path)
            raise OptionError(f"clip joint {key!r} {kind} values must be lists of {size} numbers", path=path)
        if kind == "rotation":
            norm = np.linalg.norm(arr, axis=1)
            if np.any(norm < 1e-12):
                n = sel[int(np.flatnonzero(norm < 1e-12)[0])]
                raise OptionError(f"clip joint {key!r} key {rows[n]} rotation is the zero quaternion", path=path)
            arr = arr / norm[:, None]
        elif kind == "euler":
            arr = euler_xyz_to_quat(arr)
        out[list(sel)] = arr
    return out


def _node_names(asset: Asset) -> dict[str, int]:
    """Node name -> the first node of that name (one pass, so a clip of many joints is not
    a pass over every node per joint)."""
    out: dict[str, int] = {}
    for node in reversed(asset.nodes):
        out[node.name] = node.index
    return out


def parse_clip(data, asset: Asset, path: str = "clip") -> Clip:
    """A Clip from a parsed JSON clip document (``path`` is only used in messages).

    Format::

        {"duration": 2.0,                 # optional: the clip plays 0..duration
         "interpolation": "LINEAR",       # optional: LINEAR (default) or STEP
         "relative": false,               # optional: true = on top of the rest pose
         "joints": {"forearm_L": [        # node name, or node index as a string
             {"time": 0.0, "euler": [0, 0, 0]},
             {"time": 1.0, "rotation": [0, 0.7071068, 0, 0.7071068],
              "translation": [0, 1, 0], "scale": [1, 1, 1]}]}}

    Per key: ``time`` in seconds and any of ``rotation`` (quaternion x, y, z, w; normalized
    here), ``euler`` (degrees, XYZ order, see ``euler_xyz_to_quat``; not with ``rotation``),
    ``translation``, ``scale``. Each joint gets one channel per path that any of its keys
    gives, from the keys that give it, sorted by time. Values are the joint's local TRS,
    like a glTF channel; with ``"relative": true`` a rotation q means ``rest · q``, a
    translation is added to the rest translation and a scale multiplies the rest scale.
    """
    if not isinstance(data, dict) or not isinstance(data.get("joints"), dict) or not data["joints"]:
        raise OptionError('clip file needs a "joints" object with at least one joint', path=path)
    interp = data.get("interpolation", "LINEAR")
    if interp not in _INTERPOLATIONS:
        raise OptionError(f"clip interpolation must be LINEAR or STEP, got {interp!r}", path=path)
    relative = data.get("relative", False)
    if not isinstance(relative, bool):
        raise OptionError('clip "relative" must be true or false', path=path)
    span = None
    if "duration" in data:
        d = data["duration"]
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or d <= 0:
            raise OptionError(f"clip duration must be a positive number of seconds, got {d!r}", path=path)
        span = (0.0, float(d))
    # a cheap bound first (every key gives at least one keyframe), so a huge file is refused
    # before any per-key work; the exact count once the keys are collected
    check_limit("keys", sum(len(v) for v in data["joints"].values() if isinstance(v, list)),
                "the clip's keys", path=path)
    collected = []
    by_name = _node_names(asset)
    for key, frames in data["joints"].items():
        j = _find_node(asset, str(key), path, by_name)
        node = asset.nodes[j]
        if node.has_matrix:
            raise OptionError(f"clip animates {node.name!r}, which is given by a matrix and cannot be animated", path=path)
        if not isinstance(frames, list) or not frames:
            raise OptionError(f"clip joint {key!r} needs a list of keys", path=path)
        per_path = _collect_keys(key, frames, path)
        if not per_path:
            raise OptionError(f"clip joint {key!r} gives no rotation, euler, translation or scale", path=path)
        collected.append((key, node, per_path))
    check_limit("keys", sum(len(t) for _, _, per_path in collected for t, _, _ in per_path.values()),
                "the clip's keyframes, all channels together,", path=path)
    channels = []
    for key, node, per_path in collected:
        j = node.index
        for p, (times, values, rows) in per_path.items():
            values = _key_values(key, p, values, rows, path)
            # stable: keys with equal times keep the file's order, as a list sort by time did
            order = np.argsort(np.asarray(times, dtype=np.float64), kind="stable")
            times, values = np.asarray(times, dtype=np.float64)[order], values[order]
            if relative:
                if p == "rotation":
                    values = quat_multiply(quat_normalize(node.rotation)[None], values)
                elif p == "translation":
                    values = values + node.translation
                else:
                    values = values * node.scale
            channels.append(Channel(j, p, interp, times, values))
    name = os.path.basename(path)
    return Clip(-1, name, channels, source="file", span=span)


#: the largest clip file read (a million keys of JSON is ~100 MB)
CLIP_FILE_BYTES = 256 << 20


#: the last clip document :func:`clip_extent` read, for :func:`load_clip_file` to take instead of
#: reading and decoding the file again (seconds for a clip of 10^6 keys): (path, mtime, size), data
_READ_AHEAD: dict = {}


def forget_read_ahead() -> None:
    """Drop the clip document :func:`clip_extent` kept (the work was refused: it will not be parsed)."""
    _READ_AHEAD.clear()


def _file_key(path: str) -> tuple:
    st = os.stat(path)
    return os.path.realpath(path), st.st_mtime_ns, st.st_size


def _read_clip_document(path: str):
    """The parsed JSON of a clip file (OptionError if it cannot be read or is not JSON)."""
    try:
        # why: a regular file of bounded size only (a FIFO or /dev/zero named as a clip would hang)
        return json.loads(read_regular(path, None, path, "it", most=CLIP_FILE_BYTES).decode("utf-8"))
    except InputError as exc:
        raise OptionError(f"cannot read clip file: {exc.message}", path=path, hint=exc.hint) from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise OptionError(f"clip file is not valid JSON: {exc}", path=path) from exc


def load_clip_file(path: str, asset: Asset) -> Clip:
    """Read and parse a JSON clip file (see ``parse_clip``)."""
    ahead = _READ_AHEAD.pop("clip", None)
    try:
        same = ahead is not None and ahead[0] == _file_key(path)
    except OSError:
        same = False
    # the same file, unchanged since clip_extent read it, is not read and decoded again
    data = ahead[1] if same else _read_clip_document(path)
    return parse_clip(data, asset, path=path)


def resolve_clip(
    asset: Asset,
    spec: str,
    joints: list[int],
    axes: dict[int, np.ndarray],
    duration: float = CLIP_DEFAULTS["duration"],
    keys: int = CLIP_DEFAULTS["keys"],
) -> Animation:
    """The clip that ``--clip spec`` names.

    In order: a procedural clip name (``CLIP_NAMES``, on ``joints`` with ``axes``); an
    asset animation by name; ``anim:INDEX``; a path to a JSON clip file (an existing file
    or a name ending in ``.json``). Anything else is an OptionError listing the clips
    that exist. Asset animations are returned as they are (an ``Animation``).
    """
    spec = str(spec)
    if spec in CLIPS:
        return procedural_clip(spec, asset, joints, axes, duration, keys)
    for anim in asset.animations:
        if anim.name == spec:
            return anim
    m = re.fullmatch(r"anim:(\d+)", spec.strip())
    if m:
        index = int(m.group(1))
        if index < len(asset.animations):
            return asset.animations[index]
        raise OptionError(f"clip {spec} does not exist: the asset has {len(asset.animations)} animation(s)",
                          hint=_available(asset))
    if spec.lower().endswith(".json") or os.path.isfile(spec):
        return load_clip_file(spec, asset)
    raise OptionError(f"unknown clip {spec!r}", hint=_available(asset))


def clip_extent(asset: Asset, spec: str, joints: int, duration: float = CLIP_DEFAULTS["duration"],
                keys: int = CLIP_DEFAULTS["keys"]) -> tuple[float, float, int]:
    """(start s, end s, keyframes of all channels) of the clip ``--clip spec`` names, counted
    without building it (:func:`resolve_clip`'s order; ``joints``: twist joints a procedural clip
    turns), so the work it asks for is checked first. A JSON clip file is read for its times;
    what it holds is checked when it is parsed, and an unreadable one gives (0, 0, 0) here."""
    spec = str(spec)
    if spec in CLIPS:
        check_positive(duration, "--duration")
        check_keys(keys)
        return 0.0, float(duration), procedural_key_count(spec, keys) * max(int(joints), 1)
    m = re.fullmatch(r"anim:(\d+)", spec.strip())
    for anim in asset.animations:
        if anim.name == spec or (m and anim.index == int(m.group(1))):
            count = sum(int(np.asarray(c.times).size) for c in anim.channels)
            return (anim.start, anim.end, count) if anim.channels else (0.0, 0.0, 0)
    if not (spec.lower().endswith(".json") or os.path.isfile(spec)):
        return 0.0, 0.0, 0
    try:
        key = _file_key(spec)
        data = _read_clip_document(spec)
        _READ_AHEAD["clip"] = (key, data)
        lists = [v for v in data["joints"].values() if isinstance(v, list)]
    except (OSError, OptionError, TypeError, KeyError, AttributeError):
        return 0.0, 0.0, 0  # load_clip_file says what is wrong
    times = [k["time"] for v in lists for k in v if isinstance(k, dict) and isinstance(k.get("time"), (int, float))
             and math.isfinite(k["time"])]
    count = sum(("rotation" in k or "euler" in k) + ("translation" in k) + ("scale" in k)
                for v in lists for k in v if isinstance(k, dict))
    d = data.get("duration")
    if isinstance(d, (int, float)) and not isinstance(d, bool) and math.isfinite(d) and d > 0:
        return 0.0, float(d), count
    return (min(times), max(times), count) if times else (0.0, 0.0, count)


def _available(asset: Asset) -> str:
    names = list(CLIP_NAMES)
    for anim in asset.animations:
        names.append(anim.name)
        if anim.name != f"anim:{anim.index}":
            names.append(f"anim:{anim.index}")
    return "clips: " + ", ".join(names) + ", or a .json clip file"
