"""dwskin against three.js, both as whole processes: the same LBS positions of an animated character.

``animated_character_glb`` writes :func:`benchmarks.bench.character_glb` (four tube limbs, one
mesh) with one glTF animation: each limb's twist joint turns about its bone. ``bench_threejs``
then times, round by round alternately, ``dwskin bake --clip anim:0 --method lbs --outputs
positions`` against ``node tests/reference/threejs_skin.mjs`` (three.js's
``SkinnedMesh.getVertexPosition`` per vertex and frame, as ``tests/test_threejs_reference.py``
drives it) at the same frame times, and checks that both computed the same positions.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

#: the clip: each twist joint turns this far over this many seconds, a LINEAR key every 45°
TWIST_DEG, DURATION, KEY_STEP_DEG = 180.0, 2.0, 45.0


def animated_character_glb(path: str | Path, n_vertices: int) -> Path:
    """:func:`~benchmarks.bench.character_glb` with animation 0: LeftForeArm, RightForeArm, LeftLeg
    and RightLeg each rotate about their bone (the direction of their child's translation) from
    0 to :data:`TWIST_DEG` over :data:`DURATION` s, LINEAR rotation keys (x, y, z, w) every
    :data:`KEY_STEP_DEG` (the shorter arc between keys is the intended one)."""
    import pygltflib as g

    from benchmarks.bench import animate_glb, character_glb

    path = Path(path)
    character_glb(path, n_vertices)
    gltf = g.GLTF2.load_binary(str(path))
    keys = int(round(TWIST_DEG / KEY_STEP_DEG)) + 1
    times = np.linspace(0.0, DURATION, keys, dtype=np.float32)
    angles = np.radians(np.linspace(0.0, TWIST_DEG, keys))
    names = [node.name for node in gltf.nodes]
    rotations = {}
    for joint in ("LeftForeArm", "RightForeArm", "LeftLeg", "RightLeg"):
        node = names.index(joint)
        child = gltf.nodes[node].children[0]
        axis = np.asarray(gltf.nodes[child].translation, dtype=np.float64)
        axis /= np.linalg.norm(axis)
        rotations[node] = np.concatenate([np.sin(angles / 2)[:, None] * axis, np.cos(angles / 2)[:, None]], axis=1)
    return animate_glb(path, "twist", times, rotations)


def _argv(asset: Path, workdir: Path, frames: int) -> tuple[list[str], list[str], Path, Path]:
    """(dwskin's argv, three.js's argv, dwskin's positions.npy, three's float32 .bin) for ``frames``
    frames over :data:`DURATION` s (frame k at k / fps, SPEC §3)."""
    from tests.reference.threejs import SCRIPT

    fps = (frames - 1) / DURATION
    bake_dir = workdir / "threejs-dwskin.bake"
    times = workdir / "threejs-times.json"
    times.write_text(json.dumps([k / fps for k in range(frames)]))
    out = workdir / "threejs-positions.bin"
    from benchmarks.bench import DWSKIN

    dwskin = [*DWSKIN, "bake", str(asset), "--clip", "anim:0", "--fps", repr(fps),
              "--method", "lbs", "--outputs", "positions", "-o", str(bake_dir), "--force", "--quiet"]
    three = ["node", str(SCRIPT), str(asset), "0", str(out), str(times)]  # three resolved from the script's folder
    return dwskin, three, bake_dir / "lbs" / "positions.npy", out


def bench_threejs(n: int, frames: int, repeats: int, workdir: Path) -> dict:
    """Median wall seconds of the two processes (alternating rounds, no warm-up: a user's process
    is cold too), their ratio dwskin / three.js, and the largest difference of their positions
    over the character's bounding-box diagonal (both compute glTF LBS; three in float32)."""
    from benchmarks.bench import _timed_process, load_vertex_count
    from tests.reference.threejs import threejs_available

    reason = threejs_available()
    if reason is not None:
        raise RuntimeError(f"three.js is not available: {reason}")
    asset = animated_character_glb(workdir / "threejs-character.glb", n)
    dwskin, three, ours_file, theirs_file = _argv(asset, workdir, frames)
    seconds = {"dwskin": [], "threejs": []}
    for _ in range(repeats):
        seconds["dwskin"].append(_timed_process(dwskin))
        seconds["threejs"].append(_timed_process(three))
    ours = np.load(ours_file)
    theirs = np.fromfile(theirs_file, dtype="<f4").reshape(ours.shape)
    diagonal = float(np.linalg.norm(np.ptp(ours[0].reshape(-1, 3), axis=0)))
    med = {name: float(np.median(ts)) for name, ts in seconds.items()}
    return {"vertices": load_vertex_count(asset), "frames": frames, **med, "ratio": med["dwskin"] / med["threejs"],
            "max_difference": float(np.abs(ours.astype(np.float64) - theirs).max()) / diagonal}
