"""numba kernels only: arrays in, arrays out. No MPI, no I/O, no Python objects.

Kernels are compiled lazily on first call, so a scene pays only for the kernels it uses.
"""
