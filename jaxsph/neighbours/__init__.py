"""Neighbour search: one protocol and one module per backend. Imports ``core`` only.

* ``system`` — the protocol (``NeighbourSystem``), the ``Neighbours`` state, named
  ``Capacities``, jaxsph's own ``Overflow`` flags, the backend registry
  (``make_neighbour_system``, ``resolve_backend``) and the one regrow rule
  (``run_with_regrow``).
* ``kdtree`` — rebuilds on the host with scipy's cKDTree (the default on CPUs).
* ``jaxmd`` — jax-md's cell list on the device (the default elsewhere).
* ``rows`` — row helpers the backends share (packing, compaction, the wall cell table).
"""
