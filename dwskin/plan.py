"""The clip plan every stage shares: a clip sampled, posed and classified, and one chunking policy.

:func:`plan_clip` resolves the clip, samples it at ``start + k / fps``, poses the asset, runs
the motion test and finds, per twist joint, the collapse metric's limb (:class:`Limb`). The
bake, the comparison sheet and tuning read the same :class:`Plan`; :func:`chunk_frames` is the
one rule for how many frames are skinned at once (bake and compare slice by it, the memory
estimate of :mod:`dwskin.estimate` counts by it).

Data flow: asset → :func:`dwskin.rig.build_rig` → :func:`dwskin.clips.resolve_clip` →
:func:`dwskin.poses.pose` → :func:`dwskin.deform.analyse_motion` → :class:`Plan`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dwskin.animation import frame_times
from dwskin.asset import Animation, Asset
from dwskin.clips import procedural_twist_angles, resolve_clip
from dwskin.twist_helpers import with_recorded_helpers
from dwskin.deform import Motion, analyse_motion, rest_frame
from dwskin.errors import OptionError
from dwskin.metrics.measures import LimbSlabs, limb_slabs
from dwskin.params import CLIP_DEFAULTS, CLIP_NAMES, DEFAULT_FPS, check_positive
from dwskin.poses import Pose, pose
from dwskin.rig import Rig, build_rig, limb_masks
from dwskin.skinning import frame_chunks
from dwskin.transforms import transform_points
from dwskin.weights import WeightParams

#: bytes of float32 positions skinned at once, and at most CHUNK_FRAMES frames (the kernels'
#: frame block): large enough to amortise the kernels' per-call work on the vertices, small
#: enough that memory stays flat whatever the frame count
CHUNK_BYTES = 96 * 1024 * 1024
CHUNK_FRAMES = 64


def chunk_frames(frames: int, vertices: int) -> list[slice]:
    """Consecutive frame slices of at most CHUNK_FRAMES frames and about CHUNK_BYTES of positions."""
    return frame_chunks(frames, vertices, min(CHUNK_BYTES, CHUNK_FRAMES * 12 * max(1, vertices)))


def chunk_rows(frames: float, vertices: int) -> int:
    """Frames in the first (largest) chunk of a clip of ``frames`` frames (a count too large for
    an int too): no chunk holds more than CHUNK_FRAMES, so only that many are sliced."""
    return chunk_frames(int(min(max(frames, 1), CHUNK_FRAMES)), vertices)[0].stop


@dataclass
class Limb:
    """The collapse metric's view of one twist joint: slabs, and the bone chain per frame.

    ``owners`` (2,) are the nodes whose bones the two segments are (parent p, twist joint c);
    ``rigid_segments`` (2,) whether that segment's line moves with its owner rigidly in every
    frame (an unscaled owner, its end fixed in it): then a vertex that follows the owner alone
    keeps its rest radius (:func:`dwskin.metrics.measures.with_fixed_radii`).
    """

    name: str
    slabs: LimbSlabs
    chain: np.ndarray  # (f, 3, 3) posed p, c, cc
    parent_length: float
    owners: np.ndarray
    rigid_segments: np.ndarray


@dataclass
class Plan:
    """Everything a bake or a comparison needs before skinning: asset, rig, clip, times, pose,
    motion, rest."""

    asset: Asset
    rig: Rig
    clip: Animation
    clip_name: str
    times: np.ndarray
    pose: Pose
    motion: Motion
    rest: list  # per primitive (n, 3) float32 world-space rest-pose positions
    rest_normals: list
    fps: float = DEFAULT_FPS
    limbs: list[Limb] = field(default_factory=list)
    twist_target_deg: np.ndarray | None = None


def plan_clip(asset: Asset, clip: str, fps: float = DEFAULT_FPS, joints: list[str] | None = None,
              params: WeightParams | None = None, duration: float = CLIP_DEFAULTS["duration"],
              keys: int = CLIP_DEFAULTS["keys"], rotation: bool = True) -> Plan:
    """Resolve the clip, sample it at ``start + k / fps``, pose the asset and classify the motion.

    ``rotation=False`` skips curvature and rotation weights when no method uses them
    (:func:`dwskin.methods.uses_rotation_weights`).
    """
    check_positive(fps, "--fps")
    rig = build_rig(asset, joints, params, rotation=rotation)
    tj = rig.twist_joints
    if clip in CLIP_NAMES and not tj:
        names = ", ".join(dict.fromkeys(asset.nodes[j].name for s in asset.skins for j in s.joints))
        from dwskin.twist import none_found_note  # why: the zero-length bones skipped, if any
        raise OptionError(f"clip {clip} turns twist joints, and none was found by name or limb chain"
                          f"{none_found_note(asset, rig.rest_global)}",
                          path=asset.path, hint=f"name one with --joint; the joints are: {names}")
    animation = resolve_clip(asset, clip, [t.joint for t in tj], {t.joint: t.axis_local for t in tj},
                             duration=duration, keys=keys)
    # a rigged file's helper joints follow their twist joint in any clip (dwskin.twist_helpers)
    animation = with_recorded_helpers(asset, animation)
    times = frame_times(animation.start, animation.end, fps)
    posed = pose(asset, animation, times)
    motion = analyse_motion(rig, posed)
    rest_pose = pose(asset, None, np.zeros(1))
    rest = rest_frame(asset, rest_pose)
    plan = Plan(asset, rig, animation, clip, times, posed, motion,
                [p for p, _ in rest], [n for _, n in rest], float(fps))
    plan.limbs = [limb_of(asset, t, posed.world, rest_pose.world, plan.rest) for t in tj]
    plan.twist_target_deg = procedural_twist_angles(animation, times)
    return plan


def limb_of(asset: Asset, tj, world: np.ndarray, rest_world: np.ndarray, rest: list[np.ndarray]) -> Limb:
    """The collapse metric's view of twist joint ``tj``: slabs from the parent joint to the
    child's child (or one parent length past the joint), and its bone chain per frame.

    world (f, N, 4, 4) and rest_world (1, N, 4, 4) global matrices; rest: per primitive of
    ``asset`` its (n, 3) world-space rest positions (:func:`dwskin.deform.rest_frame`).
    """
    rest_chain = _chain(rest_world, tj, None)
    length = float(np.linalg.norm(rest_chain[0, 1] - rest_chain[0, 0]))
    chain = _chain(world, tj, length)
    rest_chain = _chain(rest_world, tj, length)
    masks = limb_masks(asset, asset.primitives, tj)
    points = np.concatenate(rest).astype(np.float64)
    owners = np.array([tj.parent, tj.joint])
    rigid = np.array([_moves_rigidly(world[:, o], rest_world[0, o], chain[:, s:s + 2],
                                     rest_chain[0, s:s + 2]) for s, o in enumerate(owners)])
    return Limb(tj.name, limb_slabs(points, rest_chain[0], np.concatenate(masks)), chain, length, owners, rigid)


#: relative tolerance of :func:`_moves_rigidly` (rotations from float32 keys are orthonormal to ~1e-7)
RIGID_LINE_TOLERANCE = 1e-6


def _moves_rigidly(world: np.ndarray, rest_world: np.ndarray, ends: np.ndarray, rest_ends: np.ndarray) -> bool:
    """Whether ``R_f = world[f] · rest_world⁻¹`` is a rotation plus translation in every frame and
    carries the segment's rest ends (2, 3) onto its posed ends (f, 2, 3)."""
    try:
        rel = world @ np.linalg.inv(rest_world)
    except np.linalg.LinAlgError:
        return False
    a = rel[:, :3, :3]
    if np.abs(np.swapaxes(a, 1, 2) @ a - np.eye(3)).max(initial=0.0) > RIGID_LINE_TOLERANCE:
        return False
    moved = np.einsum("fij,kj->fki", a, rest_ends) + rel[:, None, :3, 3]
    scale = max(float(np.linalg.norm(rest_ends[1] - rest_ends[0])), 1e-30)
    return bool(np.abs(moved - ends).max(initial=0.0) <= RIGID_LINE_TOLERANCE * scale)


def _chain(world: np.ndarray, tj, length: float | None) -> np.ndarray:
    """(f, 3, 3) world positions of p, c and cc (a leaf's cc lies one parent length along its axis)."""
    p = world[:, tj.parent, :3, 3]
    c = world[:, tj.joint, :3, 3]
    if tj.axis_child >= 0:
        cc = world[:, tj.axis_child, :3, 3]
    else:
        if length is None:
            length = float(np.linalg.norm(c[0] - p[0]))
        step = np.linalg.norm(world[0, tj.joint, :3, :3] @ tj.axis_local)
        cc = transform_points(world[:, tj.joint], np.asarray(tj.axis_local) * length / max(step, 1e-30))
    return np.stack([p, c, cc], axis=1)
