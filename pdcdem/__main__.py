"""pdcdem command line.

    python -m pdcdem                          run the default scene (short shear cell)
    python -m pdcdem run SCENE [--set k=v]... [-o OUT] [--overwrite] [--restart OUT/SCENE.checkpoint.h5]
    python -m pdcdem plot OUT/SCENE.h5 [B.h5 ...] [--movie] [--windows K|T0:T1|all]
    python -m pdcdem scenes [--keys [--markdown]]
    python -m pdcdem info
    python -m pdcdem study {paper,...} [ARGS]    e.g. study paper --quick -> docs/paper/
    python -m pdcdem bench [--quick] [--no-lammps] [-o FILE]   -> docs/bench.md (./run bench)

SCENE is a built-in scene name or a .toml file. Under MPI: mpirun -n 2 python -m pdcdem ...
"""
from __future__ import annotations

import argparse
import sys
import time
import traceback
from pathlib import Path
from types import SimpleNamespace

DEFAULT_SCENE = "demo"
TEST_FAULT = "PDCDEM_TEST_FAULT"  # a test hook: see simulation.TestFault
# an output (snapshot, checkpoint) that takes longer than this has stalled (a rank's write
# failed inside a collective HDF5 call, where the ranks then wait for ever): the watchdog
# ends the run (io/collective.py)
STALL_SECONDS = 600.0


def _parser(studies: bool = False) -> argparse.ArgumentParser:
    """studies: also the study sub-commands (importing every study module costs ~0.3 s of
    start-up, so only a `study` command pays it)."""
    p = argparse.ArgumentParser(prog="python -m pdcdem", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command")
    run = sub.add_parser("run", help="run a scene")
    run.add_argument("scene", help="built-in scene name or path to a .toml scene file")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scene key, e.g. --set contact.k_n=1e6 (repeatable)")
    run.add_argument("-o", "--out", type=Path, default=None, help="output folder (default out/SCENE)")
    run.add_argument("--overwrite", action="store_true",
                     help="replace the results of an earlier run in the output folder (else refused)")
    run.add_argument("--restart", type=Path, default=None, metavar="FILE",
                     help="continue from a checkpoint (OUT/SCENE.checkpoint.h5), appending to its snapshot file")
    run.add_argument("--new-snapshots", action="store_true",
                     help="with --restart: start a new snapshot file if the checkpoint's is missing (else refused)")
    plot = sub.add_parser("plot", help="PNG figures (snapshot, profiles, impact forces) of an output file")
    plot.add_argument("file", type=Path, nargs="+",
                      help="output files, e.g. out/shear_cell/shear_cell.h5; two or more (DEM and DCDEM) are "
                           "also drawn together on common axes")
    plot.add_argument("-o", "--out", type=Path, default=None, help="folder for the figures (default: the file's)")
    plot.add_argument("--movie", action="store_true", help="also an animation of the snapshots (GIF; MP4 with ffmpeg)")
    plot.add_argument("--windows", default=None, metavar="K|T0:T1|all",
                      help="profile windows to average: the last K complete windows, those ending between T0 and "
                           "T1 s, or all (default: the complete windows of the second half of the run)")
    scenes = sub.add_parser("scenes", help="list the built-in scenes, or every scene key")
    scenes.add_argument("--keys", action="store_true", help="list every scene key with unit, default, meaning")
    scenes.add_argument("--markdown", action="store_true", help="with --keys: as the docs/scene-keys.md page")
    sub.add_parser("info", help="versions, MPI library, parallel HDF5, numba cache")
    sub.add_parser("bench", help="benchmark DEM/DCDEM (and LAMMPS) -> docs/bench.md; bench --help", add_help=False)
    study = sub.add_parser("study", help="a study: its runs and a generated report, e.g. study paper --quick")
    if studies:
        from .studies import add_parsers
        add_parsers(study)
    return p


def prepare_run(args, comm) -> SimpleNamespace:
    """The simulation and its recorders, as the scene declares them; with --restart, the
    state, the recorders and the output file continue from the checkpoint. The output is
    locked (io/lock.py) before anything is written; `release_run` unlocks it."""
    import os

    from . import scene as scn
    from .io.checkpoint import CheckpointError, check_state, read_checkpoint
    from .io.collective import Disk
    from .io.lock import claim_output
    from .parallel.consensus import on_root
    from .simulation import Simulation, TestFault

    s = scn.load(args.scene, args.overrides)
    scn.check_memory(s, comm.Get_size())  # before the arrays are made
    # the failure tests' hook for a run under mpiexec (tests/test_strips.py): RANK:STEP:nan|raise
    fault = os.environ.get(TEST_FAULT)
    ckpt = None
    restart = getattr(args, "restart", None)
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise scn.SceneError(f"-o {args.out} is a file: give -o a folder (new or existing)")
    if restart and args.out is not None:
        raise scn.SceneError("--restart continues the output next to the checkpoint: leave out -o")
    # a prepared start (a compressed pack, a file) is not made again for a restart: the
    # checkpoint's grains are the start (the restore then sets the state as it was)
    start = None
    if restart:
        ckpt = read_checkpoint(restart, s)
        if s["initial.kind"] in ("compressed_pack", "file"):
            start = initial_from_checkpoint(ckpt)
    sim = Simulation(s, comm, initial=start, fault=TestFault.parse(fault) if fault else None)
    for note in s.notes:
        sim.log(f"warning: {note}")
    if restart:
        if sim.dt != ckpt.dt:
            raise CheckpointError(f"{ckpt.path}: written with dt = {ckpt.dt!r} s, this scene gives dt = {sim.dt!r} s")
        if Path(ckpt.snapshot_file).name != ckpt.snapshot_file:
            raise CheckpointError(f"{ckpt.path}: its snapshot file name {ckpt.snapshot_file!r} is not a file name "
                                  "in its folder; the checkpoint is corrupt")
        check_state(ckpt, sim)
        path = ckpt.path.parent / ckpt.snapshot_file
    else:
        path = (args.out or Path("out") / s["scene.name"]) / f"{s['scene.name']}.h5"
    held = []

    def claim():
        held.append(claim_output(path, fresh=ckpt is None, overwrite=getattr(args, "overwrite", False),
                                 new_snapshots=getattr(args, "new_snapshots", False)))
        return held[-1].note

    note = on_root(comm, claim)  # every rank gets rank 0's verdict (and raises its error)
    lock = held[0] if held else None
    try:
        if note:
            sim.log(note)
        return _assemble(sim, s, ckpt, path, lock, getattr(args, "disk", None) or Disk(stall=STALL_SECONDS))
    except BaseException:
        if lock is not None:
            lock.release()
        raise


def initial_from_checkpoint(ckpt):
    """The free grains of a checkpoint (finite mass: not a rough wall's grains, which the
    scene glues again) as an InitialState, in global-id order."""
    import numpy as np

    from .initial import InitialState
    g = ckpt.grains
    free = np.isfinite(g["mass"])
    return InitialState(g["pos"][free], g["vel"][free], g["radius"][free], g["angle"][free], g["spin"][free],
                        info={"restart": str(ckpt.path)})


def _assemble(sim, s, ckpt, path, lock, disk) -> SimpleNamespace:
    """prepare_run's recorders, once the output is claimed. disk: free space and stall
    watchdog of the outputs (io/collective.Disk; a test's may overstate the space)."""
    from .io.h5md import Output
    from .recorders import Checkpoints, Snapshots
    if ckpt is not None:
        sim.restore(ckpt)
        if "energy" in ckpt.recorders:  # the energy ledger's books continue (else they restart here)
            sim.ledger.restore(ckpt.recorders["energy"])
    output = Output.of(sim, path, resume_step=None if ckpt is None else ckpt.step, disk=disk)
    snapshots = Snapshots(output, s["output.snapshot_every"], contacts=s["output.contacts"])
    sim.add_recorder(snapshots)
    impact = None
    if s["output.profiles"]:
        from .recorders import Profiles
        profiles = Profiles(sim, output)
        if ckpt is not None and "profiles" in ckpt.recorders:
            profiles.restore(ckpt.recorders["profiles"])
        sim.add_recorder(profiles)
    if s["output.stress"]:
        from .recorders import Stress
        stress = Stress(sim, output)
        if ckpt is not None and "stress" in ckpt.recorders:
            stress.restore(ckpt.recorders["stress"])
        sim.add_recorder(stress)
    if s["output.impact"]:
        from .recorders import ImpactRecorder
        impact = ImpactRecorder(s["output.surface_force_time"])
        sim.add_recorder(impact)
    checkpoints = Checkpoints(output, snapshots)  # last: it saves the other recorders' state
    sim.add_recorder(checkpoints)
    return SimpleNamespace(sim=sim, output=output, impact=impact, checkpoints=checkpoints, restart=ckpt,
                           snapshots=snapshots, lock=lock)


def release_run(run):
    """Drop the output's lock (rank 0; the end of a run, however it ends)."""
    if getattr(run, "lock", None) is not None:
        run.lock.release()


def write_energy(run):
    """Collective: the energy ledger's time series and summary -> /observables/energy."""
    from .recorders.energy import UNITS, __doc__ as definition
    ledger, rank0 = run.sim.ledger, run.sim.strips.rank == 0
    run.output.observable("energy", ledger.series() if rank0 else None,
                          dict(ledger.summary(), definition=definition) if rank0 else None, units=UNITS)


def finish_run(run):
    """Collective: the rank-0 results that go in the file after the run."""
    impact = run.impact
    if impact is not None:
        summary = impact.summary  # rank 0 only
        run.output.observable("impact", impact.traces() if summary is not None else None, summary)
        run.output.observable("surface_force", impact.surface)
        for k, v in (summary or {}).items():
            run.sim.log(f"  {k:28s} {v:.6g}")
    write_energy(run)
    release_run(run)
    led = run.sim.ledger
    run.sim.log(f"  energy balance error {led.relative_error:+.2e} of E0 + wall work in (largest "
                f"{led.max_relative_error:.2e}); /observables/energy")


# SIGTERM (a scheduler's time limit) and SIGINT (Ctrl-C): every rank stops after the same
# step, writes a final snapshot and checkpoint, and exits 0. Caught from the start of `main`,
# before MPI and the run are set up: a signal that comes while the run is being built stops it
# after one step. A second SIGINT ends the run at once (KeyboardInterrupt; under MPI every rank
# is ended with it, none left waiting), keeping the last checkpoint. A signal that comes once the
# run has ended (a scheduler's warning racing the run's own end) is ignored until the process
# exits: the run is complete and exits 0, rather than being killed while it shuts down.
_TERM = SimpleNamespace(seen=None, at=0.0, sim=None, done=False, previous={})


def _on_signal(signum, frame):
    import signal
    if _TERM.done:
        return
    name = signal.Signals(signum).name
    # a second Ctrl-C forces the end; one that follows within a second is the same Ctrl-C
    # delivered twice (by the terminal and again by a launcher that forwards it)
    if signum == signal.SIGINT and _TERM.seen is not None and time.monotonic() - _TERM.at > 1.0:
        raise KeyboardInterrupt
    if _TERM.seen is None:
        _TERM.seen, _TERM.at = name, time.monotonic()
    if _TERM.sim is not None:
        _TERM.sim.request_stop()


def _catch_term(on: bool):
    import signal
    import threading
    if threading.current_thread() is threading.main_thread():  # (signal.signal's rule)
        for sig in (signal.SIGTERM, signal.SIGINT):
            if on:
                _TERM.previous[sig] = signal.signal(sig, _on_signal)
            elif _TERM.previous.get(sig) is not None:
                signal.signal(sig, _TERM.previous.pop(sig))
    _TERM.seen, _TERM.sim, _TERM.done = None, None, False


def _continue_command(args, checkpoint) -> str:
    """The command that continues this run: the same scene and --set overrides, from `checkpoint`."""
    import shlex
    words = ["python", "-m", "pdcdem", "run", str(args.scene)]
    for item in args.overrides:
        words += ["--set", item]
    return shlex.join(words + ["--restart", str(checkpoint)])


def cmd_run(args, comm) -> int:
    from .io.collective import NoSpace
    from .simulation import SimulationError
    run = None
    try:
        run = prepare_run(args, comm)
        sim, s = run.sim, run.sim.scene
        _TERM.sim = sim
        if _TERM.seen:
            sim.request_stop()
        start = f" from step {sim.step_count} ({run.restart.path})" if run.restart else ""
        sim.log(f"{s['scene.name']}: {s['scene.method']}, {sim.strips.size} rank(s), dt = {sim.dt:.4g} s "
                f"(t_c/{sim.t_contact / sim.dt:.0f}), {sim.n_steps} steps to t = {s['time.t_end']:g} s{start}")
        t0 = time.perf_counter()
        first = sim.step_count
        try:
            sim.run()
        except SimulationError:
            # the guard stopped every rank at the same step: keep the state it stopped on
            run.snapshots.finish(sim)
            write_energy(run)
            sim.log(f"guard stop: final snapshot (step {sim.step_count}) and energy ledger in {run.output.path}")
            raise
        wall = time.perf_counter() - t0
        finish_run(run)
    except NoSpace as e:  # refused on every rank before writing: say how to continue
        ck = run.checkpoints if run is not None else None
        if ck is not None and ck.last_step is not None:
            e.args = (f"{e}; to continue from the last checkpoint (step {ck.last_step}), free some space and run: "
                      f"{_continue_command(args, ck.path)}",)
        raise
    finally:
        signal_seen = _TERM.seen
        _TERM.sim, _TERM.done = None, True
        if run is not None:
            release_run(run)
    n_grains = int(sim.strips.sum([len(sim.grains)])[0])
    steps = sim.step_count - first
    sim.log(f"done: {steps} steps in {wall:.2f} s ({n_grains * steps / max(wall, 1e-9):.3g} grain-steps/s; "
            f"snapshots {run.output.seconds:.2f} s, checkpoints {run.checkpoints.seconds:.2f} s); "
            f"output {run.output.path}")
    if sim.stop_requested:
        why = signal_seen or "a signal to another rank"
        sim.log(f"stopped on request ({why}) at step {sim.step_count} (t = {sim.t:.6g} s): final "
                f"snapshot and checkpoint written; continue with: {_continue_command(args, run.checkpoints.path)}")
    return 0


def cmd_plot(args) -> int:
    from .plot import plot_files
    for path in plot_files(args.file, out_dir=args.out, movie=args.movie, windows=args.windows):
        print(f"wrote {path}")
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
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["bench"]:  # its own options (pdcdem/bench.py); one process, runs its own ranks
        from .bench import main as bench_main
        return bench_main(argv[1:])
    args = _parser(studies=argv[:1] == ["study"]).parse_args(argv)
    if args.command is None:
        args = _parser().parse_args(["run", DEFAULT_SCENE])
    if args.command == "scenes":
        return cmd_scenes(args)
    if args.command == "info":
        return cmd_info()
    if args.command == "study":  # one process: a study launches its own (multi-rank) runs
        from .studies import run_study
        return run_study(args)
    if args.command == "plot":
        try:
            return cmd_plot(args)
        except (OSError, KeyError, ValueError) as e:
            print(f"pdcdem plot: error: {e}", file=sys.stderr, flush=True)
            return 2
    return run_cli(args)


def run_cli(args) -> int:
    """`run`, with every error turned into a message and an exit code (on every rank)."""
    _catch_term(True)
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    prefix = f"pdcdem (rank {comm.Get_rank()}/{comm.Get_size()})" if comm.Get_size() > 1 else "pdcdem"
    try:
        return _run_cli(args, comm, prefix)
    finally:
        # `python -m pdcdem` ignores a SIGTERM from here until the process has exited (MPI_Finalize
        # included; at interpreter exit Python resets its own handlers but keeps SIG_IGN); a
        # caller in the same process gets its own handlers back
        if __name__ == "__main__":
            import signal
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
        else:
            _catch_term(False)


def _run_cli(args, comm, prefix) -> int:
    from .io.checkpoint import CheckpointError
    from .io.collective import NoSpace, WriteFailed
    from .io.h5md import OutputError
    from .io.lock import LockError
    from .parallel.strips import DecompositionError
    from .scene import SceneError
    from .simulation import SimulationError
    try:
        return cmd_run(args, comm)
    except (SceneError, DecompositionError, CheckpointError, OutputError, LockError, NoSpace) as e:
        # every rank reads the same scene (and checkpoint), and takes rank 0's verdict on the
        # output folder and its free space, so every rank refuses the same way: no hang
        _say(f"{prefix}: error: {e}")
        return 2
    except SimulationError as e:  # raised on all ranks together by the collective guard
        _say(f"{prefix}: stopped: {e}")
        return 3
    except WriteFailed as e:
        # a write failed on this rank: the others may wait in a collective HDF5 call for ever,
        # and HDF5's state is undefined after a failed flush (its exit handlers would write
        # again and crash), so end every rank now; the checkpoint before this one is intact
        _say(f"{prefix}: error: {e}; the run is ended on every rank, the last complete checkpoint is kept")
        _end_now(comm, 2)
    except KeyboardInterrupt:  # a second Ctrl-C: no final checkpoint, no rank left behind
        _say(f"{prefix}: interrupted twice: ended at once, the last checkpoint is kept")
        if comm.Get_size() > 1:
            _end_now(comm, 130)
        return 130
    except Exception:
        # a failure on one rank only: say where, then end all ranks instead of hanging them
        _say(f"{prefix}: unexpected failure:\n{traceback.format_exc()}")
        if comm.Get_size() > 1:
            _end_now(comm, 1)
        return 1


def _say(text: str):
    """One line to stderr in one write: under MPI the ranks' lines then never run together."""
    sys.stderr.write(text + "\n")
    sys.stderr.flush()


def _end_now(comm, code: int):
    """End this process and, under MPI, every rank (MPI_Abort), after the message is out."""
    import os
    sys.stdout.flush()
    sys.stderr.flush()
    if comm.Get_size() > 1:
        # MPI_Abort ends the job at once, and the launcher can drop output still in its pipes
        # (seen once in ~100 runs, under load): give it a moment to forward the message
        time.sleep(0.5)
        comm.Abort(code)
    os._exit(code)


if __name__ == "__main__":
    sys.exit(main())
