"""The controllers a simulation can fly: one module each, with its ``SPEC`` (:mod:`ionocraft.control.registry`).

Adding a controller is adding a module here: the registry, the CLI's
``--controller``, ``simulate()``'s checks and the docs' table find it.  The
modules import nothing heavy at module level (the CLI reads their specs to
build its parser); their code imports what it needs when it runs.
"""
