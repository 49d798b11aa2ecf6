"""The base input/output layer: files, provenance and progress (imports no other layer).

- :mod:`~ionocraft.io.outputs`: provenance records, checked output paths, atomic writes, figures with
  their provenance, JSON conversion.
- :mod:`~ionocraft.io.progress`: progress bars (tqdm) and work estimates that refuse too-large work.
"""
