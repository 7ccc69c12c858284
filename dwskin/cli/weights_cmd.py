"""``dwskin weights``: write a copy of the asset with rotation weights and curvature."""

from __future__ import annotations

import click

from dwskin.cli.options import (emit_json, force_opt, input_arg, joint_opt, json_opt, quiet_opt, report,
                                weight_opts, weight_params)


@click.command("weights")
@input_arg
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Output .glb (default: INPUT-stem.dw.glb in the current folder).")
@joint_opt
@weight_opts
@force_opt
@json_opt
@quiet_opt
def weights_command(input, output, joints, reach, strength, curvature_threshold, curvature_percentile, smooth,
                    force, as_json, quiet):
    """Compute Gaussian curvature and rotation weights, and write them into a copy of INPUT.

    The copy keeps everything the input had and adds _JOINTS_TWIST_0, _WEIGHTS_TWIST_0 and
    _CURVATURE to each skinned primitive, plus asset.extras.dwskin with every parameter.

    \b
    Example:
      dwskin weights samples/arm.glb -o arm.dw.glb
      dwskin weights CesiumMan.glb --reach 0.4 --curvature-percentile 60
    """
    from dwskin.annotate import write_rotation_weights

    params = weight_params(reach, strength, curvature_threshold, curvature_percentile, smooth)
    result = write_rotation_weights(input, output, list(joints) or None, params, force)
    if as_json:
        emit_json(result)
        return
    lines = [f"wrote {result['output']}"]
    for tj in result["twist_joints"]:
        lines.append(f"  twist joint {tj['name']} [{tj['joint']}] ({tj['reason']}): region {tj['region_vertices']} "
                     f"vertices, {tj['changed_vertices']} changed")
    report(quiet, "\n".join(lines))
