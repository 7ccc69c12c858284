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

Files (:func:`output_bytes`): each method's ``baked.glb`` (rest mesh, one morph target per
frame, the one-hot weights), its frames and ``positions.npy``, counted from the geometry alone
(an at-least figure: images, texture coordinates and the JSON are left out). A ``baked.glb``
over GLB's 4 GiB (its header's uint32 length) and a bake larger than the output disk's free
space are refused before the work, not found minutes into it.

Example
-------
>>> check_bake(asset, "twist180", fps=30.0, methods=["lbs", "dw"], outputs=["positions"])  # doctest: +SKIP
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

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
#: weights' neighbour graph and temporaries, the kernel forms of the rest mesh and both weight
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


#: the largest GLB: its header's total length is a uint32 (glTF 2.0 §4.4.2)
GLB_LIMIT = 2**32 - 1


@dataclass(frozen=True)
class OutputBytes:
    """At least how many bytes one method's files of a bake take (geometry only).

    baked : float       baked.glb (0 when not written)
    frames : float      all frame .glb files (0 when not written)
    positions : float   positions.npy (0 when not written)
    """

    baked: float
    frames: float
    positions: float

    @property
    def total(self) -> float:
        return self.baked + self.frames + self.positions


def output_bytes(asset: Asset, frames: float, outputs: list[str]) -> OutputBytes:
    """:class:`OutputBytes` of one method baking ``frames`` frames of ``asset`` into ``outputs``.

    Per frame a morph target of float32 (V, 3) positions, and normals when every primitive has
    them (``dwskin.bake.baked_has_normals``); the rest mesh and its indices once; the one-hot
    weights ``4 · frames²``. A frame file holds its positions, the normals of the primitives
    that have them and the indices.
    """
    v = asset.vertex_count
    with_normals = sum(p.vertex_count for p in asset.primitives if p.normals is not None)
    # uint16 unless an index reaches 65535 (the primitive-restart value), as the writers store them
    indices = sum(0 if p.indices is None or not len(p.indices)
                  else (4 if p.indices.max() >= 65535 else 2) * len(p.indices) for p in asset.primitives)
    mesh = 12 * v + 12 * with_normals  # one mesh's POSITION and NORMAL
    baked_normals = with_normals == v
    baked = (frames * 12 * v * (1 + baked_normals) + 4.0 * frames * frames + 4 * frames
             + mesh + indices) if "baked" in outputs else 0.0
    per_frame = mesh + indices
    return OutputBytes(baked, frames * per_frame if "frames" in outputs else 0.0,
                       128 + frames * 12 * v if "positions" in outputs else 0.0)


def _free_bytes(outdir: Path) -> float:
    """Free bytes of the disk ``outdir`` will be made on (its nearest existing folder)."""
    folder = Path(outdir).absolute().parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return float(shutil.disk_usage(folder).free)


def check_outputs(asset: Asset, frames: float, methods: list[str], outputs: list[str],
                  outdir: str | Path | None) -> None:
    """LimitError when a method's ``baked.glb`` would pass GLB's 4 GiB, or when the bake would
    not fit the free space of ``outdir``'s disk (not checked when ``outdir`` is None)."""
    size = output_bytes(asset, frames, outputs)
    if size.baked > GLB_LIMIT:
        raise LimitError(f"baked.glb would hold at least {format_amount('memory', size.baked)} "
                         f"({format_amount('frames', frames)} of {asset.vertex_count:,} vertices), "
                         f"over the GLB format's limit of {format_amount('memory', GLB_LIMIT)}",
                         path=asset.path, hint="leave baked out (--outputs frames,positions) or bake fewer "
                         "frames (lower --fps or --duration)")
    if outdir is None:
        return
    need, free = size.total * len(methods), _free_bytes(outdir)
    if need > free:
        raise LimitError(f"the bake needs at least {format_amount('memory', need)} on disk, and "
                         f"{format_amount('memory', free)} is free where {Path(outdir).name} goes",
                         path=asset.path, hint="free space or choose another -o, or write less "
                         "(fewer --outputs or methods, lower --fps or --duration)")


def check_bake(asset: Asset, clip: str, fps: float, methods: list[str], outputs: list[str],
               joints: list[str] | None = None, duration: float = CLIP_DEFAULTS["duration"],
               keys: int = CLIP_DEFAULTS["keys"], outdir: str | Path | None = None) -> Estimate:
    """:func:`estimate_bake`, refused with a LimitError when over a limit, when a ``baked.glb``
    would pass GLB's 4 GiB or when the files would not fit ``outdir``'s disk
    (:func:`check_outputs`); the estimate otherwise."""
    est = estimate_bake(asset, clip, fps, methods, outputs, joints, duration, keys)
    check_estimate(est, clip, f"baking clip {clip} at {fps:g} fps", asset.path)
    try:
        check_outputs(asset, est.frames, methods, outputs, outdir)
    except LimitError:
        forget_read_ahead()  # a clip file read for its size will not be parsed now
        raise
    return est


def check_compare(asset: Asset, clip: str, fps: float, methods: list[str], joints: list[str] | None = None,
                  duration: float = CLIP_DEFAULTS["duration"], keys: int = CLIP_DEFAULTS["keys"],
                  size: int = SIZE) -> Estimate:
    """:func:`estimate_compare`, refused with a LimitError when over a limit; the estimate otherwise."""
    est = estimate_compare(asset, clip, fps, methods, joints, duration, keys, size)
    check_estimate(est, clip, f"comparing clip {clip} at {fps:g} fps", asset.path)
    return est
