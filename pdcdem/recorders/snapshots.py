"""Snapshots of every grain in the run's H5MD file (io/h5md.py writes them)."""
from __future__ import annotations

import numpy as np

from ..io.h5md import SNAPSHOT_FIELDS
from .base import AtEnd, AtStart, EveryTime, Recorder, Trigger


class Snapshots(Recorder):
    """A snapshot at the start, every `every` seconds of simulated time (none if 0 or None),
    and at the end. After a restart the file's last frame is the checkpoint's, so nothing is
    written at the start. With `contacts`, every contact of the frame's step goes with it
    (contact_frame: /contacts in the file)."""

    def __init__(self, output, every: float | None, contacts: bool = False):
        self.output, self.every = output, every
        self.periodic = EveryTime(every) if every else Trigger()  # the checkpoints' trigger too
        self.wants_contacts = bool(contacts)  # the force kernels keep the contact log at its steps
        super().__init__(self.periodic | AtStart() | AtEnd())

    def attach(self, sim):
        frames = self.output.frames
        if frames and frames[-1][0] == sim.step_count:  # restarted: the frame is there
            self.trigger.attach(sim)
            self.next_step = self.trigger.next_due(sim.step_count)
            self.last_step = sim.step_count
        else:
            super().attach(sim)

    def record(self, sim):
        g = sim.grains
        fields = {src: getattr(g, src) for src, *_ in SNAPSHOT_FIELDS.values()}
        # grains fold back into the cell only at neighbour-list builds: written folded
        fields["pos"], fields["vel"] = sim.strips.folded(g.pos, g.vel, sim.t)
        self.output.snapshot(sim.step_count, sim.t, fields)
        if self.wants_contacts:
            contact_frame(sim, self.output, fields["pos"])


def contact_frame(sim, output, folded_pos):
    """Collective: this step's contacts into the output's /contacts (io/h5md.py Output.contacts),
    ordered by grain id, then partner as the kernels met them. A frame whose forces were not
    logged (a run stopped early, between the logged steps) writes no contacts."""
    from ..analysis.stress import C_GRAIN, C_NX, C_NY, C_POINT, C_RX, C_RY, contact_table, contacts_of, row_forces
    from .stress import gathered_log
    local = sim.forces.contact_log(sim)
    if local is None:  # the same on every rank: every rank logs at the same steps
        return
    g, rows = sim.grains, local[0]
    # each row's grain centre (folded, as the snapshot's), carried with the rows to rank 0
    order = np.argsort(g.gid, kind="stable")
    at = order[np.searchsorted(g.gid[order], rows[:, C_GRAIN].astype(np.int64))]
    log = gathered_log(sim, extra=folded_pos[at].reshape(len(rows), 2))
    if log is None:
        output.contacts(sim.step_count, sim.t, None)
        return
    centre, log = log[:, -2:], log[:, :-2]
    c = contacts_of(log)
    starts = contact_table(log)[0]
    tables = {"contacts": {"id": c["grain"], "partner": c["partner"], "point": centre[starts] + c["lever"],
                           "normal": c["normal"], "force": c["force"], "fn": c["fn"], "ft": c["ft"],
                           "sliding": c["sliding"]}}
    if sim.dcdem:
        tables["contacts/points"] = {
            "id": log[:, C_GRAIN].astype(np.int64), "partner": log[:, 1].astype(np.int64),
            "index": log[:, C_POINT].astype(np.int64), "point": centre + log[:, [C_RX, C_RY]],
            "normal": log[:, [C_NX, C_NY]], "fn": log[:, 6], "ft": log[:, 7], "weight": log[:, 8],
            "force": row_forces(log), "sliding": log[:, 9]}
    units = {"point": "m", "force": "N", "fn": "N", "ft": "N"}
    attrs = {"contacts": {"definition": CONTACT_DEFINITION}}
    output.contacts(sim.step_count, sim.t, tables, units, attrs)


CONTACT_DEFINITION = (
    "one row per contact seen from grain `id` (each grain pair twice, once from each side; walls: partner -1 "
    "bottom, -2 top); point: where the force acts (DCDEM: the weighted mean of the surface points in contact); "
    "force: the force on `id` [N]; normal: unit vector from id's centre to the point; fn = -force.normal, "
    "ft = force.t with t = (-n_y, n_x); sliding: the share held at the Coulomb limit. contacts/points "
    "(DCDEM): per surface point i of `id` in contact, its position, chord normal, point forces F_n, F_t, weight "
    "alpha_i / sum alpha and force weight (-F_n n + F_t t) on `id`; rows of frame k: frame_start[k] ... + frame_count[k]")
