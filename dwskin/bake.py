"""Bake a clip: frames → per-frame .glb, baked.glb, positions.npy and manifest.json (SPEC §3).

The output folder is built under a temporary name and renamed when complete, so a failed or
interrupted run leaves nothing behind. Frames are skinned in chunks and streamed to disk
(``positions.npy`` appended chunk by chunk after its header, ``baked.glb`` through a streamed
BIN chunk), so memory does not grow with the number of frames.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from dwskin.asset import Asset
from dwskin.atomic import atomic_directory, check_output, protected_files, start_writeback
from dwskin.deform import skin_chunk
from dwskin.estimate import check_bake
from dwskin.gltf import BakedGlbWriter, frame_source, load_asset
from dwskin.gltf.write import FrameWriter, external_images, require_finite, unit_normals
from dwskin.jsonio import readable_json
from dwskin.kernel_switch import one_kernel_thread
from dwskin.manifest import manifest_of
from dwskin.methods import METHODS, parse_methods, uses_rotation_weights
from dwskin.metrics import MetricsAccumulator
from dwskin.metrics.accumulate import asset_measures
from dwskin.params import BAKE_METHODS, CLIP_DEFAULTS, DEFAULT_FPS, OUTPUTS, parse_outputs
from dwskin.plan import Plan, chunk_frames, plan_clip
from dwskin.weights import WeightParams

#: vertex-frames from which a bake writes its frame files and baked.glb on threads of their own
WRITER_THREADS_FROM = 1 << 20
#: frames handed to the writers at a time
WRITE_PART = 16


def default_outdir(input_path: str | Path) -> Path:
    """``INPUT-stem.bake`` in the current folder (the input's folder may be read-only)."""
    return Path.cwd() / f"{Path(input_path).stem}.bake"


def bake(input_path: str | Path, clip: str, methods: list[str] | str = BAKE_METHODS, fps: float = DEFAULT_FPS,
         outdir: str | Path | None = None, outputs: list[str] | str = OUTPUTS, joints: list[str] | None = None,
         params: WeightParams | None = None, duration: float = CLIP_DEFAULTS["duration"],
         keys: int = CLIP_DEFAULTS["keys"], force: bool = False,
         progress: Callable[[int, int], None] | None = None) -> dict:
    """Bake ``clip`` of ``input_path`` with each method into ``outdir``; returns the manifest.

    Parameters
    ----------
    input_path : path of a skinned .glb / .gltf
    clip : procedural name (``twist180``…), an animation name, ``anim:INDEX`` or a clip .json
    methods : subset of :data:`dwskin.methods.NAMES`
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
    check_bake(asset, clip, fps, methods, outputs, joints, duration, keys, outdir=outdir)
    need_lbs = uses_rotation_weights(methods)
    # two helper threads beside the main one: for the methods that read no rotation weights,
    # the metrics' mesh measures are made while the clip is planned; then each method's
    # metrics are prepared while the first frames are skinned (the welds they read were made
    # by the load)
    prepare = ThreadPoolExecutor(max_workers=2, thread_name_prefix="dwskin-prepare")
    # the bake's parallel numba kernels run on one thread here too (see one_kernel_thread);
    # the skinning splits its tiles over threads itself
    try:
        with one_kernel_thread():
            early = {m: prepare.submit(_one_kernel_thread, asset_measures, asset, m)
                     for m in methods if not METHODS[m].uses_rotation_weights}
            plan = plan_clip(asset, clip, fps, joints, params, duration, keys, rotation=need_lbs)
            with_normals, _ = _normals_wanted(plan, outputs)
            buffers = ChunkBuffers.allocated(asset, len(plan.times), with_normals,
                                             any(METHODS[m].bend_fidelity for m in methods))
            metrics = {m: prepare.submit(_one_kernel_thread, _metrics_for, plan, m, early.get(m)) for m in methods}
            return _bake_planned(plan, input_path, clip, methods, fps, outdir, outputs, duration, keys, force,
                                 progress, buffers, metrics)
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
                  outputs: list[str], duration: float, keys: int, force: bool, progress,
                  buffers: ChunkBuffers, metrics: dict[str, Future]) -> dict:
    """:func:`bake` once the clip is planned, into ``buffers``; ``metrics`` gives each method's
    :class:`MetricsAccumulator`."""
    asset = plan.asset
    source = frame_source(asset) if ("frames" in outputs or "baked" in outputs) else None
    f = len(plan.times)
    manifest = manifest_of(plan, input_path, outdir, clip, methods, fps, outputs, duration, keys)
    counter = {"done": 0, "total": f * len(methods)}
    # the files the load read (the asset's source_files): what protected_files found before it
    with atomic_directory(outdir, force, protect=asset.source_files, kind="bake") as tmp:
        for method in methods:
            acc = _bake_method(plan, method, tmp / method, outputs, source, counter, progress, buffers,
                               metrics[method])
            manifest["metrics"][method] = acc.summary()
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


def _bake_method(plan: Plan, method: str, folder: Path, outputs: list[str], source, counter: dict, progress,
                 buffers: ChunkBuffers, metrics: Future) -> MetricsAccumulator:
    """Skin every frame with ``method`` in chunks; stream them to ``folder``; return the metrics.

    Every chunk is skinned into ``buffers``; ``metrics`` gives the method's empty
    :class:`MetricsAccumulator` (made on a helper thread while the first chunk is skinned).
    A large bake writes the frame files and baked.glb's morph targets on a thread each
    (:class:`InOrder`) while the main thread skins and measures: both read the chunk's
    buffers, so each chunk waits for them before it is skinned into the buffers again.
    """
    asset = plan.asset
    f = len(plan.times)
    folder.mkdir()
    frame_images = source
    if "frames" in outputs:
        (folder / "frames").mkdir()
        # each image once per method, beside the frames that name it (a frame costs its geometry)
        frame_images = None if source is None else external_images(source, folder / "frames")
    with_normals, normals_for_baked = _normals_wanted(plan, outputs)
    positions = (PositionsWriter(folder / "positions.npy", (f, asset.vertex_count, 3))
                 if "positions" in outputs else None)
    baked = (BakedGlbWriter(folder / "baked.glb", asset.primitives, plan.rest, f, plan.fps,
                            rest_normals=plan.rest_normals if normals_for_baked else None,
                            materials_source=source, animation_name=f"{plan.clip_name} ({method})",
                            sync=False)
             if "baked" in outputs else None)
    # the frames' container laid out once: each frame only puts its rows and bounds into it
    frame_writer = (FrameWriter(asset.primitives, [with_normals and n is not None for n in buffers.normals],
                                frame_images) if "frames" in outputs else None)
    # a small bake writes inline: its writers' threads cost more than they overlap (20 bakes
    # of 2k vertices x 31 frames: 10% slower with them)
    threaded = asset.vertex_count * f >= WRITER_THREADS_FROM
    writers = [InOrder("dwskin-frames", threaded) if frame_writer is not None else None,
               InOrder("dwskin-baked", threaded) if baked is not None else None]
    frames_out, baked_out = writers
    bend_fidelity = METHODS[method].bend_fidelity
    unreported = 0  # frames skinned and measured whose writes were not yet waited for

    def written(frames: int) -> None:
        # the bar counts frames on their way to disk, not skinned ahead of the writers
        counter["done"] += frames
        if progress is not None and frames:
            progress(counter["done"], counter["total"])

    try:
        for frames in chunk_frames(f, asset.vertex_count):
            start, fc = frames.start, frames.stop - frames.start
            into = [(p[:fc], None if (n is None or not with_normals) else n[:fc])
                    for p, n in zip(buffers.positions, buffers.normals)]
            # the writes that read these buffers are done
            for writer in [positions, *writers]:
                if writer is not None:
                    writer.wait()
            written(unreported)
            chunk = skin_chunk(plan.rig, plan.pose, plan.motion, method, frames, with_normals=with_normals, out=into)
            # bend fidelity compares with lbs in the frames classified as bends, only there
            bends = plan.motion.classes[frames] == "bend"
            lbs_chunk = (skin_chunk(plan.rig, plan.pose, plan.motion, "lbs", frames, with_normals=False,
                                    out=[(p[:fc], None) for p in buffers.lbs]) if bend_fidelity and bends.any() else None)
            everything = concatenated(chunk, None if buffers.joined is None else buffers.joined[:fc])
            if positions is not None:
                positions.write(everything)
            # handed to the writers in parts, so they start on the first while the rest is
            # checked and normalized; one call per part and writer, not per frame (a thread
            # handing the GIL back and forth per frame waits for it each time)
            for first in range(0, fc, WRITE_PART) if frames_out is not None or baked_out is not None else ():
                rows = slice(first, min(first + WRITE_PART, fc))
                part = [(p[rows], None if n is None else n[rows]) for p, n in chunk]
                # seen finite once here, not by each writer; normalized once for both
                for i, (p, n) in enumerate(part):
                    require_finite(p, "positions", i)
                    if n is not None:
                        require_finite(n, "normals", i)
                units = [None if n is None else unit_normals(n.reshape(-1, 3)).reshape(n.shape) for _, n in part]
                if frames_out is not None:
                    frames_out.submit(_write_frames, frame_writer, folder / "frames", start + first, part, units)
                if baked_out is not None:
                    baked_out.submit(_add_baked, baked, part, units if normals_for_baked else None)
            # measured while the chunk is written
            metrics.result().add(frames, everything, None if lbs_chunk is None else concatenated(lbs_chunk))
            unreported = fc
        for writer in writers:
            if writer is not None:
                writer.wait()
        written(unreported)
        if baked is not None:
            baked.close()
    except BaseException:
        for writer in writers:
            if writer is not None:
                writer.stop()  # nothing is written into the folder once it is being removed
        if baked is not None:
            baked.abort()
        raise
    finally:
        for writer in writers:
            if writer is not None:
                writer.stop()
        if positions is not None:
            positions.close()
    return metrics.result()


def _write_frames(writer: FrameWriter, folder: Path, start: int, chunk: list, units: list) -> None:
    """The chunk's frames as ``folder/frame_NNNN.glb`` from ``start``; ``units`` its unit normals."""
    for k in range(len(chunk[0][0])):
        writer.write_new(folder / f"frame_{start + k:04d}.glb", [p[k] for p, _ in chunk],
                         [None if n is None else n[k] for n in units], unit=True, checked=True)


def _add_baked(baked: BakedGlbWriter, chunk: list, units: list | None) -> None:
    """The chunk's frames as baked.glb's next morph targets (``units``: unit normals, or None)."""
    for k in range(len(chunk[0][0])):
        baked.add_frame([p[k] for p, _ in chunk], None if units is None else [None if n is None else n[k] for n in units],
                        unit=True, checked=True)


class InOrder:
    """Calls run one after another, in the order given, on a thread of their own (or at once,
    in the caller's thread, when not ``threaded``).

    For a bake's file writers: what they do (copies into the page cache, numba passes) releases
    the GIL, so they run beside the main thread's skinning. :meth:`wait` blocks until every
    call given so far has returned (the first error is raised there); :meth:`stop` drops the
    calls not yet started and waits for the running one.
    """

    def __init__(self, name: str, threaded: bool = True):
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix=name) if threaded else None
        self._pending: list[Future] = []

    def submit(self, fn, *args, **kwargs) -> None:
        if self._thread is None:  # in the caller's thread, now
            fn(*args, **kwargs)
            return
        self._pending.append(self._thread.submit(fn, *args, **kwargs))

    def wait(self) -> None:
        pending, self._pending = self._pending, []
        try:
            for future in pending:
                future.result()
        except BaseException:
            for future in pending:
                future.cancel()
            raise

    def stop(self) -> None:
        for future in self._pending:
            future.cancel()
        self._pending = []
        if self._thread is not None:
            self._thread.shutdown(wait=True, cancel_futures=True)


def concatenated(chunk: list, out: np.ndarray | None = None) -> np.ndarray:
    """(fc, V, 3) positions of all primitives side by side (no copy for a single primitive), into ``out``."""
    return chunk[0][0] if len(chunk) == 1 else np.concatenate([p for p, _ in chunk], axis=1, out=out)


def baked_has_normals(plan: Plan) -> bool:
    return all(n is not None for n in plan.rest_normals)


def bake_positions(path: str | Path, clip: str, method: str = "lbs", fps: float = DEFAULT_FPS,
                   joints: list[str] | None = None) -> np.ndarray:
    """(f, V, 3) float32 skinned positions of every frame, in ``positions.npy`` order, in memory."""
    method = parse_methods([method])[0]
    asset = load_asset(path)
    plan = plan_clip(asset, clip, fps, joints, rotation=uses_rotation_weights([method]))
    chunk = skin_chunk(plan.rig, plan.pose, plan.motion, method, slice(0, len(plan.times)), with_normals=False)
    return np.concatenate([p for p, _ in chunk], axis=1)


__all__ = ["bake", "bake_positions"]
