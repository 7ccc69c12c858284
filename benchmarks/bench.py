"""``make bench``: speed and memory as ratios to references measured side by side in one run.

Every speed is compared with something the same machine does in the same run, so the numbers
mean the same on a laptop and on a loaded 2-core CI box:

* skinning kernels (100k vertices × 240 frames, 4 influences): rate relative to ``np.copyto``
  of the same float32 (frames, vertices, 3) output — ``ratio = copy_s / kernel_s``, targets
  ≥ 0.4 (``lbs``, ``lbs_chosen`` = ``dw``, ``lbs_region_blend`` / ``lbs_region_sets`` =
  ``dw-blend`` with vertices in one / two twist regions) and ≥ 0.1 (``dqs``, ``dw_twist``);
  ``lbs_switched`` (a dense per-vertex factor, which no method uses) is timed and reported in
  the JSON without a target;
* ``bake`` of a generated 100k-vertex tube writing only ``positions.npy``: time relative to
  ``np.save`` of the same (240, 100000, 3) float32 array to the same disk, target ≤ 2, and
  relative to ``np.save`` followed by ``fsync`` (a bake syncs what it writes before renaming
  it into place), target ≤ 2;
* curvature of a 1M-triangle torus: time relative to libigl's ``gaussian_curvature`` +
  ``massmatrix`` (:mod:`benchmarks.curvature`), target ≤ 1;
* peak memory (VmHWM) of ``bake`` in a fresh process, 600 frames over 60 frames, target < 1.2;
* one 512×512 thumbnail of 50k triangles (:mod:`benchmarks.render`): milliseconds against a
  100 ms budget;
* ``dwskin weights`` with tuning (:mod:`dwskin.tune`) of a generated 30k-vertex character (four
  tube limbs, four twist joints), a fresh process each time as a user runs it: seconds against
  a 10 s budget, beside the same command with ``--no-tune``;
* whole processes as a user runs them (:func:`bench_process`, issue 15): ``dwskin bake`` of 2
  frames of a 10k tube against ``python -c "import numpy, scipy"`` (target ≤ 2); ``bake
  --outputs positions`` of 100k × 241 for each method against a process doing ``numpy.save``
  of the same array, and one doing ``numpy.save`` + ``fsync`` (targets ≤ 1.5 for lbs, dw,
  dw-blend, ≤ 2 for dw-twist, dqs); 1M × 241's time per vertex-frame against 100k × 241's,
  both past the fixed cost (≤ 1.3); ``--jobs 2`` over 20 small tubes against ``--jobs 1``
  (speed-up ≥ 1.6);
* ``bake --outputs positions`` of a 28k-vertex character's 241-frame animation against three.js
  computing the same positions in Node (:mod:`benchmarks.threejs`), both whole processes
  (target ≤ 1), with the largest difference of the two results.

Run ``python -m benchmarks [--quick] [--out bench-out/bench.json] [--repeats N]``. It prints
the machine (CPU, cores, RAM, load, python / numpy / numba) and a table
``measurement | value | reference | ratio | target | PASS/FAIL``, and writes the same as JSON.
Timings are medians of several repeats; the runs being compared alternate so that a change
of machine load hits both alike. ``--quick`` uses small sizes (the smoke test).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import platform
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.skinning import alternating_medians
from benchmarks.threejs import bench_threejs
from samples.make_samples import arm_radius, capped_tube, smoothstep

#: the ``dwskin`` command as a user starts it: the console script the install put beside this
#: Python (``python -m dwskin`` where there is none); a batch's workers start differently from
#: the two (multiprocessing runs a console script again in every worker, not ``-m``'s module)
_SCRIPT = Path(sys.executable).with_name("dwskin")
DWSKIN = [str(_SCRIPT)] if _SCRIPT.is_file() and os.access(_SCRIPT, os.X_OK) else [sys.executable, "-m", "dwskin"]

#: problem sizes of the full run and of ``--quick``
SIZES = {
    "full": dict(skin_n=100_000, skin_frames=240, skin_k=4, skin_repeats=7,
                 bake_n=100_000, bake_frames=240, bake_repeats=3,
                 curv_faces=1_000_000, curv_repeats=3,
                 mem_n=20_000, mem_frames=(60, 600),
                 render_triangles=50_000, render_size=512, render_repeats=15,
                 tune_n=30_000, tune_repeats=3,
                 proc_fixed_n=10_000, proc_n=100_000, proc_frames=241, proc_large_n=1_000_000,
                 proc_batch_n=2_000, proc_batch_assets=20, proc_batch_frames=31, proc_repeats=3,
                 threejs_n=28_000, threejs_frames=241, threejs_repeats=3,
                 rig_n=30_000, rig_repeats=3),
    "quick": dict(skin_n=2_000, skin_frames=24, skin_k=4, skin_repeats=2,
                  bake_n=2_000, bake_frames=24, bake_repeats=2,
                  curv_faces=20_000, curv_repeats=2,
                  mem_n=1_000, mem_frames=(6, 60),
                  render_triangles=2_000, render_size=64, render_repeats=2,
                  tune_n=2_000, tune_repeats=1,
                  proc_fixed_n=1_000, proc_n=2_000, proc_frames=13, proc_large_n=8_000,
                  proc_batch_n=500, proc_batch_assets=3, proc_batch_frames=3, proc_repeats=1,
                  threejs_n=2_000, threejs_frames=13, threejs_repeats=1,
                  rig_n=2_000, rig_repeats=1),
}

#: pass targets: (kind, bound); "min" means ratio ≥ bound, "max" means ratio ≤ bound (or < for memory)
TARGETS = {
    "lbs": ("min", 0.4), "lbs_chosen": ("min", 0.4), "lbs_region_blend": ("min", 0.4),
    "lbs_region_sets": ("min", 0.4), "dqs": ("min", 0.1),
    "dw_twist": ("min", 0.1),
    "bake": ("max", 2.0), "curvature": ("max", 1.0), "memory": ("max", 1.2), "render": ("max", 1.0),
    "tune": ("max", 1.0),
    # whole processes (issue 15): fixed cost against the imports, positions bakes against a
    # numpy.save process, per vertex-frame at 1M against 100k, --jobs 2's speed-up
    "proc_fixed": ("max", 2.0), "proc_lbs": ("max", 1.5), "proc_dw": ("max", 1.5), "proc_dw-blend": ("max", 1.5),
    "proc_dw-twist": ("max", 2.0), "proc_dqs": ("max", 2.0), "proc_large": ("max", 1.3), "proc_jobs": ("min", 1.6),
    # the default outputs against the positions alone (issue 15), and against a plain writer of their files
    "proc_default": ("max", 2.0), "proc_default_floor": ("max", 1.3),
    # the same LBS positions of an animated character: dwskin's process against three.js's in Node
    "proc_threejs": ("max", 1.0),
    # issue 16: dwskin rig against dwskin weights on the same character, fresh processes
    "rig": ("max", 2.0),
}
#: which SPEC methods each kernel serves
KERNEL_METHODS = {"lbs": "lbs", "lbs_chosen": "dw", "lbs_region_blend": "dw-blend",
                  "lbs_region_sets": "dw-blend, vertices in two regions", "dqs": "dqs",
                  "dw_twist": "dw-twist"}
RENDER_BUDGET_MS = 100.0
#: seconds ``dwskin weights`` may take to tune a 30k-vertex character with four twist joints (issue 13)
TUNE_BUDGET_S = 10.0
#: a bake's clip: a procedural twist on the tube's ForeArm over this many seconds
CLIP, CLIP_DURATION = "twist180", 2.0


# ---------------------------------------------------------------------------------------------
# the machine

def machine_info() -> dict:
    """CPU model, cores, RAM, load, python / numpy / numba versions and the thread variables."""
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        model = platform.processor() or "unknown"
    ram_gib = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                ram_gib = round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    try:
        import numba
        numba_version = numba.__version__
    except ImportError:
        numba_version = None
    from dwskin import aot, skinning

    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "cores_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "ram_gib": ram_gib,
        "load_avg_start": _load(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba_version,
        "numba_enabled": skinning.numba_enabled(),
        # whether the processes measured load dwskin's kernels compiled ahead of time (dwskin.aot)
        "kernels_compiled": aot.compiled_module("dwskin._kernels") is not None,
        "platform": platform.platform(),
        "git_head": _git_head(),
        "env": {k: os.environ[k] for k in sorted(os.environ)
                if k.endswith("_NUM_THREADS") or k.startswith("DWSKIN_")},
    }


def _git_head() -> str | None:
    """The commit the working tree sits on (uncommitted edits are not reflected)."""
    try:
        proc = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                              capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout.strip() or None


def _load() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


# ---------------------------------------------------------------------------------------------
# a generated asset

def _write_skinned_glb(path: str | Path, pos: np.ndarray, nrm: np.ndarray, joints: np.ndarray,
                       weights: np.ndarray, faces: np.ndarray, ibm: np.ndarray, nodes: list) -> Path:
    """Write one skinned mesh over the joint nodes ``nodes`` (pygltflib Nodes, node 0 the root):
    POSITION, NORMAL (n, 3), JOINTS_0 (n, 4) as bytes, WEIGHTS_0 (n, 4), uint32 indices of
    ``faces`` (m, 3), inverse binds ``ibm`` (J, 4, 4); a mesh node is added after the joints."""
    import pygltflib as g

    arrays = [  # (data, accessor type, componentType, target)
        (pos.astype(np.float32), "VEC3", g.FLOAT, g.ARRAY_BUFFER),
        (nrm.astype(np.float32), "VEC3", g.FLOAT, g.ARRAY_BUFFER),
        (joints.astype(np.uint8), "VEC4", g.UNSIGNED_BYTE, g.ARRAY_BUFFER),
        (weights.astype(np.float32), "VEC4", g.FLOAT, g.ARRAY_BUFFER),
        (faces.astype(np.uint32).reshape(-1), "SCALAR", g.UNSIGNED_INT, g.ELEMENT_ARRAY_BUFFER),
        (ibm.transpose(0, 2, 1).reshape(len(ibm), 16), "MAT4", g.FLOAT, None),  # column-major
    ]
    gltf = g.GLTF2(asset=g.Asset(version="2.0", generator="dwskin benchmarks"))
    blob = bytearray()
    for data, kind, component, target in arrays:
        raw = np.ascontiguousarray(data).tobytes()
        gltf.bufferViews.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(raw), target=target))
        acc = g.Accessor(bufferView=len(gltf.bufferViews) - 1, componentType=component, count=len(data), type=kind)
        if kind == "VEC3" and len(gltf.accessors) == 0:
            acc.min, acc.max = data.min(axis=0).tolist(), data.max(axis=0).tolist()
        gltf.accessors.append(acc)
        blob.extend(raw)
        blob.extend(b"\0" * (-len(blob) % 4))
    gltf.buffers.append(g.Buffer(byteLength=len(blob)))
    mesh_node = len(nodes)
    gltf.nodes = list(nodes) + [g.Node(name="body", mesh=0, skin=0)]
    gltf.skins = [g.Skin(joints=list(range(mesh_node)), inverseBindMatrices=5, skeleton=0)]
    gltf.meshes = [g.Mesh(primitives=[g.Primitive(attributes=g.Attributes(POSITION=0, NORMAL=1, JOINTS_0=2,
                                                                          WEIGHTS_0=3), indices=4)])]
    gltf.scenes, gltf.scene = [g.Scene(nodes=[0, mesh_node])], 0
    gltf.set_binary_blob(bytes(blob))
    path = Path(path)
    path.write_bytes(b"".join(gltf.save_to_bytes()))
    return path


def tube_glb(path: str | Path, n_vertices: int, segments: int = 48) -> Path:
    """Write the sample arm (UpperArm → ForeArm → Hand, tube along +X) with about ``n_vertices``.

    The arm of samples/make_samples.py with ``rings = (n_vertices - 2·(segments+1)) / segments``
    rings instead of 81, written with UNSIGNED_INT indices (the sample's UNSIGNED_SHORT stops
    at 65,536 vertices). ForeArm is a twist joint by name, so ``twist180`` moves it.
    """
    import pygltflib as g

    rings = max(3, round((n_vertices - 2 * (segments + 1)) / segments))
    pos, nrm, faces, x = capped_tube(2.0, arm_radius, rings=rings, segments=segments)
    w_fore = smoothstep(x, 0.8, 1.2)
    joints = np.tile(np.array([0, 1, 0, 0], np.uint8), (len(x), 1))
    weights = np.stack([1.0 - w_fore, w_fore, np.zeros_like(x), np.zeros_like(x)], -1)
    joints[weights[:, 0] == 0, 0] = 1  # no joint carried with zero weight only
    ibm = np.tile(np.eye(4, dtype=np.float32), (3, 1, 1))
    ibm[:, :3, 3] = -np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], np.float32)
    nodes = [g.Node(name="UpperArm", children=[1]), g.Node(name="ForeArm", translation=[1.0, 0, 0], children=[2]),
             g.Node(name="Hand", translation=[1.0, 0, 0])]
    return _write_skinned_glb(path, pos, nrm, joints, weights, faces, ibm, nodes)


#: the character's limbs: (shoulder or hip name, twist joint name, end name, root offset, direction)
_LIMBS = (("LeftArm", "LeftForeArm", "LeftHand", (0.2, 1.4, 0.0), (1.0, 0.0, 0.0)),
          ("RightArm", "RightForeArm", "RightHand", (-0.2, 1.4, 0.0), (-1.0, 0.0, 0.0)),
          ("LeftUpLeg", "LeftLeg", "LeftFoot", (0.12, 0.9, 0.0), (0.0, -1.0, 0.0)),
          ("RightUpLeg", "RightLeg", "RightFoot", (-0.12, 0.9, 0.0), (0.0, -1.0, 0.0)))


_ROTATIONS = {(1.0, 0.0, 0.0): np.eye(3), (-1.0, 0.0, 0.0): np.diag([-1.0, -1.0, 1.0]),
              (0.0, -1.0, 0.0): np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])}


def character_glb(path: str | Path, n_vertices: int, segments: int = 48) -> Path:
    """Write a character of four tube limbs (the sample arm, 0.9 long) on a ``Hips`` root, one mesh.

    Each limb is the arm of samples/make_samples.py (the elbow bulge, weights blended by a
    smoothstep over the middle fifth) with about ``n_vertices / 4`` vertices, turned to lie
    along ±X (arms) or −Y (legs); its joints are named the Mixamo way (``LeftArm > LeftForeArm
    > LeftHand``, ``LeftUpLeg > LeftLeg > LeftFoot``), so the four twist joints are found by name.
    """
    import pygltflib as g

    scale = 0.45
    rings = max(3, round((n_vertices / 4 - 2 * (segments + 1)) / segments))
    pos0, nrm0, faces0, x = capped_tube(2.0, arm_radius, rings=rings, segments=segments)
    w_fore = smoothstep(x, 0.8, 1.2)
    positions, normals, faces, joints, weights = [], [], [], [], []
    nodes = [g.Node(name="Hips", children=[])]
    origins = [np.zeros(3)]
    for limb, (upper, lower, end, root, direction) in enumerate(_LIMBS):
        d = np.asarray(direction, dtype=np.float64)
        # a rotation taking the tube's +X onto d (a half turn about Z for −X, a quarter for −Y)
        basis = _ROTATIONS[direction]
        offset = len(np.concatenate(positions)) if positions else 0
        positions.append(np.asarray(root) + (pos0 * scale) @ basis.T)
        normals.append(nrm0 @ basis.T)
        faces.append(faces0 + offset)
        base = 1 + 3 * limb
        j = np.tile(np.array([base, base + 1, 0, 0]), (len(x), 1))
        w = np.stack([1.0 - w_fore, w_fore, np.zeros_like(x), np.zeros_like(x)], -1)
        j[w[:, 0] == 0, 0] = base + 1  # no joint carried with zero weight only
        joints.append(j)
        weights.append(w)
        nodes[0].children.append(len(nodes))
        step = d * scale
        nodes += [g.Node(name=upper, translation=list(map(float, root)), children=[len(nodes) + 1]),
                  g.Node(name=lower, translation=list(map(float, step)), children=[len(nodes) + 2]),
                  g.Node(name=end, translation=list(map(float, step)))]
        origins += [np.asarray(root), np.asarray(root) + step, np.asarray(root) + 2 * step]
    pos, nrm = np.concatenate(positions), np.concatenate(normals)
    ibm = np.tile(np.eye(4, dtype=np.float32), (len(origins), 1, 1))
    ibm[:, :3, 3] = -np.array(origins, np.float32)
    return _write_skinned_glb(path, pos, nrm, np.concatenate(joints), np.concatenate(weights),
                              np.concatenate(faces), ibm, nodes)


def animate_glb(path: str | Path, name: str, times: np.ndarray, rotations: dict[int, np.ndarray]) -> Path:
    """Rewrite the GLB at ``path`` with one animation ``name``: LINEAR rotation keys (x, y, z, w)
    ``rotations[node]`` (len(times), 4) at ``times`` (s) for each node, one shared input accessor."""
    import pygltflib as g

    path = Path(path)
    gltf = g.GLTF2.load_binary(str(path))
    blob = bytearray(gltf.binary_blob())

    def add(data: np.ndarray, kind: str) -> int:
        raw = np.ascontiguousarray(data, dtype=np.float32).tobytes()
        blob.extend(b"\0" * (-len(blob) % 4))
        gltf.bufferViews.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(raw)))
        blob.extend(raw)
        acc = g.Accessor(bufferView=len(gltf.bufferViews) - 1, componentType=g.FLOAT, count=len(data), type=kind)
        if kind == "SCALAR":  # glTF requires min / max on animation inputs
            acc.min, acc.max = [float(np.min(data))], [float(np.max(data))]
        gltf.accessors.append(acc)
        return len(gltf.accessors) - 1

    key_times = add(np.asarray(times), "SCALAR")
    animation = g.Animation(name=name, samplers=[], channels=[])
    for node, quats in rotations.items():
        animation.samplers.append(g.AnimationSampler(input=key_times, output=add(quats, "VEC4"), interpolation="LINEAR"))
        animation.channels.append(g.AnimationChannel(sampler=len(animation.samplers) - 1,
                                                     target=g.AnimationChannelTarget(node=node, path="rotation")))
    gltf.animations = [animation]
    blob.extend(b"\0" * (-len(blob) % 4))
    gltf.buffers[0].byteLength = len(blob)
    gltf.set_binary_blob(bytes(blob))
    path.write_bytes(b"".join(gltf.save_to_bytes()))
    return path


def fps_for(frames: int, duration: float = CLIP_DURATION) -> float:
    """fps giving exactly ``frames`` frames over ``duration`` s: ``⌊duration·fps⌋ + 1 = frames``."""
    return (frames - 1) / duration


# ---------------------------------------------------------------------------------------------
# measurements

def bench_skinning(n: int, frames: int, k: int, repeats: int) -> dict:
    """:func:`benchmarks.skinning.bench_kernels`: medians and ratios copy_s / kernel_s."""
    from benchmarks.skinning import bench_kernels

    return bench_kernels(n=n, frames=frames, k=k, repeats=repeats)


def bench_bake(n: int, frames: int, repeats: int, workdir: Path, profile: bool | None = None) -> dict:
    """Median seconds of ``bake(tube, "twist180", ["lbs"], outputs=["positions"])`` and of ``np.save``.

    Both write (frames, n, 3) float32 into ``workdir``; they alternate. ``ratio`` = bake / save.
    ``profile`` (None: only when the ratio misses its target) adds the functions a cProfile'd
    bake spends most time in: ``[(function, own_s, cumulative_s)]``.
    """
    from dwskin.bake import bake

    asset = tube_glb(workdir / "tube.glb", n)
    fps = fps_for(frames)
    array = np.ones((frames, n, 3), np.float32)
    out = workdir / "tube.bake"
    info = {}

    def run_bake():
        info["manifest"] = bake(asset, CLIP, ["lbs"], fps=fps, outdir=out, outputs=["positions"],
                                duration=CLIP_DURATION, force=True)

    def run_save():
        np.save(workdir / "save.npy", array)

    def run_durable_save():
        # why: a bake syncs its files before it renames them into place (a crash or a full
        # disk must not leave a cut-short output), so its floor is a save that syncs too
        with open(workdir / "durable.npy", "wb") as fh:
            np.save(fh, array)
            fh.flush()
            os.fsync(fh.fileno())

    med = alternating_medians({"bake": run_bake, "save": run_save, "durable": run_durable_save}, repeats)
    manifest = info["manifest"]
    written = np.load(out / "lbs" / "positions.npy", mmap_mode="r").shape
    result = {"vertices": int(manifest["primitives"][0]["vertex_count"]), "frames": int(manifest["clip"]["frames"]),
              "fps": fps, "positions_shape": list(written), "bake_s": med["bake"], "save_s": med["save"],
              "ratio": med["bake"] / med["save"], "durable_save_s": med["durable"],
              "durable_ratio": med["bake"] / med["durable"], "profile": None}
    if profile or (profile is None and not _passes("bake", result["ratio"])):
        result["profile"] = _profile(run_bake)
    return result


def _profile(fn, top: int = 12) -> dict:
    """One cProfile'd call: total seconds, the ``top`` dwskin functions by cumulative time, all by own time."""
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    fn()
    prof.disable()
    total = time.perf_counter() - t0
    stats = pstats.Stats(prof, stream=io.StringIO())
    rows = []
    for (file, line, name), (_, calls, own, cum, _) in stats.stats.items():
        module = Path(file).parent.name + "/" + Path(file).name if file.startswith("/") else file
        rows.append({"function": f"{module}:{line}({name})", "calls": calls,
                     "own_s": round(own, 3), "cumulative_s": round(cum, 3)})
    ours = [r for r in rows if r["function"].startswith("dwskin/") ]
    return {"total_s": round(total, 3),
            "dwskin_by_cumulative": sorted(ours, key=lambda r: -r["cumulative_s"])[:top],
            "by_own": sorted(rows, key=lambda r: -r["own_s"])[:top]}


_MEMORY_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy as np
from dwskin.bake import bake
def hwm():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
base = hwm()
path, fps, duration, out, outputs = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4], sys.argv[5]
t1 = time.perf_counter()
m = bake(path, "twist180", ["lbs", "dw"], fps=fps, outdir=out, outputs=outputs.split(","), duration=duration,
         force=True)
print(json.dumps({"frames": m["clip"]["frames"], "import_kib": base, "peak_kib": hwm(),
                  "bake_s": time.perf_counter() - t1}))
"""


def bench_memory(n: int, frame_counts: tuple[int, int], workdir: Path) -> dict:
    """Peak RSS (VmHWM) of a fresh ``python`` running ``bake`` for each frame count and outputs set.

    Methods ``lbs,dw``; outputs ``baked,positions`` and ``frames,baked,positions``. ``growth`` is
    peak(many) / peak(few) − 1 of the whole process; ``bake_growth`` the same of the peak above
    what the process held after its imports (the bake's own memory).
    """
    asset = tube_glb(workdir / "mem.glb", n)
    result = {"vertices": None, "methods": ["lbs", "dw"], "cases": {}}
    for outputs in ("baked,positions", "frames,baked,positions"):
        runs = {}
        for frames in frame_counts:
            out = workdir / f"mem-{frames}.bake"
            proc = subprocess.run([sys.executable, "-c", _MEMORY_CHILD, str(asset), repr(fps_for(frames)),
                                   repr(CLIP_DURATION), str(out), outputs],
                                  capture_output=True, text=True, env=os.environ.copy(), check=False)
            if proc.returncode != 0:
                raise RuntimeError(f"memory child failed: {proc.stderr.strip().splitlines()[-1:]}")
            runs[frames] = json.loads(proc.stdout.strip().splitlines()[-1])
            _rmtree(out)
        few, many = (runs[f] for f in frame_counts)
        result["cases"][outputs] = {
            "runs": {str(f): r for f, r in runs.items()},
            "ratio": many["peak_kib"] / few["peak_kib"],
            "growth": many["peak_kib"] / few["peak_kib"] - 1.0,
            "bake_growth": ((many["peak_kib"] - many["import_kib"]) / max(1, few["peak_kib"] - few["import_kib"])
                            - 1.0),
        }
    from dwskin.gltf import load_asset

    result["vertices"] = int(load_asset(asset).vertex_count)
    return result


def _rmtree(path: Path) -> None:
    import shutil

    shutil.rmtree(path, ignore_errors=True)


def bench_tune(n: int, repeats: int, workdir: Path) -> dict:
    """Median seconds of ``python -m dwskin weights CHARACTER`` (tuned) and of the same with ``--no-tune``.

    Each run is a fresh process, as a user runs it (imports and the kernels' cache included);
    they alternate. ``ratio`` = tuned seconds / :data:`TUNE_BUDGET_S`. The tuned run's report
    (twist joints, what each chose, the gain) is kept.
    """
    path = character_glb(workdir / "character.glb", n)
    out = workdir / "character.dw.glb"
    info = {}

    def weights(*extra):
        proc = subprocess.run([*DWSKIN, "weights", str(path), "-o", str(out), "--force",
                               "--json", *extra], capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"dwskin weights failed: {proc.stderr.strip()}")
        return json.loads(proc.stdout)

    def run_tuned():
        info["report"] = weights()

    med = alternating_medians({"tuned": run_tuned, "untuned": lambda: weights("--no-tune")}, repeats)
    report = info["report"]
    joints = [{"name": tj["name"], "chosen": tj["tuning"]["chosen"], "gain": tj["tuning"]["gain"],
               "objective": tj["tuning"]["best"]["objective"] if tj["tuning"]["chosen"] == "tuned"
               else tj["tuning"]["baseline"]["objective"]} for tj in report["twist_joints"]]
    from dwskin.gltf import load_asset

    return {"vertices": load_asset(path).vertex_count, "twist_joints": joints, "tuned_s": med["tuned"],
            "untuned_s": med["untuned"], "budget_s": TUNE_BUDGET_S, "ratio": med["tuned"] / TUNE_BUDGET_S}


def bench_curvature_case(faces: int, repeats: int) -> dict:
    from benchmarks.curvature import bench_curvature

    return bench_curvature(n_faces=faces, repeats=repeats)


def bench_render_case(triangles: int, size: int, repeats: int) -> dict:
    from benchmarks.render import bench_render

    return bench_render(triangles=triangles, size=size, repeats=repeats)


# ---------------------------------------------------------------------------------------------
# the report

# ---------------------------------------------------------------------------------------------
# whole processes, as a user runs them (issue 15)

#: the methods a user bakes, each against the numpy.save process (issue 15's targets)
PROCESS_METHODS = ("lbs", "dw", "dw-blend", "dw-twist", "dqs")


def _timed_process(argv: list[str]) -> float:
    """Wall seconds of one fresh process ``argv`` (it must exit 0)."""
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv[:4])} … failed ({proc.returncode}): {proc.stderr.strip()[-300:]}")
    return seconds


def _bake_argv(inputs: list[Path], outdir: Path, frames: int, *extra: str) -> list[str]:
    """``dwskin bake INPUT… --clip twist180`` (:data:`DWSKIN`) over :data:`CLIP_DURATION` s at ``frames`` frames."""
    return [*DWSKIN, "bake", *map(str, inputs), "--clip", CLIP,
            "--duration", str(CLIP_DURATION), "--fps", repr(fps_for(frames)), "-o", str(outdir), "--force",
            "--quiet", *extra]


def _save_argv(path: Path, frames: int, n: int, sync: bool) -> list[str]:
    """A process that only writes a (frames, n, 3) float32 array with numpy.save (then fsyncs it)."""
    code = ("import os, sys, numpy as np\n"
            f"a = np.ones(({frames}, {n}, 3), np.float32)\n"
            "with open(sys.argv[1], 'wb') as fh:\n"
            "    np.save(fh, a)\n"
            + ("    fh.flush()\n    os.fsync(fh.fileno())\n" if sync else ""))
    return [sys.executable, "-c", code, str(path)]


def _write_files_argv(sizes_file: Path, folder: Path) -> list[str]:
    """A process that writes one file per size in ``sizes_file`` (JSON) into ``folder``, fsyncing each."""
    code = ("import json, os, sys\n"
            "sizes = json.load(open(sys.argv[1]))\n"
            "os.makedirs(sys.argv[2], exist_ok=True)\n"
            "data = bytes(max(sizes, default=0))\n"
            "for i, n in enumerate(sizes):\n"
            "    with open(os.path.join(sys.argv[2], f'f{i}'), 'wb') as fh:\n"
            "        fh.write(memoryview(data)[:n])\n"
            "        fh.flush()\n"
            "        os.fsync(fh.fileno())\n")
    return [sys.executable, "-c", code, str(sizes_file), str(folder)]


def bench_process(fixed_n: int, n: int, frames: int, large_n: int, batch_n: int, batch_assets: int,
                  batch_frames: int, repeats: int, workdir: Path) -> dict:
    """Median wall seconds of whole ``dwskin`` processes against processes doing the floor's work.

    * fixed cost: ``bake`` of 2 frames of a ``fixed_n`` tube (lbs, default outputs) against
      ``python -c "import numpy, scipy"``;
    * each of :data:`PROCESS_METHODS`: ``bake --outputs positions`` of an ``n`` × ``frames`` tube
      against a process that ``numpy.save``s the same (frames, n, 3) float32 array, and one that
      also fsyncs it (a bake syncs before renaming into place);
    * large meshes: lbs positions of a ``large_n`` tube against the ``n`` one, per vertex-frame
      past the fixed cost (a 2-frame positions bake of the small tube);
    * batches: ``--jobs 2`` against ``--jobs 1`` over ``batch_assets`` tubes of ``batch_n``.

    The runs compared in a row alternate, round by round, so a change of load hits them alike.
    """
    small = tube_glb(workdir / "proc-small.glb", fixed_n)
    tube = tube_glb(workdir / "proc-tube.glb", n)
    large = tube_glb(workdir / "proc-large.glb", large_n)
    batch = [tube_glb(workdir / f"proc-batch-{i:02d}.glb", batch_n) for i in range(batch_assets)]
    out = workdir / "proc.bake"
    run = _timed_process

    def timed(runs: dict) -> dict:
        # rounds of one process each, alternating; no warm-up round: a user's process is cold
        # too (the kernel cache is on disk, the files in the page cache after the first round)
        seconds = {name: [] for name in runs}
        for _ in range(repeats):
            for name, argv in runs.items():
                seconds[name].append(run(argv))
        return {name: float(np.median(ts)) for name, ts in seconds.items()}

    result = {"vertices": {}, "frames": frames}
    for name, path in (("fixed", small), ("tube", tube), ("large", large), ("batch", batch[0])):
        result["vertices"][name] = load_vertex_count(path)
    fixed = timed({"bake": _bake_argv([small], out, 2, "--method", "lbs"),
                   "imports": [sys.executable, "-c", "import numpy, scipy"]})
    result["fixed"] = {**fixed, "ratio": fixed["bake"] / fixed["imports"]}
    result["methods"] = {}
    for method in PROCESS_METHODS:
        med = timed({"bake": _bake_argv([tube], out, frames, "--method", method, "--outputs", "positions"),
                     "save": _save_argv(workdir / "proc-save.npy", frames, result["vertices"]["tube"], False),
                     "durable": _save_argv(workdir / "proc-durable.npy", frames, result["vertices"]["tube"], True)})
        result["methods"][method] = {**med, "ratio": med["bake"] / med["save"],
                                     "durable_ratio": med["bake"] / med["durable"]}
    # the default outputs against the positions alone, and against a process that writes and
    # fsyncs the same files' bytes, one after another (the bake's own folder gives the sizes)
    default_out = workdir / "proc-default.bake"
    run(_bake_argv([tube], default_out, frames, "--method", "lbs"))
    sizes_file = workdir / "proc-default-sizes.json"
    sizes_file.write_text(json.dumps(sorted(p.stat().st_size for p in default_out.rglob("*") if p.is_file())))
    outputs = timed({"default": _bake_argv([tube], default_out, frames, "--method", "lbs"),
                     "positions": _bake_argv([tube], out, frames, "--method", "lbs", "--outputs", "positions"),
                     "floor": _write_files_argv(sizes_file, workdir / "proc-floor")})
    result["outputs"] = {**outputs, "files": len(json.loads(sizes_file.read_text())),
                         "bytes": sum(json.loads(sizes_file.read_text())),
                         "ratio": outputs["default"] / outputs["positions"],
                         "floor_ratio": outputs["default"] / outputs["floor"]}
    _rmtree(default_out)
    _rmtree(workdir / "proc-floor")
    # per vertex-frame past the fixed cost (the 2-frame bake of the small tube, alternated with
    # them): at 100k × 241 the start-up is most of the process, and would hide the kernels' cost
    sizes = timed({**{name: _bake_argv([path], out, frames, "--method", "lbs", "--outputs", "positions")
                      for name, path in (("large", large), ("tube", tube))},
                   "fixed": _bake_argv([small], out, 2, "--method", "lbs", "--outputs", "positions")})
    def past_fixed(seconds):
        # floored at 5% of the run: --quick's work is within the start-up's noise
        return max(seconds - sizes["fixed"], 0.05 * seconds)

    small_vf = past_fixed(sizes["tube"]) / (result["vertices"]["tube"] * frames)
    large_vf = past_fixed(sizes["large"]) / (result["vertices"]["large"] * frames)
    result["large"] = {"seconds": sizes["large"], "reference_s": sizes["tube"], "fixed_s": sizes["fixed"],
                       "ns_per_vf": 1e9 * large_vf, "reference_ns_per_vf": 1e9 * small_vf,
                       "raw_ratio": (sizes["large"] / result["vertices"]["large"])
                       / (sizes["tube"] / result["vertices"]["tube"]), "ratio": large_vf / small_vf}
    jobs = timed({f"jobs{j}": _bake_argv(batch, workdir / f"proc-batch-{j}", batch_frames, "--method", "lbs",
                                         "--jobs", str(j)) for j in (1, 2)})
    result["batch"] = {"assets": batch_assets, "frames": batch_frames, **jobs, "ratio": jobs["jobs1"] / jobs["jobs2"]}
    _rmtree(out)
    return result


def load_vertex_count(path: Path) -> int:
    from dwskin.gltf import load_asset

    return int(load_asset(path).vertex_count)


def process_rows(proc: dict) -> list[dict]:
    """The process section's rows: fixed cost, each method against save and save+fsync, large meshes, jobs."""
    rows = []
    v = proc["vertices"]
    fixed = proc["fixed"]
    rows.append(_row(f"process: bake 2 f, {v['fixed'] // 1000}k v: time / python -c 'import numpy, scipy'",
                     "proc_fixed", _ms(fixed["bake"]), f"imports {_ms(fixed['imports'])}", fixed["ratio"]))
    case = f"{v['tube'] // 1000}k v x {proc['frames']} f"
    for method, med in proc["methods"].items():
        key = f"proc_{method}"
        rows.append(_row(f"process: bake {method} positions, {case}: time / numpy.save process", key,
                         _ms(med["bake"]), f"np.save {_ms(med['save'])}", med["ratio"]))
        rows.append(_row(f"process: bake {method} positions, {case}: time / (numpy.save + fsync) process", key,
                         _ms(med["bake"]), f"save+fsync {_ms(med['durable'])}", med["durable_ratio"]))
    outs = proc["outputs"]
    rows.append(_row(f"process: bake lbs default outputs (frames,baked,positions), {case}: time / positions only",
                     "proc_default", _ms(outs["default"]), f"positions {_ms(outs['positions'])}", outs["ratio"]))
    rows.append(_row(f"process: the same default bake ({outs['files']} files, {outs['bytes'] / 1e9:.2f} GB) / a process "
                     "writing and fsyncing those files' bytes", "proc_default_floor", _ms(outs["default"]),
                     f"write+fsync {_ms(outs['floor'])}", outs["floor_ratio"]))
    large = proc["large"]
    rows.append(_row(f"process: bake lbs positions, {v['large'] / 1e6:.3g}M v x {proc['frames']} f: "
                     f"time per vertex-frame past the fixed cost / {case}'s", "proc_large",
                     f"{large['ns_per_vf']:.2f} ns", f"{large['reference_ns_per_vf']:.2f} ns", large["ratio"]))
    batch = proc["batch"]
    rows.append(_row(f"process: bake --jobs 2, {batch['assets']} assets of {v['batch'] // 1000}k v x "
                     f"{batch['frames']} f: speed-up over --jobs 1", "proc_jobs", _ms(batch["jobs2"]),
                     f"--jobs 1 {_ms(batch['jobs1'])}", batch["ratio"]))
    return rows


def _passes(key: str, ratio: float | None) -> bool:
    if ratio is None or not np.isfinite(ratio):
        return False
    kind, bound = TARGETS[key]
    if key == "memory":
        return ratio < bound
    return ratio >= bound if kind == "min" else ratio <= bound


def _target_text(key: str) -> str:
    kind, bound = TARGETS[key]
    if key == "memory":
        return f"< {bound:g}"
    return f">= {bound:g}" if kind == "min" else f"<= {bound:g}"


def _row(name: str, key: str, value: str, reference: str, ratio: float | None) -> dict:
    return {"measurement": name, "value": value, "reference": reference,
            "ratio": None if ratio is None else float(ratio), "target": _target_text(key),
            "result": "PASS" if _passes(key, ratio) else "FAIL"}


def _ms(s: float) -> str:
    return f"{1000 * s:.0f} ms" if s < 10 else f"{s:.1f} s"


def _mib(kib: int) -> str:
    return f"{kib / 1024:.0f} MiB"


def table_rows(results: dict) -> list[dict]:
    """One row per measurement: measurement, value, reference, ratio, target, PASS/FAIL."""
    rows = []
    skin = results.get("skinning")
    if skin:
        case = f"{skin['n'] // 1000}k v x {skin['frames']} f"
        for kernel, methods in KERNEL_METHODS.items():
            rows.append(_row(f"skin {methods} ({kernel}), {case}: rate / copy", kernel,
                             _ms(skin["seconds"][kernel]), f"copy {_ms(skin['seconds']['copy'])}",
                             skin["ratio"][kernel]))
    bake = results.get("bake")
    if bake:
        rows.append(_row(f"bake lbs positions, {bake['vertices'] // 1000}k v x {bake['frames']} f: time / np.save",
                         "bake", _ms(bake["bake_s"]), f"np.save {_ms(bake['save_s'])}", bake["ratio"]))
        if "durable_ratio" in bake:
            rows.append(_row(f"bake lbs positions, {bake['vertices'] // 1000}k v x {bake['frames']} f: "
                             "time / (np.save + fsync)", "bake", _ms(bake["bake_s"]),
                             f"save+fsync {_ms(bake['durable_save_s'])}", bake["durable_ratio"]))
    curv = results.get("curvature")
    if curv:
        ref = "libigl not installed" if curv["igl_s"] is None else f"libigl {_ms(curv['igl_s'])}"
        rows.append(_row(f"curvature, {curv['faces'] / 1e6:.2g}M tris: time / libigl K+M", "curvature",
                         _ms(curv["ours_s"]), ref, curv["ratio"]))
    mem = results.get("memory")
    if mem:
        a, b = (int(f) for f in next(iter(mem["cases"].values()))["runs"])
        for outputs, case in mem["cases"].items():
            rows.append(_row(f"bake peak RSS {b} f / {a} f ({outputs}), {mem['vertices'] // 1000}k v", "memory",
                             _mib(case["runs"][str(b)]["peak_kib"]), _mib(case["runs"][str(a)]["peak_kib"]),
                             case["ratio"]))
    render = results.get("render")
    if render:
        rows.append(_row(f"render {render['size']}px, {render['triangles'] // 1000}k tris (normals inside)", "render",
                         f"{render['render_auto_normals_ms']:.1f} ms", f"budget {RENDER_BUDGET_MS:g} ms",
                         render["render_auto_normals_ms"] / RENDER_BUDGET_MS))
    tune = results.get("tune")
    if tune:
        rows.append(_row(f"weights with tuning, {round(tune['vertices'] / 1000)}k v, {len(tune['twist_joints'])} twist "
                         "joints (fresh process): time / budget", "tune", _ms(tune["tuned_s"]),
                         f"budget {tune['budget_s']:g} s; --no-tune {_ms(tune['untuned_s'])}", tune["ratio"]))
    if results.get("process"):
        rows += process_rows(results["process"])
    three = results.get("threejs")
    if three:
        rows.append(_row(f"process: bake lbs positions of a {round(three['vertices'] / 1000)}k v character x "
                         f"{three['frames']} f (anim:0) / three.js getVertexPosition in Node "
                         f"(max |diff| {three['max_difference']:.1e} of the bbox)", "proc_threejs",
                         _ms(three["dwskin"]), f"three.js {_ms(three['threejs'])}", three["ratio"]))
    if results.get("rig"):
        from benchmarks.rig import rig_rows  # benchmarks.rig imports this module

        rows += rig_rows(results["rig"])
    return rows


def format_report(report: dict) -> str:
    """The machine lines and the table, as printed."""
    m = report["machine"]
    lines = [
        f"machine: {m['cpu']}, {m['cores']} cores ({m['cores_usable']} usable), {m['ram_gib']} GiB RAM",
        f"python {m['python']}, numpy {m['numpy']}, numba {m['numba']} "
        f"({'on' if m['numba_enabled'] else 'off'}; kernels compiled ahead of time: "
        f"{'yes' if m.get('kernels_compiled') else 'no'}), load avg {m['load_avg_start']} -> {report['load_avg_end']}",
        f"env: {' '.join(f'{k}={v}' for k, v in m['env'].items()) or '(no thread variables set)'}",
        f"sizes: {report['mode']}, total {report['wall_s']:.0f} s",
        "",
    ]
    head = ["measurement", "value", "reference", "ratio", "target", "result"]
    body = [[r["measurement"], r["value"], r["reference"], "n/a" if r["ratio"] is None else f"{r['ratio']:.3g}",
             r["target"], r["result"]] for r in report["rows"]]
    widths = [max(len(str(x[i])) for x in [head] + body) for i in range(len(head))]
    for row in [head, ["-" * w for w in widths]] + body:
        lines.append("  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip())
    for error in report["errors"]:
        lines.append(f"ERROR {error}")
    bake = report["results"].get("bake")
    if bake and bake.get("profile"):
        prof = bake["profile"]
        lines += ["", f"bake profile: one cProfile'd run, {prof['total_s']:.1f} s "
                      "(dwskin functions by cumulative time, then everything by own time)"]
        for p in prof["dwskin_by_cumulative"] + [None] + prof["by_own"][:8]:
            lines.append("  --" if p is None else
                         f"  {p['cumulative_s']:8.2f} s cum {p['own_s']:8.2f} s own {p['calls']:>6}x  {p['function']}")
    return "\n".join(lines)


SECTIONS = ("skinning", "bake", "curvature", "memory", "render", "tune", "process", "threejs", "rig")


def _bench_rig(workdir: Path, repeats: int, n_vertices: int) -> dict:
    from benchmarks.rig import bench_rig  # benchmarks.rig imports this module

    return bench_rig(workdir, repeats, n_vertices)


def run_bench(quick: bool = False, sections: tuple[str, ...] = SECTIONS, repeats: int | None = None,
              workdir: str | Path | None = None) -> dict:
    """Run the measurements; returns ``{"machine", "mode", "results", "rows", "errors", "wall_s", ...}``.

    A section that raises is reported under ``errors`` (and has no row) so the others still run.
    ``repeats`` overrides every section's repeat count.
    """
    size = dict(SIZES["quick" if quick else "full"])
    if repeats is not None:
        for key in size:
            if key.endswith("_repeats"):
                size[key] = repeats
    started = time.perf_counter()
    report = {"machine": machine_info(), "mode": "quick" if quick else "full", "sizes": size,
              "results": {}, "errors": [], "section_s": {}}
    base = Path(workdir) if workdir is not None else Path.cwd() / "bench-out"
    base.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="bench-", dir=base) as tmp:
        tmp = Path(tmp)
        jobs = {
            "skinning": lambda: bench_skinning(size["skin_n"], size["skin_frames"], size["skin_k"],
                                               size["skin_repeats"]),
            "bake": lambda: bench_bake(size["bake_n"], size["bake_frames"], size["bake_repeats"], tmp),
            "curvature": lambda: bench_curvature_case(size["curv_faces"], size["curv_repeats"]),
            "memory": lambda: bench_memory(size["mem_n"], size["mem_frames"], tmp),
            "render": lambda: bench_render_case(size["render_triangles"], size["render_size"],
                                                size["render_repeats"]),
            "tune": lambda: bench_tune(size["tune_n"], size["tune_repeats"], tmp),
            "process": lambda: bench_process(size["proc_fixed_n"], size["proc_n"], size["proc_frames"],
                                             size["proc_large_n"], size["proc_batch_n"], size["proc_batch_assets"],
                                             size["proc_batch_frames"], size["proc_repeats"], tmp),
            "threejs": lambda: bench_threejs(size["threejs_n"], size["threejs_frames"], size["threejs_repeats"], tmp),
            "rig": lambda: _bench_rig(tmp, size["rig_repeats"], size["rig_n"]),
        }
        for name in sections:
            t0 = time.perf_counter()
            try:
                report["results"][name] = jobs[name]()
            except Exception as exc:
                report["errors"].append(f"{name}: {type(exc).__name__}: {exc}")
            report["section_s"][name] = round(time.perf_counter() - t0, 2)
    report["rows"] = table_rows(report["results"])
    report["load_avg_end"] = _load()
    report["wall_s"] = time.perf_counter() - started
    return report


def main(argv: list[str] | None = None) -> int:
    """``python -m benchmarks``: print the table, write the JSON; exit 1 if a row fails or a section errs."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (seconds, for the smoke test)")
    parser.add_argument("--out", default="bench-out/bench.json", help="JSON report path (default %(default)s)")
    parser.add_argument("--repeats", type=int, default=None, help="repeats of every timing (default per section)")
    parser.add_argument("--only", default=",".join(SECTIONS), help="comma-separated sections (default all)")
    a = parser.parse_args(argv)
    sections = tuple(s.strip() for s in a.only.split(",") if s.strip())
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        parser.error(f"unknown section {', '.join(bad)}; sections: {', '.join(SECTIONS)}")
    out = Path(a.out)
    report = run_bench(quick=a.quick, sections=sections, repeats=a.repeats, workdir=out.parent)
    print(format_report(report))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1, default=float) + "\n")
    print(f"\nwritten {out}")
    failed = report["errors"] or any(r["result"] != "PASS" for r in report["rows"])
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
