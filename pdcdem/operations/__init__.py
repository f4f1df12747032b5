"""The operations a Simulation runs each step (after HOOMD-blue): the integrator, which
moves the grains and calls the neighbour schedule and the force computation in between,
the neighbour schedule (Verlet lists, halo, migration), and the guard. Recorders
(pdcdem/recorders) follow the step."""
