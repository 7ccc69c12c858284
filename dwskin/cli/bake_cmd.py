"""``dwskin bake``: skin every frame of a clip with each method and write the results."""

from __future__ import annotations

from pathlib import Path

import click

from dwskin.atomic import check_stream_use
from dwskin.cli.driver import Command, is_batch, run_inputs
from dwskin.cli.options import Checked, clip_opts, inputs_arg, methods_opt, pipeline_opts, weight_values, weights_given
from dwskin.params import BAKE_METHODS, OUTPUTS, parse_outputs
from dwskin.cli.tasks import bake_task


def output_name(path: Path) -> str:
    """``STEM.bake``: the default output folder, and each input's folder in a batch's -o."""
    return f"{path.stem}.bake"


def text_report(summary: dict) -> str:
    """The text report of a bake's ``--json`` summary (:func:`dwskin.manifest.json_summary`); the
    metrics' table is :func:`dwskin.manifest.summary_table` (one column per registered metric)."""
    from dwskin.manifest import summary_table

    lines = [f"baked {summary['frames']} frames of {summary['clip']['name']} "
             f"({summary['clip']['duration']:.3f} s at {summary['fps']:g} fps) into {summary['outdir']}"]
    for tj in summary["twist_joints"]:
        lines.append(f"  twist joint {tj['name']} [{tj['joint']}] ({tj['reason']})")
    lines += summary_table(summary)
    return "\n".join(lines)


COMMAND = Command("baking", bake_task, output_name, text_report, output_is_file=False, progress=True)


@click.command("bake")
@inputs_arg
@clip_opts
@methods_opt("--method", BAKE_METHODS, "Comma-separated")
@click.option("-o", "--outdir", type=click.Path(), default=None,
              help="One input: the output folder (default: INPUT-stem.bake in the current folder). "
                   "Several inputs: the folder that receives each STEM.bake (default: the current folder).")
@click.option("--outputs", type=Checked(parse_outputs), default=",".join(OUTPUTS), show_default=True,
              help=f"Which outputs to write: {', '.join(OUTPUTS)}.")
@pipeline_opts()
@click.pass_context
def bake_command(ctx, inputs, clip, fps, duration, keys, methods, outdir, outputs, joints, reach, strength,
                 curvature_threshold, curvature_percentile, smooth, falloff, jobs, scheduler, force, as_json, quiet):
    """Sample CLIP, run the motion test, skin every frame with each method, write to disk.

    Writes METHOD/frames/frame_NNNN.glb, METHOD/baked.glb (plays in any viewer),
    METHOD/positions.npy (frames, vertices, 3) and manifest.json with per-frame classes and
    the metrics (collapse ratio, volume ratio, pop, bend fidelity). Several INPUTs (or a quoted
    glob) make a batch: -o is then the parent of one STEM.bake folder per input.

    \b
    Example:
      dwskin bake samples/arm.glb --clip twist180 --method lbs,dw,dw-twist,dqs -o arm.bake
      dwskin bake CesiumMan.glb --clip anim:0 --method lbs --outputs positions
      dwskin bake samples/*.glb --clip twist150 --method lbs,dw -o bakes/ --jobs 2
    """
    # every option was checked by its type, before any input is read
    params = (weight_values(reach, strength, curvature_threshold, curvature_percentile, smooth, falloff)
              if weights_given(ctx) else None)
    options = {"clip": clip, "methods": methods, "fps": fps, "outputs": outputs,
               "joints": list(joints) or None, "params": params, "duration": duration, "keys": keys,
               "force": force}
    # -o - (or /dev/stdout) is a stream: one file, no --json beside it
    check_stream_use(outdir, as_json, is_batch(inputs), folder=True, remote=scheduler is not None)
    run_inputs(ctx, COMMAND, inputs, outdir, options, jobs, scheduler, as_json, quiet)
