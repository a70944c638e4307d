"""Files: H5MD trajectories (writer, reader), restart, particle exporters.
Imports ``core``, ``neighbours`` and ``scenes``."""
