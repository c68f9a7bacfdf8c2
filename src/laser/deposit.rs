//! Orchestration: absorbed power per material point (6.7), depth below the top of the part,
//! the overlap correction of §7.4, and a thread-count independent sum.

use std::collections::HashMap;

use rayon::prelude::*;

use super::error::{finite, positive, LaserError, Result};
use super::source::Source;

/// Chunk length of [`ordered_sum`]; fixed, so the grouping never depends on the thread count.
pub const SUM_CHUNK: usize = 1024;

/// Neumaier-compensated sequential sum: (sum, compensation), the exact sum being ≈ sum + c.
fn neumaier(xs: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let (mut s, mut c) = (0.0f64, 0.0f64);
    for x in xs {
        let t = s + x;
        if s.abs() >= x.abs() {
            c += (s - t) + x;
        } else {
            c += (x - t) + s;
        }
        s = t;
    }
    (s, c)
}

/// Deterministic parallel sum: the slice is cut into fixed chunks of [`SUM_CHUNK`] values, each
/// chunk is summed sequentially with Neumaier compensation (chunks in parallel), and the chunks'
/// (sum, compensation) pairs are combined sequentially in chunk order, again compensated. The
/// grouping depends only on the slice length, so the result is bit-identical for any number of
/// rayon threads (rayon's own `sum` is not), and accurate to about one rounding of the exact sum
/// unless the compensations themselves cancel catastrophically.
pub fn ordered_sum(xs: &[f64]) -> f64 {
    if xs.len() <= SUM_CHUNK {
        let (s, c) = neumaier(xs.iter().copied());
        return s + c;
    }
    let partial: Vec<(f64, f64)> = xs.par_chunks(SUM_CHUNK).map(|c| neumaier(c.iter().copied())).collect();
    let (s, c) = neumaier(partial.iter().flat_map(|&(s, c)| [s, c]));
    s + c
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(LaserError::LengthMismatch { what, expected, got })
    }
}

/// Depth below a horizontal plane, `z = z_top − x3` (6.8) with the focal plane at `z_top` (the
/// seed's reading of (6.8): the focal midpoint lies on the irradiated surface, here a plane).
pub fn depths_below_plane(positions: &[[f64; 3]], z_top: f64, out: &mut [f64]) -> Result<()> {
    finite("z_top", z_top)?;
    check_len("depths", positions.len(), out.len())?;
    out.par_iter_mut().zip(positions.par_iter()).for_each(|(d, x)| *d = z_top - x[2]);
    Ok(())
}

/// Depth below the top of the irradiated part along the beam (−x3), per material point:
/// `z_p = z_top(p) − x_p3`.
///
/// `z_top(p)` is the highest material top among points `q` within lateral distance
/// `lateral_radius` of `p` (`p` itself included), where the top of the material that `q`
/// represents is taken half its characteristic length `h_q = v_q^{1/3}` above `x_q3` — exact for
/// the cubic cells of a regular grid, an estimate for tetrahedra. So a point in the top layer of
/// a grid gets depth `h/2`, which is the midpoint rule in depth.
///
/// Search: a uniform grid in (x1, x2) with cell size `lateral_radius`; each cell keeps its points
/// sorted by descending top (ties by index), so a query scans the 3×3 neighbouring cells and
/// stops in each at the first point within range. `lateral_radius` ≈ the point spacing `h`.
/// The result depends on positions only (max is exact), not on order or thread count.
/// Overhangs are not seen: a point under a gap below an overhang is as deep as below solid
/// material (the beam is assumed to reach the column's top only).
pub fn column_top_depths(
    positions: &[[f64; 3]],
    volumes: &[f64],
    lateral_radius: f64,
    out: &mut [f64],
) -> Result<()> {
    let radius = positive("lateral_radius", lateral_radius)?;
    check_len("volumes", positions.len(), volumes.len())?;
    check_len("depths", positions.len(), out.len())?;
    validate_points(positions, volumes)?;
    let key = |x: &[f64; 3]| ((x[0] / radius).floor() as i64, (x[1] / radius).floor() as i64);
    let tops: Vec<f64> = positions.iter().zip(volumes).map(|(x, v)| x[2] + 0.5 * v.cbrt()).collect();
    let mut order: Vec<usize> = (0..positions.len()).collect();
    order.sort_by(|&a, &b| {
        key(&positions[a]).cmp(&key(&positions[b])).then(tops[b].total_cmp(&tops[a])).then(a.cmp(&b))
    });
    let mut cells: HashMap<(i64, i64), (usize, usize)> = HashMap::new();
    let mut i = 0;
    while i < order.len() {
        let k = key(&positions[order[i]]);
        let mut j = i + 1;
        while j < order.len() && key(&positions[order[j]]) == k {
            j += 1;
        }
        cells.insert(k, (i, j));
        i = j;
    }
    let r2 = radius * radius;
    out.par_iter_mut().enumerate().for_each(|(p, d)| {
        let x = positions[p];
        let (ci, cj) = key(&x);
        let mut best = tops[p];
        for di in -1..=1 {
            for dj in -1..=1 {
                let Some(&(a, b)) = cells.get(&(ci + di, cj + dj)) else { continue };
                for &q in &order[a..b] {
                    if tops[q] <= best {
                        break;
                    }
                    let y = positions[q];
                    let (dx, dy) = (y[0] - x[0], y[1] - x[1]);
                    if dx * dx + dy * dy <= r2 {
                        best = tops[q];
                        break;
                    }
                }
            }
        }
        *d = best - x[2];
    });
    Ok(())
}

fn validate_points(positions: &[[f64; 3]], volumes: &[f64]) -> Result<()> {
    if let Some(x) = positions.iter().flatten().find(|c| !c.is_finite()) {
        return Err(LaserError::NotFinite { name: "positions", value: *x });
    }
    if let Some(v) = volumes.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
        return Err(LaserError::Negative { name: "volumes", value: *v });
    }
    Ok(())
}

/// What [`point_powers`] deposited.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointPowerSummary {
    /// Σ_p P·I_p·v_p before any correction [W].
    pub raw_w: f64,
    /// Σ_p P_p actually written to `out` [W] (= `raw_w·scale`).
    pub deposited_w: f64,
    /// Factor applied to every point: `ζP / raw` when renormalized, else 1.
    pub scale: f64,
    /// Σ v_p over points with I_p > 0 [m³]: the discrete heat-affected volume v_h^HAZ of (7.13).
    pub heated_volume_m3: f64,
}

/// Absorbed power per material point, `P_p = P·I(r_p, z_p)·v_p` (6.7), with `r_p` from (6.8)
/// (lateral distance to `spot_xy`) and `z_p = depths[p]` (see [`column_top_depths`],
/// [`depths_below_plane`]).
///
/// With `renormalize`, the overlap correction of §7.4 is applied as a discrete renormalization:
/// every `P_p` is scaled by `ζP / Σ_q P I_q v_q`, so that the part absorbs exactly the
/// absorptance ζ = `source.absorptance()` times `P` whatever the overlap of the source volume
/// with the discretized part. (7.13) read literally, `I·πR²L/v_h^HAZ`, is not used: on a sphere it
/// overshoots ζP (the cylinder πR²L is not where the intensity lives); the factor
/// `πR²L / heated_volume_m3` is available from the summary for comparison. If nothing is lit
/// (`raw = 0`), nothing is deposited and `scale = 1`.
///
/// Points are independent (parallel over points); the sums use [`ordered_sum`], so `out` and the
/// summary are bit-identical for any thread count.
#[allow(clippy::too_many_arguments)]
pub fn point_powers<S: Source + ?Sized>(
    source: &S,
    power_w: f64,
    spot_xy: [f64; 2],
    positions: &[[f64; 3]],
    depths: &[f64],
    volumes: &[f64],
    renormalize: bool,
    out: &mut [f64],
) -> Result<PointPowerSummary> {
    let n = positions.len();
    check_len("depths", n, depths.len())?;
    check_len("volumes", n, volumes.len())?;
    check_len("out", n, out.len())?;
    super::error::non_negative("power_w", power_w)?;
    finite("spot_xy", spot_xy[0])?;
    finite("spot_xy", spot_xy[1])?;
    validate_points(positions, volumes)?;
    if let Some(d) = depths.iter().find(|d| d.is_nan()) {
        return Err(LaserError::NotFinite { name: "depths", value: *d });
    }
    // Per watt first: I_p v_p.
    out.par_iter_mut().enumerate().for_each(|(p, o)| {
        let x = positions[p];
        let r = (x[0] - spot_xy[0]).hypot(x[1] - spot_xy[1]);
        *o = source.intensity(r, depths[p]) * volumes[p];
    });
    let per_watt = ordered_sum(out);
    let heated: Vec<f64> =
        out.par_iter().zip(volumes.par_iter()).map(|(o, v)| if *o > 0.0 { *v } else { 0.0 }).collect();
    let heated_volume_m3 = ordered_sum(&heated);
    let raw_w = power_w * per_watt;
    let scale = if renormalize && per_watt > 0.0 { source.absorptance() / per_watt } else { 1.0 };
    let factor = if renormalize && per_watt > 0.0 { power_w * scale } else { power_w };
    out.par_iter_mut().for_each(|o| *o *= factor);
    let deposited_w = ordered_sum(out);
    Ok(PointPowerSummary { raw_w, deposited_w, scale, heated_volume_m3 })
}
