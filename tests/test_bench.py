"""Smoke test of ``python -m benchmarks --quick`` (``make bench``): the report's structure and its
PASS/FAIL logic, no timing assertions."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from benchmarks import bench
from benchmarks.skinning import bench_kernels
from dwskin.animation import frame_times
from dwskin.gltf import load_asset


def test_fps_for_gives_the_asked_frame_count():
    # SPEC §3: frames at start + k / fps for k = 0 … ⌊duration·fps⌋
    for frames in (6, 24, 60, 240, 600):
        fps = bench.fps_for(frames, 2.0)
        assert math.floor(2.0 * fps + 1e-9) + 1 == frames
        assert len(frame_times(0.0, 2.0, fps)) == frames


def test_tube_glb_is_the_sample_arm_with_uint32_indices(tmp_path):
    segments = 48
    path = bench.tube_glb(tmp_path / "tube.glb", 70_000, segments=segments)
    asset = load_asset(path)
    rings = round((70_000 - 2 * (segments + 1)) / segments)
    assert asset.vertex_count == rings * segments + 2 * (segments + 1)  # side rings + two cap fans
    prim = asset.primitives[0]
    assert prim.faces.max() == asset.vertex_count - 1 > 65_535  # indices past UNSIGNED_SHORT survive
    np.testing.assert_allclose(prim.weights.sum(axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(prim.positions[:, 0].min(), 0.0, atol=1e-6)
    np.testing.assert_allclose(prim.positions[:, 0].max(), 2.0, atol=1e-6)


def test_quick_bench_report(tmp_path, capsys, monkeypatch):
    # targets every finite positive ratio meets: toy sizes miss the real ones, but a section
    # that errs or a ratio that is not a finite number still fails the run (exit 1)
    monkeypatch.setattr(bench, "TARGETS", {key: (kind, 0.0 if kind == "min" else math.inf)
                                           for key, (kind, _) in bench.TARGETS.items()})
    out = tmp_path / "bench.json"
    code = bench.main(["--quick", "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    report = json.loads(out.read_text())
    assert report["errors"] == []
    assert report["mode"] == "quick"
    machine = report["machine"]
    for key in ("cpu", "cores", "ram_gib", "python", "numpy", "numba", "numba_enabled", "kernels_compiled"):
        assert key in machine
    assert set(report["results"]) == set(bench.SECTIONS)
    rows = report["rows"]
    # six kernels, bake against a save and a synced save, curvature, two memory cases, render,
    # weights with tuning; whole processes: the fixed cost, five methods against a save and a
    # synced save, the default outputs against the positions and against writing their files,
    # 1M against 100k per vertex-frame, --jobs 2 against --jobs 1; dwskin against three.js;
    # rig against weights
    assert len(rows) == 13 + 1 + 2 * len(bench.PROCESS_METHODS) + 2 + 1 + 1 + 1 + 1
    for row in rows:
        assert set(row) == {"measurement", "value", "reference", "ratio", "target", "result"}
        assert row["result"] in ("PASS", "FAIL")
        assert row["ratio"] is not None and math.isfinite(row["ratio"]) and row["ratio"] > 0, row
        assert row["measurement"] in printed
    assert all(r["result"] == "PASS" for r in rows)
    bake = report["results"]["bake"]
    assert bake["frames"] == report["sizes"]["bake_frames"]
    assert bake["positions_shape"] == [bake["frames"], bake["vertices"], 3]
    proc = report["results"]["process"]
    assert set(proc["methods"]) == set(bench.PROCESS_METHODS)
    assert proc["vertices"]["large"] > proc["vertices"]["tube"] > 0 and proc["batch"]["assets"] >= 2
    for med in proc["methods"].values():  # ratio = the bake's seconds / the floor process's
        assert med["ratio"] == med["bake"] / med["save"] and med["durable_ratio"] == med["bake"] / med["durable"]
    assert proc["batch"]["ratio"] == proc["batch"]["jobs1"] / proc["batch"]["jobs2"]
    outs = proc["outputs"]  # the floor process wrote as many files as the default bake, of the same sizes
    assert outs["files"] >= 3 and outs["bytes"] > 0 and outs["floor_ratio"] == outs["default"] / outs["floor"]
    assert outs["ratio"] == outs["default"] / outs["positions"]
    three = report["results"]["threejs"]  # both processes computed the animated character's LBS
    assert three["frames"] == report["sizes"]["threejs_frames"] and three["ratio"] == three["dwskin"] / three["threejs"]
    assert three["max_difference"] < 1e-5, three
    rig = report["results"]["rig"]  # the rigged character has helpers; the ratio is of the medians
    assert rig["helper_joints"] == 2 * 3 * rig["twist_joints"] and rig["ratio"] == rig["rig_s"] / rig["weights_s"]
    tune = report["results"]["tune"]
    assert tune["vertices"] >= report["sizes"]["tune_n"] * 0.9 and len(tune["twist_joints"]) == 4
    for case in report["results"]["memory"]["cases"].values():
        few, many = (case["runs"][str(f)] for f in report["sizes"]["mem_frames"])
        assert (few["frames"], many["frames"]) == tuple(report["sizes"]["mem_frames"])
        assert many["peak_kib"] >= many["import_kib"] > 0


def test_a_ratio_past_its_target_fails_its_row():
    # min targets pass from the bound up, max targets up to it, memory strictly below it
    skin = {"n": 1000, "frames": 2, "seconds": {k: 1.0 for k in [*bench.KERNEL_METHODS, "copy"]},
            "ratio": {k: 1.0 for k in bench.KERNEL_METHODS}}
    skin["ratio"]["lbs"] = bench.TARGETS["lbs"][1] - 1e-3  # just short of >= 0.4
    bake = {"vertices": 1000, "frames": 2, "bake_s": 1.0, "save_s": 1.0, "ratio": bench.TARGETS["bake"][1],
            "durable_save_s": 1.0, "durable_ratio": bench.TARGETS["bake"][1] + 1e-3}
    rows = {r["measurement"].split(",")[0] + r["reference"].split(" ")[0]: r["result"]
            for r in bench.table_rows({"skinning": skin, "bake": bake})}
    assert rows["skin lbs (lbs)copy"] == "FAIL" and rows["skin dw (lbs_chosen)copy"] == "PASS"
    assert rows["bake lbs positionsnp.save"] == "PASS"  # ratio == bound: <= passes
    assert rows["bake lbs positionssave+fsync"] == "FAIL"
    assert not bench._passes("memory", bench.TARGETS["memory"][1])  # memory: strictly below
    assert not bench._passes("bake", float("nan"))


def test_skinning_bench_reports_every_kernel():
    r = bench_kernels(n=3000, frames=16, repeats=1)
    assert set(r["ratio"]) == {"lbs", "lbs_chosen", "lbs_region_blend", "lbs_region_sets", "lbs_switched", "dqs",
                               "dw_twist"}
    for name, ratio in r["ratio"].items():  # ratio = copy_s / kernel_s, as documented
        assert ratio == r["seconds"]["copy"] / r["seconds"][name] > 0


def test_the_animated_character_is_valid_gltf_and_twists_its_forearms(tmp_path):
    # the three.js row's asset: a valid file whose animation 0 turns each twist joint about its
    # bone, 45° per key (read back with pygltflib, the quaternions checked against the formula)
    import pygltflib

    from benchmarks.threejs import animated_character_glb
    from tests.validator import assert_valid

    path = animated_character_glb(tmp_path / "char.glb", 3000)
    assert_valid(path)
    gltf = pygltflib.GLTF2.load_binary(str(path))
    blob = gltf.binary_blob()

    def floats(index, width):
        acc = gltf.accessors[index]
        view = gltf.bufferViews[acc.bufferView]
        return np.frombuffer(blob, "<f4", acc.count * width, view.byteOffset + (acc.byteOffset or 0)).reshape(-1, width)

    (anim,) = gltf.animations
    assert sorted(gltf.nodes[c.target.node].name for c in anim.channels) == ["LeftForeArm", "LeftLeg", "RightForeArm",
                                                                             "RightLeg"]
    for channel in anim.channels:
        sampler = anim.samplers[channel.sampler]
        times, quats = floats(sampler.input, 1)[:, 0], floats(sampler.output, 4)
        np.testing.assert_allclose(times, [0, 0.5, 1.0, 1.5, 2.0])
        axis = np.asarray(gltf.nodes[gltf.nodes[channel.target.node].children[0]].translation)
        axis = axis / np.linalg.norm(axis)
        half = np.radians([0, 45, 90, 135, 180]) / 2
        np.testing.assert_allclose(quats, np.c_[np.sin(half)[:, None] * axis, np.cos(half)], atol=1e-7)


def test_stage_times_add_up_to_the_process_and_see_the_loader(tmp_path):
    # benchmarks.stages: a fresh inspect of the arm: the main thread's stages (exclusive times,
    # "interpreter start and exit" and the rest included) sum to the process's wall time, the loader is
    # one of them, and no numba start-up appears (a small inspect runs no kernel)
    from benchmarks.stages import measure, table

    arm = str(Path(__file__).resolve().parents[1] / "samples" / "arm.glb")
    result = measure(["inspect", arm], repeats=1)
    assert math.isclose(sum(result["main"].values()), result["wall"], rel_tol=1e-9)
    assert result["main"]["load (read, weld)"] > 0 and not any(k.startswith("kernel start-up") for k in result["main"])
    assert all(s >= 0 for s in result["main"].values())
    assert "| load (read, weld) |" in table(result, min_share=0.0)
