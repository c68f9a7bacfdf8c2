//! Errors of the ray tracer: invalid parameters and mismatched inputs. No ray-tracing call
//! panics on bad input; it returns one of these.

/// Why a ray-tracing parameter set or call was rejected.
///
/// `name` is the key as spelled in [`super::RayParams`] (or the argument name), so a caller
/// that fills the parameters from a scene can point at the offending key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RayError {
    /// A parameter outside its admissible range.
    #[error("ray parameter `{name}` = {value} is outside {range}")]
    OutOfRange { name: &'static str, value: f64, range: &'static str },
    /// A vector parameter that is unusable (zero, non-finite, or pointing the wrong way).
    #[error("ray parameter `{name}`: {reason}")]
    BadVector { name: &'static str, reason: String },
    /// The targets were built with another absorption radius than the parameters give.
    #[error("targets built with r_abs = {targets} m, but `r_abs_m` = {params} m")]
    RAbsMismatch { targets: f64, params: f64 },
    /// Input slices of one call have different lengths.
    #[error("`{what}` has length {got}, expected {expected}")]
    LengthMismatch { what: &'static str, expected: usize, got: usize },
    /// A per-point input value is invalid (non-finite position, non-positive volume, …).
    #[error("`{what}` of point {index}: {reason}")]
    BadPoint { what: &'static str, index: usize, reason: String },
    /// The material point set is empty: there is nothing to irradiate.
    #[error("ray targets: no material points")]
    NoPoints,
    /// A time interval is empty, reversed or non-finite.
    #[error("bad time interval [{t0}, {t1})")]
    BadInterval { t0: f64, t1: f64 },
    /// One call would need more work than the configured bound (sub-steps or new rays).
    #[error("ray step needs {needed} {what}, more than the bound {bound}")]
    TooMuchWork { what: &'static str, needed: f64, bound: f64 },
    /// Shape functions and point data do not fit together.
    #[error("normals: {0}")]
    Normals(String),
    /// A checkpointed ray state is inconsistent.
    #[error("ray state: {0}")]
    State(String),
}

/// Result of the ray module.
pub type Result<T> = std::result::Result<T, RayError>;

pub(crate) fn positive(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(RayError::OutOfRange { name, value, range: "(0, ∞)" })
    }
}

pub(crate) fn in_range(
    name: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    lo_open: bool,
    hi_open: bool,
    range: &'static str,
) -> Result<f64> {
    let ok_lo = if lo_open { value > lo } else { value >= lo };
    let ok_hi = if hi_open { value < hi } else { value <= hi };
    if value.is_finite() && ok_lo && ok_hi {
        Ok(value)
    } else {
        Err(RayError::OutOfRange { name, value, range })
    }
}
