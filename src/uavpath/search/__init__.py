"""Search kernels (numba)."""
