//! Scan strategies of laser powder bed fusion, expanded into the straight tracks of
//! [`super::path`]: a hatch of parallel lines over a rectangle (hatch distance, hatch angle
//! rotated per layer, serpentine or unidirectional), an optional contour of the rectangle
//! offset inward by the beam offset, and islands (the rectangle split into squares, each
//! hatched, the island hatch turned by 90° on alternate islands, in a checkerboard, row or
//! seeded shuffled order).
//!
//! Everything here is a pure function of its parameters; [`expand`] gives the track list a
//! [`super::ScanPath`] runs. The laser is off while it jumps from the end of one track to the
//! start of the next: the jump takes `jump_idle_s + |jump| / jump_speed_m_s`.
//!
//! Hatch lines (derivation of [`hatch_lines`] and [`clip_line`]): with the hatch direction
//! d = (cos α, sin α) and the normal n = (−sin α, cos α), the lines are {x : n·(x − c) = s_k}
//! with c the rectangle's center. The rectangle's extent across the lines is
//! L = max_corner n·(x − c) − min_corner n·(x − c) = W |sin α| + H |cos α|; it holds
//! N = max(1, ⌊L/h⌋) lines, spaced by h and centered in L (the first at (L − (N − 1) h)/2 from
//! the edge, which is h/2 when L/h is an integer), so that each line stands for a band of
//! width h and the total hatch length is the area / h up to one line. Each line
//! x(t) = c + s_k n + t d is clipped to the rectangle by Liang–Barsky: per axis a with d_a ≠ 0,
//! lo_a ≤ x_a(t) ≤ hi_a ⇔ t ∈ [min(t_lo, t_hi), max(t_lo, t_hi)], t_{lo,hi} = (lo_a, hi_a − c_a
//! − s_k n_a)/d_a; for d_a = 0 the line lies in the slab iff lo_a ≤ x_a ≤ hi_a. The chord is the
//! intersection of the two intervals; its ends lie on the side that bounds them, and are put
//! exactly there (the bounding coordinate set to the side, the other clamped into the
//! rectangle), so round-off never leaves an end outside the region.

use serde::{Deserialize, Serialize};

use super::path::TrackParams;

/// Most tracks one strategy may expand into (a guard against a hatch distance in the wrong
/// unit: every step scans the track list).
pub const MAX_TRACKS: usize = 100_000;

/// Stream of the counter-based generator that shuffles islands
/// ([`crate::geometry::random`]; the geometry module's streams are documented there).
pub const ISLAND_SHUFFLE_STREAM: u64 = 0x4953_4C44_0001;

/// Direction of consecutive hatch lines.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HatchPattern {
    /// Bidirectional: every other line is run backwards (short jumps).
    #[default]
    Serpentine,
    /// Every line along +d, with a jump back across the region between lines.
    Unidirectional,
}

/// When the contour is scanned.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ContourOrder {
    /// No contour.
    #[default]
    None,
    /// The contour before the hatch.
    First,
    /// The contour after the hatch.
    Last,
}

/// Order in which islands are scanned.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IslandOrder {
    /// The islands with even i + j first (row by row), then the odd ones: no two islands in a
    /// row share a side.
    #[default]
    Checkerboard,
    /// Row by row (j, then i).
    Rows,
    /// A permutation drawn from `seed` (counter-based: the same on every rank and restart).
    Shuffled,
}

/// A hatch strategy over a rectangle (`[laser.hatch]` in a scene).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HatchParams {
    /// Lower (x, y) corner of the scanned region [m].
    pub region_min_m: [f64; 2],
    /// Upper (x, y) corner of the scanned region [m].
    pub region_max_m: [f64; 2],
    /// Distance h between neighbouring hatch lines [m], > 0.
    pub hatch_distance_m: f64,
    /// Scan speed along the hatch lines [m/s], > 0.
    pub speed_m_s: f64,
    /// Hatch angle of layer 0 [deg], from +x towards +y.
    #[serde(default)]
    pub angle_deg: f64,
    /// The hatch angle turns by this much per layer [deg] (67° is common).
    #[serde(default)]
    pub rotation_deg: f64,
    /// Layer index: the hatch angle is `angle_deg + layer · rotation_deg`.
    #[serde(default)]
    pub layer: u32,
    /// Serpentine (default) or unidirectional lines.
    #[serde(default)]
    pub pattern: HatchPattern,
    /// Speed of the jump between tracks [m/s], > 0; absent: jumps take no time beyond
    /// `jump_idle_s`.
    #[serde(default)]
    pub jump_speed_m_s: Option<f64>,
    /// Laser-off time of every jump between tracks [s], >= 0 (default 0).
    #[serde(default)]
    pub jump_idle_s: f64,
    /// Contour: `"none"` (default), `"first"` or `"last"`.
    #[serde(default)]
    pub contour: ContourOrder,
    /// Beam offset: the contour runs on the region's border moved inward by this [m], >= 0
    /// and less than half the region's shorter side (default 0).
    #[serde(default)]
    pub contour_offset_m: f64,
    /// Scan speed of the contour [m/s], > 0 (default `speed_m_s`).
    #[serde(default)]
    pub contour_speed_m_s: Option<f64>,
    /// Side of the square islands [m], > 0; absent: one hatch over the whole region.
    #[serde(default)]
    pub island_m: Option<f64>,
    /// Island order: `"checkerboard"` (default), `"rows"` or `"shuffled"`.
    #[serde(default)]
    pub island_order: IslandOrder,
    /// Seed of `island_order = "shuffled"` (default: the scene's `solver.seed`).
    #[serde(default)]
    pub seed: Option<u64>,
}

/// Why a strategy was rejected; `key` is the parameter's name in [`HatchParams`] (with an axis
/// index for arrays, e.g. `region_max_m.1`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StrategyError {
    /// A value that must be finite is not.
    #[error("must be a finite number of {unit}, got {value}")]
    NotFinite { key: String, value: f64, unit: &'static str },
    /// A value that must be > 0 is not.
    #[error("must be > 0 {unit}, got {value} {unit}")]
    NotPositive { key: String, value: f64, unit: &'static str },
    /// A value that must be >= 0 is not.
    #[error("must be >= 0 {unit}, got {value} {unit}")]
    Negative { key: String, value: f64, unit: &'static str },
    /// Any other inconsistency, with its reason.
    #[error("{reason}")]
    Invalid { key: String, reason: String },
}

impl StrategyError {
    /// The offending key, relative to the strategy's table.
    pub fn key(&self) -> &str {
        match self {
            Self::NotFinite { key, .. }
            | Self::NotPositive { key, .. }
            | Self::Negative { key, .. }
            | Self::Invalid { key, .. } => key,
        }
    }
}

type R<T> = std::result::Result<T, StrategyError>;

fn finite(key: &str, value: f64, unit: &'static str) -> R<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(StrategyError::NotFinite { key: key.into(), value, unit })
    }
}

fn positive(key: &str, value: f64, unit: &'static str) -> R<f64> {
    if finite(key, value, unit)? > 0.0 {
        Ok(value)
    } else {
        Err(StrategyError::NotPositive { key: key.into(), value, unit })
    }
}

fn non_negative(key: &str, value: f64, unit: &'static str) -> R<f64> {
    if finite(key, value, unit)? >= 0.0 {
        Ok(value)
    } else {
        Err(StrategyError::Negative { key: key.into(), value, unit })
    }
}

/// A straight piece of a strategy, before timing: from, to, speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stroke {
    /// Start (x, y) [m].
    pub from: [f64; 2],
    /// End (x, y) [m].
    pub to: [f64; 2],
    /// Scan speed [m/s].
    pub speed: f64,
}

/// An axis-aligned island `[lo, hi]` at column `i`, row `j` of the island grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Island {
    /// Lower corner [m].
    pub lo: [f64; 2],
    /// Upper corner [m].
    pub hi: [f64; 2],
    /// Column (along x).
    pub i: usize,
    /// Row (along y).
    pub j: usize,
}

impl Island {
    /// Area [m²].
    pub fn area(&self) -> f64 {
        (self.hi[0] - self.lo[0]) * (self.hi[1] - self.lo[1])
    }
}

/// (cos a, sin a) of an angle in degrees, exact at multiples of 90° (so that a 0°/90° hatch
/// is exactly axis-parallel).
pub fn cos_sin_deg(a: f64) -> (f64, f64) {
    let r = a.rem_euclid(360.0);
    if r == 0.0 {
        (1.0, 0.0)
    } else if r == 90.0 {
        (0.0, 1.0)
    } else if r == 180.0 {
        (-1.0, 0.0)
    } else if r == 270.0 {
        (0.0, -1.0)
    } else {
        let (s, c) = r.to_radians().sin_cos();
        (c, s)
    }
}

/// The chord of the line x(t) = p + t d inside the rectangle `[lo, hi]` (Liang–Barsky, see the
/// module notes), from smaller to larger t; `None` when the line misses the rectangle or only
/// touches it in a point. The ends are exactly on the rectangle's boundary.
pub fn clip_line(p: [f64; 2], d: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> Option<[[f64; 2]; 2]> {
    // (t, the side the bound comes from: (axis, value)); None = unbounded by that axis.
    let mut t0 = (f64::NEG_INFINITY, None::<(usize, f64)>);
    let mut t1 = (f64::INFINITY, None::<(usize, f64)>);
    for a in 0..2 {
        if d[a] == 0.0 {
            if p[a] < lo[a] || p[a] > hi[a] {
                return None;
            }
            continue;
        }
        let ta = (lo[a] - p[a]) / d[a];
        let tb = (hi[a] - p[a]) / d[a];
        let (enter, leave) = if ta <= tb { ((ta, lo[a]), (tb, hi[a])) } else { ((tb, hi[a]), (ta, lo[a])) };
        if enter.0 > t0.0 {
            t0 = (enter.0, Some((a, enter.1)));
        }
        if leave.0 < t1.0 {
            t1 = (leave.0, Some((a, leave.1)));
        }
    }
    if !(t0.0 < t1.0) || !t0.0.is_finite() || !t1.0.is_finite() {
        return None;
    }
    let end = |(t, side): (f64, Option<(usize, f64)>)| {
        let mut x = [p[0] + t * d[0], p[1] + t * d[1]];
        for a in 0..2 {
            x[a] = x[a].clamp(lo[a], hi[a]);
        }
        if let Some((a, v)) = side {
            x[a] = v;
        }
        x
    };
    let (a, b) = (end(t0), end(t1));
    ((b[0] - a[0]).hypot(b[1] - a[1]) > 0.0).then_some([a, b])
}

/// Number of hatch lines across an extent `l` at spacing `h`: max(1, ⌊l/h⌋), with a relative
/// tolerance of 1e-9 so that an extent that is a multiple of h in decimal gives that multiple.
fn line_count(l: f64, h: f64) -> usize {
    ((l / h) * (1.0 + 1e-9)).floor().max(1.0) as usize
}

/// The hatch lines of the rectangle `[lo, hi]` at angle `angle_deg` and spacing `h`, in the
/// order they are met along the normal n, each oriented along +d (see the module notes).
pub fn hatch_lines(lo: [f64; 2], hi: [f64; 2], angle_deg: f64, h: f64) -> Vec<[[f64; 2]; 2]> {
    let (c, s) = cos_sin_deg(angle_deg);
    let d = [c, s];
    let n = [-s, c];
    let center = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
    let (w, ht) = (hi[0] - lo[0], hi[1] - lo[1]);
    let extent = w * n[0].abs() + ht * n[1].abs();
    let count = line_count(extent, h);
    let first = -0.5 * (count - 1) as f64 * h;
    (0..count)
        .filter_map(|k| {
            let sk = first + k as f64 * h;
            clip_line([center[0] + sk * n[0], center[1] + sk * n[1]], d, lo, hi)
        })
        .collect()
}

/// Hatch lines as strokes at `speed`: serpentine reverses every other line.
fn hatch_strokes(
    lo: [f64; 2],
    hi: [f64; 2],
    angle_deg: f64,
    h: f64,
    pattern: HatchPattern,
    speed: f64,
) -> Vec<Stroke> {
    hatch_lines(lo, hi, angle_deg, h)
        .into_iter()
        .enumerate()
        .map(|(k, [a, b])| {
            let back = pattern == HatchPattern::Serpentine && k % 2 == 1;
            let (from, to) = if back { (b, a) } else { (a, b) };
            Stroke { from, to, speed }
        })
        .collect()
}

/// The square islands of side `side` tiling `[lo, hi]` row by row (j, then i); the last column
/// and row are cut at the region's edge, so the islands' areas add up to the region's.
pub fn islands(lo: [f64; 2], hi: [f64; 2], side: f64) -> Vec<Island> {
    let count = |a: usize| (((hi[a] - lo[a]) / side) * (1.0 - 1e-9)).ceil().max(1.0) as usize;
    let (nx, ny) = (count(0), count(1));
    let edge = |a: usize, k: usize, n: usize| if k == n { hi[a] } else { lo[a] + k as f64 * side };
    let mut out = Vec::with_capacity(nx * ny);
    for j in 0..ny {
        for i in 0..nx {
            out.push(Island {
                lo: [edge(0, i, nx), edge(1, j, ny)],
                hi: [edge(0, i + 1, nx), edge(1, j + 1, ny)],
                i,
                j,
            });
        }
    }
    out
}

/// The order in which `islands` are scanned (indices into it).
pub fn island_order(islands: &[Island], order: IslandOrder, seed: u64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..islands.len()).collect();
    match order {
        IslandOrder::Rows => {}
        IslandOrder::Checkerboard => idx.sort_by_key(|&k| (islands[k].i + islands[k].j) % 2),
        IslandOrder::Shuffled => {
            idx.sort_by_key(|&k| (crate::geometry::random::hash(seed, ISLAND_SHUFFLE_STREAM, k as u64), k))
        }
    }
    idx
}

/// The contour: the border of `[lo, hi]` moved inward by `offset`, counter-clockwise from the
/// lower-left corner.
pub fn contour(lo: [f64; 2], hi: [f64; 2], offset: f64, speed: f64) -> Vec<Stroke> {
    let (x0, y0, x1, y1) = (lo[0] + offset, lo[1] + offset, hi[0] - offset, hi[1] - offset);
    let c = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]];
    c.windows(2).map(|w| Stroke { from: w[0], to: w[1], speed }).collect()
}

impl HatchParams {
    /// Hatch angle of this layer, `angle_deg + layer · rotation_deg` [deg].
    pub fn layer_angle_deg(&self) -> f64 {
        self.angle_deg + self.layer as f64 * self.rotation_deg
    }

    /// Checks every value (finite, in range, at most [`MAX_TRACKS`] tracks).
    pub fn validate(&self) -> R<()> {
        for a in 0..2 {
            finite(&format!("region_min_m.{a}"), self.region_min_m[a], "m")?;
            finite(&format!("region_max_m.{a}"), self.region_max_m[a], "m")?;
            if self.region_max_m[a] <= self.region_min_m[a] {
                return Err(StrategyError::Invalid {
                    key: format!("region_max_m.{a}"),
                    reason: format!(
                        "must exceed region_min_m.{a} = {} m, got {} m",
                        self.region_min_m[a], self.region_max_m[a]
                    ),
                });
            }
        }
        let h = positive("hatch_distance_m", self.hatch_distance_m, "m")?;
        positive("speed_m_s", self.speed_m_s, "m/s")?;
        finite("angle_deg", self.angle_deg, "deg")?;
        finite("rotation_deg", self.rotation_deg, "deg")?;
        if let Some(v) = self.jump_speed_m_s {
            positive("jump_speed_m_s", v, "m/s")?;
        }
        non_negative("jump_idle_s", self.jump_idle_s, "s")?;
        let o = non_negative("contour_offset_m", self.contour_offset_m, "m")?;
        let (w, ht) =
            (self.region_max_m[0] - self.region_min_m[0], self.region_max_m[1] - self.region_min_m[1]);
        if 2.0 * o >= w.min(ht) {
            return Err(StrategyError::Invalid {
                key: "contour_offset_m".into(),
                reason: format!(
                    "{o} m leaves no contour: it must be less than half the region's shorter side ({} m)",
                    0.5 * w.min(ht)
                ),
            });
        }
        if let Some(v) = self.contour_speed_m_s {
            positive("contour_speed_m_s", v, "m/s")?;
        }
        // Lines per rectangle of sides (a, b) at any angle: at most (a + b)/h + 1.
        let (estimate, key) = match self.island_m {
            Some(s) => {
                positive("island_m", s, "m")?;
                let cells = (w / s).ceil() * (ht / s).ceil();
                let key = if cells > MAX_TRACKS as f64 { "island_m" } else { "hatch_distance_m" };
                (cells * ((s.min(w) + s.min(ht)) / h + 1.0) + 4.0, key)
            }
            None => ((w + ht) / h + 1.0 + 4.0, "hatch_distance_m"),
        };
        if estimate > MAX_TRACKS as f64 {
            return Err(StrategyError::Invalid {
                key: key.into(),
                reason: format!(
                    "gives about {estimate:.3e} tracks, more than {MAX_TRACKS} (is the length in metres?)"
                ),
            });
        }
        Ok(())
    }

    /// The strokes in scan order: contour (first or last) and the hatch (by island when
    /// `island_m` is given, the island hatch turned by 90° where i + j is odd).
    pub fn strokes(&self, default_seed: u64) -> Vec<Stroke> {
        let (lo, hi) = (self.region_min_m, self.region_max_m);
        let (h, v) = (self.hatch_distance_m, self.speed_m_s);
        let alpha = self.layer_angle_deg();
        let mut hatch = Vec::new();
        match self.island_m {
            None => hatch = hatch_strokes(lo, hi, alpha, h, self.pattern, v),
            Some(side) => {
                let isl = islands(lo, hi, side);
                for k in island_order(&isl, self.island_order, self.seed.unwrap_or(default_seed)) {
                    let il = &isl[k];
                    let a = alpha + if (il.i + il.j) % 2 == 1 { 90.0 } else { 0.0 };
                    hatch.extend(hatch_strokes(il.lo, il.hi, a, h, self.pattern, v));
                }
            }
        }
        let border = || contour(lo, hi, self.contour_offset_m, self.contour_speed_m_s.unwrap_or(v));
        match self.contour {
            ContourOrder::None => hatch,
            ContourOrder::First => border().into_iter().chain(hatch).collect(),
            ContourOrder::Last => hatch.into_iter().chain(border()).collect(),
        }
    }

    /// Validates and expands into timed tracks: the first starts without idle time, each later
    /// one after the jump from the previous end, `jump_idle_s + |jump| / jump_speed_m_s`.
    pub fn expand(&self, default_seed: u64) -> R<Vec<TrackParams>> {
        self.validate()?;
        Ok(timed(&self.strokes(default_seed), self.jump_speed_m_s, self.jump_idle_s))
    }
}

/// Strokes as tracks with the idle time of each jump (none before the first).
pub fn timed(strokes: &[Stroke], jump_speed: Option<f64>, jump_idle: f64) -> Vec<TrackParams> {
    let mut prev: Option<[f64; 2]> = None;
    strokes
        .iter()
        .map(|s| {
            let idle = match prev {
                None => 0.0,
                Some(p) => {
                    let jump = (s.from[0] - p[0]).hypot(s.from[1] - p[1]);
                    jump_idle + jump_speed.map_or(0.0, |v| jump / v)
                }
            };
            prev = Some(s.to);
            TrackParams { from_xy: s.from, to_xy: s.to, speed_m_s: s.speed, idle_before_s: idle }
        })
        .collect()
}

#[cfg(test)]
mod tests;
