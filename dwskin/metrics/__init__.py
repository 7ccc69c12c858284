"""The metrics of a bake (SPEC §4): the registry every report reads.

Three modules, named for what they do:

* :mod:`dwskin.metrics.measures`: the formulas over arrays (collapse ratio, enclosed volume,
  steps and pop, largest differences), each with a numpy reference;
* :mod:`dwskin.metrics._kernels`: their numba forms, fused passes giving the same numbers (the
  numpy stays as the reference that ``DWSKIN_NO_NUMBA=1`` and the tests run);
* :mod:`dwskin.metrics.accumulate`: each metric as one :class:`Metric` object (its state filled
  chunk by chunk, its manifest entry, ``--json`` form and text-table column), and the mesh
  measures they share.

:data:`METRICS` lists the metrics in the order the manifest, ``--json`` and the text table show
them. Adding a metric is one :class:`Metric` subclass and one entry here (or :func:`register`):
the manifest (:class:`MetricsAccumulator`), ``--json`` (:func:`dwskin.manifest.json_summary`)
and the table (:func:`dwskin.manifest.summary_table`) read this list.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from dwskin.metrics.accumulate import (BendFidelity, Chunk, Collapse, MeshMeasures, Metric, Pop, VolumeRatio,
                                       plan_measures)

if TYPE_CHECKING:
    from dwskin.plan import Plan

#: every metric a bake reports, in the manifest's order
METRICS: list[Metric] = [Collapse(), VolumeRatio(), Pop(), BendFidelity()]


def register(metric: Metric) -> Metric:
    """Add ``metric`` at the end of :data:`METRICS` (a name already there is refused)."""
    if metric_named(metric.name) is not None:
        raise ValueError(f"a metric named {metric.name} is registered already")
    METRICS.append(metric)
    return metric


def unregister(name: str) -> None:
    """Take the metric ``name`` out of :data:`METRICS`."""
    METRICS[:] = [m for m in METRICS if m.name != name]


def metric_named(name: str) -> Metric | None:
    """The registered metric ``name``, or None."""
    return next((m for m in METRICS if m.name == name), None)


class MetricsAccumulator:
    """Every registered metric that applies to one method, filled chunk by chunk (SPEC §4).

    ``measures`` (per primitive, :func:`dwskin.metrics.accumulate.asset_measures`) when made
    beforehand, else made here. Every metric is over the skinned primitives: an unskinned one
    (``measures`` None) moves rigidly with its node and is skipped, so the numbers are those of
    the rig without it. ``states[name]`` is each metric's state.
    """

    def __init__(self, plan: Plan, method: str = "lbs", measures: list[MeshMeasures | None] | None = None):
        self.plan = plan
        self.method = method
        self.measures = plan_measures(plan, method) if measures is None else measures
        self.metrics = [m for m in METRICS if m.applies(method)]
        self.states = {m.name: m.start(plan, method, self.measures) for m in self.metrics}

    def add(self, frames: slice, positions: np.ndarray, lbs: np.ndarray | None = None) -> None:
        """Metrics of the frames ``frames``: positions (fc, V, 3) of all primitives side by side;
        ``lbs`` the same frames skinned by ``lbs`` where bend fidelity reads them (else None)."""
        chunk = Chunk(self.plan, frames, positions, lbs)
        for m in self.metrics:
            m.add(self.states[m.name], chunk)

    def summary(self) -> dict:
        """The manifest's ``metrics.METHOD``: each metric's entry by name."""
        return {m.name: m.summary(self.states[m.name]) for m in self.metrics}


__all__ = ["METRICS", "Metric", "MetricsAccumulator", "metric_named", "register", "unregister"]
