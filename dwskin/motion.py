"""Per-frame motion of twist joints: bone directions, swing/twist angles, bend/twist classes, blends.

Arrays over ``f`` frames: global matrices ``(f, N, 4, 4)``, local rotations ``(f, 4)``
quaternions (x, y, z, w), directions ``(f, 3)``, angles ``(f,)`` in radians.

* ``dw`` (the paper, §4 last paragraph; SPEC §1.4): :func:`classify_motion` switches the
  weight set per frame — the bone direction changed: BEND, original weights; only the rotation
  about the bone changed: TWIST, rotation weights; nothing changed: REST, keep the last choice.
* ``dw-blend``: :func:`blend_factor` mixes the two weight sets by the pose's twist share,
  measured from the bind pose (:func:`bind_local_rotation`).
* ``dw-twist``: :func:`remove_twist`, :func:`twist_axis_world` and :func:`twist_fraction` give
  the skinning kernel swing-only joints, the twist axis per frame and ``τ(v)``.
"""

from __future__ import annotations

import numpy as np

from dwskin.params import BEND_TOLERANCE_DEG, TWIST_TOLERANCE_DEG
from dwskin.transforms import (angle_between, decompose_matrix, quat_angle, quat_multiply,
                               quat_normalize, quat_rotate, relative_rotation, swing_twist, wrap_angle)
from dwskin.twist import TwistJoint

BEND, TWIST, REST = "bend", "twist", "rest"


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-30)


def bone_directions(global_matrices: np.ndarray, tj: TwistJoint) -> np.ndarray:
    """(f, 3) unit world bone direction per frame: ``normalize(G_c[:3, :3] · axis_local)``."""
    g = np.asarray(global_matrices, dtype=np.float64)
    return _unit(g[..., tj.joint, :3, :3] @ np.asarray(tj.axis_local, dtype=np.float64))


def parent_frame_directions(rotations: np.ndarray, scales: np.ndarray, axis_local: np.ndarray) -> np.ndarray:
    """(f, 3) unit bone direction in the parent joint's frame: ``normalize(R(q_c) · (s_c ∘ axis_local))``.

    The local transform of the twist joint ``c`` is ``G_p⁻¹ G_c``, so this is the bone's
    direction seen from its parent bone: it changes only when ``c`` itself bends, not when an
    ancestor (a spine joint above a forearm, the root walking) turns the whole limb. The
    paper's motion test compares it frame to frame (:func:`classify_motion`).

    rotations (f, 4) local quaternions of c; scales (f, 3) its local scale; axis_local (3,).
    """
    scaled = np.asarray(scales, dtype=np.float64) * np.asarray(axis_local, dtype=np.float64)
    return _unit(quat_rotate(quat_normalize(np.asarray(rotations, dtype=np.float64)), scaled))


def bind_local_rotation(asset, tj: TwistJoint) -> np.ndarray:
    """(4,) the twist joint's local rotation in the bind pose, ``rot(IBM_p · IBM_c⁻¹)``.

    The bind pose is where the mesh was skinned (every joint matrix the identity), so it is
    where both weight sets give the same mesh; the node's rest rotation is not (rest ≠ bind on
    many exported characters). From the first skin that holds both ``c`` and its parent ``p``
    (rotation by :func:`dwskin.transforms.decompose_matrix`); the rest rotation when none does or
    the matrices are singular.
    """
    for skin in asset.skins:
        joints = np.asarray(skin.joints, dtype=np.int64)
        ic, ip = np.flatnonzero(joints == tj.joint), np.flatnonzero(joints == tj.parent)
        if ic.size and ip.size:
            try:
                local = skin.inverse_bind[ip[0]] @ np.linalg.inv(skin.inverse_bind[ic[0]])
            except np.linalg.LinAlgError:
                break
            if not np.all(np.isfinite(local)) or abs(np.linalg.det(local[:3, :3])) < 1e-18:
                break
            return quat_normalize(decompose_matrix(local)[1])
    return quat_normalize(np.asarray(asset.nodes[tj.joint].rotation, dtype=np.float64))


def joint_swing_twist(local_rotations: np.ndarray, rest_rotation: np.ndarray,
                      axis_local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Swing angle (f,) in [0, π] and signed twist angle (f,) in (−π, π] of the joint from rest.

    ``q_rel = q_rest⁻¹ q = swing · twist`` split about ``axis_local``
    (:func:`dwskin.transforms.swing_twist`); the swing angle is ``2 acos |w_swing|``.
    """
    swing, _, twist_angle = swing_twist(relative_rotation(local_rotations, rest_rotation), axis_local)
    return quat_angle(swing), twist_angle


def classify_motion(directions: np.ndarray, twist_angles: np.ndarray, rest_direction: np.ndarray | None = None,
                    bend_tol_deg: float = BEND_TOLERANCE_DEG, twist_tol_deg: float = TWIST_TOLERANCE_DEG,
                    rest_twist: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The paper's frame-to-frame test (§4): class (f,) of "bend"/"twist"/"rest" and use_rotation (f,).

    Frame i is compared with frame i − 1; frame 0 with the rest pose (``rest_direction``,
    ``rest_twist``; without ``rest_direction`` frame 0 is compared with itself and is "rest").

    * ``angle(d_i, d_{i−1}) > bend_tol``: "bend" — original weights (``use_rotation`` False);
    * else ``|wrap(θ_i − θ_{i−1})| > twist_tol``: "twist" — rotation weights (True);
    * else "rest": the previous frame's choice, original weights before any choice was made.

    Parameters
    ----------
    directions : (f, 3) float   world bone directions (:func:`bone_directions`)
    twist_angles : (f,) float   radians (:func:`joint_swing_twist`)
    """
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(twist_angles, dtype=np.float64).reshape(-1)
    f = len(d)
    if f == 0:
        return np.zeros(0, dtype="<U5"), np.zeros(0, dtype=bool)
    d_prev = np.concatenate([d[:1] if rest_direction is None else
                             np.asarray(rest_direction, dtype=np.float64).reshape(1, 3), d[:-1]])
    t_prev = np.concatenate([[t[0] if rest_direction is None else rest_twist], t[:-1]])
    bend = angle_between(d, d_prev) > np.radians(bend_tol_deg)
    twist = ~bend & (np.abs(wrap_angle(t - t_prev)) > np.radians(twist_tol_deg))
    classes = np.where(bend, BEND, np.where(twist, TWIST, REST))
    decided = bend | twist
    # forward fill: each rest frame takes the last decided frame's choice
    last = np.maximum.accumulate(np.where(decided, np.arange(f), -1))
    use_rotation = np.where(last >= 0, twist[np.maximum(last, 0)], False)
    return classes, use_rotation


#: radians of rotation from the bind pose over which ``dw-blend``'s factor ramps in from 0
BLEND_RAMP = np.radians(1.0)


def blend_factor(swing_angle: np.ndarray, twist_angle: np.ndarray, ramp: float = BLEND_RAMP) -> np.ndarray:
    """(f,) share of rotation weights for ``dw-blend``, angles measured from the bind pose:

        b = |θ_twist| / (|θ_twist| + θ_swing) · h((|θ_twist| + θ_swing) / ramp),
        h(x) = 3x² − 2x³ for x < 1, else 1.

    0 for a pure bend, 1 for a pure twist of at least ``ramp``. The share alone is 0/0 at the
    bind pose and jumps to any value in [0, 1] on the smallest motion (a pop on rigs whose rest
    pose is not the bind pose); the smoothstep ``h`` bounds it by ``3 (m/ramp)²``, so ``b`` is
    continuous everywhere, 0 with a zero slope at the bind pose, and within ``ramp`` of it the
    mesh moves between the weight sets no faster than the joint turns. It depends on the pose
    alone.
    """
    s = np.abs(np.asarray(swing_angle, dtype=np.float64))
    t = np.abs(np.asarray(twist_angle, dtype=np.float64))
    total = s + t
    x = np.clip(total / ramp, 0.0, 1.0)
    share = t / np.where(total > 0, total, 1.0)
    return share * x * x * (3.0 - 2.0 * x)


def remove_twist(local_rotations: np.ndarray, rest_rotation: np.ndarray,
                 axis_local: np.ndarray) -> np.ndarray:
    """(f, 4) local rotations with the twist about the bone axis taken out: ``q_rest · swing``.

    With ``q = q_rest · swing · twist``, the joint keeps its swing from rest and the twist angle
    (:func:`joint_swing_twist`) is applied by the ``dw-twist`` kernel instead.
    """
    swing, _, _ = swing_twist(relative_rotation(local_rotations, rest_rotation), axis_local)
    return quat_normalize(quat_multiply(quat_normalize(rest_rotation), swing))


def twist_axis_world(global_swing: np.ndarray, tj: TwistJoint) -> tuple[np.ndarray, np.ndarray]:
    """Origin (f, 3) and unit direction (f, 3) of the twist axis in world space per frame.

    From the swing-only global matrices: the joint's origin ``G_c[:3, 3]`` and
    ``normalize(G_c[:3, :3] · axis_local)``. Rotating the joint's subtree about this line by the
    twist angle θ gives back the full pose (``G_c = Rot(origin, direction, θ) · G_c,swing``).
    """
    g = np.asarray(global_swing, dtype=np.float64)
    return g[..., tj.joint, :3, 3].copy(), bone_directions(g, tj)


def twist_fraction(joints2: np.ndarray, weights2: np.ndarray, tj: TwistJoint,
                   descendants_skin_indices: np.ndarray) -> np.ndarray:
    """(n,) ``τ(v) = Σ_{i : j_i ∈ D} w_i``, the rotation weight on the twist joint and its descendants.

    ``descendants_skin_indices`` (d,) are skin-local indices of ``D`` = the twist joint itself
    and every joint below it (:func:`dwskin.twist.subtree_skin_indices`). ``tj`` is for the
    caller's bookkeeping; the set ``D`` decides.
    """
    j = np.asarray(joints2)
    w = np.asarray(weights2, dtype=np.float64)
    d = np.asarray(descendants_skin_indices, dtype=np.int64)
    # a lookup table over the joint indices: np.isin sorts the (n, k) array
    member = np.zeros(max(int(j.max(initial=-1)), int(d.max(initial=-1))) + 1, dtype=bool)
    member[d[d >= 0]] = True
    return np.sum(np.where(member[np.maximum(j, 0)] & (j >= 0), w, 0.0), axis=1)
