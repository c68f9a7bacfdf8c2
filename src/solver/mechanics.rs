//! The thermo-elastic run: implicit, monolithic OTM on (u, θ) in the updated-Lagrangian form
//! of chapter 6. One orchestrator per step, as in fig. 6.3:
//!
//! 1. sources at the current point positions;
//! 2. Newton on the increments (Δu, θ) of every node — residual (6.13) with the lumped mass
//!    (6.14), internal forces and conduction (6.15) from the point kernels of
//!    [`crate::physics::mechanics`], Newmark (6.20) for u and backward Euler for θ, the
//!    stabilization (6.33)–(6.35), gravity, Robin and fixed values — on a block-size-4 PETSc
//!    matrix (options prefix `tm_`), Δt halved on divergence;
//! 3. the point update (6.23)–(6.26): positions, ΔF, F, volumes (densities m_p / v_p);
//! 4. the rebuild of everything derived from positions: supports (6.36), LME shape functions
//!    (6.38)–(6.41) warm-started from the last λ, influence domains, lumped masses and the
//!    tangent pattern.
//!
//! One rank for now: the owned state is the whole cloud (points migrating between ranks is
//! the next increment). The scheme's residual rows are scaled — momentum rows by
//! s_u = (K + 4μ/3) L², energy rows by the largest nodal enthalpy — so that Newton's one
//! tolerance (`solver.newton.rtol`) means the same for both fields.

use mpi::traits::Communicator;
use nalgebra::Matrix3;
use rayon::prelude::*;

use crate::diagnostics::stages::Stages;
use crate::discretization::compute_shape_functions;
use crate::parallel::Decomposition;
use crate::petsc::{Mat, Petsc};
use crate::physics::constitutive::{self as cm, ConstitutiveModel, PointHistory};
use crate::physics::mechanics::{cauchy_stress, pressure_and_von_mises, ElasticSolid, Newmark};
use crate::physics::thermal::Influence;
use crate::scene::{Mechanics, MechanicsParams, Scene};
use crate::setup::{Problem, SetupError};
use crate::solver::driver::RunError;
use crate::solver::newton::{LinearWorkspace, NewtonOutcome, NonlinearSystem, SystemError};

mod step;
use step::{point_kinematics, Law, Solved, TmStep};

/// The mechanical state a thermo-elastic run evolves besides θ: nodal displacement (from
/// the initial positions), velocity and acceleration, and each point's deformation gradient.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MechState {
    /// u_I [m].
    pub u: Vec<[f64; 3]>,
    /// v_I [m/s].
    pub v: Vec<[f64; 3]>,
    /// a_I [m/s²].
    pub a: Vec<[f64; 3]>,
    /// F_p (row-major).
    pub f: Vec<[f64; 9]>,
    /// The named history of every point under `physics.mechanics = "full"` (C_p⁻¹, α,
    /// phase, melt count, re-solidified), committed on accepted steps only; empty for
    /// thermo-elastic runs.
    pub history: Vec<PointHistory>,
    /// Kirchhoff stress τ_p at the end of the last accepted step (row-major), `"full"` only:
    /// the liquid's viscous part depends on the step's rate, so it is kept rather than
    /// re-derived.
    pub tau: Vec<[f64; 9]>,
}

/// Work and results of one thermo-elastic step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TmStepReport {
    /// Newton updates of each (sub)step.
    pub newton: Vec<usize>,
    /// Krylov iterations.
    pub ksp: usize,
    /// ‖F‖∞ (scaled) before each update and at the end, of the last (sub)step.
    pub history: Vec<f64>,
    /// Δt halvings.
    pub halvings: u32,
    /// Largest change of Σ_I M_I v_I over one (sub)step, with the masses of that step (before
    /// re-lumping) [kg m/s]: zero to round-off without external forces.
    pub momentum_change: f64,
    /// Σ_I M_I |v_I| at the end of the step, the scale of `momentum_change` [kg m/s].
    pub momentum_scale: f64,
}

/// Quantities of interest of the current state.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
#[allow(non_snake_case)]
pub struct TmQoi {
    /// max |u_I| [m].
    pub max_displacement_m: f64,
    /// max von Mises stress over the points [Pa].
    pub max_von_mises_Pa: f64,
    /// Mean pressure, volume-weighted [Pa].
    pub mean_pressure_Pa: f64,
    /// Σ v_p / Σ v_p⁰.
    pub volume_ratio: f64,
    /// Σ M_I v_I [kg m/s].
    pub momentum: [f64; 3],
    /// ½ Σ M_I |v_I|² [J].
    pub kinetic_J: f64,
    /// Σ v_p⁰ ψ_p: the elastic free energy ½ K (ln J_e)² + ½ μ (tr b̄ − 3) per reference volume [J].
    pub elastic_J: f64,
    /// min / max nodal θ [K].
    pub theta_min_K: f64,
    /// max nodal θ [K].
    pub theta_max_K: f64,
    /// min det F over the points.
    pub min_det_f: f64,
    /// Σ ε_c g_I n over the rigid walls: the force the body exerts on the walls' penalty [N].
    pub wall_force_N: [f64; 3],
    /// The chapter-4 model's history (`"full"` only).
    pub constitutive: Option<ConstitutiveQoi>,
}

/// Quantities of interest of the per-point history of `physics.mechanics = "full"`.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
#[allow(non_snake_case)]
pub struct ConstitutiveQoi {
    /// max von Mises stress over the liquid and vapor points [Pa]: the Newtonian liquid
    /// (4.24) keeps no deviatoric memory, so only its viscous stress 2η dev d remains.
    pub liquid_max_von_mises_Pa: f64,
    /// Σ_p α_p v_p⁰: the accumulated plastic strain (4.31) integrated over the reference
    /// volume [m³] (divide by Σ v_p⁰ for the mean).
    pub plastic_strain_m3: f64,
    /// max_p α_p.
    pub max_plastic_strain: f64,
    /// Volume fractions Σ v_p / Σ v of the phases of [`crate::physics::constitutive::Phase::ALL`] (current volumes).
    pub phase_fraction: [f64; 5],
    /// Volume fraction of re-solidified material.
    pub resolidified_fraction: f64,
}

/// A thermo-elastic run on one rank.
#[allow(non_snake_case)]
pub struct TmRun {
    scene: Scene,
    /// The current discretization (positions of step n, supports and shape functions there).
    problem: Problem,
    /// The thermo-elastic solid; under `"full"` the model's K(θ) and μ(θ) at the initial
    /// temperature (the stiffness scale s_u of the momentum rows, nothing else).
    solid: ElasticSolid,
    /// The chapter-4 model (`physics.mechanics = "full"`).
    model: Option<ConstitutiveModel>,
    params: MechanicsParams,
    /// Time, step, θ, energy totals, work counters.
    pub state: crate::solver::driver::RunState,
    /// u, v, a, F.
    pub mech: MechState,
    /// Lumped nodal masses Σ_p N_I m_p (6.14) on the current supports.
    mass: Vec<f64>,
    /// Prescribed displacement components.
    fixed_u: Vec<crate::setup::FixedComponent>,
    /// Rigid-wall penalty entries `(node, unit normal, ε_c)` (6.47).
    walls: Vec<(u32, [f64; 3], f64)>,
    /// Initial point volumes v_p⁰.
    volume0: Vec<f64>,
    source: crate::solver::sources::Sources,
    power: Vec<f64>,
    scratch: Vec<f64>,
    /// Energy moved by re-lumping the nodal enthalpy on new supports (reported in the audit).
    pub relumping_J: f64,
    /// Newton iterations per step → number of steps.
    pub newton_histogram: std::collections::BTreeMap<usize, u64>,
    /// The last step's work.
    pub last: TmStepReport,
    /// Support enlargements and LME retries over all rebuilds.
    pub rebuild_enlargements: u64,
    /// Mallocs of the tangent assemblies (0 with exact preallocation).
    pub assembly_mallocs: u64,
    /// The ranks that share the assembly and the solves (none: one rank).
    comm: Option<mpi::topology::SimpleCommunicator>,
    /// When the laser stops for good (the heating-over test of the trackers).
    laser_off_s: f64,
    /// Surface tension `(γ [N/m], ramp [s], geometry)` of `[physics.surface_tension]`, if on.
    csf: Option<(f64, f64, crate::physics::surface::SurfaceParams)>,
    /// The CSF load (6.16) P_I of the current step [N] (global nodes; empty without surface
    /// tension): from the geometry of the cloud at the step's start, frozen within the step.
    pub csf_load: Vec<[f64; 3]>,
}

/// Why a thermo-elastic run could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum TmSetupError {
    /// The scene has no `[mechanics]` table (validation prevents it).
    #[error("mechanics: the scene has no [mechanics] table")]
    NoTable,
    /// The sources could not be built.
    #[error("laser: {0}")]
    Source(String),
    /// The constitutive model could not be built from the material data.
    #[error("{0}")]
    Material(String),
}

impl TmRun {
    /// Set up over the initial discretization of `scene`.
    pub fn new(scene: &Scene, problem: Problem) -> Result<Self, TmSetupError> {
        let params = scene.mechanics.clone().ok_or(TmSetupError::NoTable)?;
        let theta_init = scene.material.initial_temperature_K;
        let model = match scene.physics.mechanics {
            Mechanics::Full => {
                let d = problem.data.as_ref().ok_or_else(|| {
                    TmSetupError::Material("physics.mechanics = \"full\" needs a material data file".into())
                })?;
                let m = ConstitutiveModel::from_data(d).map_err(|e| TmSetupError::Material(e.to_string()))?;
                Some(m.with_stress_free_temperature(theta_init))
            }
            _ => None,
        };
        let solid = match &model {
            None => {
                let need = |k: &str, v: Option<f64>| {
                    v.ok_or_else(|| TmSetupError::Material(format!("mechanics.{k}: missing")))
                };
                ElasticSolid::from_bulk_poisson(
                    need("bulk_modulus_Pa", params.bulk_modulus_Pa)?,
                    params.poisson(),
                    need("expansion_1_K", params.expansion_1_K)?,
                    params.reference_temperature(),
                )
            }
            Some(m) => ElasticSolid {
                bulk: m.bulk_modulus(theta_init),
                shear: m.shear_modulus(theta_init),
                expansion: 0.0,
                reference_temperature: theta_init,
            },
        };
        let (nn, np) = (problem.cloud.n_nodes(), problem.cloud.n_points());
        let mut theta = vec![scene.material.initial_temperature_K; nn];
        for &(i, t) in &problem.boundary.fixed {
            theta[i as usize] = t;
        }
        let fixed_u = crate::setup::fixed_displacements(scene, &problem.bodies);
        let walls = crate::setup::wall_nodes(scene, &problem.bodies);
        let top_z = problem.cloud.node_position.iter().map(|x| x[2]).fold(f64::NEG_INFINITY, f64::max);
        let source =
            crate::solver::sources::Sources::new(scene, &problem, top_z).map_err(TmSetupError::Source)?;
        let mat_melt = problem.material.melting_temperature();
        let ident = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let mech = MechState {
            u: vec![[0.0; 3]; nn],
            v: vec![[0.0; 3]; nn],
            a: vec![[0.0; 3]; nn],
            f: vec![ident; np],
            history: Vec::new(),
            tau: Vec::new(),
        };
        let mut run = Self {
            scene: scene.clone(),
            volume0: problem.cloud.point_volume.clone(),
            problem,
            solid,
            model,
            params,
            state: crate::solver::driver::RunState {
                time: 0.0,
                step: 0,
                theta,
                energy: Default::default(),
                qoi: crate::diagnostics::qoi::ThermalQoi::new(top_z, mat_melt)
                    .with_cooling(scene.boundary.ambient_K, scene.diagnostics.cooled_within_K),
                counters: Default::default(),
                history: Default::default(),
            },
            mech,
            mass: Vec::new(),
            fixed_u,
            walls,
            source,
            power: vec![0.0; np],
            scratch: Vec::new(),
            relumping_J: 0.0,
            newton_histogram: Default::default(),
            last: Default::default(),
            rebuild_enlargements: 0,
            assembly_mallocs: 0,
            comm: None,
            laser_off_s: crate::solver::driver::laser_off_time(scene),
            csf: None,
            csf_load: Vec::new(),
        };
        if let Some(st) = &scene.physics.surface_tension {
            let gamma = st
                .gamma_N_m
                .or_else(|| run.problem.data.as_ref().and_then(|d| d.surface_tension_N_m))
                .ok_or_else(|| {
                    TmSetupError::Material(
                        "physics.surface_tension.gamma_N_m: missing, and the material has no \
                         surface_tension_N_m"
                            .into(),
                    )
                })?;
            run.csf = Some((gamma, st.ramp_s, st.geometry));
        }
        run.mass = run.lumped_mass();
        if run.model.is_some() {
            run.init_history().map_err(TmSetupError::Material)?;
        }
        // Prescribed displacements act from the first step on; the initial state is the mesh.
        let stored = run.stored_enthalpy();
        run.state.energy.stored_start = stored;
        run.state.energy.stored = stored;
        Ok(run)
    }

    /// Share the assembly and the linear solves with the ranks of `comm` (collective: every
    /// rank holds the same state and steps it identically).
    pub fn with_ranks(mut self, comm: mpi::topology::SimpleCommunicator) -> Self {
        self.comm = Some(comm);
        self
    }

    /// The current discretization.
    pub fn problem(&self) -> &Problem {
        &self.problem
    }

    /// The elastic solid (under `"full"`: the moduli at the initial temperature).
    pub fn solid(&self) -> &ElasticSolid {
        &self.solid
    }

    /// The chapter-4 model of a `"full"` run.
    pub fn model(&self) -> Option<&ConstitutiveModel> {
        self.model.as_ref()
    }

    /// Virgin histories in the phase of each point's θ_p and the stress of the undeformed
    /// state there (F = 1: the thermal pressure of J_θ(θ_p) (4.22) if θ_p ≠ θ0).
    fn init_history(&mut self) -> Result<(), String> {
        let Some(m) = &self.model else { return Ok(()) };
        let th = self.point_temperatures();
        let id = Matrix3::identity();
        let dt = self.scene.time.dt_s;
        let (mut hist, mut tau) = (Vec::with_capacity(th.len()), Vec::with_capacity(th.len()));
        for (p, &t) in th.iter().enumerate() {
            let h = PointHistory::virgin(m, t);
            let u = cm::point_update(m, &h, &id, &id, t, dt)
                .map_err(|e| format!("material point {}: {e}", self.problem.cloud.point_gid[p]))?;
            hist.push(u.history);
            tau.push(row_major(&u.tau));
        }
        self.mech.history = hist;
        self.mech.tau = tau;
        Ok(())
    }

    /// Steps to the end time.
    pub fn total_steps(&self) -> u64 {
        (self.scene.time.end_s / self.scene.time.dt_s - 1e-9).ceil().max(1.0) as u64
    }

    fn lumped_mass(&self) -> Vec<f64> {
        let mut m = vec![0.0; self.problem.cloud.n_nodes()];
        let mut s = Vec::new();
        crate::physics::thermal::lump(
            &self.problem.shape,
            &self.problem.influence,
            &self.problem.cloud.point_mass,
            &mut s,
            &mut m,
        );
        m
    }

    /// Σ_I m_I h(θ_I), the lumped enthalpy the scheme conserves [J].
    pub fn stored_enthalpy(&self) -> f64 {
        let mat = &self.problem.material;
        self.mass.iter().zip(&self.state.theta).map(|(m, &t)| m * mat.enthalpy(t)).sum()
    }

    /// One time step (fig. 6.3), Δt halved on divergence up to `solver.newton.max_dt_cuts`.
    pub fn step(&mut self, petsc: &Petsc, stages: &mut Stages) -> Result<(), RunError> {
        let dt = self.scene.time.dt_s.min(self.scene.time.end_s - self.state.time).max(0.0);
        if dt <= 0.0 {
            return Ok(());
        }
        let t0 = self.state.time;
        // Surface tension on the cloud of the step's start, frozen over the step (and its
        // halvings): Picard, no tangent.
        if self.csf.is_some() {
            self.csf_load = stages.time("surface", || self.surface_load(t0 + dt))?;
        }
        let mut report = TmStepReport::default();
        let (mut done, mut h) = (0.0, dt);
        while done < dt * (1.0 - 1e-12) {
            let h_now = h.min(dt - done);
            let ta = t0 + done;
            let input_w = stages.time("sources", || self.sources(ta, ta + h_now))?;
            match self.solve(petsc, ta + h_now, h_now, stages)? {
                Solved::Converged { x, newton, ksp, history, fixed_heat } => {
                    report.newton.push(newton);
                    report.ksp += ksp;
                    report.history = history;
                    self.state.counters.newton_iterations += newton as u64;
                    self.state.counters.ksp_iterations += ksp as u64;
                    *self.newton_histogram.entry(newton).or_insert(0) += 1;
                    self.source.commit();
                    self.state.energy.input += h_now * input_w;
                    // Robin faces, and the heat drawn off through fixed temperatures.
                    self.state.energy.boundary_loss += h_now * self.robin_power(&x) - fixed_heat;
                    let before = self.momentum();
                    stages.time("point_update", || self.update(&x, h_now)).map_err(|e| {
                        RunError::Motion(format!("point update at t = {:e} s: {e}", ta + h_now))
                    })?;
                    let after = self.momentum();
                    for a in 0..3 {
                        report.momentum_change = report.momentum_change.max((after[a] - before[a]).abs());
                    }
                    report.momentum_scale = self
                        .mass
                        .iter()
                        .zip(&self.mech.v)
                        .map(|(m, v)| m * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt())
                        .sum();
                    let before = self.stored_enthalpy();
                    stages.time("shape_functions", || self.rebuild()).map_err(|e| {
                        RunError::Motion(format!(
                            "support search / LME on the moved cloud at t = {:e} s: {e}",
                            ta + h_now
                        ))
                    })?;
                    self.relumping_J += self.stored_enthalpy() - before;
                    done += h_now;
                }
                Solved::Diverged(reason) => {
                    report.halvings += 1;
                    self.state.counters.dt_halvings += 1;
                    if report.halvings > self.scene.solver.newton.max_dt_cuts {
                        return Err(RunError::Diverged { t: ta, halvings: report.halvings, reason });
                    }
                    // Every rank takes the same branch; one of them says so.
                    if self.comm.as_ref().is_none_or(|c| c.rank() == 0) {
                        eprintln!(
                            "warning: thermo-mechanical step at t = {ta:e} s: {reason}; retrying with dt = {:e} s",
                            h_now / 2.0
                        );
                    }
                    h = h_now / 2.0;
                }
            }
        }
        self.state.time = t0 + dt;
        self.state.step += 1;
        self.state.energy.stored = self.stored_enthalpy();
        self.last = report;
        // The thermal trackers (peak θ, melt depth on the moved cloud, consolidation and
        // cooling times), from the replicated state.
        let theta_p = self.point_temperatures();
        let c = &self.problem.cloud;
        let z: Vec<f64> = c.point_position.iter().map(|x| x[2]).collect();
        let over = crate::solver::driver::sources_off(&self.scene, self.laser_off_s, self.state.time);
        let q = &mut self.state.qoi;
        q.update(self.state.time, &self.state.theta, &theta_p, &z, &c.point_volume, over);
        for &t in &theta_p {
            q.point_min_temperature = q.point_min_temperature.min(t);
            q.point_max_temperature = q.point_max_temperature.max(t);
        }
        Ok(())
    }

    /// The CSF load (6.16) on the current cloud: the surface geometry of fig. 6.2
    /// ([`crate::physics::surface::surface_geometry`]) and `P_I = Σ_p N_I (−γ κ_p n_p) δ_p v_p`
    /// with the level-set-area delta by default, at the γ of time `t` (the ramp). Computed on
    /// the replicated cloud on every rank (the state is replicated), so every rank count
    /// applies the same load. Empty without surface tension.
    pub fn surface_load(&self, t: f64) -> Result<Vec<[f64; 3]>, RunError> {
        use crate::physics::surface::{csf_nodal_forces, surface_geometry, SurfaceInput};
        let Some((gamma, ramp, params)) = &self.csf else {
            return Ok(Vec::new());
        };
        let gamma =
            if t < *ramp { gamma * 0.5 * (1.0 - (std::f64::consts::PI * t / ramp).cos()) } else { *gamma };
        let (c, sf) = (&self.problem.cloud, &self.problem.shape);
        let why =
            |e: crate::physics::surface::SurfaceError| RunError::Motion(format!("surface tension: {e}"));
        let g = surface_geometry(&SurfaceInput::of(sf, c), params).map_err(why)?;
        let np = c.n_points();
        csf_nodal_forces(
            sf,
            c.n_nodes(),
            np,
            &vec![gamma; np],
            &g.kappa_csf,
            &g.point_normals,
            &g.delta,
            &c.point_volume,
        )
        .map_err(why)
    }

    /// Σ_I M_I v_I with the current lumped masses.
    pub fn momentum(&self) -> [f64; 3] {
        let mut p = [0.0; 3];
        for (m, v) in self.mass.iter().zip(&self.mech.v) {
            for a in 0..3 {
                p[a] += m * v[a];
            }
        }
        p
    }

    /// Moves the cloud by prescribed nodal displacement increments `du` over `dt` (no solve):
    /// the point update (6.23)–(6.26) and the rebuild of supports and shape functions, as
    /// after a converged step. Temperatures are kept. For prescribed motions and the
    /// kinematic patch test.
    pub fn impose_increment(&mut self, du: &[[f64; 3]], dt: f64) -> Result<(), SetupError> {
        let mut x = vec![0.0; 4 * du.len()];
        for (i, d) in du.iter().enumerate() {
            x[4 * i..4 * i + 3].copy_from_slice(d);
            x[4 * i + 3] = self.state.theta[i];
        }
        self.update(&x, dt).map_err(|e| SetupError::File { path: "point update".into(), reason: e })?;
        self.rebuild()
    }

    /// Point powers averaged over [t0, t1] at the current positions; the total [W].
    fn sources(&mut self, t0: f64, t1: f64) -> Result<f64, RunError> {
        let c = &self.problem.cloud;
        self.source
            .point_powers(t0, t1, &c.point_position, &c.point_volume, &mut self.power, &mut self.scratch)
            .map_err(RunError::Source)?;
        Ok(self.power.iter().sum())
    }

    /// Power lost through Robin surfaces at the unknowns `x` (θ every 4th entry) [W].
    fn robin_power(&self, x: &[f64]) -> f64 {
        let b = &self.problem.boundary;
        b.robin.iter().map(|&(i, a)| a * (x[4 * i as usize + 3] - b.ambient)).sum()
    }

    /// Newton on (Δu, θ) for a step of `dt` from the current state to time `t1`. On more than
    /// one rank the moved cloud is partitioned afresh (RCB of the current positions, so the
    /// points and nodes that left a part change owner), each rank assembles the rows of its
    /// owned nodes from its local points, and the converged increments are all-gathered so
    /// that every rank updates the (replicated) state identically.
    fn solve(&mut self, petsc: &Petsc, t1: f64, dt: f64, stages: &mut Stages) -> Result<Solved, RunError> {
        let nn = self.problem.cloud.n_nodes();
        // Global constraint rows and initial iterate.
        let mut xg = vec![0.0; 4 * nn];
        for i in 0..nn {
            xg[4 * i + 3] = self.state.theta[i];
        }
        let mut constrained_g = vec![false; 4 * nn];
        for fc in &self.fixed_u {
            let (i, c) = (fc.node as usize, fc.component);
            constrained_g[4 * i + c] = true;
            xg[4 * i + c] = fc.at(t1) - self.mech.u[i][c];
        }
        for &(i, t) in &self.problem.boundary.fixed {
            constrained_g[4 * i as usize + 3] = true;
            xg[4 * i as usize + 3] = t;
        }
        for i in 0..nn {
            if !(self.mass[i] > 0.0) {
                for b in 0..4 {
                    constrained_g[4 * i + b] = true;
                }
            }
        }
        let split = match &self.comm {
            Some(c) if c.size() > 1 => {
                let (l, d) = stages
                    .time("decomposition", || crate::parallel::decompose(c, &self.problem))
                    .map_err(|e| RunError::Motion(format!("partition of the moved cloud: {e}")))?;
                Some((l, d))
            }
            _ => None,
        };
        let (local, dist) = match split {
            Some((l, d)) => (Some(l), d),
            None => (None, Decomposition::serial(&self.problem)),
        };
        let lp: &Problem = local.as_ref().unwrap_or(&self.problem);
        let (ng, pg) = (&dist.node_global, &dist.point_global);
        let nl = ng.len();
        let mat = &self.problem.material;
        let pick4 = |v: &[f64]| -> Vec<f64> {
            ng.iter().flat_map(|&g| v[4 * g..4 * g + 4].iter().copied()).collect()
        };
        let mut x = pick4(&xg);
        let constrained: Vec<bool> =
            ng.iter().flat_map(|&g| constrained_g[4 * g..4 * g + 4].iter().copied()).collect();
        let mass: Vec<f64> = ng.iter().map(|&g| self.mass[g]).collect();
        let h_n: Vec<f64> = ng.iter().map(|&g| mat.enthalpy(self.state.theta[g])).collect();
        let mean_v =
            self.problem.cloud.point_volume.iter().sum::<f64>() / self.problem.cloud.n_points().max(1) as f64;
        let len = mean_v.cbrt();
        let s_u = self.solid.p_wave_modulus() * len * len;
        // The energy scale over all nodes (replicated), so every rank count uses the same.
        let s_th = self
            .mass
            .iter()
            .zip(&self.state.theta)
            .map(|(m, &t)| (m * mat.enthalpy(t)).abs())
            .fold(0.0, f64::max)
            .max(f64::MIN_POSITIVE);
        let target = x.clone();
        let mut local_of = vec![usize::MAX; nn];
        for (l, &g) in ng.iter().enumerate() {
            local_of[g] = l;
        }
        let walls: Vec<(usize, [f64; 3], f64)> = self
            .walls
            .iter()
            .filter_map(|&(g, n, e)| {
                let l = local_of[g as usize];
                (l < dist.n_owned_nodes()).then_some((l, n, e))
            })
            .collect();
        let mut step = TmStep {
            walls,
            u_n: ng.iter().map(|&g| self.mech.u[g]).collect(),
            p: lp,
            law: match &self.model {
                None => Law::Elastic(&self.solid),
                Some(m) => {
                    Law::Full { model: m, history: pg.iter().map(|&p| self.mech.history[p]).collect() }
                }
            },
            f_n: pg.iter().map(|&p| Matrix3::from_row_slice(&self.mech.f[p])).collect(),
            mass,
            v_n: ng.iter().map(|&g| self.mech.v[g]).collect(),
            a_n: ng.iter().map(|&g| self.mech.a[g]).collect(),
            h_n,
            newmark: self.params.inertia.then(|| Newmark::trapezoidal(dt)),
            dt,
            power: pg.iter().map(|&p| self.power[p]).collect(),
            gravity: self.params.gravity_m_s2,
            load: if self.csf_load.is_empty() {
                Vec::new()
            } else {
                ng.iter().map(|&g| self.csf_load[g]).collect()
            },
            eps_s: self.params.stabilization_N,
            constrained,
            target,
            s_u,
            s_th,
            len,
            n_owned: dist.n_owned_nodes(),
            rows: dist.dofs.rows.clone(),
            x: Vec::new(),
            bad: None,
            entries: Vec::new(),
            fixed_heat: 0.0,
        };
        debug_assert_eq!(x.len(), 4 * nl);
        let mut ws = LinearWorkspace::new(petsc);
        let mut mallocs = self.assembly_mallocs;
        let clock = std::time::Instant::now();
        let outcome = crate::solver::newton::solve(
            &mut ws,
            &dist,
            &mut step,
            &mut x,
            1.0,
            &self.scene.solver.newton,
            "tm_",
            &mut mallocs,
        )?;
        self.assembly_mallocs = dist.gather_u64(mallocs).into_iter().max().unwrap_or(0);
        let (NewtonOutcome::Converged(r) | NewtonOutcome::Diverged { report: r, .. }) = &outcome;
        let halo = dist.take_halo_time();
        stages.add("ksp", r.ksp);
        stages.add("halo_exchange", halo);
        stages.add("assembly", clock.elapsed().saturating_sub(r.ksp + halo));
        Ok(match outcome {
            NewtonOutcome::Converged(r) => {
                // The converged residual was the last one evaluated.
                let fixed_heat = dist.sum(step.fixed_heat);
                let x = if dist.is_distributed() {
                    stages.time("halo_exchange", || gather_owned(&dist, &x, nn))?
                } else {
                    x
                };
                Solved::Converged {
                    x,
                    newton: r.iterations,
                    ksp: r.ksp_iterations,
                    history: r.history,
                    fixed_heat,
                }
            }
            NewtonOutcome::Diverged { reason, .. } => Solved::Diverged(reason),
        })
    }

    /// The point update (6.23)–(6.26) and the nodal update (positions, Newmark v and a, θ)
    /// from the converged increments `x`; under `"full"` the history and stress of every
    /// point are committed here (and only here: Newton's iterates commit nothing).
    fn update(&mut self, x: &[f64], dt: f64) -> Result<(), String> {
        let nn = self.problem.cloud.n_nodes();
        let sf = &self.problem.shape;
        if let Some(m) = &self.model {
            // The accepted step's constitutive update, from the same (F_n, ΔF, θ_p) as the
            // converged residual.
            let (f, hist, gid) = (&self.mech.f, &self.mech.history, &self.problem.cloud.point_gid);
            let out: Vec<Result<cm::PointUpdate, String>> = (0..sf.n_points())
                .into_par_iter()
                .with_min_len(64)
                .map(|p| {
                    let (df, th, _) = point_kinematics(sf, p, x);
                    cm::point_update(m, &hist[p], &Matrix3::from_row_slice(&f[p]), &df, th, dt)
                        .map_err(|e| format!("material point {}: {e}", gid[p]))
                })
                .collect();
            for (p, u) in out.into_iter().enumerate() {
                let u = u?;
                self.mech.history[p] = u.history;
                self.mech.tau[p] = row_major(&u.tau);
            }
        }
        let cloud = &mut self.problem.cloud;
        for p in 0..cloud.n_points() {
            let (df, _, _) = point_kinematics(sf, p, x);
            let mut dxp = [0.0; 3];
            for e in sf.range(p) {
                let i = sf.supports.nodes[e] as usize;
                for a in 0..3 {
                    dxp[a] += sf.n[e] * x[4 * i + a];
                }
            }
            let f = df * Matrix3::<f64>::from_row_slice(&self.mech.f[p]);
            for a in 0..3 {
                for b in 0..3 {
                    self.mech.f[p][3 * a + b] = f[(a, b)];
                }
                cloud.point_position[p][a] += dxp[a];
            }
            cloud.point_volume[p] *= df.determinant();
        }
        let nm = Newmark::trapezoidal(dt);
        for i in 0..nn {
            for a in 0..3 {
                let du = x[4 * i + a];
                let (v, acc) = (self.mech.v[i][a], self.mech.a[i][a]);
                let (v_new, a_new) = if self.params.inertia {
                    let a_new = nm.acceleration(du, v, acc);
                    (nm.velocity(v, acc, a_new), a_new)
                } else {
                    (du / dt, 0.0)
                };
                self.mech.v[i][a] = v_new;
                self.mech.a[i][a] = a_new;
                self.mech.u[i][a] += du;
                cloud.node_position[i][a] += du;
            }
            self.state.theta[i] = x[4 * i + 3];
        }
        Ok(())
    }

    /// Rebuild what derives from positions: supports from the previous ones (6.36), LME shape
    /// functions warm-started from λ, influence domains, lumped masses.
    fn rebuild(&mut self) -> Result<(), SetupError> {
        let mut params = crate::setup::shape_params(&self.scene);
        params.search.volume_margin = crate::discretization::MOVED_CLOUD_VOLUME_MARGIN;
        let c = &self.problem.cloud;
        let old = &self.problem.shape;
        let shape = compute_shape_functions(
            &c.node_position,
            &c.node_gid,
            &c.point_position,
            &c.point_volume,
            &c.point_gid,
            &old.supports,
            Some(&old.lambda),
            &params,
        )?;
        self.rebuild_enlargements += shape.enlargements.iter().map(|&e| e as u64).sum::<u64>();
        self.problem.influence = Influence::build(&shape, &c.point_gid, c.n_nodes());
        self.problem.shape = shape;
        let old_mass = std::mem::take(&mut self.mass);
        self.mass = self.lumped_mass();
        // Re-lumping changes M_I; the nodal momentum M_I v_I and inertial force M_I a_I are
        // carried over instead of v_I and a_I, so that Σ M v is conserved across the rebuild
        // and Σ M a_n stays the net external force the next Newmark step starts from.
        if self.params.inertia {
            for i in 0..self.mass.len() {
                let (m0, m1) = (old_mass[i], self.mass[i]);
                if m0 > 0.0 && m1 > 0.0 {
                    let r = m0 / m1;
                    for a in 0..3 {
                        self.mech.v[i][a] *= r;
                        self.mech.a[i][a] *= r;
                    }
                }
            }
        }
        Ok(())
    }

    /// Quantities of interest of the current state.
    pub fn qoi(&self) -> TmQoi {
        let c = &self.problem.cloud;
        let mut q = TmQoi {
            min_det_f: f64::INFINITY,
            theta_min_K: f64::INFINITY,
            theta_max_K: f64::NEG_INFINITY,
            ..Default::default()
        };
        for (i, u) in self.mech.u.iter().enumerate() {
            q.max_displacement_m = q.max_displacement_m.max((u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt());
            let v = self.mech.v[i];
            for a in 0..3 {
                q.momentum[a] += self.mass[i] * v[a];
            }
            q.kinetic_J += 0.5 * self.mass[i] * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
            q.theta_min_K = q.theta_min_K.min(self.state.theta[i]);
            q.theta_max_K = q.theta_max_K.max(self.state.theta[i]);
        }
        let theta_p = self.point_temperatures();
        let (mut vol, mut vol0, mut pv) = (0.0, 0.0, 0.0);
        for p in 0..c.n_points() {
            let f = Matrix3::from_row_slice(&self.mech.f[p]);
            let j = f.determinant();
            q.min_det_f = q.min_det_f.min(j);
            vol += c.point_volume[p];
            vol0 += self.volume0[p];
            if let Some(m) = &self.model {
                let sig = Matrix3::from_row_slice(&self.mech.tau[p]) / j;
                let (pr, vm) = pressure_and_von_mises(&sig);
                q.max_von_mises_Pa = q.max_von_mises_Pa.max(vm);
                pv += pr * c.point_volume[p];
                let h = &self.mech.history[p];
                q.elastic_J += self.volume0[p] * full_energy_density(m, h, &f, theta_p[p]);
                let cq = q.constitutive.get_or_insert_with(Default::default);
                cq.plastic_strain_m3 += h.alpha * self.volume0[p];
                cq.max_plastic_strain = cq.max_plastic_strain.max(h.alpha);
                cq.phase_fraction[h.phase.code() as usize] += c.point_volume[p];
                if matches!(h.phase, cm::Phase::Liquid | cm::Phase::Vapor) {
                    cq.liquid_max_von_mises_Pa = cq.liquid_max_von_mises_Pa.max(vm);
                }
                if h.resolidified {
                    cq.resolidified_fraction += c.point_volume[p];
                }
            } else if let Some(sig) = cauchy_stress(&self.solid, &f, theta_p[p]) {
                let (pr, vm) = pressure_and_von_mises(&sig);
                q.max_von_mises_Pa = q.max_von_mises_Pa.max(vm);
                pv += pr * c.point_volume[p];
                q.elastic_J += self.volume0[p] * elastic_energy_density(&self.solid, &f, theta_p[p]);
            }
        }
        if let Some(cq) = &mut q.constitutive {
            cq.phase_fraction.iter_mut().for_each(|v| *v /= vol);
            cq.resolidified_fraction /= vol;
        }
        for &(i, n, eps) in &self.walls {
            let g: f64 = (0..3).map(|c| self.mech.u[i as usize][c] * n[c]).sum();
            for c in 0..3 {
                q.wall_force_N[c] += eps * g * n[c];
            }
        }
        q.volume_ratio = vol / vol0;
        q.mean_pressure_Pa = pv / vol;
        q
    }

    /// u and θ interpolated at a point `x` in space: Σ N_I(x) u_I, Σ N_I(x) θ_I with LME
    /// shape functions (6.38)–(6.41) at x on the support of the nearest material point
    /// (h = 2 × the distance to its nearest node, β = γ_LME / h², as at the points). `None`
    /// when x is outside that support's hull (LME has no solution there).
    pub fn probe(&self, x: &[f64; 3]) -> Option<([f64; 3], f64)> {
        let c = &self.problem.cloud;
        let w = crate::discretization::probe_weights(
            &c.node_position,
            &c.point_position,
            &self.problem.shape.supports,
            self.scene.discretization.gamma_lme,
            x,
        )?;
        let (mut u, mut t) = ([0.0; 3], 0.0);
        for &(i, n) in &w {
            for a in 0..3 {
                u[a] += n * self.mech.u[i as usize][a];
            }
            t += n * self.state.theta[i as usize];
        }
        Some((u, t))
    }

    /// θ_p = Σ N_I θ_I at the current points.
    pub fn point_temperatures(&self) -> Vec<f64> {
        let sf = &self.problem.shape;
        (0..sf.n_points())
            .map(|p| sf.range(p).map(|e| sf.n[e] * self.state.theta[sf.supports.nodes[e] as usize]).sum())
            .collect()
    }

    /// Per point: det F, pressure and von Mises stress (Cauchy).
    pub fn point_stress_fields(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let th = self.point_temperatures();
        let n = self.mech.f.len();
        let (mut j, mut p, mut vm) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
        for (k, f) in self.mech.f.iter().enumerate() {
            let f = Matrix3::from_row_slice(f);
            j.push(f.determinant());
            let sig = if self.model.is_some() {
                Some(Matrix3::from_row_slice(&self.mech.tau[k]) / f.determinant())
            } else {
                cauchy_stress(&self.solid, &f, th[k])
            };
            let (pr, v) = sig.map_or((f64::NAN, f64::NAN), |s| pressure_and_von_mises(&s));
            p.push(pr);
            vm.push(v);
        }
        (j, p, vm)
    }

    /// Cauchy stress of point `p` (row-major), `None` if it is inverted.
    pub fn point_stress(&self, p: usize) -> Option<Matrix3<f64>> {
        if self.model.is_some() {
            let f = Matrix3::from_row_slice(&self.mech.f[p]);
            return Some(Matrix3::from_row_slice(&self.mech.tau[p]) / f.determinant());
        }
        let sf = &self.problem.shape;
        let th: f64 = sf.range(p).map(|e| sf.n[e] * self.state.theta[sf.supports.nodes[e] as usize]).sum();
        cauchy_stress(&self.solid, &Matrix3::from_row_slice(&self.mech.f[p]), th)
    }

    /// The system of a step `dt` from the current state with no constrained rows (tests).
    fn test_step(&self, dt: f64) -> TmStep<'_> {
        let nn = self.problem.cloud.n_nodes();
        let mat = &self.problem.material;
        let mean_v =
            self.problem.cloud.point_volume.iter().sum::<f64>() / self.problem.cloud.n_points().max(1) as f64;
        let len = mean_v.cbrt();
        TmStep {
            walls: self.walls.iter().map(|&(g, n, e)| (g as usize, n, e)).collect(),
            u_n: self.mech.u.clone(),
            p: &self.problem,
            law: match &self.model {
                None => Law::Elastic(&self.solid),
                Some(m) => Law::Full { model: m, history: self.mech.history.clone() },
            },
            f_n: Vec::new(),
            mass: self.mass.clone(),
            v_n: self.mech.v.clone(),
            a_n: self.mech.a.clone(),
            h_n: self.state.theta.iter().map(|&t| mat.enthalpy(t)).collect(),
            newmark: self.params.inertia.then(|| Newmark::trapezoidal(dt)),
            dt,
            power: self.power.clone(),
            gravity: self.params.gravity_m_s2,
            load: self.csf_load.clone(),
            eps_s: self.params.stabilization_N,
            constrained: vec![false; 4 * nn],
            target: vec![0.0; 4 * nn],
            s_u: self.solid.p_wave_modulus() * len * len,
            s_th: 1.0,
            len,
            n_owned: nn,
            rows: (0..nn as u64).collect(),
            x: Vec::new(),
            bad: None,
            entries: Vec::new(),
            fixed_heat: 0.0,
        }
        .with_f_n(&self.mech.f)
    }

    /// The scaled residual at increments `x` (Δu_x, Δu_y, Δu_z, θ per node) of a step `dt`
    /// from the current state, with no constrained rows: for tests of the tangent.
    pub fn residual_for_test(&self, dt: f64, x: &[f64]) -> Result<Vec<f64>, SystemError> {
        let mut f = vec![0.0; x.len()];
        self.test_step(dt).residual(x, &mut f)?;
        Ok(f)
    }

    /// The assembled tangent of [`Self::residual_for_test`] at `x`, as a dense row-major
    /// matrix (columns by `MatMult` with unit vectors).
    pub fn tangent_for_test(&self, petsc: &Petsc, dt: f64, x: &[f64]) -> Result<Vec<f64>, SystemError> {
        let nn = self.problem.cloud.n_nodes();
        let mut step = self.test_step(dt);
        let mut f = vec![0.0; x.len()];
        step.residual(x, &mut f)?;
        let dist = Decomposition::serial(&self.problem);
        let comm = dist.comm();
        let mut a = Mat::new_square(
            petsc,
            &comm,
            crate::petsc::MatKind::Baij(4),
            nn,
            &dist.prealloc.d_nnz,
            &dist.prealloc.o_nnz,
        )?;
        step.jacobian(&mut a)?;
        a.assemble()?;
        let n = 4 * nn;
        let mut dense = vec![0.0; n * n];
        let mut e = crate::petsc::Vector::new(petsc, &comm, n)?;
        let mut col = e.duplicate()?;
        let mut unit = vec![0.0; n];
        for j in 0..n {
            unit[j] = 1.0;
            e.set_local(&unit)?;
            unit[j] = 0.0;
            a.mult(&e, &mut col)?;
            for (i, v) in col.to_local()?.into_iter().enumerate() {
                dense[i * n + j] = v;
            }
        }
        Ok(dense)
    }

    /// The state to checkpoint: the thermal columns (current positions and volumes) and the
    /// mechanical ones, with the supports, N, ∇N and λ of the moved cloud.
    pub fn save(&self) -> (crate::solver::driver::ThermalState, crate::solver::checkpoint::MechanicsState) {
        let c = &self.problem.cloud;
        let sf = &self.problem.shape;
        let thermal = crate::solver::driver::ThermalState {
            node_gid: c.node_gid.clone(),
            node_position: c.node_position.clone(),
            theta: self.state.theta.clone(),
            point_gid: c.point_gid.clone(),
            point_position: c.point_position.clone(),
            point_volume: c.point_volume.clone(),
            point_mass: c.point_mass.clone(),
            time: self.state.time,
            step: self.state.step,
            energy: self.state.energy,
            qoi: self.state.qoi.clone(),
            counters: self.state.counters,
            emitted: self.source.emitted,
            rays: None,
            surface: self.source.surface_audit,
            history: Default::default(),
        };
        let mech = crate::solver::checkpoint::MechanicsState {
            displacement: self.mech.u.clone(),
            velocity: self.mech.v.clone(),
            acceleration: self.mech.a.clone(),
            deformation_gradient: self.mech.f.clone(),
            initial_volume: self.volume0.clone(),
            lambda: sf.lambda.clone(),
            support_size: (0..sf.n_points()).map(|p| sf.range(p).len() as u64).collect(),
            support_gid: sf.node_gid.clone(),
            n: sf.n.clone(),
            grad_n: sf.grad_n.clone(),
            relumping_j: self.relumping_J,
            enlargements: self.rebuild_enlargements,
            mallocs: self.assembly_mallocs,
            newton_histogram: self.newton_histogram.iter().map(|(&k, &v)| (k as u64, v)).collect(),
            constitutive: self.model.is_some(),
            history: self.mech.history.clone(),
            tau: self.mech.tau.clone(),
        };
        (thermal, mech)
    }

    /// An empty state of the same shape as [`Self::save`]'s, for the ranks that write no rows
    /// of a checkpoint (the state is replicated; rank 0 writes it).
    pub fn save_nothing(
        &self,
    ) -> (crate::solver::driver::ThermalState, crate::solver::checkpoint::MechanicsState) {
        let (t, m) = self.save();
        let t = crate::solver::driver::ThermalState {
            node_gid: Vec::new(),
            node_position: Vec::new(),
            theta: Vec::new(),
            point_gid: Vec::new(),
            point_position: Vec::new(),
            point_volume: Vec::new(),
            point_mass: Vec::new(),
            ..t
        };
        let m = crate::solver::checkpoint::MechanicsState {
            displacement: Vec::new(),
            velocity: Vec::new(),
            acceleration: Vec::new(),
            deformation_gradient: Vec::new(),
            initial_volume: Vec::new(),
            lambda: Vec::new(),
            support_size: Vec::new(),
            support_gid: Vec::new(),
            n: Vec::new(),
            grad_n: Vec::new(),
            history: Vec::new(),
            tau: Vec::new(),
            ..m
        };
        (t, m)
    }

    /// Continues from a checkpoint of this scene: the cloud moves to the stored positions and
    /// volumes, the stored shape functions replace the initial ones, and what derives from
    /// them (influence domains, lumped masses) is rebuilt. Fails naming what does not fit.
    pub fn restore(
        &mut self,
        t: crate::solver::driver::ThermalState,
        m: crate::solver::checkpoint::MechanicsState,
    ) -> Result<(), String> {
        let c = &mut self.problem.cloud;
        if t.node_gid != c.node_gid || t.point_gid != c.point_gid {
            return Err("the stored node or point ids are not this scene's".into());
        }
        if t.point_mass != c.point_mass {
            return Err("the stored point masses are not this scene's".into());
        }
        match (self.model.is_some(), m.constitutive) {
            (true, false) => {
                return Err("it holds no constitutive history (a thermo-elastic run's checkpoint, or \
                            mechanics_state 1): physics.mechanics = \"full\" cannot continue from it"
                    .into())
            }
            (false, true) => {
                return Err("it holds the history of physics.mechanics = \"full\": a thermo-elastic \
                            scene cannot continue from it"
                    .into())
            }
            _ => {}
        }
        let np = c.n_points();
        let mut offsets = Vec::with_capacity(np + 1);
        offsets.push(0usize);
        for &k in &m.support_size {
            offsets.push(offsets.last().copied().unwrap_or(0) + k as usize);
        }
        let nodes: Vec<u32> = m
            .support_gid
            .iter()
            .map(|&g| c.node_index(g).ok_or_else(|| format!("support node {g} is not in the cloud")))
            .collect::<Result<_, _>>()?;
        c.node_position = t.node_position;
        c.point_position = t.point_position;
        c.point_volume = t.point_volume;
        self.problem.shape = crate::discretization::ShapeFunctions {
            supports: crate::discretization::Supports { offsets, nodes },
            node_gid: m.support_gid,
            n: m.n,
            grad_n: m.grad_n,
            lambda: m.lambda,
            r_p: vec![f64::NAN; np],
            beta: vec![f64::NAN; np],
            alpha_ext: vec![f64::NAN; np],
            newton_iterations: vec![0; np],
            fallback: vec![false; np],
            enlargements: vec![0; np],
            lme_retries: vec![0; np],
        };
        self.problem.influence = Influence::build(&self.problem.shape, &c.point_gid, c.n_nodes());
        self.mass = self.lumped_mass();
        self.mech = MechState {
            u: m.displacement,
            v: m.velocity,
            a: m.acceleration,
            f: m.deformation_gradient,
            history: m.history,
            tau: m.tau,
        };
        self.volume0 = m.initial_volume;
        self.state.theta = t.theta;
        self.state.time = t.time;
        self.state.step = t.step;
        self.state.energy = t.energy;
        self.state.counters = t.counters;
        // The trackers continue; the part's top, T_m and the cooling tolerance are the scene's.
        let q = &self.state.qoi;
        let (top_z, tm, cooled_within) = (q.top_z, q.melting_temperature, q.cooled_within);
        self.state.qoi = crate::diagnostics::qoi::ThermalQoi {
            top_z,
            melting_temperature: tm,
            cooled_within,
            gap_indicator: None,
            ..t.qoi
        };
        self.source.emitted = t.emitted;
        if let (Some(a), Some(b)) = (&mut self.source.surface_audit, t.surface) {
            *a = b;
        }
        self.relumping_J = m.relumping_j;
        self.rebuild_enlargements = m.enlargements;
        self.assembly_mallocs = m.mallocs;
        self.newton_histogram = m.newton_histogram.into_iter().map(|(k, v)| (k as usize, v)).collect();
        Ok(())
    }

    /// Set the temperature of every node from a function of its position (tests, studies).
    pub fn set_temperature(&mut self, f: impl Fn([f64; 3]) -> f64) {
        for (t, x) in self.state.theta.iter_mut().zip(&self.problem.cloud.node_position) {
            *t = f(*x);
        }
        let s = self.stored_enthalpy();
        self.state.energy.stored_start = s;
        self.state.energy.stored = s;
    }
}

/// Row-major copy of a 3×3 matrix.
fn row_major(a: &Matrix3<f64>) -> [f64; 9] {
    std::array::from_fn(|k| a[(k / 3, k % 3)])
}

/// ψ per reference volume of the chapter-4 model (4.9) with the history h: ½ K(θ) (ln J_e)²
/// + φ ½ μ(θ) (tr b̄_e − 3), b̄_e = J^{−2/3} F C_p⁻¹ Fᵀ, φ = 0 for liquid and vapor [J/m³].
pub fn full_energy_density(m: &ConstitutiveModel, h: &PointHistory, f: &Matrix3<f64>, theta: f64) -> f64 {
    let j = f.determinant();
    let ln_je = j.ln() - m.ln_thermal_jacobian(theta);
    let vol = 0.5 * m.bulk_modulus(theta) * ln_je * ln_je;
    if !h.phase.is_solid() {
        return vol;
    }
    let be = f * h.c_p_inv * f.transpose() * j.powf(-2.0 / 3.0);
    vol + 0.5 * m.shear_modulus(theta) * (be.trace() - 3.0)
}

/// ψ per reference volume of (4.9): ½ K (ln J_e)² + ½ μ (tr b̄ − 3) [J/m³].
pub fn elastic_energy_density(s: &ElasticSolid, f: &Matrix3<f64>, theta: f64) -> f64 {
    let j = f.determinant();
    let ln_je = j.ln() - s.ln_thermal_jacobian(theta);
    let bbar = f * f.transpose() * j.powf(-2.0 / 3.0);
    0.5 * s.bulk * ln_je * ln_je + 0.5 * s.shear * (bbar.trace() - 3.0)
}

/// Every rank's owned (Δu, θ), all-gathered into the global unknowns (4 per node, by gid).
fn gather_owned(dist: &Decomposition, x: &[f64], n_global: usize) -> Result<Vec<f64>, RunError> {
    let no = dist.n_owned_nodes();
    let mine: Vec<(u64, [f64; 4])> = (0..no)
        .map(|i| (dist.nodes.global_ids[i], [x[4 * i], x[4 * i + 1], x[4 * i + 2], x[4 * i + 3]]))
        .collect();
    let blob =
        bincode::serialize(&mine).map_err(|e| RunError::Motion(format!("gather of the increments: {e}")))?;
    let mut out = vec![f64::NAN; 4 * n_global];
    for part in dist.all_gather_bytes(blob) {
        let v: Vec<(u64, [f64; 4])> = bincode::deserialize(&part)
            .map_err(|e| RunError::Motion(format!("gather of the increments: {e}")))?;
        for (g, u) in v {
            // Node gids are the global indices (bodies concatenated in declaration order).
            out[4 * g as usize..4 * g as usize + 4].copy_from_slice(&u);
        }
    }
    if out.iter().any(|v| v.is_nan()) {
        return Err(RunError::Motion("gather of the increments: a node is owned by no rank".into()));
    }
    Ok(out)
}
