"""The exact melt pool of the peer problem (issue 15, item 6): length, width and depth of the
region T >= T_m at the end time, and G, R and G·R at its trailing point, from the exact
Green's-function field of exact.py — the closed-form side of meltpoint's pool QoIs.

The pool of a moving Gaussian on an insulated half-space is symmetric about the track's line
y = y_s and deepest and widest somewhere behind the spot. With s the coordinate along the scan
direction d, w across it and z the height:

- length: the two roots s_lead > s_trail of T(s, y_s, z_top) = T_m on the track line (the
  surface is where the pool is longest: the field decreases with depth);
- width: 2 max_s w(s), w(s) the root of T(s, y_s + w, z_top) = T_m;
- depth: max_s d(s), d(s) the root of T(s, y_s, z_top - d) = T_m;
- the trailing point x_t = (s_trail, y_s, z_top): G = |∇T|, R = v (∇T·d)/G with v the scan
  speed there, G·R the cooling rate (meltpoint's definition, src/diagnostics/qoi.rs).

Roots by Brent's method on the exact field, maxima by bounded scalar minimization, ∇T by
central differences of step 1e-8 m along the surface and, into the depth, the flux boundary
condition k ∂T/∂z = q of (5.4) (the trailing point still lies under the beam's tail, so
∂T/∂z ≠ 0 there); `gradient_step_check` is the change of G with a doubled step.

    /usr/bin/python3 jobs/peer/pool.py --melt 800                       # the exact pool
    /usr/bin/python3 jobs/peer/pool.py --melt 800 --meltpoint target/release/meltpoint
                                                     # and meltpoint's against it (~3 min)
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
from scipy.optimize import brentq, minimize_scalar

import exact
from problem import Problem


def _frame(prob: Problem):
    """Spot centre, unit scan direction d, its normal d⊥, and the scan speed at the end time."""
    xb, yb = (float(a) for a in prob.beam(prob.t_end))
    h = 1e-3 * prob.t_end
    xa, ya = (float(a) for a in prob.beam(prob.t_end - h))
    d = np.array([xb - xa, yb - ya])
    v = float(np.linalg.norm(d)) / h
    d = d / max(np.linalg.norm(d), 1e-300)
    return np.array([xb, yb]), d, np.array([-d[1], d[0]]), v


def exact_pool(prob: Problem, melt: float, fd: float = 1e-8, **kw) -> dict:
    c, d, n, v = _frame(prob)
    R = prob.radius
    top = prob.z_top

    def T(s, w=0.0, z=0.0):
        x = c + s * d + w * n
        return float(exact.temperature(prob, [(x[0], x[1], top - z)], **kw)[0])

    # the hottest point on the track line, behind the spot
    r = minimize_scalar(lambda s: -T(s), bounds=(-3 * R, R), method="bounded", options={"xatol": 1e-10})
    s_hot, t_hot = r.x, -r.fun
    if t_hot < melt:
        return {"molten": False, "peak_K": t_hot}
    # lead and trail on the line: bracket outward from the hottest point
    def bracket(f, a, step, limit):
        b = a
        while f(b) > 0.0:
            b += step
            if abs(b - a) > limit:
                raise RuntimeError("no crossing within the search range")
        return b

    f_line = lambda s: T(s) - melt
    big = 20 * R
    s_lead = brentq(f_line, s_hot, bracket(f_line, s_hot, 0.25 * R, big), xtol=1e-12)
    s_trail = brentq(f_line, bracket(f_line, s_hot, -0.25 * R, big), s_hot, xtol=1e-12)

    def half_width(s):
        g = lambda w: T(s, w=w) - melt
        if g(0.0) <= 0.0:
            return 0.0
        return brentq(g, 0.0, bracket(g, 0.0, 0.25 * R, big), xtol=1e-12)

    def depth_at(s):
        g = lambda z: T(s, z=z) - melt
        if g(0.0) <= 0.0:
            return 0.0
        return brentq(g, 0.0, bracket(g, 0.0, 0.1 * R, big), xtol=1e-12)

    rw = minimize_scalar(lambda s: -half_width(s), bounds=(s_trail, s_lead), method="bounded",
                         options={"xatol": 1e-9})
    rd = minimize_scalar(lambda s: -depth_at(s), bounds=(s_trail, s_lead), method="bounded",
                         options={"xatol": 1e-9})

    def grad(s, step):
        gs = (T(s + step) - T(s - step)) / (2 * step)
        gw = (T(s, w=step) - T(s, w=-step)) / (2 * step)
        # Into the depth: the boundary condition itself, k ∂T/∂z = q (5.4) at the top. The
        # image-source form is even in the depth (a central difference across the top gives 0)
        # and its quadrature does not resolve depths of ~1e-8 m (the kernel's cut-off at
        # √τ ~ ζ/√κ falls between the first Gauss nodes), so no difference is taken there.
        rho2 = s * s  # the trailing point is on the track line, s behind the spot centre
        q = prob.absorbed_power * 2.0 / (math.pi * R * R) * math.exp(-2.0 * rho2 / (R * R))
        gz = q / prob.k
        return gs, gw, gz

    gs, gw, gz = grad(s_trail, fd)
    G = math.sqrt(gs * gs + gw * gw + gz * gz)
    Rr = v * gs / G
    gs2, gw2, gz2 = grad(s_trail, 2 * fd)
    G2 = math.sqrt(gs2 * gs2 + gw2 * gw2 + gz2 * gz2)
    return {
        "molten": True,
        "melt_K": melt,
        "peak_K": t_hot,
        "length_m": s_lead - s_trail,
        "width_m": -2.0 * rw.fun,
        "depth_m": -rd.fun,
        "gradient_K_m": G,
        "solidification_rate_m_s": Rr,
        "cooling_rate_K_s": G * Rr,
        "gradient_step_check": abs(G2 - G) / G,
        "trailing_s_m": s_trail,
        "hottest_s_m": s_hot,
    }


QOIS = [("length_m", "pool_length_m", "length"), ("width_m", "pool_width_m", "width"),
        ("depth_m", "pool_depth_m", "depth"), ("gradient_K_m", "pool_gradient_K_m", "G"),
        ("solidification_rate_m_s", "pool_solidification_rate_m_s", "R"),
        ("cooling_rate_K_s", "pool_cooling_rate_K_s", "G·R")]


def meltpoint_pool(bin_, scene, out, edge, dt, melt, every):
    """Runs meltpoint on the peer scene with the (5.4) surface flux and Galerkin conduction
    (the linear path) and returns the pool QoIs of the last qoi.csv row and the wall time."""
    import csv
    import subprocess
    import time

    cmd = [bin_, "run", scene, "--out", out, "--set", f"geometry.edge_length_m={edge!r}",
           "--set", f"time.dt_s={dt!r}", "--set", f"output.qoi_every_steps={every}",
           "--set", "laser.source=surface-flux", "--set", "laser.profile=gaussian-untruncated",
           "--set", "physics.conduction=galerkin", "--set", f"material.constant.melting_temperature_K={melt!r}"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    with open(f"{out}/qoi.csv") as f:
        last = list(csv.DictReader(f))[-1]
    return {k: float(last[c]) for _, c, k in QOIS}, wall


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="jobs/scenes/peer-halfspace.toml")
    ap.add_argument("--melt", type=float, required=True, help="pool threshold T_m [K]")
    ap.add_argument("--profile", default="5.4")
    ap.add_argument("--meltpoint", help="a meltpoint binary: also run it and print its pool against the exact one")
    ap.add_argument("--edges", default="1e-5,6.6666666666666667e-6,5e-6,4e-6", help="comma-separated edge lengths [m]")
    ap.add_argument("--dt-divisors", default="1,4", help="comma-separated divisors of the scene's dt")
    ap.add_argument("--out", default="runs/pool")
    a = ap.parse_args()
    prob = Problem.from_scene(a.scene)
    ex = exact_pool(prob, a.melt, profile=a.profile)
    print(json.dumps(ex, indent=2))
    if not a.meltpoint:
        return
    print(f"\nmelt pool at T_m = {a.melt} K, t = {prob.t_end} s: meltpoint against exact (relative error, %)")
    print("| edge [µm] | Δt [µs] | wall [s] | " + " | ".join(k for _, _, k in QOIS) + " |")
    print("|" + " ---: |" * (3 + len(QOIS)))
    for div in (int(x) for x in a.dt_divisors.split(",")):
        for edge in (float(x) for x in a.edges.split(",")):
            dt = prob.dt / div
            got, wall = meltpoint_pool(a.meltpoint, a.scene, f"{a.out}/h{edge:.3e}-dt{div}", edge, dt, a.melt, div)
            errs = [100.0 * (got[k] / ex[e] - 1.0) for e, _, k in QOIS]
            print(f"| {edge * 1e6:.2f} | {dt * 1e6:.2f} | {wall:.1f} | " + " | ".join(f"{x:+.1f}" for x in errs) + " |")


if __name__ == "__main__":
    main()
