"""A bake's manifest (SPEC §3): what was baked, from what, with which options, and its metrics.

:func:`manifest_of` builds it from the plan (the metrics are filled in as each method is baked,
:meth:`dwskin.metrics.MetricsAccumulator.summary`); :func:`frame_records` are its per-frame
entries; :func:`json_summary` is its ``--json`` form (no per-frame data) and
:func:`summary_table` the text table of that form. The metrics' keys, their brief form and
their columns come from the registry (:data:`dwskin.metrics.METRICS`), the motion test's
tolerances from :mod:`dwskin.deform`: nothing here repeats them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dwskin import __version__
from dwskin.jsonio import rounded
from dwskin.metrics import METRICS, metric_named
from dwskin.params import BEND_TOLERANCE_DEG, TWIST_TOLERANCE_DEG
from dwskin.plan import Plan


def manifest_of(plan: Plan, input_path: Path, outdir: Path, clip: str, methods: list[str], fps: float,
                outputs: list[str], duration: float, keys: int) -> dict:
    """The manifest of a bake of ``plan`` before any method is baked (``"metrics"`` empty)."""
    asset = plan.asset
    return {
        "dwskin": __version__,
        "outdir": str(outdir),
        "input": {"file": input_path.name, "sha256": asset.sha256},
        "clip": {"name": clip, "start": rounded(plan.clip.start), "end": rounded(plan.clip.end),
                 "duration": rounded(plan.clip.end - plan.clip.start), "frames": len(plan.times)},
        "methods": methods,
        "fps": float(fps),
        "outputs": outputs,
        "parameters": {**plan.rig.params.to_json(), "rotation_weights": plan.rig.source,
                       "bend_tolerance_deg": BEND_TOLERANCE_DEG, "twist_tolerance_deg": TWIST_TOLERANCE_DEG,
                       "duration": duration, "keys": keys},
        "primitives": [{"node": p.node, "mesh": p.mesh, "primitive": p.primitive,
                        "vertex_offset": int(o), "vertex_count": p.vertex_count, "skinned": bool(p.skinned)}
                       for p, o in zip(asset.primitives, asset.vertex_offsets()[:-1])],
        "twist_joints": [tj.to_json() for tj in plan.rig.twist_joints],
        "regions": plan.rig.info,
        "frames": frame_records(plan, methods),
        "metrics": {},
    }


def frame_records(plan: Plan, methods: list[str]) -> list[dict]:
    """The manifest's per-frame entries: time, files, and per twist joint its class and angles."""
    m = plan.motion
    records = []
    for k, t in enumerate(plan.times):
        joints = []
        for i, tj in enumerate(plan.rig.twist_joints):
            joints.append({
                "joint": int(tj.joint), "name": tj.name, "class": str(m.classes[k, i]),
                "swing_deg": round(float(np.degrees(m.swing[k, i])), 6),
                "twist_deg": round(float(np.degrees(m.twist[k, i])), 6),
                "dw_weights": "rotation" if m.use_rotation[k, i] else "original",
                "dw_blend_factor": round(float(m.blend[k, i]), 6),
            })
        record = {"index": k, "time": round(float(t), 9),
                  "files": {meth: f"{meth}/frames/frame_{k:04d}.glb" for meth in methods}, "joints": joints}
        if plan.twist_target_deg is not None:
            record["clip_twist_deg"] = round(float(plan.twist_target_deg[k]), 6)
        records.append(record)
    return records


def json_summary(manifest: dict) -> dict:
    """The manifest without per-frame data (``--json``): ``frames`` becomes the count, and each
    metric its brief form (:meth:`dwskin.metrics.Metric.brief`: no ``per_frame``)."""
    out = {k: v for k, v in manifest.items() if k != "frames"}
    out["metrics"] = {method: {name: _brief(name, entry) for name, entry in m.items()}
                      for method, m in manifest["metrics"].items()}
    out["frames"] = len(manifest["frames"])
    return out


def _brief(name: str, entry: dict) -> dict:
    metric = metric_named(name)
    return metric.brief(entry) if metric is not None else {k: v for k, v in entry.items() if k != "per_frame"}


def summary_table(summary: dict) -> list[str]:
    """The text table of a :func:`json_summary`: a header, then one row per method with a cell
    per registered metric (``-`` where the method does not report it)."""
    lines = [f"  {'method':<9} " + " ".join(m.header for m in METRICS)]
    for method, m in summary["metrics"].items():
        lines.append(f"  {method:<9} " + " ".join(_cell(metric, m.get(metric.name)) for metric in METRICS))
    return lines


def _cell(metric, entry: dict | None) -> str:
    return f"{'-':>{len(metric.header)}}" if entry is None else metric.cell(entry)
