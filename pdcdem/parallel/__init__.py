"""The one package that touches mpi4py: strips, halo exchange, migration, reductions."""
