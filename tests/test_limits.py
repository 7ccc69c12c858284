"""Big numbers in clips: refused before anything of the clip is made, in one line naming the
numbers and the option that raises the limit (issue 12, dwskin/limits.py, dwskin/estimate.py).

Truths: SPEC §3's sampling rule (frames = ⌊duration · fps⌋ + 1, so twist90's 2 s at 1e7 fps is
20,000,001 frames), the default limits of dwskin/limits.py, click's usage exit status 2.
"""

from __future__ import annotations

import json
import os
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dwskin.cli.main import cli
from dwskin.gltf import load_asset
from dwskin.clips import parse_clip
from dwskin.errors import LimitError
from dwskin.estimate import estimate_bake
from dwskin.limits import LIMIT_OPTIONS
from tests.gltf_builder import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, FLOAT, UNSIGNED_SHORT, GltfBuilder, two_joint_strip
from tests.cli_checks import one_line

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "samples" / "arm.glb"
VARIABLES = [variable for _, variable, _ in LIMIT_OPTIONS.values()]


@pytest.fixture(autouse=True)
def restore_limits(monkeypatch):
    """The group options write the limits' environment variables: put them back after each test."""
    for variable in VARIABLES:
        monkeypatch.setenv(variable, "")
    yield


def run(args):
    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")


def refused_quickly(args, tmp_path) -> str:
    """Run a bake that must be refused: one error line, no output, little memory, little time."""
    out = tmp_path / "out.bake"
    tracemalloc.start()
    start = time.perf_counter()
    try:
        result = run(["bake", ARM, *args, "--outputs", "positions", "-o", out])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    line = one_line(result)
    assert not out.exists() and not list(tmp_path.iterdir())
    assert peak < 200 * 2**20, f"{peak / 2**20:.0f} MiB traced before the refusal"  # numpy's arrays are traced
    assert time.perf_counter() - start < 20
    return line


# --------------------------------------------------------------------------- the clip options


@pytest.mark.parametrize("args, numbers, option", [
    (["--fps", "1e7"], "20,000,001 frames", "--max-frames"),
    (["--fps", "1e9"], "2,000,000,001 frames", "--max-frames"),
    (["--duration", "1e9"], "30,000,000,001 frames", "--max-frames"),
    (["--keys", "1e9"], "1,000,000,000 keyframes", "--max-keys"),
    (["--keys", str(2**63 - 1)], "9.22e+18 keyframes", "--max-keys"),
    (["--fps", "1e308", "--duration", "1e308"], "inf frames", "--max-frames"),
])
def test_huge_clips_are_refused_before_allocation(args, numbers, option, tmp_path):
    line = refused_quickly(["--clip", "twist90", *args], tmp_path)
    assert str(ARM) in line and numbers in line and option in line, line
    assert "over the limit of" in line


@pytest.mark.parametrize("option, value", [
    ("--fps", "nan"), ("--fps", "inf"), ("--fps", "0"), ("--fps", "-30"), ("--fps", "fast"),
    ("--duration", "nan"), ("--duration", "-inf"), ("--duration", "0"),
    ("--keys", "1"), ("--keys", "-5"), ("--keys", "2.5"), ("--keys", "inf"), ("--keys", "nan"),
])
def test_non_finite_or_non_positive_clip_numbers_are_usage_errors(option, value, tmp_path):
    result = run(["bake", ARM, "--clip", "twist90", option, value, "-o", tmp_path / "o.bake"])
    assert result.exit_code == 2, result.output
    assert f"Invalid value for '{option}'" in result.stderr
    assert not list(tmp_path.iterdir())


def test_keys_in_exponent_form_are_accepted(tmp_path):
    result = run(["bake", ARM, "--clip", "twist90", "--fps", "5", "--keys", "1e1", "--outputs", "positions",
                  "-o", tmp_path / "o.bake", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["parameters"]["keys"] == 10


# --------------------------------------------------------------------------- the group options


@pytest.mark.parametrize("option, value", [
    ("--max-memory", "lots"), ("--max-memory", "0"), ("--max-memory", "-1G"),
    ("--max-frames", "0"), ("--max-frames", "1.5"), ("--max-keys", "x"), ("--max-nodes", "-3"),
    ("--max-depth", "nan"),
])
def test_bad_limit_options_are_usage_errors(option, value):
    result = run([option, value, "inspect", ARM])
    assert result.exit_code == 2, result.output
    assert f"Invalid value for '{option}'" in result.stderr


def test_limit_options_set_the_environment_that_workers_inherit():
    result = run(["--max-memory", "1.5GiB", "--max-frames", "1e3", "--max-nodes", "20", "--max-keys", "500",
                  "--max-depth", "7", "inspect", "--quiet", ARM])
    assert result.exit_code == 0, result.output
    assert os.environ["DWSKIN_MAX_MEMORY"] == str(3 * 2**29)
    assert [os.environ[v] for v in VARIABLES[1:]] == ["1000", "20", "500", "7"]


def test_help_names_every_limit_and_its_default():
    text = run(["--help"]).stdout
    for option, variable, _ in LIMIT_OPTIONS.values():
        assert option in text and variable in text
    assert "100,000 frames" in text


def test_frame_limit_option_refuses_and_raising_it_allows(tmp_path):
    line = one_line(run(["--max-frames", "60", "bake", ARM, "--clip", "twist90", "--outputs", "positions",
                         "-o", tmp_path / "a.bake"]))
    assert "61 frames, over the limit of 60 frames" in line and "--max-frames" in line
    result = run(["--max-frames", "61", "bake", ARM, "--clip", "twist90", "--outputs", "positions",
                  "-o", tmp_path / "b.bake", "--quiet"])
    assert result.exit_code == 0, result.output


def test_memory_estimate_refuses_bake_and_compare(tmp_path):
    args = ["--clip", "twist90", "--fps", "10000"]
    line = one_line(run(["--max-memory", "100M", "bake", ARM, *args, "--method", "lbs,dw", "-o", tmp_path / "a"]))
    assert "20,001 frames needs" in line and "MiB, over the limit of 95.4 MiB" in line and "--max-memory" in line
    line = one_line(run(["--max-memory", "100M", "compare", ARM, *args, "-o", tmp_path / "a.png"]))
    assert "comparing clip twist90" in line and "--max-memory" in line
    assert not list(tmp_path.iterdir())


def test_memory_estimate_grows_with_frames_nodes_and_methods():
    asset = load_asset(ARM)
    small = estimate_bake(asset, "twist90", 30.0, ["lbs"], ["positions"])
    assert small.frames == 61 and small.keys == 5
    more_frames = estimate_bake(asset, "twist90", 3000.0, ["lbs"], ["positions"])
    more_methods = estimate_bake(asset, "twist90", 3000.0, ["lbs", "dw", "dqs"], ["frames", "positions"])
    assert small.memory < more_frames.memory < more_methods.memory
    # 6001 frames hold at least each node's global matrices (4 nodes × 128 bytes) per frame
    assert more_frames.memory > 6001 * 4 * 128
    # a chunk of at most 64 frames of float32 positions is counted whatever the clip's length
    assert small.memory > 61 * asset.vertex_count * 12


# --------------------------------------------------------------------------- keys of files


def strip_with_animation(tmp_path, keys_per_channel: int) -> Path:
    b, _ = two_joint_strip()
    t = np.linspace(0.0, 1.0, keys_per_channel)
    angle = np.linspace(0.0, np.pi / 2, keys_per_channel)
    quats = np.stack([np.zeros_like(angle), np.sin(angle / 2), np.zeros_like(angle), np.cos(angle / 2)], 1)
    b.add_animation([{"node": 1, "path": "rotation", "times": t, "values": quats},
                     {"node": 1, "path": "translation", "times": t, "values": np.tile([0.0, 1.0, 0.0], (len(t), 1))}],
                    name="spin")
    return b.save(tmp_path, "strip")


def test_asset_animation_keys_all_channels_against_the_limit(tmp_path):
    path = strip_with_animation(tmp_path, 600)  # 2 channels: 1,200 keyframes
    args = ["bake", path, "--clip", "spin", "--fps", "5", "--outputs", "positions", "--joint", "child"]
    line = one_line(run(["--max-keys", "1000", *args, "-o", tmp_path / "a.bake"]))
    # refused when the file is loaded (the loader counts each animation) or when the clip is sized
    assert "spin" in line and "needs 1,200 keyframes, over the limit of 1,000" in line and "--max-keys" in line
    result = run(["--max-keys", "1200", *args, "-o", tmp_path / "b.bake", "--quiet"])
    assert result.exit_code == 0, result.output


def test_json_clip_keys_against_the_limit(tmp_path):
    clip = tmp_path / "c.json"
    clip.write_text(json.dumps({"joints": {"ForeArm": [{"time": i / 100, "euler": [0, i % 90, 0],
                                                        "translation": [0, 1, 0]} for i in range(600)]}}))
    args = ["bake", ARM, "--clip", clip, "--fps", "5", "--outputs", "positions"]
    line = one_line(run(["--max-keys", "1000", *args, "-o", tmp_path / "a.bake"]))
    assert str(ARM) in line and f"clip {clip} needs 1,200 keyframes" in line and "--max-keys" in line
    from dwskin import clips

    assert not clips._READ_AHEAD  # the document read to size it is not kept once the clip is refused
    # the file's 600 keys are under the limit, its 1,200 keyframes (two paths each) are not
    asset = load_asset(ARM)
    os.environ["DWSKIN_MAX_KEYS"] = "1000"
    with pytest.raises(LimitError, match="1,200 keyframes, over the limit of 1,000"):
        parse_clip(json.loads(clip.read_text()), asset, path=str(clip))


def test_json_clip_of_many_keys_parses_in_bulk():
    """10^5 keys took ~30 s key by key (numpy calls per key); a few hundred ms in bulk."""
    asset = load_asset(ARM)
    n = 100_000
    doc = {"joints": {"ForeArm": [{"time": i * 1e-4, "euler": [0, i % 360, 0]} for i in range(n)],
                      "Hand": [{"time": i * 1e-4, "rotation": [0, 0, 0, 2], "scale": [1, 1, 1]} for i in range(n)]}}
    start = time.perf_counter()
    clip = parse_clip(doc, asset, path="big.json")
    assert time.perf_counter() - start < 8
    fore, hand_r, hand_s = clip.channels
    assert fore.values.shape == (n, 4) and hand_r.values.shape == (n, 4) and hand_s.values.shape == (n, 3)
    np.testing.assert_allclose(hand_r.values[-1], [0, 0, 0, 1])
    np.testing.assert_allclose(np.linalg.norm(fore.values, axis=1), 1.0)


# --------------------------------------------------------------------------- big rigs


def many_joints(folder: Path, chains: int, chain_length: int, fan: int, name: str = "rig",
                mesh_at: int = 0) -> Path:
    """A skin of ``1 + chains · chain_length + fan`` joints: a root, ``chains`` chains of
    ``chain_length`` joints 0.01 apart along +Y (children of the root, 0.1 apart in X), and a fan
    of ``fan`` leaf joints on the root; a 21-row strip skinned rigidly to 21 consecutive joints of
    the first chain from its joint ``mesh_at``. The skin lists every joint, with exact inverse
    binds, so the rest pose skins to the strip as stored."""
    b = GltfBuilder()
    nodes: list[dict] = [{"name": "root", "children": []}]
    world = [(0.0, 0.0, 0.0)]
    for c in range(chains):
        nodes[0]["children"].append(len(nodes))
        for k in range(chain_length):
            node = {"name": f"chain{c}_{k}", "translation": [0.0, 0.01, 0.0] if k else [0.1 * c, 0.0, 0.0]}
            if k < chain_length - 1:
                node["children"] = [len(nodes) + 1]
            nodes.append(node)
            world.append((0.1 * c, 0.01 * k, 0.0))
    for f in range(fan):
        nodes[0]["children"].append(len(nodes))
        nodes.append({"name": f"fan{f}", "translation": [0.0, 0.0, 0.001 * f]})
        world.append((0.0, 0.0, 0.001 * f))
    rows = 21
    y = np.repeat((mesh_at + np.arange(rows)) * 0.01, 2)
    positions = np.stack([np.tile([-0.02, 0.02], rows), y, np.zeros_like(y)], 1)
    joints = np.zeros((2 * rows, 4), np.int64)
    joints[:, 0] = 1 + np.minimum(mesh_at + np.arange(2 * rows) // 2, chain_length - 1)
    weights = np.zeros((2 * rows, 4))
    weights[:, 0] = 1.0
    q = np.arange(rows - 1) * 2
    indices = np.stack([q, q + 1, q + 2, q + 2, q + 1, q + 3], 1).reshape(-1)
    attributes = {"POSITION": b.add_accessor(positions, FLOAT, min_max=True, target=ARRAY_BUFFER),
                  "JOINTS_0": b.add_accessor(joints, UNSIGNED_SHORT, target=ARRAY_BUFFER),
                  "WEIGHTS_0": b.add_accessor(weights, FLOAT, target=ARRAY_BUFFER)}
    b.add("meshes", {"primitives": [{"attributes": attributes, "indices": b.add_accessor(
        indices, UNSIGNED_SHORT, target=ELEMENT_ARRAY_BUFFER)}]})
    inverse_bind = np.tile(np.eye(4), (len(nodes), 1, 1))
    inverse_bind[:, :3, 3] = -np.asarray(world)
    for node in nodes:
        b.add("nodes", node)
    mesh_node = b.add("nodes", {"name": "mesh", "mesh": 0, "skin": 0})
    b.add("skins", {"joints": list(range(len(nodes))), "inverseBindMatrices": b.add_accessor(inverse_bind, FLOAT)})
    b.gltf["scenes"] = [{"nodes": [0, mesh_node]}]
    b.gltf["scene"] = 0
    return b.save(folder, name)


@pytest.fixture(scope="module")
def wide_rig(tmp_path_factory):
    """9,999 joints and the mesh node: the node limit's 10^4 (4 chains of 1,000, a fan of 5,998)."""
    return many_joints(tmp_path_factory.mktemp("wide"), chains=4, chain_length=1000, fan=5998)


def timed(args) -> tuple[float, object]:
    start = time.perf_counter()
    result = run(args)
    return time.perf_counter() - start, result


def test_ten_thousand_joints_inspect_and_bake_in_seconds(wide_rig, tmp_path):
    """Before: inspect crashed (RecursionError on the 1000-deep chains) after 15 s and a 2-frame
    bake took 59 s (a sweep over every node per tree level, every twist joint's subtree from a
    table of all joints); now both are mostly the loader's reading of 10^4 nodes."""
    seconds, result = timed(["inspect", wide_rig])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert sum("[" in line and "]" in line for line in lines) >= 9999
    assert max(map(len, lines)) < 400  # the 1000-deep chains are not indented 1000 times
    assert "limb chain chain0_0 > chain0_1 > chain0_2 > … > chain0_999 (1000 joints)" in result.stdout
    assert seconds < 20, f"inspect took {seconds:.1f} s"
    seconds, result = timed(["bake", wide_rig, "--clip", "twist90", "--fps", "0.5", "--method", "lbs,dw",
                             "--outputs", "positions", "-o", tmp_path / "rig.bake", "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["frames"] == 2 and len(summary["twist_joints"]) == 4
    positions = np.load(tmp_path / "rig.bake" / "lbs" / "positions.npy")
    assert positions.shape == (2, 42, 3) and np.isfinite(positions).all()
    assert seconds < 30, f"bake took {seconds:.1f} s"


@pytest.fixture(scope="module")
def deep_chain(tmp_path_factory):
    """One chain 2,000 joints deep, the strip on its joints 1,490–1,510."""
    return many_joints(tmp_path_factory.mktemp("deep"), chains=1, chain_length=2000, fan=0, name="deep",
                       mesh_at=1490)


def test_a_2000_deep_chain_through_inspect(deep_chain):
    result = run(["inspect", deep_chain])
    assert result.exit_code == 0, result.output
    assert "(depth 2001) chain0_1999 [2000]" in result.stdout and "RecursionError" not in result.output
    result = run(["inspect", "--json", deep_chain])
    assert result.exit_code == 0, result.output
    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(20000)  # json.loads recurses once per level; the test reads it back
    try:
        tree = json.loads(result.stdout)["joint_tree"]
    finally:
        sys.setrecursionlimit(limit)
    depth, entry = 1, tree[0]
    while entry["children"]:
        depth, entry = depth + 1, entry["children"][0]
    assert depth == 2001 and entry["name"] == "chain0_1999"


def test_a_2000_deep_chain_through_weights_and_bake(deep_chain, tmp_path):
    result = run(["weights", deep_chain, "--joint", "chain0_1500", "-o", tmp_path / "deep.dw.glb", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["twist_joints"][0]["name"] == "chain0_1500"
    result = run(["bake", deep_chain, "--joint", "chain0_1500", "--clip", "twist90", "--fps", "1",
                  "--method", "lbs,dw,dw-twist,dqs", "--outputs", "positions", "-o", tmp_path / "deep.bake", "--json"])
    assert result.exit_code == 0, result.output
    positions = np.load(tmp_path / "deep.bake" / "dw-twist" / "positions.npy")
    assert positions.shape == (3, 42, 3) and np.isfinite(positions).all()
    # frame 0 is the rest pose: the strip as stored (float32 keys and matrices)
    rest = np.stack([np.tile([-0.02, 0.02], 21), np.repeat((1490 + np.arange(21)) * 0.01, 2), np.zeros(42)], 1)
    np.testing.assert_allclose(positions[0], rest, atol=1e-5)


def test_levels_and_order_of_random_forests():
    """node_levels / topological_order against depths counted by walking up each node."""
    from dwskin.poses import node_levels, topological_order

    rng = np.random.default_rng(12)
    for _ in range(200):
        n = int(rng.integers(1, 60))
        parents = np.array([-1 if i == 0 or rng.random() < 0.1 else int(rng.integers(0, i)) for i in range(n)])
        perm = rng.permutation(n)
        inv = np.argsort(perm)
        parents = np.array([-1 if parents[perm[i]] < 0 else inv[parents[perm[i]]] for i in range(n)])
        depth = np.zeros(n, np.int64)
        for i in range(n):
            j = i
            while parents[j] >= 0:
                depth[i], j = depth[i] + 1, parents[j]
        levels = node_levels(parents)
        assert [sorted(level.tolist()) for level in levels] == [np.flatnonzero(depth == d).tolist()
                                                                for d in range(depth.max() + 1)]
        np.testing.assert_array_equal(topological_order(parents), np.argsort(depth, kind="stable"))


def test_a_cycle_is_named():
    from dwskin.errors import InputError
    from dwskin.poses import topological_order

    with pytest.raises(InputError, match="cycle through node 1"):
        topological_order(np.array([-1, 2, 1, 0]))


def test_hundreds_of_twist_joints_cost_linear_time(tmp_path):
    """300 limb chains of 3 joints under one root: 300 twist joints. Before, the bake compared every
    pair of twist joints through a subtree walk over all joints (300² walks) and built a table of
    every joint for each twist joint's subtree; now each costs one walk of its own subtree."""
    path = many_joints(tmp_path, chains=300, chain_length=3, fan=0, name="limbs")
    seconds, result = timed(["bake", path, "--clip", "twist90", "--fps", "0.5", "--method", "lbs,dw",
                             "--outputs", "positions", "-o", tmp_path / "limbs.bake", "--json"])
    assert result.exit_code == 0, result.output
    assert len(json.loads(result.stdout)["twist_joints"]) == 300
    assert seconds < 25, f"bake took {seconds:.1f} s"


def test_a_fifo_named_as_a_clip_is_refused_not_waited_on(tmp_path):
    """The clip's size is checked from the file before the bake: that read must not block on a FIFO."""
    import subprocess

    fifo = tmp_path / "clip.json"
    os.mkfifo(fifo)
    proc = subprocess.run([sys.executable, "-m", "dwskin", "bake", str(ARM), "--clip", str(fifo), "--outputs",
                           "positions", "-o", str(tmp_path / "o.bake")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and str(fifo) in lines[0] and "cannot read clip file" in lines[0], proc.stderr


def test_memory_estimate_bounds_what_a_bake_allocates(tmp_path):
    """numpy's allocations are traced: the bake's peak stays under its estimate, and the estimate
    is not so loose that it refuses what would fit (within 3×). A first bake runs untraced, so
    the trace holds the bake's arrays and not the first import of its modules."""
    from dwskin.bake import bake

    bake(ARM, "twist90", ["lbs"], 5.0, tmp_path / "warm.bake", ["positions"])
    for fps, methods in ((30.0, ["lbs", "dw", "dw-twist", "dqs"]), (500.0, ["lbs", "dw"])):
        est = estimate_bake(load_asset(ARM), "twist90", fps, methods, ["positions"])
        tracemalloc.start()
        try:
            bake(ARM, "twist90", methods, fps, tmp_path / f"{fps:g}.bake", ["positions"])
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert peak <= est.memory <= 3 * peak, (fps, methods, peak / 2**20, est.memory / 2**20)
