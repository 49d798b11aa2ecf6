"""The base input/output layer: files, provenance and progress (imports no other layer).

- :mod:`~ionocraft.io.outputs`: provenance records, checked output paths, atomic writes, figures with
  their provenance, JSON conversion.
- :mod:`~ionocraft.io.reprs`: one-line reprs of the results and vehicles (instead of every array in full).
- :mod:`~ionocraft.io.progress`: progress bars (tqdm) and work estimates that refuse too-large work.
- :mod:`~ionocraft.io.signals`: SIGTERM and SIGHUP handled as Ctrl-C (the same line, exit 128 + signal),
  blocks a stop must not cut, and a watchdog that ends a command whose main thread is held by compiled code.
"""
