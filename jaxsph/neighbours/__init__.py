"""Neighbour search: one protocol and one module per backend. Imports ``core`` only.

* ``system`` — the protocol (``NeighbourSystem``), the ``Neighbours`` state, named
  ``Capacities``, jaxsph's own ``Overflow`` flags, the backend registry
  (``make_neighbour_system``, ``resolve_backend``) and the one regrow rule
  (``run_with_regrow``).
* ``numba_cells`` — 'numba': a compiled, multithreaded cell list on the host that writes
  the rows directly (the default on CPUs).
* ``jax_cells`` — 'jax-cells': a sort-based cell list inside XLA, no host round trip (the
  default on accelerators).
* ``kdtree`` — rebuilds on the host with scipy's cKDTree (the CPU fallback without numba).
* ``jaxmd`` — jax-md's cell list on the device.
* ``host_rebuild`` — the rebuild-if-moved rule of the host backends, batched under vmap
  so only the members that must rebuild do.
* ``rows`` — row helpers the backends share (packing, compaction, the wall cell table).
"""
