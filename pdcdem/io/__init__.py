"""All file I/O: HDF5 snapshots, observables and restarts."""
