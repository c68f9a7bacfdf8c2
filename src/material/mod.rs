//! Material data (table 8.1, (8.1)–(8.6)) and the thermal relations built on it: apparent
//! heat capacity (4.10) with the latent heats of §8.1 and its exact integral, the specific
//! enthalpy h(θ), with the inverse θ(h).
//!
//! Properties are piecewise linear in θ ([`Piecewise`]); so is the apparent capacity
//! c + c_L, whose integral h(θ) is therefore piecewise quadratic and strictly increasing. The
//! explicit solver advances nodal enthalpy and inverts it exactly with [`Thermal::temperature`],
//! so a step that jumps across a whole melting interval still absorbs the latent heat.

mod piecewise;

pub use piecewise::{Piecewise, Segment};

use serde::Deserialize;

/// Built-in material data files: (name, TOML text).
pub const LIBRARY: &[(&str, &str)] = &[
    ("ss316l", include_str!("../../data/materials/ss316l.toml")),
    ("ti6al4v", include_str!("../../data/materials/ti6al4v.toml")),
];

/// A material data file that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MaterialError {
    /// The file is not valid TOML or does not match the schema.
    #[error("material data {source_name}: {reason}")]
    Parse {
        /// File or library name.
        source_name: String,
        /// What is wrong.
        reason: String,
    },
    /// A value is out of range.
    #[error("material data {source_name}: {key}: {reason}")]
    Invalid {
        /// File or library name.
        source_name: String,
        /// Offending key.
        key: String,
        /// What is wrong.
        reason: String,
    },
}

/// A material data file (see `data/materials/ss316l.toml`).
#[allow(non_snake_case)]
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialData {
    /// Name.
    pub name: String,
    /// Initial density ρ0.
    pub density_kg_m3: f64,
    /// Poisson's ratio ν.
    pub poisson_ratio: Option<f64>,
    /// Viscosity of the melt η.
    pub liquid_viscosity_Pa_s: Option<f64>,
    /// Surface tension γ.
    pub surface_tension_N_m: Option<f64>,
    /// Melting temperature T_m.
    pub melting_temperature_K: Option<f64>,
    /// Vaporization temperature T_v.
    pub vaporization_temperature_K: Option<f64>,
    /// Latent heat of melting L_m.
    #[serde(default)]
    pub latent_heat_melting_J_kg: f64,
    /// Latent heat of vaporization L_v.
    #[serde(default)]
    pub latent_heat_vaporization_J_kg: f64,
    /// Transition interval ΔT (§8.1).
    pub transition_interval_K: Option<f64>,
    /// Initial yield stress σ_Y0 at [`MaterialData::yield_reference_temperature_K`].
    pub yield_stress_Pa: Option<f64>,
    /// Temperature θ_Y at which `yield_stress_Pa` is given (table 8.1: 273 K); the yield limit
    /// softens linearly from there to zero at T_m (4.27), H_θ = 1 / (T_m − θ_Y).
    pub yield_reference_temperature_K: Option<f64>,
    /// Hardening modulus H_α.
    pub hardening_modulus_Pa: Option<f64>,
    /// Plastic viscosity η_p.
    pub plastic_viscosity_Pa_s: Option<f64>,
    /// Compression modulus of the perfectly elastic model.
    pub elastic_compression_modulus_Pa: Option<f64>,
    /// Thermal expansion of the perfectly elastic model.
    pub elastic_thermal_expansion_1_K: Option<f64>,
    /// k(θ) (8.1).
    pub conductivity: Vec<Segment>,
    /// c(θ) (8.2).
    pub heat_capacity: Vec<Segment>,
    /// E(θ) (8.3).
    #[serde(default)]
    pub youngs_modulus: Vec<Segment>,
    /// α_θ(θ) with reference θ0 (8.5).
    #[serde(default)]
    pub thermal_expansion: Vec<ExpansionSegment>,
}

/// One piece of (8.5).
#[allow(non_snake_case)]
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpansionSegment {
    /// Lower end.
    pub from_K: f64,
    /// Upper end.
    pub to_K: f64,
    /// α_θ.
    pub alpha_1_K: f64,
    /// Reference temperature θ0.
    pub theta0_K: f64,
}

impl MaterialData {
    /// A built-in material by name.
    pub fn library(name: &str) -> Result<Self, MaterialError> {
        let text = LIBRARY.iter().find(|(n, _)| *n == name).map(|(_, t)| *t).ok_or_else(|| {
            MaterialError::Parse { source_name: name.into(), reason: "no such built-in material".into() }
        })?;
        Self::parse(name, text)
    }

    /// Parse and validate a material data file's text.
    pub fn parse(source_name: &str, text: &str) -> Result<Self, MaterialError> {
        let d: MaterialData = toml::from_str(text)
            .map_err(|e| MaterialError::Parse { source_name: source_name.into(), reason: e.to_string() })?;
        let bad = |key: &str, reason: String| MaterialError::Invalid {
            source_name: source_name.into(),
            key: key.into(),
            reason,
        };
        if !(d.density_kg_m3 > 0.0) {
            return Err(bad("density_kg_m3", format!("must be > 0 kg/m^3, got {}", d.density_kg_m3)));
        }
        let k = Piecewise::new(d.conductivity.clone()).map_err(|r| bad("conductivity", r))?;
        let c = Piecewise::new(d.heat_capacity.clone()).map_err(|r| bad("heat_capacity", r))?;
        k.check_positive(0.0, 1e5).map_err(|r| bad("conductivity", r))?;
        c.check_positive(0.0, 1e5).map_err(|r| bad("heat_capacity", r))?;
        if d.latent_heat_melting_J_kg < 0.0 || d.latent_heat_vaporization_J_kg < 0.0 {
            return Err(bad("latent_heat_*", "latent heats must be >= 0 J/kg".into()));
        }
        let needs_dt = d.latent_heat_melting_J_kg > 0.0 || d.latent_heat_vaporization_J_kg > 0.0;
        if needs_dt && !d.transition_interval_K.is_some_and(|t| t > 0.0) {
            return Err(bad("transition_interval_K", "must be > 0 K when latent heats are given".into()));
        }
        if d.latent_heat_melting_J_kg > 0.0 && d.melting_temperature_K.is_none() {
            return Err(bad("melting_temperature_K", "missing (latent heat of melting is given)".into()));
        }
        if d.latent_heat_vaporization_J_kg > 0.0 && d.vaporization_temperature_K.is_none() {
            return Err(bad(
                "vaporization_temperature_K",
                "missing (latent heat of vaporization is given)".into(),
            ));
        }
        Ok(d)
    }
}

/// The thermal relations of one material: ρ0, k(θ), c(θ), c_L(θ), h(θ), θ(h).
#[derive(Debug, Clone)]
pub struct Thermal {
    /// Density ρ0 (mass is conserved per material point: m_p = ρ0 V_p).
    pub density: f64,
    conductivity: Piecewise,
    /// c + c_L, piecewise linear.
    apparent: Piecewise,
    /// c alone (for reporting).
    sensible: Piecewise,
    /// h at each breakpoint of `apparent` (cumulative exact integrals from θ = 0).
    h_at: Vec<f64>,
    /// Solidus/liquidus (bubble/dew) temperatures, for phase state.
    pub melting: Option<(f64, f64)>,
    /// Bubble and dew temperatures.
    pub vaporization: Option<(f64, f64)>,
}

/// Phase state of a material point (fig. 4.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Phase {
    /// Below the solidus.
    Solid,
    /// Between solidus and liquidus.
    Mushy,
    /// Above the liquidus, below the bubble point.
    Liquid,
    /// Above the bubble point.
    Vapor,
}

impl Thermal {
    /// Build from a data file: apparent capacity c + c_L with c_L = L/ΔT on
    /// [T_m − ΔT/2, T_m + ΔT/2] and [T_v − ΔT/2, T_v + ΔT/2] (§8.1).
    pub fn from_data(d: &MaterialData) -> Result<Self, MaterialError> {
        let k = Piecewise::new(d.conductivity.clone()).map_err(|r| MaterialError::Invalid {
            source_name: d.name.clone(),
            key: "conductivity".into(),
            reason: r,
        })?;
        let c = Piecewise::new(d.heat_capacity.clone()).map_err(|r| MaterialError::Invalid {
            source_name: d.name.clone(),
            key: "heat_capacity".into(),
            reason: r,
        })?;
        let dt = d.transition_interval_K.unwrap_or(0.0);
        let mut bumps = Vec::new();
        let mut melting = None;
        let mut vaporization = None;
        if d.latent_heat_melting_J_kg > 0.0 {
            let tm = d.melting_temperature_K.unwrap_or(0.0);
            melting = Some((tm - 0.5 * dt, tm + 0.5 * dt));
            bumps.push((tm - 0.5 * dt, tm + 0.5 * dt, d.latent_heat_melting_J_kg / dt));
        } else if let Some(tm) = d.melting_temperature_K {
            melting = Some((tm, tm));
        }
        if d.latent_heat_vaporization_J_kg > 0.0 {
            let tv = d.vaporization_temperature_K.unwrap_or(0.0);
            vaporization = Some((tv - 0.5 * dt, tv + 0.5 * dt));
            bumps.push((tv - 0.5 * dt, tv + 0.5 * dt, d.latent_heat_vaporization_J_kg / dt));
        } else if let Some(tv) = d.vaporization_temperature_K {
            vaporization = Some((tv, tv));
        }
        let apparent = c.plus_boxes(&bumps);
        Ok(Self::assemble(d.density_kg_m3, k, c, apparent, melting, vaporization))
    }

    /// Constant properties, no latent heat (verification).
    pub fn constant(density: f64, conductivity: f64, capacity: f64) -> Self {
        let k = Piecewise::constant(conductivity);
        let c = Piecewise::constant(capacity);
        Self::assemble(density, k, c.clone(), c, None, None)
    }

    /// The same with a melting temperature that carries no latent heat: it only marks the
    /// phase (solid below, liquid from T_m) and the melt pool; every property stays constant.
    pub fn with_melting_temperature(mut self, tm: f64) -> Self {
        self.melting = Some((tm, tm));
        self
    }

    fn assemble(
        density: f64,
        conductivity: Piecewise,
        sensible: Piecewise,
        apparent: Piecewise,
        melting: Option<(f64, f64)>,
        vaporization: Option<(f64, f64)>,
    ) -> Self {
        let mut h_at = Vec::with_capacity(apparent.segments().len() + 1);
        let mut h = 0.0;
        h_at.push(0.0);
        for s in apparent.segments() {
            h += s.integral(s.from_K, s.to_K);
            h_at.push(h);
        }
        Self { density, conductivity, apparent, sensible, h_at, melting, vaporization }
    }

    /// Conductivity k(θ) (8.1).
    pub fn conductivity(&self, theta: f64) -> f64 {
        self.conductivity.eval(theta)
    }

    /// Sensible heat capacity c(θ) (8.2).
    pub fn heat_capacity(&self, theta: f64) -> f64 {
        self.sensible.eval(theta)
    }

    /// Apparent heat capacity c + c_L (4.10), §8.1.
    pub fn apparent_capacity(&self, theta: f64) -> f64 {
        self.apparent.eval(theta)
    }

    /// Specific enthalpy h(θ) = ∫₀^θ (c + c_L) dθ' [J/kg], exact.
    pub fn enthalpy(&self, theta: f64) -> f64 {
        let segs = self.apparent.segments();
        let first = &segs[0];
        if theta < first.from_K {
            // Below the first breakpoint c + c_L holds its value there, so h stays increasing.
            return self.h_at[0] + first.eval(first.from_K) * (theta - first.from_K);
        }
        let i = self.apparent.segment_index(theta);
        let s = &segs[i];
        let base = self.h_at[i];
        // Above the last breakpoint the end segment extends linearly.
        base + s.integral(s.from_K, theta)
    }

    /// Temperature of specific enthalpy `h`: the exact inverse of [`Thermal::enthalpy`].
    pub fn temperature(&self, h: f64) -> f64 {
        let segs = self.apparent.segments();
        let first = &segs[0];
        if h < self.h_at[0] {
            return first.from_K + (h - self.h_at[0]) / first.eval(first.from_K);
        }
        // Last breakpoint whose enthalpy is <= h.
        let i = match self.h_at[..segs.len()].partition_point(|&hb| hb <= h) {
            0 => 0,
            n => n - 1,
        };
        let s = &segs[i];
        // Solve ∫_{θ0}^{θ0+x} (a + bθ) dθ = Δ: x (p + b x / 2) = Δ with p = a + b θ0.
        let delta = h - self.h_at[i];
        let p = s.a + s.b * s.from_K;
        let disc = (p * p + 2.0 * s.b * delta).max(0.0);
        // The root of b x²/2 + p x − Δ = 0 next to 0, in the form without cancellation.
        s.from_K + 2.0 * delta / (p + disc.sqrt())
    }

    /// Phase state at θ.
    pub fn phase(&self, theta: f64) -> Phase {
        if let Some((bub, _)) = self.vaporization {
            if theta >= bub {
                return Phase::Vapor;
            }
        }
        match self.melting {
            Some((_, liq)) if theta >= liq => Phase::Liquid,
            Some((sol, _)) if theta >= sol => Phase::Mushy,
            _ => Phase::Solid,
        }
    }

    /// Melting temperature T_m (midpoint of the melting interval), if the material melts.
    pub fn melting_temperature(&self) -> Option<f64> {
        self.melting.map(|(a, b)| 0.5 * (a + b))
    }
}

#[cfg(test)]
mod tests;

impl Thermal {
    /// Whether k and c + c_L are constants (no latent heat): then h is linear in θ and
    /// conduction linear in θ.
    pub fn is_constant(&self) -> bool {
        self.conductivity.is_constant() && self.apparent.is_constant()
    }

    /// dk/dθ (the slope of the piece holding θ), for the consistent tangent.
    pub fn conductivity_slope(&self, theta: f64) -> f64 {
        self.conductivity.slope(theta)
    }
}
