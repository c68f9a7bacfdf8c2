//! Settling of a deposited bed under gravity with overlap removal: the built-in densifier.
//!
//! A quasi-static, frictionless compaction in the spirit of position-based dynamics (Müller
//! et al. 2007, the projection of non-penetration constraints) and of the shaking algorithms
//! of random packings (Jodrey & Tory 1985): each cycle every particle is shaken by a seeded
//! random displacement, then lowered by a gravity step, both decreasing linearly to zero
//! (annealing); the overlaps this creates are projected away by Gauss–Seidel sweeps
//! over the neighbour pairs in index order, each pair pushed apart along its centre line in
//! inverse proportion to the particles' masses, and every particle is kept on the plate and
//! inside the side walls. A final stage without shaking or gravity projects until the largest
//! overlap is below `tolerance · d_min`. On the D50 = 30 µm layer of docs/packing.md a rain
//! deposition at 0.57–0.58 in the standard window settles to 0.61–0.63, its bed 12–15 % lower. Pure and deterministic: every draw is keyed by
//! `(seed, stream, cycle · n + particle)`.

use super::packing_stats::pairs_within;
use super::random::{streams, uniform};
use super::{PackedBed, Particle};

/// Parameters of [`settle_bed`]; lengths are fractions of the smallest diameter of the bed.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SettleParams {
    /// Shake-and-lower cycles.
    pub cycles: usize,
    /// Downward step of the first cycle, decreasing linearly like the shake (so that the
    /// last cycles close the contacts to well below the contact tolerance).
    pub gravity_step: f64,
    /// Shake amplitude of the first cycle (each component uniform in `[−a, a]`), decreasing
    /// linearly to zero at the last cycle.
    pub shake: f64,
    /// Projection sweeps per cycle.
    pub sweeps: usize,
    /// Largest overlap left by the final projection.
    pub tolerance: f64,
    /// Sweeps the final projection may take before it gives up (the bed then keeps the
    /// overlap it reached, which [`super::packing_stats::max_relative_overlap`] reports).
    pub max_final_sweeps: usize,
}

impl Default for SettleParams {
    /// The defaults of `geometry.powder.packing = "settled"` and `meltpoint pack`'s built-in
    /// engine. More cycles compact further, slowly (D50 = 30 µm layer, seed 1: 100 cycles
    /// 0.585, 400 cycles 0.612, 1600 cycles 0.629 in the window; the cost is linear).
    fn default() -> Self {
        Self {
            cycles: 400,
            gravity_step: 0.02,
            shake: 0.08,
            sweeps: 6,
            tolerance: 1e-6,
            max_final_sweeps: 20_000,
        }
    }
}

fn clamp_to_box(p: &mut Particle, bed: &PackedBed) {
    for k in 0..2 {
        p.center[k] = p.center[k].clamp(bed.region_min[k] + p.radius, bed.region_max[k] - p.radius);
    }
    p.center[2] = p.center[2].max(bed.substrate_top + p.radius);
}

/// One Gauss–Seidel sweep over `pairs`: returns the largest overlap met (before its push).
fn project(ps: &mut [Particle], pairs: &[(usize, usize)], bed: &PackedBed) -> f64 {
    let mut worst: f64 = 0.0;
    for &(i, j) in pairs {
        let (a, b) = (ps[i], ps[j]);
        let d = [a.center[0] - b.center[0], a.center[1] - b.center[1], a.center[2] - b.center[2]];
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let ov = a.radius + b.radius - len;
        if ov <= 0.0 {
            continue;
        }
        worst = worst.max(ov);
        let n = if len > 0.0 { [d[0] / len, d[1] / len, d[2] / len] } else { [0.0, 0.0, 1.0] };
        let (wa, wb) = (a.radius.powi(-3), b.radius.powi(-3));
        let (fa, fb) = (ov * wa / (wa + wb), ov * wb / (wa + wb));
        for k in 0..3 {
            ps[i].center[k] += fa * n[k];
            ps[j].center[k] -= fb * n[k];
        }
        clamp_to_box(&mut ps[i], bed);
        clamp_to_box(&mut ps[j], bed);
    }
    worst
}

/// Largest overlap `r_i + r_j − |c_i − c_j|` (0 when none overlap).
fn max_overlap(ps: &[Particle]) -> f64 {
    pairs_within(ps, 0.0, 0.0)
        .into_iter()
        .map(|(i, j)| {
            let (a, b) = (&ps[i], &ps[j]);
            let d = (0..3).map(|k| (a.center[k] - b.center[k]).powi(2)).sum::<f64>().sqrt();
            a.radius + b.radius - d
        })
        .fold(0.0, f64::max)
}

/// Settles `bed` (see the module documentation); particles keep their radii and indices.
pub fn settle_bed(bed: &PackedBed, params: &SettleParams, seed: u64) -> PackedBed {
    let mut ps = bed.particles.clone();
    let n = ps.len();
    if n == 0 {
        return bed.clone();
    }
    let d_min = 2.0 * ps.iter().map(|p| p.radius).fold(f64::INFINITY, f64::min);
    let margin = d_min * (2.0 * params.shake + params.gravity_step + 0.1);
    for cycle in 0..params.cycles {
        let left = 1.0 - cycle as f64 / params.cycles as f64;
        let amp = params.shake * d_min * left;
        for (i, p) in ps.iter_mut().enumerate() {
            let key = 3 * (cycle as u64 * n as u64 + i as u64);
            for k in 0..3 {
                p.center[k] += amp * (2.0 * uniform(seed, streams::SETTLE_SHAKE, key + k as u64) - 1.0);
            }
            p.center[2] -= params.gravity_step * d_min * left;
            clamp_to_box(p, bed);
        }
        let pairs = pairs_within(&ps, 0.0, margin);
        for _ in 0..params.sweeps {
            project(&mut ps, &pairs, bed);
        }
    }
    let tol = params.tolerance * d_min;
    let mut done = 0;
    while done < params.max_final_sweeps {
        let pairs = pairs_within(&ps, 0.0, 0.05 * d_min);
        let mut worst = 0.0;
        for _ in 0..50 {
            worst = project(&mut ps, &pairs, bed);
            done += 1;
            if worst <= tol {
                break;
            }
        }
        if worst <= tol {
            // a sweep that met no overlap above `tol` may still have pushed: check all pairs
            if max_overlap(&ps) <= tol {
                break;
            }
        }
    }
    PackedBed { particles: ps, ..bed.clone() }
}
