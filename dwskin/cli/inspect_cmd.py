"""``dwskin inspect``: what an asset holds."""

from __future__ import annotations

import click

from dwskin.cli.options import emit_json, input_arg, joint_opt, json_opt


@click.command("inspect")
@input_arg
@joint_opt
@json_opt
@click.option("--quiet", "-q", is_flag=True, help="Print nothing: the exit status says whether INPUT is usable.")
def inspect_command(input, joints, as_json, quiet):
    """Skins, joints (twist joints marked), skinned primitives, unskinned meshes, animations, curvature.

    \b
    Example:
      dwskin inspect CesiumMan.glb
      dwskin inspect model.glb --json | jq .twist_joints
      dwskin inspect model.glb --quiet && echo usable
    """
    from dwskin.describe import describe_asset, tree_lines
    from dwskin.errors import printable
    from dwskin.gltf import load_asset

    info = describe_asset(load_asset(input), list(joints) or None)
    if as_json:
        emit_json(info)
        return
    if quiet:
        return
    out = [f"{input}: {info['nodes']} nodes, {len(info['skins'])} skin(s), "
           f"{len(info['primitives'])} skinned primitive(s), "
           + (f"{len(info['unskinned_meshes'])} unskinned mesh(es), " if info["unskinned_meshes"] else "")
           + f"{len(info['animations'])} animation(s)"]
    out.append("joints (* = twist joint" + (", + = twist helper joint" if info.get("twist_helpers") else "") + "):")
    out += ["  " + line for line in tree_lines(info["joint_tree"])]
    for skip in info["skipped_twist_joints"]:
        out.append(f"  {skip['name']} [{skip['joint']}]: {skip['reason']}")
    out.append("skinned primitives:")
    for p in info["primitives"]:
        c = p["curvature"] or {}
        out.append(f"  node {p['node']} mesh {p['mesh']} primitive {p['primitive']}: {p['vertices']} vertices "
                   f"({p['welded_vertices']} welded), {p['triangles']} triangles, up to {p['influences_max']} "
                   f"influences, {'indexed' if p['indexed'] else 'non-indexed'}, "
                   f"{'normals' if p['normals'] else 'no normals'}, {p['morph_targets']} morph targets"
                   + (", rotation weights" if p["rotation_weights"] else ""))
        if c:
            out.append(f"    curvature K: min {c['min']:.4g}, median {c['median']:.4g}, max {c['max']:.4g} (1/length²)")
    if info["unskinned_meshes"]:
        out.append("unskinned meshes (moved rigidly by their node's global matrix):")
    for u in info["unskinned_meshes"]:
        where = ("" if u["joint"] is None or u["joint"] == u["node"]
                 else f", below joint {u['joint']} {u['joint_name']!r}")
        out.append(f"  mesh {u['mesh_name']!r} on node {u['node']} {u['node_name']!r} follows node {u['follows']} "
                   f"(rigid{where}): {u['vertices']} vertices in {u['primitives']} primitive(s)")
    out.append("animations:")
    for a in info["animations"] or []:
        out.append(f"  anim:{a['index']} {a['name']!r}: {a['duration']:.3f} s, {a['channels']} channels, "
                   f"{'/'.join(a['interpolation'])}")
    if not info["animations"]:
        out.append("  (none; procedural clips still work)")
    # names, reasons and paths come from the file: escaped at print time (--json stays exact)
    click.echo("\n".join(printable(line) for line in out))
