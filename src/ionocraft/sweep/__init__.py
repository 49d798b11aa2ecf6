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

from .. import lazy_exports

#: name -> the module of this package that defines it (imported on first use, so that importing
#: ionocraft.sweep.spec, or building the command line, does not load the engine and every metric)
_WHERE = {
    "run_sweep": "engine", "SweepResult": "engine", "SweepInterrupted": "engine",
    "plot_map": "figures", "plot_spread": "figures",
    "DesignBatch": "metrics", "Metric": "metrics", "MetricValues": "metrics", "list_metrics": "metrics",
    "register_metric": "metrics", "resolve_metrics": "metrics",
    "DEFAULT_METRICS": "spec", "GridAxis": "spec", "SampleAxis": "spec", "SweepSpec": "spec", "parse_grid": "spec",
    "parse_sample": "spec",
    "SweepError": "storage", "output_format": "storage", "read_provenance": "storage", "read_results": "storage",
}

__all__ = ["run_sweep", "SweepResult", "SweepError", "SweepInterrupted", "read_results", "read_provenance",
           "output_format", "DEFAULT_METRICS", "SweepSpec",
           "GridAxis", "SampleAxis", "parse_grid", "parse_sample", "register_metric", "resolve_metrics",
           "list_metrics", "Metric", "MetricValues", "DesignBatch", "plot_map", "plot_spread"]


__getattr__, __dir__ = lazy_exports(__name__, _WHERE, __all__)
