//! Reflectivity of a ray at a surface: Fresnel (7.12) or a constant (mirror / test) value.
//! Pure functions of the incidence angle.

use serde::{Deserialize, Serialize};

use super::error::{in_range, positive, Result};

/// How the reflected energy fraction `R_r` of a ray is computed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Reflectivity {
    /// Fresnel (7.12) for unpolarized light: ratios `n̂` of refractive indices and `μ̂` of
    /// magnetic permeabilities between the absorbing and the surrounding medium. The seed uses
    /// `n̂ = 2.4`, `μ̂ = 1` (§7.3), constant in temperature and phase.
    Fresnel { n_hat: f64, mu_hat: f64 },
    /// A constant `R_r ∈ [0, 1]` independent of the angle; `r = 1` is a perfect mirror,
    /// `r = 0` a black body.
    Constant { r: f64 },
}

impl Default for Reflectivity {
    fn default() -> Self {
        Reflectivity::Fresnel { n_hat: 2.4, mu_hat: 1.0 }
    }
}

impl Reflectivity {
    /// Rejects `n̂ <= 0`, `μ̂ <= 0`, `r ∉ [0, 1]` and non-finite values.
    pub fn validate(&self) -> Result<()> {
        match *self {
            Reflectivity::Fresnel { n_hat, mu_hat } => {
                positive("reflectivity.n_hat", n_hat)?;
                positive("reflectivity.mu_hat", mu_hat)?;
            }
            Reflectivity::Constant { r } => {
                in_range("reflectivity.r", r, 0.0, 1.0, false, false, "[0, 1]")?;
            }
        }
        Ok(())
    }

    /// `R_r` for the cosine of the incidence angle `cos θ_in` (clamped to [0, 1]).
    pub fn eval(&self, cos_in: f64) -> f64 {
        match *self {
            Reflectivity::Fresnel { n_hat, mu_hat } => fresnel(cos_in, n_hat, mu_hat),
            Reflectivity::Constant { r } => r,
        }
    }
}

/// Fresnel reflectivity (7.12) (Zohdi 2013), the mean of the p- and s-polarized reflectances:
///
/// `R = ½[((n̂²/μ̂ cos θ − √(n̂² − sin²θ)) / (n̂²/μ̂ cos θ + √(n̂² − sin²θ)))²
///      + ((cos θ − √(n̂² − sin²θ)/μ̂) / (cos θ + √(n̂² − sin²θ)/μ̂))²]`.
///
/// `cos_in` is clamped to [0, 1]. For `n̂ < 1` beyond the critical angle (`n̂² < sin²θ`) the
/// reflection is total, `R = 1`; at grazing incidence (`cos θ = 0`) `R = 1`. The result is
/// clamped to [0, 1].
pub fn fresnel(cos_in: f64, n_hat: f64, mu_hat: f64) -> f64 {
    let c = if cos_in.is_nan() { 0.0 } else { cos_in.clamp(0.0, 1.0) };
    let s2 = 1.0 - c * c;
    let q2 = n_hat * n_hat - s2;
    if !(q2 > 0.0) {
        return 1.0;
    }
    let q = q2.sqrt();
    let a = n_hat * n_hat / mu_hat * c;
    let (pd, sd) = (a + q, c + q / mu_hat);
    if !(pd > 0.0 && sd > 0.0) {
        return 1.0;
    }
    let rp = (a - q) / pd;
    let rs = (c - q / mu_hat) / sd;
    (0.5 * (rp * rp + rs * rs)).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_and_grazing_incidence() {
        // Normal incidence: ((n − 1)/(n + 1))² for μ̂ = 1.
        let r0 = fresnel(1.0, 2.4, 1.0);
        assert!((r0 - (1.4f64 / 3.4).powi(2)).abs() < 1e-15);
        assert_eq!(fresnel(0.0, 2.4, 1.0), 1.0);
        // Brewster: the p-term vanishes at tan θ = n̂.
        let th = 2.4f64.atan();
        let rs = {
            let (c, q) = (th.cos(), (2.4f64 * 2.4 - th.sin().powi(2)).sqrt());
            ((c - q) / (c + q)).powi(2)
        };
        assert!((fresnel(th.cos(), 2.4, 1.0) - 0.5 * rs).abs() < 1e-14);
        // Total internal reflection for n̂ < 1.
        assert_eq!(fresnel(0.1, 0.5, 1.0), 1.0);
        assert_eq!(fresnel(f64::NAN, 2.4, 1.0), 1.0);
    }
}
