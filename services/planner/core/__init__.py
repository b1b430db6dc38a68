"""The planner's foundation: foot poses, candidate batches and the lattice, the plugin types, shared numba kernels."""
