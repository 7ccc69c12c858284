"""The before/after picture: methods × frames, rendered offscreen, on one labelled sheet.

Data flow: :func:`dwskin.plan.plan_clip` (clip, pose, motion) → skinned frames per method →
one camera framed on the twist joint's region (the same for every cell, so cells compare pixel
for pixel) → :func:`dwskin.render.render` per cell → :func:`dwskin.sheet.compose_sheet` →
:func:`dwskin.sheet.write_image` (OpenImageIO; PNG, EXR, TIFF, JPEG by extension).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dwskin.atomic import check_output, is_stream, protected_files
from dwskin.clips import procedural_bend_angles
from dwskin.deform import skin_chunk
from dwskin.errors import OptionError
from dwskin.estimate import check_compare
from dwskin.framing import SheetView, sheet_view
from dwskin.gltf import load_asset
from dwskin.methods import parse_methods
from dwskin.metrics.measures import collapse_ratio
from dwskin.params import (CLIP_DEFAULTS, COMPARE_METHODS, DEFAULT_FPS, HEATMAPS, SIZE, VIEWS, check_choice, check_size,
                           frame_items)
from dwskin.plan import Plan, chunk_frames, plan_clip
from dwskin.rig import limb_masks
from dwskin.twist import find_twist_joints
from dwskin.weights import WeightParams, weight_change
from dwskin.weld import first_copies

#: below this twist of the focus joint in a frame (degrees) its collapse is not shown: LBS
#: then keeps cos(5°) > 99.6% of the radius, so the ratio would measure a bend, not a twist
MIN_TWIST_DEG = 10.0
#: the sheet's note on what the captions' collapse measures (SPEC §4)
COLLAPSE_NOTE = (f"collapse: the thinnest slab's mean radius about the bone over its rest value "
                 f"(1 = kept, 0 = collapsed), where the joint twists {MIN_TWIST_DEG:.0f}° or more")
#: default columns of a twist clip, degrees (clipped to the clip's own range)
DEFAULT_TWIST_COLUMNS = (0.0, 90.0, 150.0, 180.0)


def default_output(input_path: str | Path) -> Path:
    """``INPUT-stem.compare.png`` in the current folder."""
    return Path.cwd() / f"{Path(input_path).stem}.compare.png"


def choose_frames(spec: str | None, plan: Plan) -> list[int]:
    """Frame indices for ``--frames``.

    ``spec``: comma-separated items, each ``last``, ``first``, a frame index (``12`` or
    ``f12``), or an angle (``150deg``, ``150°``). For a procedural twist clip a plain number is
    an angle (``90,150,180``); elsewhere it is an index. None: four columns spread over the clip
    (for twist clips 0°, 90°, 150°, 180° as far as the clip reaches).
    """
    f = len(plan.times)
    angles = plan.twist_target_deg
    twist_clip = angles is not None and np.ptp(angles) > 0
    if spec is None or not spec.strip():
        if twist_clip:
            top = float(np.max(np.abs(angles)))
            wanted = sorted({min(a, top) for a in DEFAULT_TWIST_COLUMNS})
            return _dedupe([_nearest_angle(a, angles) for a in wanted])
        return _dedupe([int(round(x)) for x in np.linspace(0, f - 1, min(4, f))])
    out = []
    # the items' form is checked by params (the CLI's usage error); what they mean needs the clip
    for item, kind, value in frame_items(spec):
        if kind == "last":
            out.append(f - 1)
        elif kind == "first":
            out.append(0)
        elif kind == "index":
            out.append(_index(value, f, item))
        elif kind == "angle" or twist_clip:
            if angles is None:
                raise OptionError(f"--frames {item}: angles need a procedural twist clip",
                                  hint="give frame indices, first or last")
            out.append(_nearest_angle(value, angles))
        else:
            if value != int(value):
                raise OptionError(f"--frames {item}: a frame index is a whole number")
            out.append(_index(int(value), f, item))
    return out


def _index(k: int, f: int, item: str) -> int:
    if not 0 <= k < f:
        raise OptionError(f"--frames {item}: the clip has frames 0 to {f - 1}")
    return k


def _nearest_angle(a: float, angles: np.ndarray) -> int:
    return int(np.argmin(np.abs(np.abs(angles) - abs(a))))


def _dedupe(frames: list[int]) -> list[int]:
    return list(dict.fromkeys(frames))


@dataclass
class Cells:
    """Skinned meshes of the chosen frames: ``positions[method][j]`` (V, 3), normals alike."""

    positions: dict
    normals: dict


def skin_selected(plan: Plan, methods: list[str], frames: list[int]) -> Cells:
    """Skin the whole clip (``dw`` needs the frames before) and keep the chosen frames."""
    f = len(plan.times)
    pos: dict = {m: [None] * len(frames) for m in methods}
    nrm: dict = {m: [None] * len(frames) for m in methods}
    where = {k: j for j, k in enumerate(frames)}
    for method in methods:
        for span in chunk_frames(f, plan.asset.vertex_count):
            start, stop = span.start, span.stop
            hits = [k for k in range(start, stop) if k in where]
            if not hits:
                continue
            chunk = skin_chunk(plan.rig, plan.pose, plan.motion, method, span)
            for k in hits:
                pos[method][where[k]] = np.concatenate([p[k - start] for p, _ in chunk]).astype(np.float64)
                nrm[method][where[k]] = np.concatenate([
                    n[k - start] if n is not None else welded_normals(p[k - start], pr)
                    for (p, n), pr in zip(chunk, plan.rig.primitives)]).astype(np.float64)
    return Cells(pos, nrm)


def welded_normals(positions: np.ndarray, pr) -> np.ndarray:
    """(n, 3) smooth normals of a primitive without NORMAL, over its welded mesh.

    A triangle soup (Fox) has no shared vertices, so per-vertex normals would shade it flat;
    the welded mesh shares them and gives the smooth shading a viewer shows for such a file.
    """
    from dwskin.render import vertex_normals

    first = first_copies(pr.weld_inverse)
    return vertex_normals(np.asarray(positions, dtype=np.float64)[first], pr.welded_faces)[pr.weld_inverse]


def all_faces(plan: Plan) -> np.ndarray:
    """(m, 3) faces of every primitive (skinned or not), indexed into the concatenated vertices."""
    offsets = plan.asset.vertex_offsets()
    return np.concatenate([p.faces + o for p, o in zip(plan.asset.primitives, offsets[:-1])])


def focus_vertices(plan: Plan, joint: int) -> np.ndarray:
    """(V,) bool: the twist joint's region and its limb (:func:`limb_vertices`)."""
    return np.concatenate([pr.regions[:, joint] for pr in plan.rig.primitives]) | limb_vertices(plan, joint)


def limb_vertices(plan: Plan, joint: int) -> np.ndarray:
    """(V,) bool: the limb of twist joint ``joint`` (an index into ``plan.rig.twist_joints``).

    A skinned vertex with more than half its weight on the parent joint, the twist joint or a
    joint below it (the upper arm, the forearm and the hand: the collapse metric's members,
    not cut at the child's child); an unskinned mesh whose node is the parent joint or lies
    below the twist joint (a robot's forearm part, a prop in the hand).
    """
    return np.concatenate(limb_masks(plan.asset, plan.asset.primitives, plan.rig.twist_joints[joint],
                                     rigid_parts=True))


def focus_points(plan: Plan, cells: Cells, frames: list[int], focus: np.ndarray, joint: int | None) -> np.ndarray:
    """(p, 3) what every cell shows whole: the focus vertices of every method in every frame
    shown, and the limb's joints there (parent, twist joint, the child's child)."""
    pts = [p[focus] for rows in cells.positions.values() for p in rows]
    if joint is not None:
        pts.append(plan.limbs[joint].chain[frames].reshape(-1, 3))
    return np.concatenate(pts)


def frame_cells(plan: Plan, cells: Cells, frames: list[int], view: str = "front", size: int = SIZE,
                whole: bool = False) -> SheetView:
    """The one camera (and cell size) of every cell: :func:`dwskin.framing.sheet_view` of the
    first twist joint's region and limb in every frame and method shown (the whole model with
    ``whole`` or without a twist joint), from the character's ``view`` side."""
    joint = None if whole or not plan.rig.twist_joints else 0
    shown = [p for rows in cells.positions.values() for p in rows]
    focus = np.ones(len(shown[0]), dtype=bool) if joint is None else focus_vertices(plan, joint)
    return sheet_view(focus_points(plan, cells, frames, focus, joint), view, size, *skeleton(plan, frames),
                      all_points=np.concatenate(shown))


def skeleton(plan: Plan, frames: list[int]) -> tuple[list[str], np.ndarray]:
    """The skin joints' names and world positions (f, j, 3) in ``frames``: who faces where."""
    joints = np.array(sorted({int(j) for s in plan.asset.skins for j in s.joints}), dtype=np.int64)
    names = [plan.asset.nodes[j].name for j in joints]
    return names, plan.pose.world[np.asarray(frames)][:, joints][..., :3, 3]


def limb_twist_joint(plan: Plan, joint: int) -> bool:
    """Whether twist joint ``joint`` (an index into ``plan.rig.twist_joints``) is one detection
    finds without ``--joint`` (a lower-limb name or a limb chain), the joints the collapse
    ratio is about; a spine joint named with ``--joint`` is not."""
    node = plan.rig.twist_joints[joint].joint
    return node in {t.joint for t in find_twist_joints(plan.asset)}


def heat_values(kind: str, plan: Plan, positions: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """(V,) scalar per vertex for ``--heatmap``: K, the weight change, or distance to rest.

    An unskinned primitive (no curvature computed, no rotation weights) reads 0 for the
    first two: a neutral colour, not a value of its own.
    """
    if kind == "curvature":
        return np.concatenate([np.zeros(pr.prim.vertex_count) if pr.curvature is None else pr.curvature
                               for pr in plan.rig.primitives])
    if kind == "weights":
        return np.concatenate([weight_change(pr.prim.joints, pr.prim.weights, pr.rot_joints, pr.rot_weights)
                               for pr in plan.rig.primitives])
    if kind == "displacement":
        return np.linalg.norm(positions - rest, axis=1)
    raise OptionError(f"--heatmap {kind}: unknown", hint=f"heatmaps: {', '.join(HEATMAPS)}")


def compare(input_path: str | Path, clip: str, methods: list[str] | str = COMPARE_METHODS,
            frames: str | None = None, output: str | Path | None = None, view: str = "front",
            whole: bool = False, heatmap: str | None = None, size: int = SIZE, fps: float = DEFAULT_FPS,
            joints: list[str] | None = None, params: WeightParams | None = None,
            duration: float = CLIP_DEFAULTS["duration"], keys: int = CLIP_DEFAULTS["keys"],
            force: bool = False) -> dict:
    """Render the comparison sheet and write it; returns what was drawn (frames, metrics, camera)."""
    from dwskin.signals import deferred_signals

    with deferred_signals():
        # OpenImageIO's nanobind module interrupted while it loads crashed the process
        import OpenImageIO  # noqa: F401
    from dwskin.render import render
    from dwskin.sheet import colormap, compose_sheet, write_image, writable_extensions

    methods = parse_methods(methods)
    check_choice(view, VIEWS, "--view")
    if heatmap is not None:
        check_choice(heatmap, HEATMAPS, "--heatmap")
    check_size(size)
    input_path = Path(input_path)
    output = Path(output) if output is not None else default_output(input_path)
    ext = "png" if is_stream(output) else output.suffix.lower().lstrip(".") or "png"
    if ext not in [e.lstrip(".") for e in writable_extensions()]:
        raise OptionError(f"cannot write '.{ext}' images", path=str(output),
                          hint=f"OpenImageIO writes {' '.join(writable_extensions())}")
    # refused before any work: an output that is or replaces a file the input reads (its
    # textures too), or an existing file that is not an image
    protect = protected_files([input_path])
    check_output(output, force, protect=protect, kind="image")
    asset = load_asset(input_path)
    # the clip's keys, frames and memory, refused over a limit before any of it is made
    check_compare(asset, clip, fps, methods, joints, duration, keys, size)
    plan = plan_clip(asset, clip, fps, joints, params, duration, keys)
    chosen = choose_frames(frames, plan)
    cells = skin_selected(plan, methods, chosen)
    faces = all_faces(plan)
    rest = np.concatenate(plan.rest).astype(np.float64)

    focus_joint = 0 if plan.rig.twist_joints else None
    shot = frame_cells(plan, cells, chosen, view, size, whole)
    camera = shot.camera
    show_collapse = focus_joint is not None and limb_twist_joint(plan, focus_joint)

    heat_range = None
    if heatmap:
        values = {(m, j): heat_values(heatmap, plan, cells.positions[m][j], rest)
                  for m in methods for j in range(len(chosen))}
        vals = np.concatenate(list(values.values()))
        lo, hi = _heat_range(heatmap, vals)
        heat_range = (lo, hi)
    grid, labels = [], []
    collapse: dict = {m: [] for m in methods}
    for m in methods:
        row, row_labels = [], []
        for j, k in enumerate(chosen):
            colors = colormap(values[(m, j)], *heat_range, name=_cmap(heatmap)) if heatmap else None
            image = render(cells.positions[m][j], faces, camera, size=shot.size, normals=cells.normals[m][j],
                           colors=colors)
            row.append(image)
            collapse[m].append(cell_collapse(plan, cells.positions[m][j], k, focus_joint))
            row_labels.append(_caption(plan, k, collapse[m][-1], show_collapse))
        grid.append(row)
        labels.append(row_labels)
    name = plan.rig.twist_joints[focus_joint].name if focus_joint is not None else "whole model"
    title = f"{input_path.name} · {clip} · {name} · {view} view"
    colorbar = (heatmap, heat_range[0], heat_range[1], _cmap(heatmap)) if heatmap else None
    note = _note(plan, focus_joint, show_collapse, labels)
    sheet = compose_sheet(grid, methods, labels, title=title, colorbar=colorbar, note=note)
    write_image(output, sheet, force=force, protect=protect)
    return {
        "input": str(input_path), "output": str(output), "clip": clip, "methods": methods, "frames": chosen,
        "times": [float(plan.times[k]) for k in chosen], "view": view, "heatmap": heatmap,
        "focus": name, "size": [int(sheet.shape[1]), int(sheet.shape[0])],
        "camera": {"eye": [float(x) for x in camera.eye], "target": [float(x) for x in camera.target],
                   "up": [float(x) for x in camera.up]},
        "cell_size": [int(x) for x in shot.size], "front": [float(x) for x in shot.front],
        "front_from": shot.front_from,
        "collapse": collapse, "captions": {m: [list(c) for c in r] for m, r in zip(methods, labels)},
        "note": note,
    }


def _cmap(heatmap: str) -> str:
    return {"curvature": "blue-red", "weights": "viridis", "displacement": "inferno"}[heatmap]


def _heat_range(kind: str, values: np.ndarray) -> tuple[float, float]:
    if kind == "curvature":
        # symmetric about 0 so the sign reads; robust to a few extreme vertices
        a = float(np.percentile(np.abs(values), 90)) or 1.0
        return -a, a
    hi = float(values.max()) if values.size else 1.0
    return 0.0, hi if hi > 0 else 1.0


def cell_collapse(plan: Plan, positions: np.ndarray, k: int, joint: int | None) -> float | None:
    """Collapse ratio (SPEC §4) of the focus twist joint in one skinned frame.

    None when there is no focus joint, or when the ratio is not a number (no vertex in any
    slab at rest, or a frame that is not finite): shown as "-", written as ``null``.
    """
    if joint is None:
        return None
    limb = plan.limbs[joint]
    ratio, _ = collapse_ratio(positions[None], limb.chain[k:k + 1], limb.slabs)
    value = float(ratio[0])
    return value if np.isfinite(value) else None


def _caption(plan: Plan, k: int, collapse: float | None, show_collapse: bool) -> tuple[str, str]:
    """("frame k  angle", "collapse c"): the second line is empty where the collapse does not
    apply (no limb twist joint in focus, or the joint twists less than :data:`MIN_TWIST_DEG`)."""
    from dwskin.sheet import degrees_label

    bend = procedural_bend_angles(plan.clip, plan.times)
    if bend is not None and np.ptp(bend) > 0:
        # a bend clip's frame is its bend; then the twist, when the clip also twists
        angle = f"{degrees_label(bend[k])} bend"
        if np.ptp(plan.twist_target_deg) > 0:
            angle += f" {degrees_label(plan.twist_target_deg[k])} twist"
    elif plan.twist_target_deg is not None:
        angle = degrees_label(plan.twist_target_deg[k])
    elif plan.rig.twist_joints:
        angle = f"{degrees_label(np.degrees(plan.motion.twist[k, 0]))} twist"
    else:
        angle = ""
    line = ""
    if show_collapse and twisted(plan, k, 0):
        line = "collapse -" if collapse is None else f"collapse {collapse:.2f}"
    return f"frame {k}  {angle}".strip(), line


def twisted(plan: Plan, k: int, joint: int) -> bool:
    """Whether twist joint ``joint`` is turned by :data:`MIN_TWIST_DEG` or more from the bind
    pose about its bone in frame ``k`` (a NaN twist is not)."""
    return bool(np.abs(np.degrees(plan.motion.twist[k, joint])) >= MIN_TWIST_DEG)


def _note(plan: Plan, joint: int | None, show_collapse: bool, captions: list[list[tuple]]) -> str:
    """The line under the title that says what the collapse numbers are, or why there are none."""
    if joint is None:
        return ""
    name = plan.rig.twist_joints[joint].name
    if not show_collapse:
        return f"no collapse shown: {name} is not a limb's twist joint (by name or limb chain)"
    if not any(c[1] for row in captions for c in row):
        return f"no collapse shown: {name} twists less than {MIN_TWIST_DEG:.0f}° in every frame shown"
    return COLLAPSE_NOTE
