"""``dwskin rig``: write a copy of each asset with twist helper joints that plain LBS plays."""

from __future__ import annotations

from pathlib import Path

import click

from dwskin.atomic import check_stream_use
from dwskin.cli.driver import Command, is_batch, run_inputs
from dwskin.cli.options import (Checked, glb_output_opt, inputs_arg, pipeline_opts, positive, weight_values,
                                weights_given)
from dwskin.cli.tasks import rig_task
from dwskin import params


def output_name(path: Path) -> str:
    """``STEM.rig.glb``: the default output, and each output's name in a batch's folder."""
    return f"{path.stem}.rig.glb"


def text_report(result: dict) -> str:
    n = result["twist_bones"]
    lines = [f"wrote {result['output']}: {result['helper_joints']} helper joints ({n} per side of each twist "
             f"joint), keys within {result['key_tolerance_deg']:g}° of the exact twist"]
    for tj in result["twist_joints"]:
        lines.append(f"  twist joint {tj['name']} [{tj['joint']}] ({tj['reason']}): {tj['moved_vertices']} "
                     f"region vertices moved onto {len(tj['helpers'])} helpers")
        if tj["nearest_vertices"]:
            lines.append(f"    {tj['nearest_vertices']} of them on the nearest twist fraction (their bracket needs "
                         "more influences than the file holds)")
    clips = ", ".join(c["name"] for c in result["clips"])
    lines.append(f"  helper channels added to {result['animations']} animation(s)" +
                 (f"; clips added: {clips}" if clips else ""))
    return "\n".join(lines)


COMMAND = Command("rig", rig_task, output_name, text_report, writes_glb=True)


@click.command("rig")
@inputs_arg
@glb_output_opt(".rig.glb")
@click.option("--twist-bones", type=Checked(params.check_twist_bones, "integer", click.INT),
              default=params.DEFAULT_TWIST_BONES, show_default=True,
              help="Twist fractions per twist joint: N helper joints on the parent's side and N on the twist "
                   "joint's side (2N nodes), each carrying i/(N+1) of the twist.")
@click.option("--clip", "clips", multiple=True, metavar="CLIP",
              help=f"Add a clip as a glTF animation, helpers keyed ({'|'.join(params.CLIP_NAMES)} or a clip "
                   ".json file; repeatable). The file's own animations always get their helpers' channels.")
@click.option("--duration", type=positive("--duration"), default=params.CLIP_DEFAULTS["duration"],
              show_default=True, help="Seconds, for procedural clips.")
@click.option("--keys", type=Checked(params.check_keys, "integer"), default=params.CLIP_DEFAULTS["keys"],
              show_default=True, help="Keyframes, for procedural clips.")
@pipeline_opts()
@click.pass_context
def rig_command(ctx, inputs, output, twist_bones, clips, duration, keys, joints, reach, strength,
                curvature_threshold, curvature_percentile, smooth, falloff, jobs, scheduler, force, as_json, quiet):
    """Add twist helper joints to each INPUT so that plain LBS (every engine) plays the fix.

    For each twist joint (found, or --joint) 2N helper joints are added: N children of its
    parent and N children of the joint, on the twist axis, carrying 1/(N+1) … N/(N+1) of its
    twist. Each region vertex's weight on the two joints moves onto the helpers whose twist
    fractions bracket its dw-twist share τ, so any two joints a vertex blends differ by at
    most θ/(N+1) of twist (a 0.5/0.5 vertex keeps cos(θ/(2(N+1))) of its radius: 0.92 at
    180° with N = 3); bends are unchanged. The influence count per vertex stays the input's.
    Every animation of the input gets the helpers' rotation channels (within 0.01° of the
    exact twist fraction under LINEAR slerp); --clip adds procedural clips. Everything else
    is kept, and no extension is needed. Several INPUTs make a batch, as for weights.

    \b
    Example:
      dwskin rig samples/arm.glb -o arm.rig.glb --clip twist180
      dwskin rig CesiumMan.glb --twist-bones 4 --joint leg_joint_L_2
      dwskin rig 'characters/*.glb' -o rigged/ --jobs 2 --json
    """
    values = (weight_values(reach, strength, curvature_threshold, curvature_percentile, smooth, falloff)
              if weights_given(ctx) else None)
    options = {"joints": list(joints) or None, "params": values, "force": force, "twist_bones": twist_bones,
               "clips": list(clips), "duration": duration, "keys": keys}
    check_stream_use(output, as_json, is_batch(inputs), remote=scheduler is not None)
    run_inputs(ctx, COMMAND, inputs, output, options, jobs, scheduler, as_json, quiet)
