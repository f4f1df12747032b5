"""Runs of `python -m pdcdem run` launched by a study, one subprocess each.

A study drives the code the way a user does: every run is a command line (shown in the
report, so any number can be reproduced by hand) that writes its HDF5 file through the
code's own output layer, which the study then reads back. Multi-rank runs go through the
launcher `./run setup` recorded next to the interpreter (`.venv/pdcdem-mpiexec`).
"""
from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]  # the folder holding the pdcdem package
SEGMENT, WALL = "# pdcdem study: run", "# pdcdem study: wall"  # lines the study adds to a run's log
STOPPED = "stopped on request"  # what `pdcdem run` prints when a SIGTERM ended it early


def cpu_model() -> str:
    """The processor's model name (Linux /proc/cpuinfo), for the machine line of a report."""
    import platform
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


class StudyError(RuntimeError):
    """A run of a study failed; the message carries the command and the end of its log."""


def launcher() -> list[str]:
    """The MPI launcher: $PDCDEM_MPIEXEC, else the one ./run setup recorded, else mpiexec."""
    if os.environ.get("PDCDEM_MPIEXEC"):
        return shlex.split(os.environ["PDCDEM_MPIEXEC"])
    recorded = Path(sys.prefix) / "pdcdem-mpiexec"
    if recorded.is_file() and recorded.read_text().strip():
        return shlex.split(recorded.read_text().strip())
    found = shutil.which("mpiexec") or shutil.which("mpirun")
    if found is None:
        raise StudyError("no MPI launcher: run ./run setup, or set PDCDEM_MPIEXEC")
    return [found]


@dataclass
class Run:
    """One `pdcdem run SCENE --set k=v ... -o DIR` on `ranks` ranks, written to DIR/SCENE.h5."""
    label: str
    scene: str
    overrides: dict = field(default_factory=dict)
    ranks: int = 1
    wall: float = float("nan")  # seconds over all segments, filled in by execute()
    segments: int = 0

    def command(self, out_dir: Path, python: str = "python", restart: Path | None = None) -> list[str]:
        args = [python, "-m", "pdcdem", "run", self.scene]
        for key, value in self.overrides.items():
            args += ["--set", f"{key}={_toml(value)}"]
        # a study's run replaces its own earlier results (the command line refuses that unasked)
        args += ["--restart", str(restart)] if restart else ["-o", str(out_dir), "--overwrite"]
        if self.ranks > 1:
            args = ["mpiexec", "-n", str(self.ranks)] + args
        return args

    def shown(self, out_dir: Path) -> str:
        """The command as a user types it (generic launcher and interpreter names)."""
        return shlex.join(self.command(out_dir))

    def h5(self, runs_dir: Path) -> Path:
        return runs_dir / self.label / f"{self.scene_name}.h5"

    @property
    def scene_name(self) -> str:
        return self.overrides.get("scene.name", self.scene)

    def checkpoint(self, runs_dir: Path) -> Path:
        return runs_dir / self.label / f"{self.scene_name}.checkpoint.h5"

    def stopped(self, runs_dir: Path) -> str:
        """The 'stopped on request' line of the run's last segment (SIGTERM), or ''."""
        log = runs_dir / self.label / "run.log"
        lines = log.read_text().splitlines() if log.is_file() else []
        last = [i for i, line in enumerate(lines) if line.startswith(SEGMENT)]
        return next((line for line in lines[last[-1] if last else 0:] if STOPPED in line), "")

    def walls(self, runs_dir: Path) -> list[float]:
        """Wall-clock seconds of each segment of the run (a restart adds one); a segment the
        study did not time (its process was killed) counts the run's own 'done: ... in X s'."""
        log = runs_dir / self.label / "run.log"
        walls, pending = [], None
        for line in log.read_text().splitlines() if log.is_file() else []:
            if line.startswith(WALL):
                walls.append(float(line[len(WALL):].split()[0]))
                pending = None
            elif line.startswith("done: ") and " steps in " in line:
                if pending is not None:
                    walls.append(pending)
                pending = float(line.split(" steps in ")[1].split()[0])
            elif line.startswith(SEGMENT) and pending is not None:
                walls.append(pending)
                pending = None
        return walls + ([pending] if pending is not None else [])

    def execute(self, runs_dir: Path, log=print, resume: bool = False) -> Path:
        """Run it; with `resume`, a run stopped by a SIGTERM continues from its checkpoint.
        A run that stops before its end (SIGTERM) raises StudyError: it is not a result."""
        out = runs_dir / self.label
        out.mkdir(parents=True, exist_ok=True)
        restart = resume and self.h5(runs_dir).is_file() and self.checkpoint(runs_dir).is_file() \
            and bool(self.stopped(runs_dir))
        args = self.command(out, sys.executable, self.checkpoint(runs_dir) if restart else None)
        if self.ranks > 1:
            args = launcher() + args[1:]
        # one thread per rank (the ranks fill the cores); the child imports this very package
        env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
                   PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        log_path = out / "run.log"
        t0 = time.perf_counter()
        with open(log_path, "a" if restart else "w") as f:
            f.write(f"{SEGMENT} {shlex.join(args)}\n")
            f.flush()
            rc = subprocess.run(args, stdout=f, stderr=subprocess.STDOUT, env=env, cwd=ROOT).returncode
            f.write(f"{WALL} {time.perf_counter() - t0:.3f} s\n")
        self.wall = sum(self.walls(runs_dir))
        self.segments = len(self.walls(runs_dir))
        if rc != 0 or not self.h5(runs_dir).is_file():
            tail = "\n".join(log_path.read_text().splitlines()[-15:])
            raise StudyError(f"run {self.label} failed (exit {rc}): {shlex.join(args)}\n{tail}")
        if self.stopped(runs_dir):
            raise StudyError(f"run {self.label} was stopped before its end: {self.stopped(runs_dir).strip()}\n"
                             "(a SIGTERM); run the study again with --resume to continue it from its checkpoint")
        log(f"  {self.label:28s} {self.wall:7.1f} s wall" + (f" ({self.segments} segments)" if restart else ""))
        return self.h5(runs_dir)


def _toml(value) -> str:
    """A scene value in TOML syntax for --set."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value if value.replace("_", "").isalnum() else f'"{value}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)
