"""``dwskin bake``: skin every frame of a clip with each method and write the results."""

from __future__ import annotations

import click

from dwskin.cli.options import (Progress, clip_opts, emit_json, force_opt, input_arg, joint_opt, json_opt, quiet_opt,
                                report, show_progress, weight_opts, weight_params, weights_given)


@click.command("bake")
@input_arg
@clip_opts
@click.option("--method", "methods", default="lbs", show_default=True,
              help="Comma-separated: lbs, dw, dw-blend, dw-twist, dqs.")
@click.option("-o", "--outdir", type=click.Path(file_okay=False), default=None,
              help="Output folder (default: INPUT-stem.bake in the current folder).")
@click.option("--outputs", default="frames,baked,positions", show_default=True,
              help="Which outputs to write: frames, baked, positions.")
@joint_opt
@weight_opts
@force_opt
@json_opt
@quiet_opt
@click.pass_context
def bake_command(ctx, input, clip, fps, duration, keys, methods, outdir, outputs, joints, reach, strength,
                 curvature_threshold, curvature_percentile, smooth, force, as_json, quiet):
    """Sample CLIP, run the motion test, skin every frame with each method, write to disk.

    Writes METHOD/frames/frame_NNNN.glb, METHOD/baked.glb (plays in any viewer),
    METHOD/positions.npy (frames, vertices, 3) and manifest.json with per-frame classes and
    the metrics (collapse ratio, volume ratio, pop, bend fidelity).

    \b
    Example:
      dwskin bake samples/arm.glb --clip twist180 --method lbs,dw,dw-twist,dqs -o arm.bake
      dwskin bake CesiumMan.glb --clip anim:0 --method lbs --outputs positions
    """
    from dwskin.bake import bake
    from dwskin.deform import parse_methods

    method_list = parse_methods(methods)
    params = (weight_params(reach, strength, curvature_threshold, curvature_percentile, smooth)
              if weights_given(ctx) else None)
    with Progress("baking", enabled=show_progress(quiet)) as progress:
        manifest = bake(input, clip, method_list, fps, outdir, outputs, list(joints) or None, params,
                        duration, keys, force, progress=progress)
    if as_json:
        emit_json(summary(manifest, outdir or "", full=False))
        return
    report(quiet, text_summary(manifest))


def summary(manifest: dict, outdir, full: bool = False) -> dict:
    """The --json summary: everything but the per-frame arrays."""
    out = {k: v for k, v in manifest.items() if k != "frames"}
    metrics = {}
    for method, m in manifest["metrics"].items():
        metrics[method] = {
            "collapse": {j: {k: v for k, v in c.items() if k != "per_frame"} for j, c in m["collapse"].items()},
            "volume_ratio": {k: v for k, v in m["volume_ratio"].items() if k != "per_frame"},
            "pop": {k: v for k, v in m["pop"].items() if k != "per_frame"},
            **({"bend_fidelity": m["bend_fidelity"]} if "bend_fidelity" in m else {}),
        }
    out["metrics"] = metrics
    out["frames"] = len(manifest["frames"])
    return out


def text_summary(manifest: dict) -> str:
    lines = [f"baked {len(manifest['frames'])} frames of {manifest['clip']['name']} "
             f"({manifest['clip']['duration']:.3f} s at {manifest['fps']:g} fps) into {manifest['outdir']}"]
    for tj in manifest["twist_joints"]:
        lines.append(f"  twist joint {tj['name']} [{tj['joint']}] ({tj['reason']})")
    lines.append(f"  {'method':<9} {'collapse min':>12} {'where':>8} {'volume':>15} {'pop':>7} {'bend fid.':>10}")
    for method, m in manifest["metrics"].items():
        if m["collapse"]:
            worst = min(m["collapse"].values(), key=lambda c: c["min"])
            collapse = f"{worst['min']:12.3f} {worst['where']:8.3f}"
        else:
            collapse = f"{'-':>12} {'-':>8}"
        vol = m["volume_ratio"]
        bend = m.get("bend_fidelity", {}).get("max")
        lines.append(f"  {method:<9} {collapse} {vol['min']:7.3f}-{vol['max']:<7.3f} {m['pop']['max']:7.2f} "
                     f"{'-' if bend is None else f'{bend:.2e}':>10}")
    return "\n".join(lines)
