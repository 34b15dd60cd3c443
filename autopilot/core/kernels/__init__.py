"""Compiled (numba) kernels of the core: fast paths tested against the readable reference implementations."""
