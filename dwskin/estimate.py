"""What a bake or a comparison will ask for, from the asset and the options alone: checked first.

A clip is sized before anything of it is made (``--fps 1e9`` would allocate its frame times,
``--keys 2**63-1`` its keys): :func:`check_bake` and :func:`check_compare` count its keyframes
(:func:`dwskin.clips.clip_extent`), its frames (``⌊duration · fps⌋ + 1``) and the bytes of the
arrays the work holds at once, and refuse what exceeds a limit of :mod:`dwskin.limits` with the
numbers and the option that raises it. The byte counts are upper estimates of what
``dwskin.bake`` / ``dwskin.compare`` allocate, per term below; what the loader decodes is
checked by the loader.

Per frame (the whole clip is posed at once, :func:`dwskin.poses.pose`):

* every node: its local TRS, local and global matrices, the same of the swing-only pose,
  and their temporaries (:data:`NODE_FRAME_BYTES`);
* every twist joint: the motion test's angles and classes, the limb's chain, the metrics'
  per-frame rows and, in a bake, the manifest's per-frame joint records
  (:data:`JOINT_FRAME_BYTES`);
* in a bake, each frame's manifest record and each method's metric rows
  (:data:`FRAME_BYTES`, :data:`METHOD_FRAME_BYTES`).

Per chunk of frames (:func:`dwskin.plan.chunk_frames`, at most 64): float32 (rows, vertices, 3)
buffers for the positions, a copy the metrics read, the normals when written, all primitives
side by side when there are several, and the ``lbs`` positions bend fidelity compares with.

Example
-------
>>> check_bake(asset, "twist180", fps=30.0, methods=["lbs", "dw"], outputs=["positions"])  # doctest: +SKIP
"""

from __future__ import annotations

from dataclasses import dataclass

from dwskin.animation import frame_count
from dwskin.asset import Asset
from dwskin.clips import clip_extent, forget_read_ahead
from dwskin.errors import LimitError
from dwskin.limits import Limits, check_limit, current_limits, format_amount
from dwskin.methods import METHODS
from dwskin.params import CLIP_DEFAULTS, CLIP_NAMES, SIZE
from dwskin.plan import chunk_rows

#: bytes per node and frame: the pose's T, R, S (10 float64) and local and global 4×4 (32
#: float64), the motion test's swing-only rotations, local and global matrices (36 float64), and
#: the temporaries of ``trs_to_matrix`` while they are made; measured: a 61-frame bake of 10^4
#: nodes peaked ~500 MB above its loaded asset, 820 bytes per node and frame
NODE_FRAME_BYTES = 1280
#: bytes per twist joint and frame: motion arrays, chain, metric rows, the manifest's record
JOINT_FRAME_BYTES = 2048
#: bytes per frame of a bake's manifest record (time, files) and its JSON text
FRAME_BYTES = 1024
#: bytes per method and frame: the metrics' rows and the record's file names
METHOD_FRAME_BYTES = 512
#: bytes per vertex of the rig while it is made and kept: the curvature's and the rotation
#: weights' sparse matrices and temporaries, the kernel forms of the rest mesh and both weight
#: sets, the welds (measured: under 1.5 KB per vertex at the peak of samples/arm.glb's dw bake)
VERTEX_BYTES = 2048
#: bytes per vertex and twist joint: its region mask and τ
VERTEX_JOINT_BYTES = 9


@dataclass(frozen=True)
class Estimate:
    """What one bake or comparison asks for.

    frames : int or float   frames of the clip (a float when it is too large for any count)
    keys : int              keyframes of all the clip's channels
    memory : float          bytes of arrays held at once (see the module docstring)
    """

    frames: float
    keys: int
    memory: float


def _twist_count(asset: Asset, joints: list[str] | None) -> int:
    """Twist joints the rig will have: the ones named, else those detection finds."""
    if joints:
        return len(joints)
    from dwskin.twist import find_twist_joints

    return len(find_twist_joints(asset))


def plan_bytes(asset: Asset, frames: float, twist: int) -> float:
    """Bytes of the clip's pose and motion: (frames) × (nodes, twist joints), plus the rig per vertex."""
    per_frame = len(asset.nodes) * NODE_FRAME_BYTES + twist * JOINT_FRAME_BYTES
    return frames * per_frame + asset.vertex_count * (VERTEX_BYTES + twist * VERTEX_JOINT_BYTES)


def estimate_bake(asset: Asset, clip: str, fps: float, methods: list[str], outputs: list[str],
                  joints: list[str] | None = None, duration: float = CLIP_DEFAULTS["duration"],
                  keys: int = CLIP_DEFAULTS["keys"]) -> Estimate:
    """:class:`Estimate` of ``dwskin.bake.bake`` with these arguments (nothing is allocated)."""
    twist = _twist_count(asset, joints)
    start, end, key_count = clip_extent(asset, clip, twist, duration, keys)
    frames = frame_count(start, end, fps)
    v = asset.vertex_count
    buffers = 2 + ("frames" in outputs or "baked" in outputs) + (len(asset.primitives) > 1)
    buffers += any(METHODS[m].bend_fidelity for m in methods)  # the lbs positions bend fidelity reads
    chunk = chunk_rows(frames, v) * v * 12 * buffers
    per_frame = FRAME_BYTES + METHOD_FRAME_BYTES * len(methods)
    return Estimate(frames, key_count, plan_bytes(asset, frames, twist) + frames * per_frame + chunk)


def estimate_compare(asset: Asset, clip: str, fps: float, methods: list[str], joints: list[str] | None = None,
                     duration: float = CLIP_DEFAULTS["duration"], keys: int = CLIP_DEFAULTS["keys"],
                     size: int = SIZE) -> Estimate:
    """:class:`Estimate` of ``dwskin.compare.compare``: the plan, a chunk's positions and normals,
    and the kept frames (at most 4 columns unless ``--frames`` asks for more: counted as 16) in
    float64, with a rendered cell per method and column."""
    twist = _twist_count(asset, joints)
    start, end, key_count = clip_extent(asset, clip, twist, duration, keys)
    frames = frame_count(start, end, fps)
    v = asset.vertex_count
    columns = min(frames, 16)
    chunk = chunk_rows(frames, v) * v * 24
    kept = columns * len(methods) * (v * 48 + size * size * 4 * 4)
    return Estimate(frames, key_count, plan_bytes(asset, frames, twist) + chunk + kept)


def check_estimate(est: Estimate, clip: str, what: str, path: str | None, limits: Limits | None = None) -> None:
    """LimitError when the clip's keyframes, frames or memory exceed their limits (checked in that order)."""
    limits = limits or current_limits()
    try:
        _check(est, clip, what, path, limits)
    except LimitError:
        forget_read_ahead()  # a clip file read for its size will not be parsed now
        raise


def _check(est: Estimate, clip: str, what: str, path: str | None, limits: Limits) -> None:
    check_limit("keys", est.keys, f"clip {clip}", limits, path=path,
                hint="lower --keys" if clip in CLIP_NAMES else "use a clip with fewer keys")
    check_limit("frames", est.frames, what, limits, path=path, hint="lower --fps or --duration")
    frames = format_amount("frames", est.frames)
    check_limit("memory", est.memory, f"{what}: {frames}", limits, path=path,
                hint="lower --fps or --duration, or use fewer methods")


def check_bake(asset: Asset, clip: str, fps: float, methods: list[str], outputs: list[str],
               joints: list[str] | None = None, duration: float = CLIP_DEFAULTS["duration"],
               keys: int = CLIP_DEFAULTS["keys"]) -> Estimate:
    """:func:`estimate_bake`, refused with a LimitError when over a limit; the estimate otherwise."""
    est = estimate_bake(asset, clip, fps, methods, outputs, joints, duration, keys)
    check_estimate(est, clip, f"baking clip {clip} at {fps:g} fps", asset.path)
    return est


def check_compare(asset: Asset, clip: str, fps: float, methods: list[str], joints: list[str] | None = None,
                  duration: float = CLIP_DEFAULTS["duration"], keys: int = CLIP_DEFAULTS["keys"],
                  size: int = SIZE) -> Estimate:
    """:func:`estimate_compare`, refused with a LimitError when over a limit; the estimate otherwise."""
    est = estimate_compare(asset, clip, fps, methods, joints, duration, keys, size)
    check_estimate(est, clip, f"comparing clip {clip} at {fps:g} fps", asset.path)
    return est
