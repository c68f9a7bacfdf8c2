//! Pack files: a powder layer to generate. TOML, every table `deny_unknown_fields`, every
//! value validated with its unit; errors name the key (`diameters.d50_m`), `--set` overrides
//! are applied to the tree before deserialization like a scene's. Every default is one of
//! the `default_*` functions below (the built-in settling's are [`SettleParams::default`]).
#![allow(non_snake_case)] // units are part of key names: youngs_modulus_Pa

use std::path::Path;

use serde::{Deserialize, Serialize};

pub use crate::geometry::{BuiltinPacking, DistributionKind};
use crate::geometry::{DiameterDistribution, SettleParams};
use crate::scene::SceneError;

/// Which engine packs the layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Engine {
    /// Rain deposition, then settling with overlap removal (in-process, no dependency).
    #[default]
    Builtin,
    /// The LIGGGHTS DEM binary (Debian package `liggghts`): Hertz contacts, gravity, walls.
    Liggghts,
}

/// A pack file as written.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PackSpec {
    /// Free text shown in outputs.
    #[serde(default)]
    pub title: String,
    /// The engine (`--engine` overrides it).
    #[serde(default)]
    pub engine: Engine,
    /// Seed of the diameters, the initial positions and the built-in settling.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Number of particles; give it or `layer_thickness_m`.
    pub count: Option<usize>,
    /// Layer thickness: particles are drawn until their volume fills `region × thickness`
    /// at the nominal solid fraction [`NOMINAL_FILL`]; give it or `count`.
    pub layer_thickness_m: Option<f64>,
    /// Lower (x, y) corner of the plate between the side walls.
    pub region_min_m: [f64; 2],
    /// Upper (x, y) corner.
    pub region_max_m: [f64; 2],
    /// Height of the plate.
    #[serde(default)]
    pub plate_z_m: f64,
    /// The diameter distribution.
    pub diameters: DiametersSpec,
    /// Where density and coordination are measured.
    #[serde(default)]
    pub window: WindowSpec,
    /// The built-in engine.
    #[serde(default)]
    pub builtin: BuiltinSpec,
    /// The LIGGGHTS engine.
    #[serde(default)]
    pub liggghts: LiggghtsSpec,
}

/// The solid fraction a `layer_thickness_m` is filled to when it sets the particle count.
pub const NOMINAL_FILL: f64 = 0.6;

/// Diameter distribution of a pack file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiametersSpec {
    /// `"log-normal"` (from `d10_m`, `d50_m`, `d90_m`) or `"uniform"` (in `[min_m, max_m]`).
    pub distribution: DistributionKind,
    /// Number quantiles of a log-normal.
    pub d10_m: Option<f64>,
    pub d50_m: Option<f64>,
    pub d90_m: Option<f64>,
    /// Truncation (log-normal) or range (uniform).
    pub min_m: f64,
    pub max_m: f64,
}

/// The measuring window in D50 (the distribution's nominal median).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WindowSpec {
    /// Lower height above the plate.
    #[serde(default = "default_window_from")]
    pub from_d50: f64,
    /// Upper height above the plate.
    #[serde(default = "default_window_to")]
    pub to_d50: f64,
    /// Distance from each side wall.
    #[serde(default = "default_wall_margin")]
    pub wall_margin_d50: f64,
    /// Two particles touch when their gap is below this fraction of `r_i + r_j`.
    #[serde(default = "default_contact_tolerance")]
    pub contact_tolerance: f64,
}

impl Default for WindowSpec {
    fn default() -> Self {
        Self {
            from_d50: default_window_from(),
            to_d50: default_window_to(),
            wall_margin_d50: default_wall_margin(),
            contact_tolerance: default_contact_tolerance(),
        }
    }
}

/// The built-in engine's knobs.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BuiltinSpec {
    /// Settled (default) or the bare rain deposition.
    #[serde(default)]
    pub packing: BuiltinPacking,
    /// Settling parameters (defaults: [`SettleParams::default`]).
    #[serde(default)]
    pub settle: SettleSpec,
}

/// Optional overrides of [`SettleParams`].
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SettleSpec {
    pub cycles: Option<usize>,
    pub gravity_step: Option<f64>,
    pub shake: Option<f64>,
    pub sweeps: Option<usize>,
}

impl SettleSpec {
    /// The settling parameters: the defaults with the given overrides.
    pub fn params(&self) -> SettleParams {
        let d = SettleParams::default();
        SettleParams {
            cycles: self.cycles.unwrap_or(d.cycles),
            gravity_step: self.gravity_step.unwrap_or(d.gravity_step),
            shake: self.shake.unwrap_or(d.shake),
            sweeps: self.sweeps.unwrap_or(d.sweeps),
            ..d
        }
    }
}

/// The LIGGGHTS engine's material and run parameters (SI). The defaults model SS316L powder
/// with a Young's modulus reduced about 2000× (193 GPa → 1e8 Pa), the usual DEM speed-up:
/// the Rayleigh time step grows with `E^{-1/2}` while contact overlaps stay below 1 % of a
/// diameter for the impact speeds of a settling layer (≤ 0.1 m/s), so the packing is that of
/// rigid spheres.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiggghtsSpec {
    /// The executable (on `PATH` or a path).
    #[serde(default = "default_liggghts_binary")]
    pub binary: String,
    #[serde(default = "default_youngs_modulus")]
    pub youngs_modulus_Pa: f64,
    #[serde(default = "default_poisson_ratio")]
    pub poisson_ratio: f64,
    #[serde(default = "default_density")]
    pub density_kg_m3: f64,
    /// Coefficient of restitution (particle–particle and particle–wall).
    #[serde(default = "default_restitution")]
    pub restitution: f64,
    /// Coulomb sliding friction coefficient.
    #[serde(default = "default_friction")]
    pub friction: f64,
    /// Rolling friction coefficient (`rolling_friction cdt`), 0 = none.
    #[serde(default = "default_rolling_friction")]
    pub rolling_friction: f64,
    #[serde(default = "default_gravity")]
    pub gravity_m_s2: f64,
    /// Time step as a fraction of the Rayleigh time of the smallest particle.
    #[serde(default = "default_rayleigh_fraction")]
    pub rayleigh_fraction: f64,
    /// Settled when the translational kinetic energy is below this fraction of
    /// `N · m₅₀ g D50` (N particles of the D50 mass lifted by one D50).
    #[serde(default = "default_ke_fraction")]
    pub ke_fraction: f64,
    /// Steps between two kinetic-energy checks.
    #[serde(default = "default_check_steps")]
    pub check_steps: u64,
    /// Simulated time after which the settling stops, settled or not (reported).
    #[serde(default = "default_max_time")]
    pub max_time_s: f64,
    /// Wall-clock limit of the LIGGGHTS process.
    #[serde(default = "default_timeout")]
    pub timeout_s: f64,
}

impl Default for LiggghtsSpec {
    fn default() -> Self {
        Self {
            binary: default_liggghts_binary(),
            youngs_modulus_Pa: default_youngs_modulus(),
            poisson_ratio: default_poisson_ratio(),
            density_kg_m3: default_density(),
            restitution: default_restitution(),
            friction: default_friction(),
            rolling_friction: default_rolling_friction(),
            gravity_m_s2: default_gravity(),
            rayleigh_fraction: default_rayleigh_fraction(),
            ke_fraction: default_ke_fraction(),
            check_steps: default_check_steps(),
            max_time_s: default_max_time(),
            timeout_s: default_timeout(),
        }
    }
}

fn default_seed() -> u64 {
    1
}
fn default_window_from() -> f64 {
    1.0
}
fn default_window_to() -> f64 {
    3.0
}
fn default_wall_margin() -> f64 {
    1.0
}
fn default_contact_tolerance() -> f64 {
    1e-3
}
fn default_liggghts_binary() -> String {
    "liggghts".into()
}
fn default_youngs_modulus() -> f64 {
    1e8
}
fn default_poisson_ratio() -> f64 {
    0.3
}
/// SS316L, table 8.1 of the dissertation.
fn default_density() -> f64 {
    7980.0
}
fn default_restitution() -> f64 {
    0.5
}
fn default_friction() -> f64 {
    0.3
}
fn default_rolling_friction() -> f64 {
    0.05
}
fn default_gravity() -> f64 {
    9.81
}
fn default_rayleigh_fraction() -> f64 {
    0.15
}
fn default_ke_fraction() -> f64 {
    1e-3
}
fn default_check_steps() -> u64 {
    2000
}
fn default_max_time() -> f64 {
    0.05
}
fn default_timeout() -> f64 {
    600.0
}

/// A validated pack file.
#[derive(Debug, Clone)]
pub struct Pack {
    pub spec: PackSpec,
    pub diameters: DiameterDistribution,
    /// The resolved file (after overrides), as TOML.
    pub resolved_toml: String,
}

fn positive(path: &str, v: f64, unit: &str) -> Result<(), SceneError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SceneError::new(path, format!("must be a positive number ({unit}), got {v}")))
    }
}

/// Read a pack file, apply `--set` overrides and validate.
pub fn load(path: &Path, overrides: &[String]) -> Result<Pack, SceneError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| SceneError::new("<file>", format!("cannot read {}: {e}", path.display())))?;
    parse(&text, overrides)
}

/// Parse pack text, apply overrides, deserialize and validate.
pub fn parse(text: &str, overrides: &[String]) -> Result<Pack, SceneError> {
    let mut value: toml::Value = text
        .parse::<toml::Table>()
        .map(toml::Value::Table)
        .map_err(|e| SceneError::new("<file>", format!("invalid TOML: {}", e.message().trim())))?;
    for o in overrides {
        crate::scene::apply_override(&mut value, o)?;
    }
    let resolved_toml = toml::to_string(&value).map_err(|e| SceneError::new("<file>", e.to_string()))?;
    let spec: PackSpec = serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        crate::scene::serde_error_to_scene(&path, &inner.to_string(), "missing required key")
    })?;
    let diameters = validate(&spec)?;
    Ok(Pack { spec, diameters, resolved_toml })
}

fn validate(s: &PackSpec) -> Result<DiameterDistribution, SceneError> {
    let d = &s.diameters;
    positive("diameters.min_m", d.min_m, "m")?;
    positive("diameters.max_m", d.max_m, "m")?;
    if d.max_m < d.min_m {
        return Err(SceneError::new("diameters.max_m", "must be >= diameters.min_m (m)"));
    }
    let dist = match d.distribution {
        DistributionKind::Uniform => {
            for (k, v) in [("d10_m", d.d10_m), ("d50_m", d.d50_m), ("d90_m", d.d90_m)] {
                if v.is_some() {
                    return Err(SceneError::new(
                        format!("diameters.{k}"),
                        "only for distribution = \"log-normal\"",
                    ));
                }
            }
            DiameterDistribution::Uniform { d_min: d.min_m, d_max: d.max_m }
        }
        DistributionKind::LogNormal => {
            let mut q = [0.0; 3];
            for (i, (k, v)) in
                [("d10_m", d.d10_m), ("d50_m", d.d50_m), ("d90_m", d.d90_m)].into_iter().enumerate()
            {
                let path = format!("diameters.{k}");
                q[i] = v.ok_or_else(|| {
                    SceneError::new(&path, "missing: a log-normal needs d10_m, d50_m and d90_m")
                })?;
                positive(&path, q[i], "m")?;
            }
            if !(q[0] < q[1] && q[1] < q[2]) {
                return Err(SceneError::new("diameters.d50_m", "need d10_m < d50_m < d90_m"));
            }
            if !(d.min_m < q[1] && q[1] < d.max_m) {
                return Err(SceneError::new(
                    "diameters.min_m",
                    "the truncation [min_m, max_m] must contain d50_m",
                ));
            }
            DiameterDistribution::log_normal_from_quantiles(q[0], q[1], q[2], d.min_m, d.max_m)
                .map_err(|e| SceneError::new("diameters", e.to_string()))?
        }
    };
    match (s.count, s.layer_thickness_m) {
        (Some(0), _) => return Err(SceneError::new("count", "must be >= 1")),
        (Some(_), Some(_)) => {
            return Err(SceneError::new("layer_thickness_m", "give count or layer_thickness_m, not both"))
        }
        (None, None) => return Err(SceneError::new("count", "missing: give count or layer_thickness_m")),
        (None, Some(t)) => positive("layer_thickness_m", t, "m")?,
        (Some(_), None) => {}
    }
    if !s.plate_z_m.is_finite() {
        return Err(SceneError::new("plate_z_m", "must be finite (m)"));
    }
    for a in 0..2 {
        let side = s.region_max_m[a] - s.region_min_m[a];
        if !(side.is_finite() && side > d.max_m) {
            return Err(SceneError::new(
                format!("region_max_m.{a}"),
                format!(
                    "must exceed region_min_m by more than diameters.max_m = {} m, got {side} m",
                    d.max_m
                ),
            ));
        }
    }
    let w = &s.window;
    if !(w.from_d50.is_finite() && w.from_d50 >= 0.0) {
        return Err(SceneError::new("window.from_d50", "must be >= 0"));
    }
    if !(w.to_d50 > w.from_d50) {
        return Err(SceneError::new("window.to_d50", "must exceed window.from_d50"));
    }
    if !(w.wall_margin_d50.is_finite() && w.wall_margin_d50 >= 0.0) {
        return Err(SceneError::new("window.wall_margin_d50", "must be >= 0"));
    }
    let d50 = dist.nominal_d50();
    for a in 0..2 {
        if s.region_max_m[a] - s.region_min_m[a] <= 2.0 * w.wall_margin_d50 * d50 {
            return Err(SceneError::new(
                "window.wall_margin_d50",
                format!("leaves no window between the side walls along axis {a}"),
            ));
        }
    }
    positive("window.contact_tolerance", w.contact_tolerance, "fraction of r_i + r_j")?;
    let st = &s.builtin.settle;
    if st.cycles == Some(0) {
        return Err(SceneError::new("builtin.settle.cycles", "must be >= 1"));
    }
    if st.sweeps == Some(0) {
        return Err(SceneError::new("builtin.settle.sweeps", "must be >= 1"));
    }
    if let Some(g) = st.gravity_step {
        positive("builtin.settle.gravity_step", g, "fraction of d_min")?;
    }
    if let Some(a) = st.shake {
        if !(a.is_finite() && a >= 0.0) {
            return Err(SceneError::new("builtin.settle.shake", "must be >= 0 (fraction of d_min)"));
        }
    }
    let l = &s.liggghts;
    if l.binary.trim().is_empty() {
        return Err(SceneError::new("liggghts.binary", "must not be empty"));
    }
    positive("liggghts.youngs_modulus_Pa", l.youngs_modulus_Pa, "Pa")?;
    if !(l.poisson_ratio > 0.0 && l.poisson_ratio < 0.5) {
        return Err(SceneError::new("liggghts.poisson_ratio", "must lie in (0, 0.5)"));
    }
    positive("liggghts.density_kg_m3", l.density_kg_m3, "kg/m^3")?;
    if !(l.restitution > 0.0 && l.restitution <= 1.0) {
        return Err(SceneError::new("liggghts.restitution", "must lie in (0, 1]"));
    }
    if !(l.friction.is_finite() && l.friction >= 0.0) {
        return Err(SceneError::new("liggghts.friction", "must be >= 0"));
    }
    if !(l.rolling_friction.is_finite() && l.rolling_friction >= 0.0) {
        return Err(SceneError::new("liggghts.rolling_friction", "must be >= 0"));
    }
    positive("liggghts.gravity_m_s2", l.gravity_m_s2, "m/s^2")?;
    if !(l.rayleigh_fraction > 0.0 && l.rayleigh_fraction <= 0.5) {
        return Err(SceneError::new("liggghts.rayleigh_fraction", "must lie in (0, 0.5]"));
    }
    positive("liggghts.ke_fraction", l.ke_fraction, "")?;
    if l.check_steps == 0 {
        return Err(SceneError::new("liggghts.check_steps", "must be >= 1"));
    }
    positive("liggghts.max_time_s", l.max_time_s, "s")?;
    positive("liggghts.timeout_s", l.timeout_s, "s")?;
    Ok(dist)
}
