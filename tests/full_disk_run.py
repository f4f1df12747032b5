"""`python -m pdcdem run ARGS...` with the free-space check fooled (it is told of 1 PB free),
so the writes themselves reach a full disk: the failure a check cannot foresee (a quota,
another program filling the disk); the stall watchdog is set to STALL seconds. Run by
tests/test_reliability.py under mpiexec."""
import sys

from pdcdem.__main__ import _parser, run_cli
from pdcdem.io.collective import Disk

STALL = 20.0

args = _parser().parse_args(["run", *sys.argv[1:]])
args.disk = Disk(free=lambda folder: 1 << 50, stall=STALL)
sys.exit(run_cli(args))
