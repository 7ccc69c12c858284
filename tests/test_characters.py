"""Whole characters as users bring them, through the commands with default options (issue 13).

Each character (tests/characters.py) is a humanoid of tube limbs dressed as an exporter writes
it. What is known by construction: its elbows and knees (the only twist joints), every mesh
and its vertex count, the bind pose. What the commands must give with no option: those twist
joints and no others, every mesh in every output, `dw` never worse than the input's own `lbs`,
`dw-twist` keeping the limb round, and no pop where `lbs` has none.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from dwskin.cli.main import cli

from tests.characters import humanoid, wiggle_keys

CHARACTERS = {
    # Mixamo in centimetres under an Armature scaled 0.01, facing −Z
    "mixamo-cm-back": dict(style="mixamo", centimetres=True, facing=-1),
    # bound in a T-pose, resting in an A-pose (rest ≠ bind), two influences per vertex
    "vrm-apose-2inf": dict(style="vrm", a_pose=True, influences=2),
    "rigify": dict(style="rigify"),
    # plain meshes on joint nodes beside two skins, a spine chain Root > Hips > Abdomen > Torso
    "robot": dict(style="robot"),
    # forearm and shin vertices rigid on their joint: lbs cannot collapse, so new weights can only lose
    "mixamo-rigid": dict(style="mixamo", rigid_limbs=True),
}


def run(args):
    result = CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")
    assert result.exit_code == 0, (args, result.output, result.exception)
    return result


@pytest.fixture(scope="module", params=list(CHARACTERS))
def character(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp(request.param)
    idle = {"idle": {"forearm.L": wiggle_keys(0.05), "forearm.R": wiggle_keys(0.02)}}
    c = humanoid(folder, request.param, animations=idle, **CHARACTERS[request.param])
    weighted = folder / "weighted.glb"
    run(["weights", c.path, "-o", weighted])
    manifest = folder / "twist.bake" / "manifest.json"
    run(["bake", weighted, "--clip", "twist180", "--fps", "10", "--method", "lbs,dw,dw-blend,dw-twist",
         "-o", manifest.parent, "--outputs", "positions"])
    return request.param, c, weighted, json.loads(manifest.read_text())


def test_the_elbows_and_knees_are_the_twist_joints(character):
    _, c, _, manifest = character
    assert sorted(t["name"] for t in manifest["twist_joints"]) == sorted(c.twist_joints)


def test_every_mesh_is_in_the_bake(character):
    _, c, _, manifest = character
    rows = manifest["primitives"]
    assert [(r["node"], r["skinned"]) for r in rows] == c.meshes
    positions = np.load(manifest_folder(manifest) / "lbs" / "positions.npy", mmap_mode="r")
    assert positions.shape[1] == sum(r["vertex_count"] for r in rows)


def manifest_folder(manifest):
    from pathlib import Path

    return Path(manifest["outdir"])


def test_dw_is_never_worse_than_the_input_by_default(character):
    name, _, _, manifest = character
    collapse = {m: manifest["metrics"][m]["collapse"] for m in ("lbs", "dw", "dw-twist")}
    for joint, lbs in collapse["lbs"].items():
        assert collapse["dw"][joint]["min"] >= lbs["min"] - 1e-3, (name, joint, collapse["dw"][joint], lbs)
        assert collapse["dw-twist"][joint]["min"] >= 0.9, (name, joint, collapse["dw-twist"][joint])


def test_dw_blend_does_not_pop_on_an_idle(character, tmp_path):
    name, c, weighted, _ = character
    out = tmp_path / "idle.bake"
    run(["bake", weighted, "--clip", "idle", "--method", "lbs,dw-blend", "-o", out, "--outputs", "positions"])
    manifest = json.loads((out / "manifest.json").read_text())
    pops = {m: manifest["metrics"][m]["pop"]["max"] for m in ("lbs", "dw-blend")}
    assert pops["dw-blend"] <= pops["lbs"] * 1.05 + 1e-6, (name, pops)
