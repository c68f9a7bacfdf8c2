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
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::diagnostics::stages::Stages;
use crate::discretization::compute_shape_functions;
use crate::parallel::Decomposition;
use crate::petsc::{Mat, Petsc, PetscError};
use crate::physics::mechanics::{
    cauchy_stress, point_response, point_tangent, pressure_and_von_mises, stabilization_operator,
    ElasticSolid, Newmark,
};
use crate::physics::thermal::{Influence, CHUNK};
use crate::scene::{MechanicsParams, Scene};
use crate::setup::{Problem, SetupError};
use crate::solver::driver::RunError;
use crate::solver::newton::{LinearWorkspace, NewtonOutcome, NonlinearSystem, SystemError};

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
}

/// A thermo-elastic run on one rank.
#[allow(non_snake_case)]
pub struct TmRun {
    scene: Scene,
    /// The current discretization (positions of step n, supports and shape functions there).
    problem: Problem,
    solid: ElasticSolid,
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
}

impl TmRun {
    /// Set up over the initial discretization of `scene`.
    pub fn new(scene: &Scene, problem: Problem) -> Result<Self, TmSetupError> {
        let params = scene.mechanics.clone().ok_or(TmSetupError::NoTable)?;
        let solid = ElasticSolid::from_bulk_poisson(
            params.bulk_modulus_Pa,
            params.poisson_ratio,
            params.expansion_1_K,
            params.reference_temperature_K,
        );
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
        };
        let mut run = Self {
            scene: scene.clone(),
            volume0: problem.cloud.point_volume.clone(),
            problem,
            solid,
            params,
            state: crate::solver::driver::RunState {
                time: 0.0,
                step: 0,
                theta,
                energy: Default::default(),
                qoi: crate::diagnostics::qoi::ThermalQoi::new(top_z, mat_melt),
                counters: Default::default(),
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
        };
        run.mass = run.lumped_mass();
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

    /// The elastic solid.
    pub fn solid(&self) -> &ElasticSolid {
        &self.solid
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
        let mut report = TmStepReport::default();
        let (mut done, mut h) = (0.0, dt);
        while done < dt * (1.0 - 1e-12) {
            let h_now = h.min(dt - done);
            let ta = t0 + done;
            let input_w = stages.time("sources", || self.sources(ta, ta + h_now))?;
            match self.solve(petsc, ta + h_now, h_now, stages)? {
                Solved::Converged { x, newton, ksp, history } => {
                    report.newton.push(newton);
                    report.ksp += ksp;
                    report.history = history;
                    self.state.counters.newton_iterations += newton as u64;
                    self.state.counters.ksp_iterations += ksp as u64;
                    *self.newton_histogram.entry(newton).or_insert(0) += 1;
                    self.source.commit();
                    self.state.energy.input += h_now * input_w;
                    self.state.energy.boundary_loss += h_now * self.robin_power(&x);
                    let before = self.momentum();
                    stages.time("point_update", || self.update(&x, h_now));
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
                        RunError::Source(format!(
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
                    eprintln!(
                        "warning: thermo-elastic step at t = {ta:e} s: {reason}; retrying with dt = {:e} s",
                        h_now / 2.0
                    );
                    h = h_now / 2.0;
                }
            }
        }
        self.state.time = t0 + dt;
        self.state.step += 1;
        self.state.energy.stored = self.stored_enthalpy();
        self.last = report;
        Ok(())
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
        self.update(&x, dt);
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
                    .map_err(|e| RunError::Source(format!("partition of the moved cloud: {e}")))?;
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
            solid: &self.solid,
            f_n: pg.iter().map(|&p| Matrix3::from_row_slice(&self.mech.f[p])).collect(),
            mass,
            v_n: ng.iter().map(|&g| self.mech.v[g]).collect(),
            a_n: ng.iter().map(|&g| self.mech.a[g]).collect(),
            h_n,
            newmark: self.params.inertia.then(|| Newmark::trapezoidal(dt)),
            dt,
            power: pg.iter().map(|&p| self.power[p]).collect(),
            gravity: self.params.gravity_m_s2,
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
                let x = if dist.is_distributed() {
                    stages.time("halo_exchange", || gather_owned(&dist, &x, nn))?
                } else {
                    x
                };
                Solved::Converged { x, newton: r.iterations, ksp: r.ksp_iterations, history: r.history }
            }
            NewtonOutcome::Diverged { reason, .. } => Solved::Diverged(reason),
        })
    }

    /// The point update (6.23)–(6.26) and the nodal update (positions, Newmark v and a, θ)
    /// from the converged increments `x`.
    fn update(&mut self, x: &[f64], dt: f64) {
        let nn = self.problem.cloud.n_nodes();
        let sf = &self.problem.shape;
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
            if let Some(sig) = cauchy_stress(&self.solid, &f, theta_p[p]) {
                let (pr, vm) = pressure_and_von_mises(&sig);
                q.max_von_mises_Pa = q.max_von_mises_Pa.max(vm);
                pv += pr * c.point_volume[p];
                q.elastic_J += self.volume0[p] * elastic_energy_density(&self.solid, &f, theta_p[p]);
            }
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
        let sf = &self.problem.shape;
        let d2 = |a: &[f64; 3]| (0..3).map(|k| (a[k] - x[k]).powi(2)).sum::<f64>();
        let p = (0..c.n_points())
            .min_by(|&a, &b| d2(&c.point_position[a]).total_cmp(&d2(&c.point_position[b])))?;
        let sup = sf.supports.of(p);
        let coords: Vec<[f64; 3]> = sup.iter().map(|&i| c.node_position[i as usize]).collect();
        let r = coords.iter().map(|y| d2(y).sqrt()).fold(f64::INFINITY, f64::min);
        if !(r > 0.0) {
            // x is a node: its own values.
            let i = sup[coords.iter().position(|y| d2(y) == 0.0)?] as usize;
            return Some((self.mech.u[i], self.state.theta[i]));
        }
        let h = 2.0 * r;
        let lme = crate::discretization::LmeParams {
            gamma: self.scene.discretization.gamma_lme,
            ..Default::default()
        };
        let beta = lme.gamma / (h * h);
        let (mut n, mut grad) = (vec![0.0; sup.len()], vec![[0.0; 3]; sup.len()]);
        let mut lam = [0.0; 3];
        crate::discretization::lme_shape_functions(x, &coords, beta, h, &mut lam, &mut n, &mut grad, &lme)
            .ok()?;
        let (mut u, mut t) = ([0.0; 3], 0.0);
        for (k, &i) in sup.iter().enumerate() {
            for a in 0..3 {
                u[a] += n[k] * self.mech.u[i as usize][a];
            }
            t += n[k] * self.state.theta[i as usize];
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
            let (pr, v) = cauchy_stress(&self.solid, &f, th[k])
                .map_or((f64::NAN, f64::NAN), |s| pressure_and_von_mises(&s));
            p.push(pr);
            vm.push(v);
        }
        (j, p, vm)
    }

    /// Cauchy stress of point `p` (row-major), `None` if it is inverted.
    pub fn point_stress(&self, p: usize) -> Option<Matrix3<f64>> {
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
            solid: &self.solid,
            f_n: Vec::new(),
            mass: self.mass.clone(),
            v_n: self.mech.v.clone(),
            a_n: self.mech.a.clone(),
            h_n: self.state.theta.iter().map(|&t| mat.enthalpy(t)).collect(),
            newmark: self.params.inertia.then(|| Newmark::trapezoidal(dt)),
            dt,
            power: self.power.clone(),
            gravity: self.params.gravity_m_s2,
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
        self.mech =
            MechState { u: m.displacement, v: m.velocity, a: m.acceleration, f: m.deformation_gradient };
        self.volume0 = m.initial_volume;
        self.state.theta = t.theta;
        self.state.time = t.time;
        self.state.step = t.step;
        self.state.energy = t.energy;
        self.state.counters = t.counters;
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
        bincode::serialize(&mine).map_err(|e| RunError::Source(format!("gather of the increments: {e}")))?;
    let mut out = vec![f64::NAN; 4 * n_global];
    for part in dist.all_gather_bytes(blob) {
        let v: Vec<(u64, [f64; 4])> = bincode::deserialize(&part)
            .map_err(|e| RunError::Source(format!("gather of the increments: {e}")))?;
        for (g, u) in v {
            // Node gids are the global indices (bodies concatenated in declaration order).
            out[4 * g as usize..4 * g as usize + 4].copy_from_slice(&u);
        }
    }
    if out.iter().any(|v| v.is_nan()) {
        return Err(RunError::Source("gather of the increments: a node is owned by no rank".into()));
    }
    Ok(out)
}

enum Solved {
    Converged { x: Vec<f64>, newton: usize, ksp: usize, history: Vec<f64> },
    Diverged(String),
}

/// One thermo-elastic step as the nonlinear system Newton solves: unknowns per node
/// (Δu_x, Δu_y, Δu_z, θ); rows scaled by `s_u` (momentum) and `s_th` (energy).
struct TmStep<'a> {
    p: &'a Problem,
    solid: &'a ElasticSolid,
    f_n: Vec<Matrix3<f64>>,
    mass: Vec<f64>,
    v_n: Vec<[f64; 3]>,
    a_n: Vec<[f64; 3]>,
    h_n: Vec<f64>,
    /// Newmark (6.20) for u; `None` = quasi-static.
    newmark: Option<Newmark>,
    dt: f64,
    power: Vec<f64>,
    gravity: [f64; 3],
    eps_s: f64,
    /// Rows held at `target` (fixed components and temperatures, nodes in no support).
    constrained: Vec<bool>,
    target: Vec<f64>,
    s_u: f64,
    s_th: f64,
    /// Length scale of the cloud (mean point volume^⅓): constrained u rows are (Δu − Δū)/L.
    len: f64,
    /// Rigid-wall entries `(local owned node, unit normal, ε_c)` (6.47).
    walls: Vec<(usize, [f64; 3], f64)>,
    /// u_n of the local nodes (the wall gap (6.48) is (u_n + Δu)·n).
    u_n: Vec<[f64; 3]>,
    /// Nodes whose rows this rank assembles (the first local ones).
    n_owned: usize,
    /// Global block row of every local node.
    rows: Vec<u64>,
    x: Vec<f64>,
    bad: Option<String>,
    entries: Vec<[f64; 4]>,
}

/// Kinematics of a point from the nodal increments: ΔF (6.25), θ_p, ∇θ_p in x_pn.
fn point_kinematics(
    sf: &crate::discretization::ShapeFunctions,
    p: usize,
    x: &[f64],
) -> (Matrix3<f64>, f64, Vector3<f64>) {
    let mut df = Matrix3::identity();
    let (mut th, mut g) = (0.0, Vector3::zeros());
    for e in sf.range(p) {
        let i = sf.supports.nodes[e] as usize;
        let gn = sf.grad_n[e];
        for a in 0..3 {
            for b in 0..3 {
                df[(a, b)] += x[4 * i + a] * gn[b];
            }
            g[a] += gn[a] * x[4 * i + 3];
        }
        th += sf.n[e] * x[4 * i + 3];
    }
    (df, th, g)
}

/// One point's dense (4n × 4n) tangent block with its global rows (−1 = not assembled here)
/// and columns.
struct PointBlock {
    rows: Vec<i32>,
    cols: Vec<i32>,
    values: Vec<f64>,
}

/// Per-thread buffers of [`TmStep::point_block`].
#[derive(Default)]
struct BlockScratch {
    xs: Vec<[f64; 3]>,
    sa: Vec<f64>,
    sw: Vec<f64>,
    a_j: Vec<[[f64; 4]; 12]>,
}

impl TmStep<'_> {
    /// The tangent block of point `p` at the last residual's iterate: internal force and
    /// conduction through the kernel's dual-number Jacobian (chain rule to the nodal
    /// (Δu, θ)), plus the stabilization's constant block. `None` when no row is assembled
    /// here or the point is inverted.
    fn point_block(&self, p: usize, s: &mut BlockScratch) -> Option<PointBlock> {
        let sf = &self.p.shape;
        let r = sf.range(p);
        let n = r.len();
        let nodes = &sf.supports.nodes[r.clone()];
        let mut rows = Vec::with_capacity(4 * n);
        let mut cols = Vec::with_capacity(4 * n);
        for &i in nodes {
            let i = i as usize;
            for c in 0..4 {
                let k = 4 * i + c;
                let global = (4 * self.rows[i] + c as u64) as i32;
                cols.push(global);
                rows.push(if self.constrained[k] || i >= self.n_owned { -1 } else { global });
            }
        }
        if rows.iter().all(|&r| r < 0) {
            return None;
        }
        let mat = &self.p.material;
        let (df, th, g) = point_kinematics(sf, p, &self.x);
        let (k, dk) = (mat.conductivity(th), mat.conductivity_slope(th));
        let (_, jac) = point_tangent(self.solid, &self.f_n[p], &df, th, &g, k, dk)?;
        let v = self.p.cloud.point_volume[p];
        // A_J[r][c]: d out_r / d (Δu_{J,c}, θ_J) through ΔF, θ_p and ∇θ_p.
        s.a_j.clear();
        for e in r.clone() {
            let gn = sf.grad_n[e];
            let mut m = [[0.0; 4]; 12];
            for (row, mr) in m.iter_mut().enumerate() {
                for c in 0..3 {
                    mr[c] = (0..3).map(|l| jac[(row, 3 * c + l)] * gn[l]).sum();
                }
                mr[3] = jac[(row, 9)] * sf.n[e] + (0..3).map(|l| jac[(row, 10 + l)] * gn[l]).sum::<f64>();
            }
            s.a_j.push(m);
        }
        let w = 4 * n;
        let mut block = vec![0.0; w * w];
        for (ii, ei) in r.clone().enumerate() {
            let gi = sf.grad_n[ei];
            for (jj, m) in s.a_j.iter().enumerate() {
                for c in 0..4 {
                    for aa in 0..3 {
                        let t: f64 = (0..3).map(|kk| gi[kk] * m[3 * aa + kk][c]).sum();
                        block[(4 * ii + aa) * w + 4 * jj + c] = v * t / self.s_u;
                    }
                    let t: f64 = (0..3).map(|kk| gi[kk] * m[9 + kk][c]).sum();
                    block[(4 * ii + 3) * w + 4 * jj + c] = self.dt * v * t / self.s_th;
                }
            }
        }
        if self.eps_s > 0.0 {
            let (mut xs, mut sa, mut sw) =
                (std::mem::take(&mut s.xs), std::mem::take(&mut s.sa), std::mem::take(&mut s.sw));
            self.stabilization(p, &mut xs, &mut sa, &mut sw);
            for jj in 0..n {
                for kk in 0..n {
                    let t: f64 = (0..n).map(|i| sw[i] * sa[i * n + jj] * sa[i * n + kk]).sum();
                    for c in 0..3 {
                        block[(4 * jj + c) * w + 4 * kk + c] += t / self.s_u;
                    }
                }
            }
            (s.xs, s.sa, s.sw) = (xs, sa, sw);
        }
        Some(PointBlock { rows, cols, values: block })
    }

    /// With the deformation gradients F_n of the points (row-major).
    fn with_f_n(mut self, f: &[[f64; 9]]) -> Self {
        self.f_n = f.iter().map(|f| Matrix3::from_row_slice(f)).collect();
        self
    }

    /// The stabilization operator of point `p` (6.33)–(6.35), into `a`, `w`.
    fn stabilization(&self, p: usize, xs: &mut Vec<[f64; 3]>, a: &mut Vec<f64>, w: &mut Vec<f64>) {
        let sf = &self.p.shape;
        let r = sf.range(p);
        xs.clear();
        xs.extend(sf.supports.nodes[r.clone()].iter().map(|&i| self.p.cloud.node_position[i as usize]));
        stabilization_operator(
            self.eps_s,
            &self.p.cloud.point_position[p],
            xs,
            &sf.n[r.clone()],
            &sf.grad_n[r],
            a,
            w,
        );
    }
}

impl NonlinearSystem for TmStep<'_> {
    fn block_size(&self) -> usize {
        4
    }

    fn residual(&mut self, x: &[f64], f: &mut [f64]) -> Result<(), SystemError> {
        let sf = &self.p.shape;
        let cloud = &self.p.cloud;
        let mat = &self.p.material;
        let mut entries = std::mem::take(&mut self.entries);
        entries.clear();
        entries.resize(sf.n.len(), [0.0; 4]);
        let np = sf.n_points();
        let offsets = &sf.supports.offsets;
        // Per-point contributions into each point's own support entries, in parallel chunks.
        let mut rest = &mut entries[..];
        let mut chunks = Vec::with_capacity(np / CHUNK + 1);
        let mut p0 = 0;
        while p0 < np {
            let p1 = (p0 + CHUNK).min(np);
            let (a, b) = std::mem::take(&mut rest).split_at_mut(offsets[p1] - offsets[p0]);
            chunks.push((p0..p1, a));
            rest = b;
            p0 = p1;
        }
        let this = &*self;
        let bad: Option<u64> = chunks
            .into_par_iter()
            .map(|(range, o)| {
                let e0 = offsets[range.start];
                let (mut xs, mut sa, mut sw) = (Vec::new(), Vec::new(), Vec::new());
                for p in range {
                    let (df, th, g) = point_kinematics(sf, p, x);
                    let k = mat.conductivity(th);
                    let Some((pk, q)) = point_response(this.solid, &this.f_n[p], &df, th, k, &g) else {
                        return Some(cloud.point_gid[p]);
                    };
                    let v = cloud.point_volume[p];
                    let (m, pw) = (cloud.point_mass[p], this.power[p]);
                    for e in sf.range(p) {
                        let gn = Vector3::from(sf.grad_n[e]);
                        let fu = pk * gn * v;
                        let o = &mut o[e - e0];
                        for a in 0..3 {
                            o[a] += fu[a] - sf.n[e] * m * this.gravity[a];
                        }
                        o[3] += this.dt * v * gn.dot(&q) - this.dt * sf.n[e] * pw;
                    }
                    if this.eps_s > 0.0 {
                        this.stabilization(p, &mut xs, &mut sa, &mut sw);
                        let r = sf.range(p);
                        let n = r.len();
                        let nodes = &sf.supports.nodes[r.clone()];
                        for i in 0..n {
                            let mut e = [0.0; 3];
                            for k in 0..n {
                                let j = nodes[k] as usize;
                                for c in 0..3 {
                                    e[c] += sa[i * n + k] * x[4 * j + c];
                                }
                            }
                            for jj in 0..n {
                                let wa = sw[i] * sa[i * n + jj];
                                for c in 0..3 {
                                    o[r.start + jj - e0][c] += wa * e[c];
                                }
                            }
                        }
                    }
                }
                None
            })
            .reduce(
                || None,
                |a, b| match (a, b) {
                    (Some(x), Some(y)) => Some(x.min(y)),
                    (a, b) => a.or(b),
                },
            );
        self.entries = entries;
        self.bad = bad.map(|g| format!("material point {g} is inverted (det ΔF or det F <= 0)"));
        if self.bad.is_some() {
            f.iter_mut().for_each(|v| *v = f64::NAN);
            return Ok(());
        }
        // Nodal sums over the influence domains in ascending point id, then the nodal terms.
        let infl = &self.p.influence;
        let b = &self.p.boundary;
        let mut robin = vec![0.0; self.mass.len()];
        for &(i, a) in &b.robin {
            robin[i as usize] += a;
        }
        // Rigid walls (6.47)–(6.48): ε_c g_I n with g_I = (u_n + Δu)·n.
        let mut wall = vec![[0.0; 3]; self.n_owned];
        for &(i, n, eps) in &self.walls {
            let g: f64 = (0..3).map(|c| (self.u_n[i][c] + x[4 * i + c]) * n[c]).sum();
            for c in 0..3 {
                wall[i][c] += eps * g * n[c];
            }
        }
        for i in 0..self.n_owned {
            let mut s = [wall[i][0], wall[i][1], wall[i][2], 0.0];
            for &e in &infl.entries[infl.offsets[i]..infl.offsets[i + 1]] {
                let v = self.entries[e as usize];
                for c in 0..4 {
                    s[c] += v[c];
                }
            }
            for c in 0..3 {
                if let Some(nm) = &self.newmark {
                    s[c] += self.mass[i] * nm.acceleration(x[4 * i + c], self.v_n[i][c], self.a_n[i][c]);
                }
            }
            s[3] += self.mass[i] * (mat.enthalpy(x[4 * i + 3]) - self.h_n[i])
                + self.dt * robin[i] * (x[4 * i + 3] - b.ambient);
            for c in 0..4 {
                let k = 4 * i + c;
                f[k] = if self.constrained[k] {
                    (x[k] - self.target[k]) / if c < 3 { self.len } else { 1000.0 }
                } else if c < 3 {
                    s[c] / self.s_u
                } else {
                    s[3] / self.s_th
                };
            }
        }
        self.x.clear();
        self.x.extend_from_slice(x);
        Ok(())
    }

    fn jacobian(&mut self, a: &mut Mat<'_>) -> Result<(), PetscError> {
        // Point blocks are computed in parallel, a wave of points at a time (bounded memory),
        // and inserted in point order, so the matrix is the same whatever the thread count.
        const WAVE: usize = 2048;
        let np = self.p.shape.n_points();
        let mut p0 = 0;
        while p0 < np {
            let p1 = (p0 + WAVE).min(np);
            let blocks: Vec<Option<PointBlock>> = (p0..p1)
                .into_par_iter()
                .with_min_len(64)
                .map_init(BlockScratch::default, |s, p| self.point_block(p, s))
                .collect();
            for b in blocks.into_iter().flatten() {
                a.add_values(&b.rows, &b.cols, &b.values)?;
            }
            p0 = p1;
        }
        for &(i, n, eps) in &self.walls {
            let idx: Vec<i32> = (0..3)
                .map(|c| if self.constrained[4 * i + c] { -1 } else { (4 * self.rows[i] + c as u64) as i32 })
                .collect();
            let vals: Vec<f64> = (0..9).map(|k| eps * n[k / 3] * n[k % 3] / self.s_u).collect();
            let cols: Vec<i32> = (0..3).map(|c| (4 * self.rows[i] + c as u64) as i32).collect();
            a.add_values(&idx, &cols, &vals)?;
        }
        let (mat, x) = (&self.p.material, &self.x);
        let b = &self.p.boundary;
        let mut robin = vec![0.0; self.mass.len()];
        for &(i, al) in &b.robin {
            robin[i as usize] += al;
        }
        for i in 0..self.n_owned {
            for c in 0..4 {
                let k = 4 * i + c;
                let g = (4 * self.rows[i] + c as u64) as i32;
                let d = if self.constrained[k] {
                    1.0 / if c < 3 { self.len } else { 1000.0 }
                } else if c < 3 {
                    self.newmark.map_or(0.0, |nm| self.mass[i] * nm.acceleration_slope()) / self.s_u
                } else {
                    (self.mass[i] * mat.apparent_capacity(x[k]) + self.dt * robin[i]) / self.s_th
                };
                if d != 0.0 {
                    a.add_values(&[g], &[g], &[d])?;
                }
            }
        }
        Ok(())
    }

    fn inadmissible(&self, _x: &[f64], _dist: &Decomposition) -> Option<String> {
        None
    }

    fn not_finite_reason(&self) -> Option<String> {
        self.bad.clone()
    }
}
