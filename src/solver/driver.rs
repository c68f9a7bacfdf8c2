//! The thermal run: one orchestrator per time step, as in fig. 6.3 (without mechanics):
//! sources → nodal rates → update (explicit substeps or implicit Newton) → energy audit →
//! quantities of interest.

use std::sync::Arc;

use crate::diagnostics::qoi::{
    extremes, gap_indicator, PointPartial, PointPartialInputs, PoolPartial, QoiPartial, ThermalQoi,
};
use crate::diagnostics::stages::Stages;
use crate::parallel::{Decomposition, MaxSlot, MinSlot, Packed, SumSlot};
use crate::petsc::Petsc;
use crate::physics::thermal::{fried_rheinboldt_dt, gershgorin_lambda_max, ConductionRows};
use crate::scene::{Integrator, OverLimit, Scene, Scheme};
use crate::setup::Problem;
use crate::solver::newton::LinearWorkspace;
use crate::solver::thermal::{StepOutcome, SystemError, ThermalSystem};

/// Why a run stopped.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The explicit step exceeds the stability bound and the scene says refuse.
    #[error("time.dt_s: {dt:e} s exceeds the explicit stability bound {bound:e} s ({why}; (6.10) gives {fr:e} s); set time.over_limit = \"substep\" or a smaller dt")]
    Unstable {
        /// Requested step.
        dt: f64,
        /// The bound the explicit step must keep ([`StabilityInfo::step_dt`]).
        bound: f64,
        /// Where the bound comes from.
        why: &'static str,
        /// (6.10) with C = 1.
        fr: f64,
    },
    /// The stable step is so short that substepping would not finish (nearly coincident nodes).
    #[error("time.dt_s: {dt:e} s would need {substeps:e} explicit substeps (stability bound {bound:e} s, {why}; at most time.max_substeps = {max} allowed): the cloud has nearly coincident nodes or a tiny support — coarsen or merge nodes, or use time.scheme = \"implicit\"")]
    TooManySubsteps {
        /// The limit (`time.max_substeps`).
        max: u64,
        /// Requested step.
        dt: f64,
        /// The bound the explicit step must keep.
        bound: f64,
        /// Where the bound comes from.
        why: &'static str,
        /// Substeps it would take.
        substeps: f64,
    },
    /// Newton failed even after halving the step repeatedly.
    #[error("implicit step at t = {t:e} s failed after {halvings} halvings of dt: {reason}")]
    Diverged {
        /// Time of the failing step.
        t: f64,
        /// Halvings tried.
        halvings: u32,
        /// Last reason.
        reason: String,
    },
    /// A PETSc call or a halo exchange failed.
    #[error("{0}")]
    System(#[from] SystemError),
    /// The heat source could not be evaluated.
    #[error("laser: {0}")]
    Source(String),
    /// Moving the cloud failed: the point update, the support search and LME on the moved
    /// cloud, its partition, or the gather of the increments.
    #[error("moving cloud: {0}")]
    Motion(String),
    /// A NaN or Inf appeared.
    #[error("temperature became {value} at node {node} at t = {t:e} s")]
    NotFinite {
        /// Node.
        node: usize,
        /// Value.
        value: f64,
        /// Time.
        t: f64,
    },
}

/// A packed minimum or maximum of the pool's extents.
#[derive(Debug, Clone, Copy)]
enum PackedSlot {
    Min(MinSlot),
    Max(MaxSlot),
}

/// Energy totals of a run [J].
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EnergyTotals {
    /// Σ input.
    pub input: f64,
    /// Σ boundary loss.
    pub boundary_loss: f64,
    /// Stored enthalpy at the start.
    pub stored_start: f64,
    /// Stored enthalpy now.
    pub stored: f64,
    /// BDF2: Σ of the steps' [`crate::solver::thermal::StepEnergy::scheme_memory`], the
    /// energy the two-step formula holds back against ∫(P − L) dt (0 for backward Euler).
    #[serde(default)]
    pub scheme_memory: f64,
}

impl EnergyTotals {
    /// |ΔH − input + loss| / max(|input|, |ΔH|, |loss|), the miss against the energy turnover;
    /// when the turnover is below 1e-12 of the stored enthalpy H (nothing flowed: zero power,
    /// no loss), against H instead. ΔH is a difference of two sums of size H, so its round-off
    /// is ~1e-14 H on these clouds and a smaller turnover cannot be resolved: without the
    /// switch a zero-input run reported round-off over round-off, ~1.
    pub fn relative_error(&self) -> f64 {
        let dh = self.stored - self.stored_start;
        let turnover = self.input.abs().max(dh.abs()).max(self.boundary_loss.abs());
        let level = self.stored_start.abs().max(self.stored.abs());
        let scale = if turnover >= 1e-12 * level { turnover } else { level };
        (dh - self.input + self.boundary_loss - self.scheme_memory).abs() / scale.max(f64::MIN_POSITIVE)
    }
}

/// Work counters of a run (checkpointed with the state).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Counters {
    /// Newton updates in all.
    pub newton_iterations: u64,
    /// Krylov iterations in all.
    pub ksp_iterations: u64,
    /// Automatic dt halvings after Newton failures (logged).
    pub dt_halvings: u64,
    /// Line-search halvings of Newton updates.
    pub line_search_backtracks: u64,
    /// Limited conduction, implicit: Newton solves repeated with α tightened to the limiter
    /// at the solution (`solver.newton.limiter_tolerance_K`).
    #[serde(default)]
    pub limiter_passes: u64,
    /// Steps taken with a bound excess above that tolerance (`solver.newton.limiter_passes`
    /// ran out; each logged).
    #[serde(default)]
    pub limiter_unmet_steps: u64,
}

/// Linear-algebra work of the implicit steps of one process.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinearWork {
    /// Tangents assembled into the PETSc matrix.
    pub tangent_assemblies: u64,
    /// Preconditioners built.
    pub pc_setups: u64,
}

/// What a run evolves and owns. Everything else — supports, N, ∇N, influence domains,
/// lumped masses and capacities, the stable step, laser depths, ray targets, the tangent
/// pattern and the partition — is derived from the scene and the cloud and rebuilt, never
/// stored: a checkpoint is this state (with the rays in flight and the emitted energy of the
/// sources), read back by global id on any rank count.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunState {
    /// Simulated time [s].
    pub time: f64,
    /// Steps done.
    pub step: u64,
    /// Nodal temperatures of the local nodes (owned, then ghosts) [K].
    pub theta: Vec<f64>,
    /// Energy totals.
    pub energy: EnergyTotals,
    /// QoI trackers.
    pub qoi: ThermalQoi,
    /// Work counters.
    pub counters: Counters,
    /// The step before, for a two-step integrator (`time.integrator = "bdf2"`).
    #[serde(default)]
    pub history: StepHistory,
}

/// The previous step of a two-step integrator: θ^{n−1} of the local nodes and Δt_{n−1}
/// (0 before the first step, which is then backward Euler).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepHistory {
    /// θ^{n−1} of the local nodes (owned, then ghosts) [K]; empty while `dt_s` = 0.
    pub theta: Vec<f64>,
    /// Δt_{n−1} [s], 0 = no previous step.
    pub dt_s: f64,
}

/// The coldest or hottest node of a run, as it is now (issue #14's diagnostics).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ExtremeNode {
    /// Global node id.
    pub gid: u64,
    /// Position [m].
    pub position: [f64; 3],
    /// Name of its body.
    pub body: String,
    /// Points whose support holds it.
    pub supports: u64,
    /// Σ_{J≠I} |K_IJ| / K_II of its conduction row (1 for an M-matrix row).
    pub row_ratio: f64,
    /// Lumped mass m_I over the mean of its body's nodes.
    pub mass_relative: f64,
    /// Its temperature now [K].
    pub temperature_now: f64,
}

/// Stability data of the explicit scheme.
#[derive(Debug, Clone, Copy)]
pub struct StabilityInfo {
    /// Gershgorin bound 2/λ_max(C⁻¹K) on the assembled rows of C⁻¹K
    /// ([`ConductionRows::gershgorin_lambda_max`]).
    pub gershgorin_dt: f64,
    /// The looser bound of sessions before 8: Gershgorin with the sum of |per-point terms|
    /// ([`gershgorin_lambda_max`]), reported beside it.
    pub point_terms_dt: f64,
    /// `time.stable_step = "power"`: [`crate::scene::POWER_STEP_MARGIN`] × 2/λ from
    /// [`crate::scene::POWER_ITERATIONS`] power iterations on C⁻¹(K + D) ([`power_step`]).
    pub power_dt: Option<f64>,
    /// The bound explicit steps keep: the Gershgorin bound (or the power step above it), or half of it with the
    /// flux-corrected conduction (whose local bounds hold for Δt ≤ C_I/(2 L_II), see
    /// [`crate::physics::limiter`]).
    pub step_dt: f64,
    /// Where `step_dt` comes from.
    pub step_dt_reason: &'static str,
    /// (6.10) with C = 1.
    pub fried_rheinboldt_dt: f64,
    /// Substeps per step.
    pub substeps: u64,
}

/// The explicit step of `time.stable_step = "power"`: [`crate::scene::POWER_STEP_MARGIN`] ×
/// 2/λ, λ the Rayleigh quotient after [`crate::scene::POWER_ITERATIONS`] power iterations on
/// C⁻¹(K + D) over the whole cloud `global` (K (6.3) at `k_max`, C = m_I `c_min`, D the
/// Robin and radiation diagonals at `theta_top`): a value from below λ_max, so the margin.
/// Every rank computes it on the replicated problem in the same order, so the step does not
/// depend on the rank count. `+∞` for a cloud without conduction.
pub fn power_step(global: &Problem, k_max: f64, c_min: f64, theta_top: f64) -> f64 {
    let n = global.cloud.n_nodes();
    let (mut mass, mut scratch) = (vec![0.0; n], Vec::new());
    crate::physics::thermal::lump(
        &global.shape,
        &global.influence,
        &global.cloud.point_mass,
        &mut scratch,
        &mut mass,
    );
    let (cap, diag) = (lowest_capacity(&mass, c_min), boundary_diagonal(global, n, theta_top));
    let rows = ConductionRows::assemble(
        &global.shape,
        &global.influence,
        &global.cloud.point_volume,
        k_max,
        &global.cloud.node_gid,
        n,
    );
    let lam = rows.power_lambda_max(&cap, &diag, crate::scene::POWER_ITERATIONS);
    if lam > 0.0 {
        crate::scene::POWER_STEP_MARGIN * 2.0 / lam
    } else {
        f64::INFINITY
    }
}

/// The smallest lumped capacities m_I c_min the nodes can have, +∞ for a node without mass
/// (the C of the explicit stability bounds).
fn lowest_capacity(mass: &[f64], c_min: f64) -> Vec<f64> {
    mass.iter().map(|&m| if m > 0.0 { m * c_min } else { f64::INFINITY }).collect()
}

/// The diagonal D of the stability bounds over `n` nodes: the Robin α dA_I (6.51) and the
/// radiation tangent 4 σ ε dA_I θ³ at `theta_top` (the top of the probed range, like k_max).
fn boundary_diagonal(problem: &Problem, n: usize, theta_top: f64) -> Vec<f64> {
    let mut diag = vec![0.0; n];
    for &(i, a) in &problem.boundary.robin {
        diag[i as usize] += a;
    }
    for &(i, a) in &problem.boundary.radiation {
        diag[i as usize] += 4.0 * a * theta_top.powi(3);
    }
    diag
}

/// A thermal run over a problem: on one rank the whole problem, on a rank of a distributed
/// run its local part (see [`crate::parallel`]).
pub struct ThermalRun<'p> {
    scene: Scene,
    /// The whole problem (sources and rays are evaluated on it).
    global: Arc<Problem>,
    /// This rank's part (the whole problem on one rank).
    problem: Arc<Problem>,
    dist: Decomposition,
    system: ThermalSystem,
    /// Matrix, vectors and KSP of the implicit steps, kept across Newton iterations and steps.
    linear: Option<LinearWorkspace<'p>>,
    /// What the run evolves: time, step, θ, energy totals, QoI trackers, work counters.
    pub state: RunState,
    /// Explicit stability.
    pub stability: StabilityInfo,
    /// ‖F‖∞ of each Newton iterate of the last converged implicit (sub)step.
    pub last_newton_history: Vec<f64>,
    /// Implicit work of this process (not of a run before a restart, whose tangent is built
    /// again): tangents assembled and preconditioners built.
    pub linear_work: LinearWork,
    nodes_below_initial: u64,
    body_mean_mass: Vec<f64>,
    /// Per `[[diagnostics.probe]]`: (node gid, N_I(x)) of its interpolation, `None` outside
    /// the cloud ([`crate::discretization::probe_weights`]).
    probes: Vec<Option<Vec<(u64, f64)>>>,
    power: Vec<f64>,
    global_power: Vec<f64>,
    /// Surface-flux powers of every node of the whole problem, and of the owned nodes.
    global_nodal_power: Vec<f64>,
    nodal_power: Vec<(u32, f64)>,
    total_volume: f64,
    /// Time from which the laser emits nothing (off_after_s or the end of the last track).
    laser_off_s: f64,
    scratch: Vec<f64>,
    source: crate::solver::sources::Sources,
    point_z: Vec<f64>,
    /// (Δt, this rank's boundary power) of the explicit substeps of the step being taken,
    /// summed over the ranks after it ([`Self::track`]).
    pending_loss: Vec<(f64, f64)>,
    /// Whether the stored energy and the melt pool are those of the current θ.
    observed: bool,
}

impl<'p> ThermalRun<'p> {
    /// Set up a one-rank run (no MPI calls unless the scene is implicit).
    pub fn new(scene: &Scene, problem: Arc<Problem>) -> Result<Self, RunError> {
        let dist = Decomposition::serial(&problem);
        Self::distributed(scene, problem.clone(), problem, dist)
    }

    /// Set up one rank's part of a run: `global` is the whole problem, `local` and `dist` come
    /// from [`crate::parallel::decompose`]. Collective over the decomposition's ranks.
    pub fn distributed(
        scene: &Scene,
        global: Arc<Problem>,
        problem: Arc<Problem>,
        dist: Decomposition,
    ) -> Result<Self, RunError> {
        let no = dist.n_owned_nodes();
        let surface_flux =
            scene.laser.as_ref().is_some_and(|l| l.source == crate::scene::SourceModel::SurfaceFlux);
        let mut system = ThermalSystem::new(
            problem.clone(),
            no,
            (scene.laser.is_some() && !surface_flux) || scene.heating.is_some(),
            surface_flux,
            scene.physics.conduction_form(scene.time.scheme) == crate::scene::ConductionForm::Limited,
        );
        if scene.time.scheme == Scheme::Explicit {
            system.gather_conduction_ahead();
        }
        let n = system.n_nodes();
        let mut theta = vec![scene.material.initial_temperature_K; n];
        system.apply_fixed(&mut theta);
        let m = &problem.material;
        let probe: Vec<f64> = (0..=100).map(|i| 50.0 * i as f64).collect();
        let k_max = probe.iter().map(|&t| m.conductivity(t)).fold(0.0, f64::max);
        let c_min = probe.iter().map(|&t| m.heat_capacity(t)).fold(f64::INFINITY, f64::min);
        let cap = lowest_capacity(&system.mass, c_min);
        // Radiation's diagonal at the top of the probed range (5000 K), like k_max.
        let theta_top = probe.last().copied().unwrap_or(0.0);
        let robin_diag = boundary_diagonal(&problem, n, theta_top);
        // Rows of owned nodes only: a ghost node's row and capacity are partial. Gershgorin on
        // the assembled rows of C⁻¹K (the step bound), and on the sum of |per-point terms|
        // (the bound of sessions before 8, reported beside it).
        let rows = ConductionRows::assemble(
            &problem.shape,
            &problem.influence,
            &problem.cloud.point_volume,
            k_max,
            &problem.cloud.node_gid,
            no,
        );
        let lam = dist.max(rows.gershgorin_lambda_max(&cap[..no], &robin_diag));
        let gershgorin_dt = if lam > 0.0 { 2.0 / lam } else { f64::INFINITY };
        let lam_points = dist.max(gershgorin_lambda_max(
            &problem.shape,
            &problem.cloud.point_volume,
            k_max,
            &cap[..no],
            &robin_diag,
        ));
        let point_terms_dt = if lam_points > 0.0 { 2.0 / lam_points } else { f64::INFINITY };
        let np = problem.cloud.n_points();
        let ng = global.cloud.n_points();
        let mean_v = global.cloud.point_volume.iter().sum::<f64>() / ng.max(1) as f64;
        let fr = fried_rheinboldt_dt(m.density, m.heat_capacity(300.0), m.conductivity(300.0), mean_v, 1.0);
        // `time.stable_step = "power"` (Galerkin explicit runs): power iterations on the whole
        // cloud's rows, the same on every rank (the replicated global problem, fixed order).
        let power_dt = (scene.time.stable_step == crate::scene::StableStep::Power
            && scene.time.scheme == Scheme::Explicit
            && !system.limited())
        .then(|| power_step(&global, k_max, c_min, theta_top));
        let (step_dt, why) = if system.limited() {
            // The limiter's bounds hold for Δt ≤ C_I/(2 q_I), q_I = Σ_{J≠I} max(−K_IJ, 0); with zero
            // row sums Σ_J |K_IJ| = 2 q_I, so half the assembled Gershgorin bound,
            // min_I C_I/(Σ_J |K_IJ| + D_I), keeps them.
            (0.5 * gershgorin_dt, "half the Gershgorin bound of C⁻¹K: the limited conduction's local bounds")
        } else if let Some(p) = power_dt.filter(|&p| p > gershgorin_dt) {
            (p, "power iteration on C⁻¹K with its margin (time.stable_step = \"power\")")
        } else {
            (gershgorin_dt, "Gershgorin of C⁻¹K")
        };
        let dt = scene.time.dt_s;
        let mut substeps = 1;
        if scene.time.scheme == Scheme::Explicit && dt > 0.95 * step_dt {
            if scene.time.over_limit == OverLimit::Refuse {
                return Err(RunError::Unstable { dt, bound: step_dt, why, fr });
            }
            let n = (dt / (0.95 * step_dt)).ceil();
            let max = scene.time.max_substeps;
            if !(n <= max as f64) {
                return Err(RunError::TooManySubsteps { max, dt, bound: step_dt, why, substeps: n });
            }
            substeps = n as u64;
        }
        let stored = system.stored_energy(&theta, &dist);
        let top_z = global.cloud.node_position.iter().map(|x| x[2]).fold(f64::NEG_INFINITY, f64::max);
        let qoi = ThermalQoi::new(top_z, m.melting_temperature())
            .with_cooling(scene.boundary.ambient_K, scene.diagnostics.cooled_within_K);
        let mut source =
            crate::solver::sources::Sources::new(scene, &global, top_z).map_err(RunError::Source)?;
        source.localize_rays(&dist, scene.time.dt_s);
        let point_z = problem.cloud.point_position.iter().map(|x| x[2]).collect();
        let total_volume = global.cloud.point_volume.iter().sum();
        let n_global_nodes = global.cloud.n_nodes();
        // `[[diagnostics.probe]]`: interpolation weights on the whole problem, by node gid.
        let probes = scene
            .diagnostics
            .probes
            .iter()
            .map(|pr| {
                let g = &global.cloud;
                crate::discretization::probe_weights(
                    &g.node_position,
                    &g.point_position,
                    &global.shape.supports,
                    scene.discretization.gamma_lme,
                    &pr.position_m,
                )
                .map(|w| w.into_iter().map(|(i, n)| (g.node_gid[i as usize], n)).collect())
            })
            .collect();
        Ok(Self {
            scene: scene.clone(),
            probes,
            global,
            problem,
            linear: None,
            dist,
            system,
            state: RunState {
                time: 0.0,
                step: 0,
                theta,
                energy: EnergyTotals { stored_start: stored, stored, ..Default::default() },
                qoi,
                counters: Counters::default(),
                history: StepHistory::default(),
            },
            stability: StabilityInfo {
                gershgorin_dt,
                point_terms_dt,
                power_dt,
                step_dt,
                step_dt_reason: why,
                fried_rheinboldt_dt: fr,
                substeps,
            },
            last_newton_history: Vec::new(),
            linear_work: LinearWork::default(),
            nodes_below_initial: 0,
            body_mean_mass: Vec::new(),
            power: vec![0.0; np],
            global_power: vec![0.0; ng],
            global_nodal_power: if surface_flux { vec![0.0; n_global_nodes] } else { Vec::new() },
            nodal_power: Vec::new(),
            total_volume,
            laser_off_s: laser_off_time(scene),
            scratch: Vec::new(),
            source,
            point_z,
            pending_loss: Vec::new(),
            observed: true,
        })
    }

    /// Steps to the end time.
    pub fn total_steps(&self) -> u64 {
        (self.scene.time.end_s / self.scene.time.dt_s - 1e-9).ceil().max(1.0) as u64
    }

    /// Whether every source is off from `t` on: uniform heating past `until_s`, the laser past
    /// `off_after_s` or the end of its last track, and no ray in flight.
    fn heating_over(&self, t: f64) -> bool {
        let rays = self.rays_in_flight().is_none_or(|r| r.is_empty());
        sources_off(&self.scene, self.laser_off_s, t) && rays
    }

    /// Point powers averaged over [t0, t1] (6.7) of the local points; returns the total power
    /// of all points. The sources are evaluated on the whole cloud (identically on every rank)
    /// and sliced, so every rank count sees the same powers and the same total.
    fn sources(&mut self, t0: f64, t1: f64) -> Result<f64, RunError> {
        // A surface flux (5.3) is evaluated on the whole surface (identically on every rank);
        // each rank hands its owned nodes' Q_I to the system, so every node counts once.
        let surface = match self.source.surface_powers(t0, t1, &mut self.global_nodal_power) {
            Some(r) => {
                let total = r.map_err(RunError::Source)?;
                self.nodal_power.clear();
                for (i, &g) in self.dist.node_global[..self.dist.n_owned_nodes()].iter().enumerate() {
                    let q = self.global_nodal_power[g];
                    if q != 0.0 {
                        self.nodal_power.push((i as u32, q));
                    }
                }
                self.system.set_nodal_sources(&self.nodal_power);
                total
            }
            None => 0.0,
        };
        Ok(surface + self.volumetric_sources(t0, t1)?)
    }

    /// The point powers of [`Self::sources`].
    fn volumetric_sources(&mut self, t0: f64, t1: f64) -> Result<f64, RunError> {
        // Uniform heating alone is local: P_p = P v_p / V with the part's volume V, and the
        // total is P (the sum of the P_p to round-off).
        let v = &self.problem.cloud.point_volume;
        if let Some(total) = self.source.local_uniform_powers(t0, t1, self.total_volume, v, &mut self.power) {
            return Ok(total);
        }
        // Rays are traced by the rank that owns each ray, over its local targets.
        if let Some(r) = self.source.ray_powers(
            t0,
            t1,
            self.total_volume,
            &self.dist,
            v,
            &mut self.power,
            &mut self.scratch,
        ) {
            return r.map_err(RunError::Source);
        }
        let c = &self.global.cloud;
        self.source
            .point_powers(
                t0,
                t1,
                &c.point_position,
                &c.point_volume,
                &mut self.global_power,
                &mut self.scratch,
            )
            .map_err(RunError::Source)?;
        for (o, &g) in self.power.iter_mut().zip(&self.dist.point_global) {
            *o = self.global_power[g];
        }
        Ok(self.global_power.iter().sum())
    }

    /// The layout of this rank.
    pub fn decomposition(&self) -> &Decomposition {
        &self.dist
    }

    /// One time step of length `dt` (explicit substeps or implicit with automatic halving),
    /// with every QoI and the stored energy brought up to date ([`Self::observe`]). `petsc` is
    /// needed by implicit scenes only. Collective over the decomposition's ranks.
    pub fn step(&mut self, petsc: Option<&'p Petsc>, stages: &mut Stages) -> Result<(), RunError> {
        self.advance(petsc, stages, true)
    }

    /// One time step as [`Self::step`], observed only at the output cadence: the running
    /// extremes and integrals (energy input and loss, nodal and point extremes and their
    /// holders, molten volume, melt depth, longest and widest pool, nodes below the initial
    /// temperature, the consolidation, equilibrium and cooling times) are taken every step,
    /// exactly; the stored energy and the current melt pool ([`Self::observe`]) only every
    /// `output.qoi_every_steps` steps and at the last, or when asked. Collective.
    pub fn step_at_cadence(&mut self, petsc: Option<&'p Petsc>, stages: &mut Stages) -> Result<(), RunError> {
        self.advance(petsc, stages, false)
    }

    /// Whether the step just taken is a QoI step (`output.qoi_every_steps`, or the last).
    fn qoi_step(&self) -> bool {
        self.state.step % self.scene.output.qoi_every_steps.max(1) == 0
            || self.state.step >= self.total_steps()
    }

    fn advance(
        &mut self,
        petsc: Option<&'p Petsc>,
        stages: &mut Stages,
        always: bool,
    ) -> Result<(), RunError> {
        let (dt_s, rest) = (self.scene.time.dt_s, self.scene.time.end_s - self.state.time);
        let mut dt = dt_s.min(rest).max(0.0);
        if dt <= 0.0 {
            return Ok(());
        }
        // An implicit step that falls short of the end time by round-off of the summed time
        // is a full step: it keeps the tangent of the others (a linear system's is per Δt).
        let snapped = self.scene.time.scheme == Scheme::Implicit && dt < dt_s && dt_s - rest <= 1e-9 * dt_s;
        if snapped {
            dt = dt_s;
        }
        let t0 = self.state.time;
        match self.scene.time.scheme {
            Scheme::Explicit => {
                let n = self.stability.substeps;
                let h = dt / n as f64;
                for s in 0..n {
                    let a = t0 + dt * s as f64 / n as f64;
                    let b = t0 + dt * (s + 1) as f64 / n as f64;
                    let t = std::time::Instant::now();
                    let input_w = self.sources(a, b)?;
                    stages.add("sources", t.elapsed());
                    let form = self.scene.physics.capacity;
                    let (input, power) = stages.time("explicit_update", || {
                        self.system.explicit_step_local(
                            &mut self.state.theta,
                            h,
                            &self.power,
                            input_w,
                            form,
                            &self.dist,
                        )
                    })?;
                    self.state.energy.input += input;
                    // This rank's boundary power, summed over the ranks with the step's other
                    // scalars ([`Self::track`]).
                    self.pending_loss.push((h, power));
                    self.source.commit();
                    stages.carve("explicit_update", "halo_exchange", self.dist.take_halo_time());
                }
            }
            Scheme::Implicit => {
                let Some(petsc) = petsc else {
                    return Err(RunError::Source("an implicit step needs PETSc".into()));
                };
                let mut ws = self.linear.take().unwrap_or_else(|| LinearWorkspace::new(petsc));
                let mut done = 0.0;
                let mut h = dt;
                let mut halvings = 0u32;
                while done < dt * (1.0 - 1e-12) {
                    let h_now = h.min(dt - done);
                    let t = std::time::Instant::now();
                    let input_w = self.sources(t0 + done, t0 + done + h_now)?;
                    stages.add("sources", t.elapsed());
                    let power = std::mem::take(&mut self.power);
                    let clock = std::time::Instant::now();
                    let bdf2 = self.scene.time.integrator == Integrator::Bdf2;
                    // θ^n, which becomes θ^{n−1} when the step converges.
                    let theta_n = if bdf2 { self.state.theta.clone() } else { Vec::new() };
                    let r = {
                        let hist = &self.state.history;
                        let previous = (bdf2 && hist.dt_s > 0.0).then_some((&hist.theta[..], hist.dt_s));
                        self.system.implicit_step(
                            &mut ws,
                            &self.dist,
                            &mut self.state.theta,
                            h_now,
                            &power,
                            input_w,
                            &self.scene.solver.newton,
                            previous,
                        )
                    };
                    self.power = power;
                    // KSP (PC set-up and solves) apart; assembly is the rest: residuals,
                    // Jacobians, Mat assembly and Newton's updates, less the halo exchanges.
                    let ksp_t = std::mem::take(&mut self.system.ksp_time);
                    self.linear_work.tangent_assemblies +=
                        std::mem::take(&mut self.system.tangent_assemblies);
                    self.linear_work.pc_setups += std::mem::take(&mut self.system.pc_setups);
                    self.system.assembly_time = Default::default();
                    let halo = self.dist.take_halo_time();
                    stages.add("ksp", ksp_t);
                    stages.add("halo_exchange", halo);
                    stages.add("assembly", clock.elapsed().saturating_sub(ksp_t + halo));
                    let (outcome, e) = r?;
                    let limiter = std::mem::take(&mut self.system.limiter);
                    self.state.counters.limiter_passes += limiter.passes;
                    match outcome {
                        StepOutcome::Converged { newton, ksp, backtracks, history, .. } => {
                            if limiter.unmet > 0 {
                                self.state.counters.limiter_unmet_steps += 1;
                            }
                            if limiter.unmet > 0 && self.dist.rank == 0 {
                                eprintln!(
                                    "warning: implicit step at t = {:e} s: the flux limiter's bounds are exceeded by {:.3e} K after {} tightening passes (solver.newton.limiter_passes)",
                                    t0 + done,
                                    limiter.max_excess_K,
                                    limiter.passes
                                );
                            }
                            self.last_newton_history = history;
                            self.state.counters.newton_iterations += newton as u64;
                            self.state.counters.ksp_iterations += ksp as u64;
                            self.state.counters.line_search_backtracks += backtracks as u64;
                            self.state.energy.input += e.input;
                            self.state.energy.boundary_loss += e.boundary_loss;
                            self.state.energy.scheme_memory += e.scheme_memory;
                            if bdf2 {
                                self.state.history = StepHistory { theta: theta_n, dt_s: h_now };
                            }
                            self.source.commit();
                            done += h_now;
                        }
                        StepOutcome::Diverged { reason } => {
                            halvings += 1;
                            self.state.counters.dt_halvings += 1;
                            if halvings > self.scene.solver.newton.max_dt_cuts {
                                return Err(RunError::Diverged { t: t0 + done, halvings, reason });
                            }
                            // Every rank takes the same branch; one of them says so.
                            if self.dist.rank == 0 {
                                eprintln!(
                                    "warning: implicit step at t = {:e} s: {reason}; retrying with dt = {:e} s",
                                    t0 + done,
                                    h_now / 2.0
                                );
                            }
                            h = h_now / 2.0;
                        }
                    }
                }
                self.linear = Some(ws);
            }
        }
        self.state.time = if snapped { (t0 + dt).min(self.scene.time.end_s) } else { t0 + dt };
        self.state.step += 1;
        self.observed = false;
        let clock = std::time::Instant::now();
        let observe = always || self.qoi_step();
        let r = self.track(observe);
        stages.add("diagnostics", clock.elapsed());
        r
    }

    /// The trackers of the step just taken, and with `observe` its observation
    /// ([`Self::observe`]): the owned nodes' and points' partials of every scalar packed into
    /// one all-reduce of sums and one of maxima/minima, then, when a new extreme is set or the
    /// step is observed, one more of the values that depend on those (the extreme's holder,
    /// the stored energy, the trailing point's G), and the trailing point's ∇θ·d. Collective.
    fn track(&mut self, observe: bool) -> Result<(), RunError> {
        let (no, np) = (self.dist.n_owned_nodes(), self.dist.n_owned_points());
        // θ_p, ∇θ_p at θ^{n+1} for the QoIs; the next explicit step's rates start from them.
        // After an implicit step they are current unless its residual came from the matrix;
        // then a step that is not observed needs θ_p alone, unless a pool is tracked (its
        // extents take the isotherm projections along ∇θ_p).
        // The points' partials of the step (θ_p extremes, molten volume and depth, the pool)
        // are taken chunk by chunk where θ_p and ∇θ_p are gathered.
        let pool_tracked = self.state.qoi.melting_temperature.is_some();
        let (dir, speed) = self.scan_direction();
        let cloud = &self.problem.cloud;
        let pts = PointPartialInputs {
            positions: &cloud.point_position[..np],
            point_z: &self.point_z[..np],
            volume: &cloud.point_volume[..np],
            tm: self.state.qoi.melting_temperature,
            dir,
        };
        let pp = if observe || pool_tracked || self.scene.time.scheme == Scheme::Explicit {
            pts.merge(self.system.point_fields_at_then(&self.state.theta, |r, t, g| pts.chunk(r, t, g)))
        } else {
            // No pool: the partials are the point extremes, which only the points next to a
            // node beyond the running ones can move.
            let q = &self.state.qoi;
            let (lo, hi) = self.system.point_extremes_outside(
                &self.state.theta,
                np,
                q.point_min_temperature,
                q.point_max_temperature,
            );
            PointPartial { lo, hi, volume: 0.0, z_min: f64::INFINITY, pool: None }
        };
        let heating_over = self.heating_over(self.state.time);
        let theta = &self.state.theta[..no];
        let mut r = Packed::new();
        let loss: Vec<(f64, SumSlot)> =
            std::mem::take(&mut self.pending_loss).into_iter().map(|(h, p)| (h, r.sum(p))).collect();
        let bad = theta.iter().enumerate().find(|(_, v)| !v.is_finite());
        let any_bad = r.any(bad.is_some());
        let (nlo, nhi) = extremes(theta);
        let (lo, hi, volume, z_min) = (r.min(nlo), r.max(nhi), r.sum(pp.volume), r.min(pp.z_min));
        let (plo, phi) = (r.min(pp.lo), r.max(pp.hi));
        let floor = self.scene.material.initial_temperature_K - 1.0;
        let below = r.sum(theta.iter().filter(|&&t| t < floor).count() as f64);
        let pool = pp.pool.map(|p| {
            let slots = Self::pack_extents(&mut r, &p);
            (p, dir, speed, slots)
        });
        self.dist.reduce_packed(&mut r);
        for (h, s) in loss {
            self.state.energy.boundary_loss += h * r.get_sum(s);
        }
        if r.get_any(any_bad) {
            let (node, value) = match bad {
                Some((i, v)) => (self.dist.nodes.global_ids[i] as usize, *v),
                None => (usize::MAX, f64::NAN),
            };
            return Err(RunError::NotFinite { node, value, t: self.state.time });
        }
        let g = QoiPartial {
            lo: r.get_min(lo),
            hi: r.get_max(hi),
            volume: r.get_sum(volume),
            z_min: r.get_min(z_min),
        };
        // The values that depend on the reduced ones, in one more packed all-reduce: which node
        // set a new extreme (the smallest global id holding it; gids are exact in f64), and
        // when observed the stored energy and the trailing point's G.
        let q = &self.state.qoi;
        let gids = &self.problem.cloud.node_gid[..no];
        let holder =
            |v: f64| theta.iter().zip(gids).find(|(t, _)| **t == v).map_or(f64::INFINITY, |(_, &g)| g as f64);
        let mut r2 = Packed::new();
        let coldest = (g.lo < q.min_temperature).then(|| r2.min(holder(g.lo)));
        let hottest = (g.hi > q.max_temperature).then(|| r2.min(holder(g.hi)));
        let stored = observe.then(|| r2.sum(self.system.stored_energy_local(&self.state.theta)));
        let pool = pool.map(|(p, dir, speed, slots)| {
            let e = Self::pool_extents(&r, &slots);
            // The trailing point (smallest s; among ties the smallest G), when observed.
            let gradient = (observe && !e.is_empty())
                .then(|| r2.min(if p.s_min == e.s_min { p.gradient } else { f64::INFINITY }));
            (p, e, dir, speed, gradient)
        });
        if !r2.is_empty() {
            self.dist.reduce_packed(&mut r2);
        }
        let q = &mut self.state.qoi;
        if let Some(c) = coldest {
            q.coldest_node = Some(r2.get_min(c) as u64);
        }
        if let Some(h) = hottest {
            q.hottest_node = Some(r2.get_min(h) as u64);
        }
        q.point_min_temperature = q.point_min_temperature.min(r.get_min(plo));
        q.point_max_temperature = q.point_max_temperature.max(r.get_max(phi));
        self.nodes_below_initial = r.get_sum(below) as u64;
        q.max_nodes_below_initial = q.max_nodes_below_initial.max(self.nodes_below_initial);
        q.apply(self.state.time, &g, heating_over);
        if let Some(s) = stored {
            self.state.energy.stored = r2.get_sum(s);
        }
        if let Some((p, e, dir, speed, gradient)) = pool {
            let top_z = self.state.qoi.top_z;
            match gradient {
                Some(gs) => {
                    let pool = self.finish_pool(&p, e, r2.get_min(gs), dir, speed);
                    self.state.qoi.set_pool(pool);
                }
                // Observed with nothing molten: no pool now.
                None if observe => self.state.qoi.set_pool(None),
                // Not observed: the extents alone, for the longest and widest pool seen.
                None => self.state.qoi.track_pool(e.pool(top_z, speed).as_ref()),
            }
        }
        self.observed = observe;
        Ok(())
    }

    /// Brings the stored energy and the current melt pool up to date at the state's θ (a QoI
    /// row, a checkpoint or the summary at a step [`Self::step_at_cadence`] did not observe);
    /// nothing when the last step was observed. Collective.
    pub fn observe(&mut self) {
        if self.observed {
            return;
        }
        let mut r = Packed::new();
        let stored = r.sum(self.system.stored_energy_local(&self.state.theta));
        self.dist.reduce_packed(&mut r);
        self.state.energy.stored = r.get_sum(stored);
        self.system.point_fields_at(&self.state.theta);
        let pool = self.melt_pool();
        self.state.qoi.set_pool(pool);
        self.observed = true;
    }

    /// This rank's part of the melt pool now, measured along the horizontal scan direction `dir`
    /// of the step just taken (+x while the spot does not move), and the spot's speed; `None`
    /// without a melting temperature.
    fn pool_partial(&self) -> Option<(PoolPartial, [f64; 2], Option<f64>)> {
        let tm = self.state.qoi.melting_temperature?;
        let np = self.dist.n_owned_points();
        let (dir, speed) = self.scan_direction();
        let (theta_p, grad_p) = self.system.point_fields();
        let cloud = &self.problem.cloud;
        let p = PoolPartial::of(
            &cloud.point_position[..np],
            &theta_p[..np],
            &grad_p[..np],
            &cloud.point_volume[..np],
            tm,
            dir,
        );
        Some((p, dir, speed))
    }

    /// The horizontal scan direction of the step just taken (+x while the spot does not move)
    /// and the spot's speed (none when it does not move).
    fn scan_direction(&self) -> ([f64; 2], Option<f64>) {
        let t_mid = self.state.time - 0.5 * self.scene.time.dt_s.min(self.state.time);
        let v = self.source.scan_velocity(t_mid);
        let speed = v.map(|v| v[0].hypot(v[1])).filter(|&s| s > 0.0);
        let dir = match (v, speed) {
            (Some(v), Some(s)) => [v[0] / s, v[1] / s],
            _ => [1.0, 0.0],
        };
        (dir, speed)
    }

    /// The extents of this rank's pool partial `p` into `r` (one packed all-reduce with the
    /// step's other scalars); read back with [`Self::pool_extents`].
    fn pack_extents(r: &mut Packed, p: &PoolPartial) -> [PackedSlot; 6] {
        [
            PackedSlot::Min(r.min(p.s_min)),
            PackedSlot::Max(r.max(p.s_max)),
            PackedSlot::Min(r.min(p.w_min)),
            PackedSlot::Max(r.max(p.w_max)),
            PackedSlot::Min(r.min(p.z_min)),
            PackedSlot::Max(r.any(p.molten)),
        ]
    }

    /// The reduced extents of [`Self::pack_extents`] (G, ∇θ·d and the trailing point not yet).
    fn pool_extents(r: &Packed, s: &[PackedSlot; 6]) -> PoolPartial {
        let v = |k: usize| match s[k] {
            PackedSlot::Min(m) => r.get_min(m),
            PackedSlot::Max(m) => r.get_max(m),
        };
        PoolPartial {
            s_min: v(0),
            s_max: v(1),
            w_min: v(2),
            w_max: v(3),
            z_min: v(4),
            gradient: f64::INFINITY,
            along: f64::NAN,
            trail: [f64::INFINITY; 3],
            molten: v(5) > 0.0,
        }
    }

    /// The melt pool of the reduced extents `e` with the reduced trailing G `gradient`
    /// (`p` this rank's partial): the trailing point's ∇θ·d and position in one packed
    /// all-reduce, the trailing-gradient sums ([`PoolPartial::trailing_sums`]) in another.
    /// Collective; `e` not empty.
    fn finish_pool(
        &self,
        p: &PoolPartial,
        mut e: PoolPartial,
        gradient: f64,
        dir: [f64; 2],
        speed: Option<f64>,
    ) -> Option<crate::diagnostics::qoi::MeltPool> {
        let tm = self.state.qoi.melting_temperature?;
        let (np, d) = (self.dist.n_owned_points(), &self.dist);
        e.gradient = gradient;
        let holds = p.s_min == e.s_min && p.gradient == e.gradient;
        let mut r = Packed::new();
        let along = r.min(if holds && p.along.is_finite() { p.along } else { f64::INFINITY });
        let trail = p.trail.map(|c| r.min(if holds { c } else { f64::INFINITY }));
        d.reduce_packed(&mut r);
        let along = r.get_min(along);
        e.along = if along.is_finite() { along } else { f64::NAN };
        e.trail = trail.map(|t| r.get_min(t));
        let (theta_p, grad_p) = self.system.point_fields();
        let cloud = &self.problem.cloud;
        let local = PoolPartial::trailing_sums(
            &cloud.point_position[..np],
            &theta_p[..np],
            &grad_p[..np],
            &cloud.point_volume[..np],
            tm,
            e.trail,
            self.state.qoi.top_z,
        );
        let mut r = Packed::new();
        let slots = local.map(|x| r.sum(x));
        d.reduce_packed(&mut r);
        let e = e.with_trailing_mean(slots.map(|s| r.get_sum(s)), dir);
        e.pool(self.state.qoi.top_z, speed)
    }

    /// The melt pool now ([`crate::diagnostics::qoi::MeltPool`]), measured along the scan
    /// direction of the step just taken. Collective.
    fn melt_pool(&self) -> Option<crate::diagnostics::qoi::MeltPool> {
        let (p, dir, speed) = self.pool_partial()?;
        let d = &self.dist;
        let mut r = Packed::new();
        let slots = Self::pack_extents(&mut r, &p);
        d.reduce_packed(&mut r);
        let e = Self::pool_extents(&r, &slots);
        if e.is_empty() {
            return None;
        }
        let gradient = d.min(if p.s_min == e.s_min { p.gradient } else { f64::INFINITY });
        self.finish_pool(&p, e, gradient, dir, speed)
    }

    /// Nodes below the initial temperature minus 1 K after the last step.
    pub fn nodes_below_initial(&self) -> u64 {
        self.nodes_below_initial
    }

    /// Indices of the `[[diagnostics.probe]]`s that lie outside the cloud (no interpolation:
    /// their columns are NaN).
    pub fn probes_outside(&self) -> Vec<usize> {
        self.probes.iter().enumerate().filter(|(_, w)| w.is_none()).map(|(i, _)| i).collect()
    }

    /// θ(x) = Σ N_I(x) θ_I at every `[[diagnostics.probe]]` (NaN outside the cloud): each rank
    /// sums over the probe's nodes it owns, then all-reduced. Collective.
    pub fn probe_temperatures(&self) -> Vec<f64> {
        let c = &self.problem.cloud;
        let no = self.dist.n_owned_nodes();
        let owned = &c.node_gid[..no];
        // One packed all-reduce for all probes.
        let mut r = Packed::new();
        let slots: Vec<Option<SumSlot>> = self
            .probes
            .iter()
            .map(|w| {
                w.as_ref().map(|w| {
                    let mine: f64 = w
                        .iter()
                        .filter_map(|&(g, n)| owned.binary_search(&g).ok().map(|i| n * self.state.theta[i]))
                        .sum();
                    r.sum(mine)
                })
            })
            .collect();
        self.dist.reduce_packed(&mut r);
        slots.iter().map(|s| s.map_or(f64::NAN, |s| r.get_sum(s))).collect()
    }

    /// What the coldest (`coldest = true`) or hottest node seen is, now: position, body,
    /// support count, conduction row ratio at the current k(θ_p), and lumped mass against its
    /// body's mean. Collective (the owner computes, every rank gets it).
    pub fn extreme_node(&mut self, coldest: bool) -> Option<ExtremeNode> {
        let gid = if coldest { self.state.qoi.coldest_node } else { self.state.qoi.hottest_node }?;
        let c = &self.problem.cloud;
        let no = self.dist.n_owned_nodes();
        if self.body_mean_mass.is_empty() {
            let nb = self.global.bodies.len();
            let (mut sum, mut count) = (vec![0.0; nb], vec![0.0; nb]);
            for i in 0..no {
                let b = c.node_body[i] as usize;
                sum[b] += self.system.mass[i];
                count[b] += 1.0;
            }
            self.body_mean_mass =
                (0..nb).map(|b| self.dist.sum(sum[b]) / self.dist.sum(count[b]).max(1.0)).collect();
        }
        let mine = c.node_gid[..no].binary_search(&gid).ok();
        let mut v = [0.0f64; 8];
        if let Some(i) = mine {
            let (m, th) = (&self.problem.material, self.system.point_fields().0);
            let r = crate::physics::thermal::conduction_row(
                &self.problem.shape,
                &self.problem.influence,
                &c.point_volume,
                |p| m.conductivity(th[p]),
                &c.node_body,
                i,
            );
            let b = c.node_body[i] as usize;
            v = [
                c.node_position[i][0],
                c.node_position[i][1],
                c.node_position[i][2],
                b as f64,
                r.supports as f64,
                r.row_ratio,
                self.system.mass[i] / self.body_mean_mass[b],
                self.state.theta[i],
            ];
        }
        // The owner's values, every other rank's zeros: one packed all-reduce.
        let mut r = Packed::new();
        let slots: Vec<SumSlot> = v.iter().map(|&x| r.sum(x)).collect();
        self.dist.reduce_packed(&mut r);
        let v: Vec<f64> = slots.iter().map(|&s| r.get_sum(s)).collect();
        Some(ExtremeNode {
            gid,
            position: [v[0], v[1], v[2]],
            body: self.global.bodies.get(v[3] as usize).map_or_else(String::new, |b| b.name.clone()),
            supports: v[4] as u64,
            row_ratio: v[5],
            mass_relative: v[6],
            temperature_now: v[7],
        })
    }

    /// Replace the nodal temperatures (verification: initial profiles), resetting the energy
    /// audit to start from them.
    pub fn set_temperature(&mut self, f: impl Fn([f64; 3]) -> f64) {
        for (t, x) in self.state.theta.iter_mut().zip(&self.problem.cloud.node_position) {
            *t = f(*x);
        }
        self.system.apply_fixed(&mut self.state.theta);
        self.state.energy.stored_start = self.system.stored_energy(&self.state.theta, &self.dist);
        self.state.energy.stored = self.state.energy.stored_start;
        self.state.history = StepHistory::default();
    }

    /// Finish: the gap indicator when the scene defines its box.
    pub fn finish(&mut self) {
        let d = &self.scene.diagnostics;
        if let (Some(lo), Some(hi)) = (d.gap_box_min_m, d.gap_box_max_m) {
            let c = &self.global.cloud;
            self.state.qoi.gap_indicator = Some(gap_indicator(lo, hi, &c.point_position, &c.point_volume));
        }
    }

    /// The ray line of the run header ([`crate::solver::sources::Rays::describe`]), when the
    /// scene traces rays.
    pub fn ray_description(&self) -> Option<String> {
        self.source.rays.as_ref().map(|r| r.describe(self.scene.time.dt_s))
    }

    /// The ray energy audit, when rays are on.
    pub fn ray_audit(&self) -> Option<crate::rays::RayAudit> {
        self.source.rays.as_ref().map(|r| r.tracer.audit())
    }

    /// Whether the implicit system is linear in θ ([`ThermalSystem::is_linear`]).
    pub fn implicit_is_linear(&self) -> bool {
        self.system.is_linear()
    }

    /// Whether the implicit system is nonlinear only through the limited conduction.
    pub fn implicit_is_linear_but_limiter(&self) -> bool {
        !self.system.is_linear() && self.system.is_linear_but_limiter()
    }

    /// Largest malloc count of an assembled implicit tangent on this rank (`MatGetInfo`).
    pub fn assembly_mallocs(&self) -> u64 {
        self.system.assembly_mallocs
    }

    /// Lumped nodal masses m_I of the local nodes (complete on owned nodes).
    pub fn nodal_mass(&self) -> &[f64] {
        &self.system.mass
    }

    /// The rays in flight, when rays are on (replicated on every rank).
    pub fn rays_in_flight(&self) -> Option<&crate::rays::RayState> {
        self.source.rays.as_ref().map(|r| r.tracer.rays())
    }

    /// Ray steps done by this rank (rays advanced over a thermal step) and the number of ray
    /// targets it holds (its part plus the ray ghost layer).
    pub fn ray_work_here(&self) -> (u64, usize) {
        (self.source.ray_steps_here, self.source.local_ray_targets())
    }

    /// The laser-facing surface's power audit (surface flux, or the layer on the body).
    pub fn surface_audit(&self) -> Option<crate::solver::sources::SurfaceAudit> {
        self.source.surface_audit
    }

    /// The lit-surface line of the run header, when one is built.
    pub fn surface_description(&self) -> Option<String> {
        self.source.describe_surface()
    }

    /// Laser energy emitted so far [J].
    pub fn emitted_energy(&self) -> f64 {
        self.source.emitted
    }

    /// Point temperatures θ_p = Σ N_I θ_I at the state's θ (gathered unless current).
    pub fn point_temperatures(&mut self) -> &[f64] {
        self.system.point_values_at(&self.state.theta)
    }

    /// The point temperatures last gathered: those of the state after
    /// [`Self::point_temperatures`] or an observed step.
    pub fn point_temperatures_kept(&self) -> &[f64] {
        self.system.point_fields().0
    }

    /// Orphan nodes (in no support), over all ranks.
    pub fn orphan_nodes(&self) -> usize {
        self.dist.sum_u64(self.system.orphan_nodes() as u64) as usize
    }
}

/// Whether uniform heating is past `until_s` (or has no power) and the laser past
/// `laser_off_s` (or has no power) at `t` (rays in flight not counted).
pub(crate) fn sources_off(scene: &Scene, laser_off_s: f64, t: f64) -> bool {
    let h = scene.heating.as_ref().is_none_or(|h| h.until_s.is_some_and(|u| t >= u) || h.power_W == 0.0);
    let l = scene.laser.as_ref().is_none_or(|l| t >= laser_off_s || l.is_dark());
    h && l
}

/// When the scene's laser stops for good: `laser.off_after_s`, or the end of its last scan
/// track, whichever is first (`+∞` for a fixed spot without `off_after_s`); with several
/// beams, when the last of them stops.
pub(crate) fn laser_off_time(scene: &Scene) -> f64 {
    let Ok(beams) = crate::solver::sources::laser_beams(scene) else { return f64::INFINITY };
    let off = |p: &crate::laser::LaserParams| {
        let track_end = crate::laser::ScanPath::new(&p.path).map_or(f64::INFINITY, |s| s.end_time());
        p.power.off_after_s.unwrap_or(f64::INFINITY).min(track_end)
    };
    beams.iter().map(off).reduce(f64::max).unwrap_or(f64::INFINITY)
}

/// What a checkpoint holds: the run state of this rank's owned nodes and points (by global
/// id), the replicated scalars of [`RunState`], and the sources' state. Everything derived
/// (supports, shape functions, masses, the partition) is rebuilt from the scene and the cloud.
#[derive(Debug, Clone, PartialEq)]
pub struct ThermalState {
    /// Global ids of the nodes: a rank's owned nodes when saved, every node when read back.
    pub node_gid: Vec<u64>,
    /// Node positions, aligned with `node_gid` [m].
    pub node_position: Vec<[f64; 3]>,
    /// Nodal temperatures, aligned with `node_gid` [K].
    pub theta: Vec<f64>,
    /// Global ids of the material points (owned when saved, all when read back).
    pub point_gid: Vec<u64>,
    /// Point positions, aligned with `point_gid` [m].
    pub point_position: Vec<[f64; 3]>,
    /// Point volumes [m³].
    pub point_volume: Vec<f64>,
    /// Point masses [kg].
    pub point_mass: Vec<f64>,
    /// Simulated time [s].
    pub time: f64,
    /// Steps done.
    pub step: u64,
    /// Energy totals.
    pub energy: EnergyTotals,
    /// QoI trackers (their `top_z` and melting temperature come from the scene on restart).
    pub qoi: ThermalQoi,
    /// Work counters.
    pub counters: Counters,
    /// Laser energy emitted so far [J].
    pub emitted: f64,
    /// Ray tracer state, when rays are on.
    pub rays: Option<crate::rays::RayCheckpoint>,
    /// The lit surface's power audit, when the scene has one.
    pub surface: Option<crate::solver::sources::SurfaceAudit>,
    /// θ^{n−1} aligned with `node_gid` and Δt_{n−1} of a two-step integrator (`theta` empty
    /// and `dt_s` = 0 without one).
    pub history: StepHistory,
}

impl ThermalRun<'_> {
    /// The state to checkpoint: this rank's owned nodes and points and the (replicated)
    /// scalars.
    pub fn save_state(&self) -> ThermalState {
        let (no, np) = (self.dist.n_owned_nodes(), self.dist.n_owned_points());
        let c = &self.problem.cloud;
        ThermalState {
            node_gid: c.node_gid[..no].to_vec(),
            node_position: c.node_position[..no].to_vec(),
            theta: self.state.theta[..no].to_vec(),
            point_gid: c.point_gid[..np].to_vec(),
            point_position: c.point_position[..np].to_vec(),
            point_volume: c.point_volume[..np].to_vec(),
            point_mass: c.point_mass[..np].to_vec(),
            time: self.state.time,
            step: self.state.step,
            energy: self.state.energy,
            qoi: self.state.qoi.clone(),
            counters: self.state.counters,
            emitted: self.source.emitted,
            rays: self.source.rays.as_ref().map(|r| r.tracer.checkpoint()),
            surface: self.source.surface_audit,
            history: StepHistory {
                theta: if self.state.history.dt_s > 0.0 {
                    self.state.history.theta[..no].to_vec()
                } else {
                    Vec::new()
                },
                dt_s: self.state.history.dt_s,
            },
        }
    }

    /// Whether the stored cloud is the cloud this run was built on (by global id, bitwise):
    /// `None` when it is, else what differs. A thermal run never moves its cloud, so a
    /// difference means the checkpoint comes from a run whose points moved.
    fn cloud_mismatch(&self, s: &ThermalState) -> Option<String> {
        let c = &self.global.cloud;
        if s.node_gid.len() != c.n_nodes() || s.point_gid.len() != c.n_points() {
            return Some(format!(
                "it holds {} nodes and {} points, the scene builds {} and {}",
                s.node_gid.len(),
                s.point_gid.len(),
                c.n_nodes(),
                c.n_points()
            ));
        }
        let node_ok = s
            .node_gid
            .iter()
            .zip(&s.node_position)
            .all(|(&g, x)| c.node_gid.get(g as usize) == Some(&g) && c.node_position[g as usize] == *x);
        let point_ok = s.point_gid.iter().enumerate().all(|(k, &g)| {
            let i = g as usize;
            c.point_gid.get(i) == Some(&g)
                && c.point_position[i] == s.point_position[k]
                && c.point_volume[i] == s.point_volume[k]
                && c.point_mass[i] == s.point_mass[k]
        });
        if node_ok && point_ok {
            None
        } else {
            Some(
                "its nodes or material points are not where the scene puts them (a moved cloud: \
                 restarting one needs mechanics, which this build does not run)"
                    .into(),
            )
        }
    }

    /// Continue from `s` (taken from a run of the same scene, on any rank count): `s` holds
    /// every node and point by global id.
    pub fn restore_state(&mut self, s: ThermalState) -> Result<(), RunError> {
        if s.theta.len() != s.node_gid.len() {
            return Err(RunError::Source(format!(
                "checkpoint holds {} nodal temperatures for {} node ids",
                s.theta.len(),
                s.node_gid.len()
            )));
        }
        if let Some(why) = self.cloud_mismatch(&s) {
            return Err(RunError::Source(format!("the checkpoint's cloud does not fit the scene: {why}")));
        }
        let theta = self.by_local_gid(&s.node_gid, &s.theta, "temperature")?;
        let history = if s.history.dt_s > 0.0 {
            if s.history.theta.len() != s.node_gid.len() {
                return Err(RunError::Source(format!(
                    "checkpoint holds {} previous nodal temperatures for {} node ids",
                    s.history.theta.len(),
                    s.node_gid.len()
                )));
            }
            StepHistory {
                theta: self.by_local_gid(&s.node_gid, &s.history.theta, "previous temperature")?,
                dt_s: s.history.dt_s,
            }
        } else {
            StepHistory::default()
        };
        match (&mut self.source.rays, s.rays) {
            (Some(r), Some(ckpt)) => {
                let (Some(l), Some(p)) =
                    (self.scene.laser.as_ref(), crate::solver::sources::laser_params(&self.scene))
                else {
                    return Err(RunError::Source("rays without a laser".into()));
                };
                let Some(rp) = l.rays.as_ref() else {
                    return Err(RunError::Source("rays without laser.rays".into()));
                };
                let radial = crate::laser::Radial::new(&crate::laser::RadialParams {
                    kind: crate::solver::sources::radial_kind(l.profile),
                    radius_m: l.radius_m,
                })
                .map_err(|e| RunError::Source(e.to_string()))?;
                let beam = crate::rays::Beam {
                    power: crate::laser::PowerSchedule::new(&p.power)
                        .map_err(|e| RunError::Source(e.to_string()))?,
                    path: crate::laser::ScanPath::new(&p.path)
                        .map_err(|e| RunError::Source(e.to_string()))?,
                    radial,
                };
                let targets = crate::rays::RayTargets::from_cloud(&self.global.cloud, &self.global.shape, rp)
                    .map_err(|e| RunError::Source(e.to_string()))?;
                r.tracer = crate::rays::RayTracer::restore(rp, beam, &targets, self.scene.time.dt_s, ckpt)
                    .map_err(|e| RunError::Source(format!("ray checkpoint: {e}")))?;
            }
            (None, None) => {}
            (Some(_), None) => {
                return Err(RunError::Source(
                    "the scene traces rays but the checkpoint has no ray state".into(),
                ))
            }
            (None, Some(_)) => {
                return Err(RunError::Source(
                    "the checkpoint has ray state but the scene traces no rays".into(),
                ))
            }
        }
        self.state.theta = theta;
        self.state.history = history;
        self.state.time = s.time;
        self.state.step = s.step;
        self.state.energy = s.energy;
        // The trackers continue; where the part's top and T_m are comes from the scene.
        let q = &self.state.qoi;
        let (top_z, tm, cooled_within) = (q.top_z, q.melting_temperature, q.cooled_within);
        self.state.qoi =
            ThermalQoi { top_z, melting_temperature: tm, cooled_within, gap_indicator: None, ..s.qoi };
        self.state.counters = s.counters;
        self.source.emitted = s.emitted;
        // The audit continues where it stopped (a checkpoint of a scene without a lit surface,
        // restarted with one, starts it from zero).
        if let (Some(a), Some(saved)) = (&mut self.source.surface_audit, s.surface) {
            *a = saved;
        }
        self.system.point_fields_at(&self.state.theta);
        self.observed = true;
        Ok(())
    }

    /// The values `v` of the nodes `gid` (every node of a checkpoint) for this rank's local
    /// nodes, in local order.
    fn by_local_gid(&self, gid: &[u64], v: &[f64], what: &str) -> Result<Vec<f64>, RunError> {
        let mut by_gid: Vec<(u64, f64)> = gid.iter().copied().zip(v.iter().copied()).collect();
        by_gid.sort_unstable_by_key(|e| e.0);
        let mut out = Vec::with_capacity(self.state.theta.len());
        for &g in &self.dist.nodes.global_ids {
            match by_gid.binary_search_by_key(&g, |e| e.0) {
                Ok(i) => out.push(by_gid[i].1),
                Err(_) => return Err(RunError::Source(format!("checkpoint has no {what} of node {g}"))),
            }
        }
        Ok(out)
    }

    /// This rank's part of the problem (the whole problem on one rank).
    pub fn problem(&self) -> &Problem {
        &self.problem
    }

    /// The whole problem.
    pub fn global_problem(&self) -> &Problem {
        &self.global
    }
}
