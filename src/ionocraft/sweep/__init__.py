"""Design sweeps and Monte Carlo over any vehicle parameter.

A sweep evaluates named metrics (:mod:`ionocraft.sweep.metrics`) at every
design of a spec (:mod:`ionocraft.sweep.spec`: grid axes x sample draws),
in batched chunks (:mod:`ionocraft.sweep.engine`), on every local core or
a Dask cluster (:mod:`ionocraft.sweep.executors`), streaming results to
CSV or Parquet with resume (:mod:`ionocraft.sweep.storage`), and plots
them (:mod:`ionocraft.sweep.figures`).

>>> from ionocraft.sweep import SweepSpec, run_sweep
>>> spec = SweepSpec.from_strings(grids=["alpha=0:0.3:4"])
>>> result = run_sweep("paper-ehdav", spec, ["controllability_rank"], workers=1)
>>> result.data()["controllability_rank"].tolist()
[10.0, 12.0, 12.0, 12.0]
"""

from __future__ import annotations

from .engine import DEFAULT_METRICS, SweepInterrupted, SweepResult, run_sweep
from .figures import plot_map, plot_spread
from .metrics import DesignBatch, Metric, MetricValues, list_metrics, register_metric, resolve_metrics
from .spec import GridAxis, SampleAxis, SweepSpec, parse_grid, parse_sample
from .storage import SweepError, output_format, read_provenance, read_results

__all__ = ["run_sweep", "SweepResult", "SweepError", "SweepInterrupted", "read_results", "read_provenance",
           "output_format", "DEFAULT_METRICS", "SweepSpec",
           "GridAxis", "SampleAxis", "parse_grid", "parse_sample", "register_metric", "resolve_metrics",
           "list_metrics", "Metric", "MetricValues", "DesignBatch", "plot_map", "plot_spread"]

