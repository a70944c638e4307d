"""The physics, pure JAX: config, state pytrees, kernels, pair tables, SPH sums, pressure
solvers, rigid-body coupling and the time step. Imports nothing above it (no h5py,
matplotlib, scipy or jax-md)."""
