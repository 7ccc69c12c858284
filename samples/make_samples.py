"""Generate the bundled sample assets: samples/arm.glb and samples/leg.glb.

Both are closed tubes (capped cylinders) skinned with smooth weights across each joint,
dense enough to show the candy-wrapper collapse of linear blend skinning:

* ``arm.glb``: joints ``UpperArm`` (root, at the origin), ``ForeArm`` (elbow, x = 1) and
  ``Hand`` (x = 2, a leaf with no weights: it gives the forearm its bone axis). The tube runs
  along +X from x = 0 to x = 2, radius 0.12 tapering to 0.09 with a 12% bulge at the elbow. Across the elbow the forearm weight rises by a
  smoothstep from x = 0.8 to x = 1.2, so the ring at x = 1 carries exactly 0.5 / 0.5.
  One animation, ``wave``: the elbow bends 60° and back over 2 s.
* ``leg.glb``: joints ``Thigh`` (hip, y = 1), ``Shin`` (knee, y = 0.5), ``Foot`` (ankle,
  y = 0.08); the tube runs down from y = 1 to y = 0, radius 0.09 tapering to 0.06 with a knee bulge, smooth weights across
  knee (0.4 … 0.6) and ankle (0.03 … 0.13). One animation, ``kick``.

Run ``python samples/make_samples.py [OUTDIR]`` (``make samples``). The output is a pure
function of this script: no timestamps, byte-identical on every run.
"""

from __future__ import annotations

import struct
import sys
from pathlib import Path

import numpy as np
import pygltflib as g

RING_SEGMENTS = 48


def smoothstep(x, a, b):
    t = np.clip((x - a) / (b - a), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def capped_tube(length: float, radius, rings: int, segments: int = RING_SEGMENTS):
    """A closed tube along +X from 0 to ``length``; returns positions, normals, faces, axial x.

    ``radius`` is a function of x (a limb's profile: taper and a bulge at the joint, so the
    surface has the curvature the paper's threshold selects on).

    The side has ``rings`` rings of ``segments`` vertices; each cap is a separate fan with its
    own centre and its own ring copy so cap normals are flat (a normal seam, as in real assets).
    """
    x = np.linspace(0.0, length, rings)
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    X, P = np.meshgrid(x, phi, indexing="ij")
    R = radius(X)
    h = 1e-5
    slope = (radius(X + h) - radius(X - h)) / (2 * h)
    side = np.stack([X, R * np.cos(P), R * np.sin(P)], axis=-1).reshape(-1, 3)
    side_n = np.stack([-slope, np.cos(P), np.sin(P)], axis=-1).reshape(-1, 3)
    side_n /= np.linalg.norm(side_n, axis=1, keepdims=True)
    r = np.arange(rings - 1)[:, None]
    s = np.arange(segments)[None, :]
    a = r * segments + s
    b = r * segments + (s + 1) % segments
    c = a + segments
    d = b + segments
    # counter-clockwise seen from outside: (b - a) x (c - a) points away from the axis
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([b, d, c], -1).reshape(-1, 3)])

    pos = [side]
    nor = [side_n]
    fac = [faces]
    base = side.shape[0]
    for end, sign in ((0.0, -1.0), (length, 1.0)):
        r_end = float(radius(np.array(end)))
        ring = np.stack([np.full(segments, end), r_end * np.cos(phi), r_end * np.sin(phi)], -1)
        centre = np.array([[end, 0.0, 0.0]])
        verts = np.concatenate([centre, ring])
        normal = np.tile([sign, 0.0, 0.0], (segments + 1, 1))
        i = np.arange(segments)
        j = (i + 1) % segments
        if sign > 0:
            tri = np.stack([np.zeros(segments, int), 1 + i, 1 + j], -1)
        else:
            tri = np.stack([np.zeros(segments, int), 1 + j, 1 + i], -1)
        pos.append(verts)
        nor.append(normal)
        fac.append(tri + base)
        base += verts.shape[0]
    positions = np.concatenate(pos)
    return positions, np.concatenate(nor), np.concatenate(fac), positions[:, 0]


class _Blob:
    """Accumulates the BIN chunk and its bufferViews/accessors, 4-byte aligned."""

    def __init__(self, gltf: g.GLTF2):
        self.gltf = gltf
        self.data = bytearray()

    def add(self, array: np.ndarray, kind: str, component: int, target: int | None = None,
            normalized: bool = False, minmax: bool = False) -> int:
        raw = np.ascontiguousarray(array).tobytes()
        while len(self.data) % 4:
            self.data.append(0)
        view = g.BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(raw), target=target)
        self.data.extend(raw)
        self.gltf.bufferViews.append(view)
        acc = g.Accessor(bufferView=len(self.gltf.bufferViews) - 1, componentType=component,
                         count=int(array.shape[0]), type=kind, normalized=normalized or None)
        if minmax:
            acc.min = [float(v) for v in array.min(axis=0)]
            acc.max = [float(v) for v in array.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1


def build_asset(joint_names, joint_offsets, joint_axis, positions, normals, faces, joints, weights,
                animation_name, anim_joint, anim_axis, anim_angle_deg) -> bytes:
    """A one-skin, one-mesh glb: a chain of joints, each offset from its parent, plus a mesh node."""
    gltf = g.GLTF2(asset=g.Asset(version="2.0", generator="dwskin samples/make_samples.py"))
    blob = _Blob(gltf)
    n_joints = len(joint_names)
    for i, (name, off) in enumerate(zip(joint_names, joint_offsets)):
        gltf.nodes.append(g.Node(name=name, translation=[float(v) for v in off],
                                 children=[i + 1] if i + 1 < n_joints else []))
    mesh_node = n_joints
    gltf.nodes.append(g.Node(name="skin_mesh", mesh=0, skin=0))
    gltf.scenes.append(g.Scene(nodes=[0, mesh_node]))
    gltf.scene = 0

    rest = np.cumsum(np.asarray(joint_offsets, dtype=np.float64), axis=0)
    ibm = np.tile(np.eye(4, dtype=np.float32), (n_joints, 1, 1))
    ibm[:, :3, 3] = -rest
    # glTF matrices are column-major: transpose each before writing row-major bytes
    ibm_acc = blob.add(np.ascontiguousarray(ibm.transpose(0, 2, 1)).reshape(n_joints, 16), "MAT4", g.FLOAT)
    gltf.skins.append(g.Skin(name="skin", joints=list(range(n_joints)), inverseBindMatrices=ibm_acc,
                             skeleton=0))

    # the validator warns about a joint index carried with zero weight: park those on joint 0
    joints = np.where(weights > 0, joints, 0)
    attrs = g.Attributes(
        POSITION=blob.add(positions.astype(np.float32), "VEC3", g.FLOAT, g.ARRAY_BUFFER, minmax=True),
        NORMAL=blob.add(normals.astype(np.float32), "VEC3", g.FLOAT, g.ARRAY_BUFFER),
        JOINTS_0=blob.add(joints.astype(np.uint8), "VEC4", g.UNSIGNED_BYTE, g.ARRAY_BUFFER),
        WEIGHTS_0=blob.add(weights.astype(np.float32), "VEC4", g.FLOAT, g.ARRAY_BUFFER),
    )
    idx = blob.add(faces.astype(np.uint16).reshape(-1), "SCALAR", g.UNSIGNED_SHORT, g.ELEMENT_ARRAY_BUFFER)
    gltf.materials.append(g.Material(name="skin", doubleSided=False, pbrMetallicRoughness=g.PbrMetallicRoughness(
        baseColorFactor=[0.8, 0.62, 0.52, 1.0], metallicFactor=0.0, roughnessFactor=0.7)))
    gltf.meshes.append(g.Mesh(name="tube", primitives=[g.Primitive(attributes=attrs, indices=idx, material=0)]))

    # a short bend-and-back animation on one joint
    times = np.array([0.0, 1.0, 2.0], dtype=np.float32)
    half = np.radians([0.0, anim_angle_deg, 0.0]) / 2
    axis = np.asarray(anim_axis, dtype=np.float64)
    rot = np.concatenate([np.sin(half)[:, None] * axis, np.cos(half)[:, None]], axis=1).astype(np.float32)
    t_acc = blob.add(times[:, None], "SCALAR", g.FLOAT, minmax=True)
    r_acc = blob.add(rot, "VEC4", g.FLOAT)
    gltf.animations.append(g.Animation(
        name=animation_name,
        samplers=[g.AnimationSampler(input=t_acc, output=r_acc, interpolation="LINEAR")],
        channels=[g.AnimationChannel(sampler=0, target=g.AnimationChannelTarget(node=anim_joint, path="rotation"))],
    ))
    while len(blob.data) % 4:
        blob.data.append(0)
    gltf.buffers.append(g.Buffer(byteLength=len(blob.data)))
    gltf.set_binary_blob(bytes(blob.data))
    return b"".join(gltf.save_to_bytes())


def bump(x, centre, width):
    return np.exp(-0.5 * ((x - centre) / width) ** 2)


def arm_radius(x):
    """Upper arm 0.12 tapering to 0.09 at the wrist, a 12% bulge at the elbow (x = 1)."""
    return (0.12 - 0.015 * x) * (1.0 + 0.12 * bump(x, 1.0, 0.08))


def leg_radius(depth):
    """Thigh 0.09 tapering to 0.06 at the ankle, a 12% bulge at the knee (depth 0.5)."""
    return (0.09 - 0.03 * depth) * (1.0 + 0.12 * bump(depth, 0.5, 0.05))


def arm() -> bytes:
    positions, normals, faces, x = capped_tube(2.0, arm_radius, rings=81)
    w_fore = smoothstep(x, 0.8, 1.2)
    joints = np.tile([0, 1, 0, 0], (len(x), 1))
    weights = np.stack([1.0 - w_fore, w_fore, np.zeros_like(x), np.zeros_like(x)], -1)
    return build_asset(["UpperArm", "ForeArm", "Hand"], [(0, 0, 0), (1, 0, 0), (1, 0, 0)], (1, 0, 0),
                       positions, normals, faces, joints, weights, "wave", 1, (0, 0, 1), 60.0)


def leg() -> bytes:
    positions, normals, faces, x = capped_tube(1.0, leg_radius, rings=101)
    # the tube was built along +X; turn it to run from the hip (y = 1) down to y = 0
    to_leg = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # x -> -y, y -> x
    positions = positions @ to_leg.T + np.array([0.0, 1.0, 0.0])
    normals = normals @ to_leg.T
    depth = x  # distance below the hip
    w_shin = smoothstep(depth, 0.4, 0.6)
    w_foot = smoothstep(depth, 0.87, 0.97)
    joints = np.tile([0, 1, 2, 0], (len(x), 1))
    weights = np.stack([1.0 - w_shin, w_shin * (1.0 - w_foot), w_shin * w_foot, np.zeros_like(x)], -1)
    return build_asset(["Thigh", "Shin", "Foot"], [(0, 1, 0), (0, -0.5, 0), (0, -0.42, 0)], (0, -1, 0),
                       positions, normals, faces, joints, weights, "kick", 1, (1, 0, 0), -70.0)


def main(outdir: str | None = None) -> None:
    out = Path(outdir) if outdir else Path(__file__).resolve().parent
    out.mkdir(parents=True, exist_ok=True)
    for name, build in (("arm.glb", arm), ("leg.glb", leg)):
        data = build()
        (out / name).write_bytes(data)
        print(f"wrote {out / name} ({len(data):,} bytes)")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
