"""``dwskin weights``: write a copy of each asset with rotation weights and curvature."""

from __future__ import annotations

from pathlib import Path

import click

from dwskin.atomic import check_stream_use
from dwskin.cli.driver import Command, is_batch, run_inputs
from dwskin.cli.options import glb_output_opt, inputs_arg, no_tune_opt, pipeline_opts, weight_values, weights_given
from dwskin.cli.tasks import weights_task


def output_name(path: Path) -> str:
    """``STEM.dw.glb``: the default output, and each output's name in a batch's folder."""
    return f"{path.stem}.dw.glb"


def text_report(result: dict) -> str:
    lines = [f"wrote {result['output']}"]
    for tj in result["twist_joints"]:
        lines.append(f"  twist joint {tj['name']} [{tj['joint']}] ({tj['reason']}): region {tj['region_vertices']} "
                     f"vertices, {tj['changed_vertices']} changed")
        if tj.get("selection") == "falloff":
            lines.append(f"    selection: the falloff alone over the region ({tj['selection_reason']})")
        tuning = tj.get("tuning")
        if tuning and tuning.get("chosen") == "tuned":
            p = tj["parameters"]
            lines.append(f"    tuned: reach {p['reach']:g}, strength {p['strength']:g}, curvature percentile "
                         f"{p['curvature_percentile']:g}: worst collapse {tuning['best']['objective']:.3f} "
                         f"(original weights {tuning['baseline']['objective']:.3f}, defaults "
                         f"{tuning['defaults']['objective']:.3f}), gain {tuning['gain']:+.3f}")
        elif tuning:
            lines.append(f"    {tuning['reason']}")
    if result.get("tuning"):
        t = result["tuning"]
        lines.append(f"  tuning objective: {t['objective']}")
    return "\n".join(lines)


COMMAND = Command("weights", weights_task, output_name, text_report, writes_glb=True)


@click.command("weights")
@inputs_arg
@glb_output_opt(".dw.glb")
@pipeline_opts(recorded=False)
@no_tune_opt
@click.pass_context
def weights_command(ctx, inputs, output, joints, reach, strength, curvature_threshold, curvature_percentile,
                    smooth, falloff, jobs, scheduler, force, as_json, quiet, no_tune):
    """Compute Gaussian curvature and rotation weights, and write them into a copy of each INPUT.

    The copy keeps everything the input had and adds _JOINTS_TWIST_0, _WEIGHTS_TWIST_0 and
    _CURVATURE to each skinned primitive, plus asset.extras.dwskin with every parameter.
    Each twist joint's parameters are tuned by measuring dw under twists of that joint (the
    worst collapse over 90°, 150° and 180°); a joint keeps its original weights when nothing
    beats them. --no-tune, or any weight option, uses the options as given instead.
    Several INPUTs (or a quoted glob) make a batch: -o is then a folder, --jobs runs them in
    parallel, and a failed input does not stop the others (exit status 1 if any failed).

    \b
    Example:
      dwskin weights samples/arm.glb -o arm.dw.glb
      dwskin weights CesiumMan.glb --reach 0.4 --curvature-percentile 60
      dwskin weights 'assets/**/*.glb' -o annotated/ --jobs 4 --json
    """
    params = weight_values(reach, strength, curvature_threshold, curvature_percentile, smooth, falloff)
    options = {"joints": list(joints) or None, "params": params, "force": force,
               "tune": not no_tune and not weights_given(ctx)}
    # -o - (or /dev/stdout) is a stream: one file, no --json beside it
    check_stream_use(output, as_json, is_batch(inputs), remote=scheduler is not None)
    run_inputs(ctx, COMMAND, inputs, output, options, jobs, scheduler, as_json, quiet)
