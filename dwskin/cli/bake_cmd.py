"""``dwskin bake``: skin every frame of a clip with each method and write the results."""

from __future__ import annotations

from pathlib import Path

import click

from dwskin.atomic import check_stream_use
from dwskin.cli.driver import Command, is_batch, run_inputs
from dwskin.cli.options import clip_opts, inputs_arg, pipeline_opts, weight_params, weights_given
from dwskin.cli.tasks import bake_task


def output_name(path: Path) -> str:
    """``STEM.bake``: the default output folder, and each input's folder in a batch's -o."""
    return f"{path.stem}.bake"


def _shown(value, spec: str) -> str:
    """``value`` formatted, or ``n/a`` (as wide) for a metric that is null."""
    width = "".join(c for c in spec.split(".")[0] if c.isdigit())
    return format("n/a", f">{width}") if value is None else format(value, spec)


def text_report(summary: dict) -> str:
    """The text report of :func:`dwskin.cli.tasks.bake_summary`."""
    lines = [f"baked {summary['frames']} frames of {summary['clip']['name']} "
             f"({summary['clip']['duration']:.3f} s at {summary['fps']:g} fps) into {summary['outdir']}"]
    for tj in summary["twist_joints"]:
        lines.append(f"  twist joint {tj['name']} [{tj['joint']}] ({tj['reason']})")
    lines.append(f"  {'method':<9} {'collapse min':>12} {'where':>8} {'volume':>15} {'pop':>7} {'bend fid.':>10}")
    for method, m in summary["metrics"].items():
        if m["collapse"]:
            # a metric that is not finite is null in the manifest (with its reason): n/a here
            worst = min(m["collapse"].values(), key=lambda c: -1.0 if c["min"] is None else c["min"])
            collapse = f"{_shown(worst['min'], '12.3f')} {_shown(worst['where'], '8.3f')}"
        else:
            collapse = f"{'-':>12} {'-':>8}"
        vol = m["volume_ratio"]
        volume = f"{'n/a':>15}" if vol["min"] is None else f"{vol['min']:7.3f}-{vol['max']:<7.3f}"
        bend = m["bend_fidelity"]["max"] if "bend_fidelity" in m else "-"
        lines.append(f"  {method:<9} {collapse} {volume} {_shown(m['pop']['max'], '7.2f')} "
                     f"{bend if bend == '-' else _shown(bend, '.2e'):>10}")
    return "\n".join(lines)


COMMAND = Command("baking", bake_task, output_name, text_report, output_is_file=False, progress=True)


@click.command("bake")
@inputs_arg
@clip_opts
@click.option("--method", "methods", default="lbs", show_default=True,
              help="Comma-separated: lbs, dw, dw-blend, dw-twist, dqs.")
@click.option("-o", "--outdir", type=click.Path(), default=None,
              help="One input: the output folder (default: INPUT-stem.bake in the current folder). "
                   "Several inputs: the folder that receives each STEM.bake (default: the current folder).")
@click.option("--outputs", default="frames,baked,positions", show_default=True,
              help="Which outputs to write: frames, baked, positions.")
@pipeline_opts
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
    from dwskin.bake import parse_outputs
    from dwskin.deform import parse_methods

    # options are checked once, before any input is read
    params = (weight_params(reach, strength, curvature_threshold, curvature_percentile, smooth, falloff).to_json()
              if weights_given(ctx) else None)
    options = {"clip": clip, "methods": parse_methods(methods), "fps": fps, "outputs": parse_outputs(outputs),
               "joints": list(joints) or None, "params": params, "duration": duration, "keys": keys,
               "force": force}
    # -o - (or /dev/stdout) is a stream: one file, no --json beside it
    check_stream_use(outdir, as_json, is_batch(inputs), folder=True, remote=scheduler is not None)
    run_inputs(ctx, COMMAND, inputs, outdir, options, jobs, scheduler, as_json, quiet)
