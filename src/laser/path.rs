//! Scan path of the focal midpoint x_laser(t) on the irradiated surface (§5, §8.3): straight
//! tracks run one after another at constant speed, or a fixed spot.
//!
//! The laser is on while a track runs and off during the idle time before a track and after
//! the last one. Positions are lateral (x1, x2) coordinates; the beam points along −x3.

use serde::{Deserialize, Serialize};

use super::error::{finite, non_negative, positive, LaserError, Result};

/// One straight track, run at constant speed from `from_xy` to `to_xy`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackParams {
    /// Start of the track (x1, x2) [m].
    pub from_xy: [f64; 2],
    /// End of the track (x1, x2) [m].
    pub to_xy: [f64; 2],
    /// Scan speed v_laser [m/s], > 0.
    pub speed_m_s: f64,
    /// Laser-off time before this track starts (jump from the previous track) [s], >= 0.
    #[serde(default)]
    pub idle_before_s: f64,
}

/// Scan path parameters: either `tracks` (run in order from `start_s`) or `fixed_spot_xy`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScanPathParams {
    /// A motionless spot (x1, x2) [m], on from `start_s` on. Excludes `tracks`.
    #[serde(default)]
    pub fixed_spot_xy: Option<[f64; 2]>,
    /// Tracks run one after another.
    #[serde(default)]
    pub tracks: Vec<TrackParams>,
    /// Time at which the path starts (first idle time, then the first track) [s].
    #[serde(default)]
    pub start_s: f64,
}

impl ScanPathParams {
    /// A motionless spot, on from t = 0.
    pub fn fixed(xy: [f64; 2]) -> Self {
        Self { fixed_spot_xy: Some(xy), tracks: Vec::new(), start_s: 0.0 }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    from: [f64; 2],
    to: [f64; 2],
    t_on: f64,
    t_off: f64,
}

/// Validated scan path.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanPath {
    fixed: Option<[f64; 2]>,
    start_s: f64,
    segments: Vec<Segment>,
}

/// What a scan path amounts to: for `meltpoint check` and the energy a run must emit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathSummary {
    /// Tracks (0 for a fixed spot).
    pub tracks: usize,
    /// Σ track length [m].
    pub length_m: f64,
    /// Σ track length / speed: the time the path is lit [s] (`+∞` for a fixed spot).
    pub on_time_s: f64,
    /// Time at which the last track ends [s] (`+∞` for a fixed spot).
    pub end_s: f64,
}

/// One lit piece of a time interval: `[t0, t1)` lies within one track (or the fixed spot).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LitInterval {
    /// Start of the lit piece [s].
    pub t0: f64,
    /// End of the lit piece [s].
    pub t1: f64,
    /// Spot center at the midpoint of the lit piece (x1, x2) [m].
    pub spot_xy: [f64; 2],
    /// Spot center at the end of the lit piece [m] (where a step whose rate is taken at its
    /// end, BDF2's, puts the source).
    pub end_xy: [f64; 2],
}

impl ScanPath {
    /// Validates `p`: exactly one of `fixed_spot_xy` / non-empty `tracks`; speeds > 0, idle
    /// times >= 0, all coordinates finite.
    pub fn new(p: &ScanPathParams) -> Result<Self> {
        let start_s = finite("path.start_s", p.start_s)?;
        match (p.fixed_spot_xy, p.tracks.is_empty()) {
            (Some(_), false) => Err(LaserError::Path("give either `fixed_spot_xy` or `tracks`, not both")),
            (None, true) => Err(LaserError::Path("no `tracks` and no `fixed_spot_xy`")),
            (Some(xy), true) => {
                finite("path.fixed_spot_xy", xy[0])?;
                finite("path.fixed_spot_xy", xy[1])?;
                Ok(Self { fixed: Some(xy), start_s, segments: Vec::new() })
            }
            (None, false) => {
                let mut t = start_s;
                let mut segments = Vec::with_capacity(p.tracks.len());
                for tr in &p.tracks {
                    for v in tr.from_xy.iter().chain(tr.to_xy.iter()) {
                        finite("path.tracks.from_xy/to_xy", *v)?;
                    }
                    let v = positive("path.tracks.speed_m_s", tr.speed_m_s)?;
                    t += non_negative("path.tracks.idle_before_s", tr.idle_before_s)?;
                    let len = (tr.to_xy[0] - tr.from_xy[0]).hypot(tr.to_xy[1] - tr.from_xy[1]);
                    let t_off = t + len / v;
                    segments.push(Segment { from: tr.from_xy, to: tr.to_xy, t_on: t, t_off });
                    t = t_off;
                }
                Ok(Self { fixed: None, start_s, segments })
            }
        }
    }

    /// Time at which the last track ends (`+∞` for a fixed spot).
    pub fn end_time(&self) -> f64 {
        self.segments.last().map_or(f64::INFINITY, |s| s.t_off)
    }

    /// Number of tracks, their total length, the lit time and the end time.
    pub fn summary(&self) -> PathSummary {
        if self.fixed.is_some() {
            return PathSummary { tracks: 0, length_m: 0.0, on_time_s: f64::INFINITY, end_s: f64::INFINITY };
        }
        let length_m = self.segments.iter().map(|s| (s.to[0] - s.from[0]).hypot(s.to[1] - s.from[1])).sum();
        let on_time_s = self.segments.iter().map(|s| s.t_off - s.t_on).sum();
        PathSummary { tracks: self.segments.len(), length_m, on_time_s, end_s: self.end_time() }
    }

    /// Whether the laser is on at `t` (on a track's half-open interval `[t_on, t_off)`, or from
    /// `start_s` on for a fixed spot).
    pub fn is_on(&self, t: f64) -> bool {
        if self.fixed.is_some() {
            return t >= self.start_s;
        }
        self.segments.iter().any(|s| t >= s.t_on && t < s.t_off)
    }

    /// Spot center x_laser(t) (x1, x2) [m]: linear along the running track; while off it waits
    /// at the start of the next track, after the last track at its end.
    pub fn position(&self, t: f64) -> [f64; 2] {
        if let Some(xy) = self.fixed {
            return xy;
        }
        for s in &self.segments {
            if t < s.t_on {
                return s.from;
            }
            if t < s.t_off {
                return lerp(s, t);
            }
        }
        self.segments.last().map_or([0.0; 2], |s| s.to)
    }

    /// Spot velocity dx_laser/dt (x1, x2) [m/s] while a track runs at `t`; `None` for a fixed
    /// spot or while the laser waits between or after tracks.
    pub fn velocity(&self, t: f64) -> Option<[f64; 2]> {
        let s = self.segments.iter().find(|s| t >= s.t_on && t < s.t_off)?;
        let d = s.t_off - s.t_on;
        (d > 0.0).then(|| [(s.to[0] - s.from[0]) / d, (s.to[1] - s.from[1]) / d])
    }

    /// The lit pieces of `[t0, t1)`, one per track it overlaps, in time order, each with the spot
    /// center at the piece's midpoint (the position a step uses: midpoint rule in time).
    pub fn lit_intervals(&self, t0: f64, t1: f64) -> Vec<LitInterval> {
        let mut out = Vec::new();
        if !(t0.is_finite() && t1.is_finite()) || t1 <= t0 {
            return out;
        }
        if let Some(xy) = self.fixed {
            let a = t0.max(self.start_s);
            if a < t1 {
                out.push(LitInterval { t0: a, t1, spot_xy: xy, end_xy: xy });
            }
            return out;
        }
        for s in &self.segments {
            let a = t0.max(s.t_on);
            let b = t1.min(s.t_off);
            if a < b {
                out.push(LitInterval { t0: a, t1: b, spot_xy: lerp(s, 0.5 * (a + b)), end_xy: lerp(s, b) });
            }
        }
        out
    }
}

fn lerp(s: &Segment, t: f64) -> [f64; 2] {
    let d = s.t_off - s.t_on;
    let w = if d > 0.0 { ((t - s.t_on) / d).clamp(0.0, 1.0) } else { 1.0 };
    [s.from[0] + w * (s.to[0] - s.from[0]), s.from[1] + w * (s.to[1] - s.from[1])]
}
