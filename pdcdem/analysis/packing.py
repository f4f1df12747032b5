"""Packing measures of a 2D grain state: solid fraction, contacts, coordination, the static
pressure from the contact virial. Pure numpy; the cell is periodic in x (length lx) and, for
a Lees-Edwards cell, in y (length ly, images shifted by `offset` in x).
"""
from __future__ import annotations

import numpy as np


def solid_fraction(radius, area: float) -> float:
    """sum pi R^2 / area (overlaps counted twice: the fraction a pressed pack reports)."""
    return float(np.sum(np.pi * np.asarray(radius, float) ** 2) / area)


def contacts(pos, radius, lx: float, ly: float | None = None, offset: float = 0.0):
    """Touching pairs (i < j): (i, j, branch vector from i to j's nearest image (m, 2),
    overlap R_i + R_j - |branch|). Periodic in x; with ly, periodic in y too, the image
    above shifted by +offset in x (Lees-Edwards). Brute force by blocks: O(n^2)."""
    pos, radius = np.asarray(pos, float), np.asarray(radius, float)
    n = len(pos)
    out_i, out_j, out_b, out_o = [], [], [], []
    block = max(1, 4_000_000 // max(n, 1))
    for a0 in range(0, n, block):
        a = np.arange(a0, min(n, a0 + block))
        d = pos[None, :, :] - pos[a, None, :]  # (block, n, 2): from a to every grain
        if ly is not None:
            k = np.round(d[..., 1] / ly)
            d[..., 1] -= k * ly
            d[..., 0] -= k * offset
        d[..., 0] -= lx * np.round(d[..., 0] / lx)
        dist = np.hypot(d[..., 0], d[..., 1])
        ov = radius[a, None] + radius[None, :] - dist
        ai, bj = np.nonzero((ov > 0) & (np.arange(n)[None, :] > a[:, None]))
        out_i.append(a[ai]), out_j.append(bj), out_b.append(d[ai, bj]), out_o.append(ov[ai, bj])
    cat = (lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape))
    return (cat(out_i, 0).astype(np.int64), cat(out_j, 0).astype(np.int64), cat(out_b, (0, 2)).reshape(-1, 2),
            cat(out_o, 0))


def coordination(i, j, n: int, min_contacts: int = 2):
    """(Z, Z of the load-bearing grains, how many those are): Z = 2 N_c / n; then grains with
    fewer than min_contacts contacts (rattlers) are removed with their contacts, again until
    none is left, and Z is taken over the rest (0 if none)."""
    i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
    z_all = 2.0 * len(i) / n if n else 0.0
    keep = np.ones(n, bool)
    live = np.ones(len(i), bool)
    while True:
        z = np.bincount(i[live], minlength=n) + np.bincount(j[live], minlength=n)
        drop = keep & (z < min_contacts)
        if not drop.any():
            break
        keep &= ~drop
        live &= keep[i] & keep[j]
    n_keep = int(keep.sum())
    return z_all, (2.0 * int(live.sum()) / n_keep if n_keep else 0.0), n_keep


def virial_pressure(branch, force, area: float) -> float:
    """Static pressure of pair forces in 2D [N/m]: P = -(1/(2A)) sum_c f_c . l_c, with l_c
    the branch vector from i to j and f_c the force on j from i (repulsion along l_c gives
    P > 0: compression). Half the trace of the contact stress sum l (x) f / A."""
    branch, force = np.asarray(branch, float).reshape(-1, 2), np.asarray(force, float).reshape(-1, 2)
    return float(np.sum(branch * force) / (2.0 * area))


def linear_spring_forces(branch, overlap, k_n: float):
    """The static force on j from i of a linear normal spring: k_n overlap along the branch."""
    branch = np.asarray(branch, float).reshape(-1, 2)
    length = np.hypot(branch[:, 0], branch[:, 1])
    return (k_n * np.asarray(overlap, float) / np.where(length > 0, length, 1.0))[:, None] * branch


def measures(pos, radius, k_n: float, lx: float, ly: float, periodic_y: bool, offset: float = 0.0) -> dict:
    """Solid fraction, Z, Z without rattlers and the static contact pressure of linear normal
    springs (the grain pairs only: with walls, the pressure is the walls' force per length)."""
    i, j, b, ov = contacts(pos, radius, lx, ly if periodic_y else None, offset)
    z, z_nr, n_nr = coordination(i, j, len(pos))
    return {"solid_fraction": solid_fraction(radius, lx * ly), "coordination": z, "coordination_no_rattlers": z_nr,
            "load_bearing_grains": n_nr, "contacts": len(i),
            "pressure": virial_pressure(b, linear_spring_forces(b, ov, k_n), lx * ly),
            "max_overlap_fraction": float(np.max(ov / np.minimum(radius[i], radius[j]))) if len(i) else 0.0}
