"""three.js's CPU skinning as an independent glTF reference: (frames, vertices, 3) world positions.

Runs ``threejs_skin.mjs`` (beside this file) under Node with the ``three`` package installed in
the project's ``node_modules`` (``npm install`` in the project root). Test-only code.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).with_name("threejs_skin.mjs")
PROJECT_ROOT = Path(__file__).resolve().parents[2]
THREE_PACKAGE = PROJECT_ROOT / "node_modules" / "three" / "package.json"


class ThreejsUnavailable(RuntimeError):
    """Node or the ``three`` package is missing, so the reference cannot run."""


@dataclass(frozen=True)
class ReferenceFrames:
    """The reference's output for one asset and clip.

    Attributes
    ----------
    positions : (f, V, 3) float64
        World-space skinned positions (glTF §3.7.3, the skinned mesh node's own transform
        ignored), primitives concatenated in dwskin's positions.npy order.
    times : (f,) float64
        Sample times in seconds.
    primitives : list of dict
        ``{"node", "mesh", "primitive", "vertex_offset", "vertex_count"}`` per skinned
        primitive, in the order of ``positions``.
    three_revision : str
        three.js revision that computed them.
    """

    positions: np.ndarray
    times: np.ndarray
    primitives: list
    three_revision: str


def threejs_available() -> str | None:
    """Why the reference cannot run, or None when Node and ``three`` are both installed."""
    if shutil.which("node") is None:
        return "node is not on PATH (install Node 20)"
    if not THREE_PACKAGE.is_file():
        return f"three.js is not installed: run `npm install` in {PROJECT_ROOT}"
    return None


def threejs_frames(
    path, anim_index: int, times, *, normalize_rotations: bool = False, timeout: float = 300.0
) -> ReferenceFrames:
    """Skin every skinned primitive of a glTF file with three.js at the given times.

    Parameters
    ----------
    path : str or Path
        ``.glb`` or ``.gltf`` (external buffers resolved beside it).
    anim_index : int
        Index into the file's ``animations``; sampled as three's AnimationMixer does
        (LoopOnce, clamped, absolute time).
    times : (f,) float
        Seconds.
    normalize_rotations : bool
        Scale every node quaternion to unit length before building matrices. three itself
        does not (LINEAR/STEP keys are used as stored); see the notes in threejs_skin.mjs.
    timeout : float
        Seconds before the Node process is abandoned.

    Returns
    -------
    ReferenceFrames
        ``positions`` (f, V, 3) float64 from three's float32 output.

    Raises
    ------
    ThreejsUnavailable
        Node or three is missing.
    RuntimeError
        three failed to load or sample the file (its message included).
    """
    reason = threejs_available()
    if reason is not None:
        raise ThreejsUnavailable(reason)
    times = [float(t) for t in np.atleast_1d(np.asarray(times, dtype=np.float64))]
    if not times:
        raise ValueError("times: at least one sample time is needed")
    with tempfile.TemporaryDirectory(prefix="dwskin-threejs-") as tmp:
        times_file = Path(tmp) / "times.json"
        times_file.write_text(json.dumps(times))
        out = Path(tmp) / "positions.bin"
        command = ["node", str(SCRIPT), str(path), str(int(anim_index)), str(out), str(times_file)]
        if normalize_rotations:
            command.append("--normalize-rotations")
        run = subprocess.run(
            command, cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=timeout
        )
        if run.returncode != 0:
            raise RuntimeError(
                f"three.js reference failed on {path} (exit {run.returncode}): "
                f"{run.stderr.strip() or run.stdout.strip()}"
            )
        meta = json.loads(Path(str(out) + ".json").read_text())
        flat = np.fromfile(out, dtype="<f4")
    positions = flat.reshape(len(times), meta["vertex_count"], 3).astype(np.float64)
    return ReferenceFrames(
        positions=positions,
        times=np.asarray(meta["times"], dtype=np.float64),
        primitives=meta["primitives"],
        three_revision=str(meta["three"]),
    )


def threejs_positions(
    path, anim_index: int, times, *, normalize_rotations: bool = False
) -> np.ndarray:
    """World positions (f, V, 3) float64 of every skinned primitive, skinned by three.js.

    Same order as dwskin's positions.npy: skinned mesh nodes in node-index order, each
    node's primitives in order, each in its POSITION accessor's order. See
    :func:`threejs_frames` for the parameters and the per-primitive layout.
    """
    return threejs_frames(
        path, anim_index, times, normalize_rotations=normalize_rotations
    ).positions


def bbox_diagonal(positions) -> float:
    """Length of the axis-aligned bounding-box diagonal of (..., 3) points."""
    points = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
