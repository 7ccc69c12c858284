"""A summary of an asset for ``dwskin inspect``: skins, joint tree, primitives, animations, curvature."""

from __future__ import annotations

import numpy as np

from dwskin.asset import Asset
from dwskin.curvature import gaussian_curvature
from dwskin.twist import detect_twist_joints, skin_joint_set
from dwskin.twist_helpers import recorded_helpers
from dwskin.weld import weld_vertices


def describe_asset(asset: Asset, joint_names: list[str] | None = None) -> dict:
    """A JSON-ready dict describing ``asset`` (the schema of ``dwskin inspect --json``)."""
    found, skipped = detect_twist_joints(asset, joint_names)
    twist = {tj.joint: tj for tj in found}
    joints = skin_joint_set(asset)
    skins = [{"index": s.index, "name": s.name, "joints": [int(j) for j in s.joints],
              "joint_names": [asset.nodes[j].name for j in s.joints]} for s in asset.skins]
    prims = []
    for p in asset.skinned_primitives:
        welded, _ = weld_vertices(p.positions)
        k = gaussian_curvature(p.positions, p.faces)
        influences = np.count_nonzero(p.weights > 0, axis=1)
        prims.append({
            "node": p.node, "mesh": p.mesh, "primitive": p.primitive, "skin": p.skin,
            "vertices": p.vertex_count, "triangles": int(p.faces.shape[0]),
            "welded_vertices": int(welded.shape[0]), "indexed": p.indices is not None,
            "normals": p.normals is not None, "morph_targets": len(p.targets),
            "influences_max": int(influences.max()) if influences.size else 0,
            "influences_histogram": {str(i): int(c) for i, c in enumerate(np.bincount(influences)) if c and i},
            "rotation_weights": p.twist_weights is not None,
            "curvature": {"min": float(k.min()), "median": float(np.median(k)), "max": float(k.max()),
                          "mean_abs": float(np.abs(k).mean())} if k.size else None,
        })
    anims = [{"index": a.index, "name": a.name, "start": a.start, "end": a.end,
              "duration": a.end - a.start, "channels": len(a.channels),
              "interpolation": sorted({c.interpolation for c in a.channels}),
              "paths": sorted({c.path for c in a.channels})} for a in asset.animations]
    helpers = helper_entries(asset)
    return {
        "file": asset.path, "sha256": asset.sha256, "nodes": len(asset.nodes), "skins": skins,
        "joint_tree": _tree(asset, joints, twist, helpers), "primitives": prims, "animations": anims,
        "unskinned_meshes": unskinned_meshes(asset, joints),
        "twist_joints": [tj.to_json() for tj in twist.values()],
        "skipped_twist_joints": skipped,
        # only a rigged file has the key: every other file's summary is as it was
        **({"twist_helpers": helpers} if helpers else {}),
    }


def helper_entries(asset: Asset) -> list[dict]:
    """The twist helper joints ``dwskin rig`` recorded: node, name, its twist joint, side
    (``parent`` / ``twist``) and share of the twist (``fraction``); empty for other files."""
    return [{"node": h.node, "name": h.name, "twist_joint": h.twist_joint,
             "twist_joint_name": asset.nodes[h.twist_joint].name if 0 <= h.twist_joint < len(asset.nodes) else None,
             "side": h.side, "fraction": h.fraction} for h in recorded_helpers(asset.extras)]


def unskinned_meshes(asset: Asset, joints: set[int]) -> list[dict]:
    """Per mesh node without a skin (in node-index order): its mesh, primitives and vertices,
    the node it follows rigidly (its own), and the nearest joint at or above that node (None
    when it hangs below no joint)."""
    out: dict[int, dict] = {}
    for p in asset.primitives:
        if p.skinned:
            continue
        entry = out.get(p.node)
        if entry is None:
            joint = p.node
            while joint >= 0 and joint not in joints:  # why: a walk up one node chain
                joint = asset.nodes[joint].parent
            entry = out[p.node] = {
                "node": p.node, "node_name": asset.nodes[p.node].name, "mesh": p.mesh,
                "mesh_name": asset.mesh_name(p.mesh), "follows": p.node, "primitives": 0, "vertices": 0,
                "morph_targets": len(p.targets), "joint": None if joint < 0 else int(joint),
                "joint_name": None if joint < 0 else asset.nodes[joint].name}
        entry["primitives"] += 1
        entry["vertices"] += p.vertex_count
    return list(out.values())


def _tree(asset: Asset, joints: set[int], twist: dict, helpers: list[dict] = ()) -> list[dict]:
    """Joints as a forest (roots: joints whose parent is not a joint), twist joints and twist
    helpers (``dwskin rig``'s) marked."""
    helper = {h["node"]: h for h in helpers}

    def entry(i: int) -> dict:
        made = {"node": i, "name": asset.nodes[i].name, "children": []}
        if i in twist:
            made["twist"] = twist[i].reason
        if i in helper:
            h = helper[i]
            made["helper"] = f"{h['fraction']:.0%} of {h['twist_joint_name']}'s twist, {h['side']} side"
        return made

    forest = [entry(j) for j in sorted(joints) if asset.nodes[j].parent not in joints]
    stack = list(forest)
    while stack:  # why: iterative; a joint chain can be deeper than Python's recursion limit
        parent = stack.pop()
        parent["children"] = [entry(c) for c in asset.nodes[parent["node"]].children if c in joints]
        stack.extend(parent["children"])
    return forest


#: levels of the joint tree drawn as indentation; deeper joints are drawn at this indent with
#: their depth written out (a 10^4-deep chain indented in full is 150 MB of spaces)
TREE_INDENT_LEVELS = 32


def tree_lines(forest: list[dict], indent: str = "") -> list[str]:
    """Text lines of the joint tree, twist joints marked with ``*`` and the reason.

    Below :data:`TREE_INDENT_LEVELS` levels the indent stops growing and each line says its
    depth (``(depth 40)``), so the text stays linear in the number of joints.
    """
    lines = []
    stack = [(entry, i == len(forest) - 1, indent, 1) for i, entry in reversed(list(enumerate(forest)))]
    while stack:  # why: iterative, as `_tree`
        entry, last, pad, depth = stack.pop()
        mark = f"  * twist ({entry['twist']})" if "twist" in entry else ""
        mark += f"  + helper ({entry['helper']})" if "helper" in entry else ""
        deep = f"(depth {depth}) " if depth > TREE_INDENT_LEVELS else ""
        lines.append(f"{pad}{'└─ ' if last else '├─ '}{deep}{entry['name']} [{entry['node']}]{mark}")
        kids = entry["children"]
        inner = pad + ("   " if last else "│  ") if depth < TREE_INDENT_LEVELS else pad
        stack.extend((kid, k == len(kids) - 1, inner, depth + 1) for k, kid in reversed(list(enumerate(kids))))
    return lines
