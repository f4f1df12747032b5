"""Impact diagnostics under MPI: both grains may sit on different ranks (or one rank may own
none); the gathers are collective and the traces equal the 1-rank ones bit for bit."""
import numpy as np
import pytest
from helpers import run_impact
from mpi4py import MPI


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("method", ["dem", "dcdem"])
def test_impact_on_two_ranks_equals_one_rank(method):
    keys = dict(scene__method=method, dcdem__points=150, initial__radii=[0.05, 0.03])
    _, two = run_impact("oblique_impact", comm=MPI.COMM_WORLD, **keys)
    _, one = run_impact("oblique_impact", comm=MPI.COMM_SELF, **keys)
    if MPI.COMM_WORLD.rank == 0:
        a, b = two.traces(), one.traces()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        assert two.summary == one.summary
        if method == "dcdem":
            for key in one.surface:
                np.testing.assert_array_equal(two.surface[key], one.surface[key])
