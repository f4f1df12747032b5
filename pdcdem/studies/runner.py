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
    wall: float = float("nan")  # seconds, filled in by execute()

    def command(self, out_dir: Path, python: str = "python") -> list[str]:
        args = [python, "-m", "pdcdem", "run", self.scene]
        for key, value in self.overrides.items():
            args += ["--set", f"{key}={_toml(value)}"]
        args += ["-o", str(out_dir)]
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

    def execute(self, runs_dir: Path, log=print) -> Path:
        out = runs_dir / self.label
        out.mkdir(parents=True, exist_ok=True)
        args = self.command(out, sys.executable)
        if self.ranks > 1:
            args = launcher() + args[1:]
        # one thread per rank (the ranks fill the cores); the child imports this very package
        env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
                   PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        log_path = out / "run.log"
        t0 = time.perf_counter()
        with open(log_path, "w") as f:
            f.write(shlex.join(args) + "\n")
            f.flush()
            rc = subprocess.run(args, stdout=f, stderr=subprocess.STDOUT, env=env, cwd=ROOT).returncode
        self.wall = time.perf_counter() - t0
        if rc != 0 or not self.h5(runs_dir).is_file():
            tail = "\n".join(log_path.read_text().splitlines()[-15:])
            raise StudyError(f"run {self.label} failed (exit {rc}): {shlex.join(args)}\n{tail}")
        log(f"  {self.label:28s} {self.wall:7.1f} s wall")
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
