//! Orchestration of the coupled ray tracing (fig. 7.5): creation of ray levels (5.6)–(5.7),
//! motion at reduced speed (5.8), (7.2), detection (7.1), absorption (7.4), reflection
//! (7.7)–(7.12), guards and the energy audit.
//!
//! Rays are independent within a step (the material points are fixed during it), so they are
//! advanced in parallel in fixed chunks; their absorbed energies are then scattered to the
//! points and added to the tallies sequentially in ray-id order. The result is bitwise
//! independent of the number of rayon threads, and, since ray placement is keyed by
//! `(seed, level, index)`, of how the rays came to be (restart, rank count).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::laser::{ordered_sum, PowerSchedule, Radial, ScanPath};

use super::error::{RayError, Result};
use super::kernels::{
    absorption_weights, anchor_point, axpy, cos_incidence, dist, dot, level_weights, reflect,
    smoothed_normal, spot_basis, spot_offset,
};
use super::params::{admissible_speed, default_discretization, unit_down, RayParams};
use super::state::{CompensatedSum, RayState, RayTotals};
use super::targets::{QueryScratch, RayTargets};

/// Rays per parallel work item (fixed, so the split never depends on the thread count).
const CHUNK: usize = 64;

/// The emitting laser: power in time (5.1)–(5.2), scan path of the focal midpoint, and the
/// radial profile that weighs the rays (5.5), (5.7).
#[derive(Debug, Clone, PartialEq)]
pub struct Beam {
    /// P(t).
    pub power: PowerSchedule,
    /// Focal midpoint (x1, x2)(t).
    pub path: ScanPath,
    /// I_rad(r).
    pub radial: Radial,
}

/// Everything a checkpoint needs to continue a ray-traced run exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RayCheckpoint {
    /// Next level to create.
    pub next_level: u64,
    /// Rays in flight.
    pub rays: RayState,
    /// Cumulative tallies.
    pub totals: RayTotals,
    /// Reduced ray speed [m/s] (fixed at the start of the run from `v̄_p`, (7.2)).
    pub speed_m_s: f64,
    /// Longest admissible move per sub-step, `C v̄_p^{1/3}` [m].
    pub max_move_m: f64,
}

/// Cumulative energy audit [J]: `emitted = absorbed + escaped + terminated + in_flight` up
/// to round-off; `residual_j` is the difference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RayAudit {
    pub emitted_j: f64,
    pub absorbed_j: f64,
    pub escaped_j: f64,
    pub terminated_j: f64,
    pub in_flight_j: f64,
    /// `emitted − absorbed − escaped − terminated − in_flight`.
    pub residual_j: f64,
}

/// What one call of [`RayTracer::step`] did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RayStepReport {
    /// The step `[t0, t1)` [s].
    pub t0: f64,
    pub t1: f64,
    /// Levels created in the step (levels of zero energy, laser off, create no rays).
    pub levels_created: u64,
    /// Levels skipped because their whole creation interval lay before `t0`.
    pub levels_skipped: u64,
    /// Rays created in the step.
    pub rays_created: u64,
    /// Energy of the rays created in the step [J].
    pub emitted_j: f64,
    /// Energy absorbed in the step, `Σ (1 − R_r) E_r` over the reflections [J].
    pub absorbed_j: f64,
    /// `Σ_p P_p (t1 − t0)` of the returned point powers [J] (= `absorbed_j` up to round-off).
    pub deposited_j: f64,
    /// Energy of rays that escaped in the step [J].
    pub escaped_j: f64,
    /// Energy of rays terminated by a guard in the step [J].
    pub terminated_j: f64,
    /// Reflections in the step.
    pub reflections: u64,
    /// Rays in flight after the step.
    pub rays_in_flight: usize,
    /// Rays this process advanced in the step (all of them on one process; its own on a rank
    /// of a distributed run).
    pub rays_advanced_here: usize,
    /// Cumulative audit after the step.
    pub audit: RayAudit,
}

/// How a ray's step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fate {
    InFlight,
    Escaped,
    Terminated,
}

/// One ray's values during a step.
#[derive(Debug, Clone, Copy)]
struct Ray {
    x: [f64; 3],
    d: [f64; 3],
    e: f64,
    e0: f64,
    refl: u32,
}

/// What one ray did in a step, in event order.
#[derive(Default)]
struct ChunkOut {
    /// (point index, energy) of every absorption, in ray and event order.
    events: Vec<(u32, f64)>,
    /// Absorbed energy `(1 − R) E` of every reflection, in ray and event order.
    absorbed: Vec<f64>,
    reflections: u64,
}

/// Per-step constants shared by all rays.
struct Ctx<'a> {
    t: &'a RayTargets,
    p: &'a RayParams,
    speed: f64,
    max_move: f64,
    lo: [f64; 3],
    hi: [f64; 3],
}

/// The ray tracer of one run: validated parameters, the beam, and the ray state.
#[derive(Debug, Clone)]
pub struct RayTracer {
    params: RayParams,
    beam: Beam,
    dir: [f64; 3],
    basis: ([f64; 3], [f64; 3]),
    dt_r: f64,
    n_rpl: u32,
    spot_radius: f64,
    speed: f64,
    max_move: f64,
    next_level: u64,
    rays: RayState,
    totals: RayTotals,
}

impl RayTracer {
    /// A tracer for `beam` on `targets` with thermal time step `dt_thermal` [s]: `Δt_r` and
    /// `n_rpl` from the parameters or (7.5)–(7.6), the reduced speed from the parameters or
    /// (7.2) with the mean point volume of `targets` ("prior to the first time step").
    pub fn new(params: &RayParams, beam: Beam, targets: &RayTargets, dt_thermal: f64) -> Result<RayTracer> {
        params.validate()?;
        let self_r_abs = params.r_abs_m;
        if targets.r_abs() != params.r_abs_m {
            return Err(RayError::RAbsMismatch { targets: targets.r_abs(), params: self_r_abs });
        }
        let dir = unit_down(&params.direction)?;
        // The (7.5)–(7.6) defaults only where the scene leaves a value out: an explicit n_rpl
        // must not be refused because (7.6) would overflow (a tiny r_abs, direct absorption).
        let (dt_r, n_rpl) = match (params.dt_r_s, params.rays_per_level) {
            (Some(dt_r), Some(n)) => (dt_r, n),
            (None, Some(n)) if dt_thermal > 0.0 && dt_thermal.is_finite() => {
                (params.ratio_dt_r * dt_thermal, n)
            }
            (dt_r, n) => {
                let disc = default_discretization(
                    dt_thermal,
                    params.ratio_dt_r,
                    beam.radial.radius(),
                    params.r_abs_m,
                    params.n_rpl_safety,
                    params.n_rpl_min,
                )?;
                (dt_r.unwrap_or(disc.dt_r_s), n.unwrap_or(disc.rays_per_level))
            }
        };
        let speed_max = admissible_speed(params.cfl, targets.mean_volume(), dt_thermal)?;
        let max_move = speed_max * dt_thermal;
        let speed = params.speed_m_s.unwrap_or(speed_max);
        let support = beam.radial.support();
        let spot_radius = if support.is_finite() { support } else { 2.0 * beam.radial.radius() };
        Ok(RayTracer {
            params: params.clone(),
            beam,
            dir,
            basis: spot_basis(&dir),
            dt_r,
            n_rpl,
            spot_radius,
            speed,
            max_move,
            next_level: 0,
            rays: RayState::default(),
            totals: RayTotals::default(),
        })
    }

    /// The beam it traces (power, path, profile).
    pub fn beam(&self) -> &Beam {
        &self.beam
    }

    /// A tracer that continues from `ckpt` (same parameters and beam as the checkpointed run).
    pub fn restore(
        params: &RayParams,
        beam: Beam,
        targets: &RayTargets,
        dt_thermal: f64,
        ckpt: RayCheckpoint,
    ) -> Result<RayTracer> {
        let mut t = RayTracer::new(params, beam, targets, dt_thermal)?;
        ckpt.rays.validate().map_err(RayError::State)?;
        if !(ckpt.speed_m_s > 0.0
            && ckpt.speed_m_s.is_finite()
            && ckpt.max_move_m > 0.0
            && ckpt.max_move_m.is_finite())
        {
            return Err(RayError::State("speed / max move must be finite and > 0".into()));
        }
        if let Some(&l) = ckpt.rays.level.last() {
            if l >= ckpt.next_level {
                return Err(RayError::State(format!("ray of level {l} but next level {}", ckpt.next_level)));
            }
        }
        t.next_level = ckpt.next_level;
        t.rays = ckpt.rays;
        t.totals = ckpt.totals;
        t.speed = ckpt.speed_m_s;
        t.max_move = ckpt.max_move_m;
        Ok(t)
    }

    /// The state to checkpoint.
    pub fn checkpoint(&self) -> RayCheckpoint {
        RayCheckpoint {
            next_level: self.next_level,
            rays: self.rays.clone(),
            totals: self.totals,
            speed_m_s: self.speed,
            max_move_m: self.max_move,
        }
    }

    /// Time step of ray creation `Δt_r` [s].
    pub fn dt_r(&self) -> f64 {
        self.dt_r
    }
    /// Rays per level `n_rpl`.
    pub fn rays_per_level(&self) -> u32 {
        self.n_rpl
    }
    /// Reduced ray speed `k_red |v_r|` [m/s].
    pub fn speed(&self) -> f64 {
        self.speed
    }
    /// Longest move of a ray per sub-step, `C v̄_p^{1/3}` [m] (7.2).
    pub fn max_move(&self) -> f64 {
        self.max_move
    }
    /// Unit laser axis.
    pub fn direction(&self) -> [f64; 3] {
        self.dir
    }
    /// Rays in flight.
    pub fn rays(&self) -> &RayState {
        &self.rays
    }
    /// Cumulative tallies.
    pub fn totals(&self) -> &RayTotals {
        &self.totals
    }
    /// The parameters.
    pub fn params(&self) -> &RayParams {
        &self.params
    }

    /// Cumulative energy audit now.
    pub fn audit(&self) -> RayAudit {
        let t = &self.totals;
        let in_flight_j = self.rays.total_energy();
        let mut r = CompensatedSum::default();
        for (s, sign) in [(t.emitted, 1.0), (t.absorbed, -1.0), (t.escaped, -1.0), (t.terminated, -1.0)] {
            r.add(sign * s.sum);
            r.add(sign * s.comp);
        }
        r.add(-in_flight_j);
        RayAudit {
            emitted_j: t.emitted.value(),
            absorbed_j: t.absorbed.value(),
            escaped_j: t.escaped.value(),
            terminated_j: t.terminated.value(),
            in_flight_j,
            residual_j: r.value(),
        }
    }

    /// Energy and spot center of level `k`: `E = ∫P dt` over `[t_k, t_k + Δt_r)` (exact, so
    /// pulses shorter than `Δt_r` keep their energy), the spot at the energy-weighted mean of the
    /// midpoints of the lit pieces of that interval.
    fn level_energy(&self, k: u64) -> (f64, [f64; 2]) {
        let ta = self.params.start_s + k as f64 * self.dt_r;
        let tb = ta + self.dt_r;
        let mut e = 0.0;
        let mut xy = [0.0; 2];
        for l in self.beam.path.lit_intervals(ta, tb) {
            let el = self.beam.power.energy(l.t0, l.t1);
            if el > 0.0 {
                e += el;
                xy[0] += el * l.spot_xy[0];
                xy[1] += el * l.spot_xy[1];
            }
        }
        if e > 0.0 {
            xy = [xy[0] / e, xy[1] / e];
        }
        (e, xy)
    }

    /// Creates the rays of level `k` (5.6)–(5.7) on the emission plane and returns their
    /// energy sum.
    fn create_level(&mut self, k: u64, targets: &RayTargets, weights: &mut Vec<f64>) -> f64 {
        let (e_level, xy) = self.level_energy(k);
        if !(e_level > 0.0) {
            return 0.0;
        }
        let (e1, e2) = self.basis;
        let d = self.dir;
        let c = [xy[0], xy[1], targets.top_z()];
        let offsets: Vec<[f64; 2]> =
            (0..self.n_rpl).map(|i| spot_offset(self.params.seed, k, i, self.spot_radius)).collect();
        let i_rad: Vec<f64> = offsets.iter().map(|o| self.beam.radial.eval(o[0].hypot(o[1]))).collect();
        level_weights(&i_rad, weights);
        let z_emit = targets.emission_z();
        let mut sum = CompensatedSum::default();
        for (i, o) in offsets.iter().enumerate() {
            let e = e_level * weights[i];
            if !(e > 0.0) {
                continue;
            }
            let p = [
                c[0] + o[0] * e1[0] + o[1] * e2[0],
                c[1] + o[0] * e1[1] + o[1] * e2[1],
                c[2] + o[0] * e1[2] + o[1] * e2[2],
            ];
            let s = (z_emit - p[2]) / d[2];
            let mut x = axpy(&p, s, &d);
            x[2] = z_emit;
            self.rays.push(x, d, e, k, i as u32);
            sum.add(e);
            self.totals.rays_created += 1;
        }
        self.totals.emitted.add(sum.sum);
        self.totals.emitted.add(sum.comp);
        sum.value()
    }

    /// One thermal step `[t0, t1)` (fig. 7.5): creates the levels with `t_k ∈ [t0, t1)`, moves
    /// every ray by `speed · (t1 − max(t0, t_birth))` (5.8) in sub-steps of at most `C v̄^{1/3}`
    /// (7.2), detects, absorbs and reflects, applies the guards, and **overwrites** `out_power`
    /// with the absorbed power per material point `P_p` [W] of the step (7.1), (7.4):
    /// `P_p = Σ (1 − R_r) E_r w_p^abs / (t1 − t0)`. One process holding every point.
    pub fn step(
        &mut self,
        t0: f64,
        t1: f64,
        targets: &RayTargets,
        out_power: &mut [f64],
    ) -> Result<RayStepReport> {
        if out_power.len() != targets.len() {
            return Err(RayError::LengthMismatch {
                what: "out_power",
                expected: targets.len(),
                got: out_power.len(),
            });
        }
        let (deposits, report) = self.step_local(t0, t1, targets)?;
        out_power.iter_mut().for_each(|p| *p = 0.0);
        for (i, p) in deposits {
            out_power[i as usize] += p;
        }
        Ok(report)
    }

    /// [`Self::step`] without the scatter: one process owns every ray, nothing is exchanged or
    /// serialized, and the absorbed powers `(index in targets, P [W])` come in ray and event
    /// order (the order of [`Self::step_owned`]).
    pub fn step_local(
        &mut self,
        t0: f64,
        t1: f64,
        targets: &RayTargets,
    ) -> Result<(Vec<(u64, f64)>, RayStepReport)> {
        self.step_core(t0, t1, targets, &|_| true, None)
    }

    /// One thermal step over distributed points (fig. 7.5, issue #6): every rank creates the
    /// new levels (they are keyed by `(seed, level, index)`, so all ranks create the same
    /// rays), advances the rays it owns (`owns(position)` at the start of the step: true on
    /// exactly one rank) over its `targets` — its points plus a ghost layer at least
    /// `r_abs + 2 r_det + 2 ray moves` wide — and `gather` (an all-gather of byte blobs, in rank
    /// order) makes every rank learn every ray's step. The outcomes are then applied in ray
    /// order, as on one rank: the ray state and the tallies are bitwise those of a one-rank run
    /// on every rank. Returns the absorbed powers `(point gid, P [W])` in ray and event order
    /// (add them up in that order for the one-rank sums) and the report.
    pub fn step_owned(
        &mut self,
        t0: f64,
        t1: f64,
        targets: &RayTargets,
        owns: &dyn Fn(&[f64; 3]) -> bool,
        gather: &mut dyn FnMut(Vec<u8>) -> Vec<Vec<u8>>,
    ) -> Result<(Vec<(u64, f64)>, RayStepReport)> {
        self.step_core(t0, t1, targets, owns, Some(gather))
    }

    /// [`Self::step_owned`] with `gather = None` for one process: the outcomes are applied
    /// as computed (no serialization) and the deposits are keyed by the index of the point in
    /// `targets` instead of its gid. Both paths apply the same outcomes in the same order.
    fn step_core(
        &mut self,
        t0: f64,
        t1: f64,
        targets: &RayTargets,
        owns: &dyn Fn(&[f64; 3]) -> bool,
        gather: Option<&mut dyn FnMut(Vec<u8>) -> Vec<Vec<u8>>>,
    ) -> Result<(Vec<(u64, f64)>, RayStepReport)> {
        let by_gid = gather.is_some();
        if !(t0.is_finite() && t1.is_finite() && t1 > t0) {
            return Err(RayError::BadInterval { t0, t1 });
        }
        let self_r_abs = self.params.r_abs_m;
        if targets.r_abs() != self_r_abs {
            return Err(RayError::RAbsMismatch { targets: targets.r_abs(), params: self_r_abs });
        }
        let dt = t1 - t0;
        let n_sub_max = (self.speed * dt / self.max_move * (1.0 - 1e-12)).ceil().max(1.0);
        if n_sub_max > self.params.max_substeps as f64 {
            return Err(RayError::TooMuchWork {
                what: "sub-steps per ray",
                needed: n_sub_max,
                bound: self.params.max_substeps as f64,
            });
        }
        // Levels whose creation time lies in [t0, t1); those wholly before t0 are skipped.
        let (start, dt_r) = (self.params.start_s, self.dt_r);
        let t_of = |k: u64| start + k as f64 * dt_r;
        let mut skipped = 0u64;
        while t_of(self.next_level) + self.dt_r <= t0 {
            self.next_level += 1;
            skipped += 1;
            if skipped > 1 << 40 {
                return Err(RayError::TooMuchWork {
                    what: "skipped levels",
                    needed: skipped as f64,
                    bound: 1e12,
                });
            }
        }
        let mut k_end = self.next_level;
        while t_of(k_end) < t1 {
            k_end += 1;
            let rays = (k_end - self.next_level) as f64 * self.n_rpl as f64;
            if rays > self.params.max_new_rays_per_step as f64 {
                return Err(RayError::TooMuchWork {
                    what: "new rays",
                    needed: rays,
                    bound: self.params.max_new_rays_per_step as f64,
                });
            }
        }
        let n_old = self.rays.len();
        let mut birth: Vec<f64> = Vec::new();
        let mut emitted = CompensatedSum::default();
        let mut weights = Vec::new();
        let created0 = self.totals.rays_created;
        for k in self.next_level..k_end {
            let before = self.rays.len();
            emitted.add(self.create_level(k, targets, &mut weights));
            birth.extend(std::iter::repeat_n(t_of(k).max(t0), self.rays.len() - before));
        }
        let levels_created = k_end - self.next_level;
        self.next_level = k_end;

        // Advance the owned rays in fixed chunks.
        let margin = self.params.domain_margin_m.unwrap_or(2.0 * targets.r_abs().max(targets.r_det_max()));
        let (blo, bhi) = targets.bounding_box();
        let ctx = Ctx {
            t: targets,
            p: &self.params,
            speed: self.speed,
            max_move: self.max_move,
            lo: [blo[0] - margin, blo[1] - margin, blo[2] - margin],
            hi: [bhi[0] + margin, bhi[1] + margin, bhi[2].max(targets.emission_z()) + margin],
        };
        let n = self.rays.len();
        let rays = &self.rays;
        let mine: Vec<usize> = (0..n).filter(|&i| owns(&rays.position[i])).collect();
        let results: Vec<RayResult> = mine
            .par_chunks(CHUNK)
            .flat_map_iter(|chunk| {
                let mut s = Scratch::default();
                chunk
                    .iter()
                    .map(|&i| {
                        let mut out = ChunkOut::default();
                        let tau = if i < n_old { dt } else { t1 - birth[i - n_old] };
                        let mut ray = Ray {
                            x: rays.position[i],
                            d: rays.direction[i],
                            e: rays.energy[i],
                            e0: rays.initial_energy[i],
                            refl: rays.reflections[i],
                        };
                        let fate = advance(&mut ray, tau, &ctx, &mut s, &mut out);
                        RayResult {
                            slot: i as u64,
                            x: ray.x,
                            d: ray.d,
                            e: ray.e,
                            refl: ray.refl,
                            fate: fate as u8,
                            events: out
                                .events
                                .iter()
                                .map(|&(p, e)| {
                                    (if by_gid { targets.gids()[p as usize] } else { p as u64 }, e)
                                })
                                .collect(),
                            absorbed: out.absorbed,
                            reflections: out.reflections,
                        }
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        let all = match gather {
            None => results,
            Some(gather) => {
                let blob =
                    bincode::serialize(&results).map_err(|e| RayError::State(format!("ray results: {e}")))?;
                let mut all: Vec<RayResult> = Vec::with_capacity(n);
                for b in gather(blob) {
                    let v: Vec<RayResult> =
                        bincode::deserialize(&b).map_err(|e| RayError::State(format!("ray results: {e}")))?;
                    all.extend(v);
                }
                all.sort_unstable_by_key(|r| r.slot);
                all
            }
        };
        if all.len() != n || all.iter().enumerate().any(|(i, r)| r.slot != i as u64) {
            return Err(RayError::State(format!(
                "{} ray results for {n} rays in flight: every ray must be owned by exactly one rank",
                all.len()
            )));
        }

        // Combine in ray order.
        let inv_dt = 1.0 / dt;
        let mut deposits = Vec::new();
        let mut absorbed = CompensatedSum::default();
        let mut escaped = CompensatedSum::default();
        let mut terminated = CompensatedSum::default();
        let mut keep = Vec::with_capacity(n);
        let mut reflections = 0u64;
        for (i, r) in all.iter().enumerate() {
            for &(g, e) in &r.events {
                deposits.push((g, e * inv_dt));
            }
            for &a in &r.absorbed {
                absorbed.add(a);
            }
            reflections += r.reflections;
            self.rays.position[i] = r.x;
            self.rays.direction[i] = r.d;
            self.rays.reflections[i] = r.refl;
            match r.fate {
                f if f == Fate::InFlight as u8 => {
                    self.rays.energy[i] = r.e;
                    keep.push(true);
                }
                f if f == Fate::Escaped as u8 => {
                    escaped.add(r.e);
                    self.totals.rays_escaped += 1;
                    keep.push(false);
                }
                _ => {
                    terminated.add(r.e);
                    self.totals.rays_terminated += 1;
                    keep.push(false);
                }
            }
        }
        self.rays.retain(&keep);
        for (tot, step) in [
            (&mut self.totals.absorbed, absorbed),
            (&mut self.totals.escaped, escaped),
            (&mut self.totals.terminated, terminated),
        ] {
            tot.add(step.sum);
            tot.add(step.comp);
        }
        self.totals.reflections += reflections;
        let powers: Vec<f64> = deposits.iter().map(|d| d.1).collect();
        let deposited_j = ordered_sum(&powers) * dt;
        let report = RayStepReport {
            t0,
            t1,
            levels_created,
            levels_skipped: skipped,
            rays_created: self.totals.rays_created - created0,
            emitted_j: emitted.value(),
            absorbed_j: absorbed.value(),
            deposited_j,
            escaped_j: escaped.value(),
            terminated_j: terminated.value(),
            reflections,
            rays_in_flight: self.rays.len(),
            rays_advanced_here: mine.len(),
            audit: self.audit(),
        };
        Ok((deposits, report))
    }
}

/// One ray's step as computed by its owner and sent to every rank.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RayResult {
    /// Index of the ray in the (replicated) state.
    slot: u64,
    x: [f64; 3],
    d: [f64; 3],
    e: f64,
    refl: u32,
    fate: u8,
    /// (point gid, energy) of every absorption, in event order.
    events: Vec<(u64, f64)>,
    absorbed: Vec<f64>,
    reflections: u64,
}

/// Reusable buffers of one worker.
#[derive(Default)]
struct Scratch {
    q: QueryScratch,
    abs: Vec<usize>,
    dist: Vec<f64>,
    normals: Vec<[f64; 3]>,
    w: Vec<f64>,
}

/// True when `x` is outside the box `[lo, hi]` on an axis along which `d` does not lead back
/// in: a straight ray can then never re-enter, it has escaped.
#[inline]
fn escaped(x: &[f64; 3], d: &[f64; 3], lo: &[f64; 3], hi: &[f64; 3]) -> bool {
    (0..3).any(|k| (x[k] < lo[k] && d[k] <= 0.0) || (x[k] > hi[k] && d[k] >= 0.0))
}

/// Moves one ray for the time `tau` (5.8) in `⌈speed·τ / (C v̄^{1/3})⌉` equal sub-steps; at
/// each sub-step: escape test, detection (7.1), smoothed normal (7.8)–(7.9), the sign test of
/// fig. 7.4(b), and for an incident ray the guard on the reflection count, the anchor point
/// (7.7), the reflectivity (7.12), the absorption (7.4) and the reflection (7.10)–(7.11), then
/// the residual-energy guard.
fn advance(ray: &mut Ray, tau: f64, c: &Ctx, s: &mut Scratch, out: &mut ChunkOut) -> Fate {
    if !(tau > 0.0) {
        return Fate::InFlight;
    }
    let len = c.speed * tau;
    let n_sub = (len / c.max_move * (1.0 - 1e-12)).ceil().max(1.0) as u64;
    let h = len / n_sub as f64;
    let t = c.t;
    for _ in 0..n_sub {
        let x_prev = ray.x;
        ray.x = axpy(&ray.x, h, &ray.d);
        if escaped(&ray.x, &ray.d, &c.lo, &c.hi) {
            return Fate::Escaped;
        }
        let Some(p) = t.detect(&ray.x, &mut s.q) else { continue };
        t.within_abs(&ray.x, &mut s.q, &mut s.abs);
        s.dist.clear();
        s.normals.clear();
        for &q in &s.abs {
            s.dist.push(dist(&ray.x, &t.positions()[q]));
            s.normals.push(t.normals()[q]);
        }
        // Without surface information within r_abs, treat the surface as facing the ray.
        let n_refl =
            smoothed_normal(&s.normals, &s.dist, t.r_abs()).unwrap_or([-ray.d[0], -ray.d[1], -ray.d[2]]);
        if !(dot(&ray.d, &n_refl) < 0.0) {
            continue; // already reflected, leaving the detection sphere (fig. 7.4(b))
        }
        if ray.refl >= c.p.max_reflections {
            return Fate::Terminated;
        }
        let xc =
            anchor_point(&x_prev, &ray.x, &ray.d, &t.positions()[p], t.r_det()[p], c.p.anchor_iterations);
        let r = c.p.reflectivity.eval(cos_incidence(&ray.d, &n_refl));
        let e_new = r * ray.e;
        let a = ray.e - e_new;
        if a > 0.0 {
            absorption_weights(&s.dist, t.r_abs(), c.p.beta_abs, &mut s.w);
            if s.w.is_empty() {
                out.events.push((p as u32, a));
            } else {
                for (&q, &w) in s.abs.iter().zip(&s.w) {
                    out.events.push((q as u32, a * w));
                }
            }
            out.absorbed.push(a);
        }
        let (x_new, d_new) = reflect(&ray.x, &ray.d, &xc, &n_refl);
        ray.x = x_new;
        ray.d = d_new;
        ray.e = e_new;
        ray.refl += 1;
        out.reflections += 1;
        if !(ray.e > c.p.min_energy_fraction * ray.e0) {
            return Fate::Terminated;
        }
        if escaped(&ray.x, &ray.d, &c.lo, &c.hi) {
            return Fate::Escaped;
        }
    }
    Fate::InFlight
}
