//! Radial intensity profiles I_rad(r) [1/m²], each normalized so that ∫ I_rad da = 1 over the
//! plane (5.3).

use serde::{Deserialize, Serialize};

use super::error::{positive, Result};

/// Shape of the radial profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RadialKind {
    /// Gaussian (5.5), `2/(πR²(1−e⁻²)) e^{−2r²/R²}` for r ≤ R and 0 beyond: the whole power
    /// inside the spot, as the seed uses it. Discontinuous at r = R (drops to e⁻² of the peak).
    #[default]
    Gaussian,
    /// Untruncated Gaussian (5.4), `2/(πR²) e^{−2r²/R²}` on the whole plane (86.47 % within R).
    GaussianUntruncated,
    /// Uniform top hat, `1/(πR²)` for r ≤ R, 0 beyond.
    TopHat,
    /// Gusarov's bell (5.10), `3/(πR²) (1 − r/R)² (1 + r/R)²` for r ≤ R, 0 beyond (C¹ at R).
    GusarovBell,
}

/// Radial profile parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadialParams {
    /// Profile shape.
    #[serde(default)]
    pub kind: RadialKind,
    /// Beam radius R [m] (the 1/e² radius for the Gaussians), > 0.
    pub radius_m: f64,
}

/// Validated radial profile I_rad(r).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Radial {
    kind: RadialKind,
    radius: f64,
    /// Peak value I_rad(0) [1/m²].
    peak: f64,
    /// 1/R².
    inv_r2: f64,
}

impl Radial {
    /// Validates `R > 0` and precomputes the normalization.
    pub fn new(p: &RadialParams) -> Result<Self> {
        let r = positive("radius_m", p.radius_m)?;
        let a = std::f64::consts::PI * r * r;
        let peak = match p.kind {
            RadialKind::Gaussian => 2.0 / (a * (1.0 - (-2.0f64).exp())),
            RadialKind::GaussianUntruncated => 2.0 / a,
            RadialKind::TopHat => 1.0 / a,
            RadialKind::GusarovBell => 3.0 / a,
        };
        Ok(Self { kind: p.kind, radius: r, peak, inv_r2: 1.0 / (r * r) })
    }

    /// Shape.
    pub fn kind(&self) -> RadialKind {
        self.kind
    }

    /// Beam radius R [m].
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// Radius beyond which I_rad = 0 (`+∞` for the untruncated Gaussian (5.4)).
    pub fn support(&self) -> f64 {
        match self.kind {
            RadialKind::GaussianUntruncated => f64::INFINITY,
            _ => self.radius,
        }
    }

    /// I_rad(r) [1/m²] of (5.4), (5.5), (5.10) or the top hat; `r` is the lateral distance from
    /// the focal midpoint (its sign is ignored).
    pub fn eval(&self, r: f64) -> f64 {
        let s2 = r * r * self.inv_r2;
        match self.kind {
            RadialKind::GaussianUntruncated => self.peak * (-2.0 * s2).exp(),
            _ if s2 > 1.0 => 0.0,
            RadialKind::Gaussian => self.peak * (-2.0 * s2).exp(),
            RadialKind::TopHat => self.peak,
            // (1 − s)²(1 + s)² = (1 − s²)²
            RadialKind::GusarovBell => self.peak * (1.0 - s2) * (1.0 - s2),
        }
    }
}
