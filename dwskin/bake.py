"""Bake a clip: frames → per-frame .glb, baked.glb, positions.npy and manifest.json (SPEC §3).

The output folder is built under a temporary name and renamed when complete, so a failed or
interrupted run leaves nothing behind. Frames are skinned in chunks and streamed to disk
(``positions.npy`` appended chunk by chunk after its header, ``baked.glb`` through a streamed
BIN chunk), so memory does not grow with the number of frames.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from dwskin import __version__
from dwskin.animation import frame_times
from dwskin.asset import Animation, Asset
from dwskin.atomic import atomic_directory
from dwskin.clips import DEFAULTS as CLIP_DEFAULTS
from dwskin.clips import CLIP_NAMES, procedural_twist_angles, resolve_clip
from dwskin.deform import METHODS, Motion, analyse_motion, parse_choices, parse_methods, rest_frame, skin_chunk
from dwskin.errors import OptionError
from dwskin.gltf_io import load_asset
from dwskin.gltf_write import BakedGlbWriter, read_frame_source, write_frame_glb
from dwskin.jsonio import readable_json
from dwskin.kernel_switch import one_kernel_thread
from dwskin.metrics import (LimbSlabs, RigidPoints, RigidSplit, collapse_ratio, enclosed_volume_frames, frame_steps,
                            largest_differences, limb_slabs, lbs_volume_form, pop, rigid_faces, rigid_points,
                            split_steps, split_volume, with_fixed_radii)
from dwskin.poses import Pose, joint_matrices, pose
from dwskin.rig import Rig, build_rig
from dwskin.skinning import frame_chunks
from dwskin.transforms import transform_points
from dwskin.twist import descendants, subtree_skin_indices
from dwskin.weights import WeightParams, single_influence
from dwskin.weld import first_copies

OUTPUTS = ("frames", "baked", "positions")
#: the methods that read rotation weights (the others need no curvature)
ROTATION_METHODS = ("dw", "dw-blend", "dw-twist")
#: bytes of float32 positions skinned at once, and at most CHUNK_FRAMES frames (the kernels'
#: frame block): large enough to amortise the kernels' per-call work on the vertices, small
#: enough that memory stays flat whatever the frame count
CHUNK_BYTES = 96 * 1024 * 1024
CHUNK_FRAMES = 64


def chunk_frames(frames: int, vertices: int) -> list[slice]:
    """Consecutive frame slices of at most CHUNK_FRAMES frames and about CHUNK_BYTES of positions."""
    return frame_chunks(frames, vertices, min(CHUNK_BYTES, CHUNK_FRAMES * 12 * max(1, vertices)))
DEFAULT_FPS = 30.0


def parse_outputs(text: str | list[str]) -> list[str]:
    """``"frames,positions"`` → the names in :data:`OUTPUTS` order."""
    return parse_choices(text, OUTPUTS, "output")


def default_outdir(input_path: str | Path) -> Path:
    """``INPUT-stem.bake`` in the current folder (the input's folder may be read-only)."""
    return Path.cwd() / f"{Path(input_path).stem}.bake"


@dataclass
class Limb:
    """The collapse metric's view of one twist joint: slabs, and the bone chain per frame.

    ``owners`` (2,) are the nodes whose bones the two segments are (parent p, twist joint c);
    ``rigid_segments`` (2,) whether that segment's line moves with its owner rigidly in every
    frame (an unscaled owner, its end fixed in it): then a vertex that follows the owner alone
    keeps its rest radius (:func:`dwskin.metrics.with_fixed_radii`).
    """

    name: str
    slabs: LimbSlabs
    chain: np.ndarray  # (f, 3, 3) posed p, c, cc
    parent_length: float
    owners: np.ndarray
    rigid_segments: np.ndarray


@dataclass
class Plan:
    """Everything a bake needs before skinning: asset, rig, clip, times, pose, motion, rest."""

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


def plan_bake(asset: Asset, clip: str, fps: float = DEFAULT_FPS, joints: list[str] | None = None,
              params: WeightParams | None = None, duration: float = CLIP_DEFAULTS["duration"],
              keys: int = CLIP_DEFAULTS["keys"], rotation: bool = True) -> Plan:
    """Resolve the clip, sample it at ``start + k / fps``, pose the asset and classify the motion.

    ``rotation=False`` skips curvature and rotation weights when no method uses them.
    """
    if not (np.isfinite(fps) and fps > 0):
        raise OptionError(f"--fps {fps}: must be a positive number")
    rig = build_rig(asset, joints, params, rotation=rotation)
    tj = rig.twist_joints
    if clip in CLIP_NAMES and not tj:
        names = ", ".join(dict.fromkeys(asset.nodes[j].name for s in asset.skins for j in s.joints))
        raise OptionError(f"clip {clip} turns twist joints, and none was found by name or limb chain",
                          path=asset.path, hint=f"name one with --joint; the joints are: {names}")
    animation = resolve_clip(asset, clip, [t.joint for t in tj], {t.joint: t.axis_local for t in tj},
                             duration=duration, keys=keys)
    times = frame_times(animation.start, animation.end, fps)
    posed = pose(asset, animation, times)
    motion = analyse_motion(rig, posed)
    rest_pose = pose(asset, None, np.zeros(1))
    rest = rest_frame(rig, rest_pose)
    plan = Plan(asset, rig, animation, clip, times, posed, motion,
                [p for p, _ in rest], [n for _, n in rest], float(fps))
    plan.limbs = [_limb(plan, rest_pose, i) for i in range(len(tj))]
    plan.twist_target_deg = procedural_twist_angles(animation, times)
    return plan


def _limb(plan: Plan, rest_pose: Pose, i: int) -> Limb:
    """Slabs from the parent joint to the child's child (or one parent length past the joint)."""
    rig, tj = plan.rig, plan.rig.twist_joints[i]
    asset = rig.asset
    rest_chain = _chain(rest_pose.world, tj, None)
    length = float(np.linalg.norm(rest_chain[0, 1] - rest_chain[0, 0]))
    chain = _chain(plan.pose.world, tj, length)
    rest_chain = _chain(rest_pose.world, tj, length)
    masks = []
    for pr in rig.primitives:
        skin = asset.skins[pr.prim.skin]
        member = np.zeros(len(skin.joints), dtype=bool)
        member[subtree_skin_indices(asset, skin.joints, tj.joint)] = True
        member[skin.joints == tj.parent] = True
        share = np.sum(np.where(member[pr.prim.joints], pr.prim.weights, 0.0), axis=1)
        masks.append(share > 0.5)
    rest = np.concatenate(plan.rest).astype(np.float64)
    owners = np.array([tj.parent, tj.joint])
    rigid = np.array([_moves_rigidly(plan.pose.world[:, o], rest_pose.world[0, o], chain[:, s:s + 2],
                                     rest_chain[0, s:s + 2]) for s, o in enumerate(owners)])
    return Limb(tj.name, limb_slabs(rest, rest_chain[0], np.concatenate(masks)), chain, length, owners, rigid)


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


def frame_records(plan: Plan, methods: list[str]) -> list[dict]:
    """The manifest's per-frame entries: time, files, and per twist joint its class and angles."""
    m = plan.motion
    records = []
    for k, t in enumerate(plan.times):
        joints = []
        for i, tj in enumerate(plan.rig.twist_joints):
            joints.append({
                "joint": int(tj.joint), "name": tj.name, "class": str(m.classes[k, i]),
                "swing_deg": round(float(np.degrees(m.swing[k, i])), 6),
                "twist_deg": round(float(np.degrees(m.twist[k, i])), 6),
                "dw_weights": "rotation" if m.use_rotation[k, i] else "original",
                "dw_blend_factor": round(float(m.blend[k, i]), 6),
            })
        record = {"index": k, "time": round(float(t), 9),
                  "files": {meth: f"{meth}/frames/frame_{k:04d}.glb" for meth in methods}, "joints": joints}
        if plan.twist_target_deg is not None:
            record["clip_twist_deg"] = round(float(plan.twist_target_deg[k]), 6)
        records.append(record)
    return records


@dataclass
class MeshMeasures:
    """What the volume and the steps of one primitive need, from its rest mesh and a method's weights.

    volume_faces : (m, 3) int32   the welded mesh's faces on each welded vertex's first copy
                                  (SPEC §4: closed over seams whatever the copies' weights, and
                                  indexing the skinned positions directly)
    single : (n,) int64 or None   the skin joint each vertex follows alone (:func:`single_joints`),
                                  −1 for none; None when that does not hold for the method
    split : RigidSplit or None    the faces on one joint in closed form, under ``lbs`` with the
                                  cubic form of the others (:func:`dwskin.metrics.lbs_volume_form`)
    steps : RigidPoints or None   the vertices on one joint, for :func:`dwskin.metrics.split_steps`
    """

    volume_faces: np.ndarray
    single: np.ndarray | None
    split: RigidSplit | None
    steps: RigidPoints | None


def mesh_measures(prim, method: str, single: np.ndarray | None) -> MeshMeasures:
    """:class:`MeshMeasures` of a primitive under ``method``, ``single`` from :func:`single_joints`."""
    faces = first_copies(prim.weld_inverse)[prim.weld_inverse[prim.faces]].astype(np.int32)
    if single is None:
        return MeshMeasures(faces, None, None, None)
    split = rigid_faces(prim.positions, faces, single)
    if method == "lbs":  # its positions are LBS of the file's weights: the other faces' cubic form
        split.lbs = lbs_volume_form(prim.positions, prim.joints, prim.weights, split.faces)
    return MeshMeasures(faces, single, split, rigid_points(prim.positions, single))


def pattern_volume_forms(plan: Plan, pr, split: RigidSplit) -> tuple[list, np.ndarray] | None:
    """``dw``'s volume as cubic forms: ([LbsVolume per weight-set pattern], (f,) the pattern of each frame).

    A ``dw`` frame is LBS with, per vertex, the rotation weights where a twist region that uses
    them in that frame holds it, else the file's (``motion.use_rotation``, as the skinning
    chooses them), so each pattern's non-rigid faces have the cubic form of those weights.
    None when a pattern's form is not worth building (:func:`dwskin.metrics.lbs_volume_form`).
    """
    use = plan.motion.use_rotation
    if use.shape[1] == 0:
        states, pattern = np.zeros((1, 0), bool), np.zeros(len(use), np.int64)
    else:
        states, pattern = np.unique(use, axis=0, return_inverse=True)
    forms = []
    for state in states:
        choose = (pr.regions & state[None, :]).any(axis=1)[:, None]
        form = lbs_volume_form(pr.prim.positions, np.where(choose, pr.rot_joints, pr.prim.joints),
                               np.where(choose, pr.rot_weights, pr.prim.weights), split.faces)
        if form is None:
            return None
        forms.append(form)
    return forms, np.asarray(pattern).reshape(-1)


def asset_measures(asset: Asset, method: str) -> list[MeshMeasures]:
    """:func:`mesh_measures` of every primitive from the asset alone: for ``lbs`` and ``dqs``, which
    read no rotation weights (so this runs while the clip is planned)."""
    return [mesh_measures(p, method, single_joints(p, method)) for p in asset.primitives]


class MetricsAccumulator:
    """Per-frame metrics of one method, filled chunk by chunk (SPEC §4).

    ``measures`` (per primitive, :func:`asset_measures`) when made beforehand, else made here.
    """

    def __init__(self, plan: Plan, method: str = "lbs", measures: list[MeshMeasures] | None = None):
        self.plan = plan
        f = len(plan.times)
        if measures is None:
            measures = [mesh_measures(pr.prim, method, _single_joints(plan, pr, method)) for pr in plan.rig.primitives]
        self.volume_faces = [m.volume_faces for m in measures]
        self.offsets = plan.asset.vertex_offsets()
        self.splits = [m.split for m in measures]
        self.step_splits = [m.steps for m in measures]
        self.patterns = [pattern_volume_forms(plan, pr, m.split) if method == "dw" and m.split is not None else None
                         for pr, m in zip(plan.rig.primitives, measures)]
        # the node each vertex follows alone (−1: none), over all primitives
        nodes = np.concatenate([np.full(pr.prim.vertex_count, -1) if m.single is None else
                                np.where(m.single >= 0, plan.asset.skins[pr.prim.skin].joints[np.maximum(m.single, 0)], -1)
                                for pr, m in zip(plan.rig.primitives, measures)])
        self.slabs = [_fixed_radii(limb, nodes) for limb in plan.limbs]
        self.rest_volume = float(sum(enclosed_volume_frames(r[None], faces)[0]
                                     for r, faces in zip(plan.rest, self.volume_faces)))
        self.collapse = np.ones((len(plan.limbs), f))
        self.where = np.zeros((len(plan.limbs), f))
        self.volume = np.ones(f)
        self.steps = np.zeros(f)
        self.bend_distance = np.zeros((len(plan.limbs), f))
        self._last: np.ndarray | None = None

    def add(self, frames: slice, positions: np.ndarray, bend_distance: np.ndarray | None = None) -> None:
        """Metrics of the frames ``frames``: positions (fc, V, 3) of all primitives concatenated;
        ``bend_distance`` (T, fc) from :func:`bend_distances` for the methods compared with lbs."""
        for i, limb in enumerate(self.plan.limbs):
            self.collapse[i, frames], self.where[i, frames] = collapse_ratio(positions, limb.chain[frames],
                                                                            self.slabs[i])
        vol = 0.0
        steps = np.zeros(frames.stop - frames.start)
        # the joint matrices of the frame before this chunk (frame 0's for the first) and of the chunk
        world = self.plan.pose.world[max(frames.start - 1, 0):frames.stop]
        if frames.start == 0:
            world = np.concatenate([world[:1], world])
        for pr, a, b, faces, split, points, patterns in zip(self.plan.rig.primitives, self.offsets[:-1],
                                                            self.offsets[1:], self.volume_faces, self.splits,
                                                            self.step_splits, self.patterns):
            last = None if self._last is None else self._last[a:b]
            if split is None:
                vol = vol + enclosed_volume_frames(positions[:, a:b], faces)
                steps = np.maximum(steps, frame_steps(positions[:, a:b], last))
                continue
            mats = joint_matrices(world, self.plan.asset.skins[pr.prim.skin])
            if patterns is None:
                vol = vol + split_volume(split, positions[:, a:b], mats[1:])
            else:
                forms, pattern = patterns
                part, here = np.empty(len(steps)), pattern[frames]
                for q in np.unique(here):
                    sel = np.flatnonzero(here == q)
                    part[sel] = split_volume(split, None, mats[1:][sel], lbs=forms[q])
                vol = vol + part
            steps = np.maximum(steps, split_steps(points, positions[:, a:b], last, mats))
        self.volume[frames] = vol / self.rest_volume if abs(self.rest_volume) > 1e-30 else 1.0
        self.steps[frames] = steps
        self._last = positions[-1].copy()  # the chunk's buffer is filled again before the next add
        if bend_distance is not None:
            self.bend_distance[:, frames] = bend_distance

    def summary(self, method: str) -> dict:
        plan = self.plan
        out: dict = {"collapse": {}, "volume_ratio": {}, "pop": {}}
        for i, limb in enumerate(plan.limbs):
            k = int(np.argmin(self.collapse[i]))
            out["collapse"][limb.name] = {
                "min": _r(self.collapse[i, k]), "frame": k,
                "where": _r(self.where[i, k]),
                "where_fraction_of_parent_bone": _r(self.where[i, k] / limb.parent_length) if limb.parent_length else 0.0,
                "per_frame": [_r(x) for x in self.collapse[i]],
            }
        out["volume_ratio"] = {"min": _r(self.volume.min()), "max": _r(self.volume.max()),
                               "per_frame": [_r(x) for x in self.volume]}
        worst, ratios = pop(self.steps)
        out["pop"] = {"max": _r(worst), "frame": int(np.argmax(ratios)) if ratios.size else 0,
                      "per_frame": [_r(x) for x in ratios]}
        if method != "lbs" and method != "dqs":
            bends = plan.motion.classes == "bend"
            per_joint = {limb.name: _r(float(self.bend_distance[i][bends[:, i]].max()) if bends[:, i].any() else 0.0)
                         for i, limb in enumerate(plan.limbs)}
            out["bend_fidelity"] = {"max": max(per_joint.values(), default=0.0), "per_joint": per_joint,
                                    "bend_frames": int(bends.any(axis=1).sum())}
        return out


def region_vertices(plan: Plan) -> list[np.ndarray]:
    """Per twist joint, the indices (into all primitives' vertices side by side) of its region."""
    return [np.flatnonzero(np.concatenate([pr.regions[:, i] for pr in plan.rig.primitives]))
            for i in range(len(plan.rig.twist_joints))]


def bend_distances(positions: np.ndarray, lbs_positions: np.ndarray, regions: list[np.ndarray],
                   bends: np.ndarray) -> np.ndarray:
    """(T, fc) per twist joint and frame the largest distance between ``positions`` and
    ``lbs_positions`` (fc, V, 3) over the joint's region, in the frames where ``bends`` (fc, T)
    classifies that joint's motion as a bend (bend fidelity, SPEC §4); 0 in the others."""
    out = np.zeros((len(regions), len(positions)))
    for i, region in enumerate(regions):
        frames = np.flatnonzero(bends[:, i])
        out[i, frames] = largest_differences(positions, lbs_positions, frames, region)
    return out


def _r(x: float) -> float:
    x = float(x)
    return round(x, 6) if np.isfinite(x) else 0.0


def bake(input_path: str | Path, clip: str, methods: list[str] | str = ("lbs",), fps: float = DEFAULT_FPS,
         outdir: str | Path | None = None, outputs: list[str] | str = OUTPUTS, joints: list[str] | None = None,
         params: WeightParams | None = None, duration: float = CLIP_DEFAULTS["duration"],
         keys: int = CLIP_DEFAULTS["keys"], force: bool = False,
         progress: Callable[[int, int], None] | None = None) -> dict:
    """Bake ``clip`` of ``input_path`` with each method into ``outdir``; returns the manifest.

    Parameters
    ----------
    input_path : path of a skinned .glb / .gltf
    clip : procedural name (``twist180``…), an animation name, ``anim:INDEX`` or a clip .json
    methods : subset of :data:`dwskin.deform.METHODS`
    fps : frames per second; frames at ``start + k / fps``, both ends included
    outdir : the output folder (default :func:`default_outdir`); replaced only with ``force``
    outputs : subset of ``frames``, ``baked``, ``positions``
    progress : called as ``progress(done, total)`` with frames finished over all methods, per chunk
    """
    methods = parse_methods(methods)
    outputs = parse_outputs(outputs)
    input_path = Path(input_path)
    outdir = Path(outdir) if outdir is not None else default_outdir(input_path)
    # refuse an existing output before any work is done
    from dwskin.atomic import check_output

    check_output(outdir, force, protect=[input_path])
    asset = load_asset(input_path)
    need_lbs = any(m in ROTATION_METHODS for m in methods)
    # two helper threads beside the main one: the welds (the volume metric's mesh, and the
    # rotation weights') and, for the methods that read no rotation weights, the metrics' mesh
    # measures are made while the clip is planned; then each method's metrics are prepared
    # while the first frames are skinned
    prepare = ThreadPoolExecutor(max_workers=2, thread_name_prefix="dwskin-prepare")
    # every parallel numba kernel of the bake runs on one thread, as on the helper threads: a
    # parallel region waits for its slowest thread, and one sharing its core with the other
    # work turns a 6 ms pass into 25-35 ms (the skinning splits its tiles over threads itself)
    try:
        with one_kernel_thread():
            for prim in asset.primitives:
                prepare.submit(getattr, prim, "weld_inverse")  # cached on the primitive; an error resurfaces there
            early = {m: prepare.submit(_one_kernel_thread, asset_measures, asset, m)
                     for m in methods if m not in ROTATION_METHODS}
            plan = plan_bake(asset, clip, fps, joints, params, duration, keys, rotation=need_lbs)
            with_normals, _ = _normals_wanted(plan, outputs)
            buffers = ChunkBuffers.allocated(asset, len(plan.times), with_normals, need_lbs)
            metrics = {m: prepare.submit(_one_kernel_thread, _metrics_for, plan, m, early.get(m)) for m in methods}
            return _bake_planned(plan, input_path, clip, methods, fps, outdir, outputs, duration, keys, force,
                                 progress, need_lbs, buffers, metrics)
    finally:
        prepare.shutdown(wait=True, cancel_futures=True)


def _one_kernel_thread(fn, *args):
    """``fn(*args)`` with parallel numba kernels on one thread: it runs beside the main thread's work."""
    with one_kernel_thread():
        return fn(*args)


def _metrics_for(plan: Plan, method: str, measures: Future | None) -> "MetricsAccumulator":
    """:class:`MetricsAccumulator` of ``method``, with ``measures`` when they were made beforehand."""
    return MetricsAccumulator(plan, method, None if measures is None else measures.result())


def _bake_planned(plan: Plan, input_path: Path, clip: str, methods: list[str], fps: float, outdir: Path,
                  outputs: list[str], duration: float, keys: int, force: bool, progress, need_lbs: bool,
                  buffers: ChunkBuffers, metrics: dict[str, Future]) -> dict:
    """:func:`bake` once the clip is planned, into ``buffers``; ``metrics`` gives each method's
    :class:`MetricsAccumulator`."""
    asset = plan.asset
    source = read_frame_source(input_path) if ("frames" in outputs or "baked" in outputs) else None
    f = len(plan.times)
    manifest = {
        "dwskin": __version__,
        "outdir": str(outdir),
        "input": {"file": input_path.name, "sha256": asset.sha256},
        "clip": {"name": clip, "start": _r(plan.clip.start), "end": _r(plan.clip.end),
                 "duration": _r(plan.clip.end - plan.clip.start), "frames": f},
        "methods": methods,
        "fps": float(fps),
        "outputs": outputs,
        "parameters": {**plan.rig.params.to_json(), "rotation_weights": plan.rig.source,
                       "bend_tolerance_deg": 0.5, "twist_tolerance_deg": 0.5,
                       "duration": duration, "keys": keys},
        "primitives": [{"node": p.node, "mesh": p.mesh, "primitive": p.primitive,
                        "vertex_offset": int(o), "vertex_count": p.vertex_count}
                       for p, o in zip(asset.primitives, asset.vertex_offsets()[:-1])],
        "twist_joints": [tj.to_json() for tj in plan.rig.twist_joints],
        "regions": plan.rig.info,
        "frames": frame_records(plan, methods),
        "metrics": {},
    }
    counter = {"done": 0, "total": f * len(methods)}
    with atomic_directory(outdir, force, protect=[input_path]) as tmp:
        for method in methods:
            acc = _bake_method(plan, method, tmp / method, outputs, source, need_lbs and method != "lbs",
                               counter, progress, buffers, metrics[method])
            manifest["metrics"][method] = acc.summary(method)
        (tmp / "manifest.json").write_text(readable_json(manifest) + "\n")
    return manifest


class PositionsWriter:
    """``positions.npy`` written as it is computed: the .npy header, then each chunk appended.

    Appending to a plain file keeps resident memory flat (a memmap's written pages count as
    the process's own until they are evicted). Each chunk is written on a thread of its own
    (the copy into the page cache releases the GIL), so the caller measures the chunk while it
    is written; :meth:`wait` before its buffer is filled again.
    """

    def __init__(self, path: Path, shape: tuple[int, int, int]):
        self.file = open(path, "wb")
        np.lib.format.write_array_header_1_0(self.file, {"descr": "<f4", "fortran_order": False, "shape": shape})
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="dwskin-positions")
        self._pending: Future | None = None

    def write(self, chunk: np.ndarray) -> None:
        """Start appending ``chunk`` (fc, V, 3); it must stay unchanged until :meth:`wait` returns."""
        self.wait()
        self._pending = self._thread.submit(np.ascontiguousarray(chunk, dtype="<f4").tofile, self.file)

    def wait(self) -> None:
        """Block until the last chunk is in the file (a write's error is raised here)."""
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def close(self) -> None:
        try:
            self.wait()
        finally:
            self._thread.shutdown(wait=True)
            self.file.close()


@dataclass
class ChunkBuffers:
    """The arrays every chunk of a bake is skinned into, reused from chunk to chunk and method to method.

    positions, normals : per primitive (rows, n, 3) float32 (normals None where not needed)
    joined : (rows, V, 3) float32 all primitives side by side (None for one primitive)
    lbs : per primitive (rows, n, 3) float32 for the lbs positions bend fidelity compares with, or None
    """

    positions: list[np.ndarray]
    normals: list[np.ndarray | None]
    joined: np.ndarray | None
    lbs: list[np.ndarray] | None

    @classmethod
    def allocated(cls, asset: Asset, frames: int, with_normals: bool, with_lbs: bool) -> "ChunkBuffers":
        """Buffers for the largest chunk of ``frames`` frames (:func:`chunk_frames`).

        Not touched beforehand: the first chunk's skinning faults their pages in on both cores
        (a helper thread touching them measured slower, the cores being busy then). One set:
        a second one, skinned while the first is written, measured no faster (its pages cost
        what the overlap gains; both passes stream memory).
        """
        rows = chunk_frames(max(1, frames), asset.vertex_count)[0].stop
        prims = asset.primitives

        def block(n):
            return np.empty((rows, n, 3), np.float32)

        return cls([block(p.vertex_count) for p in prims],
                   [block(p.vertex_count) if with_normals and p.normals is not None else None for p in prims],
                   block(asset.vertex_count) if len(prims) > 1 else None,
                   [block(p.vertex_count) for p in prims] if with_lbs else None)


def _normals_wanted(plan: Plan, outputs: list[str]) -> tuple[bool, bool]:
    """(skin the normals, write them into baked.glb): frames always carry normals, baked.glb when
    every primitive has them."""
    for_baked = "baked" in outputs and baked_has_normals(plan)
    return "frames" in outputs or for_baked, for_baked


def _bake_method(plan: Plan, method: str, folder: Path, outputs: list[str], source, need_lbs: bool,
                 counter: dict, progress, buffers: ChunkBuffers, metrics: Future) -> MetricsAccumulator:
    """Skin every frame with ``method`` in chunks; stream them to ``folder``; return the metrics.

    Every chunk is skinned into ``buffers``; ``metrics`` gives the method's empty
    :class:`MetricsAccumulator` (made on a helper thread while the first chunk is skinned).
    """
    asset = plan.asset
    f = len(plan.times)
    folder.mkdir()
    if "frames" in outputs:
        (folder / "frames").mkdir()
    with_normals, normals_for_baked = _normals_wanted(plan, outputs)
    positions = (PositionsWriter(folder / "positions.npy", (f, asset.vertex_count, 3))
                 if "positions" in outputs else None)
    baked = (BakedGlbWriter(folder / "baked.glb", asset.primitives, plan.rest, f, plan.fps,
                            rest_normals=plan.rest_normals if normals_for_baked else None,
                            materials_source=source, animation_name=f"{plan.clip_name} ({method})")
             if "baked" in outputs else None)
    # each chunk is written on a thread (positions.npy) while it is measured here
    regions = region_vertices(plan) if need_lbs else None
    try:
        for frames in chunk_frames(f, asset.vertex_count):
            start, fc = frames.start, frames.stop - frames.start
            into = [(p[:fc], None if (n is None or not with_normals) else n[:fc])
                    for p, n in zip(buffers.positions, buffers.normals)]
            if positions is not None:
                positions.wait()  # the write that read these buffers is done
            chunk = skin_chunk(plan.rig, plan.pose, plan.motion, method, frames, with_normals=with_normals, out=into)
            # bend fidelity compares with lbs in the frames classified as bends, only there
            bends = plan.motion.classes[frames] == "bend"
            lbs_chunk = (skin_chunk(plan.rig, plan.pose, plan.motion, "lbs", frames, with_normals=False,
                                    out=[(p[:fc], None) for p in buffers.lbs]) if need_lbs and bends.any() else None)
            everything = concatenated(chunk, None if buffers.joined is None else buffers.joined[:fc])
            if positions is not None:
                positions.write(everything)
            bend = None if lbs_chunk is None else bend_distances(everything, concatenated(lbs_chunk), regions, bends)
            metrics.result().add(frames, everything, bend)
            for k in range(frames.stop - frames.start):
                pk = [p[k] for p, _ in chunk]
                nk = [None if n is None else n[k] for _, n in chunk]
                if "frames" in outputs:
                    write_frame_glb(folder / "frames" / f"frame_{start + k:04d}.glb", asset.primitives, pk, nk,
                                    materials_source=source)
                if baked is not None:
                    baked.add_frame(pk, nk if normals_for_baked else None)
            counter["done"] += frames.stop - frames.start
            if progress is not None:
                progress(counter["done"], counter["total"])
        if baked is not None:
            baked.close()
    except BaseException:
        if baked is not None:
            baked.abort()
        raise
    finally:
        if positions is not None:
            positions.close()
    return metrics.result()


def single_joints(prim, method: str, rot: tuple[np.ndarray, np.ndarray] | None = None,
                  nested_twists: bool = False) -> np.ndarray | None:
    """(n,) the skin joint each vertex of a primitive follows alone under ``method``, −1 for none.

    A vertex with one influence of weight 1 in every weight set the method reads moves by
    exactly that joint's matrix under every method here: ``lbs`` and ``dqs`` read the file's
    weights alone; ``dw``, ``dw-blend`` and ``dw-twist`` also the rotation weights ``rot``
    (joints, weights), when they differ. None where that does not hold for every such vertex:
    a morphed primitive (its rest shape changes per frame), or ``dw-twist`` with one twist
    joint below another (``nested_twists``: the twists are applied one after the other about
    the swing pose's axes).
    """
    if prim.targets or (method == "dw-twist" and nested_twists):
        return None
    a = single_influence(prim.joints, prim.weights)
    if method in ("lbs", "dqs") or rot is None or (rot[0] is prim.joints and rot[1] is prim.weights):
        return a
    return np.where(a == single_influence(*rot), a, -1)


def _single_joints(plan: Plan, pr, method: str) -> np.ndarray | None:
    """:func:`single_joints` of a rigged primitive."""
    joints = [tj.joint for tj in plan.rig.twist_joints]
    nested = any(j != k and k in descendants(plan.asset, j) for j in joints for k in joints)
    return single_joints(pr.prim, method, (pr.rot_joints, pr.rot_weights), nested)


def _fixed_radii(limb: Limb, single_node: np.ndarray) -> LimbSlabs:
    """The limb's slabs with the vertices that keep their rest radius counted once (see :class:`Limb`)."""
    sl = limb.slabs
    fixed = limb.rigid_segments[sl.segment] & (single_node[sl.vertices] == limb.owners[sl.segment])
    return with_fixed_radii(sl, fixed)


def concatenated(chunk: list, out: np.ndarray | None = None) -> np.ndarray:
    """(fc, V, 3) positions of all primitives side by side (no copy for a single primitive), into ``out``."""
    return chunk[0][0] if len(chunk) == 1 else np.concatenate([p for p, _ in chunk], axis=1, out=out)


def baked_has_normals(plan: Plan) -> bool:
    return all(n is not None for n in plan.rest_normals)


def bake_positions(path: str | Path, clip: str, method: str = "lbs", fps: float = DEFAULT_FPS,
                   joints: list[str] | None = None) -> np.ndarray:
    """(f, V, 3) float32 skinned positions of every frame, in ``positions.npy`` order, in memory."""
    asset = load_asset(path)
    plan = plan_bake(asset, clip, fps, joints, rotation=method in ROTATION_METHODS)
    chunk = skin_chunk(plan.rig, plan.pose, plan.motion, parse_methods([method])[0],
                       slice(0, len(plan.times)), with_normals=False)
    return np.concatenate([p for p, _ in chunk], axis=1)


__all__ = ["bake", "bake_positions", "plan_bake", "parse_outputs", "OUTPUTS", "METHODS", "Plan"]
