//! Quantities of interest of thermal runs (§8.3): max temperature, molten volume, melt depth,
//! consolidation and equilibrium times, the gap indicator (8.12).

use std::collections::BTreeMap;

/// Running trackers of the thermal QoIs.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ThermalQoi {
    /// Highest nodal temperature seen.
    pub max_temperature: f64,
    /// Lowest nodal temperature seen (undershoots below the initial/ambient temperature reveal
    /// the non-M-matrix conduction operator of OTM on steep gradients).
    pub min_temperature: f64,
    /// Largest molten volume seen (Σ v_p with θ_p ≥ T_m).
    pub molten_volume: f64,
    /// Deepest melt seen below the initial top surface.
    pub melt_depth: f64,
    /// First time after irradiation with every node below T_m (after something melted).
    pub consolidation_time: Option<f64>,
    /// First time after irradiation with θ_max − θ_min < 1 K.
    pub equilibrium_time: Option<f64>,
    /// Gap indicator (8.12) at the end, when the scene defines its box.
    pub gap_indicator: Option<f64>,
    /// Initial top of the part (max node z).
    pub top_z: f64,
    /// Melting temperature used.
    pub melting_temperature: Option<f64>,
    /// Whether anything has melted (consolidation is tracked from then on).
    pub melted: bool,
    /// Global id of the node that reached `min_temperature`.
    pub coldest_node: Option<u64>,
    /// Global id of the node that reached `max_temperature`.
    pub hottest_node: Option<u64>,
    /// Lowest material-point temperature θ_p = Σ N_I θ_I seen.
    pub point_min_temperature: f64,
    /// Highest material-point temperature seen.
    pub point_max_temperature: f64,
    /// Most nodes at once below the initial temperature minus 1 K (the discrete maximum
    /// principle's violation count; heat sources never cool).
    pub max_nodes_below_initial: u64,
    /// The melt pool after the last step (derived from the state, not checkpointed).
    #[serde(default)]
    pub pool: Option<MeltPool>,
    /// Longest pool seen (along the scan direction) [m].
    #[serde(default)]
    pub max_pool_length: f64,
    /// Widest pool seen (across the scan direction) [m].
    #[serde(default)]
    pub max_pool_width: f64,
    /// `(ambient θ∞, tolerance)` of the cooling time (`diagnostics.cooled_within_K`): from
    /// the scene, not checkpointed.
    #[serde(default)]
    pub cooled_within: Option<(f64, f64)>,
    /// First time after irradiation with every node within the tolerance of the ambient
    /// temperature (§8.5: "until every node is within 10 K of ambient").
    #[serde(default)]
    pub cooling_time: Option<f64>,
}

impl ThermalQoi {
    /// Trackers for a part whose highest node is at `top_z`.
    pub fn new(top_z: f64, melting_temperature: Option<f64>) -> Self {
        Self {
            top_z,
            melting_temperature,
            max_temperature: f64::NEG_INFINITY,
            min_temperature: f64::INFINITY,
            point_max_temperature: f64::NEG_INFINITY,
            point_min_temperature: f64::INFINITY,
            ..Default::default()
        }
    }

    /// Tracks the cooling time: every node within `tolerance` of `ambient` after irradiation.
    pub fn with_cooling(mut self, ambient: f64, tolerance: Option<f64>) -> Self {
        self.cooled_within = tolerance.map(|t| (ambient, t));
        self
    }

    /// Update after a step ending at `t` (`heating_over`: sources are off from now on), from
    /// all nodes and points (one rank).
    pub fn update(
        &mut self,
        t: f64,
        theta_nodes: &[f64],
        theta_p: &[f64],
        point_z: &[f64],
        volume: &[f64],
        heating_over: bool,
    ) {
        let p = QoiPartial::of(theta_nodes, theta_p, point_z, volume, self.melting_temperature);
        self.apply(t, &p, heating_over);
    }

    /// Update from the extrema and molten volume of all nodes and points (on a distributed
    /// run, the reduction over the ranks of each rank's [`QoiPartial`]).
    pub fn apply(&mut self, t: f64, p: &QoiPartial, heating_over: bool) {
        let (lo, hi) = (p.lo, p.hi);
        self.max_temperature = self.max_temperature.max(hi);
        self.min_temperature = self.min_temperature.min(lo);
        if let Some(tm) = self.melting_temperature {
            if p.volume > 0.0 {
                self.melted = true;
                self.molten_volume = self.molten_volume.max(p.volume);
                self.melt_depth = self.melt_depth.max(self.top_z - p.z_min);
            }
            if heating_over && self.melted && self.consolidation_time.is_none() && hi < tm {
                self.consolidation_time = Some(t);
            }
        }
        if heating_over && self.equilibrium_time.is_none() && hi - lo < 1.0 {
            self.equilibrium_time = Some(t);
        }
        if let Some((ambient, tol)) = self.cooled_within {
            if heating_over && self.cooling_time.is_none() && hi - ambient <= tol && ambient - lo <= tol {
                self.cooling_time = Some(t);
            }
        }
    }

    /// Take the pool of the step just ended (`None`: nothing molten).
    pub fn set_pool(&mut self, pool: Option<MeltPool>) {
        self.track_pool(pool.as_ref());
        self.pool = pool;
    }

    /// Take only the extents of the pool of the step just ended into the longest and widest
    /// seen (a step that is not observed: `pool` keeps the last observed pool).
    pub fn track_pool(&mut self, pool: Option<&MeltPool>) {
        if let Some(p) = pool {
            self.max_pool_length = self.max_pool_length.max(p.length);
            self.max_pool_width = self.max_pool_width.max(p.width);
        }
    }

    /// The QoIs for `summary.json` (unit as key suffix); absent ones are left out.
    pub fn to_map(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        m.insert("max_temperature_K".into(), self.max_temperature);
        m.insert("min_temperature_K".into(), self.min_temperature);
        m.insert("point_max_temperature_K".into(), self.point_max_temperature);
        m.insert("point_min_temperature_K".into(), self.point_min_temperature);
        m.insert("max_nodes_below_initial".into(), self.max_nodes_below_initial as f64);
        m.insert("molten_volume_m3".into(), self.molten_volume);
        m.insert("melt_depth_m".into(), self.melt_depth);
        if let Some(t) = self.consolidation_time {
            m.insert("consolidation_time_s".into(), t);
        }
        if let Some(t) = self.equilibrium_time {
            m.insert("equilibrium_time_s".into(), t);
        }
        if let Some(t) = self.cooling_time {
            m.insert("cooling_time_s".into(), t);
        }
        if let Some(g) = self.gap_indicator {
            m.insert("gap_indicator".into(), g);
        }
        if self.melted {
            m.insert("max_pool_length_m".into(), self.max_pool_length);
            m.insert("max_pool_width_m".into(), self.max_pool_width);
        }
        if let Some(p) = &self.pool {
            m.insert("pool_length_m".into(), p.length);
            m.insert("pool_width_m".into(), p.width);
            m.insert("pool_depth_m".into(), p.depth);
            m.insert("pool_gradient_K_m".into(), p.gradient);
            if let Some(r) = p.rate {
                m.insert("pool_solidification_rate_m_s".into(), r);
            }
            if let Some(c) = p.cooling_rate {
                m.insert("pool_cooling_rate_K_s".into(), c);
            }
        }
        m
    }
}

/// The melt pool now, measured on the material points with θ_p ≥ T_m (so to within about a
/// point spacing): its extents along the scan direction d (length) and across it in the
/// horizontal plane (width), its depth below the part's initial top, and at its trailing
/// point — the molten point farthest behind the spot, next to where the melt solidifies —
/// the thermal gradient G = |∇θ_p|, the solidification rate R = v (∇θ_p·d)/G (the normal
/// speed of a front that moves with the spot at speed v) and the cooling rate G·R = v ∇θ_p·d
/// (−∂θ/∂t of a field steady in the spot's frame).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MeltPool {
    /// Extent along the scan direction [m].
    pub length: f64,
    /// Extent across the scan direction, horizontal [m].
    pub width: f64,
    /// Depth below the initial top [m].
    pub depth: f64,
    /// G at the trailing point [K/m].
    pub gradient: f64,
    /// R at the trailing point [m/s] (`None` while the spot does not move along a track).
    pub rate: Option<f64>,
    /// G·R [K/s] (`None` with `rate`).
    pub cooling_rate: Option<f64>,
}

/// One rank's part of [`MeltPool`]: with s = x·d and w = x·d⊥ (d the horizontal scan
/// direction), the extremes of s, w and z over the pool, and at the trailing point (smallest
/// s; among ties the smallest G, so the choice is the same on any rank count) its G and ∇θ·d.
/// Reduce with min/max over the ranks, then [`Self::pool`].
///
/// The pool is the set of molten points (θ_p ≥ T_m) together with the isotherm θ = T_m
/// located below the point spacing: every point within one spacing of it by the linear model
/// (|θ_p − T_m| ≤ |∇θ_p| ℓ_p, molten or not) is projected onto it by one Newton step,
/// x* = x_p + (T_m − θ_p) ∇θ_p / |∇θ_p|², and the extremes are taken over the molten
/// points and these projections; the trailing G and ∇θ·d are those of the point whose
/// projection (or position) is the trailing extreme. Without the projection the extents
/// are short by up to a spacing and G, R are taken inside the pool: on the peer problem
/// (docs/accuracy.md, "Melt-pool QoIs against the exact pool") R erred by 15–47 % at
/// 10–5 µm edges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoolPartial {
    /// Smallest s (+∞ when nothing is molten).
    pub s_min: f64,
    /// Largest s.
    pub s_max: f64,
    /// Smallest w.
    pub w_min: f64,
    /// Largest w.
    pub w_max: f64,
    /// Lowest z.
    pub z_min: f64,
    /// G at the trailing point.
    pub gradient: f64,
    /// ∇θ·d at the trailing point.
    pub along: f64,
    /// Position of the trailing point (its isotherm projection, or the molten point).
    pub trail: [f64; 3],
    /// Whether a point is molten (the projections alone are no pool; reduce with `any`).
    pub molten: bool,
}

/// The point spacing ℓ_p = (6 v_p)^{1/3} of a point of volume v_p: the edge of the cube that
/// six such tetrahedra fill (a Kuhn cell), the reach of the isotherm projection of
/// [`PoolPartial::of`].
pub fn point_spacing(volume: f64) -> f64 {
    (6.0 * volume).cbrt()
}

/// The spacing ℓ_p ([`point_spacing`]) of a point `off` = T_m − θ_p below the isotherm with
/// |∇θ_p|² = `g2`, when the isotherm projection reaches within it (|off| ≤ |∇θ_p| ℓ_p, g2 > 0);
/// `None` otherwise. Most points are far from the isotherm: they are rejected by the cubes
/// |off|³ > |∇θ_p|³ · 6 v_p (with a margin far above round-off) without the cube root, and the
/// test that decides is the one on ℓ_p itself, so the answer is that of the plain test.
fn projection_reach(off: f64, g2: f64, volume: f64) -> Option<f64> {
    if !(g2 > 0.0) {
        return None;
    }
    // |off|⁶ > |∇θ_p|⁶ (6 v_p)²: the cubes' test squared, without a root.
    let (a2, w) = (off * off, 6.0 * volume);
    if a2 * a2 * a2 > (1.0 + 1e-6) * (g2 * g2 * g2) * (w * w) {
        return None;
    }
    let (a, gn) = (off.abs(), g2.sqrt());
    let ell = point_spacing(volume);
    (a <= gn * ell).then_some(ell)
}

/// `f` over the fixed chunks of `0..n` ([`crate::physics::thermal::CHUNK`] items each) on
/// the thread pool, the results in chunk order: folded in that order by the caller, a
/// reduction gives the same numbers on any thread count.
fn in_chunks<T: Send>(n: usize, f: impl Fn(std::ops::Range<usize>) -> T + Sync) -> Vec<T> {
    use rayon::prelude::*;
    let c = crate::physics::thermal::CHUNK;
    let chunk = |k: usize| f(k * c..((k + 1) * c).min(n));
    if n < crate::physics::thermal::SERIAL_BELOW {
        (0..n.div_ceil(c)).map(chunk).collect()
    } else {
        (0..n.div_ceil(c)).into_par_iter().map(chunk).collect()
    }
}

impl PoolPartial {
    /// The part of the points given (positions, θ_p, ∇θ_p, volumes v_p) at melting
    /// temperature `tm`, for the horizontal unit direction `dir`: the points' chunks in
    /// parallel, merged in order ([`Self::merge`]), so the same as one pass over them.
    pub fn of(
        positions: &[[f64; 3]],
        theta_p: &[f64],
        grad_p: &[[f64; 3]],
        volume: &[f64],
        tm: f64,
        dir: [f64; 2],
    ) -> Self {
        let n = positions.len().min(theta_p.len()).min(grad_p.len()).min(volume.len());
        in_chunks(n, |r| {
            let mut p = Self::empty();
            for i in r {
                p.visit(&positions[i], theta_p[i], &grad_p[i], volume[i], tm, dir);
            }
            p
        })
        .into_iter()
        .fold(Self::empty(), Self::merge)
    }

    /// Nothing molten, no isotherm.
    fn empty() -> Self {
        Self {
            s_min: f64::INFINITY,
            s_max: f64::NEG_INFINITY,
            w_min: f64::INFINITY,
            w_max: f64::NEG_INFINITY,
            z_min: f64::INFINITY,
            gradient: f64::INFINITY,
            along: f64::NAN,
            trail: [f64::INFINITY; 3],
            molten: false,
        }
    }

    /// `self` of some points followed by `later` of the points after them: what one pass over
    /// both gives (the trailing point is replaced only by a strictly smaller s, or the same s
    /// with a strictly smaller G, as in the pass; extremes are exact in any order).
    pub fn merge(self, later: Self) -> Self {
        let take = later.s_min < self.s_min || (later.s_min == self.s_min && later.gradient < self.gradient);
        let t = if take { later } else { self };
        Self {
            s_min: t.s_min,
            gradient: t.gradient,
            along: t.along,
            trail: t.trail,
            s_max: self.s_max.max(later.s_max),
            w_min: self.w_min.min(later.w_min),
            w_max: self.w_max.max(later.w_max),
            z_min: self.z_min.min(later.z_min),
            molten: self.molten || later.molten,
        }
    }

    /// Takes one point (position `x`, θ_p `th`, ∇θ_p `g`, volume `v`) into the partial, as the
    /// pass of [`Self::of`] does point after point.
    fn visit(&mut self, x: &[f64; 3], th: f64, g: &[f64; 3], v: f64, tm: f64, dir: [f64; 2]) {
        let take = |p: &mut Self, x: &[f64; 3], gn: f64| {
            let s = x[0] * dir[0] + x[1] * dir[1];
            let w = -x[0] * dir[1] + x[1] * dir[0];
            if s < p.s_min || (s == p.s_min && gn < p.gradient) {
                p.s_min = s;
                p.gradient = gn;
                p.along = g[0] * dir[0] + g[1] * dir[1];
                p.trail = *x;
            }
            p.s_max = p.s_max.max(s);
            p.w_min = p.w_min.min(w);
            p.w_max = p.w_max.max(w);
            p.z_min = p.z_min.min(z_of(x));
        };
        let g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
        let off = tm - th;
        let reach = projection_reach(off, g2, v);
        if th < tm && reach.is_none() {
            // Neither molten nor next to the isotherm: most points.
            return;
        }
        let gn = g2.sqrt();
        if th >= tm {
            self.molten = true;
            take(self, x, gn);
        }
        if reach.is_some() {
            let t = off / g2;
            let xs = [x[0] + t * g[0], x[1] + t * g[1], x[2] + t * g[2]];
            take(self, &xs, gn);
        }
    }

    /// One rank's sums for the gradient at the trailing point (the reduced [`Self::trail`]):
    /// over the points whose isotherm projection x*_p (as in [`Self::of`]) lies within one
    /// spacing ℓ_p of the anchor, with the hat weight w_p = 1 − |x*_p − anchor| / ℓ_p, the
    /// moments [Σw, Σw ζ, Σw ζ², Σw ∇θ, Σw ζ ∇θ, Σw top] (10 numbers) of ζ = z*_p − top_z,
    /// `top` = 1 where the anchor is on the top plane.
    ///
    /// A single point's gradient is off by O(ℓ/L) in size and tilted by the LME gradient's
    /// scatter; a weighted mean cancels the lateral parts, which vanish at the isotherm's
    /// trailing extreme (its normal there is the scan direction). When the trailing point
    /// lies within one spacing of the part's top (a pool open to the top face) the anchor is
    /// moved up onto the top plane, and [`Self::with_trailing_mean`] fits ∇θ linearly in ζ
    /// and takes it at ζ = 0: the points sit up to a spacing below the top, where ∂θ/∂z of
    /// the pool is large (on the peer problem 0.55 of ∂θ/∂s at 1.25 µm depth), while at the
    /// top the trailing point is where the pool ends. Continuous in the data, so round-off
    /// differences between rank counts stay round-off.
    pub fn trailing_sums(
        positions: &[[f64; 3]],
        theta_p: &[f64],
        grad_p: &[[f64; 3]],
        volume: &[f64],
        tm: f64,
        trail: [f64; 3],
        top_z: f64,
    ) -> [f64; 10] {
        let mut sums = [0.0; 10];
        // Within one spacing of the top: anchor on the top plane (decided per point by the
        // same rule on every rank, so the sums do not depend on the rank count).
        for (((x, &th), g), &v) in positions.iter().zip(theta_p).zip(grad_p).zip(volume) {
            let g2 = g[0] * g[0] + g[1] * g[1] + g[2] * g[2];
            let off = tm - th;
            let Some(ell) = projection_reach(off, g2, v) else {
                continue;
            };
            let on_top = top_z - trail[2] <= ell;
            let anchor_z = if on_top { top_z } else { trail[2] };
            let t = off / g2;
            let xs = [x[0] + t * g[0], x[1] + t * g[1], x[2] + t * g[2]];
            let d = [xs[0] - trail[0], xs[1] - trail[1], xs[2] - anchor_z];
            let w = 1.0 - (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() / ell;
            if w > 0.0 {
                let zeta = xs[2] - top_z;
                sums[0] += w;
                sums[1] += w * zeta;
                sums[2] += w * zeta * zeta;
                for k in 0..3 {
                    sums[3 + k] += w * g[k];
                    sums[6 + k] += w * zeta * g[k];
                }
                if on_top {
                    sums[9] += w;
                }
            }
        }
        sums
    }

    /// Replace the trailing point's G and ∇θ·d by those of the reduced
    /// [`Self::trailing_sums`]: the weighted mean of ∇θ, or — for a trailing point within
    /// one spacing of the top (most of the weight anchored there) — the weighted linear fit
    /// in ζ taken at the top (the mean when the points do not spread in ζ). Unchanged when
    /// the sums are empty.
    pub fn with_trailing_mean(mut self, sums: [f64; 10], dir: [f64; 2]) -> Self {
        let (sw, sz, szz) = (sums[0], sums[1], sums[2]);
        if !(sw > 0.0) {
            return self;
        }
        let mean = [sums[3] / sw, sums[4] / sw, sums[5] / sw];
        let var = szz / sw - (sz / sw) * (sz / sw);
        let spread = szz / sw;
        let g = if sums[9] > 0.5 * sw && var > 1e-6 * spread {
            // g(ζ) = a + b ζ by weighted least squares; g(0) = a = mean − b ζ̄.
            let zbar = sz / sw;
            let mut a = [0.0; 3];
            for k in 0..3 {
                let b = (sums[6 + k] / sw - zbar * mean[k]) / var;
                a[k] = mean[k] - b * zbar;
            }
            a
        } else {
            mean
        };
        self.gradient = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        self.along = g[0] * dir[0] + g[1] * dir[1];
        self
    }

    /// Whether no point is molten.
    pub fn is_empty(&self) -> bool {
        !(self.molten && self.s_min <= self.s_max)
    }

    /// The pool of the reduced partial: `top_z` the part's initial top, `speed` the spot's
    /// speed along `dir` (`None` when it does not move). `None` when nothing is molten.
    pub fn pool(&self, top_z: f64, speed: Option<f64>) -> Option<MeltPool> {
        if self.is_empty() {
            return None;
        }
        let g = self.gradient;
        let rate = speed.filter(|_| g > 0.0).map(|v| v * self.along / g);
        Some(MeltPool {
            length: self.s_max - self.s_min,
            width: self.w_max - self.w_min,
            depth: top_z - self.z_min,
            gradient: g,
            rate,
            cooling_rate: rate.map(|r| g * r),
        })
    }
}

fn z_of(x: &[f64; 3]) -> f64 {
    x[2]
}

/// What one rank contributes to the QoIs of a step: nodal extrema, molten volume Σ v_p over
/// points with θ_p ≥ T_m, and the lowest molten point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QoiPartial {
    /// Lowest nodal temperature.
    pub lo: f64,
    /// Highest nodal temperature.
    pub hi: f64,
    /// Molten volume.
    pub volume: f64,
    /// Lowest z of a molten point (+∞ when none).
    pub z_min: f64,
}

impl QoiPartial {
    /// The partial of some nodes and points.
    pub fn of(
        theta_nodes: &[f64],
        theta_p: &[f64],
        point_z: &[f64],
        volume: &[f64],
        melting_temperature: Option<f64>,
    ) -> Self {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for &v in theta_nodes {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        let (mut vol, mut z_min) = (0.0, f64::INFINITY);
        if let Some(tm) = melting_temperature {
            // The points' chunks in parallel, summed in chunk order.
            let n = theta_p.len().min(point_z.len()).min(volume.len());
            for (v, z) in in_chunks(n, |r| {
                let (mut vol, mut z_min) = (0.0, f64::INFINITY);
                for ((&th, &z), &v) in theta_p[r.clone()].iter().zip(&point_z[r.clone()]).zip(&volume[r]) {
                    if th >= tm {
                        vol += v;
                        z_min = z_min.min(z);
                    }
                }
                (vol, z_min)
            }) {
                vol += v;
                z_min = z_min.min(z);
            }
        }
        Self { lo, hi, volume: vol, z_min }
    }
}

/// One rank's partials of a step over its points, from one parallel pass: the extremes of
/// θ_p, the molten volume Σ v_p (θ_p ≥ T_m) and the lowest molten point, and the melt pool's
/// [`PoolPartial`]. The same numbers as [`extremes`], [`QoiPartial::of`]'s point part and
/// [`PoolPartial::of`] (the volume summed chunk by chunk in the same order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointPartial {
    /// Smallest θ_p.
    pub lo: f64,
    /// Largest θ_p.
    pub hi: f64,
    /// Molten volume.
    pub volume: f64,
    /// Lowest `point_z` of a molten point (+∞ when none).
    pub z_min: f64,
    /// The pool partial along `dir` (with a melting temperature).
    pub pool: Option<PoolPartial>,
}

impl PointPartial {
    /// The partials of the points given (positions, heights `point_z`, θ_p, ∇θ_p, volumes) with
    /// melting temperature `tm` (none: no volume, depth or pool) and horizontal scan direction
    /// `dir`; the chunks of [`crate::physics::thermal::CHUNK`] points in parallel, merged in
    /// order.
    pub fn of(
        positions: &[[f64; 3]],
        point_z: &[f64],
        theta_p: &[f64],
        grad_p: &[[f64; 3]],
        volume: &[f64],
        tm: Option<f64>,
        dir: [f64; 2],
    ) -> Self {
        let pts = PointPartialInputs { positions, point_z, volume, tm, dir };
        let n = pts.len().min(theta_p.len()).min(grad_p.len());
        pts.merge(in_chunks(n, |r| pts.chunk(r.clone(), &theta_p[r.clone()], &grad_p[r])))
    }
}

/// What [`PointPartial`] takes besides θ_p and ∇θ_p: the points' positions, heights and
/// volumes, the melting temperature and the scan direction; its chunks can be taken where
/// θ_p and ∇θ_p are gathered ([`crate::physics::thermal::point_fields_then`]).
#[derive(Debug, Clone, Copy)]
pub struct PointPartialInputs<'a> {
    /// Positions x_p.
    pub positions: &'a [[f64; 3]],
    /// Heights for the melt depth.
    pub point_z: &'a [f64],
    /// Volumes v_p.
    pub volume: &'a [f64],
    /// Melting temperature (none: no volume, depth or pool).
    pub tm: Option<f64>,
    /// Horizontal unit scan direction.
    pub dir: [f64; 2],
}

impl PointPartialInputs<'_> {
    /// Points covered.
    pub fn len(&self) -> usize {
        self.positions.len().min(self.point_z.len()).min(self.volume.len())
    }

    /// Whether no point is covered.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Nothing seen.
    fn empty(&self) -> PointPartial {
        PointPartial {
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
            volume: 0.0,
            z_min: f64::INFINITY,
            pool: self.tm.map(|_| PoolPartial::empty()),
        }
    }

    /// The partial of points `r` (clipped to [`Self::len`]), `theta_p` and `grad_p` holding
    /// theirs from `r.start` on, in one pass.
    pub fn chunk(&self, r: std::ops::Range<usize>, theta_p: &[f64], grad_p: &[[f64; 3]]) -> PointPartial {
        let mut p = self.empty();
        let start = r.start;
        for i in r.start..r.end.min(self.len()) {
            let (th, g) = (theta_p[i - start], &grad_p[i - start]);
            p.lo = p.lo.min(th);
            p.hi = p.hi.max(th);
            if let (Some(tm), Some(pool)) = (self.tm, p.pool.as_mut()) {
                if th >= tm {
                    p.volume += self.volume[i];
                    p.z_min = p.z_min.min(self.point_z[i]);
                }
                pool.visit(&self.positions[i], th, g, self.volume[i], tm, self.dir);
            }
        }
        p
    }

    /// The partials of consecutive chunks, merged in their order.
    pub fn merge(&self, parts: Vec<PointPartial>) -> PointPartial {
        parts.into_iter().fold(self.empty(), |a, b| PointPartial {
            lo: a.lo.min(b.lo),
            hi: a.hi.max(b.hi),
            volume: a.volume + b.volume,
            z_min: a.z_min.min(b.z_min),
            pool: a.pool.zip(b.pool).map(|(x, y)| x.merge(y)),
        })
    }
}

/// The smallest and largest of `values` (±∞ when empty), their chunks in parallel; exact.
pub fn extremes(values: &[f64]) -> (f64, f64) {
    let fold = |(lo, hi): (f64, f64), &t: &f64| (f64::min(lo, t), f64::max(hi, t));
    in_chunks(values.len(), |r| values[r].iter().fold((f64::INFINITY, f64::NEG_INFINITY), fold))
        .into_iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |a, (lo, hi)| (a.0.min(lo), a.1.max(hi)))
}

/// Gap indicator (8.12): one minus the metal volume fraction of the box.
pub fn gap_indicator(lo: [f64; 3], hi: [f64; 3], positions: &[[f64; 3]], volume: &[f64]) -> f64 {
    let vbox = (hi[0] - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2]);
    let inside: f64 = positions
        .iter()
        .zip(volume)
        .filter(|(x, _)| (0..3).all(|k| x[k] >= lo[k] && x[k] <= hi[k]))
        .map(|(_, v)| v)
        .sum();
    1.0 - inside / vbox
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An ellipsoidal pool θ = T_m (1 + (1 − q)/2), q = (ξ/a)² + (y/b)² + (z/c)², ξ = x − x0,
    /// sampled on a cell-centred grid of spacing h below z = 0, scanned along +x at speed v:
    /// length 2a, width 2b, depth c to a fraction of the grid (the isotherm projection: one
    /// Newton step on a quadratic field errs by O(h²/a); measured 0.02–0.09 h); at the
    /// trailing point (ξ ≈ −a) ∇θ = T_m (−ξ/a², −y/b², −z/c²), so G = T_m/a, R = v and
    /// G·R = v T_m/a to O(h/a) (the gradient fitted around the trailing point and taken at
    /// the top: G 0.9 % and R 0.12 % here, 0.3 % and 0.002 % on the narrower axis b; a single
    /// point's G was 4 % and 7 % off).
    #[test]
    fn an_ellipsoidal_pool_is_measured_to_the_grid() {
        let (tm, h, x0, a, b, c, v) = (1700.0, 0.5e-6, 50e-6, 20e-6, 10e-6, 8e-6, 0.8);
        let (mut x, mut th, mut g) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..200 {
            for j in 0..80 {
                for k in 0..40 {
                    let p = [(i as f64 + 0.5) * h, (j as f64 + 0.5) * h - 20e-6, -(k as f64 + 0.5) * h];
                    let xi = p[0] - x0;
                    let q = (xi / a).powi(2) + (p[1] / b).powi(2) + (p[2] / c).powi(2);
                    x.push(p);
                    th.push(tm * (1.0 + 0.5 * (1.0 - q)));
                    g.push([-tm * xi / (a * a), -tm * p[1] / (b * b), -tm * p[2] / (c * c)]);
                }
            }
        }
        // Each point stands for a cell h³; the projection reaches one spacing (6 v)^{1/3}.
        let vol = vec![h * h * h; x.len()];
        let mean = |dir: [f64; 2]| {
            let p = PoolPartial::of(&x, &th, &g, &vol, tm, dir);
            let sums = PoolPartial::trailing_sums(&x, &th, &g, &vol, tm, p.trail, 0.0);
            p.with_trailing_mean(sums, dir)
        };
        let part = mean([1.0, 0.0]);
        let pool = part.pool(0.0, Some(v)).expect("a pool");
        println!(
            "ellipsoid, h = {h:e}: length {:e} (2a {:e}), width {:e} (2b {:e}), depth {:e} (c {:e}), G {:e} (T_m/a {:e}), R {:?}",
            pool.length, 2.0 * a, pool.width, 2.0 * b, pool.depth, c, pool.gradient, tm / a, pool.rate
        );
        assert!((pool.length - 2.0 * a).abs() <= 0.25 * h, "length {:e}", pool.length);
        assert!((pool.width - 2.0 * b).abs() <= 0.25 * h, "width {:e}", pool.width);
        assert!((pool.depth - c).abs() <= 0.25 * h, "depth {:e}", pool.depth);
        let rel = |u: f64, w: f64| (u / w - 1.0).abs();
        assert!(rel(pool.gradient, tm / a) < 0.02, "G {:e} against {:e}", pool.gradient, tm / a);
        assert!(rel(pool.rate.unwrap(), v) < 0.005, "R {:?}", pool.rate);
        assert!(rel(pool.cooling_rate.unwrap(), v * tm / a) < 0.02, "G·R {:?}", pool.cooling_rate);
        // Scanned along −y instead: length and width swap, the trailing point is at y ≈ +b.
        let turned = mean([0.0, -1.0]).pool(0.0, Some(v)).unwrap();
        println!("turned: G {:e} (T_m/b {:e}), R {:?}", turned.gradient, tm / b, turned.rate);
        assert!((turned.length - 2.0 * b).abs() <= 0.25 * h && (turned.width - 2.0 * a).abs() <= 0.25 * h);
        assert!(rel(turned.gradient, tm / b) < 0.02, "G {:e}", turned.gradient);
        // Without a moving spot there is no R; without molten points no pool.
        let still = part.pool(0.0, None).unwrap();
        assert_eq!((still.rate, still.cooling_rate), (None, None));
        assert_eq!(PoolPartial::of(&x, &th, &g, &vol, 1e9, [1.0, 0.0]).pool(0.0, Some(v)), None);
        // The chunks taken in parallel and merged in order are one pass over the points, bit
        // for bit, and so are the fused point partials of a step.
        let dir = [0.6, 0.8];
        let mut serial = PoolPartial::empty();
        for i in 0..x.len() {
            serial.visit(&x[i], th[i], &g[i], vol[i], tm, dir);
        }
        let parallel = PoolPartial::of(&x, &th, &g, &vol, tm, dir);
        assert_eq!(format!("{serial:?}"), format!("{parallel:?}"));
        let z: Vec<f64> = x.iter().map(|p| p[2]).collect();
        let pp = PointPartial::of(&x, &z, &th, &g, &vol, Some(tm), dir);
        assert_eq!(format!("{:?}", pp.pool.unwrap()), format!("{serial:?}"));
        let (lo, hi) = th.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &t| (a.min(t), b.max(t)));
        assert_eq!((pp.lo, pp.hi), (lo, hi));
        let molten: Vec<usize> = (0..x.len()).filter(|&i| th[i] >= tm).collect();
        let volume: f64 = molten.iter().map(|&i| vol[i]).sum();
        assert!((pp.volume - volume).abs() <= 1e-12 * volume, "{} vs {volume}", pp.volume);
        assert_eq!(pp.z_min, molten.iter().map(|&i| z[i]).fold(f64::INFINITY, f64::min));
    }

    /// The trailers of a ThermalQoi: the longest and widest pools seen survive a step without
    /// a pool, and the summary lists them once something melted.
    #[test]
    fn pool_extremes_are_kept() {
        let mut q = ThermalQoi::new(0.0, Some(1700.0));
        let pool = |l: f64, w: f64| MeltPool {
            length: l,
            width: w,
            depth: 1e-6,
            gradient: 1e7,
            rate: Some(0.5),
            cooling_rate: Some(5e6),
        };
        q.melted = true;
        q.set_pool(Some(pool(3e-5, 1e-5)));
        q.set_pool(Some(pool(2e-5, 2e-5)));
        q.set_pool(None);
        let m = q.to_map();
        assert_eq!((m["max_pool_length_m"], m["max_pool_width_m"]), (3e-5, 2e-5));
        assert!(!m.contains_key("pool_length_m"));
    }
}
