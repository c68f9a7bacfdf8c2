"""Exact temperature of a moving Gaussian beam on an insulated half-space (constant properties).

Derivation (Eagar–Tsai form, re-derived here for the exact beam profiles used)
--------------------------------------------------------------------------------
Half-space zeta = z_top - z >= 0, initial temperature T0, kappa = k/(rho c), a surface flux
q(x, y, t') = A P I(|(x, y) - x_s(t')|) into the top face, every other boundary at infinity.

1. Point source. An energy E released at x' at time t' in infinite space gives
       T - T0 = E/(rho c) (4 pi kappa tau)^(-3/2) exp(-|x - x'|^2/(4 kappa tau)),  tau = t - t'.
   With x' on the insulated plane zeta = 0, the image source (mirrored in the plane) coincides
   with it: the half-space kernel is twice the free one,
       G(x, tau) = 2 (4 pi kappa tau)^(-3/2) exp(-(rho^2 + zeta^2)/(4 kappa tau)),
   with rho the lateral distance. It factors into a lateral part g2 and a depth part gz:
       g2 = (4 pi kappa tau)^(-1) exp(-rho^2/(4 kappa tau))            (integrates to 1 over the plane)
       gz = 2 (4 pi kappa tau)^(-1/2) exp(-zeta^2/(4 kappa tau))
          = (pi kappa tau)^(-1/2) exp(-zeta^2/(4 kappa tau))          (integrates to 1 over zeta > 0)
2. Superposition over the flux: T - T0 = (A P/(rho c)) int_0^t L(rho(t'), tau) gz(zeta, tau) dt',
   where L = I * g2 is the beam profile convolved with the lateral kernel, evaluated at the
   distance rho(t') = |(x, y) - x_s(t')| from where the spot was at t'.
3. Untruncated Gaussian (5.4), I(r) = 2/(pi R^2) exp(-2 r^2/R^2): a 2D normal law of variance
   R^2/4 per axis. g2 is one of variance 2 kappa tau per axis, and variances add under
   convolution: L is the normal law of variance (R^2 + 8 kappa tau)/4 per axis,
       L(rho, tau) = 2/(pi (R^2 + 8 kappa tau)) exp(-2 rho^2/(R^2 + 8 kappa tau)).
   Hence
       T - T0 = int_0^t 2 A P / (rho c pi sqrt(pi kappa tau) (R^2 + 8 kappa tau))
                       exp(-2 rho(t')^2/(R^2 + 8 kappa tau) - zeta^2/(4 kappa tau)) dt',
   the Eagar–Tsai integral (the brief's form: same prefactors).
4. Truncated Gaussian (5.5), I(r) = 2/(pi R^2 (1 - e^-2)) exp(-2 r^2/R^2) for r <= R, 0 beyond
   (what meltpoint's `gaussian` source applies). No closed form: in polar coordinates around
   the spot, |rho - rho'|^2 = rho^2 + rho'^2 - 2 rho rho' cos(phi) and
   int_0^{2 pi} exp(rho rho' cos(phi)/(2 kappa tau)) dphi = 2 pi I0(rho rho'/(2 kappa tau)), so
       L(rho, tau) = int_0^R I(rho') rho' /(2 kappa tau) exp(-(rho - rho')^2/(4 kappa tau))
                     i0e(rho rho'/(2 kappa tau)) drho',
   with i0e(x) = exp(-x) I0(x) (no overflow). This route is checked against 3. by taking the
   untruncated profile to rho' -> infinity (`verify`).
5. meltpoint's layer: the flux deposited uniformly in 0 <= zeta < d. Integrating the free
   kernel and its image over the layer replaces gz by
       gz_d = (1/(2 d)) [erf((d - zeta)/(2 sqrt(kappa tau))) + erf((d + zeta)/(2 sqrt(kappa tau)))],
   which tends to gz as d -> 0.
6. Quadrature. gz ~ tau^(-1/2) is singular at t' -> t; with s = sqrt(tau), dt' = 2 s ds and
       gz dt' = 2/sqrt(pi kappa) exp(-zeta^2/(4 kappa s^2)) ds,
   a smooth integrand on s in [0, sqrt(t)]: composite Gauss–Legendre in s (and in rho' for 4.).
   `verify` doubles both orders and checks the energy, int rho c (T - T0) dV = A P t.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import erf, i0e

PROFILES = ("5.4", "5.5")


def _gauss_legendre(a, b, panels, order):
    """Composite Gauss–Legendre nodes and weights on [a, b]."""
    x, w = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(a, b, panels + 1)
    half = 0.5 * np.diff(edges)
    mid = 0.5 * (edges[1:] + edges[:-1])
    nodes = (mid[:, None] + half[:, None] * x[None, :]).ravel()
    weights = (half[:, None] * w[None, :]).ravel()
    return nodes, weights


def lateral(prob, rho, tau, profile, rho_order=96):
    """L(rho, tau) [1/m^2]: the radial profile I convolved with the lateral heat kernel.

    `rho` is an array (any shape), `tau` a scalar > 0. "5.4" in closed form; "5.5" by the Bessel
    route; `profile="5.4-bessel"` is the Bessel route applied to (5.4) (for `verify` only)."""
    R2 = prob.radius**2
    kt = prob.kappa * np.asarray(tau, dtype=float)
    if profile == "5.4":
        var = R2 + 8.0 * kt
        return 2.0 / (math.pi * var) * np.exp(-2.0 * rho**2 / var)
    if profile == "5.5":
        norm = 2.0 / (math.pi * R2 * (1.0 - math.exp(-2.0)))
        upper = prob.radius
    elif profile == "5.4-bessel":
        norm = 2.0 / (math.pi * R2)
        upper = 5.0 * prob.radius  # the profile is < e^-50 of its peak beyond
    else:
        raise ValueError(profile)
    # The kernel exp(-(rho - rho')^2/(4 kappa tau)) is < e^-36 beyond 12 sqrt(kappa tau):
    # integrate over the window [rho - W, rho + W] clipped to [0, upper].
    rho = np.asarray(rho, dtype=float)
    kt = np.broadcast_to(kt, rho.shape)
    W = 12.0 * np.sqrt(kt)
    lo = np.clip(rho - W, 0.0, upper)
    hi = np.clip(rho + W, 0.0, upper)
    x, w = np.polynomial.legendre.leggauss(rho_order)
    half = 0.5 * (hi - lo)
    mid = 0.5 * (hi + lo)
    rp = mid[..., None] + half[..., None] * x  # rho'
    f = (
        norm
        * np.exp(-2.0 * rp**2 / R2)
        * rp
        / (2.0 * kt[..., None])
        * np.exp(-((rho[..., None] - rp) ** 2) / (4.0 * kt[..., None]))
        * i0e(rho[..., None] * rp / (2.0 * kt[..., None]))
    )
    return (f * w).sum(axis=-1) * half


def depth(prob, zeta, tau, layer=None):
    """gz (surface flux) or gz_d (uniform layer of thickness `layer`) [1/m]."""
    kt = prob.kappa * np.asarray(tau, dtype=float)
    if layer is None:
        return np.exp(-(zeta**2) / (4.0 * kt)) / np.sqrt(math.pi * kt)
    s = 2.0 * np.sqrt(kt)
    return (erf((layer - zeta) / s) + erf((layer + zeta) / s)) / (2.0 * layer)


def temperature(prob, points, t=None, profile="5.4", layer=None, panels=48, order=16, rho_order=96):
    """Exact T [K] at `points` (N, 3) at time t (default: the end time).

    profile "5.4" (the posed problem) or "5.5" (meltpoint's truncated Gaussian); `layer` = d
    deposits the flux uniformly over 0 <= zeta < d (meltpoint's layer) instead of on the
    surface."""
    t = prob.t_end if t is None else t
    p = np.atleast_2d(np.asarray(points, dtype=float))
    s, ws = _gauss_legendre(0.0, math.sqrt(t), panels, order)  # s = sqrt(t - t'), all > 0
    xs, ys = prob.beam(t - s**2)
    tau = (s * s)[:, None]
    # vectorised over (s node, point), in chunks of points so that (s, point, rho') stays small
    chunk = max(1, 400_000 // (len(s) * (rho_order if profile != "5.4" else 1)))
    out = np.empty(len(p))
    for a in range(0, len(p), chunk):
        q = p[a : a + chunk]
        zeta = (prob.z_top - q[:, 2])[None, :]
        rho = np.hypot(q[None, :, 0] - xs[:, None], q[None, :, 1] - ys[:, None])
        L = lateral(prob, rho, tau, profile, rho_order=rho_order)
        if layer is None:
            # gz dt' = 2/sqrt(pi kappa) exp(-zeta^2/(4 kappa s^2)) ds
            g = 2.0 / math.sqrt(math.pi * prob.kappa) * np.exp(-(zeta**2) / (4.0 * prob.kappa * tau))
        else:
            g = depth(prob, zeta, tau, layer) * 2.0 * s[:, None]
        out[a : a + chunk] = (ws[:, None] * L * g).sum(axis=0)
    return prob.T0 + prob.absorbed_power / (prob.rho * prob.c) * out


def peak(prob, profile="5.4", layer=None, **kw):
    """The exact maximum at the end time: on the surface (zeta = 0 for the surface flux; for a
    layer the maximum is also at zeta = 0 by symmetry of the image) on the track's line,
    found by bounded scalar minimisation around the spot. Returns (x, y, z), T."""
    from scipy.optimize import minimize_scalar

    xb, yb = (float(a) for a in prob.beam(prob.t_end))
    # the track direction at the end
    xa, ya = (float(a) for a in prob.beam(prob.t_end - 1e-3 * prob.t_end))
    d = np.array([xb - xa, yb - ya])
    d = d / max(np.linalg.norm(d), 1e-300)
    R = prob.radius

    def f(u):
        q = (xb + u * d[0], yb + u * d[1], prob.z_top)
        return -temperature(prob, [q], profile=profile, layer=layer, **kw)[0]

    r = minimize_scalar(f, bounds=(-3 * R, R), method="bounded", options={"xatol": 1e-9})
    u = r.x
    return (xb + u * d[0], yb + u * d[1], prob.z_top), -r.fun


def mirror(prob, point, wall):
    """Mirror image of `point` across one of the box's five far walls (x-, x+, y-, y+, z-)."""
    x = list(point)
    ax = "xyz".index(wall[0])
    bound = prob.box_min[ax] if wall[1] == "-" else prob.box_max[ax]
    x[ax] = 2.0 * bound - x[ax]
    return tuple(x)


WALLS = ("x-", "x+", "y-", "y+", "z-")


def wall_effect(prob, points, profile="5.4"):
    """First-order effect of the insulated far walls on T at `points`: by the method of
    images, an insulated plane adds the half-space solution at the point's mirror image.
    Returns (N,) the sum over the five walls of T(mirror) - T0 [K]."""
    pts = [mirror(prob, p, w) for p in points for w in WALLS]
    d = temperature(prob, pts, profile=profile) - prob.T0
    return d.reshape(len(points), len(WALLS)).sum(axis=1)


def energy(prob, profile="5.4", spacing=5e-6, extent=None, t=None):
    """int rho c (T - T0) dV over the half-space (trapezoid in x, y; Gauss–Legendre panels in
    zeta), and the part of it inside the box. Exact: A P t."""
    t = prob.t_end if t is None else t
    xb0, yb0 = (float(a) for a in prob.beam(0.0))
    xb1, yb1 = (float(a) for a in prob.beam(t))
    sig = math.sqrt(prob.radius**2 / 4 + 2 * prob.kappa * t)
    m = 8 * sig if extent is None else extent
    xs = np.arange(min(xb0, xb1) - m, max(xb0, xb1) + m + spacing / 2, spacing)
    ys = np.arange(min(yb0, yb1) - m, max(yb0, yb1) + m + spacing / 2, spacing)
    zmax = 8 * math.sqrt(4 * prob.kappa * t)
    zb = [0.0, 1e-6, 3e-6, 10e-6, 30e-6, 60e-6, zmax]
    zn, zw = [], []
    for a, b in zip(zb[:-1], zb[1:]):
        n, w = _gauss_legendre(a, b, 1, 12)
        zn.append(n)
        zw.append(w)
    zn, zw = np.concatenate(zn), np.concatenate(zw)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    wxy = np.full(X.shape, spacing * spacing)
    wxy[[0, -1], :] *= 0.5
    wxy[:, [0, -1]] *= 0.5
    total, inside = 0.0, 0.0
    inbox_xy = (
        (X >= prob.box_min[0]) & (X <= prob.box_max[0]) & (Y >= prob.box_min[1]) & (Y <= prob.box_max[1])
    )
    depth_box = prob.box_max[2] - prob.box_min[2]
    for z, wz in zip(zn, zw):
        pts = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, prob.z_top - z)])
        dT = (temperature(prob, pts, t=t, profile=profile) - prob.T0).reshape(X.shape)
        e = prob.rho * prob.c * wz * (wxy * dT)
        total += e.sum()
        if z <= depth_box:
            inside += e[inbox_xy].sum()
    return total, inside


def verify(prob, probes, log=print):
    """Checks of the exact solution; returns a dict of the measured figures."""
    out = {}
    pts = np.array([p for _, p in probes])
    # (a) quadrature convergence: double the s panels and the rho' order
    for prof in PROFILES:
        a = temperature(prob, pts, profile=prof)
        b = temperature(prob, pts, profile=prof, panels=96, order=24, rho_order=192)
        out[f"quadrature_change_K_{prof}"] = float(np.max(np.abs(a - b)))
        log(f"exact: ({prof}) doubling the quadrature changes the probes by at most {out[f'quadrature_change_K_{prof}']:.2e} K")
    a = temperature(prob, pts, profile="5.5", layer=prob.layer)
    b = temperature(prob, pts, profile="5.5", layer=prob.layer, panels=96, order=24, rho_order=192)
    out["quadrature_change_K_5.5_layer"] = float(np.max(np.abs(a - b)))
    log(f"exact: (5.5, layer {prob.layer:.3g} m) doubling the quadrature changes the probes by at most {out['quadrature_change_K_5.5_layer']:.2e} K")
    # (b) the Bessel route (used for 5.5) against the closed form (5.4), at the probes' lateral
    # distances and a range of tau
    rho = np.linspace(0.0, 4 * prob.radius, 41)
    worst = 0.0
    for tau in np.geomspace(1e-9, prob.t_end, 13):
        c = lateral(prob, rho, tau, "5.4")
        bsl = lateral(prob, rho, tau, "5.4-bessel")
        worst = max(worst, float(np.max(np.abs(bsl - c)) / np.max(c)))
    out["bessel_vs_closed_form_rel"] = worst
    log(f"exact: Bessel-route lateral convolution vs closed form (5.4): max rel. difference {worst:.2e}")
    # (c) the lateral factors integrate to 1 over the plane, the layer factor to 1 over depth
    r = np.linspace(0, 10 * prob.radius + 20 * math.sqrt(prob.kappa * prob.t_end), 20001)
    for prof in PROFILES:
        worst = 0.0
        for tau in np.geomspace(1e-8, prob.t_end, 7):
            L = lateral(prob, r, tau, prof)
            worst = max(worst, abs(np.trapz(2 * math.pi * r * L, r) - 1.0))
        out[f"lateral_integral_err_{prof}"] = worst
        log(f"exact: int L dA = 1 for ({prof}) to {worst:.1e}")
    z = np.linspace(0, 400e-6, 40001)
    worst = 0.0
    for tau in np.geomspace(1e-8, prob.t_end, 7):
        worst = max(worst, abs(np.trapz(depth(prob, z, tau, prob.layer), z) - 1.0))
    out["layer_integral_err"] = worst
    log(f"exact: int gz_d dzeta = 1 (layer) to {worst:.1e}")
    # (d) energy: int rho c (T - T0) dV = A P t, by 3D quadrature of the exact field (5.4)
    e_tot, e_box = energy(prob, "5.4")
    e_ex = prob.absorbed_power * prob.t_end
    out["energy_rel_err"] = e_tot / e_ex - 1.0
    out["energy_outside_box"] = 1.0 - e_box / e_ex
    log(
        f"exact: energy int rho c (T-T0) dV = {e_tot:.6e} J vs A P t = {e_ex:.6e} J (rel. {e_tot / e_ex - 1:+.1e}); "
        f"{100 * (1 - e_box / e_ex):.3f} % of it lies outside the box"
    )
    return out


if __name__ == "__main__":
    import argparse
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from problem import Problem

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scene", nargs="?", default=str(Path(__file__).resolve().parents[1] / "scenes/peer-halfspace.toml"))
    ap.add_argument("--verify", action="store_true")
    a = ap.parse_args()
    prob = Problem.from_scene(a.scene)
    probes = prob.probes()
    pts = [p for _, p in probes]
    T4 = temperature(prob, pts, profile="5.4")
    T5 = temperature(prob, pts, profile="5.5")
    Tl = temperature(prob, pts, profile="5.5", layer=prob.layer)
    W = wall_effect(prob, pts)
    for (n, p), a4, a5, al, w in zip(probes, T4, T5, Tl, W):
        print(f"{n:22s} {p[0]*1e6:7.1f} {p[1]*1e6:7.1f} {p[2]*1e6:7.1f}  T(5.4) {a4:9.3f}  T(5.5) {a5:9.3f}  T(5.5, layer) {al:9.3f}  walls {w:.2e} K")
    for prof in PROFILES:
        x, T = peak(prob, prof)
        print(f"peak ({prof}): {T:.3f} K at x = {x[0]*1e6:.2f} µm")
    if a.verify:
        verify(prob, probes)
