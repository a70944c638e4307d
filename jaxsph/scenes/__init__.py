"""Scenes: particle geometry, the ``Case``, scenario builders, importers and scene files.
Imports ``core`` and ``neighbours``."""
