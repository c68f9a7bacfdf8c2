//! Constitutive kernels at one material point for the phase-change model of chapter 4: the
//! phase of fig. 4.4, fading memory at a phase change (4.5), the Neo-Hooke thermo-elastic solid
//! with J2 plasticity and thermal softening (4.21)–(4.27), (4.30)–(4.32), Bingham
//! visco-plasticity (4.33), the Newtonian liquid (4.24) with the pressure (4.22), the
//! exponential-map return mapping (6.30)–(6.32) of fig. 6.4 and its consistent tangent with the
//! implicit-function correction (6.45)–(6.46).
//!
//! The kernels are pure: (history_n, F_n, ΔF, θ, Δt) → (τ, history_{n+1}). The history
//! ([`PointHistory`]) is material: C_p⁻¹ and α do not change under a rotation of the current
//! configuration, so the solver can store, migrate and checkpoint it as plain data. The
//! deformation gradient itself is the solver's kinematic F (F_{n+1} = ΔF F_n, (6.25)); the
//! fading memory F_iso = 1 of (4.5) is carried by C_p⁻¹ instead (see [`on_phase_change`]), so
//! the solver's F never has to be rewritten.
//!
//! Every kernel is generic over the scalar (`f64` for values, a dual number for tangents) like
//! [`crate::physics::mechanics`]. The return mapping itself is a local Newton in f64 on the
//! principal elastic log stretches; its result is lifted to dual numbers with one
//! implicit-function step (6.45)–(6.46) on the seed's tensor residual of fig. 6.4, so
//! [`point_tangent`] is the exact derivative of [`point_update`].
//!
//! Where the seed's data disagree with themselves this module chooses (each choice has a test):
//!
//! - **σ_Y < 0 between T_m and T_liq.** (4.27) with H_θ = 1/(T_m − θ_Y) makes σ_Y0(θ) and H_α(θ)
//!   negative above T_m, while fig. 4.4 keeps the solid law up to T_liq. Here the softening
//!   factor 1 − H_θ(θ − θ_Y) is clamped at 0: above T_m the yield radius is zero, the mushy
//!   solid is a Maxwell-type Bingham fluid (elastic μ(θ) of (8.3), viscosity η_p) whose
//!   deviatoric stress relaxes, and σ_Y is continuous at T_m.
//! - **θ0 = 273 K of the yield data against θ0 = 300 K of (8.5).** They are two references of
//!   two laws and both are kept: the yield limit softens from θ_Y = 273 K (table 8.1,
//!   `yield_reference_temperature_K`; H_θ = 1/1427 1/K as in table 8.1), thermal strain is zero
//!   at the 300 K of (8.5). A bar at 300 K therefore yields at σ_Y0 (1 − 27/1427).
//! - **Stress-free temperature.** (8.5)'s first θ0 is 300 K; a run starts stress-free at
//!   `material.initial_temperature_K` instead ([`ConstitutiveModel::with_stress_free_temperature`]):
//!   ln J_θ(θ) − ln J_θ(θ_init). The same at 300 K; at §8.5's 823.15 K the table's reference
//!   would start the run at ln J_θ = 0.027 under held faces (the Newton of its first step did
//!   not converge at any Δt down to 5e-9 s).
//! - **Piecewise θ0 in (8.5): J_θ reset to 1 at T_m and at 2000 K.** Read literally,
//!   J_θ = exp(3α_θ(θ − θ0)) with θ0 = 1700 K above T_m jumps from ln J_θ = 0.0613 to 0 at T_m
//!   (a 1.6 GPa pressure jump for K(T_m) ≈ 26 GPa from one kelvin). Here ln J_θ = 3∫α_θ dθ is
//!   continuous: each piece has slope 3α_θ and its offset is fixed by continuity; the later
//!   pieces' θ0 must equal their lower ends (which is what the seed's values say up to that
//!   constant), the first piece's θ0 (300 K) is the stress-free reference.
//! - **Overlapping upper ranges of (8.5)** ([T_m, 3000 K] and θ > 2000 K): the break is at
//!   2000 K, as `data/materials/ss316l.toml` lists it.
//! - **Sign of q̂.** (4.26) gives q̂ = −H_α α (hardening), (4.27) writes q̂ = +H_α α (softening
//!   with plastic strain). Here the yield radius is σ_Y0(θ) + H_α(θ) α: linear isotropic
//!   hardening, as §4.2.1 and table 8.1 name it.
//! - **Overlap of the visco-plastic range [0.5 T_m, T_m] (§4.1) with the mushy range
//!   [T_sol, T_liq] (§8.1).** Phases follow the thermal core's intervals ([`Thermal::phase`]):
//!   [`Phase::ViscoPlastic`] on [0.5 T_m, T_sol), [`Phase::Mushy`] on [T_sol, T_liq),
//!   [`Phase::Liquid`] on [T_liq, T_bub), [`Phase::Vapor`] above. Mushy points keep the
//!   solid's Bingham law (fig. 4.4: solid for θ < T_liq) with E(θ) of (8.3); the vapor keeps
//!   the liquid's law (the seed gives it none).
//! - **Newtonian rate of deformation.** (4.24) needs d at t_{n+1} from the step: here
//!   d = (1 − (ΔF ΔFᵀ)⁻¹) / (2Δt), the incremental Euler–Almansi strain over Δt (first order,
//!   objective: a rotation of either configuration rotates τ and nothing else).
//!
//! Not modelled here: the dissipation (4.35) (χ = 0 in the seed; [`PointUpdate::delta_gamma`]
//! gives what it needs), the entropy terms (4.18)–(4.20) and temperature derivatives of the
//! material parameters inside ψ (the seed neglects them, (4.11)).

use nalgebra::{Matrix3, RealField, SMatrix, SVector, SymmetricEigen, Vector3};
use num_dual::DualSVec64;
use serde::{Deserialize, Serialize};

use crate::material::{ExpansionSegment, MaterialData, MaterialError, Piecewise, Segment, Thermal};

#[inline]
fn c<D: RealField + Copy>(v: f64) -> D {
    nalgebra::convert(v)
}

/// The value of a scalar: the real part of a dual number, the number itself for f64.
#[inline]
fn re<D: RealField + Copy>(x: D) -> f64 {
    nalgebra::convert_unchecked::<D, f64>(x)
}

/// Mechanical phase of a material point (fig. 4.4, §4.1, §8.1). The intervals are those of
/// [`Thermal::phase`] (melting and vaporization intervals of §8.1), with the thermal solid split
/// at 0.5 T_m into the rate-independent and the visco-plastic solid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Phase {
    /// θ < 0.5 T_m: J2 elasto-plasticity (4.25)–(4.32).
    Solid,
    /// 0.5 T_m ≤ θ < T_sol: Bingham elasto-visco-plasticity (4.33).
    ViscoPlastic,
    /// T_sol ≤ θ < T_liq: Bingham elasto-visco-plasticity with E(θ) of the transition (8.3);
    /// zero yield radius above T_m.
    Mushy,
    /// T_liq ≤ θ < T_bub: Newtonian liquid (4.24).
    Liquid,
    /// θ ≥ T_bub: the liquid's law.
    Vapor,
}

impl Phase {
    /// Every phase, in the order of [`Phase::code`].
    pub const ALL: [Phase; 5] =
        [Phase::Solid, Phase::ViscoPlastic, Phase::Mushy, Phase::Liquid, Phase::Vapor];

    /// The stored code (fields, checkpoints): 0 solid, 1 visco-plastic, 2 mushy, 3 liquid,
    /// 4 vapor.
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The phase of a stored code.
    pub fn from_code(c: u64) -> Option<Phase> {
        Self::ALL.get(c as usize).copied()
    }

    /// The phase indicator φ of (4.3), (4.9): `true` (φ = 1) where isochoric elastic energy is
    /// stored (powder, consolidated and mushy material), `false` (φ = 0) for liquid and vapor.
    /// A change of φ is a phase change in the sense of the fading memory (4.5).
    pub fn is_solid(self) -> bool {
        matches!(self, Phase::Solid | Phase::ViscoPlastic | Phase::Mushy)
    }
}

/// The named history of one material point: what the solver stores, migrates and
/// checkpoints (plain data, serde).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PointHistory {
    /// Inverse plastic right Cauchy–Green tensor C_p⁻¹ = F_p⁻¹ F_p⁻ᵀ (4.6), symmetric, in the
    /// reference configuration of the solver's F; det C_p⁻¹ = 1 (J_p = 1, §4.1).
    pub c_p_inv: Matrix3<f64>,
    /// Accumulated plastic strain α = γ (4.31); zero after a phase change.
    pub alpha: f64,
    /// Phase at the end of the step.
    pub phase: Phase,
    /// How often the point has melted (solid → liquid).
    pub melt_count: u32,
    /// The point has solidified from the liquid at least once (consolidated material).
    pub resolidified: bool,
}

impl PointHistory {
    /// A virgin point (powder or substrate as built): C_p⁻¹ = 1, α = 0, in the phase of θ.
    pub fn virgin(model: &ConstitutiveModel, theta: f64) -> Self {
        Self {
            c_p_inv: Matrix3::identity(),
            alpha: 0.0,
            phase: model.phase(theta),
            melt_count: 0,
            resolidified: false,
        }
    }
}

/// What a point update cannot do. `Inverted` and `ReturnMapping` are numerical failures the
/// stepper can answer by a smaller step ([`ConstitutiveError::is_numerical`]); the others are
/// bad input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConstitutiveError {
    /// An input is NaN or infinite.
    #[error("constitutive update: non-finite {what}")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// det ΔF ≤ 0 or det F ≤ 0 (or the history's det C_p⁻¹ ≤ 0).
    #[error("constitutive update: inverted point (det dF = {det_df:e}, det F = {det_f:e})")]
    Inverted {
        /// det ΔF.
        det_df: f64,
        /// det F_{n+1} (det C_p⁻¹ when the history is inverted).
        det_f: f64,
    },
    /// Δt ≤ 0.
    #[error("constitutive update: time step must be > 0 s, got {dt:e}")]
    TimeStep {
        /// The step.
        dt: f64,
    },
    /// The local Newton of the return mapping did not converge, ended with Δγ < 0, or its
    /// Jacobian (6.44) is singular.
    #[error("constitutive update: return mapping failed after {iterations} iterations (residual {residual:e}, dgamma {delta_gamma:e})")]
    ReturnMapping {
        /// Local Newton iterations done.
        iterations: usize,
        /// Max-norm of the local residual at the end.
        residual: f64,
        /// Plastic increment at the end.
        delta_gamma: f64,
    },
}

impl ConstitutiveError {
    /// A failure a smaller step can cure (inverted point, return mapping), not bad input.
    pub fn is_numerical(&self) -> bool {
        matches!(self, Self::Inverted { .. } | Self::ReturnMapping { .. })
    }
}

/// The temperature-dependent phase-change material of chapter 4 with the data of table 8.1 and
/// (8.3)–(8.5). Stateless: the history is [`PointHistory`].
#[derive(Debug, Clone, PartialEq)]
pub struct ConstitutiveModel {
    /// Young's modulus E(θ) [Pa] (8.3).
    pub young: Piecewise,
    /// Poisson's ratio ν (K and μ from E by (8.4)).
    pub poisson: f64,
    /// ln J_θ(θ) = 3∫α_θ dθ (4.2) from (8.5), continuous (module doc).
    pub ln_thermal_jacobian: Piecewise,
    /// ln J_θ at the stress-free temperature of the run, subtracted from the table's
    /// ([`Self::with_stress_free_temperature`]; 0 = the table's first θ0).
    pub stress_free_ln_j: f64,
    /// σ_Y0 at θ_Y [Pa] (table 8.1).
    pub yield_stress: f64,
    /// θ_Y [K], the reference of the yield data (table 8.1: 273 K).
    pub yield_reference_temperature: f64,
    /// H_α at θ_Y [Pa] (table 8.1).
    pub hardening: f64,
    /// η_p [Pa s] of the Bingham law (4.33).
    pub plastic_viscosity: f64,
    /// η [Pa s] of the melt (4.24).
    pub liquid_viscosity: f64,
    /// T_m [K].
    pub melting_temperature: f64,
    /// T_sol [K] (§8.1: T_m − ΔT/2).
    pub solidus: f64,
    /// T_liq [K] (§8.1: T_m + ΔT/2).
    pub liquidus: f64,
    /// T_bub [K] (§8.1: T_v − ΔT/2), if the material vaporizes.
    pub bubble: Option<f64>,
}

/// ln J_θ of (4.2) from the pieces of (8.5): slope 3α_θ on each piece, zero at the first
/// piece's θ0, continuous at every break (a later piece's θ0 must be its lower end).
pub fn ln_thermal_jacobian_from(pieces: &[ExpansionSegment]) -> Result<Piecewise, String> {
    let mut segs = Vec::with_capacity(pieces.len());
    let mut end_value: Option<f64> = None;
    for (i, s) in pieces.iter().enumerate() {
        if !(s.alpha_1_K.is_finite() && s.theta0_K.is_finite()) {
            return Err(format!("piece {i}: alpha_1_K and theta0_K must be finite"));
        }
        let b = 3.0 * s.alpha_1_K;
        let a = match end_value {
            None => -b * s.theta0_K,
            Some(v) => {
                if s.theta0_K != s.from_K {
                    return Err(format!(
                        "piece {i}: theta0_K = {} K must equal from_K = {} K (J_theta is kept continuous)",
                        s.theta0_K, s.from_K
                    ));
                }
                v - b * s.from_K
            }
        };
        segs.push(Segment { from_K: s.from_K, to_K: s.to_K, a, b });
        end_value = Some(a + b * s.to_K);
    }
    Piecewise::new(segs)
}

/// A piecewise-linear property at a (dual) temperature: exact value and slope of the piece
/// holding θ.
fn piecewise_at<D: RealField + Copy>(p: &Piecewise, theta: D) -> D {
    let t = re(theta);
    c::<D>(p.eval(t)) + (theta - c(t)) * c(p.slope(t))
}

impl ConstitutiveModel {
    /// From a material data file: needs poisson_ratio, youngs_modulus, thermal_expansion,
    /// yield_stress_Pa, yield_reference_temperature_K, hardening_modulus_Pa,
    /// plastic_viscosity_Pa_s, liquid_viscosity_Pa_s and melting_temperature_K; T_sol, T_liq
    /// and T_bub are the thermal core's ([`Thermal::from_data`]).
    pub fn from_data(d: &MaterialData) -> Result<Self, MaterialError> {
        let bad = |key: &str, reason: String| MaterialError::Invalid {
            source_name: d.name.clone(),
            key: key.into(),
            reason,
        };
        let need = |key: &str, v: Option<f64>| {
            v.ok_or_else(|| bad(key, "missing (needed by the constitutive model)".into()))
        };
        let positive = |key: &str, v: Option<f64>| {
            let v = need(key, v)?;
            if v > 0.0 && v.is_finite() {
                Ok(v)
            } else {
                Err(bad(key, format!("must be > 0, got {v}")))
            }
        };
        let poisson = need("poisson_ratio", d.poisson_ratio)?;
        if !(poisson > -1.0 && poisson < 0.5) {
            return Err(bad("poisson_ratio", format!("must be in (-1, 0.5), got {poisson}")));
        }
        let young = Piecewise::new(d.youngs_modulus.clone()).map_err(|r| bad("youngs_modulus", r))?;
        young.check_positive(0.0, 1e5).map_err(|r| bad("youngs_modulus", r))?;
        let ln_jt =
            ln_thermal_jacobian_from(&d.thermal_expansion).map_err(|r| bad("thermal_expansion", r))?;
        let yield_stress = positive("yield_stress_Pa", d.yield_stress_Pa)?;
        let theta_y = need("yield_reference_temperature_K", d.yield_reference_temperature_K)?;
        let hardening = need("hardening_modulus_Pa", d.hardening_modulus_Pa)?;
        if !(hardening >= 0.0 && hardening.is_finite()) {
            return Err(bad("hardening_modulus_Pa", format!("must be >= 0, got {hardening}")));
        }
        let plastic_viscosity = positive("plastic_viscosity_Pa_s", d.plastic_viscosity_Pa_s)?;
        let liquid_viscosity = positive("liquid_viscosity_Pa_s", d.liquid_viscosity_Pa_s)?;
        let t_m = positive("melting_temperature_K", d.melting_temperature_K)?;
        if !(theta_y.is_finite() && theta_y < t_m) {
            return Err(bad(
                "yield_reference_temperature_K",
                format!("must be below melting_temperature_K = {t_m} K, got {theta_y}"),
            ));
        }
        let thermal = Thermal::from_data(d)?;
        let (solidus, liquidus) = thermal.melting.unwrap_or((t_m, t_m));
        Ok(Self {
            young,
            poisson,
            ln_thermal_jacobian: ln_jt,
            stress_free_ln_j: 0.0,
            yield_stress,
            yield_reference_temperature: theta_y,
            hardening,
            plastic_viscosity,
            liquid_viscosity,
            melting_temperature: t_m,
            solidus,
            liquidus,
            bubble: thermal.vaporization.map(|v| v.0),
        })
    }

    /// The phase at θ (fig. 4.4; intervals in the module doc).
    pub fn phase(&self, theta: f64) -> Phase {
        if self.bubble.is_some_and(|b| theta >= b) {
            Phase::Vapor
        } else if theta >= self.liquidus {
            Phase::Liquid
        } else if theta >= self.solidus {
            Phase::Mushy
        } else if theta >= 0.5 * self.melting_temperature {
            Phase::ViscoPlastic
        } else {
            Phase::Solid
        }
    }

    /// H_θ = 1 / (T_m − θ_Y) (4.27), so that the yield limit vanishes at T_m.
    pub fn thermal_softening(&self) -> f64 {
        1.0 / (self.melting_temperature - self.yield_reference_temperature)
    }

    /// E(θ) (8.3).
    pub fn young_modulus<D: RealField + Copy>(&self, theta: D) -> D {
        piecewise_at(&self.young, theta)
    }

    /// K(θ) = E / (3(1 − 2ν)) (8.4).
    pub fn bulk_modulus<D: RealField + Copy>(&self, theta: D) -> D {
        self.young_modulus(theta) * c(1.0 / (3.0 * (1.0 - 2.0 * self.poisson)))
    }

    /// μ(θ) = E / (2(1 + ν)) (8.4).
    pub fn shear_modulus<D: RealField + Copy>(&self, theta: D) -> D {
        self.young_modulus(theta) * c(1.0 / (2.0 * (1.0 + self.poisson)))
    }

    /// ln J_θ(θ) (4.2), (8.5), continuous, relative to the stress-free temperature.
    pub fn ln_thermal_jacobian<D: RealField + Copy>(&self, theta: D) -> D {
        piecewise_at(&self.ln_thermal_jacobian, theta) - c(self.stress_free_ln_j)
    }

    /// The same model with its thermal strain zero at `theta` instead of at the first θ0 of
    /// (8.5): a run starts stress-free at its initial temperature (§8.5's build chamber
    /// preheated to 823.15 K would otherwise start at ln J_θ = 0.027, a hydrostatic stress
    /// of several GPa with the material held).
    pub fn with_stress_free_temperature(mut self, theta: f64) -> Self {
        self.stress_free_ln_j = self.ln_thermal_jacobian.eval(theta);
        self
    }

    /// The thermal softening factor 1 − H_θ(θ − θ_Y) of (4.27), clamped at 0 above T_m.
    pub fn softening_factor<D: RealField + Copy>(&self, theta: D) -> D {
        let s = D::one() - (theta - c(self.yield_reference_temperature)) * c(self.thermal_softening());
        if re(s) > 0.0 {
            s
        } else {
            D::zero()
        }
    }

    /// The yield radius σ_Y0(θ) + H_α(θ) α of (4.25)–(4.27) (hardening sign, module doc).
    pub fn yield_radius<D: RealField + Copy>(&self, theta: D, alpha: D) -> D {
        self.softening_factor(theta) * (c::<D>(self.yield_stress) + alpha * c(self.hardening))
    }

    /// η_p of the Bingham law where it applies (visco-plastic and mushy solid).
    fn bingham_viscosity(&self, phase: Phase) -> Option<f64> {
        match phase {
            Phase::ViscoPlastic | Phase::Mushy => Some(self.plastic_viscosity),
            _ => None,
        }
    }
}

/// dev A = A − (tr A / 3) 1.
fn dev<D: RealField + Copy>(a: &Matrix3<D>) -> Matrix3<D> {
    let mut d = *a;
    let t = a.trace() / c(3.0);
    for i in 0..3 {
        d[(i, i)] -= t;
    }
    d
}

/// exp of a symmetric 3×3 matrix by scaling and squaring of its Taylor series (no eigenvectors,
/// so dual numbers pass through repeated eigenvalues): ‖A‖/2^s ≤ 1/8, 12 terms (error
/// below 1e-21 relative), s squarings.
fn sym_exp<D: RealField + Copy>(a: &Matrix3<D>) -> Matrix3<D> {
    let norm = a.map(re).norm();
    let mut squarings = 0;
    let mut scale = 1.0;
    while norm * scale > 0.125 && squarings < 64 {
        scale *= 0.5;
        squarings += 1;
    }
    let x = a * c::<D>(scale);
    let mut term = Matrix3::<D>::identity();
    let mut sum = term;
    for k in 1..=12 {
        term = term * x * c::<D>(1.0 / k as f64);
        sum += term;
    }
    for _ in 0..squarings {
        sum = sum * sum;
    }
    sum
}

/// The plastic metric that erases the isochoric elastic memory at F (4.5): with
/// C_p⁻¹ = J^{2/3} (FᵀF)⁻¹ the elastic b̄_e = J^{−2/3} F C_p⁻¹ Fᵀ is 1, exactly what F_iso = 1
/// gives, while J (so the pressure through J_e) is kept. det C_p⁻¹ = 1. `None` if det F ≤ 0.
pub fn reset_plastic_metric<D: RealField + Copy>(f: &Matrix3<D>) -> Option<Matrix3<D>> {
    let j = f.determinant();
    if !(re(j) > 0.0) {
        return None;
    }
    let inv = (f.transpose() * f).try_inverse()?;
    Some(inv * j.powf(c(2.0 / 3.0)))
}

/// The fading-memory rules (4.5) for a point that enters phase `to` at deformation `f`
/// (F_{n+1}): when φ changes (melting or solidification), F_iso is set to 1 — C_p⁻¹ by
/// [`reset_plastic_metric`], α = 0 — so the point leaves the change free of isochoric elastic
/// stress and of plastic strain, its pressure following J_e; melting counts in `melt_count`,
/// solidification from the liquid sets `resolidified` (it stays set). Without a change of φ
/// only the phase is updated (a solid keeps its plastic state across 0.5 T_m and T_sol).
pub fn on_phase_change(
    h: &PointHistory,
    to: Phase,
    f: &Matrix3<f64>,
) -> Result<PointHistory, ConstitutiveError> {
    let mut out = PointHistory { phase: to, ..*h };
    if h.phase.is_solid() != to.is_solid() {
        let cp = reset_plastic_metric(f)
            .ok_or(ConstitutiveError::Inverted { det_df: f64::NAN, det_f: f.determinant() })?;
        out.c_p_inv = (cp + cp.transpose()) * 0.5;
        out.alpha = 0.0;
        if to.is_solid() {
            out.resolidified = true;
        } else {
            out.melt_count = out.melt_count.saturating_add(1);
        }
    }
    Ok(out)
}

/// The result of [`point_update`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointUpdate {
    /// Kirchhoff stress τ = J σ at t_{n+1}.
    pub tau: Matrix3<f64>,
    /// History at t_{n+1}.
    pub history: PointHistory,
    /// Plastic increment Δγ of the step (≥ 0). The plastic work of the step per unit reference
    /// volume, J times (4.34) over Δt, is (√(3/2) |dev τ| − H_α(θ) α_{n+1}) Δγ (= σ_Y0(θ) Δγ
    /// on the yield surface); (4.35) takes the fraction χ of it.
    pub delta_gamma: f64,
    /// Local Newton iterations of the return mapping (0 for elastic trial states, liquid and
    /// phase-change steps).
    pub local_iterations: usize,
}

struct Response<D> {
    tau: Matrix3<D>,
    history: PointHistory,
    delta_gamma: f64,
    iterations: usize,
}

fn check_inputs(
    h: &PointHistory,
    f_n: &Matrix3<f64>,
    df: &Matrix3<f64>,
    theta: f64,
    dt: f64,
) -> Result<(), ConstitutiveError> {
    let finite = |m: &Matrix3<f64>| m.iter().all(|v| v.is_finite());
    if !finite(df) {
        return Err(ConstitutiveError::NonFinite { what: "dF" });
    }
    if !finite(f_n) {
        return Err(ConstitutiveError::NonFinite { what: "F_n" });
    }
    if !theta.is_finite() {
        return Err(ConstitutiveError::NonFinite { what: "temperature" });
    }
    if dt.is_nan() {
        return Err(ConstitutiveError::NonFinite { what: "dt" });
    }
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(ConstitutiveError::TimeStep { dt });
    }
    if !finite(&h.c_p_inv) || !h.alpha.is_finite() || h.alpha < 0.0 {
        return Err(ConstitutiveError::NonFinite { what: "history (C_p^-1, or alpha not finite and >= 0)" });
    }
    let dcp = h.c_p_inv.determinant();
    if !(dcp > 0.0) {
        return Err(ConstitutiveError::Inverted { det_df: df.determinant(), det_f: dcp });
    }
    let (jd, jn) = (df.determinant(), f_n.determinant());
    if !(jd > 0.0 && jn > 0.0) {
        return Err(ConstitutiveError::Inverted { det_df: jd, det_f: jd * jn });
    }
    Ok(())
}

/// The whole point update, generic over the scalar; `lift` applies the implicit-function
/// correction (6.45)–(6.46) to a plastic return (needed for dual numbers, a no-op for f64).
fn respond<D: RealField + Copy>(
    m: &ConstitutiveModel,
    h_n: &PointHistory,
    f_n: &Matrix3<f64>,
    df: &Matrix3<D>,
    theta: D,
    dt: f64,
    lift: bool,
) -> Result<Response<D>, ConstitutiveError> {
    let df_re = df.map(re);
    check_inputs(h_n, f_n, &df_re, re(theta), dt)?;
    let f = df * f_n.map(c::<D>);
    let j = f.determinant();
    let phase = m.phase(re(theta));
    let changed = h_n.phase.is_solid() != phase.is_solid();
    let mut history = on_phase_change(h_n, phase, &f.map(re))?;
    // Pressure part of every phase (4.22): τ_vol = K ln J_e 1, J_e = J / J_θ.
    let tau_vol = m.bulk_modulus(theta) * (j.ln() - m.ln_thermal_jacobian(theta));
    let with_pressure = |mut t: Matrix3<D>| {
        for i in 0..3 {
            t[(i, i)] += tau_vol;
        }
        t
    };
    if !phase.is_solid() {
        // Newtonian liquid (4.24): τ = K ln J_e 1 + 2η dev d, d = (1 − (ΔF ΔFᵀ)⁻¹) / (2Δt).
        let inv = (df * df.transpose())
            .try_inverse()
            .ok_or(ConstitutiveError::Inverted { det_df: df_re.determinant(), det_f: re(j) })?;
        let d = (Matrix3::identity() - inv) * c::<D>(0.5 / dt);
        let tau = with_pressure(dev(&d) * c::<D>(2.0 * m.liquid_viscosity));
        return Ok(Response { tau, history, delta_gamma: 0.0, iterations: 0 });
    }
    // Solid: trial state b_e = F C_p,n⁻¹ Fᵀ (fig. 6.4). At solidification C_p⁻¹ is reset at
    // F_{n+1} (4.5), so b_e = F J^{2/3} (FᵀF)⁻¹ Fᵀ = J^{2/3} 1, written as such: no deviatoric
    // stress (nor derivative of it) from round-off, nothing to return.
    let (b_e, delta_gamma, iterations) = if changed {
        (Matrix3::identity() * j.powf(c(2.0 / 3.0)), 0.0, 0)
    } else {
        let b_trial = f * h_n.c_p_inv.map(c::<D>) * f.transpose();
        let visc = m.bingham_viscosity(phase);
        return_map(m, &b_trial, j, theta, h_n.alpha, visc, dt, lift)?
    };
    let tau = with_pressure(dev(&b_e) * (m.shear_modulus(theta) * j.powf(c(-2.0 / 3.0))));
    if delta_gamma > 0.0 {
        // C_p,n+1⁻¹ = F⁻¹ b_e Fᵀ⁻¹ (6.30), α_{n+1} = α_n + Δγ (4.31).
        let f_re = f.map(re);
        let finv = f_re
            .try_inverse()
            .ok_or(ConstitutiveError::Inverted { det_df: df_re.determinant(), det_f: re(j) })?;
        let cp_new = finv * b_e.map(re) * finv.transpose();
        history.c_p_inv = (cp_new + cp_new.transpose()) * 0.5;
        history.alpha = h_n.alpha + delta_gamma;
    }
    Ok(Response { tau, history, delta_gamma, iterations })
}

/// Trial states with √(3/2) |dev τ| below this fraction of μ are elastic even where the yield
/// radius is zero (mushy above T_m): the flow direction of a round-off deviator is noise.
const TINY_DEVIATOR: f64 = 1e-12;
/// Local Newton: iteration cap, step size and residual at which it stops.
const LOCAL_MAX_ITERATIONS: usize = 50;
const LOCAL_STEP_TOL: f64 = 1e-15;
const LOCAL_RESIDUAL_TOL: f64 = 1e-11;
/// Newton steps on the tensor residual of fig. 6.4 after the principal return (at most).
const POLISH_ITERATIONS: usize = 3;
/// A converged Δγ in [−this, 0] is a trial state on the yield surface to round-off: elastic.
const LOCAL_NEGATIVE_TOL: f64 = 1e-13;

/// Constants of the local problem of fig. 6.4 at one point.
struct LocalProblem<'a> {
    m: &'a ConstitutiveModel,
    alpha_n: f64,
    /// η_p / Δt for the Bingham law (6.32), 0 for rate-independent plasticity.
    visc_over_dt: f64,
    /// 1 / μ(θ), scales the yield row to a strain.
    inv_mu: f64,
}

/// The return mapping of fig. 6.4 for one trial state. Rate-independent (f = 0, (4.32)) when
/// `visc` is `None`, Bingham (Δγ = Δt ⟨f⟩ / η_p, (4.33) with (6.32)) otherwise. Returns b_e at
/// t_{n+1}, Δγ and the local iterations. With `lift`, b_e carries the derivatives of the
/// converged return (6.45)–(6.46).
#[allow(clippy::too_many_arguments)]
fn return_map<D: RealField + Copy>(
    m: &ConstitutiveModel,
    b_trial: &Matrix3<D>,
    j: D,
    theta: D,
    alpha_n: f64,
    visc: Option<f64>,
    dt: f64,
    lift: bool,
) -> Result<(Matrix3<D>, f64, usize), ConstitutiveError> {
    let (b_re, j_re, th_re) = (b_trial.map(re), re(j), re(theta));
    let mu = m.shear_modulus(th_re);
    let q_trial = 1.5f64.sqrt() * mu * j_re.powf(-2.0 / 3.0) * dev(&b_re).norm();
    let f_trial = q_trial - m.yield_radius(th_re, alpha_n);
    if !(f_trial > 0.0 && q_trial > TINY_DEVIATOR * mu) {
        return Ok((*b_trial, 0.0, 0));
    }
    let lp = LocalProblem { m, alpha_n, visc_over_dt: visc.map_or(0.0, |e| e / dt), inv_mu: 1.0 / mu };
    let (b_star, dg, iterations) = principal_return(&lp, &b_re, j_re, th_re)?;
    if dg <= 0.0 {
        return Ok((*b_trial, 0.0, iterations));
    }
    let mut h_star = SVector::<f64, 7>::from([
        b_star[(0, 0)],
        b_star[(1, 1)],
        b_star[(2, 2)],
        b_star[(0, 1)],
        b_star[(0, 2)],
        b_star[(1, 2)],
        dg,
    ]);
    let residual_at = |h: &SVector<f64, 7>| {
        num_dual::jacobian(
            |h: SVector<DualSVec64<7>, 7>| local_residual(&lp, &h, &b_re.map(c), c(j_re), c(th_re)),
            *h,
        )
    };
    // Polish on the tensor residual of fig. 6.4: the principal return rebuilds b_e from the
    // eigenvectors of b_trial, whose error near repeated eigenvalues (a uniaxial state) is far
    // above round-off and not smooth in b_trial; Newton on Q(h) = 0 is basis-free, so the
    // polished h is a smooth function of (b_trial, J, θ) and the one the lift differentiates.
    let (mut q_star, mut a) = residual_at(&h_star);
    for _ in 0..POLISH_ITERATIONS {
        let Some(a_inv) = a.try_inverse() else { break };
        let dh = a_inv * q_star;
        h_star -= dh;
        (q_star, a) = residual_at(&h_star);
        if dh.amax() <= 1e-16 * (1.0 + h_star.amax()) {
            break;
        }
    }
    let dg = h_star[6];
    if !(dg > 0.0) {
        return Ok((*b_trial, 0.0, iterations));
    }
    if !lift {
        return Ok((sym_from(&h_star).map(c::<D>), dg, iterations));
    }
    // (6.44)–(6.46): h = (b_e, Δγ) solves Q(h; b_trial, J, θ) = 0, so
    // dh = −A⁻¹ ∂Q/∂(b_trial, J, θ) d(…), A = ∂Q/∂h at the converged h.
    let residual = q_star.amax();
    let a_inv =
        a.try_inverse().ok_or(ConstitutiveError::ReturnMapping { iterations, residual, delta_gamma: dg })?;
    let q = local_residual(&lp, &h_star.map(c::<D>), b_trial, j, theta);
    let dq = q.map(|v| v - c(re(v)));
    let h =
        SVector::<D, 7>::from_fn(|i, _| (0..7).fold(c::<D>(h_star[i]), |s, k| s - dq[k] * c(a_inv[(i, k)])));
    Ok((sym_from(&h), dg, iterations))
}

/// Symmetric matrix from (11, 22, 33, 12, 13, 23) (the order of h_p in fig. 6.4).
fn sym_from<D: RealField + Copy>(h: &SVector<D, 7>) -> Matrix3<D> {
    Matrix3::new(h[0], h[3], h[4], h[3], h[1], h[5], h[4], h[5], h[2])
}

/// The local residual Q_p of fig. 6.4 at h = (b_e, Δγ): Z = E b_e E − b_trial with
/// E = exp(Δγ n), n = √(3/2) dev b_e / |dev b_e| (= ∂f/∂τ, (4.30)) — the exponential map (6.31)
/// written symmetrically (exp(−2Δγ n) b_trial = b_e for coaxial n, b_e) — and the yield row
/// f − (η_p/Δt) Δγ (f = 0 for rate-independent plasticity, (6.32) with (4.33) for Bingham),
/// divided by μ.
fn local_residual<S: RealField + Copy>(
    lp: &LocalProblem,
    h: &SVector<S, 7>,
    b_trial: &Matrix3<S>,
    j: S,
    theta: S,
) -> SVector<S, 7> {
    let b_e = sym_from(h);
    let dg = h[6];
    let d = dev(&b_e);
    let norm = d.norm();
    let n = d * (c::<S>(1.5f64.sqrt()) / norm);
    let e = sym_exp(&(n * dg));
    let z = e * b_e * e - b_trial;
    let q = c::<S>(1.5f64.sqrt()) * lp.m.shear_modulus(theta) * j.powf(c(-2.0 / 3.0)) * norm;
    let g = q - lp.m.yield_radius(theta, c::<S>(lp.alpha_n) + dg) - dg * c(lp.visc_over_dt);
    SVector::<S, 7>::from([
        z[(0, 0)],
        z[(1, 1)],
        z[(2, 2)],
        z[(0, 1)],
        z[(0, 2)],
        z[(1, 2)],
        g * c(lp.inv_mu),
    ])
}

/// The return mapping in principal elastic log stretches (f64). With b_trial = Σ λ_i² e_i⊗e_i
/// and ē_i = ln λ_i − (ln J)/3, the exponential map (6.31) is ē_i = ē_i^trial − Δγ n_i: solve
/// ē (3) and Δγ from
///   ē_i − ē_i^trial + Δγ n_i(ē) = 0,  (√(3/2)|s(ē)| − R(α_n + Δγ) − (η_p/Δt) Δγ) / μ = 0,
/// s_i = μ (exp(2ē_i) − mean_j exp(2ē_j)) (dev τ of Neo-Hooke (4.23)), by Newton with
/// backtracking, started from the small-strain radial return. b_e = Σ J^{2/3} exp(2ē_i) e_i⊗e_i
/// (coaxial with b_trial, so any eigenbasis of a repeated eigenvalue does).
fn principal_return(
    lp: &LocalProblem,
    b_trial: &Matrix3<f64>,
    j: f64,
    theta: f64,
) -> Result<(Matrix3<f64>, f64, usize), ConstitutiveError> {
    let eig = SymmetricEigen::new(*b_trial);
    if eig.eigenvalues.iter().any(|&l| !(l > 0.0)) {
        return Err(ConstitutiveError::Inverted { det_df: f64::NAN, det_f: j });
    }
    let ln_j3 = j.ln() / 3.0;
    let e_tr: Vector3<f64> = eig.eigenvalues.map(|l| 0.5 * l.ln() - ln_j3);
    let mu = lp.m.shear_modulus(theta);
    let r_n = lp.m.yield_radius(theta, lp.alpha_n);
    let h_slope = lp.m.softening_factor(theta) * lp.m.hardening;
    let resid = |x: &SVector<f64, 4>| principal_residual(x, &e_tr, mu, r_n, h_slope, lp.visc_over_dt);
    // Start: the return along the trial direction, ē(Δγ) = ē^trial − Δγ n^trial (exact when n
    // does not turn, e.g. axisymmetric states): the yield row is decreasing in Δγ, positive at
    // 0, ≤ 0 where the deviator vanishes; safeguarded scalar Newton on that bracket.
    let x0 = {
        // The trial log-strain deviator's direction: the final elastic strain is small, where
        // Neo-Hooke is Hencky, so ē^trial ≈ Δγ n_{n+1} (the stress direction at a large trial
        // strain is not).
        let e_dev = e_tr - Vector3::repeat(e_tr.sum() / 3.0);
        let n_tr = e_dev * (1.5f64.sqrt() / e_dev.norm());
        let s_tr = principal_deviator(&e_tr, mu);
        let row = |dg: f64| {
            num_dual::first_derivative(
                |d: num_dual::Dual64| {
                    let e = e_tr.map(num_dual::Dual64::from) - n_tr.map(num_dual::Dual64::from) * d;
                    let q = principal_deviator(&e, mu).norm() * 1.5f64.sqrt();
                    (q - r_n - d * (h_slope + lp.visc_over_dt)) / mu
                },
                dg,
            )
        };
        let (mut lo, mut hi) = (0.0, e_dev.norm() / 1.5f64.sqrt());
        let mut dg = (1.5f64.sqrt() * s_tr.norm() - r_n) / (3.0 * mu + h_slope + lp.visc_over_dt);
        dg = dg.clamp(lo, hi);
        for _ in 0..60 {
            let (g, dgdx) = row(dg);
            if g > 0.0 {
                lo = dg;
            } else {
                hi = dg;
            }
            let newton = dg - g / dgdx;
            let next = if newton > lo && newton < hi { newton } else { 0.5 * (lo + hi) };
            if (next - dg).abs() <= 1e-16 * (1.0 + dg) {
                dg = next;
                break;
            }
            dg = next;
        }
        let e0 = e_tr - n_tr * dg;
        SVector::<f64, 4>::new(e0[0], e0[1], e0[2], dg)
    };
    let mut x = x0;
    let mut iterations = 0;
    let mut converged = false;
    while iterations < LOCAL_MAX_ITERATIONS {
        iterations += 1;
        let (r, jac) =
            num_dual::jacobian(|x| principal_residual(&x, &e_tr, mu, r_n, h_slope, lp.visc_over_dt), x);
        let rn = r.amax();
        if !rn.is_finite() {
            break;
        }
        let Some(dx) = jac.lu().solve(&(-r)) else { break };
        // Backtracking on the max-norm of the residual.
        let mut t = 1.0;
        let mut trial = x + dx;
        while resid(&trial).amax() > (1.0 - 1e-4 * t) * rn && t > 1e-6 && rn > 1e-15 {
            t *= 0.5;
            trial = x + dx * t;
        }
        x = trial;
        if (dx * t).amax() <= LOCAL_STEP_TOL * (1.0 + x.amax()) {
            converged = true;
            break;
        }
    }
    let residual = resid(&x).amax();
    let dg = x[3];
    if !(converged || residual <= 1e-15) || !(residual <= LOCAL_RESIDUAL_TOL) || !(dg >= -LOCAL_NEGATIVE_TOL)
    {
        return Err(ConstitutiveError::ReturnMapping { iterations, residual, delta_gamma: dg });
    }
    let j23 = j.powf(2.0 / 3.0);
    let lam = Vector3::new(x[0], x[1], x[2]).map(|e| j23 * (2.0 * e).exp());
    let q = eig.eigenvectors;
    let b = q * Matrix3::from_diagonal(&lam) * q.transpose();
    Ok(((b + b.transpose()) * 0.5, dg, iterations))
}

/// Principal values of dev τ for Neo-Hooke (4.23) at deviatoric log strains ē:
/// s_i = μ (exp(2ē_i) − mean_j exp(2ē_j)).
fn principal_deviator<S: RealField + Copy>(e: &Vector3<S>, mu: f64) -> Vector3<S> {
    // exp(2ē) − 1 without cancellation: the deviator of small strains keeps its digits.
    let ex = e.map(|v| (v * c(2.0)).exp_m1());
    let mean = (ex[0] + ex[1] + ex[2]) / c(3.0);
    (ex - Vector3::repeat(mean)) * c::<S>(mu)
}

/// Residual of [`principal_return`] at x = (ē_1, ē_2, ē_3, Δγ).
fn principal_residual<S: RealField + Copy>(
    x: &SVector<S, 4>,
    e_tr: &Vector3<f64>,
    mu: f64,
    r_n: f64,
    h_slope: f64,
    visc_over_dt: f64,
) -> SVector<S, 4> {
    let s = principal_deviator(&Vector3::new(x[0], x[1], x[2]), mu);
    let norm = s.norm();
    let n = s * (c::<S>(1.5f64.sqrt()) / norm);
    let dg = x[3];
    let g = (c::<S>(1.5f64.sqrt()) * norm - c(r_n) - dg * c(h_slope + visc_over_dt)) / c(mu);
    SVector::<S, 4>::new(
        x[0] - c(e_tr[0]) + dg * n[0],
        x[1] - c(e_tr[1]) + dg * n[1],
        x[2] - c(e_tr[2]) + dg * n[2],
        g,
    )
}

/// One point over one step: phase from θ_{n+1} (fig. 4.4), fading memory at a phase change
/// ([`on_phase_change`]), then the phase's law — J2 return mapping (solid), Bingham return
/// mapping (visco-plastic, mushy), Newtonian (liquid, vapor). `f_n` is the solver's F_n, `df`
/// = ΔF (6.25), so F_{n+1} = ΔF F_n; `theta` = θ_{n+1}, `dt` > 0.
pub fn point_update(
    m: &ConstitutiveModel,
    h_n: &PointHistory,
    f_n: &Matrix3<f64>,
    df: &Matrix3<f64>,
    theta: f64,
    dt: f64,
) -> Result<PointUpdate, ConstitutiveError> {
    let r = respond(m, h_n, f_n, df, theta, dt, false)?;
    Ok(PointUpdate {
        tau: r.tau,
        history: r.history,
        delta_gamma: r.delta_gamma,
        local_iterations: r.iterations,
    })
}

/// Inputs of [`point_tangent`]: ΔF row-major (9), θ.
pub const N_IN: usize = 10;

/// The result of [`point_tangent`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointTangent {
    /// The update (the same numbers as [`point_update`]).
    pub update: PointUpdate,
    /// P̃ = τ ΔF⁻ᵀ / det F_n, the stress of the updated-Lagrangian residual
    /// ([`crate::physics::mechanics::point_response`]).
    pub p_tilde: Matrix3<f64>,
    /// dτ_{ij} / d(ΔF_11, ΔF_12, …, ΔF_33, θ), row 3i + j.
    pub dtau: SMatrix<f64, 9, N_IN>,
    /// dP̃_{ij} / d(ΔF_11, …, ΔF_33, θ), row 3i + j.
    pub dp_tilde: SMatrix<f64, 9, N_IN>,
}

/// [`point_update`] with its exact derivatives by dual numbers: through the elastic, liquid and
/// phase-change branches directly, through a plastic return by the implicit-function
/// correction (6.45)–(6.46) at the converged local state (the consistent tangent of the local
/// Newton's solution, not of its iterations). The phase is the one of θ_{n+1} (frozen within
/// the derivative).
pub fn point_tangent(
    m: &ConstitutiveModel,
    h_n: &PointHistory,
    f_n: &Matrix3<f64>,
    df: &Matrix3<f64>,
    theta: f64,
    dt: f64,
) -> Result<PointTangent, ConstitutiveError> {
    let mut x = SVector::<f64, N_IN>::zeros();
    for i in 0..3 {
        for j in 0..3 {
            x[3 * i + j] = df[(i, j)];
        }
    }
    x[9] = theta;
    let inv_jn = 1.0 / f_n.determinant();
    let mut info = None;
    let (v, jac) = num_dual::try_jacobian(
        |x: SVector<DualSVec64<N_IN>, N_IN>| {
            let d = Matrix3::from_fn(|i, j| x[3 * i + j]);
            let r = respond(m, h_n, f_n, &d, x[9], dt, true)?;
            let inv = d.try_inverse().ok_or(ConstitutiveError::Inverted { det_df: 0.0, det_f: 0.0 })?;
            let p = r.tau * inv.transpose() * c::<DualSVec64<N_IN>>(inv_jn);
            info = Some((r.history, r.delta_gamma, r.iterations));
            Ok::<_, ConstitutiveError>(SVector::<DualSVec64<N_IN>, 18>::from_fn(|k, _| {
                if k < 9 {
                    r.tau[(k / 3, k % 3)]
                } else {
                    p[((k - 9) / 3, (k - 9) % 3)]
                }
            }))
        },
        x,
    )?;
    let (history, delta_gamma, local_iterations) =
        info.ok_or(ConstitutiveError::NonFinite { what: "tangent (closure not evaluated)" })?;
    let tau = Matrix3::from_fn(|i, j| v[3 * i + j]);
    let p_tilde = Matrix3::from_fn(|i, j| v[9 + 3 * i + j]);
    Ok(PointTangent {
        update: PointUpdate { tau, history, delta_gamma, local_iterations },
        p_tilde,
        dtau: jac.fixed_rows::<9>(0).into_owned(),
        dp_tilde: jac.fixed_rows::<9>(9).into_owned(),
    })
}

#[cfg(test)]
mod tests;
