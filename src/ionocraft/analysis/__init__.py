"""The analysis layer: what a design can do (imports only the model and the base).

- :mod:`~ionocraft.analysis.summary`: :func:`~ionocraft.analysis.summary.analyze`, the paper's analysis of one vehicle.
- :mod:`~ionocraft.analysis.linear_controllability`: Kalman rank, PBH, Kalman decomposition, symbolic rank
  conditions; natively batched (one design is n = 1).
- :mod:`~ionocraft.analysis.gramian`: finite-horizon controllability Gramian.
- :mod:`~ionocraft.analysis.wrench_set`, :mod:`~ionocraft.analysis.authority`: attainable wrench set, ACAI,
  positive controllability, failures.
- :mod:`~ionocraft.analysis.control_affine`, :mod:`~ionocraft.analysis.taylor`,
  :mod:`~ionocraft.analysis.lyndon`, :mod:`~ionocraft.analysis.lie`, :mod:`~ionocraft.analysis.conserved`:
  nonlinear accessibility (Lie brackets through truncated Taylor series over a Lyndon basis) and the
  quantities no input changes.
- :mod:`~ionocraft.analysis.sizing`, :mod:`~ionocraft.analysis.fitting`, :mod:`~ionocraft.analysis.tilt`,
  :mod:`~ionocraft.analysis.paper`: hover electrics, I-V fits, the best tilt, the paper's sections II-III.

>>> from ionocraft.analysis import analyze
>>> analyze.__module__
'ionocraft.analysis.summary'
"""

from .. import lazy_exports

_LAZY = {"analyze": "summary", "Analysis": "summary", "format_matrix": "summary"}

__getattr__, __dir__ = lazy_exports(__name__, _LAZY, sorted(_LAZY))
