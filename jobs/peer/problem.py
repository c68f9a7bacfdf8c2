"""The peer benchmark's problem, read from the meltpoint scene (the one source of truth).

jobs/scenes/peer-halfspace.toml poses it to meltpoint; the FEniCSx script and the exact solution
read the same file through `Problem.from_scene`, so the three cannot drift apart. Only what the
scene says is used: one box (its top face is the irradiated surface, every face insulated),
constant properties, a continuous laser of power P with absorptivity A moving along straight
tracks, the end time and the time step.

The problem posed (the physics): a surface flux into the top face z = z_top,

    -k dT/dn = q(x, y, t) = A P I(|(x, y) - x_s(t)|),   I(r) = 2/(pi R^2) exp(-2 r^2/R^2)

the untruncated Gaussian, eq. (5.4) of the dissertation, on an otherwise insulated half-space
(the box is large enough that its far walls do not matter: see exact.wall_effect).
meltpoint's `laser.source = "gaussian"` applies (5.5) instead: the same Gaussian cut off at
r = R and renormalised by 1/(1 - e^-2), deposited in a layer of thickness d below the top.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path


@dataclasses.dataclass(frozen=True)
class Problem:
    box_min: tuple[float, float, float]
    box_max: tuple[float, float, float]
    rho: float
    c: float
    k: float
    T0: float
    power: float  # emitted P [W]
    absorptivity: float  # A
    radius: float  # R [m], the 1/e^2 radius
    tracks: tuple  # ((x0, y0), (x1, y1), speed) ...
    t_end: float
    dt: float
    edge: float  # meltpoint's edge length (and the FEniCSx cell size)
    layer: float  # meltpoint's layer thickness d of the Gaussian surface source

    @property
    def kappa(self) -> float:
        return self.k / (self.rho * self.c)

    @property
    def absorbed_power(self) -> float:
        return self.absorptivity * self.power

    @property
    def z_top(self) -> float:
        return self.box_max[2]

    @property
    def steps(self) -> int:
        return int(round(self.t_end / self.dt))

    def cells(self, edge: float | None = None) -> tuple[int, int, int]:
        """Cells per axis, as meltpoint's structured box makes them: round(extent / edge)."""
        h = self.edge if edge is None else edge
        return tuple(max(1, int(round((b - a) / h))) for a, b in zip(self.box_min, self.box_max))

    def beam(self, t):
        """Spot centre x_s(t) (x, y) at time(s) t: tracks one after another from t = 0 at
        constant speed; after the last one the spot rests at its end (the laser is off then,
        but the benchmark never gets there: every scene's tracks outlast time.end_s)."""
        import numpy as np

        t = np.asarray(t, dtype=float)
        x = np.full(t.shape, float(self.tracks[-1][1][0]))
        y = np.full(t.shape, float(self.tracks[-1][1][1]))
        t_on = 0.0
        done = np.zeros(t.shape, dtype=bool)
        for (x0, y0), (x1, y1), v in self.tracks:
            length = math.hypot(x1 - x0, y1 - y0)
            t_off = t_on + length / v
            w = np.clip((t - t_on) / (t_off - t_on), 0.0, 1.0)
            here = (~done) & (t < t_off)
            x = np.where(here, x0 + w * (x1 - x0), x)
            y = np.where(here, y0 + w * (y1 - y0), y)
            done |= here
            t_on = t_off
        return x, y

    def laser_end(self) -> float:
        return sum(math.hypot(b[0] - a[0], b[1] - a[1]) / v for a, b, v in self.tracks)

    @classmethod
    def from_scene(cls, path, edge=None, dt=None, t_end=None) -> "Problem":
        """Reads a peer-halfspace scene; `edge`, `dt`, `t_end` override like meltpoint's
        `--set geometry.edge_length_m=…`, `time.dt_s`, `time.end_s`."""
        s = tomllib.loads(Path(path).read_text())
        (box,) = s["geometry"]["box"]
        m = s["material"]["constant"]
        las = s["laser"]
        if las.get("source") != "gaussian" or "pulse" in las or las.get("profile", "gaussian") != "gaussian":
            raise SystemExit(f"{path}: the peer benchmark needs a continuous Gaussian surface source")
        if s.get("boundary"):
            raise SystemExit(f"{path}: the peer benchmark's box is insulated: no [boundary] allowed")
        h = edge if edge is not None else box.get("edge_length_m", s["geometry"]["edge_length_m"])
        tracks = tuple((tuple(t["from_m"]), tuple(t["to_m"]), float(t["speed_m_s"])) for t in las["track"])
        p = cls(
            box_min=tuple(box["min_m"]),
            box_max=tuple(box["max_m"]),
            rho=m["density_kg_m3"],
            c=m["heat_capacity_J_kgK"],
            k=m["conductivity_W_mK"],
            T0=s["material"].get("initial_temperature_K", 300.0),
            power=las["power_W"],
            absorptivity=las.get("absorptivity", 1.0),
            radius=las["radius_m"],
            tracks=tracks,
            t_end=t_end if t_end is not None else s["time"]["end_s"],
            dt=dt if dt is not None else s["time"]["dt_s"],
            edge=h,
            # meltpoint: laser.layer_thickness_m, else geometry.edge_length_m (src/solver/sources.rs)
            layer=las.get("layer_thickness_m", h),
        )
        if p.laser_end() < p.t_end * (1 + 1e-9):
            raise SystemExit(f"{path}: the tracks end before time.end_s; the benchmark needs the laser on throughout")
        return p

    def probes(self):
        """Probe points at the final time, named: on the surface under, behind, ahead of and
        beside the spot, and below it. Offsets are multiples of 20 µm from the final spot
        centre, so that with the default resolutions (10, 20/3, 5 µm) and a spot at a multiple
        of 20 µm every probe is a grid vertex. The peak (maximum over the field) is added by
        the caller."""
        xb, yb = (float(a) for a in self.beam(self.t_end))
        zt = self.z_top
        u = 20e-6
        return [
            ("surf_under_spot", (xb, yb, zt)),
            ("surf_behind_20um", (xb - u, yb, zt)),
            ("surf_behind_40um", (xb - 2 * u, yb, zt)),
            ("surf_behind_80um", (xb - 4 * u, yb, zt)),
            ("surf_ahead_20um", (xb + u, yb, zt)),
            ("surf_side_20_20um", (xb - u, yb + u, zt)),
            ("depth20_under_spot", (xb, yb, zt - u)),
            ("depth20_behind_20um", (xb - u, yb, zt - u)),
            ("depth40_behind_20um", (xb - u, yb, zt - 2 * u)),
        ]
