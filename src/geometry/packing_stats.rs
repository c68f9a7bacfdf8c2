//! Diagnostics of a sphere packing: the solid fraction in a box window (exact sphere–box
//! intersection volumes) and the mean coordination number.
//!
//! The volume of a sphere inside an axis-aligned box is `∫ A(ρ(z)) dz` over the box's heights,
//! with `A` the area of the horizontal disk of radius `ρ(z) = √(R² − (z − z_c)²)` inside the
//! box's rectangle. `A` is in closed form (inclusion–exclusion of disk ∩ quadrant areas, each
//! an integral of `√(ρ² − u²)`); the height integral is Gauss–Legendre in `θ` with
//! `z = z_c + R sin θ` (which removes the square-root end points at the poles), split where
//! the disk starts to cross a rectangle edge or corner, so that every piece is smooth inside
//! and only algebraic `(ρ − d)^{3/2}` end points remain: the relative error of one sphere's
//! volume is below 1e-9 (tests: periodic lattices in boxes of whole periods at any offset
//! give π/6 and π/(3√2) to 1e-10). Neighbour queries go through a cell list, never all pairs.

use std::collections::HashMap;

use super::Particle;

/// Area of the disk of radius `rho` centred at the origin inside `{u ≤ x, v ≤ y}`.
fn disk_quadrant_area(rho: f64, x: f64, y: f64) -> f64 {
    if rho <= 0.0 || x <= -rho || y <= -rho {
        return 0.0;
    }
    // P(u) = ∫₀ᵘ √(ρ² − t²) dt
    let p = |u: f64| {
        let u = u.clamp(-rho, rho);
        0.5 * (u * (rho * rho - u * u).max(0.0).sqrt() + rho * rho * (u / rho).clamp(-1.0, 1.0).asin())
    };
    let s = |a: f64, b: f64| if b > a { p(b) - p(a) } else { 0.0 };
    let xc = x.min(rho);
    if y >= rho {
        return 2.0 * s(-rho, xc);
    }
    let w = (rho * rho - y * y).sqrt();
    // |u| < w: the chord is cut at v = y (height y + √(ρ² − u²)); |u| > w: whole chord if y > 0
    let (a, b) = (-w, xc.min(w));
    let mut area = if b > a { y * (b - a) + s(a, b) } else { 0.0 };
    if y > 0.0 {
        area += 2.0 * s(-rho, xc.min(-w)) + 2.0 * s(w, xc);
    }
    area
}

/// Area of the disk of radius `rho` centred at the origin inside `[x0, x1] × [y0, y1]`.
pub fn disk_rectangle_area(rho: f64, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
    if x1 <= x0 || y1 <= y0 {
        return 0.0;
    }
    let f = |x, y| disk_quadrant_area(rho, x, y);
    (f(x1, y1) - f(x0, y1) - f(x1, y0) + f(x0, y0)).max(0.0)
}

/// Gauss–Legendre nodes and weights on `[−1, 1]` (Newton on `P_n`, Golub–Welsch start).
fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=n {
                let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        out.push((x, 2.0 / ((1.0 - x * x) * dp * dp)));
    }
    out
}

/// Volume of the sphere `(c, r)` inside the box `[lo, hi]` (see the module documentation).
pub fn sphere_box_volume(c: &[f64; 3], r: f64, lo: &[f64; 3], hi: &[f64; 3]) -> f64 {
    let full = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    if (0..3).any(|k| c[k] + r <= lo[k] || c[k] - r >= hi[k]) {
        return 0.0;
    }
    if (0..3).all(|k| c[k] - r >= lo[k] && c[k] + r <= hi[k]) {
        return full;
    }
    let (x0, x1, y0, y1) = (lo[0] - c[0], hi[0] - c[0], lo[1] - c[1], hi[1] - c[1]);
    let th_lo = ((lo[2] - c[2]) / r).clamp(-1.0, 1.0).asin();
    let th_hi = ((hi[2] - c[2]) / r).clamp(-1.0, 1.0).asin();
    // heights where the disk radius equals a distance to an edge line or a corner
    let mut cuts = vec![th_lo, th_hi];
    let dists = [x0.abs(), x1.abs(), y0.abs(), y1.abs()];
    let mut all = dists.to_vec();
    for dx in [x0, x1] {
        for dy in [y0, y1] {
            all.push(dx.hypot(dy));
        }
    }
    for d in all {
        if d < r {
            let t = (d / r).acos();
            for th in [t, -t] {
                if th > th_lo && th < th_hi {
                    cuts.push(th);
                }
            }
        }
    }
    cuts.sort_by(f64::total_cmp);
    thread_local! {
        static GL: Vec<(f64, f64)> = gauss_legendre(24);
    }
    GL.with(|gl| {
        let mut vol = 0.0;
        for w in cuts.windows(2) {
            let (a, b) = (w[0], w[1]);
            if b <= a {
                continue;
            }
            let sub = 4;
            for s in 0..sub {
                let (sa, sb) =
                    (a + (b - a) * s as f64 / sub as f64, a + (b - a) * (s + 1) as f64 / sub as f64);
                let (m, h) = (0.5 * (sa + sb), 0.5 * (sb - sa));
                for &(x, wt) in gl {
                    let th = m + h * x;
                    let rho = r * th.cos();
                    vol += wt * h * disk_rectangle_area(rho, x0, x1, y0, y1) * r * th.cos();
                }
            }
        }
        vol.min(full)
    })
}

/// Solid volume fraction of the box `[lo, hi]`: `Σ |sphere ∩ box| / |box|`.
pub fn window_density(particles: &[Particle], lo: &[f64; 3], hi: &[f64; 3]) -> f64 {
    let vol: f64 = (0..3).map(|k| hi[k] - lo[k]).product();
    let solid: f64 = particles.iter().map(|p| sphere_box_volume(&p.center, p.radius, lo, hi)).sum();
    solid / vol
}

/// All pairs `i < j` with `|c_i − c_j| < (r_i + r_j)·(1 + rel) + abs`, sorted, through a cell
/// list of cells of side `2 r_max (1 + rel) + abs`.
pub fn pairs_within(particles: &[Particle], rel: f64, abs: f64) -> Vec<(usize, usize)> {
    let r_max = particles.iter().map(|p| p.radius).fold(0.0, f64::max);
    let cell = 2.0 * r_max * (1.0 + rel) + abs;
    if particles.is_empty() || cell <= 0.0 {
        return Vec::new();
    }
    let key = |c: &[f64; 3]| {
        [(c[0] / cell).floor() as i64, (c[1] / cell).floor() as i64, (c[2] / cell).floor() as i64]
    };
    let mut grid: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    for (i, p) in particles.iter().enumerate() {
        grid.entry(key(&p.center)).or_default().push(i);
    }
    let mut pairs = Vec::new();
    for (i, p) in particles.iter().enumerate() {
        let k = key(&p.center);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(list) = grid.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) else { continue };
                    for &j in list {
                        if j <= i {
                            continue;
                        }
                        let q = &particles[j];
                        let lim = (p.radius + q.radius) * (1.0 + rel) + abs;
                        let d2 = (0..3).map(|a| (p.center[a] - q.center[a]).powi(2)).sum::<f64>();
                        if d2 < lim * lim {
                            pairs.push((i, j));
                        }
                    }
                }
            }
        }
    }
    pairs.sort_unstable();
    pairs
}

/// Contacts per particle: the pairs with a gap `|c_i − c_j| − (r_i + r_j)` below
/// `tolerance · (r_i + r_j)` (overlapping pairs count).
pub fn contact_counts(particles: &[Particle], tolerance: f64) -> Vec<usize> {
    let mut z = vec![0usize; particles.len()];
    for (i, j) in pairs_within(particles, tolerance, 0.0) {
        z[i] += 1;
        z[j] += 1;
    }
    z
}

/// Largest overlap `(r_i + r_j − |c_i − c_j|) / min(r_i, r_j)` over all pairs (0 when none
/// overlap).
pub fn max_relative_overlap(particles: &[Particle]) -> f64 {
    pairs_within(particles, 0.0, 0.0)
        .into_iter()
        .map(|(i, j)| {
            let (a, b) = (&particles[i], &particles[j]);
            let d = (0..3).map(|k| (a.center[k] - b.center[k]).powi(2)).sum::<f64>().sqrt();
            (a.radius + b.radius - d) / a.radius.min(b.radius)
        })
        .fold(0.0, f64::max)
}

/// The measuring window of a bed on a plate at `plate_z` inside side walls at
/// `region_min`/`region_max`: heights `[plate_z + z_from·d50, plate_z + z_to·d50]`, sides
/// `wall_margin·d50` away from each wall.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PackingWindow {
    pub lo: [f64; 3],
    pub hi: [f64; 3],
}

impl PackingWindow {
    /// The window of the issue: 1 to 3 D50 above the plate, one D50 from the side walls.
    pub fn standard(region_min: [f64; 2], region_max: [f64; 2], plate_z: f64, d50: f64) -> Self {
        Self::new(region_min, region_max, plate_z, d50, 1.0, 3.0, 1.0)
    }

    /// A window `z_from..z_to` D50 above the plate, `wall_margin` D50 from the side walls.
    pub fn new(
        region_min: [f64; 2],
        region_max: [f64; 2],
        plate_z: f64,
        d50: f64,
        z_from: f64,
        z_to: f64,
        wall_margin: f64,
    ) -> Self {
        let m = wall_margin * d50;
        Self {
            lo: [region_min[0] + m, region_min[1] + m, plate_z + z_from * d50],
            hi: [region_max[0] - m, region_max[1] - m, plate_z + z_to * d50],
        }
    }

    /// Whether `c` lies inside.
    pub fn contains(&self, c: &[f64; 3]) -> bool {
        (0..3).all(|k| c[k] >= self.lo[k] && c[k] <= self.hi[k])
    }

    /// Whether the window is a non-empty box.
    pub fn is_valid(&self) -> bool {
        (0..3).all(|k| self.hi[k] > self.lo[k])
    }
}

/// What [`packing_report`] measures.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PackingReport {
    /// Number of particles in the bed.
    pub particles: usize,
    /// The measuring window (m).
    pub window_min_m: [f64; 3],
    pub window_max_m: [f64; 3],
    /// Solid volume fraction in the window (exact sphere–box volumes).
    pub density: f64,
    /// Mean number of particle–particle contacts of the particles whose centres lie in the
    /// window (wall and plate contacts not counted).
    pub coordination_window: f64,
    /// Particles whose centres lie in the window.
    pub particles_in_window: usize,
    /// Mean contacts over the whole bed.
    pub coordination_all: f64,
    /// Relative gap below which two particles touch (times `r_i + r_j`).
    pub contact_tolerance: f64,
    /// Largest overlap over the smaller radius.
    pub max_relative_overlap: f64,
    /// Height of the highest particle top above the plate (m).
    pub bed_height_m: f64,
}

/// Density and coordination of `particles` on a plate at `plate_z` (see [`PackingReport`]).
pub fn packing_report(
    particles: &[Particle],
    window: &PackingWindow,
    plate_z: f64,
    contact_tolerance: f64,
) -> PackingReport {
    let z = contact_counts(particles, contact_tolerance);
    let inside: Vec<usize> =
        (0..particles.len()).filter(|&i| window.contains(&particles[i].center)).collect();
    let mean = |ids: &mut dyn Iterator<Item = usize>| {
        let (s, n) = ids.fold((0usize, 0usize), |(s, n), i| (s + z[i], n + 1));
        if n == 0 {
            0.0
        } else {
            s as f64 / n as f64
        }
    };
    PackingReport {
        particles: particles.len(),
        window_min_m: window.lo,
        window_max_m: window.hi,
        density: window_density(particles, &window.lo, &window.hi),
        coordination_window: mean(&mut inside.iter().copied()),
        particles_in_window: inside.len(),
        coordination_all: mean(&mut (0..particles.len())),
        contact_tolerance,
        max_relative_overlap: max_relative_overlap(particles),
        bed_height_m: particles.iter().map(|p| p.center[2] + p.radius - plate_z).fold(0.0, f64::max),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disk_rectangle_area_limits() {
        let pi = std::f64::consts::PI;
        assert!((disk_rectangle_area(1.0, -2.0, 2.0, -2.0, 2.0) - pi).abs() < 1e-14);
        assert!((disk_rectangle_area(1.0, 0.0, 2.0, -2.0, 2.0) - pi / 2.0).abs() < 1e-14);
        assert!((disk_rectangle_area(1.0, 0.0, 2.0, 0.0, 2.0) - pi / 4.0).abs() < 1e-14);
        assert!((disk_rectangle_area(1.0, -0.5, 0.5, -0.5, 0.5) - 1.0).abs() < 1e-14);
        // a segment: x ≥ 0.5 cuts acos(0.5) − 0.5·√0.75
        let seg = (0.5f64).acos() - 0.5 * 0.75f64.sqrt();
        assert!((disk_rectangle_area(1.0, 0.5, 3.0, -3.0, 3.0) - seg).abs() < 1e-14);
        // y ≤ −0.5 (negative y branch) gives the same segment
        assert!((disk_rectangle_area(1.0, -3.0, 3.0, -3.0, -0.5) - seg).abs() < 1e-14);
    }

    #[test]
    fn sphere_box_volume_halves_and_caps() {
        let full = 4.0 / 3.0 * std::f64::consts::PI;
        let v = sphere_box_volume(&[0.0; 3], 1.0, &[0.0, -5.0, -5.0], &[5.0, 5.0, 5.0]);
        assert!((v - full / 2.0).abs() < 1e-12 * full, "{v}");
        let v = sphere_box_volume(&[0.0; 3], 1.0, &[0.0, 0.0, 0.0], &[5.0, 5.0, 5.0]);
        assert!((v - full / 8.0).abs() < 1e-12 * full, "{v}");
        // cap of height h = 0.5: π h² (3 − h)/3
        let v = sphere_box_volume(&[0.0; 3], 1.0, &[-5.0, -5.0, 0.5], &[5.0, 5.0, 5.0]);
        let cap = std::f64::consts::PI * 0.25 * 2.5 / 3.0;
        assert!((v - cap).abs() < 1e-12, "{v} vs {cap}");
    }
}
