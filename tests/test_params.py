"""dwskin.params: one place for each default and choice, numpy-free; bad option values are usage errors.

Truths: SPEC §3 (exit status 2 for usage, one clear line, no traceback), the method registry
(:data:`dwskin.methods.NAMES`), and identity: a stage's default *is* the object in
:mod:`dwskin.params` (a float or tuple literal copied into another module would be a different
object), so a default cannot drift between the CLI, the stages and the manifest.
"""

from __future__ import annotations

import inspect
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dwskin import params
from dwskin.cli.main import cli
from dwskin.errors import OptionError
from dwskin.methods import NAMES

ROOT = Path(__file__).resolve().parents[1]


def run(args: list) -> object:
    return CliRunner().invoke(cli, [str(a) for a in args], prog_name="dwskin")


# --------------------------------------------------------------------------- instant --help


def test_help_and_params_import_no_numpy():
    """``dwskin --help`` lists every command (importing each command's module), and each
    command's --help builds its options: none of it may load numpy or scipy."""
    code = """
import sys
import dwskin.params
from click.testing import CliRunner
from dwskin.cli.main import cli
for args in ([], ["inspect"], ["weights"], ["bake"], ["compare"]):
    result = CliRunner().invoke(cli, args + ["--help"], prog_name="dwskin")
    assert result.exit_code == 0, result.output
heavy = sorted(m for m in ("numpy", "scipy", "numba") if m in sys.modules)
assert not heavy, heavy
print("clean")
"""
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "clean", out.stderr


# --------------------------------------------------------------------------- bad values: exit 2, one line


MISSING = "no-such-input.glb"  # checked before any input is read: a missing file would be exit 1

BAD_VALUES = [
    (["bake", MISSING, "--clip", "twist90", "--method", "foo"], "--method",
     f"unknown method foo (methods: {', '.join(NAMES)})"),
    (["bake", MISSING, "--clip", "twist90", "--method", ","], "--method", "unknown method (none)"),
    (["weights", MISSING, "--reach", "-1"], "--reach", "-1.0: must be a positive number"),
    (["bake", MISSING, "--clip", "twist90", "--reach", "nan"], "--reach", "nan: must be a positive number"),
    (["bake", MISSING, "--clip", "twist90", "--fps", "-1"], "--fps", "-1.0: must be a positive number"),
    (["bake", MISSING, "--clip", "twist90", "--duration", "inf"], "--duration", "inf: must be a positive number"),
    (["bake", MISSING, "--clip", "twist90", "--strength", "2"], "--strength", "2.0: must be between 0 and 1"),
    (["bake", MISSING, "--clip", "twist90", "--smooth", "-1"], "--smooth", "-1: must be a whole number >= 0"),
    (["weights", MISSING, "--curvature-percentile", "200"], "--curvature-percentile", "must be between 0 and 100"),
    (["compare", MISSING, "--clip", "twist90", "--curvature-threshold", "inf"], "--curvature-threshold",
     "must be a finite number"),
    (["weights", MISSING, "--falloff", "cubic"], "--falloff", "'cubic' is not one of 'smoothstep', 'linear'"),
    (["bake", MISSING, "--clip", "twist90", "--keys", "0"], "--keys", "0: must be a whole number of at least 2"),
    (["bake", MISSING, "--clip", "twist90", "--keys", "2.5"], "--keys", "must be a whole number of at least 2"),
    (["compare", MISSING, "--clip", "twist90", "--frames", "f1,zz"], "--frames",
     "zz: not a frame (use indices, first, last or angles like 150deg)"),
    (["compare", MISSING, "--clip", "twist90", "--size", "0"], "--size", "0 is not in the range 64<=x<=2048"),
    (["compare", MISSING, "--clip", "twist90", "--view", "x"], "--view",
     "'x' is not one of 'front', 'side', 'top', 'three-quarter'"),
    (["compare", MISSING, "--clip", "twist90", "--heatmap", "x"], "--heatmap", "'x' is not one of"),
    (["compare", MISSING, "--clip", "twist90", "--methods", "lbs,nope"], "--methods", "unknown method nope"),
    (["bake", MISSING, "--clip", "twist90", "--outputs", "frames,foo"], "--outputs",
     "unknown output foo (outputs: frames, baked, positions)"),
]


@pytest.mark.parametrize("args, option, says", BAD_VALUES, ids=[f"{a[0]} {a[-2]} {a[-1]}" for a, _, _ in BAD_VALUES])
def test_bad_option_value_is_a_usage_error_in_one_line(args, option, says, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = run(args)
    assert result.exit_code == 2, (result.exit_code, result.output)
    assert result.stdout == "" and "Traceback" not in result.output
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    command = f"dwskin {args[0]}"
    assert lines[0].startswith(f"{command}: error: Invalid value for '{option}': "), lines[0]
    assert says in lines[0], lines[0]
    assert lines[0].endswith(f"(see '{command} --help')"), lines[0]
    assert list(tmp_path.iterdir()) == []  # nothing written, the default output included


def test_unwritable_ext_is_a_usage_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = run(["compare", MISSING, "--clip", "twist90", "--ext", "xyz"])
    assert result.exit_code == 2, result.output
    [line] = result.stderr.splitlines()
    assert line.startswith("dwskin compare: error: Invalid value for '--ext': xyz: cannot write '.xyz' images")
    assert ".png" in line


@pytest.mark.parametrize("args, start", [
    (["frobnicate"], "dwskin: error: No such command 'frobnicate'"),
    (["bake", MISSING], "dwskin bake: error: Missing option '--clip'"),
    (["weights"], "dwskin weights: error: Missing argument 'INPUT...'"),
    (["weights", MISSING, "--nosuch"], "dwskin weights: error: No such option '--nosuch'"),
    (["--max-frames", "0", "inspect", MISSING], "dwskin: error: Invalid value for '--max-frames'"),
])
def test_every_usage_error_is_one_line(args, start):
    result = run(args)
    assert result.exit_code == 2, result.output
    [line] = result.stderr.splitlines()
    assert line.startswith(start), line


def test_a_group_without_a_command_still_shows_its_help():
    result = run([])
    assert result.exit_code == 2 and "Commands:" in result.output


def test_good_values_pass_through_their_checks(tmp_path):
    """Accepted forms reach the library unchanged: 1e1 keys, methods in registry order."""
    from dwskin.cli.bake_cmd import bake_command

    ctx = bake_command.make_context("bake", ["x.glb", "--clip", "twist90", "--keys", "1e1", "--method", "dqs,lbs",
                                             "--outputs", "positions,frames", "--fps", "12.5", "--reach", "0.25"])
    assert ctx.params["keys"] == 10 and ctx.params["methods"] == ["lbs", "dqs"]
    assert ctx.params["outputs"] == ["frames", "positions"] and ctx.params["fps"] == 12.5
    assert ctx.params["reach"] == 0.25 and ctx.params["smooth"] == 3


# --------------------------------------------------------------------------- the checks themselves


def test_keys_check():
    assert params.check_keys("1e1") == 10 and params.check_keys(7) == 7 and params.check_keys(5.0) == 5
    assert params.check_keys(np.int64(3)) == 3
    assert params.check_keys(str(2**63 - 1)) == 2**63 - 1  # exact: the keyframe limit says how many
    for bad in ("2.5", "inf", "nan", "1", "-5", "x", 1, True, None):
        with pytest.raises(OptionError, match="--keys"):
            params.check_keys(bad)


@pytest.mark.parametrize("check, good, bad", [
    (params.check_reach, [1e-9, 0.5, np.float32(2.0)], [0, -1.0, float("nan"), float("inf"), "0.5", None, True]),
    (params.check_strength, [0, 0.8, 1.0], [-0.1, 1.5, float("nan"), "0.8"]),
    (params.check_percentile, [0, 50.0, 100], [-1, 101, float("nan")]),
    (params.check_threshold, [None, 0.0, -3.0], [float("nan"), float("inf"), "1"]),
    (params.check_smooth, [0, 3, 4.0], [-1, 1.5, float("nan"), float("inf"), "3"]),
    (params.check_falloff, list(params.FALLOFFS), ["cubic", None]),
])
def test_weight_checks(check, good, bad):
    """A real number (numpy's too) in range; a string never passes (a hand-edited record's
    ``"0.5"`` falls back to the defaults in :func:`dwskin.rig.params_from_file`)."""
    for value in good:
        assert check(value) is value
    for value in bad:
        with pytest.raises(OptionError):
            check(value)


def test_positive_check_names_the_option():
    assert params.check_positive(30, "--fps") == 30.0
    for bad in (0, -1, float("nan"), float("inf"), "30", None):
        with pytest.raises(OptionError, match="^--duration "):
            params.check_positive(bad, "--duration")


def test_frame_items():
    assert params.frame_items(" First, f12 ,150DEG,90°,-30,2.5,last") == [
        ("first", "first", None), ("f12", "index", 12), ("150deg", "angle", 150.0), ("90°", "angle", 90.0),
        ("-30", "number", -30.0), ("2.5", "number", 2.5), ("last", "last", None)]
    assert params.frame_items(None) == [] and params.frame_items(" , ") == []
    for bad in ("f", "f-1", "12x", "deg", "1e3"):
        with pytest.raises(OptionError, match="not a frame"):
            params.frame_items(bad)


def test_choices_parse_into_their_order():
    assert params.parse_outputs("positions, frames") == ["frames", "positions"]
    assert params.parse_outputs(["baked"]) == ["baked"]
    with pytest.raises(OptionError, match=r"unknown output \(none\)"):
        params.parse_outputs("")


def test_library_callers_get_the_same_checks_as_option_errors():
    """In-process callers (WeightParams, clips) raise OptionError in the words the CLI shows."""
    from dwskin.weights import WeightParams

    with pytest.raises(OptionError, match=r"^--reach -1: must be a positive number$"):
        WeightParams(reach=-1).validate()
    with pytest.raises(OptionError, match=r"^--smooth nan"):
        WeightParams(smooth=float("nan")).validate()  # was a ValueError from int(nan)
    with pytest.raises(OptionError, match="falloff 'cubic'"):
        WeightParams(falloff="cubic").validate()


# --------------------------------------------------------------------------- one place for each default


def _default(function, name):
    return inspect.signature(function).parameters[name].default


def test_stage_defaults_are_the_objects_in_params():
    from dwskin import bake, clips, compare, estimate, motion, plan, render, tune, weights

    assert asdict(weights.DEFAULTS) == params.WEIGHT_DEFAULTS
    assert list(asdict(weights.DEFAULTS)) == list(params.WEIGHT_DEFAULTS)  # the CLI's dict, in field order
    for name, value in params.WEIGHT_DEFAULTS.items():
        assert weights.WeightParams.__dataclass_fields__[name].default is value
    assert clips.CLIPS is params.CLIPS and clips.CLIP_NAMES is params.CLIP_NAMES
    for f in (clips.procedural_clip, clips.resolve_clip, clips.clip_extent, bake.bake, compare.compare,
              plan.plan_clip, estimate.estimate_bake, estimate.estimate_compare):
        assert _default(f, "duration") is params.CLIP_DEFAULTS["duration"], f
        assert _default(f, "keys") is params.CLIP_DEFAULTS["keys"], f
    for f in (bake.bake, bake.bake_positions, compare.compare, plan.plan_clip):
        assert _default(f, "fps") is params.DEFAULT_FPS, f
    assert _default(bake.bake, "methods") is params.BAKE_METHODS
    assert _default(bake.bake, "outputs") is params.OUTPUTS
    assert _default(compare.compare, "methods") is params.COMPARE_METHODS
    assert _default(compare.compare, "size") is params.SIZE
    assert _default(estimate.estimate_compare, "size") is params.SIZE
    assert _default(compare.compare, "view") == params.VIEWS[0] and render.VIEWS is params.VIEWS
    assert _default(motion.classify_motion, "bend_tol_deg") is params.BEND_TOLERANCE_DEG
    assert _default(motion.classify_motion, "twist_tol_deg") is params.TWIST_TOLERANCE_DEG
    assert tune.GRID is params.TUNE_GRID and tune.SWEEP_DEG is params.TUNE_SWEEP_DEG
    assert set(params.TUNE_GRID) <= set(params.WEIGHT_DEFAULTS)
    for name, values in params.TUNE_GRID.items():  # "the defaults are one of them"
        assert params.WEIGHT_DEFAULTS[name] in values


def _options(command_name: str) -> dict:
    from dwskin.cli.main import LazyGroup

    command = LazyGroup.get_command(cli, None, command_name)
    return {p.name: p for p in command.params}


def test_cli_defaults_and_choices_are_params():
    bake, compare, weights = _options("bake"), _options("compare"), _options("weights")
    for opts in (bake, compare):
        assert opts["fps"].default is params.DEFAULT_FPS
        assert opts["duration"].default is params.CLIP_DEFAULTS["duration"]
        assert opts["keys"].default == params.CLIP_DEFAULTS["keys"]
    for opts in (bake, compare, weights):
        for name, value in params.WEIGHT_DEFAULTS.items():
            assert opts[name].default is value, name
        assert tuple(opts["falloff"].type.choices) == params.FALLOFFS
    assert bake["methods"].default == ",".join(params.BAKE_METHODS)
    assert compare["methods"].default == ",".join(params.COMPARE_METHODS)
    assert bake["outputs"].default == ",".join(params.OUTPUTS)
    assert tuple(compare["view"].type.choices) == params.VIEWS and compare["view"].default == params.VIEWS[0]
    assert tuple(compare["heatmap"].type.choices) == params.HEATMAPS
    assert compare["size"].default is params.SIZE
    assert (compare["size"].type.min, compare["size"].type.max) == params.SIZE_RANGE
    assert compare["ext"].default == params.EXT


def test_help_says_the_effective_defaults_and_the_registry():
    bake = " ".join(run(["bake", "--help"]).stdout.split())
    assert "Comma-separated: " + ", ".join(NAMES) + ". [default: lbs]" in bake
    assert all(name in bake for name in params.CLIP_NAMES)
    # without any weight option a bake uses what `dwskin weights` recorded in the file
    assert "[default: (as recorded in the file, else 0.5)]" in bake
    assert "[default: (as recorded in the file, else smoothstep)]" in bake
    weights = " ".join(run(["weights", "--help"]).stdout.split())
    assert "[default: (tuned, or 0.5 with --no-tune)]" in weights and "[default: 3]" in weights
    assert "twists of 90°, 150° and 180°" in weights.replace("- ", "-")
    assert "reach, strength and curvature percentile" in weights


def test_choice_check_lists_the_choices():
    assert params.check_choice("side", params.VIEWS, "--view") == "side"
    with pytest.raises(OptionError, match=r"^--view x: unknown \(views: front, side, top, three-quarter\)$"):
        params.check_choice("x", params.VIEWS, "--view")


@pytest.mark.parametrize("kw, says", [(dict(view="upside"), "--view upside: unknown"),
                                      (dict(heatmap="heat"), r"--heatmap heat: unknown \(heatmaps: curvature"),
                                      (dict(methods="lbs,x"), "unknown method x"),
                                      (dict(size=8), "--size 8: must be a whole number of pixels from 64 to 2048")])
def test_compare_in_process_raises_option_errors_before_reading(kw, says, tmp_path):
    from dwskin.compare import compare

    with pytest.raises(OptionError, match=says):
        compare(tmp_path / MISSING, "twist90", output=tmp_path / "sheet.png", **kw)
    assert list(tmp_path.iterdir()) == []


def test_size_check():
    assert params.check_size(64) == 64 and params.check_size(np.int64(2048)) == 2048 and params.check_size(320.0) == 320
    for bad in (63, 2049, 100.5, float("inf"), float("nan"), "320", None):
        with pytest.raises(OptionError, match="^--size "):
            params.check_size(bad)
