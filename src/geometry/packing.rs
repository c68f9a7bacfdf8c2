//! Seeded rain-deposition packing of spherical powder particles on a substrate.
//!
//! Particles are dropped one after another (in index order) from above at a random `(x, y)`
//! inside a rectangular region and come to rest on the substrate top or on already placed
//! particles (Visscher–Bolsterli deposition, simplified): a vertical fall to the first
//! contact; on a particle, a roll down along it (vertical plane through both centers) until
//! it touches a second body (bisection to a tiny gap) or reaches the equator and falls again;
//! touching a second particle, a roll down the valley of the two (the circle of positions
//! touching both) to its lowest point, where it rests if both contact forces are
//! compressive and otherwise keeps rolling on one; a third contact, the substrate or a side
//! wall of the region ends the motion (no stability check of three-contact rests).
//! Every random draw comes from [`super::random`] keyed by `(seed, stream, particle index)`.
//! Overlap queries loop over the placed particles (O(n²) for a bed of a few hundred
//! particles; the bed generator is not a hot path).

use super::random::{normal, streams, uniform};
use super::GeometryError;

/// Kinds of particle size distribution a scene or a pack file names (`distribution = "uniform" | "log-normal"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DistributionKind {
    Uniform,
    LogNormal,
}

/// Built-in packing variants.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BuiltinPacking {
    /// Rain deposition followed by [`crate::geometry::settle_bed`].
    #[default]
    Settled,
    /// Rain deposition alone (the packing before settling was added; density 0.31–0.45).
    Rain,
}

/// Size distribution of particle diameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum DiameterDistribution {
    /// Uniform in `[d_min, d_max]`.
    Uniform { d_min: f64, d_max: f64 },
    /// Normal `(mean, std_dev)` truncated to `[d_min, d_max]` (rejection sampling).
    TruncatedNormal { mean: f64, std_dev: f64, d_min: f64, d_max: f64 },
    /// Log-normal: `ln d` normal with mean `ln median` and standard deviation
    /// `ln geometric_std`, truncated to `[d_min, d_max]` (rejection sampling). The usual fit of
    /// a metal powder's laser-diffraction sieve curve; build it from D10/D50/D90 with
    /// [`DiameterDistribution::log_normal_from_quantiles`].
    LogNormal { median: f64, geometric_std: f64, d_min: f64, d_max: f64 },
}

/// The standard normal quantile at 0.9, z₀.₉ = Φ⁻¹(0.9) (so D10 and D90 lie at ∓z₀.₉ σ).
pub const Z90: f64 = 1.281_551_565_544_600_4;

/// One spherical particle.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Particle {
    pub center: [f64; 3],
    pub radius: f64,
}

/// Input of [`rain_deposition`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RainParams {
    /// Number of particles to drop.
    pub count: usize,
    pub diameters: DiameterDistribution,
    /// Rectangular drop region `[x_min, x_max] × [y_min, y_max]`; particles stay inside.
    pub region_min: [f64; 2],
    pub region_max: [f64; 2],
    /// Height `z` of the substrate top.
    pub substrate_top: f64,
    pub seed: u64,
}

/// A deposited bed.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PackedBed {
    pub particles: Vec<Particle>,
    pub region_min: [f64; 2],
    pub region_max: [f64; 2],
    pub substrate_top: f64,
}

const GAP: f64 = 1e-9; // relative gap left between touching bodies (times the radius)

impl PackedBed {
    /// Height of the bed above the substrate top: the highest particle top.
    pub fn bed_height(&self) -> f64 {
        self.particles.iter().map(|p| p.center[2] + p.radius - self.substrate_top).fold(0.0, f64::max)
    }

    /// Packing density: solid volume fraction of the box spanned by the region and the
    /// heights `[substrate_top, substrate_top + height]`; particle volume above the box top
    /// is cut off exactly (spherical caps). Particles lie inside the region horizontally.
    pub fn packing_density(&self, height: f64) -> f64 {
        let top = self.substrate_top + height;
        let solid: f64 = self
            .particles
            .iter()
            .map(|p| {
                let r = p.radius;
                let h = (top - (p.center[2] - r)).clamp(0.0, 2.0 * r); // cap height below `top`
                std::f64::consts::PI * h * h * (3.0 * r - h) / 3.0
            })
            .sum();
        let area = (self.region_max[0] - self.region_min[0]) * (self.region_max[1] - self.region_min[1]);
        solid / (area * height)
    }

    /// Largest overlap `r_i + r_j − |c_i − c_j|` over all pairs (negative: all separated).
    pub fn max_overlap(&self) -> f64 {
        let mut worst = f64::NEG_INFINITY;
        for (i, a) in self.particles.iter().enumerate() {
            for b in &self.particles[i + 1..] {
                worst = worst.max(a.radius + b.radius - distance(&a.center, &b.center));
            }
        }
        worst
    }

    /// Largest penetration `substrate_top − (z_c − r)` of a particle into the substrate.
    pub fn max_substrate_penetration(&self) -> f64 {
        self.particles
            .iter()
            .map(|p| self.substrate_top - (p.center[2] - p.radius))
            .fold(f64::NEG_INFINITY, f64::max)
    }
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn invalid(name: &'static str, reason: String) -> GeometryError {
    GeometryError::InvalidParameter { name, reason }
}

impl DiameterDistribution {
    /// The log-normal through the number quantiles D10 < D50 < D90, truncated to
    /// `[d_min, d_max]`: the least-squares fit of `ln d = μ + σ z` to the three points
    /// `(−z₀.₉, ln D10)`, `(0, ln D50)`, `(z₀.₉, ln D90)`, i.e. `μ = (ln D10 + ln D50 + ln D90)/3`
    /// and `σ = ln(D90/D10) / (2 z₀.₉)`; exact when D50² = D10·D90. The quantiles are of the
    /// number distribution (each particle counts once), before truncation.
    pub fn log_normal_from_quantiles(
        d10: f64,
        d50: f64,
        d90: f64,
        d_min: f64,
        d_max: f64,
    ) -> Result<Self, GeometryError> {
        if !(d10.is_finite() && d10 > 0.0 && d50 > d10 && d90 > d50 && d90.is_finite()) {
            return Err(invalid("diameters", format!("need 0 < D10 < D50 < D90, got {d10}, {d50}, {d90}")));
        }
        let mu = (d10.ln() + d50.ln() + d90.ln()) / 3.0;
        let sigma = (d90 / d10).ln() / (2.0 * Z90);
        let dist =
            DiameterDistribution::LogNormal { median: mu.exp(), geometric_std: sigma.exp(), d_min, d_max };
        dist.validate()?;
        Ok(dist)
    }

    /// The nominal median diameter (the D50 a packing window is measured in): the middle of
    /// a uniform range, the mean of a truncated normal, the median of a log-normal (all
    /// before truncation, clamped to `[d_min, d_max]`).
    pub fn nominal_d50(&self) -> f64 {
        match *self {
            DiameterDistribution::Uniform { d_min, d_max } => 0.5 * (d_min + d_max),
            DiameterDistribution::TruncatedNormal { mean, d_min, d_max, .. } => mean.clamp(d_min, d_max),
            DiameterDistribution::LogNormal { median, d_min, d_max, .. } => median.clamp(d_min, d_max),
        }
    }

    /// Smallest and largest admissible diameter `(d_min, d_max)`.
    pub fn bounds(&self) -> (f64, f64) {
        match *self {
            DiameterDistribution::Uniform { d_min, d_max }
            | DiameterDistribution::TruncatedNormal { d_min, d_max, .. }
            | DiameterDistribution::LogNormal { d_min, d_max, .. } => (d_min, d_max),
        }
    }

    /// Checks the parameters; returns `(d_min, d_max)`.
    pub fn validate(&self) -> Result<(f64, f64), GeometryError> {
        let (lo, hi) = match *self {
            DiameterDistribution::Uniform { d_min, d_max } => (d_min, d_max),
            DiameterDistribution::LogNormal { median, geometric_std, d_min, d_max } => {
                if !(median.is_finite() && median > 0.0 && geometric_std.is_finite() && geometric_std >= 1.0)
                {
                    return Err(invalid(
                        "diameters",
                        format!("log-normal needs median > 0 and geometric_std ≥ 1, got {median}, {geometric_std}"),
                    ));
                }
                (d_min, d_max)
            }
            DiameterDistribution::TruncatedNormal { mean, std_dev, d_min, d_max } => {
                if !(std_dev.is_finite() && std_dev >= 0.0 && mean.is_finite()) {
                    return Err(invalid("diameters.std_dev", format!("must be ≥ 0, got {std_dev}")));
                }
                (d_min, d_max)
            }
        };
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi >= lo) {
            return Err(invalid("diameters", format!("need 0 < d_min ≤ d_max, got [{lo}, {hi}]")));
        }
        Ok((lo, hi))
    }

    /// Diameter of particle `i` for `seed` (stream [`streams::PACKING_DIAMETER`]).
    pub fn sample(&self, seed: u64, i: u64) -> f64 {
        match *self {
            DiameterDistribution::Uniform { d_min, d_max } => {
                d_min + (d_max - d_min) * uniform(seed, streams::PACKING_DIAMETER, i)
            }
            DiameterDistribution::TruncatedNormal { mean, std_dev, d_min, d_max } => {
                for k in 0..256u64 {
                    let d = mean + std_dev * normal(seed, streams::PACKING_DIAMETER, (i << 8) | k);
                    if (d_min..=d_max).contains(&d) {
                        return d;
                    }
                }
                mean.clamp(d_min, d_max)
            }
            DiameterDistribution::LogNormal { median, geometric_std, d_min, d_max } => {
                let (mu, sigma) = (median.ln(), geometric_std.ln());
                for k in 0..256u64 {
                    let d = (mu + sigma * normal(seed, streams::PACKING_DIAMETER, (i << 8) | k)).exp();
                    if (d_min..=d_max).contains(&d) {
                        return d;
                    }
                }
                median.clamp(d_min, d_max)
            }
        }
    }
}

/// Rain deposition of `params.count` spheres (see the module documentation).
pub fn rain_deposition(params: &RainParams) -> Result<PackedBed, GeometryError> {
    let (_, d_max) = params.diameters.validate()?;
    let (lo, hi) = (params.region_min, params.region_max);
    for k in 0..2 {
        if !(lo[k].is_finite() && hi[k].is_finite() && hi[k] - lo[k] > d_max) {
            return Err(invalid(
                "region",
                format!("region side {k} ({} .. {}) must exceed the largest diameter {d_max}", lo[k], hi[k]),
            ));
        }
    }
    if !params.substrate_top.is_finite() {
        return Err(invalid("substrate_top", "must be finite".into()));
    }
    let mut placed: Vec<Particle> = Vec::with_capacity(params.count);
    for i in 0..params.count as u64 {
        let r = 0.5 * params.diameters.sample(params.seed, i);
        let x = lo[0] + r + (hi[0] - lo[0] - 2.0 * r) * uniform(params.seed, streams::PACKING_DROP, 2 * i);
        let y =
            lo[1] + r + (hi[1] - lo[1] - 2.0 * r) * uniform(params.seed, streams::PACKING_DROP, 2 * i + 1);
        let c = settle(&placed, [x, y], r, params, i);
        placed.push(Particle { center: c, radius: r });
    }
    Ok(PackedBed { particles: placed, region_min: lo, region_max: hi, substrate_top: params.substrate_top })
}

enum Contact {
    Substrate,
    Particle(usize),
}

/// Vertical fall of a sphere of radius `r` at `xy`, starting at height `z_start`:
/// the resting height and what it rests on.
fn fall(placed: &[Particle], xy: [f64; 2], r: f64, z_top: f64, z_start: f64) -> (f64, Contact) {
    let mut z = z_top + r * (1.0 + GAP);
    let mut on = Contact::Substrate;
    for (j, p) in placed.iter().enumerate() {
        let s = r + p.radius;
        let d2 = (xy[0] - p.center[0]).powi(2) + (xy[1] - p.center[1]).powi(2);
        if d2 < s * s {
            let zc = p.center[2] + (s * s - d2).sqrt() + GAP * r;
            if zc > z && zc <= z_start + GAP * r {
                z = zc;
                on = Contact::Particle(j);
            }
        }
    }
    (z, on)
}

/// What blocks a position: nothing, the substrate or a wall, or particle `k`.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Blocker {
    Free,
    Static,
    Particle(usize),
}

#[allow(clippy::needless_range_loop)]
fn blocker(placed: &[Particle], c: &[f64; 3], r: f64, params: &RainParams, skip: [usize; 2]) -> Blocker {
    if c[2] - r < params.substrate_top {
        return Blocker::Static;
    }
    for k in 0..2 {
        if c[k] - r < params.region_min[k] || c[k] + r > params.region_max[k] {
            return Blocker::Static;
        }
    }
    for (j, p) in placed.iter().enumerate() {
        if j != skip[0] && j != skip[1] && distance(c, &p.center) < r + p.radius {
            return Blocker::Particle(j);
        }
    }
    Blocker::Free
}

enum Roll {
    /// Came to rest at the position.
    Rest([f64; 3]),
    /// Rolled off (no support below): fall again from the position.
    Fall([f64; 3]),
    /// Touched particle `k` while rolling on the previous one(s).
    Touch([f64; 3], usize),
}

/// Moves along the path `at(t)`, `t ∈ [0, 1]`, from a free `at(0)`; stops just before the
/// first blocked position (bisection to a tiny gap).
fn follow(
    placed: &[Particle],
    r: f64,
    params: &RainParams,
    skip: [usize; 2],
    at: &dyn Fn(f64) -> [f64; 3],
    steps: usize,
) -> (f64, Blocker) {
    let mut t_ok = 0.0;
    for k in 1..=steps {
        let t = k as f64 / steps as f64;
        let b = blocker(placed, &at(t), r, params, skip);
        if b == Blocker::Free {
            t_ok = t;
            continue;
        }
        let (mut t_bad, mut hit) = (t, b);
        for _ in 0..48 {
            let tm = 0.5 * (t_ok + t_bad);
            match blocker(placed, &at(tm), r, params, skip) {
                Blocker::Free => t_ok = tm,
                bm => {
                    t_bad = tm;
                    hit = bm;
                }
            }
        }
        return (t_ok, hit);
    }
    (1.0, Blocker::Free)
}

/// Roll on particle `j` from `x0` (touching it) in the vertical plane through both centers,
/// down to the equator of `j`.
fn roll_on_one(placed: &[Particle], j: usize, x0: [f64; 3], r: f64, params: &RainParams, i: u64) -> Roll {
    let cj = placed[j].center;
    let s = (r + placed[j].radius) * (1.0 + GAP);
    let (dx, dy) = (x0[0] - cj[0], x0[1] - cj[1]);
    let dh = (dx * dx + dy * dy).sqrt();
    let (ux, uy) = if dh > 1e-12 * s {
        (dx / dh, dy / dh)
    } else {
        let a = 2.0 * std::f64::consts::PI * uniform(params.seed, streams::PACKING_ROLL, i);
        (a.cos(), a.sin())
    };
    let theta0 = if x0[2] >= cj[2] { (dh / s).clamp(0.0, 1.0).asin() } else { std::f64::consts::FRAC_PI_2 };
    let span = std::f64::consts::FRAC_PI_2 - theta0;
    let at = |t: f64| {
        let th = theta0 + span * t;
        [cj[0] + s * th.sin() * ux, cj[1] + s * th.sin() * uy, cj[2] + s * th.cos()]
    };
    let (t, hit) = follow(placed, r, params, [j, usize::MAX], &at, 200);
    match hit {
        Blocker::Free => Roll::Fall(at(1.0)),
        Blocker::Static => Roll::Rest(at(t)),
        Blocker::Particle(k) => Roll::Touch(at(t), k),
    }
}

fn sub3(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot3(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn unit3(a: [f64; 3]) -> Option<[f64; 3]> {
    let l = dot3(&a, &a).sqrt();
    (l > 1e-12).then(|| [a[0] / l, a[1] / l, a[2] / l])
}

/// Roll in the valley of particles `j` and `k` from `x0` (touching both): along the circle of
/// positions touching both, down to its lowest point. At the lowest point the particle rests
/// if both contact forces balancing gravity are compressive; otherwise it keeps rolling on
/// the particle whose force is compressive (`Touch` with that particle).
fn roll_on_two(placed: &[Particle], j: usize, k: usize, x0: [f64; 3], r: f64, params: &RainParams) -> Roll {
    let (cj, ck) = (placed[j].center, placed[k].center);
    let (sj, sk) = ((r + placed[j].radius) * (1.0 + GAP), (r + placed[k].radius) * (1.0 + GAP));
    let d = distance(&cj, &ck);
    let e = match unit3(sub3(&ck, &cj)) {
        Some(e) => e,
        None => return Roll::Rest(x0),
    };
    let a = (sj * sj - sk * sk + d * d) / (2.0 * d);
    let rho2 = sj * sj - a * a;
    if rho2 <= 0.0 {
        return Roll::Rest(x0);
    }
    let rho = rho2.sqrt();
    let m = [cj[0] + a * e[0], cj[1] + a * e[1], cj[2] + a * e[2]];
    let rel = sub3(&x0, &m);
    let proj = dot3(&rel, &e);
    let u = match unit3([rel[0] - proj * e[0], rel[1] - proj * e[1], rel[2] - proj * e[2]]) {
        Some(u) => u,
        None => return Roll::Rest(x0),
    };
    let v = [e[1] * u[2] - e[2] * u[1], e[2] * u[0] - e[0] * u[2], e[0] * u[1] - e[1] * u[0]];
    let w = match unit3([e[2] * e[0], e[2] * e[1], e[2] * e[2] - 1.0]) {
        Some(w) => w,                  // lowest direction: −ẑ projected perpendicular to e
        None => return Roll::Rest(x0), // vertical pair: the valley is horizontal
    };
    let phi_end = dot3(&w, &v).atan2(dot3(&w, &u));
    let at = |t: f64| {
        let ph = phi_end * t;
        let (c, s) = (ph.cos(), ph.sin());
        [
            m[0] + rho * (c * u[0] + s * v[0]),
            m[1] + rho * (c * u[1] + s * v[1]),
            m[2] + rho * (c * u[2] + s * v[2]),
        ]
    };
    let (t, hit) = follow(placed, r, params, [j, k], &at, 200);
    let x = at(t);
    match hit {
        Blocker::Static => Roll::Rest(x),
        Blocker::Particle(_) => Roll::Rest(x), // three contacts
        Blocker::Free => {
            // equilibrium f_j n_j + f_k n_k = ẑ at the valley bottom
            let (nj, nk) = (sub3(&x, &cj), sub3(&x, &ck));
            let (a11, a12, a22) = (dot3(&nj, &nj), dot3(&nj, &nk), dot3(&nk, &nk));
            let det = a11 * a22 - a12 * a12;
            let (b1, b2) = (nj[2], nk[2]);
            let fj = (a22 * b1 - a12 * b2) / det;
            let fk = (a11 * b2 - a12 * b1) / det;
            if fj >= 0.0 && fk >= 0.0 {
                Roll::Rest(x)
            } else if fj < 0.0 && fk >= 0.0 {
                Roll::Touch(x, k)
            } else if fk < 0.0 && fj >= 0.0 {
                Roll::Touch(x, j)
            } else {
                Roll::Fall(x)
            }
        }
    }
}

fn settle(placed: &[Particle], xy: [f64; 2], r: f64, params: &RainParams, i: u64) -> [f64; 3] {
    let (z, on) = fall(placed, xy, r, params.substrate_top, f64::INFINITY);
    let mut x = [xy[0], xy[1], z];
    let mut on = match on {
        Contact::Substrate => return x,
        Contact::Particle(j) => j,
    };
    let mut rolling_on_one_from_valley = false;
    for _round in 0..256 {
        let step = roll_on_one(placed, on, x, r, params, i);
        let step = match step {
            Roll::Touch(xt, k) if !rolling_on_one_from_valley || k != on => {
                let r2 = roll_on_two(placed, on, k, xt, r, params);
                match r2 {
                    Roll::Touch(x2, keep) => {
                        // released from the other particle: keep rolling on `keep`
                        x = x2;
                        on = keep;
                        rolling_on_one_from_valley = true;
                        continue;
                    }
                    other => other,
                }
            }
            other => other,
        };
        rolling_on_one_from_valley = false;
        match step {
            Roll::Rest(xr) | Roll::Touch(xr, _) => return xr,
            Roll::Fall(xf) => {
                let (z, c) = fall(placed, [xf[0], xf[1]], r, params.substrate_top, xf[2]);
                x = [xf[0], xf[1], z];
                match c {
                    Contact::Substrate => return x,
                    Contact::Particle(j) => on = j,
                }
            }
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_bed_is_admissible() {
        let p = RainParams {
            count: 30,
            diameters: DiameterDistribution::Uniform { d_min: 1.0, d_max: 1.5 },
            region_min: [0.0, 0.0],
            region_max: [4.0, 4.0],
            substrate_top: 0.0,
            seed: 1,
        };
        let bed = rain_deposition(&p).unwrap();
        assert!(bed.max_overlap() <= 1e-12, "{}", bed.max_overlap());
        assert!(bed.max_substrate_penetration() <= 0.0);
        let rho = bed.packing_density(bed.bed_height());
        assert!(rho > 0.2 && rho < 0.74, "{rho}");
    }

    #[test]
    fn cap_volume_is_exact() {
        let bed = PackedBed {
            particles: vec![Particle { center: [0.5, 0.5, 1.0], radius: 1.0 }],
            region_min: [0.0, 0.0],
            region_max: [1.0, 1.0],
            substrate_top: 0.0,
        };
        // half the sphere below z = 1
        let half = 2.0 / 3.0 * std::f64::consts::PI;
        assert!((bed.packing_density(1.0) - half).abs() < 1e-14);
        assert!((bed.packing_density(2.0) * 2.0 - 2.0 * half).abs() < 1e-14);
    }

    #[test]
    fn bad_parameters_are_rejected() {
        let mut p = RainParams {
            count: 3,
            diameters: DiameterDistribution::Uniform { d_min: 2.0, d_max: 1.0 },
            region_min: [0.0, 0.0],
            region_max: [4.0, 4.0],
            substrate_top: 0.0,
            seed: 1,
        };
        assert!(rain_deposition(&p).unwrap_err().to_string().contains("d_min"));
        p.diameters = DiameterDistribution::Uniform { d_min: 1.0, d_max: 5.0 };
        assert!(rain_deposition(&p).unwrap_err().to_string().contains("region"));
    }
}
