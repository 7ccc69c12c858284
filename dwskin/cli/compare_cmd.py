"""``dwskin compare``: the before/after sheet, rendered offscreen."""

from __future__ import annotations

from functools import partial
from pathlib import Path

import click

from dwskin.atomic import check_stream_use
from dwskin.cli.driver import Command, is_batch, run_inputs
from dwskin.cli.options import Checked, clip_opts, inputs_arg, methods_opt, pipeline_opts, weight_values, weights_given
from dwskin.cli.tasks import compare_task
from dwskin.errors import OptionError
from dwskin.params import COMPARE_METHODS, EXT, HEATMAPS, SIZE, SIZE_RANGE, VIEWS, check_frames


def output_name(path: Path, ext: str = "png") -> str:
    """``STEM.compare.EXT``: the default output, and each image's name in a batch's folder."""
    return f"{path.stem}.compare.{ext}"


def text_report(result: dict) -> str:
    lines = [f"wrote {result['output']} ({result['size'][0]}×{result['size'][1]})"]
    captions = result.get("captions", {})
    for m, values in result["collapse"].items():
        # the numbers the sheet's captions show: none where the joint does not twist
        shown_on_sheet = [bool(c[1]) for c in captions.get(m, [])] or [True] * len(values)
        shown = ", ".join("-" if v is None or not on else f"{v:.2f}" for v, on in zip(values, shown_on_sheet))
        lines.append(f"  {m:<9} collapse at frames {result['frames']}: {shown}")
    if result.get("note"):
        lines.append(f"  {result['note']}")
    return "\n".join(lines)


def check_ext(ext: str) -> str:
    """``ext`` without its dot, lower case; OptionError unless OpenImageIO here writes it (the command
    turns it into a usage error)."""
    from dwskin.sheet import writable_extensions

    ext = ext.lower().lstrip(".")
    if f".{ext}" not in writable_extensions():
        raise OptionError(f"--ext {ext}: cannot write '.{ext}' images",
                          hint=f"OpenImageIO writes {' '.join(writable_extensions())}")
    return ext


@click.command("compare")
@inputs_arg
@clip_opts
@methods_opt("--methods", COMPARE_METHODS, "One row per method")
@click.option("--frames", type=Checked(check_frames), default=None,
              help="Columns: frame indices (f12), first, last, or angles (90,150,180 for twist clips; 150deg).")
@click.option("-o", "--output", type=click.Path(), default=None,
              help="One input: the image file, .png, .exr, .tif or .jpg (default: INPUT-stem.compare.EXT in "
                   "the current folder). Several inputs: the folder that receives each STEM.compare.EXT "
                   "(default: the current folder).")
@click.option("--ext", default=EXT, show_default=True,
              help="Image type of the default names (several inputs, or one without -o): png, exr, tif, jpg.")
@click.option("--view", type=click.Choice(VIEWS), default=VIEWS[0], show_default=True,
              help="Camera direction, from the character's front (its Left/Right joints; else glTF's +Z).")
@click.option("--whole", is_flag=True, help="Frame the whole model instead of the twist joint and its limb.")
@click.option("--heatmap", type=click.Choice(HEATMAPS), default=None,
              help="Colour the mesh by curvature, the weight change, or the distance to rest.")
@click.option("--size", type=click.IntRange(*SIZE_RANGE), default=SIZE, show_default=True,
              help="Thumbnail size in pixels: each cell's longer side (the other follows the content).")
@pipeline_opts()
@click.pass_context
def compare_command(ctx, inputs, clip, fps, duration, keys, methods, frames, output, ext, view, whole, heatmap,
                    size, joints, reach, strength, curvature_threshold, curvature_percentile, smooth, falloff, jobs,
                    scheduler, force, as_json, quiet):
    """Render a grid of thumbnails: one row per method, one column per frame.

    Every cell uses the same camera, framed on the first twist joint (or --joint) and its limb,
    and is labelled with its frame, angle and, where that joint twists, its collapse ratio.
    Several INPUTs (or a quoted glob) make
    a batch: -o is then a folder receiving one STEM.compare.EXT per input.

    \b
    Example:
      dwskin compare samples/arm.glb --clip twist180 -o arm-twist180.png
      dwskin compare CesiumMan.glb --clip twist150 --joint Skeleton_arm_joint_L__3_ --heatmap weights
      dwskin compare samples/arm.glb samples/leg.glb --clip twist180 -o sheets/ --ext jpg
    """
    # every option was checked by its type (--ext where it is given: it loads OpenImageIO)
    params = (weight_values(reach, strength, curvature_threshold, curvature_percentile, smooth, falloff)
              if weights_given(ctx) else None)
    if ctx.get_parameter_source("ext") == click.core.ParameterSource.COMMANDLINE:
        from dwskin.signals import deferred_signals

        try:
            with deferred_signals():  # its first use loads OpenImageIO, which must not be interrupted
                ext = check_ext(ext)
        except OptionError as exc:  # a usage error, like every bad option value
            raise click.BadParameter(exc.line().removeprefix("--ext "), param_hint="'--ext'") from None
    options = {"clip": clip, "methods": methods, "frames": frames, "view": view, "whole": whole,
               "heatmap": heatmap, "size": size, "fps": fps, "joints": list(joints) or None, "params": params,
               "duration": duration, "keys": keys, "force": force}
    command = Command("compare", compare_task, partial(output_name, ext=ext), text_report)
    # -o - (or /dev/stdout) is a stream: one file, no --json beside it
    check_stream_use(output, as_json, is_batch(inputs), remote=scheduler is not None)
    run_inputs(ctx, command, inputs, output, options, jobs, scheduler, as_json, quiet)
