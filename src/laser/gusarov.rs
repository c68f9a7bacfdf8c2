//! Gusarov's depth profile (5.11) with the flux derivative of appendix C.1, (C.1)–(C.2).
//!
//! Reading of the seed (checked numerically in `tests/laser.rs`): the right-hand side of (C.1)
//! as printed evaluates to **+dq/dξ**, which is negative on [0, λ] (−0.442 at ξ = 0 for λ = 2,
//! ρ_h = 0.7). The deposited profile is therefore `I_dep(z) = β·|dq/dξ(βz)|` on `0 <= z <= L`,
//! and its depth integral `q(0) − q(λ)` (≈ 0.670 for λ = 2, ρ_h = 0.7) is the fraction of the
//! incident power absorbed by the powder bed itself — the bed's absorptance, so no static
//! absorptivity is stacked on it. Of the rest, `1 − q(0)` is reflected by the bed and `q(λ)`
//! reaches the substrate under the bed; neither is deposited by this source.
//!
//! (C.1) has a removable singularity at ρ_h = 3/4 (factors 1/(4ρ_h − 3)); within 10⁻⁴ of it
//! the profile is linearly interpolated between ρ_h = 0.75 ± 10⁻⁴ (error ~10⁻⁸ relative).

use super::error::{positive, LaserError, Result};

const SINGULAR_HALF_WIDTH: f64 = 1e-4;

/// Constants of (C.1)–(C.2) for one (λ, ρ_h), away from ρ_h = 3/4.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Coefficients {
    lambda: f64,
    rho: f64,
    a: f64,
    /// ρ_h a / ((4ρ_h − 3) C)
    k: f64,
    /// 3 (ρ_h − 1) / (4ρ_h − 3)
    m: f64,
}

impl Coefficients {
    fn new(lambda: f64, rho: f64) -> Self {
        let a = (1.0 - rho).sqrt();
        // (C.2)
        let c = (1.0 - a) * (1.0 - a - rho * (1.0 + a)) * (-2.0 * a * lambda).exp()
            - (1.0 + a) * (1.0 + a - rho * (1.0 - a)) * (2.0 * a * lambda).exp();
        let k = rho * a / ((4.0 * rho - 3.0) * c);
        let m = 3.0 * (rho - 1.0) / (4.0 * rho - 3.0);
        Self { lambda, rho, a, k, m }
    }

    /// Right-hand side of (C.1) as printed, i.e. dq/dξ (≤ 0 on [0, λ]).
    fn dq_dxi(&self, xi: f64) -> f64 {
        let Self { lambda, rho, a, k, m } = *self;
        let a2 = a * a;
        let first = (1.0 - rho * rho)
            * (-lambda).exp()
            * ((2.0 * a2 - 2.0 * a) * (-2.0 * a * xi).exp() + (2.0 * a2 + 2.0 * a) * (2.0 * a * xi).exp());
        let second = (3.0 + rho * (-2.0 * lambda).exp())
            * ((-2.0 * a2 * rho - 2.0 * a2 + 2.0 * a * rho - 2.0 * a) * (2.0 * a * (lambda - xi)).exp()
                + (-2.0 * a2 * rho - 2.0 * a2 - 2.0 * a * rho + 2.0 * a) * (2.0 * a * (xi - lambda)).exp());
        k * (first - second)
            - m * (-2.0 * lambda - xi).exp() * ((2.0 * lambda).exp() + rho * (2.0 * xi).exp())
    }

    /// Antiderivative of (C.1) in ξ, which is Gusarov's dimensionless net flux q(ξ).
    fn q(&self, xi: f64) -> f64 {
        let Self { lambda, rho, a, k, m } = *self;
        let first = (1.0 - rho * rho)
            * (-lambda).exp()
            * ((1.0 - a) * (-2.0 * a * xi).exp() + (1.0 + a) * (2.0 * a * xi).exp());
        let second = (3.0 + rho * (-2.0 * lambda).exp())
            * ((1.0 + a - rho * (1.0 - a)) * (2.0 * a * (lambda - xi)).exp()
                + (1.0 - a - rho * (1.0 + a)) * (2.0 * a * (xi - lambda)).exp());
        k * (first - second) + m * ((-xi).exp() - rho * (xi - 2.0 * lambda).exp())
    }
}

/// Gusarov's dimensionless flux q(ξ) and its derivative (C.1) for optical thickness λ and
/// hemispherical reflectivity ρ_h.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GusarovProfile {
    /// One set away from ρ_h = 3/4, or two bracketing it with the interpolation weight.
    lo: Coefficients,
    hi: Option<(Coefficients, f64)>,
}

impl GusarovProfile {
    /// Validates `λ > 0` and `0 <= ρ_h < 1`.
    pub fn new(lambda: f64, rho_h: f64) -> Result<Self> {
        let lambda = positive("optical_thickness", lambda)?;
        if !(rho_h.is_finite() && (0.0..1.0).contains(&rho_h)) {
            return Err(LaserError::OutOfRange {
                name: "hemispherical_reflectivity",
                value: rho_h,
                range: "[0, 1)",
            });
        }
        if (rho_h - 0.75).abs() < SINGULAR_HALF_WIDTH {
            let r0 = 0.75 - SINGULAR_HALF_WIDTH;
            let r1 = 0.75 + SINGULAR_HALF_WIDTH;
            let w = (rho_h - r0) / (r1 - r0);
            Ok(Self { lo: Coefficients::new(lambda, r0), hi: Some((Coefficients::new(lambda, r1), w)) })
        } else {
            Ok(Self { lo: Coefficients::new(lambda, rho_h), hi: None })
        }
    }

    fn blend(&self, f: impl Fn(&Coefficients) -> f64) -> f64 {
        match &self.hi {
            None => f(&self.lo),
            Some((hi, w)) => (1.0 - w) * f(&self.lo) + w * f(hi),
        }
    }

    /// Optical thickness λ.
    pub fn lambda(&self) -> f64 {
        self.lo.lambda
    }

    /// dq/dξ, the right-hand side of (C.1) as printed (negative on [0, λ]).
    pub fn dq_dxi(&self, xi: f64) -> f64 {
        self.blend(|c| c.dq_dxi(xi))
    }

    /// Dimensionless net flux q(ξ), the ξ-antiderivative of (C.1) (Gusarov et al. 2009).
    pub fn q(&self, xi: f64) -> f64 {
        self.blend(|c| c.q(xi))
    }

    /// Absorptance of the bed, `q(0) − q(λ) = ∫_0^λ |dq/dξ| dξ` (≈ 0.670 for λ = 2, ρ_h = 0.7).
    pub fn bed_absorptance(&self) -> f64 {
        self.q(0.0) - self.q(self.lambda())
    }

    /// Fraction reflected by the bed, `1 − q(0)`.
    pub fn reflectance(&self) -> f64 {
        1.0 - self.q(0.0)
    }

    /// Fraction reaching the substrate below the bed, `q(λ)`.
    pub fn transmittance(&self) -> f64 {
        self.q(self.lambda())
    }
}
