"""``dwskin compare``: the before/after sheet, rendered offscreen."""

from __future__ import annotations

import click

from dwskin.cli.options import (clip_opts, emit_json, force_opt, input_arg, joint_opt, json_opt, quiet_opt,
                                report, weight_opts, weight_params, weights_given)


@click.command("compare")
@input_arg
@clip_opts
@click.option("--methods", default="lbs,dw,dw-twist", show_default=True,
              help="One row per method: lbs, dw, dw-blend, dw-twist, dqs.")
@click.option("--frames", default=None,
              help="Columns: frame indices (f12), first, last, or angles (90,150,180 for twist clips; 150deg).")
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Image file: .png (default), .exr, .tif, .jpg (default: INPUT-stem.compare.png).")
@click.option("--view", type=click.Choice(["front", "side", "top", "three-quarter"]), default="front",
              show_default=True, help="Camera direction.")
@click.option("--whole", is_flag=True, help="Frame the whole model instead of the twist joint.")
@click.option("--heatmap", type=click.Choice(["curvature", "weights", "displacement"]), default=None,
              help="Colour the mesh by curvature, the weight change, or the distance to rest.")
@click.option("--size", type=click.IntRange(64, 2048), default=320, show_default=True,
              help="Thumbnail size in pixels.")
@joint_opt
@weight_opts
@force_opt
@json_opt
@quiet_opt
@click.pass_context
def compare_command(ctx, input, clip, fps, duration, keys, methods, frames, output, view, whole, heatmap, size,
                    joints, reach, strength, curvature_threshold, curvature_percentile, smooth, force, as_json,
                    quiet):
    """Render a grid of thumbnails: one row per method, one column per frame.

    Every cell uses the same camera, framed on the first twist joint (or --joint), and is
    labelled with its frame, angle and collapse ratio.

    \b
    Example:
      dwskin compare samples/arm.glb --clip twist180 -o arm-twist180.png
      dwskin compare CesiumMan.glb --clip twist150 --joint Skeleton_arm_joint_L__3_ --heatmap weights
    """
    from dwskin.compare import compare

    params = (weight_params(reach, strength, curvature_threshold, curvature_percentile, smooth)
              if weights_given(ctx) else None)
    result = compare(input, clip, methods, frames, output, view, whole, heatmap, size, fps, list(joints) or None,
                     params, duration, keys, force)
    if as_json:
        emit_json(result)
        return
    lines = [f"wrote {result['output']} ({result['size'][0]}×{result['size'][1]})"]
    for m, values in result["collapse"].items():
        shown = ", ".join("-" if v is None else f"{v:.2f}" for v in values)
        lines.append(f"  {m:<9} collapse at frames {result['frames']}: {shown}")
    report(quiet, "\n".join(lines))
