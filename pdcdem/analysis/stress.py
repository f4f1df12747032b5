"""The stress tensor and the contact network per y bin and for the cell (pure numpy).

Sign and units. Stresses are 2D, force per unit length [N m-1] (a 2D grain's force per
metre of line in the plane; the forces are those of the run's grains, of the thickness its
mass model gives), and compressive positive: sigma = -(Cauchy stress), so the force per
length of the grains on a wall with outward normal n (out of the grains) is sigma . n. In
components sigma[i, j], i the force component and j the lever (branch) component:

  kinetic  sigma_k[i, j] = (1 / A) sum_grains m v'_i v'_j, v' = v - V_bin, V_bin the bin's
           mass-weighted mean velocity over the window (not per sample: the bin-scale
           fluctuations of the mean, a cluster moving up slower than the bin, carry momentum
           too, and momentum balance across the bins needs them), each grain shared between
           bins by the exact area of its disk in each (analysis/profiles.py's weights);
  contact  sigma_c[i, j] = -(1 / A) sum_grains sum_contacts f_i r_j, f the force on the
           grain at the point grain centre + r (every row of the contact log,
           physics/bundles.py LOG_COLUMNS: one per DEM contact, one per DCDEM surface point
           in contact, weighted by its share of the contact). For a DEM pair the two sides
           add up to f_B (x) l, the force on B times the branch vector l = x_B - x_A; for
           DCDEM each point force counts at the point where it acts, so the antisymmetric
           part (the couples of the distributed contacts) survives.

Coarse-graining (the contact part): each row's lever segment, from the grain's centre to
the point where its force acts, is shared between the bins in proportion to the length of
the segment in each (its y extent; a horizontal segment goes whole to its bin). For a DEM
pair the two half-branches make up the line of centres, so this is the line-of-centres
split (the Weinhart/Goldhirsch coarse-graining with a top-hat kernel of the bin's height,
in the limit of a kernel width that is small against nothing: exact momentum balance across
bin edges, no kernel width to choose, and the same cost as a per-grain sum). A segment
beyond a wall counts nowhere; with Lees-Edwards the part beyond y = L_y (or below 0) counts
at the other side. Bin area A = L_x h; cell area L_x L_y.

Under the Lees-Edwards barostat (operations/barostat.py) the cell's height L_y(t) moves and
the grains' y follow it affinely: the bins then follow the cell too, bin k covering
[k, k + 1] L_y(t) / n at each sample (the edges written, `y_edges`, are those of the start's
height, H_0), and each sample's sums are taken over the bins' area at that sample, L_x L_y(t)
/ n (accumulated as the sample's sum times H_0 / L_y(t), then divided by the area at H_0).
The window's mean height is `cell_height`; the shear rate is the velocity's slope over y at
that height. With walls, or a fixed-height Lees-Edwards cell, the factor is 1.

Derived, per bin and for the cell (time averages: sums over the window's samples first):
  pressure P          = (sigma_xx + sigma_yy) / 2
  shear_stress tau    = -(sigma_xy + sigma_yx) / 2 (positive when it resists a positive
                        shear rate du_x/dy: the top wall moving to +x)
  stress_symmetric    = (sigma + sigma^T) / 2
  antisymmetric       = (sigma_xy - sigma_yx) / 2 = (1 / 2A) sum (r x f): the torques of
                        the contact forces about their grains' centres (zero in the mean
                        of a steady flow; DCDEM's distributed contacts can leave a part)
  mu_eff              = tau / P
  shear_rate          = d velocity_x / dy (central differences of the bins' mean velocity;
                        the cell's: the least-squares slope over the bins)
  inertial_number I   = |shear_rate| d sqrt(rho / P), d the mean grain diameter and rho the
                        grains' material areal density m / (pi R^2) (mean over grains), so
                        that rho / P is in s2 m-2 like P's force per length
  solid_fraction phi  = the grains' area in the bin (each disk's exact area in it) over the
                        bin's area; the cell's: the sum over the bins over their area (with
                        walls the bins span the start's height, not the wall lines')
  coordination Z      = contacts per grain (grain and wall contacts; area-weighted per bin)
  coordination_2      = Z of the grains with at least two contacts (rattlers removed)
  sliding_fraction    = the share of contacts held at the Coulomb limit (DCDEM: each
                        contact's points weighted by their share), contacts binned by their
                        contact point
  fabric              = <n (x) n> over contacts, n the unit vector from the grain's centre
                        towards its contact point (DCDEM: the weighted mean point)

All sums run on rank 0 over rows ordered by global id (grains) and by grain then kernel
order (contacts): the same additions in the same order on any number of ranks.
"""
from __future__ import annotations

import math

import numpy as np

from .profiles import bin_overlaps

# contact-log columns (physics/bundles.py LOG_COLUMNS)
C_GRAIN, C_PARTNER, C_RX, C_RY, C_NX, C_NY, C_FN, C_FT, C_W, C_SLIDING, C_POINT = range(11)

BIN_TENSORS = ("stress", "stress_symmetric", "stress_kinetic", "stress_contact", "fabric")
BIN_SCALARS = ("pressure", "shear_stress", "antisymmetric", "mu_eff", "velocity_x", "shear_rate",
               "inertial_number", "solid_fraction", "coordination", "coordination_2", "sliding_fraction")
UNITS = {"stress": "N m-1", "stress_symmetric": "N m-1", "stress_kinetic": "N m-1", "stress_contact": "N m-1", "fabric": "",
         "pressure": "N m-1", "shear_stress": "N m-1", "antisymmetric": "N m-1", "mu_eff": "",
         "velocity_x": "m s-1", "shear_rate": "s-1", "inertial_number": "", "solid_fraction": "", "coordination": "",
         "coordination_2": "", "sliding_fraction": ""}
DEFINITIONS = ("compressive-positive 2D stress [N/m], sigma[i, j] with i the force and j the lever component; "
               "kinetic = sum m v' v' / A about the bin's mean velocity over the window; contact = -sum f r / A over the "
               "contact log's rows (f the force on a grain at its centre + r), each lever segment shared between bins "
               "by its length in each (line-of-centres split); P = tr/2, shear_stress = -(s_xy + s_yx)/2, "
               "antisymmetric = (s_xy - s_yx)/2, mu_eff = shear_stress/P, I = |shear_rate| d sqrt(rho/P) with d the mean "
               "diameter and rho = m/(pi R^2) averaged over grains; Z per grain incl. wall contacts, coordination_2 over "
               "grains with >= 2 contacts; fabric = <n n>; solid_fraction = grain area in the bin / bin area; cell values: "
               "the same over the whole cell; sums over the window's samples; under the Lees-Edwards barostat the bins "
               "follow the cell's height (bin k = [k, k+1] L_y(t)/n, each sample over its own bin area; y_edges are the "
               "start's, cell_height the window's mean L_y)")
SUMS = ("mass", "momentum_x", "momentum_y", "kinetic", "contact", "area", "z_area", "z2_area", "z2_zarea", "n_contacts",
        "sliding", "fabric")
CELL_SUMS = ("contact", "grains", "z", "grains_2", "z_2", "n_contacts", "sliding", "fabric", "height")
WALL_QUANTITIES = ("normal_stress", "shear_stress", "force", "force_free_side", "height", "velocity_x", "velocity_y")
WALL_UNITS = {"normal_stress": "N m-1", "shear_stress": "N m-1", "force": "N", "force_free_side": "N", "height": "m",
              "velocity_x": "m s-1", "velocity_y": "m s-1"}


def row_forces(log: np.ndarray) -> np.ndarray:
    """(n, 2) force on the grain of each row: w (-F_n n + F_t t), t = (-n_y, n_x)."""
    w, fn, ft = log[:, C_W], log[:, C_FN], log[:, C_FT]
    nx, ny = log[:, C_NX], log[:, C_NY]
    return np.stack([w * (-fn * nx - ft * ny), w * (-fn * ny + ft * nx)], axis=1)


def row_tensors(log: np.ndarray) -> np.ndarray:
    """(n, 2, 2) -f_i r_j of each row (its contact-stress moment, before the area)."""
    f = row_forces(log)
    r = log[:, [C_RX, C_RY]]
    return -f[:, :, None] * r[:, None, :]


def segment_fractions(y0, y1, edges):
    """(row, bin, fraction) of every segment [y0, y1] (in y) in every bin it crosses, the
    fraction its length in the bin over its whole length; a segment of no y extent counts
    whole in the bin of y0 (a point at an edge to the bin above it, at the top edge to the
    top bin). Parts outside [edges[0], edges[-1]] count nowhere."""
    y0, y1 = np.asarray(y0, float), np.asarray(y1, float)
    n_bins = len(edges) - 1
    if len(y0) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    lo, hi = np.minimum(y0, y1), np.maximum(y0, y1)
    h = (edges[-1] - edges[0]) / n_bins
    first = np.floor((lo - edges[0]) / h).astype(np.int64)
    span = int(math.ceil(float((hi - lo).max()) / h)) + 2
    b = first[:, None] + np.arange(span)[None, :]
    valid = (b >= 0) & (b < n_bins)
    bc = np.clip(b, 0, n_bins - 1)
    length = hi - lo
    flat = length == 0.0
    inside = np.minimum(hi[:, None], edges[bc + 1]) - np.maximum(lo[:, None], edges[bc])
    frac = np.clip(inside, 0.0, None) / np.where(flat, 1.0, length)[:, None]
    keep = valid & (frac > 0.0) & ~flat[:, None]
    row = np.broadcast_to(np.arange(len(y0))[:, None], b.shape)
    # points (no y extent): whole in the bin holding y0, the top edge in the top bin
    pts = np.flatnonzero(flat & (lo >= edges[0]) & (lo <= edges[-1]))
    point_bin = np.clip(np.floor((lo[pts] - edges[0]) / h).astype(np.int64), 0, n_bins - 1)
    return (np.concatenate([row[keep], pts]), np.concatenate([b[keep], point_bin]),
            np.concatenate([frac[keep], np.ones(len(pts))]))


def contact_table(log: np.ndarray):
    """The contacts of the log (a contact: consecutive rows of one grain and partner; DCDEM
    has one row per surface point): (first row of each contact, contact index of each row)."""
    if len(log) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    new = np.ones(len(log), bool)
    new[1:] = (log[1:, C_GRAIN] != log[:-1, C_GRAIN]) | (log[1:, C_PARTNER] != log[:-1, C_PARTNER])
    return np.flatnonzero(new), np.cumsum(new) - 1


def contacts_of(log: np.ndarray) -> dict:
    """Per contact (from its grain's side): grain, partner, lever to the weighted mean point,
    force on the grain, F_n and F_t along that lever's direction, weighted sliding share."""
    starts, which = contact_table(log)
    n = len(starts)
    f = row_forces(log)
    w = log[:, C_W]
    lever = np.stack([np.bincount(which, w * log[:, C_RX], n), np.bincount(which, w * log[:, C_RY], n)], 1) \
        if n else np.zeros((0, 2))
    force = np.stack([np.bincount(which, f[:, 0], n), np.bincount(which, f[:, 1], n)], 1) if n else np.zeros((0, 2))
    length = np.hypot(lever[:, 0], lever[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = lever / np.where(length > 0, length, np.nan)[:, None]
    fn = -(force * normal).sum(1)
    ft = force[:, 1] * normal[:, 0] - force[:, 0] * normal[:, 1]
    return {"grain": log[starts, C_GRAIN].astype(np.int64), "partner": log[starts, C_PARTNER].astype(np.int64),
            "lever": lever, "normal": normal, "force": force, "fn": fn, "ft": ft,
            "sliding": np.bincount(which, w * log[:, C_SLIDING], n) if n else np.zeros(0)}


def wall_forces(log: np.ndarray, n_walls: int, rough: tuple | None = None, free_side: bool = False) -> np.ndarray:
    """(n_walls, 2) the force of the grains on each wall, summed in the log's order: minus
    the rows' forces on the grains that touch a wall line (partner -1 - k), plus, for rough
    walls (`rough` = (n_free, n_row): wall k's glued grains have global ids n_free + k n_row
    ... n_free + (k + 1) n_row - 1), the rows' forces on the glued grains (their own side of
    each contact with a free grain: the force the wall's operation sums, operations/walls.py;
    for DCDEM not the free grains' side with its sign changed). `free_side`: for rough walls,
    minus the rows' forces on the free grains from the glued ones instead (the force the flow
    receives, with its sign changed; equal to the glued side for DEM)."""
    out = np.zeros((n_walls, 2))
    f = row_forces(log)
    for k in range(n_walls):
        on = log[:, C_PARTNER] == -1 - k
        out[k] = -f[on].sum(0) if on.any() else 0.0
    if rough is not None and rough[1] > 0:
        n_free, n_row = (int(v) for v in rough)
        grain = log[:, C_GRAIN]
        partner = log[:, C_PARTNER]
        for k in range(min(n_walls, 2)):
            lo, hi = n_free + k * n_row, n_free + (k + 1) * n_row
            if free_side:
                on = (partner >= lo) & (partner < hi) & (grain < n_free)
                if on.any():
                    out[k] -= f[on].sum(0)
            else:
                glued = (grain >= lo) & (grain < hi)
                if glued.any():
                    out[k] += f[glued].sum(0)
    return out


def wall_stresses(log: np.ndarray, lines: np.ndarray, length_x: float, rough: tuple | None = None) -> dict:
    """Per wall: normal and shear stress (compressive positive, tau in the bins' sign: the
    stress the wall's grains carry), the force on it, its height and x and y velocity (a
    pressure-controlled wall moves in y); `rough` as wall_forces'."""
    force = wall_forces(log, len(lines), rough)
    side = lines[:, 1]
    return {"normal_stress": -side * force[:, 1] / length_x, "shear_stress": side * force[:, 0] / length_x,
            "force": force, "force_free_side": wall_forces(log, len(lines), rough, free_side=True),
            "height": lines[:, 0].copy(), "velocity_x": lines[:, 2].copy(), "velocity_y": lines[:, 3].copy()}


class StressAccumulator:
    """Window sums per bin and for the cell. `le_velocity`: None for walls, else
    gamma_dot L_y (y periodic); rho: the grains' material areal density; d: mean diameter."""

    def __init__(self, edges, length_x: float, le_velocity: float | None, rho: float, diameter: float):
        self.edges = np.asarray(edges, float)
        self.n_bins = len(self.edges) - 1
        self.length_x, self.le_velocity = float(length_x), le_velocity
        self.rho, self.diameter = float(rho), float(diameter)
        self.reset()

    def reset(self):
        n = self.n_bins
        self.sums = {k: np.zeros((n, 2, 2)) if k in ("kinetic", "contact", "fabric") else np.zeros(n) for k in SUMS}
        self.cell = {k: np.zeros((2, 2)) if k in ("contact", "fabric") else np.zeros(()) for k in CELL_SUMS}
        self.samples = 0

    @property
    def height(self) -> float:
        """The bins' reference height H_0 (the start's)."""
        return float(self.edges[-1] - self.edges[0])

    def _images(self, y0, y1, ly, t):
        """With Lees-Edwards: every lever segment [y0, y1] (and its tensor t) again one cell up
        and one down, both ends moved (the parts beyond the seam then fall in the bins at the
        other side; the rest falls outside)."""
        if self.le_velocity is None:
            return y0, y1, t
        return (np.concatenate([y0, y0 + ly, y0 - ly]), np.concatenate([y1, y1 + ly, y1 - ly]),
                np.concatenate([t, t, t]))

    def add(self, grains: dict, log: np.ndarray, length_y: float | None = None, le_velocity: float | None = None):
        """One sample: `grains` gid, pos, vel, mass, radius of all grains in global-id order;
        `log` every contact-log row, ordered by grain (stable: each grain's in kernel order).
        With Lees-Edwards, `length_y` and `le_velocity`: the cell's height and seam velocity
        jump now (a barostat moves them; default: the start's); the bins then span the
        current height and the sums are scaled to the reference bins' area."""
        if self.le_velocity is None or length_y is None or float(length_y) == self.height:
            self._add(grains, log, self.edges, self.height, self.le_velocity, None)
            return
        ly = float(length_y)
        scale = ly / self.height
        edges = self.edges[0] + (self.edges - self.edges[0]) * scale
        u = self.le_velocity * scale if le_velocity is None else float(le_velocity)
        self._add(grains, log, edges, ly, u, 1.0 / scale)

    def _add(self, grains, log, edges, ly, le_velocity, weight):
        """One sample over the bins `edges` of a cell of height ly; `weight` (None: 1) the
        sample's bin area at H_0 over its own, for the sums that are densities."""
        gid = np.asarray(grains["gid"], np.int64)
        y, vx, vy = grains["pos"][:, 1], grains["vel"][:, 0], grains["vel"][:, 1]
        mass, radius = np.asarray(grains["mass"], float), np.asarray(grains["radius"], float)
        n, s = self.n_bins, self.sums
        # the grains of a rough wall (infinite mass) are part of the wall: their contacts count in
        # the contact stress (half the branch of each wall contact), not in the kinetic stress,
        # the grain counts, Z or the fabric
        free = np.isfinite(mass)
        fy, fvx, fvy, fm, fr = y[free], vx[free], vy[free], mass[free], radius[free]
        # kinetic: the profiles' area weights (the seam images for Lees-Edwards)
        yk, vxk, vyk, mk, rk, idx = fy, fvx, fvy, fm, fr, np.flatnonzero(free)
        if le_velocity is not None:
            u = le_velocity
            lo, hi = fy - fr < edges[0], fy + fr > edges[-1]
            yk = np.concatenate([fy, fy[lo] + ly, fy[hi] - ly])
            vxk = np.concatenate([fvx, fvx[lo] + u, fvx[hi] - u])
            vyk, mk, rk, idx = (np.concatenate([a, a[lo], a[hi]]) for a in (fvy, fm, fr, idx))
        i, b, area = bin_overlaps(yk, rk, edges)
        w = mk[i] * area / (np.pi * rk[i] ** 2)
        if weight is not None:
            w = w * weight
        v = np.stack([vxk[i], vyk[i]], 1)
        s["mass"] += np.bincount(b, w, n)
        s["momentum_x"] += np.bincount(b, w * v[:, 0], n)
        s["momentum_y"] += np.bincount(b, w * v[:, 1], n)
        for p in range(2):
            for q in range(2):  # sum w v v; the window's mean flow is taken out in result()
                s["kinetic"][:, p, q] += np.bincount(b, w * v[:, p] * v[:, q], n)
        # contacts
        row_grain = np.searchsorted(gid, log[:, C_GRAIN].astype(np.int64))
        y0 = y[row_grain]
        t = row_tensors(log)
        yi, y1, ti = self._images(y0, y0 + log[:, C_RY], ly, t)
        r, bb, frac = segment_fractions(yi, y1, edges)
        if weight is not None:
            frac = frac * weight
        for p in range(2):
            for q in range(2):
                s["contact"][:, p, q] += np.bincount(bb, frac * ti[r, p, q], n)
                self.cell["contact"][p, q] += t[:, p, q].sum() * (1.0 if weight is None else weight)
        # the contact network: Z per grain (area-weighted per bin), contacts by their point
        c = contacts_of(log)
        c_grain = np.searchsorted(gid, c["grain"])
        z = np.bincount(c_grain, minlength=len(gid)).astype(float)
        own = free[c_grain]  # the contacts seen from a free grain
        c = {k: v[own] for k, v in c.items()}
        c_grain = c_grain[own]
        zi = z[idx[i]]
        s["area"] += np.bincount(b, area if weight is None else area * weight, n)
        s["z_area"] += np.bincount(b, area * zi, n)
        two = zi >= 2
        s["z2_area"] += np.bincount(b[two], area[two], n)
        s["z2_zarea"] += np.bincount(b[two], area[two] * zi[two], n)
        yc = y[c_grain] + c["lever"][:, 1]
        nn = c["normal"][:, :, None] * c["normal"][:, None, :]
        if le_velocity is not None:
            yc = np.mod(yc - edges[0], ly) + edges[0]
        h = ly / n
        cb = np.clip(np.floor((yc - edges[0]) / h).astype(np.int64), 0, n - 1)
        s["n_contacts"] += np.bincount(cb, minlength=n)
        s["sliding"] += np.bincount(cb, c["sliding"], n)
        for p in range(2):
            for q in range(2):
                s["fabric"][:, p, q] += np.bincount(cb, nn[:, p, q], n)
        cell = self.cell
        zf = z[free]
        cell["grains"] += len(zf)
        cell["z"] += zf.sum()
        cell["grains_2"] += np.count_nonzero(zf >= 2)
        cell["z_2"] += zf[zf >= 2].sum()
        cell["n_contacts"] += len(c_grain)
        cell["sliding"] += c["sliding"].sum()
        cell["fabric"] += nn.sum(0)
        cell["height"] += ly
        self.samples += 1

    def result(self) -> dict:
        """Per bin (arrays over the bins) and, under the same names with a `cell_` prefix,
        for the cell. NaN where there is nothing to average."""
        s, cell, n = self.sums, self.cell, self.n_bins
        samples = max(self.samples, 1)
        h = self.height / n
        centres = 0.5 * (self.edges[1:] + self.edges[:-1])
        mean_height = float(cell["height"]) / samples if self.samples else self.height
        # the bins' centres at the window's mean height (they follow a barostat's cell)
        y_rate = self.edges[0] + (centres - self.edges[0]) * (mean_height / self.height)
        with np.errstate(invalid="ignore", divide="ignore"):
            # sum w (v - V)(v - V) = sum w v v - M V V, V the bin's mean velocity over the window
            mom = np.stack([s["momentum_x"], s["momentum_y"]], 1)
            mass = np.where(s["mass"] > 0, s["mass"], np.inf)
            fluct = s["kinetic"] - mom[:, :, None] * mom[:, None, :] / mass[:, None, None]
            kin = fluct / (samples * self.length_x * h)
            con = s["contact"] / (samples * self.length_x * h)
            vel = s["momentum_x"] / np.where(s["mass"] > 0, s["mass"], np.nan)
            rate = np.gradient(vel, y_rate) if n > 1 else np.full(n, np.nan)
            out = _derived(kin + con, rate, self.rho, self.diameter)
            out |= {"stress_kinetic": kin, "stress_contact": con, "velocity_x": vel,
                    "solid_fraction": s["area"] / (samples * self.length_x * h),
                    "coordination": s["z_area"] / s["area"], "coordination_2": s["z2_zarea"] / s["z2_area"],
                    "sliding_fraction": s["sliding"] / s["n_contacts"],
                    "fabric": s["fabric"] / s["n_contacts"][:, None, None]}
            kin_c = fluct.sum(0) / (samples * self.length_x * self.height)
            con_c = cell["contact"] / (samples * self.length_x * self.height)
            ok = np.isfinite(vel)
            rate_c = np.polyfit(y_rate[ok], vel[ok], 1)[0] if ok.sum() >= 2 else np.nan
            cell_out = _derived(kin_c + con_c, rate_c, self.rho, self.diameter)
            cell_out |= {"stress_kinetic": kin_c, "stress_contact": con_c, "velocity_x": np.nan,
                         "solid_fraction": s["area"].sum() / (samples * self.length_x * self.height),
                         "coordination": cell["z"] / cell["grains"], "coordination_2": cell["z_2"] / cell["grains_2"],
                         "sliding_fraction": cell["sliding"] / cell["n_contacts"],
                         "fabric": cell["fabric"] / cell["n_contacts"]}
        out |= {f"cell_{k}": np.asarray(v, float) for k, v in cell_out.items()}
        out["cell_height"] = np.asarray(mean_height, float)
        return out

    def state(self) -> dict:
        """Arrays only (the cell's sums flattened into one), so that a checkpoint stores rank
        0's; `samples` is the caller's (a scalar equal on every rank)."""
        return dict({f"bin_{k}": v for k, v in self.sums.items()},
                    cell=np.concatenate([np.ravel(self.cell[k]) for k in CELL_SUMS]), samples=self.samples)

    def restore(self, state: dict):
        self.sums = {k: np.array(state[f"bin_{k}"], float) for k in SUMS}
        flat, at = np.asarray(state["cell"], float), 0
        self.samples = int(state["samples"])
        if len(flat) == sum(int(np.prod(np.shape(self.cell[k]))) for k in CELL_SUMS) - 1:
            # a checkpoint from before the height sum: its bins were at the start's height
            flat = np.append(flat, self.samples * self.height)
        for k in CELL_SUMS:
            shape = np.shape(self.cell[k])
            size = int(np.prod(shape))
            self.cell[k] = flat[at:at + size].reshape(shape).copy()
            at += size


def _derived(sigma, rate, rho, diameter) -> dict:
    """P, tau, the antisymmetric part, mu_eff, I of stress tensor(s) sigma (..., 2, 2)."""
    p = 0.5 * (sigma[..., 0, 0] + sigma[..., 1, 1])
    tau = -0.5 * (sigma[..., 0, 1] + sigma[..., 1, 0])
    with np.errstate(invalid="ignore", divide="ignore"):
        return {"stress": sigma, "stress_symmetric": 0.5 * (sigma + np.swapaxes(sigma, -1, -2)), "pressure": p, "shear_stress": tau,
                "antisymmetric": 0.5 * (sigma[..., 0, 1] - sigma[..., 1, 0]), "mu_eff": tau / p,
                "shear_rate": np.asarray(rate, float),
                "inertial_number": np.abs(rate) * diameter * np.sqrt(rho / np.where(p > 0, p, np.nan))}
