"""Blender's glTF importer and Armature modifier as a by-hand reference (not run by ``make test``).

Blender is a ~370 MB wheel for Python 3.11 (``pip install bpy==5.0.1`` into a venv of its
own); this script runs under that interpreter, not dwskin's:

    /path/to/bpy-venv/bin/python tests/reference/blender_play.py FILE.glb ANIMATION OUT.npy

It imports FILE.glb, plays ANIMATION (an action name or its prefix; empty for the first) frame by
frame at Blender's scene rate (24 fps, glTF time t at frame ``t·24 + first frame``), evaluates the
mesh through the Armature modifier (plain LBS: "Preserve Volume" off, the importer's default) and
saves the (frames, vertices, 3) world positions in glTF's axes (Y up: glTF (x, y, z) is Blender
(x, −z, y)). Compare with ``dwskin bake FILE.glb --clip anim:K --fps 30 --method lbs --outputs
positions``: Blender frame 4k is dwskin frame 5k (t = k/6 s); the importer keeps the vertex
order of a primitive whose vertices are not split, else match by the rest positions.
"""

import sys

import bpy
import numpy as np


def play(path: str, action_name: str) -> np.ndarray:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=path)
    scene = bpy.context.scene
    armature = next(o for o in scene.objects if o.type == "ARMATURE")
    mesh = next(o for o in scene.objects if o.type == "MESH")
    action = next(a for a in bpy.data.actions if a.name.startswith(action_name))
    armature.animation_data.action = action
    if getattr(action, "slots", None):  # Blender 4.4+: an action drives its object through a slot
        armature.animation_data.action_slot = action.slots[0]
    first, last = (int(round(f)) for f in action.frame_range)
    frames = []
    for frame in range(first, last + 1):
        scene.frame_set(frame)
        evaluated = mesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
        data = evaluated.to_mesh()
        co = np.empty(len(data.vertices) * 3, np.float32)
        data.vertices.foreach_get("co", co)
        world = np.array(mesh.matrix_world)
        co = co.reshape(-1, 3) @ world[:3, :3].T + world[:3, 3]
        evaluated.to_mesh_clear()
        frames.append(np.stack([co[:, 0], co[:, 2], -co[:, 1]], axis=-1))
    return np.stack(frames)


if __name__ == "__main__":
    file, name, out = sys.argv[-3:]
    np.save(out, play(file, name))
