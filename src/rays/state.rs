//! Ray state as a structure of arrays, ids `(level, index)`, and compensated running sums of
//! the energy audit. Everything here is serde, for checkpoints and (later) migration of rays
//! between ranks.

use serde::{Deserialize, Serialize};

/// All rays in flight, structure of arrays, always sorted by id `(level, index)` (new levels
/// are appended, finished rays removed in place).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RayState {
    /// Position `x_r` [m].
    pub position: Vec<[f64; 3]>,
    /// Unit direction `n_r`.
    pub direction: Vec<[f64; 3]>,
    /// Current energy `E_r` [J] (5.6), reduced by `R_r` at each reflection.
    pub energy: Vec<f64>,
    /// Energy at creation [J] (for the residual-energy guard).
    pub initial_energy: Vec<f64>,
    /// Number of reflections so far.
    pub reflections: Vec<u32>,
    /// Level `k` of the ray (created at `start_s + k Δt_r`).
    pub level: Vec<u64>,
    /// Index of the ray within its level, `0..n_rpl`.
    pub index: Vec<u32>,
}

impl RayState {
    /// Number of rays.
    pub fn len(&self) -> usize {
        self.energy.len()
    }
    /// True when no ray is in flight.
    pub fn is_empty(&self) -> bool {
        self.energy.is_empty()
    }
    /// `(level, index)` of ray `i`.
    pub fn id(&self, i: usize) -> (u64, u32) {
        (self.level[i], self.index[i])
    }
    pub(crate) fn push(&mut self, x: [f64; 3], d: [f64; 3], e: f64, level: u64, index: u32) {
        self.position.push(x);
        self.direction.push(d);
        self.energy.push(e);
        self.initial_energy.push(e);
        self.reflections.push(0);
        self.level.push(level);
        self.index.push(index);
    }
    /// Keeps the rays with `keep[i]`, in order.
    pub(crate) fn retain(&mut self, keep: &[bool]) {
        fn go<T: Copy>(v: &mut Vec<T>, keep: &[bool]) {
            let mut j = 0;
            for i in 0..v.len() {
                if keep[i] {
                    v[j] = v[i];
                    j += 1;
                }
            }
            v.truncate(j);
        }
        go(&mut self.position, keep);
        go(&mut self.direction, keep);
        go(&mut self.energy, keep);
        go(&mut self.initial_energy, keep);
        go(&mut self.reflections, keep);
        go(&mut self.level, keep);
        go(&mut self.index, keep);
    }
    /// Checks that all arrays have one length, the ids ascend strictly, and the values are
    /// finite (energies ≥ 0, directions of unit length).
    pub fn validate(&self) -> Result<(), String> {
        let n = self.len();
        let lens = [
            self.position.len(),
            self.direction.len(),
            self.initial_energy.len(),
            self.reflections.len(),
            self.level.len(),
            self.index.len(),
        ];
        if lens.iter().any(|&l| l != n) {
            return Err(format!("array lengths differ: {n} energies, others {lens:?}"));
        }
        for i in 0..n {
            if i > 0 && self.id(i - 1) >= self.id(i) {
                return Err(format!("ids not ascending at ray {i}"));
            }
            let d = self.direction[i];
            let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            if !(self.energy[i] >= 0.0 && self.energy[i].is_finite())
                || self.position[i].iter().any(|c| !c.is_finite())
                || !((l - 1.0).abs() < 1e-9)
            {
                return Err(format!("ray {:?} has a non-finite or invalid value", self.id(i)));
            }
        }
        Ok(())
    }
    /// Σ E_r over the rays in id order, compensated.
    pub fn total_energy(&self) -> f64 {
        let mut s = CompensatedSum::default();
        for &e in &self.energy {
            s.add(e);
        }
        s.value()
    }
}

/// Neumaier-compensated running sum (sum, compensation); the exact sum is ≈ `sum + comp`.
/// Added to in a fixed order, so it is deterministic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CompensatedSum {
    pub sum: f64,
    pub comp: f64,
}

impl CompensatedSum {
    /// Adds `x`.
    #[inline]
    pub fn add(&mut self, x: f64) {
        let t = self.sum + x;
        if self.sum.abs() >= x.abs() {
            self.comp += (self.sum - t) + x;
        } else {
            self.comp += (x - t) + self.sum;
        }
        self.sum = t;
    }
    /// The compensated value.
    #[inline]
    pub fn value(&self) -> f64 {
        self.sum + self.comp
    }
}

/// Cumulative energy tallies of a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RayTotals {
    /// Σ of the energies of all created rays (5.6).
    pub emitted: CompensatedSum,
    /// Σ of `(1 − R_r) E_r` over all reflections (7.1), (7.12).
    pub absorbed: CompensatedSum,
    /// Energy of the rays that left the domain box.
    pub escaped: CompensatedSum,
    /// Energy of the rays stopped by a guard (reflection count, residual energy).
    pub terminated: CompensatedSum,
    /// Rays created so far.
    pub rays_created: u64,
    /// Reflections so far.
    pub reflections: u64,
    /// Rays terminated by a guard so far.
    pub rays_terminated: u64,
    /// Rays escaped so far.
    pub rays_escaped: u64,
}
