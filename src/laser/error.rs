//! Errors of the laser module: invalid parameters and mismatched inputs.

/// Why a laser parameter set or a call into the laser module was rejected.
///
/// `name` is the parameter's key as spelled in the parameter structs (e.g. `pulse.duty`), so a
/// caller that fills them from a scene can point at the offending key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LaserError {
    /// A quantity that must be strictly positive (radius, speed, period, …) is not.
    #[error("`{name}` must be finite and > 0, got {value}")]
    NotPositive { name: &'static str, value: f64 },
    /// A quantity that must be non-negative (power, absorptivity, delay, volume, …) is not.
    #[error("`{name}` must be finite and >= 0, got {value}")]
    Negative { name: &'static str, value: f64 },
    /// A quantity outside its admissible interval (duty in (0, 1], ρ_h in [0, 1), …).
    #[error("`{name}` = {value} is outside {range}")]
    OutOfRange { name: &'static str, value: f64, range: &'static str },
    /// A coordinate or time that must be finite is NaN or infinite.
    #[error("`{name}` must be finite, got {value}")]
    NotFinite { name: &'static str, value: f64 },
    /// Input slices of one call have different lengths.
    #[error("`{what}` has length {got}, expected {expected}")]
    LengthMismatch { what: &'static str, expected: usize, got: usize },
    /// The scan path is ill-defined (no track and no fixed spot, or both).
    #[error("scan path: {0}")]
    Path(&'static str),
    /// Adaptive quadrature did not reach its tolerance within its subdivision budget.
    #[error("adaptive quadrature did not converge: estimate {estimate}, error estimate {error}")]
    Quadrature { estimate: f64, error: f64 },
}

/// Result of the laser module.
pub type Result<T> = std::result::Result<T, LaserError>;

pub(crate) fn positive(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(LaserError::NotPositive { name, value })
    }
}

pub(crate) fn non_negative(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(LaserError::Negative { name, value })
    }
}

pub(crate) fn finite(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(LaserError::NotFinite { name, value })
    }
}

/// Absorptivities / absorptances live in [0, 1].
pub(crate) fn fraction(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && (0.0..=1.0).contains(&value) {
        Ok(value)
    } else {
        Err(LaserError::OutOfRange { name, value, range: "[0, 1]" })
    }
}
