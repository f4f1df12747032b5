"""The stress recorder, the wall stresses and the snapshot contacts on 2 ranks: the same bits
as on 1 rank, dataset by dataset, for DEM and DCDEM between walls and DEM with Lees-Edwards.
Run: mpiexec -n 2 python -m pytest tests -m mpi --with-mpi"""
import pytest
from mpi4py import MPI

from output_helpers import SHEAR, assert_same_datasets, datasets, run
from pdcdem.io import collective

WORLD = MPI.COMM_WORLD
STRESS = SHEAR + ["output.stress=true", "output.contacts=true"]
CASES = {"dem_walls": ("shear_cell", ["scene.method=dem"]), "dcdem_walls": ("shear_cell", ["dcdem.points=30"]),
         "dem_le": ("lees_edwards_shear", ["scene.method=dem", "grains.count=420"])}


@pytest.mark.mpi(min_size=2)
@pytest.mark.parametrize("case", sorted(CASES))
def test_stress_and_contacts_are_the_same_bits_on_one_and_two_ranks(mpi_tmp_path, case, monkeypatch):
    monkeypatch.setenv(collective.ENV, "virtual")
    scene, extra = CASES[case]
    tmp = mpi_tmp_path / case
    if WORLD.rank == 0:
        run(MPI.COMM_SELF, scene, STRESS + extra, out=tmp / "one")
    WORLD.Barrier()
    r = run(WORLD, scene, STRESS + extra, out=tmp / "two")
    assert len(r.sim.grains) > 0
    WORLD.Barrier()
    if WORLD.rank == 0:
        name = f"{scene}.h5"
        assert_same_datasets(tmp / "one" / name, tmp / "two" / name)
        assert_same_datasets(tmp / "one" / f"{scene}.checkpoint.h5", tmp / "two" / f"{scene}.checkpoint.h5")
        d = datasets(tmp / "two" / name)
        assert d["observables/stress/stress/value"].shape[1:] == (25, 2, 2)
        assert d["contacts/frame_count"].sum() > 10
        if "walls" in case:
            assert d["observables/wall_stress/normal_stress/value"].shape[1:] == (2,)
    WORLD.Barrier()
