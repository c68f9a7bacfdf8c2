//! Parameters of the ray tracer (serde) and the discretization rules of §7.1–7.2:
//! ray speed (7.2), time step of ray creation (7.5) and rays per level (7.6).

use serde::{Deserialize, Serialize};

use super::error::{in_range, positive, RayError, Result};
use super::fresnel::Reflectivity;

/// Everything the ray tracer needs besides the beam (power, path, radial profile) and the
/// material points. Units are SI. `None` means "choose by the seed's rule" (documented at each
/// field).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RayParams {
    /// Seed of the counter-based generator placing the rays (keyed by `(seed, level, index)`).
    #[serde(default)]
    pub seed: u64,
    /// Absorption radius `r_abs` [m] of (7.4) and (7.9); the seed uses 8 µm (§7.4).
    pub r_abs_m: f64,
    /// Optical extinction `β` of the absorption weights (7.4); the seed sets `β = 1`.
    #[serde(default = "one")]
    pub beta_abs: f64,
    /// Time step of ray creation `Δt_r` [s]; default `ratio_dt_r · Δt` (7.5).
    #[serde(default)]
    pub dt_r_s: Option<f64>,
    /// `Δt_r / Δt` used when `dt_r_s` is not given; (7.5) asks for ≤ 10.
    #[serde(default = "ten")]
    pub ratio_dt_r: f64,
    /// Rays per level `n_rpl`; default from (7.6) with the safety factor below.
    #[serde(default)]
    pub rays_per_level: Option<u32>,
    /// Safety factor `C` of (7.6), > 1; the seed uses 15.
    #[serde(default = "fifteen")]
    pub n_rpl_safety: f64,
    /// Lower bound of (7.6) on the rays per level (50 in the seed).
    #[serde(default = "fifty")]
    pub n_rpl_min: u32,
    /// Reduced ray speed `k_red |v_r|` [m/s]; default the largest admissible value of (7.2),
    /// `C v̄_p^{1/3} / Δt`. A faster ray is moved in sub-steps that each respect (7.2).
    #[serde(default)]
    pub speed_m_s: Option<f64>,
    /// Courant number `C ∈ (0, 1]` of (7.2); the seed uses 2/3.
    #[serde(default = "two_thirds")]
    pub cfl: f64,
    /// Laser axis (direction of the emitted rays); need not be normalized; must point
    /// downwards (`d_z < 0`). Default `−e_z`. Any incidence angle is allowed.
    #[serde(default = "down")]
    pub direction: [f64; 3],
    /// Reflected fraction of the ray energy: Fresnel (7.12) by default (`n̂ = 2.4`, `μ̂ = 1`).
    #[serde(default)]
    pub reflectivity: Reflectivity,
    /// Bisection iterations of the anchor point (7.7); ten in the seed.
    #[serde(default = "ten_u32")]
    pub anchor_iterations: u32,
    /// Guard: a ray incident on the surface after this many reflections is terminated (its
    /// energy is booked as `terminated`).
    #[serde(default = "max_refl")]
    pub max_reflections: u32,
    /// Guard: a ray whose energy drops below this fraction of its initial energy is
    /// terminated. In [0, 1).
    #[serde(default = "min_frac")]
    pub min_energy_fraction: f64,
    /// Margin [m] added to the bounding box of the points (and above the emission plane);
    /// a ray outside this box that moves away from it has escaped. Default
    /// `2 · max(r_abs, r_det_max)`.
    #[serde(default)]
    pub domain_margin_m: Option<f64>,
    /// Relative cut-off of the color gradient below which a point normal is zero (see
    /// [`super::normals`]). In [0, 1). Used by [`super::normals::point_normals`] callers.
    /// Default 1e-8: it zeroes the round-off gradients of the interior of regular clouds
    /// (|c_p| ~ 1e-15 max |c|), which (7.8) would turn into unit normals that tilt n_refl on a
    /// flat face by ~50°, and nothing on TetGen clouds (interior |c_p| ≥ 8e-3 max |c|). 0 is
    /// (7.8) exactly.
    #[serde(default = "normal_cut")]
    pub normal_threshold: f64,
    /// How the point normals enter n_refl (7.9): `"gradient"` (the default) weights each
    /// point's unit normal by |c_p| / max |c| of its color gradient, so that the interior
    /// points of an irregular cloud, whose color gradient is discretization noise of random
    /// direction (ch. 9), count little against the surface points; `"unit"` is (7.8) as in
    /// the seed, every point normal of length 1. On TetGen plates at 80° incidence the unit
    /// form absorbs 5.5 / 0.9 points more than 1 − R(θ) at 4 / 2 µm edges, the weighted form
    /// 2.8 / −0.9 (`cargo test --test rays grazing -- --nocapture`).
    #[serde(default)]
    pub normal_weighting: NormalWeighting,
    /// Time of the first ray level [s]; level `k` is created at `start_s + k Δt_r`.
    #[serde(default)]
    pub start_s: f64,
    /// Bound on the sub-steps of one ray in one call (guards against absurd speed / Δt).
    #[serde(default = "max_sub")]
    pub max_substeps: u32,
    /// Bound on the rays created in one call.
    #[serde(default = "max_new")]
    pub max_new_rays_per_step: u64,
}

/// The weighting of the point normals in n_refl (7.9); see [`RayParams::normal_weighting`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NormalWeighting {
    /// |c_p| / max |c| times the unit normal.
    #[default]
    Gradient,
    /// The unit normals of (7.8).
    Unit,
}

fn one() -> f64 {
    1.0
}
fn ten() -> f64 {
    10.0
}
fn ten_u32() -> u32 {
    10
}
fn fifteen() -> f64 {
    15.0
}
fn fifty() -> u32 {
    50
}
fn two_thirds() -> f64 {
    2.0 / 3.0
}
fn down() -> [f64; 3] {
    [0.0, 0.0, -1.0]
}
fn max_refl() -> u32 {
    50
}
fn min_frac() -> f64 {
    1e-6
}
fn normal_cut() -> f64 {
    1e-8
}
fn max_sub() -> u32 {
    10_000
}
fn max_new() -> u64 {
    10_000_000
}

impl RayParams {
    /// The seed's settings (§7.3–7.4) with absorption radius `r_abs` [m]: `β = 1`, `C = 2/3`,
    /// Fresnel with `n̂ = 2.4`, `μ̂ = 1`, ten anchor iterations, `Δt_r` and `n_rpl` from
    /// (7.5)–(7.6).
    pub fn seed_defaults(r_abs_m: f64) -> RayParams {
        RayParams {
            seed: 0,
            r_abs_m,
            beta_abs: one(),
            dt_r_s: None,
            ratio_dt_r: ten(),
            rays_per_level: None,
            n_rpl_safety: fifteen(),
            n_rpl_min: fifty(),
            speed_m_s: None,
            cfl: two_thirds(),
            direction: down(),
            reflectivity: Reflectivity::default(),
            anchor_iterations: ten_u32(),
            max_reflections: max_refl(),
            min_energy_fraction: min_frac(),
            domain_margin_m: None,
            normal_threshold: normal_cut(),
            normal_weighting: NormalWeighting::default(),
            start_s: 0.0,
            max_substeps: max_sub(),
            max_new_rays_per_step: max_new(),
        }
    }

    /// Checks every field; the error names the offending key.
    pub fn validate(&self) -> Result<()> {
        positive("r_abs_m", self.r_abs_m)?;
        in_range("beta_abs", self.beta_abs, 0.0, f64::INFINITY, false, true, "[0, ∞)")?;
        if let Some(t) = self.dt_r_s {
            positive("dt_r_s", t)?;
        }
        positive("ratio_dt_r", self.ratio_dt_r)?;
        if let Some(n) = self.rays_per_level {
            in_range("rays_per_level", n as f64, 1.0, f64::INFINITY, false, true, "[1, ∞)")?;
        }
        in_range("n_rpl_safety", self.n_rpl_safety, 0.0, 1e9, true, false, "(0, 1e9]")?;
        if let Some(v) = self.speed_m_s {
            positive("speed_m_s", v)?;
        }
        in_range("cfl", self.cfl, 0.0, 1.0, true, false, "(0, 1]")?;
        unit_down(&self.direction)?;
        self.reflectivity.validate()?;
        in_range("anchor_iterations", self.anchor_iterations as f64, 0.0, 60.0, false, false, "[0, 60]")?;
        in_range("min_energy_fraction", self.min_energy_fraction, 0.0, 1.0, false, true, "[0, 1)")?;
        if let Some(m) = self.domain_margin_m {
            in_range("domain_margin_m", m, 0.0, f64::INFINITY, false, true, "[0, ∞)")?;
        }
        in_range("normal_threshold", self.normal_threshold, 0.0, 1.0, false, true, "[0, 1)")?;
        in_range("start_s", self.start_s, f64::NEG_INFINITY, f64::INFINITY, true, true, "finite")?;
        in_range("max_substeps", self.max_substeps as f64, 1.0, f64::INFINITY, false, true, "[1, ∞)")?;
        in_range(
            "max_new_rays_per_step",
            self.max_new_rays_per_step as f64,
            1.0,
            f64::INFINITY,
            false,
            true,
            "[1, ∞)",
        )?;
        Ok(())
    }
}

/// The unit laser axis from `d`; it must be finite, non-zero and point downwards
/// (`d_z / |d| <= −1e-6`), so that every ray leaves the emission plane towards the part.
pub fn unit_down(d: &[f64; 3]) -> Result<[f64; 3]> {
    let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if !(l.is_finite() && l > 0.0) {
        return Err(RayError::BadVector {
            name: "direction",
            reason: format!("{d:?} is zero or not finite"),
        });
    }
    let u = [d[0] / l, d[1] / l, d[2] / l];
    if !(u[2] <= -1e-6) {
        return Err(RayError::BadVector {
            name: "direction",
            reason: format!("{d:?} does not point downwards (its z component must be < 0)"),
        });
    }
    Ok(u)
}

/// Laser discretization in time and space chosen by the seed's rules.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RayDiscretization {
    /// Time step of ray creation `Δt_r = ratio · Δt` (7.5) [s].
    pub dt_r_s: f64,
    /// Rays per level `n_rpl = max(⌈C A_laser / (π r_abs²)⌉, n_min)` (7.6).
    pub rays_per_level: u32,
}

/// Defaults of (7.5)–(7.6): `Δt_r = ratio · Δt` (the seed: `ratio = 10`, the largest value
/// (7.5) admits) and `n_rpl = max(⌈C A_laser / (π r_abs²)⌉, n_min)` with the spot area
/// `A_laser = π R²` (the seed: `C = 15`, `n_min = 50`; `R = r_abs = 20, 8 µm` gives 94, §7.4).
/// The ceiling makes the count the smallest integer that satisfies the inequality.
pub fn default_discretization(
    dt_thermal: f64,
    ratio: f64,
    beam_radius: f64,
    r_abs: f64,
    safety: f64,
    n_min: u32,
) -> Result<RayDiscretization> {
    let dt = positive("dt_thermal", dt_thermal)?;
    let ratio = positive("ratio_dt_r", ratio)?;
    let r = positive("beam radius", beam_radius)?;
    let ra = positive("r_abs_m", r_abs)?;
    let c = positive("n_rpl_safety", safety)?;
    let n = (c * r * r / (ra * ra)).ceil();
    if !(n < 4.0e9) {
        return Err(RayError::OutOfRange { name: "rays_per_level", value: n, range: "< 4e9 (7.6)" });
    }
    Ok(RayDiscretization { dt_r_s: ratio * dt, rays_per_level: (n as u32).max(n_min).max(1) })
}

/// The largest reduced ray speed `k_red |v_r| = C v̄_p^{1/3} / Δt` admitted by (7.2) [m/s].
pub fn admissible_speed(cfl: f64, mean_volume: f64, dt_thermal: f64) -> Result<f64> {
    let c = in_range("cfl", cfl, 0.0, 1.0, true, false, "(0, 1]")?;
    let v = positive("mean point volume", mean_volume)?;
    let dt = positive("dt_thermal", dt_thermal)?;
    Ok(c * v.cbrt() / dt)
}
