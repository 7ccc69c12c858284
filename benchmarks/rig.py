"""``dwskin rig`` against ``dwskin weights`` on the same character (issue 16's speed target).

The character is :func:`benchmarks.bench.character_glb` (four Mixamo-named tube limbs, four
twist joints found by name) with about 30,000 vertices and a 10 s animation added here: every
joint keyed at 30 fps (301 LINEAR rotation keys), the elbows and knees swinging and twisting at
once (so the helpers' keys are refined, not copied). Both commands run as fresh processes, as a
user runs them, in alternating rounds; medians.

``python -m benchmarks.rig`` prints the rows (``--repeats N``, ``--vertices N``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.bench import DWSKIN, _row, _timed_process, animate_glb, character_glb
from benchmarks.skinning import alternating_medians

VERTICES = 30_000
SECONDS = 10.0
KEY_FPS = 30


def _quat(axis, angle):
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    half = np.asarray(angle, dtype=np.float64)[:, None] / 2
    return np.concatenate([axis[None] * np.sin(half), np.cos(half)], axis=1)


def _qmul(a, b):
    x1, y1, z1, w1 = np.moveaxis(a, -1, 0)
    x2, y2, z2, w2 = np.moveaxis(b, -1, 0)
    return np.stack([w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2, w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2], axis=-1)


def animated_character_glb(path: Path, n_vertices: int = VERTICES, seconds: float = SECONDS) -> Path:
    """:func:`benchmarks.bench.character_glb` with one animation of ``seconds`` s keyed at 30 fps on
    every joint: upper limbs swing ±30°, elbows and knees swing ±40° and twist ±150° together."""
    import pygltflib as g

    path = character_glb(path, n_vertices)
    gltf = g.GLTF2().load(str(path))
    times = np.linspace(0.0, seconds, int(seconds * KEY_FPS) + 1)
    rotations = {}
    for index, node in enumerate(gltf.nodes):
        if node.mesh is not None or index == 0 or not node.children:
            continue  # the mesh node, the root and the limb ends
        phase = 0.7 * index
        # the bone axis of a limb: its child's offset (±X arms, −Y legs)
        axis = np.asarray(gltf.nodes[node.children[0]].translation, dtype=np.float64)
        side = np.cross(axis, [0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        if np.linalg.norm(side) < 1e-9:
            side = np.array([0.0, 0.0, 1.0])
        twist = "Fore" in (node.name or "") or (node.name or "").endswith("Leg") and "Up" not in node.name
        swing = _quat(side, np.radians(40.0 if twist else 30.0) * np.sin(2 * np.pi * times / 3.0 + phase))
        rotations[index] = (_qmul(swing, _quat(axis, np.radians(150.0) * np.sin(2 * np.pi * times / 4.0 + phase)))
                            if twist else swing)
    return animate_glb(path, "exercise", times, rotations)


def bench_rig(workdir: Path, repeats: int = 5, n_vertices: int = VERTICES) -> dict:
    """Median seconds of ``dwskin rig`` and ``dwskin weights`` (tuned, the
    default, and ``--no-tune``) on the animated character, each a fresh process, alternating.

    ``ratio`` = rig / weights (the issue's target: ≤ 2); ``ratio_untuned`` = rig / weights --no-tune.
    The rig's report (helpers, moved and trimmed vertices, the keys of its animation) is kept.
    """
    workdir = Path(workdir)
    path = animated_character_glb(workdir / "rig-character.glb", n_vertices)

    def run(command, out, *extra):
        return _timed_process([*DWSKIN, command, str(path), "-o", str(workdir / out), "--force", "--quiet", *extra])

    med = alternating_medians({"rig": lambda: run("rig", "rigged.glb"),
                               "weights": lambda: run("weights", "weighted.glb"),
                               "weights_untuned": lambda: run("weights", "untuned.glb", "--no-tune")}, repeats)
    report = json.loads(subprocess.run([*DWSKIN, "rig", str(path), "-o", str(workdir / "rigged.glb"), "--force",
                                        "--json"], capture_output=True, text=True, check=True).stdout)
    from dwskin.gltf import load_asset

    rigged = load_asset(workdir / "rigged.glb")
    source = load_asset(path)
    return {"vertices": source.vertex_count, "twist_joints": len(report["twist_joints"]),
            "animation_s": source.animations[0].end - source.animations[0].start,
            "source_keys": sum(len(c.times) for c in source.animations[0].channels),
            "rigged_keys": sum(len(c.times) for c in rigged.animations[0].channels),
            "helper_joints": report["helper_joints"], "rig_s": med["rig"], "weights_s": med["weights"],
            "weights_untuned_s": med["weights_untuned"], "ratio": med["rig"] / med["weights"],
            "ratio_untuned": med["rig"] / med["weights_untuned"], "repeats": repeats}


def _s(seconds: float) -> str:
    return f"{1000 * seconds:.0f} ms" if seconds < 10 else f"{seconds:.1f} s"


def rig_rows(result: dict) -> list[dict]:
    """The row of ``make bench``'s table (:func:`benchmarks.bench._row`; target ``TARGETS["rig"]``)."""
    what = (f"process: rig, {result['vertices']:,}-vertex character, {result['twist_joints']} twist joints, "
            f"{result['animation_s']:g} s animation: time / weights")
    return [_row(what, "rig", _s(result["rig_s"]),
                 f"weights {_s(result['weights_s'])}; --no-tune {_s(result['weights_untuned_s'])}", result["ratio"])]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.rig", description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--vertices", type=int, default=VERTICES)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="dwskin-bench-rig-") as tmp:
        result = bench_rig(Path(tmp), args.repeats, args.vertices)
    for row in rig_rows(result):
        print(f"{row['measurement']}: {row['value']} vs {row['reference']}, ratio {row['ratio']:.2f} "
              f"(target {row['target']}) {row['result']}")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
