"""Sampling glTF animation channels at times: (k,) keyframes -> (f, c) values, vectorised.

Interpolation follows glTF 2.0 Appendix C and the paper's §3 (eq. 4–5): LINEAR is a lerp
for translation, scale and morph weights and a slerp along the shorter arc for rotations;
STEP holds the previous keyframe; CUBICSPLINE is the cubic Hermite spline with tangents
scaled by the keyframe interval. Outside the keyframe range every sampler is clamped (the
first value before the first key, the last after the last key).
"""

from __future__ import annotations

import math

import numpy as np

from dwskin.asset import Animation, Asset, Channel
from dwskin.errors import InputError, OptionError
from dwskin.limits import check_limit
from dwskin.transforms import quat_normalize, quat_slerp

#: glTF sampler interpolations
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")


def _segments(key_times: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Keyframe segment of each time.

    Returns i0, i1 (f,) int64 (the keys before/after t, equal when clamped), t_d (f,) float64
    (``t[i1] - t[i0]``, 0 when clamped) and u (f,) float64 in [0, 1): ``(t - t[i0]) / t_d``.
    ``i0`` is the last key with ``t[i0] <= t``, so with repeated key times the later one wins
    (the value after the jump), and ``t_d > 0`` whenever ``i0 != i1``.
    """
    k = key_times.shape[0]
    i = np.searchsorted(key_times, times, side="right") - 1
    i0 = np.clip(i, 0, k - 1)
    i1 = np.where(i < 0, 0, np.minimum(i0 + 1, k - 1))
    td = key_times[i1] - key_times[i0]
    live = (i >= 0) & (i < k - 1) & (td > 0)
    u = np.where(live, (times - key_times[i0]) / np.where(live, td, 1.0), 0.0)
    return i0, i1, np.where(live, td, 0.0), u


def hermite(p0: np.ndarray, m0: np.ndarray, p1: np.ndarray, m1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Cubic Hermite spline (glTF 2.0 Appendix C), (f, c) from (f, c) points/tangents and u (f,).

    ``p(u) = (2u³ − 3u² + 1) p0 + (u³ − 2u² + u) m0 + (−2u³ + 3u²) p1 + (u³ − u²) m1``;
    the tangents m0, m1 must already be scaled by the keyframe interval t_d.
    """
    u = u[:, None]
    u2 = u * u
    u3 = u2 * u
    return ((2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0
            + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * m1)


def sample_channel(channel: Channel, times: np.ndarray) -> np.ndarray:
    """Values of one channel at the given times.

    Parameters
    ----------
    channel : Channel
        ``times`` (k,) non-decreasing seconds; ``values`` (k, c), or (k, 3, c) for
        CUBICSPLINE (in-tangent a_k, value v_k, out-tangent b_k).
    times : (f,) float
        Seconds; any order, any range.

    Returns
    -------
    (f, c) float64
        - STEP: ``v[i]`` with i the last key at or before t.
        - LINEAR: ``(1 − u) v[i] + u v[i+1]`` (paper eq. 4); for ``path == "rotation"``
          ``slerp(v[i], v[i+1], u)`` along the shorter arc (paper eq. 5).
        - CUBICSPLINE: ``hermite(v[i], t_d b[i], v[i+1], t_d a[i+1], u)`` with
          ``t_d = t[i+1] − t[i]`` and ``u = (t − t[i]) / t_d``.
        Clamped outside ``[t[0], t[-1]]``; a single keyframe gives a constant. Rotations
        come out normalized (Appendix C renormalizes after CUBICSPLINE).
    """
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    key_times = np.asarray(channel.times, dtype=np.float64)
    values = np.asarray(channel.values, dtype=np.float64)
    interp = channel.interpolation
    where = f"animation channel on node {channel.node} ({channel.path})"
    if interp not in INTERPOLATIONS:
        raise InputError(f"{where} has unknown interpolation {interp!r}",
                         hint="expected one of " + ", ".join(INTERPOLATIONS))
    if key_times.ndim != 1 or key_times.size == 0:
        raise InputError(f"{where} has no keyframes")
    if np.any(np.diff(key_times) < 0):
        raise InputError(f"{where} has decreasing keyframe times")
    cubic = interp == "CUBICSPLINE"
    want = (key_times.size, 3) if cubic else (key_times.size,)
    if values.ndim != len(want) + 1 or values.shape[:-1] != want:
        raise InputError(f"{where} has values of shape {values.shape} for {key_times.size} "
                         f"{interp} keyframes")

    i0, i1, td, u = _segments(key_times, times)
    if interp == "STEP":
        out = (values[:, 1] if cubic else values)[i0]
    elif interp == "LINEAR":
        if channel.path == "rotation":
            out = quat_slerp(values[i0], values[i1], u)
        else:
            out = (1.0 - u)[:, None] * values[i0] + u[:, None] * values[i1]
    else:
        a, v, b = values[:, 0], values[:, 1], values[:, 2]
        out = hermite(v[i0], td[:, None] * b[i0], v[i1], td[:, None] * a[i1], u)
    out = np.array(out, dtype=np.float64)
    if channel.path == "rotation":
        out = quat_normalize(out)
    return out


def sample_local_trs(
    asset: Asset, animation: Animation | None, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[int, np.ndarray]]:
    """Every node's local translation, rotation and scale at the given times.

    Each node starts from its rest TRS; each channel of ``animation`` overrides its
    node's path. Nodes given by ``matrix`` (``has_matrix``) are not animated (glTF §3.7.2.1
    forbids targeting them): their channels are ignored and their TRS stay the
    decomposed rest values (use ``node.matrix`` for their transform).

    Parameters
    ----------
    asset : Asset
    animation : Animation or None
        None gives the rest pose at every time.
    times : (f,) float, seconds

    Returns
    -------
    T : (f, N, 3) float64
    R : (f, N, 4) float64   unit quaternions (x, y, z, w)
    S : (f, N, 3) float64
    weights : dict[int, (f, t) float64]   morph weights of the nodes with a ``weights`` channel
    """
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    f, n = times.shape[0], len(asset.nodes)
    rest_t = np.array([nd.translation for nd in asset.nodes], dtype=np.float64).reshape(n, 3)
    rest_r = np.array([nd.rotation for nd in asset.nodes], dtype=np.float64).reshape(n, 4)
    rest_s = np.array([nd.scale for nd in asset.nodes], dtype=np.float64).reshape(n, 3)
    T = np.repeat(rest_t[None], f, axis=0)
    R = np.repeat(quat_normalize(rest_r)[None], f, axis=0)
    S = np.repeat(rest_s[None], f, axis=0)
    weights: dict[int, np.ndarray] = {}
    if animation is None:
        return T, R, S, weights
    targets = {"translation": T, "rotation": R, "scale": S}
    for ch in animation.channels:
        if not 0 <= ch.node < n:
            raise InputError(f"animation {animation.name!r} targets node {ch.node}, "
                             f"but the asset has {n} nodes")
        if asset.nodes[ch.node].has_matrix:
            continue
        values = sample_channel(ch, times)
        if ch.path == "weights":
            weights[ch.node] = values
        elif ch.path in targets:
            want = 4 if ch.path == "rotation" else 3
            if values.shape[1] != want:
                raise InputError(f"animation {animation.name!r}: {ch.path} channel on node "
                                 f"{ch.node} has {values.shape[1]} components, not {want}")
            targets[ch.path][:, ch.node] = values
        else:
            raise InputError(f"animation {animation.name!r} has unknown target path {ch.path!r}")
    return T, R, S, weights


#: glTF stores key times as float32: a time is known to within this share of its size (4 ulp)
TIME_RESOLUTION = 4 * 2.0 ** -24


#: the slack never exceeds this share of a frame: it forgives rounding, it adds no frame
MAX_FRAME_SLACK = 1e-3


def time_tolerance(start: float, end: float, fps: float) -> float:
    """Seconds within which two clip times are the same time: 1e-9 s, or the float32
    resolution of the larger end (an animation ending at float32(125/30) = 4.1666665 s ends on
    frame 125 at 30 fps, not a hair before it), at most :data:`MAX_FRAME_SLACK` of a frame
    (a clip of days, where float32 cannot tell frames apart, gets no frame past its end)."""
    resolution = TIME_RESOLUTION * max(abs(float(start)), abs(float(end)))
    return min(max(1e-9, resolution), MAX_FRAME_SLACK / float(fps))


def frame_count(start: float, end: float, fps: float) -> float:
    """Frames :func:`frame_times` makes, ``⌊(end − start)·fps + slack⌋ + 1`` (slack:
    :func:`time_tolerance` in frames), as a float (it may be astronomically large: checked
    against the frame limit before anything is allocated)."""
    span = (float(end) - float(start)) * float(fps)
    if not math.isfinite(span):
        return math.inf
    return float(math.floor(span + time_tolerance(start, end, fps) * float(fps)) + 1)


def frame_times(start: float, end: float, fps: float) -> np.ndarray:
    """(f,) float64 frame times ``start + k / fps`` for ``k = 0 … ⌊(end − start)·fps⌋``.

    Both ends are included when the duration is a whole number of frames (SPEC §3): a slack
    of :func:`time_tolerance` in the floor keeps e.g. 2.0 s × 30 fps at 61 frames despite
    rounding, and an end stored as float32 (a glTF key time) on its frame, and a last time
    that close to ``end`` is snapped to ``end`` exactly (so it samples the last keyframe, not
    a hair before it). ``start == end`` gives one frame. More frames than the
    frame limit (:mod:`dwskin.limits`) is a LimitError, before the times are made.
    """
    start = float(start)
    end = float(end)
    fps = float(fps)
    if not (math.isfinite(fps) and fps > 0):
        raise OptionError(f"--fps must be a positive number, got {fps:g}")
    if not (math.isfinite(start) and math.isfinite(end)) or end < start:
        raise OptionError(f"clip range {start:g}..{end:g} s is not a valid time range",
                          hint="the end must not come before the start")
    count = frame_count(start, end, fps)
    check_limit("frames", count, f"the clip ({end - start:g} s at {fps:g} fps)", hint="lower --fps or --duration")
    count = int(count)
    t = start + np.arange(count, dtype=np.float64) / fps
    if abs(t[-1] - end) <= time_tolerance(start, end, fps):
        t[-1] = end
    return t
