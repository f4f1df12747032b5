"""pdcdem command line.

    python -m pdcdem                          run the default scene (short shear cell)
    python -m pdcdem run SCENE [--set k=v]... [-o OUT]
    python -m pdcdem scenes [--keys [--markdown]]
    python -m pdcdem info

SCENE is a built-in scene name or a .toml file. Under MPI: mpirun -n 2 python -m pdcdem ...
"""
from __future__ import annotations

import argparse
import sys
import time
import traceback
from pathlib import Path

DEFAULT_SCENE = "demo"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m pdcdem", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command")
    run = sub.add_parser("run", help="run a scene")
    run.add_argument("scene", help="built-in scene name or path to a .toml scene file")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scene key, e.g. --set contact.k_n=1e6 (repeatable)")
    run.add_argument("-o", "--out", type=Path, default=None, help="output folder (default out/SCENE)")
    scenes = sub.add_parser("scenes", help="list the built-in scenes, or every scene key")
    scenes.add_argument("--keys", action="store_true", help="list every scene key with unit, default, meaning")
    scenes.add_argument("--markdown", action="store_true", help="with --keys: as the docs/scene-keys.md page")
    sub.add_parser("info", help="versions, MPI library, parallel HDF5, numba cache")
    return p


def cmd_run(args, comm) -> int:
    from . import scene as scn
    from .analysis.impact import ImpactRecorder
    from .io.h5md import Output, Snapshots
    from .simulation import Simulation

    s = scn.load(args.scene, args.overrides)
    sim = Simulation(s, comm)
    out_dir = args.out or Path("out") / s["scene.name"]
    output = Output(out_dir / f"{s['scene.name']}.h5", sim)
    sim.add_recorder(Snapshots(output, s["output.snapshot_every"]))
    impact = None
    if s["output.impact"]:
        impact = ImpactRecorder(s["output.surface_force_time"])
        sim.add_recorder(impact)
    sim.log(f"{s['scene.name']}: {s['scene.method']}, {sim.strips.size} rank(s), dt = {sim.dt:.4g} s "
            f"(t_c/{sim.t_contact / sim.dt:.0f}), {sim.n_steps} steps to t = {s['time.t_end']:g} s")
    t0 = time.perf_counter()
    sim.run()
    wall = time.perf_counter() - t0
    n_grains = int(sim.strips.sum([len(sim.grains)])[0])
    if impact is not None and impact.summary is not None:
        output.observable("impact", impact.traces(), impact.summary)
        if impact.surface is not None:
            output.observable("surface_force", impact.surface)
        for k, v in impact.summary.items():
            sim.log(f"  {k:28s} {v:.6g}")
    sim.log(f"done: {sim.step_count} steps in {wall:.2f} s ({n_grains * sim.step_count / wall:.3g} grain-steps/s); "
            f"output {output.path}")
    return 0


def cmd_scenes(args) -> int:
    from . import scene as scn
    if args.keys:
        if args.markdown:
            print(scn.keys_markdown())
        else:
            for k in scn.SCHEMA:
                default = "derived" if k.default is None else k.default
                print(f"{k.path:34s} [{k.unit}] default {default!r}: {k.doc}")
        return 0
    for name in scn.builtin_names():
        print(f"{name:22s} {scn.load(name)['scene.description']}")
    return 0


def cmd_info() -> int:
    import h5py
    import numba
    import numpy
    from mpi4py import MPI

    from . import __version__
    import os
    print(f"pdcdem {__version__}, Python {sys.version.split()[0]}, numpy {numpy.__version__}, "
          f"numba {numba.__version__}, h5py {h5py.__version__} (HDF5 {h5py.version.hdf5_version})")
    print(f"MPI: {MPI.Get_library_version().splitlines()[0].strip()}; ranks {MPI.COMM_WORLD.Get_size()}")
    print(f"parallel HDF5 (h5py mpio driver): {'yes' if h5py.get_config().mpi else 'no (per-rank files)'}")
    print(f"numba cache: {os.environ.get('NUMBA_CACHE_DIR')}")
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.command is None:
        args = _parser().parse_args(["run", DEFAULT_SCENE])
    if args.command == "scenes":
        return cmd_scenes(args)
    if args.command == "info":
        return cmd_info()

    from mpi4py import MPI
    from .parallel.strips import DecompositionError
    from .scene import SceneError
    from .simulation import SimulationError

    comm = MPI.COMM_WORLD
    prefix = f"pdcdem (rank {comm.Get_rank()}/{comm.Get_size()})" if comm.Get_size() > 1 else "pdcdem"
    try:
        return cmd_run(args, comm)
    except (SceneError, DecompositionError) as e:
        # every rank reads the same scene, so every rank refuses it the same way: no hang
        print(f"{prefix}: error: {e}", file=sys.stderr, flush=True)
        return 2
    except SimulationError as e:  # raised on all ranks together by the collective guard
        print(f"{prefix}: stopped: {e}", file=sys.stderr, flush=True)
        return 3
    except Exception:
        # a failure on one rank only: say where, then end all ranks instead of hanging them
        print(f"{prefix}: unexpected failure:\n{traceback.format_exc()}", file=sys.stderr, flush=True)
        if comm.Get_size() > 1:
            comm.Abort(1)
        return 1


if __name__ == "__main__":
    sys.exit(main())
