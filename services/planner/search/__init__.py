"""The searches: ARA* over the footstep lattice, and the same search with its inner loop compiled (numba)."""
