"""Binned profiles across y (paper Fig. 13; docs/output.md), time-averaged over a window.

Bins: `output.profile_bins` equal strips of the cell height [0, L_y], each the full periodic
length L_x wide. A grain counts in a bin with the exact area of its disk inside the bin
(a disk-strip intersection), so a grain cut by a bin edge is shared, never rounded to one
bin; the part of a disk beyond a wall counts nowhere, and with Lees-Edwards the part beyond
y = L_y (or below 0) counts at the other side, with the image's x velocity (+-gamma_dot L_y).

Per sample, with a_ib the area of grain i in bin b and w_ib = m_i a_ib / (pi R_i^2) its mass
there, each bin accumulates A = sum a, M = sum w, P = sum w v_x, S = sum w spin and
K = sum w |v - V_b|^2, V_b = (sum w v) / M the bin's mean velocity in that sample. A written
profile is the window's ratio of sums:
  velocity_x     = sum P / sum M                          [m/s]   stream-wise velocity
  temperature    = sum K / (2 sum M)                      [m^2/s^2] granular temperature,
                   the mass-weighted velocity variance per degree of freedom (2D)
  solid_fraction = sum A / (samples L_x h)                [-]     exact area fraction
  spin           = sum S / sum M                          [rad/s]
(NaN where a bin saw no grain). Samples are taken at the first step at or after each
multiple of `output.profile_every`; a profile is written at the first step at or after each
multiple of `output.profile_window` (a sample at that step belongs to the window) and at the
end of the run (a shorter window, marked complete = 0). Decided from the step count alone,
so every rank agrees.

The sums run on rank 0 over all grains gathered in global-id order: the same additions in
the same order on any number of ranks, so 1 and 2 ranks give the same bits.
"""
from __future__ import annotations

import math

import numpy as np

QUANTITIES = ("velocity_x", "temperature", "solid_fraction", "spin")
UNITS = {"velocity_x": "m s-1", "temperature": "m2 s-2", "solid_fraction": "", "spin": "rad s-1"}
DEFINITIONS = ("velocity_x = sum(w v_x)/sum(w); temperature = sum(w |v - V_bin|^2)/(2 sum(w)) with V_bin the "
               "bin's mean velocity in each sample; solid_fraction = sum(a)/(samples L_x h); spin = sum(w spin)/sum(w); "
               "a = exact area of a grain's disk in the bin, w = its mass there; sums over grains and the window's samples")
SUMS = ("area", "mass", "momentum_x", "spin", "fluctuation")


def _g(u):
    """r^2 (g(u) + pi/2) is the area of a disk of radius r below the height u r over its centre."""
    u = np.clip(u, -1.0, 1.0)
    return u * np.sqrt(1.0 - u * u) + np.arcsin(u)


def disk_strip_area(yc, r, a, b):
    """Exact area of the disk of centre height yc and radius r between y = a and y = b (a <= b)."""
    return r * r * (_g((b - yc) / r) - _g((a - yc) / r))


def bin_overlaps(y, r, edges):
    """(grain index, bin index, area) of every grain-bin pair with a positive overlap, grains
    in input order, then bins upwards."""
    y, r = np.asarray(y, float), np.asarray(r, float)
    n_bins = len(edges) - 1
    if len(y) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    h = (edges[-1] - edges[0]) / n_bins
    lo = np.floor((y - r - edges[0]) / h).astype(np.int64)
    span = int(math.ceil(2.0 * float(r.max()) / h)) + 2
    b = lo[:, None] + np.arange(span)[None, :]
    valid = (b >= 0) & (b < n_bins)
    bc = np.clip(b, 0, n_bins - 1)
    area = np.where(valid, disk_strip_area(y[:, None], r[:, None], edges[bc], edges[bc + 1]), 0.0)
    keep = area > 0.0
    grain = np.broadcast_to(np.arange(len(y))[:, None], b.shape)
    return grain[keep], b[keep], area[keep]


class ProfileAccumulator:
    """Window sums per bin. `le_velocity`: None for walls, else gamma_dot L_y (y periodic)."""

    def __init__(self, edges, length_x: float, le_velocity: float | None = None):
        self.edges = np.asarray(edges, float)
        self.n_bins = len(self.edges) - 1
        self.length_x, self.le_velocity = float(length_x), le_velocity
        self.reset()

    def reset(self):
        self.sums = {k: np.zeros(self.n_bins) for k in SUMS}
        self.samples = 0

    def add(self, y, vx, vy, spin, mass, radius):
        """One sample of all grains (arrays in global-id order)."""
        y, vx, vy, spin, mass, radius = (np.asarray(a, float) for a in (y, vx, vy, spin, mass, radius))
        if self.le_velocity is not None:  # the parts of disks across the seam, as images
            ly = self.edges[-1] - self.edges[0]
            lo, hi = y - radius < self.edges[0], y + radius > self.edges[-1]
            u = self.le_velocity
            y = np.concatenate([y, y[lo] + ly, y[hi] - ly])
            vx = np.concatenate([vx, vx[lo] + u, vx[hi] - u])
            vy, spin, mass, radius = (np.concatenate([a, a[lo], a[hi]]) for a in (vy, spin, mass, radius))
        i, b, area = bin_overlaps(y, radius, self.edges)
        w = mass[i] * area / (np.pi * radius[i] ** 2)
        n = self.n_bins
        m = np.bincount(b, w, n)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_x = np.bincount(b, w * vx[i], n) / m
            mean_y = np.bincount(b, w * vy[i], n) / m
        dv2 = (vx[i] - mean_x[b]) ** 2 + (vy[i] - mean_y[b]) ** 2
        s = self.sums
        s["area"] += np.bincount(b, area, n)
        s["mass"] += m
        s["momentum_x"] += np.bincount(b, w * vx[i], n)
        s["spin"] += np.bincount(b, w * spin[i], n)
        s["fluctuation"] += np.bincount(b, w * dv2, n)
        self.samples += 1

    def result(self) -> dict:
        s, h = self.sums, (self.edges[-1] - self.edges[0]) / self.n_bins
        with np.errstate(invalid="ignore", divide="ignore"):
            m = np.where(s["mass"] > 0, s["mass"], np.nan)
            return {"velocity_x": s["momentum_x"] / m, "temperature": s["fluctuation"] / (2.0 * m),
                    "solid_fraction": s["area"] / (max(self.samples, 1) * self.length_x * h),
                    "spin": s["spin"] / m}

    def state(self) -> dict:
        return dict(self.sums, samples=self.samples)

    def restore(self, state: dict):
        self.sums = {k: np.array(state[k], float) for k in SUMS}
        self.samples = int(state["samples"])
