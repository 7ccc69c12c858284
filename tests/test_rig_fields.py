"""The asset's weld and the rig's derived forms are plain fields, made once by the stage that
owns them (the loader, the rig build), and equal to what they are derived from."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np

from dwskin.asset import SkinnedPrimitive
from dwskin.gltf import load_asset
from dwskin.rig import PrimitiveRig, build_rig

ARM = Path(__file__).resolve().parents[1] / "samples" / "arm.glb"


def _lazy_members(cls) -> list[str]:
    """Names of ``cls``'s members cached on first access (``functools.cached_property``)."""
    return [name for name, member in vars(cls).items() if isinstance(member, functools.cached_property)]


def test_no_data_class_computes_on_first_use():
    assert _lazy_members(SkinnedPrimitive) == [] and _lazy_members(PrimitiveRig) == []
    rig_fields = {f.name for f in dataclasses.fields(PrimitiveRig)}
    assert {"weld_inverse", "welded_faces", "region_sets", "tau", "kernel_positions", "kernel_normals",
            "kernel_influences", "kernel_rot_influences"} <= rig_fields
    assert {"weld_inverse", "welded_faces"} <= {f.name for f in dataclasses.fields(SkinnedPrimitive)}


def test_the_loader_welds_the_arm_s_seam():
    prim = load_asset(ARM).primitives[0]
    inv = prim.weld_inverse
    assert inv.shape == (prim.vertex_count,) and inv.dtype == np.int64
    # copies merged are at one position, and the caps' rims (copies of the end rings) merge
    np.testing.assert_array_equal(prim.positions, prim.positions[np.unique(inv, return_index=True)[1]][inv])
    assert inv.max() + 1 < prim.vertex_count
    np.testing.assert_array_equal(prim.welded_faces, inv[prim.faces])


def test_the_rig_build_makes_tau_and_the_kernel_forms():
    asset = load_asset(ARM)  # UpperArm > ForeArm (the twist joint) > Hand, skin joints 0, 1, 2
    pr = build_rig(asset).primitives[0]
    prim = pr.prim
    # τ: the rotation weight on ForeArm and Hand (skin indices 1 and 2), summed by hand
    dense = np.zeros((prim.vertex_count, 3))
    np.add.at(dense, (np.arange(prim.vertex_count)[:, None].repeat(pr.rot_joints.shape[1], 1), pr.rot_joints),
              pr.rot_weights)
    np.testing.assert_allclose(pr.tau[:, 0], dense[:, 1] + dense[:, 2], atol=1e-12)
    # the kernels' forms: float32 rest points, int32 / float32 influences padded to 4s
    np.testing.assert_array_equal(pr.kernel_positions, prim.positions.astype(np.float32))
    np.testing.assert_array_equal(pr.kernel_normals, prim.normals.astype(np.float32))
    for (j, w), (j0, w0) in ((pr.kernel_influences, (prim.joints, prim.weights)),
                             (pr.kernel_rot_influences, (pr.rot_joints, pr.rot_weights))):
        assert j.dtype == np.int32 and w.dtype == np.float32 and j.shape[1] % 4 == 0
        np.testing.assert_array_equal(j[:, :j0.shape[1]][w0 > 0], j0[w0 > 0])
        np.testing.assert_allclose(w[:, :w0.shape[1]], w0, rtol=1e-7)
    # the one region: every vertex of it in set 0, the others in none
    which, sets = pr.region_sets
    np.testing.assert_array_equal(which, np.where(pr.regions[:, 0], 0, -1))
    np.testing.assert_array_equal(sets, [[True]])
    # without rotation weights both weight sets are the file's: converted once, one tuple
    plain = build_rig(asset, rotation=False).primitives[0]
    assert plain.kernel_rot_influences is plain.kernel_influences
    assert plain.weld_inverse is plain.prim.weld_inverse
