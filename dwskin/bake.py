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
from dwskin.atomic import atomic_directory, check_output, protected_files, start_writeback
from dwskin.bake_metrics import MetricsAccumulator, asset_measures, bend_distances, region_vertices
from dwskin.clips import DEFAULTS as CLIP_DEFAULTS
from dwskin.clips import CLIP_NAMES, procedural_twist_angles, resolve_clip
from dwskin.deform import METHODS, Motion, analyse_motion, parse_choices, parse_methods, rest_frame, skin_chunk
from dwskin.errors import OptionError
from dwskin.estimate import check_bake
from dwskin.gltf import BakedGlbWriter, frame_source, load_asset, write_frame_glb
from dwskin.jsonio import readable_json, rounded
from dwskin.kernel_switch import one_kernel_thread
from dwskin.metrics import LimbSlabs, limb_slabs
from dwskin.poses import Pose, pose
from dwskin.rig import Rig, build_rig, limb_masks
from dwskin.skinning import frame_chunks
from dwskin.transforms import transform_points
from dwskin.weights import WeightParams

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
        from dwskin.twist import none_found_note  # why: the zero-length bones skipped, if any
        raise OptionError(f"clip {clip} turns twist joints, and none was found by name or limb chain"
                          f"{none_found_note(asset, rig.rest_global)}",
                          path=asset.path, hint=f"name one with --joint; the joints are: {names}")
    animation = resolve_clip(asset, clip, [t.joint for t in tj], {t.joint: t.axis_local for t in tj},
                             duration=duration, keys=keys)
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
    outdir : the output folder (default :func:`default_outdir`); an existing one is replaced only
        with ``force`` and only if it is a bake dwskin wrote (:func:`dwskin.atomic.is_bake_folder`);
        it may not hold a file the input reads
    outputs : subset of ``frames``, ``baked``, ``positions``
    progress : called as ``progress(done, total)`` with frames finished over all methods, per chunk
    """
    methods = parse_methods(methods)
    outputs = parse_outputs(outputs)
    input_path = Path(input_path)
    outdir = Path(outdir) if outdir is not None else default_outdir(input_path)
    # refuse an existing output before any work is done
    check_output(outdir, force, protect=protected_files([input_path]), kind="bake")
    asset = load_asset(input_path)
    # the clip's keys, frames and memory, refused over a limit before any of it is made
    check_bake(asset, clip, fps, methods, outputs, joints, duration, keys)
    need_lbs = any(m in ROTATION_METHODS for m in methods)
    # two helper threads beside the main one: the welds (the volume metric's mesh, and the
    # rotation weights') and, for the methods that read no rotation weights, the metrics' mesh
    # measures are made while the clip is planned; then each method's metrics are prepared
    # while the first frames are skinned
    prepare = ThreadPoolExecutor(max_workers=2, thread_name_prefix="dwskin-prepare")
    # the bake's parallel numba kernels run on one thread here too (see one_kernel_thread);
    # the skinning splits its tiles over threads itself
    try:
        with one_kernel_thread():
            for prim in asset.skinned_primitives:  # the metrics' and the weights' welds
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


def _metrics_for(plan: Plan, method: str, measures: Future | None) -> MetricsAccumulator:
    """:class:`MetricsAccumulator` of ``method``, with ``measures`` when they were made beforehand."""
    return MetricsAccumulator(plan, method, None if measures is None else measures.result())


def _bake_planned(plan: Plan, input_path: Path, clip: str, methods: list[str], fps: float, outdir: Path,
                  outputs: list[str], duration: float, keys: int, force: bool, progress, need_lbs: bool,
                  buffers: ChunkBuffers, metrics: dict[str, Future]) -> dict:
    """:func:`bake` once the clip is planned, into ``buffers``; ``metrics`` gives each method's
    :class:`MetricsAccumulator`."""
    asset = plan.asset
    source = frame_source(asset) if ("frames" in outputs or "baked" in outputs) else None
    f = len(plan.times)
    manifest = {
        "dwskin": __version__,
        "outdir": str(outdir),
        "input": {"file": input_path.name, "sha256": asset.sha256},
        "clip": {"name": clip, "start": rounded(plan.clip.start), "end": rounded(plan.clip.end),
                 "duration": rounded(plan.clip.end - plan.clip.start), "frames": f},
        "methods": methods,
        "fps": float(fps),
        "outputs": outputs,
        "parameters": {**plan.rig.params.to_json(), "rotation_weights": plan.rig.source,
                       "bend_tolerance_deg": 0.5, "twist_tolerance_deg": 0.5,
                       "duration": duration, "keys": keys},
        "primitives": [{"node": p.node, "mesh": p.mesh, "primitive": p.primitive,
                        "vertex_offset": int(o), "vertex_count": p.vertex_count, "skinned": bool(p.skinned)}
                       for p, o in zip(asset.primitives, asset.vertex_offsets()[:-1])],
        "twist_joints": [tj.to_json() for tj in plan.rig.twist_joints],
        "regions": plan.rig.info,
        "frames": frame_records(plan, methods),
        "metrics": {},
    }
    counter = {"done": 0, "total": f * len(methods)}
    # the files the load read (the asset's source_files): what protected_files found before it
    with atomic_directory(outdir, force, protect=asset.source_files, kind="bake") as tmp:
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
    is written; :meth:`wait` before its buffer is filled again. ``path`` lies in the bake's
    temporary folder (private, made by :func:`dwskin.atomic.atomic_directory`, which syncs it);
    it is created exclusively, and every write is checked (a short write raises OSError).
    """

    def __init__(self, path: Path, shape: tuple[int, int, int]):
        self.file = open(path, "xb")
        np.lib.format.write_array_header_1_0(self.file, {"descr": "<f4", "fortran_order": False, "shape": shape})
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="dwskin-positions")
        self._pending: Future | None = None

    def write(self, chunk: np.ndarray) -> None:
        """Start appending ``chunk`` (fc, V, 3); it must stay unchanged until :meth:`wait` returns."""
        self.wait()
        data = memoryview(np.ascontiguousarray(chunk, dtype="<f4")).cast("B")
        self._pending = self._thread.submit(self._append, data)

    def _append(self, data: memoryview) -> None:
        start = self.file.tell()
        self.file.write(data)
        self.file.flush()
        # on its way to disk while the next chunk is skinned: the bake's final sync then waits
        # for little more than the last chunk
        start_writeback(self.file.fileno(), start, len(data))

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
                            materials_source=source, animation_name=f"{plan.clip_name} ({method})",
                            sync=False)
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
                                    materials_source=source, sync=False)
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
