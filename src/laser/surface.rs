//! The laser as a surface flux (5.3): `q(x) = ζ P(t) I_rad(|x − x_laser(t)|)` per projected
//! area on the laser-facing surface triangulation, with I_rad the Gaussian (5.5), the
//! untruncated Gaussian (5.4) or the top hat ([`super::Radial`]).
//!
//! The beam points along −x3. A boundary triangle T with outward normal n receives the flux
//! per unit *projected* area, q (n·e3) per unit area of T, which is what the continuum delivers
//! to a surface hit by a vertical beam: the power through T is ∫_{T_xy} q dx1 dx2 over T's
//! projection T_xy on the plane. The nodal rate of node I is the consistent load
//!
//! Q_I = ∫_Γ N_I q dA = Σ_T ∫_{T_xy} λ_I q dx1 dx2,
//!
//! with λ_I the barycentric (linear) shape function of vertex I on T — the same surface
//! triangulation and nodal-area machinery dA_I as the Robin term (6.51) — integrated per
//! triangle by a fixed rule ([`TriangleRule`]: the 7-point degree-5 rule on `n²` congruent
//! sub-triangles; where the cut-off circle r = R of a truncated profile crosses a triangle, on
//! its four half-size sub-triangles, recursively, down to R/64). Σ_I Q_I is then the rule's approximation of the power on the body; its error
//! against the continuum integral over the same projected triangles ([`triangle_power`], exact
//! to ~1e-13 by an edge-wise polar integration) is the delivered-power quadrature error that
//! [`SurfaceFlux::nodal_powers`] returns.
//!
//! Which triangles are lit (laser-facing, n·e3 > 0, not shadowed by a higher surface) is the
//! caller's choice ([`crate::physics::boundary::laser_facing_triangles`]).

use serde::{Deserialize, Serialize};

use super::error::{fraction, positive, LaserError, Result};
use super::quadrature::integrate;
use super::radial::{Radial, RadialKind, RadialParams};

/// Parameters of the surface flux.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceFluxParams {
    /// Radial profile: Gaussian (5.5), untruncated Gaussian (5.4) or top hat.
    #[serde(default)]
    pub radial: RadialKind,
    /// Beam radius R [m].
    pub radius_m: f64,
    /// Static absorptivity ζ ∈ [0, 1].
    pub absorptivity: f64,
    /// Each triangle is integrated on `subdivisions²` congruent sub-triangles, >= 1 (the
    /// scene's `laser.surface_subdivisions`, whose default lives in the scene schema).
    pub subdivisions: u32,
}

/// An edge's end points (x1, x2).
type Edge = [[f64; 2]; 2];

/// One laser-facing boundary triangle: its vertices (node indices of the caller's numbering)
/// and positions, counter-clockwise seen from above (n·e3 > 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceTriangle {
    /// Node indices of the vertices.
    pub nodes: [u32; 3],
    /// Vertex positions [m].
    pub x: [[f64; 3]; 3],
}

impl SurfaceTriangle {
    /// Projected (signed, > 0 when counter-clockwise from above) area on the x1–x2 plane.
    pub fn projected_area(&self) -> f64 {
        let [a, b, c] = self.x;
        0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
    }
}

/// A quadrature rule on the reference triangle in barycentric coordinates: points λ and
/// weights summing to 1 (multiply by the area).
#[derive(Debug, Clone, PartialEq)]
pub struct TriangleRule {
    /// Barycentric coordinates of each point.
    pub points: Vec<[f64; 3]>,
    /// Weights, Σ = 1.
    pub weights: Vec<f64>,
}

impl TriangleRule {
    /// The 7-point rule of degree 5 (Radon; Dunavant's rule 5): exact for polynomials of degree
    /// ≤ 5 on the triangle, on each of `n²` congruent sub-triangles of the reference triangle.
    pub fn degree5(n: u32) -> Self {
        let s = 15f64.sqrt();
        let (b1, b2) = ((6.0 + s) / 21.0, (6.0 - s) / 21.0);
        let (w1, w2) = ((155.0 + s) / 1200.0, (155.0 - s) / 1200.0);
        let mut base: Vec<([f64; 3], f64)> = vec![([1.0 / 3.0; 3], 0.225)];
        for (b, w) in [(b1, w1), (b2, w2)] {
            let a = 1.0 - 2.0 * b;
            base.extend([([a, b, b], w), ([b, a, b], w), ([b, b, a], w)]);
        }
        let n = n.max(1) as usize;
        let nf = n as f64;
        let mut points = Vec::new();
        let mut weights = Vec::new();
        let w_sub = 1.0 / (nf * nf);
        // Sub-triangles of the grid i + j <= n − 1 (upward) and i + j <= n − 2 (downward), in
        // the (λ1, λ2) coordinates of the reference triangle.
        let mut emit = |c: [[f64; 2]; 3]| {
            for (l, w) in &base {
                let u = l[0] * c[0][0] + l[1] * c[1][0] + l[2] * c[2][0];
                let v = l[0] * c[0][1] + l[1] * c[1][1] + l[2] * c[2][1];
                points.push([1.0 - u - v, u, v]);
                weights.push(w * w_sub);
            }
        };
        for i in 0..n {
            for j in 0..n - i {
                let (u, v) = (i as f64 / nf, j as f64 / nf);
                let h = 1.0 / nf;
                emit([[u, v], [u + h, v], [u, v + h]]);
                if i + j + 2 <= n {
                    emit([[u + h, v], [u + h, v + h], [u, v + h]]);
                }
            }
        }
        Self { points, weights }
    }
}

/// F(ρ) = ∫_0^ρ I_rad(r) r dr of a radial profile (closed form), so that the integral of
/// I_rad over a circular sector of angle φ is φ F(ρ).
fn radial_primitive(radial: &Radial, rho: f64) -> f64 {
    let r = radial.radius();
    let tau = std::f64::consts::TAU;
    match radial.kind() {
        RadialKind::GaussianUntruncated => -(-2.0 * rho * rho / (r * r)).exp_m1() / tau,
        RadialKind::Gaussian => {
            let m = rho.min(r);
            (-(-2.0 * m * m / (r * r)).exp_m1()) / (tau * -(-2.0f64).exp_m1())
        }
        RadialKind::TopHat => {
            let m = rho.min(r);
            m * m / (tau * r * r)
        }
        RadialKind::GusarovBell => {
            // ∫ 3/(πR²) (1 − s²)² r dr with s = r/R: (3/(2π)) (s² − s⁴ + s⁶/3).
            let s2 = (rho / r).min(1.0).powi(2);
            3.0 / tau * (s2 - s2 * s2 + s2 * s2 * s2 / 3.0)
        }
    }
}

/// The radius beyond which a profile delivers nothing that counts: its support, or for the
/// untruncated Gaussian (5.4) 4.5 R, outside which lies e^{−40.5} = 2.6e-18 of its power
/// (below round-off of any sum of it), and where F(ρ) ([`radial_primitive`]) is 1/(2π) in
/// double precision.
fn far_radius(radial: &Radial) -> f64 {
    if radial.support().is_finite() {
        radial.support()
    } else {
        4.5 * radial.radius()
    }
}

/// ∫ I_rad over the triangle (spot, a, b) (signed: > 0 when counter-clockwise), a and b
/// relative to the spot: ∫ F(ρ(α)) dα over the angle the edge sweeps, ρ(α) = d / cos α with d
/// the distance of the edge's line from the spot and α measured from its foot, split where
/// the edge crosses the profile's cut-off radius (a kink of F).
fn edge_fan(radial: &Radial, a: [f64; 2], b: [f64; 2]) -> Result<f64> {
    let cross = a[0] * b[1] - a[1] * b[0];
    let (la, lb) = (a[0].hypot(a[1]), b[0].hypot(b[1]));
    if cross.abs() <= 1e-14 * la * lb || la == 0.0 || lb == 0.0 {
        return Ok(0.0); // the spot is on the edge's line: a degenerate fan triangle
    }
    let e = [b[0] - a[0], b[1] - a[1]];
    let le2 = e[0] * e[0] + e[1] * e[1];
    let t = -(a[0] * e[0] + a[1] * e[1]) / le2;
    let foot = [a[0] + t * e[0], a[1] + t * e[1]];
    let d = cross.abs() / le2.sqrt();
    let angle = |p: [f64; 2]| (foot[0] * p[1] - foot[1] * p[0]).atan2(foot[0] * p[0] + foot[1] * p[1]);
    let (alpha_a, alpha_b) = (angle(a), angle(b));
    let far = far_radius(radial);
    if d >= far {
        // The edge lies beyond the profile's reach: F(ρ(α)) = F(far) along all of it.
        let sum = radial_primitive(radial, far) * (alpha_b - alpha_a).abs();
        return Ok(if alpha_b >= alpha_a { sum } else { -sum });
    }
    let f = |al: f64| radial_primitive(radial, d / al.cos());
    let mut cuts = vec![alpha_a.min(alpha_b), alpha_a.max(alpha_b)];
    let support = radial.support();
    if support.is_finite() && d < support {
        let k = (d / support).acos();
        for c in [-k, k] {
            if c > cuts[0] && c < cuts[1] {
                cuts.push(c);
            }
        }
        cuts.sort_by(f64::total_cmp);
    }
    let mut sum = 0.0;
    for w in cuts.windows(2) {
        sum += integrate(f, w[0], w[1], 1e-17, 1e-13, 4096)?;
    }
    Ok(if alpha_b >= alpha_a { sum } else { -sum })
}

/// The continuum integral ∫_{T_xy} I_rad(|x − spot|) dx1 dx2 over a triangle's projection
/// [dimensionless: the fraction of the emitted power per unit absorptivity], exact to ~1e-13
/// relative (three edge fans, adaptive Gauss–Kronrod in the polar angle).
pub fn triangle_power(radial: &Radial, spot: [f64; 2], tri: &SurfaceTriangle) -> Result<f64> {
    let rel = |k: usize| [tri.x[k][0] - spot[0], tri.x[k][1] - spot[1]];
    let (a, b, c) = (rel(0), rel(1), rel(2));
    Ok(edge_fan(radial, a, b)? + edge_fan(radial, b, c)? + edge_fan(radial, c, a)?)
}

/// What one evaluation of the surface flux delivered.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SurfacePowerSummary {
    /// Σ_I Q_I, the rule's power on the lit triangles [W].
    pub delivered_w: f64,
    /// ζ P ∫ I_rad over the lit triangles' projections, the continuum power [W].
    pub continuum_w: f64,
}

impl SurfacePowerSummary {
    /// (delivered − continuum) / continuum, 0 when nothing is lit.
    pub fn relative_error(&self) -> f64 {
        if self.continuum_w > 0.0 {
            (self.delivered_w - self.continuum_w) / self.continuum_w
        } else {
            0.0
        }
    }
}

/// The outline edges `(from node, to node, edge)` with each run of collinear edges that
/// follow one another (through a node where only they meet) joined into one edge: the fans
/// of [`edge_fan`] are additive along a line, so the continuum integral is the same to its
/// tolerance, with one adaptive integral per straight side instead of one per edge.
fn merge_collinear(edges: Vec<(u32, u32, Edge)>) -> Vec<Edge> {
    let mut starting: std::collections::HashMap<u32, Vec<usize>> = std::collections::HashMap::new();
    for (k, e) in edges.iter().enumerate() {
        starting.entry(e.0).or_default().push(k);
    }
    let mut ending: std::collections::HashMap<u32, usize> = std::collections::HashMap::new();
    for e in &edges {
        *ending.entry(e.1).or_default() += 1;
    }
    let straight = |a: &Edge, b: &Edge| {
        let (u, v) = ([a[1][0] - a[0][0], a[1][1] - a[0][1]], [b[1][0] - b[0][0], b[1][1] - b[0][1]]);
        let cross = u[0] * v[1] - u[1] * v[0];
        let dot = u[0] * v[0] + u[1] * v[1];
        dot > 0.0 && cross.abs() <= 1e-12 * u[0].hypot(u[1]) * v[0].hypot(v[1])
    };
    // The edge that continues edge k along its line, when the node between them is a plain
    // point of the outline (one edge in, one out).
    let link: Vec<Option<usize>> = edges
        .iter()
        .map(|e| match (starting.get(&e.1).map(Vec::as_slice), ending.get(&e.1)) {
            (Some(&[f]), Some(&1)) if straight(&e.2, &edges[f].2) => Some(f),
            _ => None,
        })
        .collect();
    let mut continued = vec![false; edges.len()];
    for f in link.iter().flatten() {
        continued[*f] = true;
    }
    let mut out = Vec::new();
    for k in (0..edges.len()).filter(|&k| !continued[k]) {
        let (start, mut end) = (edges[k].2[0], k);
        while let Some(f) = link[end] {
            end = f;
        }
        out.push([start, edges[end].2[1]]);
    }
    out
}

/// A validated surface flux over a fixed set of lit triangles.
#[derive(Debug, Clone)]
pub struct SurfaceFlux {
    radial: Radial,
    zeta: f64,
    rule: TriangleRule,
    triangles: Vec<SurfaceTriangle>,
    /// Edges of the lit set's outline (oriented, counter-clockwise around the lit region):
    /// interior edges cancel in the continuum integral.
    outline: Vec<Edge>,
    /// Per triangle: the centroid (x1, x2) and the largest distance of a vertex from it.
    bounds: Vec<([f64; 2], f64)>,
}

impl SurfaceFlux {
    /// Validates `R > 0`, `ζ ∈ [0, 1]`, `subdivisions >= 1` and the triangles (finite, counter-
    /// clockwise seen from above).
    pub fn new(p: &SurfaceFluxParams, triangles: Vec<SurfaceTriangle>) -> Result<Self> {
        let radial = Radial::new(&RadialParams { kind: p.radial, radius_m: p.radius_m })?;
        let zeta = fraction("absorptivity", p.absorptivity)?;
        positive("subdivisions", p.subdivisions as f64)?;
        for t in &triangles {
            if let Some(v) = t.x.iter().flatten().find(|v| !v.is_finite()) {
                return Err(LaserError::NotFinite { name: "triangle vertices", value: *v });
            }
            if !(t.projected_area() > 0.0) {
                return Err(LaserError::OutOfRange {
                    name: "triangle projected area",
                    value: t.projected_area(),
                    range: "(0, ∞) (laser-facing, counter-clockwise from above)",
                });
            }
        }
        let mut edges: std::collections::HashMap<(u32, u32), usize> = std::collections::HashMap::new();
        let mut list: Vec<Option<(u32, u32, Edge)>> = Vec::new();
        for t in &triangles {
            for k in 0..3 {
                let (i, j) = (t.nodes[k], t.nodes[(k + 1) % 3]);
                let xy = |m: usize| [t.x[m][0], t.x[m][1]];
                if let Some(&pos) = edges.get(&(j, i)) {
                    // The opposite edge of a neighbour: both cancel.
                    list[pos] = None;
                    edges.remove(&(j, i));
                } else {
                    edges.insert((i, j), list.len());
                    list.push(Some((i, j, [xy(k), xy((k + 1) % 3)])));
                }
            }
        }
        let outline = merge_collinear(list.into_iter().flatten().collect());
        let bounds = triangles
            .iter()
            .map(|t| {
                let c =
                    [(t.x[0][0] + t.x[1][0] + t.x[2][0]) / 3.0, (t.x[0][1] + t.x[1][1] + t.x[2][1]) / 3.0];
                let r = t.x.iter().map(|v| (v[0] - c[0]).hypot(v[1] - c[1])).fold(0.0, f64::max);
                (c, r)
            })
            .collect();
        Ok(Self { radial, zeta, rule: TriangleRule::degree5(p.subdivisions), triangles, outline, bounds })
    }

    /// The lit triangles.
    pub fn triangles(&self) -> &[SurfaceTriangle] {
        &self.triangles
    }

    /// The radial profile.
    pub fn radial(&self) -> &Radial {
        &self.radial
    }

    /// Points of the rule per triangle.
    pub fn rule_points(&self) -> usize {
        self.rule.points.len()
    }

    /// ∫ I_rad(|x − spot|) over the lit region (its projection), per watt and before ζ: the
    /// fraction of the beam that hits the body. Exact to ~1e-13 (edge fans of the outline).
    pub fn lit_fraction(&self, spot: [f64; 2]) -> Result<f64> {
        let mut sum = 0.0;
        for e in &self.outline {
            let a = [e[0][0] - spot[0], e[0][1] - spot[1]];
            let b = [e[1][0] - spot[0], e[1][1] - spot[1]];
            sum += edge_fan(&self.radial, a, b)?;
        }
        Ok(sum)
    }

    /// Adds the nodal powers Q_I = ζ P ∫_{T_xy} λ_I I_rad dx (5.3)–(5.5) of the beam at `spot`
    /// with power `power_w` into `out` (indexed by the triangles' node indices) and returns
    /// the rule's total and the continuum power on the lit triangles. Triangles are visited
    /// in their stored order, so the sums do not depend on threads or ranks.
    pub fn nodal_powers(&self, power_w: f64, spot: [f64; 2], out: &mut [f64]) -> Result<SurfacePowerSummary> {
        super::error::non_negative("power_w", power_w)?;
        let scale = self.zeta * power_w;
        let reach = far_radius(&self.radial);
        let mut delivered = 0.0;
        for (t, &(c, r)) in self.triangles.iter().zip(&self.bounds) {
            if (c[0] - spot[0]).hypot(c[1] - spot[1]) > reach + r {
                continue;
            }
            let mut q = [0.0; 3];
            // Levels of refinement of a triangle the cut-off circle crosses: down to R/64.
            let depth = if self.radial.support().is_finite() {
                ((2.0 * r * 64.0 / self.radial.radius()).log2().ceil()).clamp(0.0, MAX_LEVELS as f64) as u32
            } else {
                0
            };
            let corners = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
            self.integrate_triangle(t, spot, corners, 1.0, depth, &mut q);
            let area = t.projected_area();
            for k in 0..3 {
                let qk = scale * area * q[k];
                out[t.nodes[k] as usize] += qk;
                delivered += qk;
            }
        }
        let continuum_w = scale * self.lit_fraction(spot)?;
        Ok(SurfacePowerSummary { delivered_w: delivered, continuum_w })
    }
}

/// Most levels of refinement of a triangle crossed by the profile's cut-off circle.
const MAX_LEVELS: u32 = 10;

impl SurfaceFlux {
    /// Adds ∫ λ_k I_rad over the sub-triangle with barycentric `corners` of `t` (per unit of
    /// t's projected area) into `q`: the rule on it, or, where the cut-off circle r = R of a
    /// truncated profile crosses it and `levels` remain, the same on its four halves.
    fn integrate_triangle(
        &self,
        t: &SurfaceTriangle,
        spot: [f64; 2],
        corners: [[f64; 3]; 3],
        area_fraction: f64,
        levels: u32,
        q: &mut [f64; 3],
    ) {
        let xy = |l: &[f64; 3]| {
            [
                l[0] * t.x[0][0] + l[1] * t.x[1][0] + l[2] * t.x[2][0] - spot[0],
                l[0] * t.x[0][1] + l[1] * t.x[1][1] + l[2] * t.x[2][1] - spot[1],
            ]
        };
        if levels > 0 {
            let p = corners.map(|c| xy(&c));
            let cut = self.radial.support();
            let far = p.iter().map(|v| v[0].hypot(v[1])).fold(0.0, f64::max);
            if far > cut && distance_to_triangle(p) < cut {
                let mid = |a: usize, b: usize| [0, 1, 2].map(|k| 0.5 * (corners[a][k] + corners[b][k]));
                let (m01, m12, m20) = (mid(0, 1), mid(1, 2), mid(2, 0));
                for sub in
                    [[corners[0], m01, m20], [m01, corners[1], m12], [m20, m12, corners[2]], [m12, m20, m01]]
                {
                    self.integrate_triangle(t, spot, sub, 0.25 * area_fraction, levels - 1, q);
                }
                return;
            }
        }
        for (l, w) in self.rule.points.iter().zip(&self.rule.weights) {
            let b = [0, 1, 2].map(|k| l[0] * corners[0][k] + l[1] * corners[1][k] + l[2] * corners[2][k]);
            let x = xy(&b);
            let v = area_fraction * w * self.radial.eval(x[0].hypot(x[1]));
            for k in 0..3 {
                q[k] += b[k] * v;
            }
        }
    }
}

/// Distance from the origin to the triangle `p` in the plane (0 inside).
fn distance_to_triangle(p: [[f64; 2]; 3]) -> f64 {
    let cross = |a: [f64; 2], b: [f64; 2]| a[0] * b[1] - a[1] * b[0];
    let s = [0, 1, 2]
        .map(|k| cross([p[(k + 1) % 3][0] - p[k][0], p[(k + 1) % 3][1] - p[k][1]], [-p[k][0], -p[k][1]]));
    if s.iter().all(|&v| v >= 0.0) || s.iter().all(|&v| v <= 0.0) {
        return 0.0;
    }
    (0..3)
        .map(|k| {
            let (a, b) = (p[k], p[(k + 1) % 3]);
            let e = [b[0] - a[0], b[1] - a[1]];
            let t = (-(a[0] * e[0] + a[1] * e[1]) / (e[0] * e[0] + e[1] * e[1])).clamp(0.0, 1.0);
            (a[0] + t * e[0]).hypot(a[1] + t * e[1])
        })
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn radial(kind: RadialKind) -> Radial {
        Radial::new(&RadialParams { kind, radius_m: 1.0 }).unwrap()
    }

    #[test]
    fn rules_integrate_quintics_exactly_and_sum_to_one() {
        for n in [1, 2, 3] {
            let r = TriangleRule::degree5(n);
            assert_eq!(r.points.len(), 7 * (n * n) as usize);
            let s: f64 = r.weights.iter().sum();
            assert!((s - 1.0).abs() < 1e-14, "{s}");
            // ∫ λ1^a λ2^b over the reference triangle / area = 2 a! b! / (a + b + 2)!
            let fact = |k: u32| (1..=k).map(|i| i as f64).product::<f64>();
            for (a, b) in [(5, 0), (2, 3), (1, 1), (4, 1)] {
                let q: f64 =
                    r.points.iter().zip(&r.weights).map(|(l, w)| w * l[1].powi(a) * l[2].powi(b)).sum();
                let exact = 2.0 * fact(a as u32) * fact(b as u32) / fact(a as u32 + b as u32 + 2);
                assert!((q - exact).abs() < 1e-14, "n {n} ({a},{b}): {q} vs {exact}");
            }
        }
    }

    /// A 7 × 5 grid of unit squares, two triangles each, with a notch (one square left out at
    /// a corner, so the outline has a concave corner): the outline merges into its 6 straight
    /// sides, and the continuum power over it (one fan per side) is the sum of the exact
    /// powers of every triangle (three fans each) to 1e-12, for spots inside, on a side and
    /// far outside, for every profile.
    #[test]
    fn collinear_outline_edges_merge_into_sides_with_the_same_power() {
        let (nx, ny) = (7u32, 5u32);
        let id = |i: u32, j: u32| j * (nx + 1) + i;
        let at = |i: u32, j: u32| [i as f64 * 0.6, j as f64 * 0.6, 0.0];
        let mut triangles = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                if (i, j) == (nx - 1, ny - 1) {
                    continue;
                }
                let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
                let (xa, xb, xc, xd) = (at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
                triangles.push(SurfaceTriangle { nodes: [a, b, c], x: [xa, xb, xc] });
                triangles.push(SurfaceTriangle { nodes: [a, c, d], x: [xa, xc, xd] });
            }
        }
        for kind in [RadialKind::GaussianUntruncated, RadialKind::Gaussian, RadialKind::TopHat] {
            let p = SurfaceFluxParams { radial: kind, radius_m: 1.0, absorptivity: 1.0, subdivisions: 1 };
            let flux = SurfaceFlux::new(&p, triangles.clone()).unwrap();
            assert_eq!(flux.outline.len(), 6, "{kind:?}: {:?}", flux.outline);
            for spot in [[2.1, 1.3], [0.0, 1.5], [4.2, 3.0], [30.0, -20.0]] {
                let merged = flux.lit_fraction(spot).unwrap();
                let each: f64 =
                    triangles.iter().map(|t| triangle_power(&flux.radial, spot, t).unwrap()).sum();
                assert!(
                    (merged - each).abs() <= 1e-12 * each.abs().max(1e-3),
                    "{kind:?} {spot:?}: {merged} vs {each}"
                );
            }
        }
    }

    #[test]
    fn fans_of_a_large_square_around_the_spot_give_the_whole_beam() {
        // A square of side 20 R centred on the spot holds all of (5.5) and the top hat, and
        // all but erf(10√2)² − 1 ≈ 0 of (5.4).
        let sq = [[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]];
        for kind in [
            RadialKind::Gaussian,
            RadialKind::GaussianUntruncated,
            RadialKind::TopHat,
            RadialKind::GusarovBell,
        ] {
            let r = radial(kind);
            let s: f64 = (0..4).map(|k| edge_fan(&r, sq[k], sq[(k + 1) % 4]).unwrap()).sum();
            assert!((s - 1.0).abs() < 1e-13, "{kind:?}: {s}");
        }
    }

    #[test]
    fn a_half_plane_edge_through_the_spot_gives_half_the_beam() {
        // Rectangle [0, 10] × [−10, 10]: the spot sits on its left edge.
        let sq = [[0.0, -10.0], [10.0, -10.0], [10.0, 10.0], [0.0, 10.0]];
        for kind in [RadialKind::Gaussian, RadialKind::GaussianUntruncated, RadialKind::TopHat] {
            let r = radial(kind);
            let s: f64 = (0..4).map(|k| edge_fan(&r, sq[k], sq[(k + 1) % 4]).unwrap()).sum();
            assert!((s - 0.5).abs() < 1e-13, "{kind:?}: {s}");
        }
    }

    #[test]
    fn the_untruncated_gaussian_on_a_rectangle_is_a_product_of_erfs() {
        // ∫ 2/(π) e^{−2(x²+y²)} over [x0, x1] × [y0, y1] = ¼ Π (erf(√2 x1) − erf(√2 x0)).
        let (x0, x1, y0, y1) = (-0.3f64, 1.7f64, 0.2f64, 0.9f64);
        let erf = |x: f64| libm_erf(x);
        let exact = 0.25
            * (erf(2f64.sqrt() * x1) - erf(2f64.sqrt() * x0))
            * (erf(2f64.sqrt() * y1) - erf(2f64.sqrt() * y0));
        let sq = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]];
        let r = radial(RadialKind::GaussianUntruncated);
        let s: f64 = (0..4).map(|k| edge_fan(&r, sq[k], sq[(k + 1) % 4]).unwrap()).sum();
        assert!((s - exact).abs() < 1e-13 * exact, "{s} vs {exact}");
    }

    /// erf(x) = 2/√π ∫_0^x e^{−t²} dt by adaptive quadrature (test only).
    fn libm_erf(x: f64) -> f64 {
        2.0 / std::f64::consts::PI.sqrt() * integrate(|t| (-t * t).exp(), 0.0, x, 1e-17, 1e-15, 4096).unwrap()
    }
}
