"""Neighbour search: one protocol (``system``) and one module per backend.
Imports ``core`` only."""
