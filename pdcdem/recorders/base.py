"""The recorder interface and its triggers (after HOOMD-blue's writers and triggers).

A recorder is attached to a Simulation and told, after each step whose number its trigger
names, to record. Triggers decide from the step count alone (t = step dt), so every rank
decides the same and a restarted run records at the steps the uninterrupted one does.

    attach(sim)        once, when added (a restart attaches after the state is restored);
                       records now if the trigger fires at the start
    due(step)          whether the trigger names this step
    next_due(step)     the first step after `step` that it names (the Simulation keeps it
                       in `next_step` and compares one integer per step)
    record(sim)        after a due step, on every rank (collective recorders gather here);
                       the Simulation then sets `last_step` and `next_step`
    finish(sim)        at the end of a run (or a stop), on every rank
    loop_due(sim)      the first step after this one at which record() must run in Python:
                       on one rank the compiled step loop (operations/steploop.py) runs the
                       steps before it (default: next_step; a recorder due every step thus
                       keeps the run on the step path, unless the loop takes its per-step
                       part itself: the energy ledger's books, the impact trace)
    name, state_for_checkpoint(), restore(state)
                       recorders with a `name` have their state saved in checkpoints
                       (/recorders/<name>) and restored from them

A new recorder is a subclass in a file of its own: set a trigger, write `record`.
"""
from __future__ import annotations

import math
import sys

import numpy as np

NEVER = sys.maxsize  # a step no run reaches


class Trigger:
    """Names the steps at which a recorder records. Subclasses give `next_due`; `at_start`
    and `at_end` mark the events (attach, finish) that also record."""
    at_start = False
    at_end = False

    def attach(self, sim):
        """Bind to a simulation (time triggers read dt here)."""

    def next_due(self, step: int) -> int:
        """The first step after `step` at which the trigger is due (NEVER if none)."""
        return NEVER

    def due(self, step: int) -> bool:
        return self.next_due(step - 1) == step

    def __or__(self, other: "Trigger") -> "Trigger":
        return Any(self, other)


class Periodic(Trigger):
    """Every `period` steps: at the steps that are multiples of it (step 0 excluded)."""

    def __init__(self, period: int):
        if int(period) < 1:
            raise ValueError(f"Periodic: period = {period} steps, must be >= 1")
        self.period = int(period)

    def next_due(self, step: int) -> int:
        return (step // self.period + 1) * self.period

    def due(self, step: int) -> bool:
        return step > 0 and step % self.period == 0

    def __repr__(self):
        return f"Periodic({self.period})"


class EveryTime(Trigger):
    """Every `interval` seconds of simulated time: the first step at or after each multiple
    k interval (k = 1, 2, ...), i.e. step ceil(k interval / dt) to within 1e-9 of a step.
    An interval shorter than dt makes it due every step."""

    def __init__(self, interval: float):
        if not interval > 0:
            raise ValueError(f"EveryTime: interval = {interval} s, must be > 0")
        self.interval = float(interval)
        self.dt = None

    def attach(self, sim):
        self.dt = sim.dt

    def _step_of(self, k: int) -> int:
        return math.ceil(k * self.interval / self.dt - 1e-9)

    def next_due(self, step: int) -> int:
        # the first multiple whose step lies after `step`; start two multiples below the
        # one at `step` (the steps of the multiples never decrease with k)
        k = max(1, math.floor(step * self.dt / self.interval) - 1)
        while self._step_of(k) <= step:
            k += 1
        return self._step_of(k)

    def __repr__(self):
        return f"EveryTime({self.interval})"


class FromStep(Trigger):
    """Every step from `first` on."""

    def __init__(self, first: int):
        self.first = int(first)

    def next_due(self, step: int) -> int:
        return max(step + 1, self.first)

    def __repr__(self):
        return f"FromStep({self.first})"


class AtStart(Trigger):
    """When the recorder is attached (the start of a run, or of a restarted one)."""
    at_start = True

    def __repr__(self):
        return "AtStart()"


class AtEnd(Trigger):
    """When the run finishes (its last step, or a stop)."""
    at_end = True

    def __repr__(self):
        return "AtEnd()"


class Any(Trigger):
    """Due when any of its triggers is."""

    def __init__(self, *triggers: Trigger):
        self.triggers = tuple(t for tr in triggers for t in (tr.triggers if isinstance(tr, Any) else (tr,)))
        self.at_start = any(t.at_start for t in self.triggers)
        self.at_end = any(t.at_end for t in self.triggers)
        # the triggers that name steps (events name none); with one, its own next_due is
        # this one's: a recorder due every step then pays one call per step, not a min()
        self.stepping = [t for t in self.triggers if type(t).next_due is not Trigger.next_due]
        if len(self.stepping) == 1:
            self.next_due = self.stepping[0].next_due
        elif not self.stepping:
            self.next_due = Trigger().next_due

    def attach(self, sim):
        for t in self.triggers:
            t.attach(sim)

    def next_due(self, step: int) -> int:
        return min([t.next_due(step) for t in self.stepping])

    def due(self, step: int) -> bool:
        return any(t.due(step) for t in self.triggers)

    def __repr__(self):
        return " | ".join(map(repr, self.triggers))


class Recorder:
    """Base of the recorders: holds the trigger and the next step it names. Subclasses
    write `record(sim)`; the defaults record at the start and end events of the trigger (at
    the end only if the last step was not recorded)."""
    name: str | None = None  # checkpoint group; None: nothing to save
    wants_point_forces = False  # the force kernels then keep per-point forces (impact diagnostics)
    wants_contacts = False  # the force kernels then keep the contact log at the steps it is due

    def __init__(self, trigger: Trigger):
        self.trigger = trigger
        self.next_step = NEVER
        self.last_step = None  # the step last recorded

    def attach(self, sim):
        self.trigger.attach(sim)
        self.next_step = self.trigger.next_due(sim.step_count)
        if self.trigger.at_start:
            self.record(sim)
            self.last_step = sim.step_count

    def due(self, step: int) -> bool:
        return self.trigger.due(step)

    def next_due(self, step: int) -> int:
        return self.trigger.next_due(step)

    def record(self, sim):
        raise NotImplementedError(f"{type(self).__name__}.record")

    def loop_due(self, sim) -> int:
        """The first step after the current one at which record(sim) must run in Python (the
        compiled step loop stops before it): the next step the trigger names, and the last
        planned step if the recorder records at the end and reads the contact log (the
        kernels keep it only at steps the step path takes)."""
        if self.wants_contacts and self.trigger.at_end and sim.n_steps > sim.step_count:
            return min(self.next_step, sim.n_steps)
        return self.next_step

    def finish(self, sim):
        if self.trigger.at_end and self.last_step != sim.step_count:
            self.record(sim)
            self.last_step = sim.step_count

    def state_for_checkpoint(self) -> dict:
        """Scalars (equal on every rank: they become attributes) and arrays (rank 0's are
        saved); collective if it reduces anything."""
        return {}

    def restore(self, state: dict):
        """Continue from state_for_checkpoint()'s dict, read back from a checkpoint."""


class Windowed(Recorder):
    """A recorder that samples the run every `output.profile_every` seconds and writes the
    mean of its samples every `output.profile_window` seconds (a sample at that step belongs
    to the window) and at the end (a shorter window, marked incomplete): the profiles and the
    stress. Subclasses set `self.acc` (with reset(), result(), samples) and `self.written`, and
    write `_sample(sim)` and `_write_series(sim, values)`."""

    def __init__(self, sim, output, what: str):
        from ..scene import SceneError
        s = sim.scene
        if s["domain.y_boundary"] == "none":
            raise SceneError(f"{s.source}: output.{what} needs a cell (domain.y_boundary = 'walls' or "
                             "'lees_edwards'): open boundaries have no height to bin")
        self.output = output
        self.every, self.window = s["output.profile_every"], s["output.profile_window"]
        if self.window < self.every:
            raise SceneError(f"{s.source}: output.profile_window = {self.window} s is shorter than "
                             f"output.profile_every = {self.every} s: a window would hold no sample")
        self.sampling, self.windows = EveryTime(self.every), EveryTime(self.window)
        super().__init__(self.sampling | self.windows | AtEnd())
        self.edges = np.linspace(0.0, s["domain.length_y"], s["output.profile_bins"] + 1)
        self.samples = 0  # in the current window, counted on every rank (acc holds sums on rank 0)
        self.last_written = None

    def attach(self, sim):
        super().attach(sim)
        # a recorder that joins mid-run (switched on at a restart) starts at the next multiples
        self.next_sample = self.sampling.next_due(sim.step_count)
        self.next_window = self.windows.next_due(sim.step_count)

    def record(self, sim):
        step = sim.step_count
        if step >= self.next_sample:
            self._sample(sim)
            self.next_sample = self.sampling.next_due(step)
        if step >= self.next_window:
            self._write(sim, complete=True)
            self.acc.reset()
            self.samples = 0
            self.next_window = self.windows.next_due(step)

    def finish(self, sim):
        if self.samples and self.last_written != sim.step_count:
            self._write(sim, complete=False)
        if self.output is not None:  # the queued frames into the file (Output.series)
            self.output.flush()

    def _write(self, sim, complete: bool):
        """The window's result (rank 0; kept in `written`), then the subclass's series of it."""
        self.last_written = sim.step_count
        values = None
        if sim.strips.rank == 0:
            values = dict(self.acc.result(), samples=self.acc.samples, complete=int(complete))
            self.written.append((sim.step_count, sim.t, values))
        if self.output is not None:
            self._write_series(sim, values)  # collective: every rank writes its part (None off rank 0)

    def _sample(self, sim):
        raise NotImplementedError(f"{type(self).__name__}._sample")

    def _write_series(self, sim, values):
        raise NotImplementedError(f"{type(self).__name__}._write_series")
