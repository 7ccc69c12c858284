"""Quaternions (x, y, z, w), TRS <-> (4, 4) matrices, slerp and swing–twist, vectorised.

Every function takes arrays with any leading batch shape: quaternions ``(..., 4)``,
vectors ``(..., 3)``, matrices ``(..., 4, 4)`` or ``(..., 3, 3)``. float64 throughout.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion ``q / |q|``; a zero quaternion becomes the identity (0, 0, 0, 1)."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    ident = np.zeros_like(q)
    ident[..., 3] = 1.0
    return np.where(n > _EPS, q / np.where(n > _EPS, n, 1.0), ident)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply b first, then a)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """``(-x, -y, -z, w)``: the inverse of a unit quaternion."""
    q = np.array(q, dtype=np.float64)
    q[..., :3] *= -1.0
    return q


def quat_from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation by ``angle`` radians about ``axis`` (normalized here): ``(sin(a/2) n, cos(a/2))``."""
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    n = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), _EPS)
    half = 0.5 * angle[..., None]
    return np.concatenate([n * np.sin(half), np.cos(half)], axis=-1)


def quat_to_matrix3(q: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrix of unit quaternion(s) ``q`` (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.stack(
        [
            1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
        ],
        axis=-1,
    )
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix3_to_quat(m: np.ndarray) -> np.ndarray:
    """Unit quaternion (..., 4) of rotation matrix/matrices (..., 3, 3), w >= 0 (Shepperd's method)."""
    m = np.asarray(m, dtype=np.float64)
    batch = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    q = np.empty((m.shape[0], 4))
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    diag = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], tr], axis=1)
    case = np.argmax(diag, axis=1)
    for c in range(4):
        sel = case == c
        if not np.any(sel):
            continue
        r = m[sel]
        if c == 3:
            s = np.sqrt(1.0 + tr[sel]) * 2
            q[sel] = np.stack([(r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                               (r[:, 1, 0] - r[:, 0, 1]) / s, 0.25 * s], axis=1)
        elif c == 0:
            s = np.sqrt(np.maximum(1.0 + r[:, 0, 0] - r[:, 1, 1] - r[:, 2, 2], _EPS)) * 2
            q[sel] = np.stack([0.25 * s, (r[:, 0, 1] + r[:, 1, 0]) / s,
                               (r[:, 0, 2] + r[:, 2, 0]) / s, (r[:, 2, 1] - r[:, 1, 2]) / s], axis=1)
        elif c == 1:
            s = np.sqrt(np.maximum(1.0 + r[:, 1, 1] - r[:, 0, 0] - r[:, 2, 2], _EPS)) * 2
            q[sel] = np.stack([(r[:, 0, 1] + r[:, 1, 0]) / s, 0.25 * s,
                               (r[:, 1, 2] + r[:, 2, 1]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s], axis=1)
        else:
            s = np.sqrt(np.maximum(1.0 + r[:, 2, 2] - r[:, 0, 0] - r[:, 1, 1], _EPS)) * 2
            q[sel] = np.stack([(r[:, 0, 2] + r[:, 2, 0]) / s, (r[:, 1, 2] + r[:, 2, 1]) / s,
                               0.25 * s, (r[:, 1, 0] - r[:, 0, 1]) / s], axis=1)
    q = quat_normalize(q)
    q = np.where(q[:, 3:4] < 0, -q, q)
    return q.reshape(batch + (4,))


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vector(s) v (..., 3) by unit quaternion(s) q (..., 4): ``v + 2w(u×v) + 2u×(u×v)``."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc (paper eq. 5; glTF Appendix C).

    ``slerp = q0 sin((1-u)Ω)/sin Ω + q1' sin(uΩ)/sin Ω`` with ``q1' = ±q1`` chosen so
    ``q0·q1' >= 0``; nearly parallel quaternions fall back to a normalized lerp.
    """
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)[..., None]
    d = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(d < 0, -q1, q1)
    d = np.abs(d)
    omega = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(omega)
    near = s < 1e-6
    safe_s = np.where(near, 1.0, s)
    a = np.where(near, 1.0 - u, np.sin((1.0 - u) * omega) / safe_s)
    b = np.where(near, u, np.sin(u * omega) / safe_s)
    return quat_normalize(a * q0 + b * q1)


def trs_to_matrix(t: np.ndarray, r: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(..., 4, 4) local transform ``T · R · S`` (glTF §5.25) from (..., 3), (..., 4), (..., 3)."""
    t = np.asarray(t, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)
    r3 = quat_to_matrix3(r)
    batch = np.broadcast_shapes(t.shape[:-1], r3.shape[:-2], s.shape[:-1])
    m = np.zeros(batch + (4, 4))
    m[..., :3, :3] = r3 * s[..., None, :]
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def decompose_matrix(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split (..., 4, 4) affine ``T·R·S`` into translation (..., 3), rotation (..., 4), scale (..., 3).

    Scale is the column norms; a negative determinant flips the x scale so R stays a rotation.
    A singular matrix (a zero scale, legal glTF for hiding a part) keeps its zero scales, and
    R is the rotation nearest to what is left of it (its polar factor), so R is always a
    rotation and never NaN.
    """
    m = np.asarray(m, dtype=np.float64)
    t = m[..., :3, 3].copy()
    a = m[..., :3, :3]
    s = np.linalg.norm(a, axis=-2)
    det = np.linalg.det(a)
    s[..., 0] = np.where(det < 0, -s[..., 0], s[..., 0])
    r3 = a / np.where(np.abs(s) > _EPS, s, 1.0)[..., None, :]
    degenerate = np.any(np.abs(s) <= _EPS, axis=-1)
    if np.any(degenerate):
        # why: a zero column leaves r3 no rotation, and Shepperd's method then gives garbage
        u, _, vt = np.linalg.svd(r3[degenerate])
        flip = np.ones(u.shape[:-1])
        flip[..., -1] = np.sign(np.linalg.det(u @ vt)) + (np.linalg.det(u @ vt) == 0)
        r3 = r3.copy()
        r3[degenerate] = (u * flip[..., None, :]) @ vt
    return t, matrix3_to_quat(r3), s


def rotation_about_axis_matrix(origin: np.ndarray, direction: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(..., 4, 4) rigid rotation by ``angle`` radians about the line through ``origin`` along ``direction``."""
    origin = np.asarray(origin, dtype=np.float64)
    r3 = quat_to_matrix3(quat_from_axis_angle(direction, angle))
    m = np.zeros(r3.shape[:-2] + (4, 4))
    m[..., :3, :3] = r3
    m[..., :3, 3] = origin - np.einsum("...ij,...j->...i", r3, origin)
    m[..., 3, 3] = 1.0
    return m


def relative_rotation(local_rotations: np.ndarray, rest_rotation: np.ndarray) -> np.ndarray:
    """(f, 4) rotation from the rest pose, ``q_rel = q_rest⁻¹ · q`` (so ``q = q_rest · q_rel``): a joint's
    rotation from its rest (or bind) rotation.

    ``q_rel`` acts in the joint's own frame, where ``axis_local`` is given (exact for unit or
    uniform node scale).
    """
    return quat_normalize(quat_multiply(quat_conjugate(quat_normalize(rest_rotation)),
                                        quat_normalize(local_rotations)))


def swing_twist(q: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Swing–twist decomposition ``q = swing * twist`` about a unit ``axis`` (in q's frame).

    The twist is the projection of q's vector part onto the axis, renormalized; swing is
    ``q * twist⁻¹`` and carries no rotation about the axis. Returns (swing (..., 4),
    twist (..., 4), twist angle (...,) in radians in (-π, π]; the sign follows ``axis``).
    """
    q = quat_normalize(q)
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), _EPS)
    proj = np.sum(q[..., :3] * axis, axis=-1, keepdims=True) * axis
    twist = np.concatenate([proj, q[..., 3:4]], axis=-1)
    degenerate = np.linalg.norm(twist, axis=-1) < 1e-9  # a 180° swing: the twist is undefined, take none
    twist = quat_normalize(twist)
    ident = np.zeros_like(twist)
    ident[..., 3] = 1.0
    twist = np.where(degenerate[..., None], ident, twist)
    swing = quat_multiply(q, quat_conjugate(twist))
    s = np.sum(twist[..., :3] * axis, axis=-1)
    angle = 2.0 * np.arctan2(s, twist[..., 3])
    angle = np.where(angle > np.pi, angle - 2 * np.pi, angle)
    angle = np.where(angle <= -np.pi, angle + 2 * np.pi, angle)
    return swing, twist, angle


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles (radians) wrapped into [−π, π)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def quat_angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle in [0, π] of unit quaternion(s) q: ``2 acos |w|``."""
    q = quat_normalize(q)
    return 2.0 * np.arccos(np.clip(np.abs(q[..., 3]), 0.0, 1.0))


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in radians between vectors a and b (..., 3), robust near 0 and π (atan2 form)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def transform_points(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply (..., 4, 4) affine m to points p (..., 3)."""
    m = np.asarray(m, dtype=np.float64)
    return np.einsum("...ij,...j->...i", m[..., :3, :3], p) + m[..., :3, 3]
