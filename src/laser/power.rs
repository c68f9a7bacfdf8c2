//! Emitted laser power as a function of time: continuous or rectangular pulses (5.1)–(5.2).
//!
//! The energy of a time step is the exact integral ∫P dt over the step, in closed form, so a
//! pulse train whose pulses are shorter than the step is neither aliased nor missed.

use serde::{Deserialize, Serialize};

use super::error::{non_negative, positive, LaserError, Result};

/// Rectangular pulsing of (5.2): pulse `n = 0, 1, …` is on during `[n·T, n·T + duty·T)`.
///
/// In the seed's notation `T = 1/f_rep` and `duty·T = Δt_pulse`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PulseParams {
    /// Repetition period `T = 1/f_rep` [s], > 0.
    pub period_s: f64,
    /// Fraction of the period the laser is on, `Δt_pulse·f_rep`, in (0, 1].
    pub duty: f64,
}

/// Parameters of the emitted power P(t) (5.1)–(5.2). Time t = 0 is the start of the first pulse.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PowerParams {
    /// Power while the laser is on [W]: the continuous power, or the pulse power `P_pulse` of
    /// (5.2) when `pulse` is given. Use [`PowerParams::pulsed_from_effective`] to start from the
    /// effective power `P_laser` of (5.1).
    pub power_w: f64,
    /// Rectangular pulsing; `None` for a continuous beam.
    #[serde(default)]
    pub pulse: Option<PulseParams>,
    /// The laser is switched off for good at this time [s]; `None`: never.
    #[serde(default)]
    pub off_after_s: Option<f64>,
}

impl PowerParams {
    /// Continuous beam of `power_w`.
    pub fn continuous(power_w: f64) -> Self {
        Self { power_w, pulse: None, off_after_s: None }
    }

    /// Pulse train from the effective power (5.1): `P_pulse = P_laser / (f_rep Δt_pulse)`.
    pub fn pulsed_from_effective(p_laser_w: f64, f_rep_hz: f64, dt_pulse_s: f64) -> Result<Self> {
        let f = positive("pulse.f_rep", f_rep_hz)?;
        let w = positive("pulse.dt_pulse", dt_pulse_s)?;
        let period_s = 1.0 / f;
        let duty = w * f;
        let p_pulse = non_negative("power_w", p_laser_w)? / duty;
        Ok(Self { power_w: p_pulse, pulse: Some(PulseParams { period_s, duty }), off_after_s: None })
    }
}

/// Validated power schedule P(t), (5.1)–(5.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PowerSchedule {
    power_w: f64,
    /// (period, on-time) when pulsed.
    pulse: Option<(f64, f64)>,
    off_after_s: f64,
}

impl PowerSchedule {
    /// Validates `p`: `power_w >= 0`, `period_s > 0`, `duty ∈ (0, 1]`, `off_after_s >= 0`.
    pub fn new(p: &PowerParams) -> Result<Self> {
        let power_w = non_negative("power_w", p.power_w)?;
        let pulse = match p.pulse {
            None => None,
            Some(q) => {
                let period = positive("pulse.period_s", q.period_s)?;
                if !(q.duty.is_finite() && q.duty > 0.0 && q.duty <= 1.0) {
                    return Err(LaserError::OutOfRange {
                        name: "pulse.duty",
                        value: q.duty,
                        range: "(0, 1]",
                    });
                }
                if q.duty == 1.0 {
                    None
                } else {
                    Some((period, q.duty * period))
                }
            }
        };
        let off_after_s = match p.off_after_s {
            None => f64::INFINITY,
            Some(t) => non_negative("off_after_s", t)?,
        };
        Ok(Self { power_w, pulse, off_after_s })
    }

    /// Effective (time-averaged) power of (5.1), `P_laser = f_rep Δt_pulse P_pulse` [W].
    pub fn effective_power(&self) -> f64 {
        match self.pulse {
            None => self.power_w,
            Some((period, on)) => self.power_w * (on / period),
        }
    }

    /// Instantaneous power P(t) [W] of (5.2): zero before t = 0 and from `off_after_s` on;
    /// a pulse is on on the half-open interval `[nT, nT + Δt_pulse)`.
    pub fn power(&self, t: f64) -> f64 {
        if !(t >= 0.0 && t < self.off_after_s) {
            return 0.0;
        }
        match self.pulse {
            None => self.power_w,
            Some((period, on)) => {
                let (_, r) = split(t, period);
                if r < on {
                    self.power_w
                } else {
                    0.0
                }
            }
        }
    }

    /// Exact emitted energy ∫_{t0}^{t1} P(t) dt [J] of (5.2); 0 for `t1 <= t0` or non-finite input.
    ///
    /// For pulses the integral is `P_pulse·[(n1 − n0)·Δt_pulse + min(r1, Δt_pulse) − min(r0, Δt_pulse)]`
    /// with `t = n·T + r`, so it is exact for any step length and adds up over consecutive
    /// steps to the energy of the whole interval up to round-off.
    pub fn energy(&self, t0: f64, t1: f64) -> f64 {
        if !(t0.is_finite() && t1.is_finite()) {
            return 0.0;
        }
        let a = t0.max(0.0);
        let b = t1.min(self.off_after_s);
        if b <= a {
            return 0.0;
        }
        match self.pulse {
            None => self.power_w * (b - a),
            Some((period, on)) => {
                let (n0, r0) = split(a, period);
                let (n1, r1) = split(b, period);
                self.power_w * ((n1 - n0) * on + r1.min(on) - r0.min(on))
            }
        }
    }

    /// Time [s] after which the power is zero for good (`+∞` if never).
    pub fn off_after(&self) -> f64 {
        self.off_after_s
    }
}

/// `t = n·T + r` with integer-valued `n >= 0` and `r ∈ [0, T]`, robust to round-off.
fn split(t: f64, period: f64) -> (f64, f64) {
    let n = (t / period).floor();
    let r = (t - n * period).clamp(0.0, period);
    (n, r)
}
