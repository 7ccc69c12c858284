"""The work of one input for each batch command, as top-level functions of plain arguments.

A worker process (or a Dask worker) imports this module to run them, so it imports neither
click nor the heavy stages until a task runs. Each task takes one item, a dict with
``"input"``, ``"output"`` (or None for the library's default) and the library function's other
keyword arguments, with ``"params"`` the rotation-weight options as a plain dict (or None), and
returns the JSON-able summary the command prints for one input.
"""

from __future__ import annotations

import threading
from typing import Callable

#: the renderer keeps one GL context per process: two threads of one Dask worker take turns
_RENDER_LOCK = threading.Lock()


def weight_params(values: dict | None):
    """WeightParams from its plain dict (validated), or None."""
    from dwskin.weights import WeightParams

    return None if values is None else WeightParams(**values).validate()


def weights_task(item: dict, progress: Callable[[int, int], None] | None = None) -> dict:
    """``dwskin weights`` for one input: the report of :func:`dwskin.annotate.write_rotation_weights`."""
    from dwskin.annotate import write_rotation_weights

    return write_rotation_weights(item["input"], item["output"], item["joints"], weight_params(item["params"]),
                                  item["force"], tune=bool(item.get("tune", False)))


def rig_task(item: dict, progress: Callable[[int, int], None] | None = None) -> dict:
    """``dwskin rig`` for one input: the report of :func:`dwskin.twist_rig.rig_asset`."""
    from dwskin.twist_rig import rig_asset

    return rig_asset(item["input"], item["output"], item["joints"], weight_params(item["params"]),
                     twist_bones=item["twist_bones"], clips=item["clips"], duration=item["duration"],
                     keys=item["keys"], force=item["force"])


def bake_task(item: dict, progress: Callable[[int, int], None] | None = None) -> dict:
    """``dwskin bake`` for one input: the manifest's ``--json`` form (:func:`dwskin.manifest.json_summary`)."""
    from dwskin.bake import bake
    from dwskin.manifest import json_summary

    kw = {k: v for k, v in item.items() if k not in ("input", "output", "params")}
    manifest = bake(item["input"], outdir=item["output"], params=weight_params(item["params"]), progress=progress,
                    **kw)
    return json_summary(manifest)


def compare_task(item: dict, progress: Callable[[int, int], None] | None = None) -> dict:
    """``dwskin compare`` for one input: what :func:`dwskin.compare.compare` drew."""
    from dwskin.compare import compare

    kw = {k: v for k, v in item.items() if k not in ("input", "output", "params")}
    with _RENDER_LOCK:
        return compare(item["input"], output=item["output"], params=weight_params(item["params"]), **kw)
