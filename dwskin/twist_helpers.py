"""Twist helper joints: the fix of ``dw-twist`` as plain LBS weights on extra skin joints.

``dw-twist`` skins the swing pose with the original weights, then turns each vertex by
``τ(v)·θ`` about the twist joint's axis. Plain LBS can come close to that only when every
pair of joints a vertex blends carries (nearly) the same twist. So for each twist joint ``c``
with parent ``p`` and ``N`` fractions ``f_i = i / (N + 1)`` (i = 1..N) two families of helper
joints are added (2N nodes):

* **parent side** ``P_i``: a child of ``p`` with local ``L_bind · T(d_i a) · twist(f_i θ)``,
  ``L_bind = IBM_p · IBM_c⁻¹`` (c's bind-local matrix), ``a`` c's unit bone axis in its local
  frame, ``θ`` c's twist about ``a`` from the bind rotation. Under a pure bend (θ = 0) its
  skinning matrix is ``G_p · IBM_p``: it is ``p``. ``p`` itself is the parent side's f = 0.
* **twist side** ``C_i``: a child of ``c`` with local ``T(d_i a) · twist((f_i − 1) θ)``.
  Under a pure bend it is ``c``; ``c`` itself is the twist side's f = 1.

Both have ``IBM = T(−d_i a) · IBM_c``: a translation along the axis commutes with a turn
about it, so the offset ``d_i`` (where the helper sits on the axis, inside the region) does
not change the skinning matrix. Under a pure twist ``P_i`` and ``C_i`` coincide (both carry
``f_i θ``).

Weights (:func:`transfer_weights`): a region vertex with ``τ ∈ [f_a, f_b]`` (``f_0 = 0``,
``f_{N+1} = 1``) moves its weight on ``p`` to ``P_a``, ``P_b`` and its weight on ``c`` to
``C_a``, ``C_b``, split ``(1 − α, α)`` by τ's place in the bracket (``P_{N+1}`` and ``C_0``
do not exist: that share goes to the bracket's other end). Every two joints it blends then
differ by at most ``θ / (N + 1)`` of twist, so a 0.5 / 0.5 vertex keeps at least
``cos(θ / (2(N + 1)))`` of its radius; bends are unchanged; the weights still sum to 1.

Channels (:func:`helper_key_times`, :func:`helper_rotations`): a helper's rotation is
``base · q(a, e·θ(t))`` with ``e = f_i`` (parent side) or ``f_i − 1`` (twist side) and θ(t)
unwrapped over time. Key times are chosen so glTF LINEAR slerp between them stays within
:data:`KEY_TOLERANCE_DEG` of the exact rotation (STEP channels keep their keys).

Arrays in, arrays out; no file is read or written here (:mod:`dwskin.gltf.rigged` writes them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dwskin.animation import sample_channel
from dwskin.asset import Animation, Channel
from dwskin.transforms import (decompose_matrix, quat_from_axis_angle, quat_multiply, quat_normalize, quat_rotate,
                               relative_rotation, swing_twist, trs_to_matrix, wrap_angle)

#: the largest angle (degrees) by which glTF LINEAR slerp between a helper's written keys may
#: differ from the exact fraction of its twist joint's twist at any time
KEY_TOLERANCE_DEG = 0.01
#: the largest twist change (degrees) between two keys of a helper: slerp takes the shorter arc
MAX_KEY_STEP_DEG = 90.0
#: interior points of a key segment at which the slerp error is measured
_PROBES = np.arange(1, 8) / 8.0
#: the deepest halving of a key segment (2^-24 of it: far below any frame)
_MAX_ROUNDS = 24
#: the scale of L_bind counts as uniform within this share (else helpers hang on an anchor node)
UNIFORM_SCALE = 1e-6


def helper_fractions(count: int) -> np.ndarray:
    """(N,) the helpers' twist fractions ``f_i = i / (N + 1)``, i = 1..N."""
    return np.arange(1, int(count) + 1, dtype=np.float64) / (int(count) + 1)


def twist_keep_ratio(theta_deg: float, count: int) -> float:
    """``cos(θ / (2(N + 1)))``: the radius a 0.5 / 0.5 vertex keeps at least (0.92 at 180°, N = 3)."""
    return float(np.cos(np.radians(theta_deg) / (2.0 * (int(count) + 1))))


@dataclass
class HelperJoint:
    """One helper joint.

    twist_joint : int        node of the twist joint ``c`` it serves
    side : str               ``"parent"`` (a child of ``p``, or of the anchor) or ``"twist"`` (of ``c``)
    index : int              i, 1..N
    fraction : float         f_i
    exponent : float         share of θ in its rotation: f_i (parent side) or f_i − 1 (twist side)
    axis : (3,) float64      c's unit bone axis in c's local frame (= the helper's frame)
    bind_rotation : (4,)     c's bind-local rotation (θ is measured from it)
    translation, base_rotation, scale : (3,), (4,), (3,)   the helper's local TRS without the twist
    offset : (3,) float64    ``d_i a``: where it sits on the axis, c-local; IBM = T(−offset) · IBM_c
    name : str
    node : int               its node index in the written file (−1 until placed)
    """

    twist_joint: int
    side: str
    index: int
    fraction: float
    exponent: float
    axis: np.ndarray
    bind_rotation: np.ndarray
    translation: np.ndarray
    base_rotation: np.ndarray
    scale: np.ndarray
    offset: np.ndarray
    name: str
    node: int = -1

    def rotation(self, theta: np.ndarray) -> np.ndarray:
        """(f, 4) its local rotation for twist angles θ (f,) radians: ``base · q(a, e·θ)``."""
        return helper_rotations(self.base_rotation, self.axis, self.exponent, theta)

    def to_json(self) -> dict:
        return {"node": int(self.node), "name": self.name, "twist_joint": int(self.twist_joint), "side": self.side,
                "index": int(self.index), "fraction": float(self.fraction), "exponent": float(self.exponent),
                "axis": [float(v) for v in self.axis], "bind_rotation": [float(v) for v in self.bind_rotation],
                "base_rotation": [float(v) for v in self.base_rotation]}


def bind_local_trs(bind_local: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(T, R, S) of c's bind-local matrix when it is a clean TRS with uniform scale, else None.

    Uniform: a turn about the axis then commutes with the scale, so ``T · R·q · S`` is
    ``L_bind · q``. Otherwise the parent-side helpers hang under a fixed anchor node whose
    ``matrix`` is ``L_bind``.
    """
    m = np.asarray(bind_local, dtype=np.float64)
    t, r, s = decompose_matrix(m)
    if not (np.all(np.isfinite(s)) and np.all(s > 0)):
        return None
    if np.ptp(s) > UNIFORM_SCALE * np.max(s):
        return None
    back = trs_to_matrix(t, r, s)
    if np.max(np.abs(back - m)) > 1e-9 * max(1.0, float(np.max(np.abs(m)))):
        return None
    return t, quat_normalize(r), s


def plan_helpers(twist_joint: int, name: str, axis_local: np.ndarray, bind_local: np.ndarray, count: int,
                 half_length: float) -> tuple[list[HelperJoint], np.ndarray | None]:
    """The 2N helpers of one twist joint, and the anchor's matrix (4, 4) or None.

    Parameters
    ----------
    twist_joint : int           node of c;  name : str  its name (helpers are named after it)
    axis_local : (3,)           c's bone axis in its local frame (unit)
    bind_local : (4, 4)         ``IBM_p · IBM_c⁻¹``
    count : int                 N >= 1
    half_length : float         half the region's length along the axis in c-local units:
                                helper i sits at ``d_i = (2 f_i − 1) · half_length`` (the
                                region's middle is the joint)

    Parent-side helpers are placed with ``translation = T_b + R_b (S_b ⊙ d a)``, rotation
    ``R_b``, scale ``S_b`` when ``L_bind`` is a uniform TRS (:func:`bind_local_trs`), else with
    ``translation = d a`` under the anchor. Twist-side helpers: ``translation = d a``.
    """
    a = np.asarray(axis_local, dtype=np.float64)
    a = a / np.linalg.norm(a)
    trs = bind_local_trs(bind_local)
    bind_rotation = trs[1] if trs is not None else quat_normalize(decompose_matrix(bind_local)[1])
    identity = np.array([0.0, 0.0, 0.0, 1.0])
    out = []
    for i, f in enumerate(helper_fractions(count), start=1):
        offset = (2.0 * f - 1.0) * float(half_length) * a
        if trs is not None:
            t, r, s = trs
            placed = (t + quat_rotate(r, s * offset), r, s.copy())
        else:
            placed = (offset.copy(), identity.copy(), np.ones(3))
        out.append(HelperJoint(twist_joint, "parent", i, float(f), float(f), a, bind_rotation, *placed, offset,
                               f"{name}_twist{i}_parent"))
        out.append(HelperJoint(twist_joint, "twist", i, float(f), float(f) - 1.0, a, bind_rotation, offset.copy(),
                               identity.copy(), np.ones(3), offset, f"{name}_twist{i}"))
    return out, (None if trs is not None else np.asarray(bind_local, dtype=np.float64))


def helper_inverse_bind(helper: HelperJoint, ibm_c: np.ndarray) -> np.ndarray:
    """(4, 4) ``T(−d a) · IBM_c``: the helper's inverse bind matrix."""
    shift = np.eye(4)
    shift[:3, 3] = -helper.offset
    return shift @ np.asarray(ibm_c, dtype=np.float64)


def helper_rotations(base_rotation: np.ndarray, axis: np.ndarray, exponent: float, theta: np.ndarray) -> np.ndarray:
    """(f, 4) ``base · q(axis, exponent · θ)`` for θ (f,) radians."""
    theta = np.atleast_1d(np.asarray(theta, dtype=np.float64))
    q = quat_from_axis_angle(np.broadcast_to(np.asarray(axis, dtype=np.float64), (theta.size, 3)), exponent * theta)
    return quat_normalize(quat_multiply(np.asarray(base_rotation, dtype=np.float64)[None], q))


def twist_angles(rotations: np.ndarray, bind_rotation: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(f,) c's twist about ``axis`` from its bind rotation, radians in (−π, π] (not unwrapped):
    ``swing_twist(q_bind⁻¹ · q, a)``'s angle, as :func:`dwskin.motion.joint_swing_twist` measures
    a twist joint's twist from its rest."""
    return swing_twist(relative_rotation(np.atleast_2d(np.asarray(rotations, dtype=np.float64)), bind_rotation),
                       axis)[2]


def helper_key_times(channel: Channel, bind_rotation: np.ndarray, axis: np.ndarray,
                     tolerance_deg: float = KEY_TOLERANCE_DEG) -> tuple[np.ndarray, np.ndarray, str]:
    """Key times (k,) s, unwrapped twist θ (k,) radians and interpolation of c's helper channels.

    ``channel`` is c's rotation channel (:func:`dwskin.animation.sample_channel` plays it).
    STEP: the channel's own keys (θ is constant between them). Otherwise LINEAR keys: start at
    the channel's keys and halve every segment where, at any of 7 interior points, the exact
    θ(t) differs from the straight line between its ends by more than ``tolerance_deg`` or the
    segment turns more than :data:`MAX_KEY_STEP_DEG`. A helper's rotation turns about one fixed
    axis, so slerp between two of its keys is that straight line scaled by ``|e| <= 1``: the
    written channel is within the tolerance of the exact fraction at every time.
    """
    times = np.unique(np.asarray(channel.times, dtype=np.float64))

    def theta_at(t):
        return twist_angles(sample_channel(channel, t), bind_rotation, axis)

    if channel.interpolation == "STEP" or times.size < 2:
        return times, np.unwrap(theta_at(times)), "STEP" if channel.interpolation == "STEP" else "LINEAR"
    tol = np.radians(tolerance_deg)
    step = np.radians(MAX_KEY_STEP_DEG)
    theta = np.unwrap(theta_at(times))
    for _ in range(_MAX_ROUNDS):
        t0, t1 = times[:-1], times[1:]
        probe = t0[:, None] + (t1 - t0)[:, None] * _PROBES[None]
        line = theta[:-1, None] + (theta[1:] - theta[:-1])[:, None] * _PROBES[None]
        exact = line + wrap_angle(theta_at(probe.reshape(-1)).reshape(probe.shape) - line)
        bad = (np.max(np.abs(exact - line), axis=1) > tol) | (np.abs(theta[1:] - theta[:-1]) > step)
        bad &= (t1 - t0) > 1e-9
        if not bad.any():
            break
        times = np.union1d(times, 0.5 * (t0[bad] + t1[bad]))
        theta = np.unwrap(theta_at(times))
    return times, theta, "LINEAR"


def helper_channels(helpers: list[HelperJoint], animation: Animation,
                    tolerance_deg: float = KEY_TOLERANCE_DEG) -> list[Channel]:
    """The rotation channels of ``helpers`` (placed: ``node`` >= 0) for ``animation``.

    One channel per helper whose twist joint's rotation the animation drives (the first such
    channel); a helper whose twist joint it does not turn keeps its rest rotation (no channel).
    """
    driving: dict[int, Channel] = {}
    for ch in animation.channels:
        if ch.path == "rotation":
            driving.setdefault(int(ch.node), ch)
    out, cache = [], {}
    for h in helpers:
        ch = driving.get(int(h.twist_joint))
        if ch is None:
            continue
        if h.twist_joint not in cache:
            cache[h.twist_joint] = helper_key_times(ch, h.bind_rotation, h.axis, tolerance_deg)
        times, theta, interpolation = cache[h.twist_joint]
        out.append(Channel(int(h.node), "rotation", interpolation, times.copy(), h.rotation(theta)))
    return out


def rest_rotation(helper: HelperJoint, twist_rest_rotation: np.ndarray) -> np.ndarray:
    """(4,) the helper's rest rotation: its fraction of c's rest twist (c may rest ≠ bind)."""
    theta = twist_angles(np.asarray(twist_rest_rotation)[None], helper.bind_rotation, helper.axis)
    return helper.rotation(theta)[0]


def transfer_weights(joints: np.ndarray, weights: np.ndarray, tau: np.ndarray, moved: np.ndarray, ip: int, ic: int,
                     parent_side: np.ndarray, twist_side: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """New (n, k) joints and weights with each moved vertex's ``p`` / ``c`` weight on the helpers.

    Parameters
    ----------
    joints, weights : (n, k0) int, float     skin-local influences (weights sum to 1)
    tau : (n,) float             rotation weight on c and its descendants (``dw-twist``'s τ)
    moved : (n,) bool            the vertices whose weights move (the twist region)
    ip, ic : int                 skin-local indices of p and c
    parent_side, twist_side : (N,) int   skin-local indices of P_1..P_N and C_1..C_N
    k : int                      influences per vertex to write (the input's count)

    With ``s = (N + 1) τ``, bracket ``a = min(floor(s), N)``, ``α = s − a``: ``w_p`` goes
    ``(1 − α)`` to ``P_a`` (``P_0 = p``) and ``α`` to ``P_{a+1}`` (all to ``P_N`` when a = N);
    ``w_c`` goes ``(1 − α)`` to ``C_a`` and ``α`` to ``C_{a+1}`` (``C_{N+1} = c``; all to ``C_1``
    when a = 0). Other joints keep their weights. Equal joints are merged; when more than ``k``
    remain (a vertex that blends p, c and two other joints, with k = 4), the vertex takes the
    nearest fraction instead, ``m = round(s)``: ``w_p`` all on ``P_m``, ``w_c`` all on ``C_m``
    (``P_{N+1}`` → ``P_N``, ``C_0`` → ``C_1``), each in its own slot. No weight is dropped, so
    bends stay exact (keeping the k largest would drop up to 0.05 on CesiumMan and move its bend
    by 0.4% of the diagonal); τ is then rounded to a step of 1/(N+1).

    Returns joints (n, k) int64, weights (n, k) float64 and ``{"moved": int, "nearest": int}``.
    """
    joints = np.asarray(joints, dtype=np.int64)
    weights = np.asarray(weights, dtype=np.float64)
    n, k0 = joints.shape
    count = len(parent_side)
    rows = np.flatnonzero(np.asarray(moved, dtype=bool))
    out_j = np.zeros((n, k), dtype=np.int64)
    out_w = np.zeros((n, k))
    keep = min(k, k0)
    out_j[:, :keep], out_w[:, :keep] = joints[:, :keep], weights[:, :keep]
    if k0 > k:  # why: only when the caller asks for fewer columns than the input has
        raise ValueError(f"k = {k} is less than the input's {k0} influences")
    stats = {"moved": int(rows.size), "nearest": 0}
    if rows.size == 0:
        return out_j, out_w, stats
    j, w = joints[rows], weights[rows]
    w_p = np.sum(np.where(j == ip, w, 0.0), axis=1)
    w_c = np.sum(np.where(j == ic, w, 0.0), axis=1)
    w = np.where((j == ip) | (j == ic), 0.0, w)
    s = np.clip(np.asarray(tau, dtype=np.float64)[rows], 0.0, 1.0) * (count + 1)
    a = np.minimum(np.floor(s).astype(np.int64), count)
    alpha = s - a
    p_family = np.concatenate([[ip], np.asarray(parent_side, dtype=np.int64)])          # P_0 .. P_N
    c_family = np.concatenate([[-1], np.asarray(twist_side, dtype=np.int64), [ic]])     # C_0 .. C_{N+1}
    # parent side: P_{a+1} does not exist for a = N (its share stays on P_N)
    p_lo, p_hi = p_family[a], p_family[np.minimum(a + 1, count)]
    # twist side: C_0 does not exist (a = 0 puts the whole share on C_1)
    c_lo, c_hi = c_family[np.maximum(a, 1)], c_family[a + 1]
    lo_share = np.where(a == 0, 1.0, 1.0 - alpha)  # of w_c on c_lo: with a = 0, c_lo = c_hi = C_1
    new_j = np.concatenate([j, np.stack([p_lo, p_hi, c_lo, c_hi], axis=1)], axis=1)
    new_w = np.concatenate([w, np.stack([w_p * (1.0 - alpha), w_p * alpha,
                                         w_c * lo_share, w_c * (1.0 - lo_share)], axis=1)], axis=1)
    new_w = np.where(new_j < 0, 0.0, new_w)
    new_j = np.maximum(new_j, 0)
    # merge equal joints (P_N twice when a = N, C_1 twice when a = 0, a joint listed twice):
    # each column's weight goes to the first column holding its joint (a loop over <= 12 columns)
    for col in range(1, new_j.shape[1]):
        earlier = (new_j[:, :col] == new_j[:, col:col + 1]) & (new_w[:, :col] > 0)
        target = np.argmax(earlier, axis=1)
        hit = earlier.any(axis=1) & (new_w[:, col] > 0)
        new_w[hit, target[hit]] += new_w[hit, col]
        new_w[hit, col] = 0.0
    if new_w.shape[1] < k:  # why: room for every entry (k above the input's count + 4)
        pad = k - new_w.shape[1]
        new_w, new_j = np.pad(new_w, ((0, 0), (0, pad))), np.pad(new_j, ((0, 0), (0, pad)))
    # largest k, in descending weight
    top = np.argsort(-new_w, axis=1, kind="stable")
    merged = np.take_along_axis(new_w, top, axis=1)
    first = np.take_along_axis(new_j, top, axis=1)
    kept_w, kept_j = merged[:, :k], first[:, :k]
    # a vertex whose bracket needs more entries than the file holds takes the nearest fraction
    # instead: p's weight on P_m, c's on C_m (m = round(s)), in their own slots, so no weight is
    # dropped (a dropped weight would change bends too); its two joints then twist alike
    over = np.count_nonzero(merged[:, k:] > 0, axis=1) > 0
    if over.any():
        m = np.rint(s[over]).astype(np.int64)
        nj = joints[rows[over]].copy()
        nj = np.where(nj == ip, p_family[np.minimum(m, count)][:, None], nj)
        nj = np.where(nj == ic, c_family[np.maximum(m, 1)][:, None], nj)
        nw = weights[rows[over]]
        kept_j, kept_w = kept_j.copy(), kept_w.copy()
        kept_j[over], kept_w[over] = 0, 0.0
        kept_j[over, :k0], kept_w[over, :k0] = nj, nw
        stats["nearest"] = int(over.sum())
    total = kept_w.sum(axis=1, keepdims=True)
    kept_w = kept_w / np.where(total > 0, total, 1.0)
    out_j[rows] = np.where(kept_w > 0, kept_j, 0)
    out_w[rows] = kept_w
    return out_j, out_w, stats


def recorded_helpers(extras: dict) -> list[HelperJoint]:
    """The helpers ``dwskin rig`` recorded in ``asset.extras.dwskin.rig`` (empty if none or malformed)."""
    record = extras.get("dwskin", {}) if isinstance(extras, dict) else {}
    rig = record.get("rig") if isinstance(record, dict) else None
    entries = rig.get("helpers") if isinstance(rig, dict) else None
    out = []
    for e in entries if isinstance(entries, list) else []:
        try:
            axis = np.asarray(e["axis"], dtype=np.float64).reshape(3)
            h = HelperJoint(int(e["twist_joint"]), str(e["side"]), int(e["index"]), float(e["fraction"]),
                            float(e["exponent"]), axis / np.linalg.norm(axis),
                            quat_normalize(np.asarray(e["bind_rotation"], dtype=np.float64).reshape(4)),
                            np.zeros(3), quat_normalize(np.asarray(e["base_rotation"], dtype=np.float64).reshape(4)),
                            np.ones(3), np.zeros(3), str(e["name"]), int(e["node"]))
        except (KeyError, TypeError, ValueError):
            continue  # a hand-edited record: that helper is not driven
        if np.all(np.isfinite(h.axis)) and np.all(np.isfinite(h.bind_rotation)):
            out.append(h)
    return out


def recorded_helper_nodes(extras: dict) -> set[int]:
    """Node indices of the recorded helpers: twist-joint detection looks past them."""
    return {h.node for h in recorded_helpers(extras)}


def with_recorded_helpers(asset, animation: Animation | None) -> Animation | None:
    """``animation`` with a rotation channel for every recorded helper it does not drive yet.

    A procedural clip (or a JSON clip) played on a rigged file turns the twist joints only;
    this makes their helpers follow, keyed as ``dwskin rig`` keys the file's own animations.
    The same object when there is nothing to add (every file ``rig`` did not write); else a
    copy (:func:`dataclasses.replace`: a procedural clip's angles are kept).
    """
    if animation is None:
        return None
    helpers = recorded_helpers(asset.extras)
    have = {int(c.node) for c in animation.channels if c.path == "rotation"}
    wanted = [h for h in helpers if h.node not in have and 0 <= h.node < len(asset.nodes)]
    added = helper_channels(wanted, animation) if wanted else []
    if not added:
        return animation
    from dataclasses import replace

    return replace(animation, channels=list(animation.channels) + added)
