//! One Newton method for every implicit system (the thermal step now, the monolithic (u, θ)
//! step of (6.13)–(6.21) next): residual and Jacobian come from a [`NonlinearSystem`], the
//! linear solves from PETSc's KSP (options by the system's prefix), the tolerances and limits
//! from the scene's `solver.newton.*`.
//!
//! Each iteration: test convergence (‖F‖∞ against the system's scale, or the energy norm
//! |δx·F| against the first iteration's), assemble J, solve J δx = −F, then take x + α δx
//! with α = 1, halved while the backtracking line search rejects it
//! (‖F(x + α δx)‖₂ > (1 − 10⁻⁴ α) ‖F(x)‖₂). With α = 1 accepted the iterates are exactly
//! those of a plain Newton method. Every decision uses all-reduced norms, so all ranks take
//! the same branch.
//!
//! A system that says it is linear ([`NonlinearSystem::is_linear`]: F affine in x, J
//! constant) is accepted after one update — its residual after the update is the linear
//! solve's, at the KSP tolerance, and is taken as F(x) + J δx (one matrix-vector product)
//! unless the system needs its residual evaluated at the solution. When such a system also names its Jacobian
//! ([`NonlinearSystem::jacobian_key`]) and the matrix already holds the Jacobian of that key
//! (the previous step's, same Δt), the tangent is not assembled again and its preconditioner
//! is kept (`KSPSetReusePreconditioner`); a solve that fails with a kept preconditioner is
//! logged and repeated on a fresh tangent and preconditioner.

use std::time::{Duration, Instant};

use crate::parallel::Decomposition;
use crate::petsc::{Ksp, KspOutcome, Mat, Petsc, PetscError, Vector};
use crate::scene::{LineSearch, LinearSteps, Newton, PcReuse};

/// A failure of the distributed machinery under a step (not of the numerics).
#[derive(Debug, thiserror::Error)]
pub enum SystemError {
    /// A PETSc call failed.
    #[error("petsc: {0}")]
    Petsc(#[from] PetscError),
    /// A halo exchange failed.
    #[error("halo exchange: {0}")]
    Halo(#[from] meltpoint_decomposition::DecompError),
}

/// A nonlinear system F(x) = 0 over the local unknowns of one rank (owned, then ghost
/// copies); F is defined on the owned unknowns.
pub trait NonlinearSystem {
    /// F at `x` (ghost copies current) into `f` (owned unknowns). Caches what the Jacobian
    /// needs at this `x`.
    fn residual(&mut self, x: &[f64], f: &mut [f64]) -> Result<(), SystemError>;
    /// ∂F/∂x at the `x` of the last [`NonlinearSystem::residual`] call, assembled into `a`
    /// (owned rows, global numbering).
    fn jacobian(&mut self, a: &mut Mat<'_>) -> Result<(), PetscError>;
    /// Why a converged `x` is not acceptable (an unphysical root), if it is not.
    fn inadmissible(&self, x: &[f64], dist: &Decomposition) -> Option<String>;
    /// Unknowns per node (1: θ; 4: ux uy uz θ). Unknown `b` of local node `i` is `x[bs i + b]`.
    fn block_size(&self) -> usize {
        1
    }
    /// Why the last residual was not finite (e.g. an inverted material point), if known.
    fn not_finite_reason(&self) -> Option<String> {
        None
    }
    /// Whether F is affine in x, so that J does not depend on x and one Newton update solves
    /// F(x) = 0 to the KSP tolerance. Decided by the system from its terms, not by a flag.
    fn is_linear(&self) -> bool {
        false
    }
    /// Whether the caller needs [`NonlinearSystem::residual`] evaluated at the solution
    /// (caches it reads afterwards). When it does not, a linear system's residual after its
    /// update is F(x) + J δx, one matrix-vector product instead of an evaluation.
    fn needs_residual_at_solution(&self) -> bool {
        true
    }
    /// What the Jacobian's values depend on besides x: two calls with equal keys assemble the
    /// same matrix (the same on every rank). `None`: unknown, assemble every time.
    fn jacobian_key(&self) -> Option<JacobianKey> {
        None
    }
}

/// Names a Jacobian: the system it belongs to (a new discretization is a new system), the
/// time step it is taken with and a version of anything else frozen in it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JacobianKey {
    /// Identity of the system (unique in the process).
    pub system: u64,
    /// Δt, by its bits.
    pub dt_bits: u64,
    /// Version of other frozen data (0 when there is none).
    pub version: u64,
}

/// Work counts of one Newton solve.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NewtonReport {
    /// Newton updates taken.
    pub iterations: usize,
    /// Krylov iterations over all linear solves.
    pub ksp_iterations: usize,
    /// Final ‖F‖∞.
    pub residual: f64,
    /// Line-search halvings over all updates.
    pub backtracks: usize,
    /// ‖F‖∞ before each update and at the end (like `-snes_monitor`).
    pub history: Vec<f64>,
    /// Wall time in residual and Jacobian evaluation and assembly.
    pub assembly: Duration,
    /// Wall time in KSP (preconditioner set-up and solves).
    pub ksp: Duration,
    /// Tangents assembled into the matrix.
    pub tangent_assemblies: usize,
    /// Linear solves that built a new preconditioner.
    pub pc_setups: usize,
}

impl NewtonReport {
    /// Adds a later solve of the same step (counts and times summed, history appended, the
    /// final residual the later one's).
    pub fn absorb(&mut self, later: &NewtonReport) {
        self.iterations += later.iterations;
        self.ksp_iterations += later.ksp_iterations;
        self.residual = later.residual;
        self.backtracks += later.backtracks;
        self.history.extend_from_slice(&later.history);
        self.assembly += later.assembly;
        self.ksp += later.ksp;
        self.tangent_assemblies += later.tangent_assemblies;
        self.pc_setups += later.pc_setups;
    }
}

/// The linear algebra of Newton solves, kept across iterations and steps: the matrix with
/// its preallocated nonzero pattern, right-hand side and update vectors, and the KSP with its
/// preconditioner. Built at the first solve; a new discretization needs a new workspace.
pub struct LinearWorkspace<'p> {
    petsc: &'p Petsc,
    parts: Option<Parts<'p>>,
    /// The matrix holds the Jacobian of this key (a linear system's), assembled whole.
    held: Option<JacobianKey>,
    /// The preconditioner was built for a Jacobian of this system and Δt (`None` inside: a
    /// system without key); `None`: no preconditioner yet.
    pc_for: Option<Option<(u64, u64)>>,
}

struct Parts<'p> {
    rows: usize,
    block: usize,
    a: Mat<'p>,
    b: Vector<'p>,
    x: Vector<'p>,
    ksp: Ksp<'p>,
}

impl<'p> LinearWorkspace<'p> {
    /// An empty workspace over `petsc`.
    pub fn new(petsc: &'p Petsc) -> Self {
        Self { petsc, parts: None, held: None, pc_for: None }
    }

    /// The parts for `dist`'s owned nodes with `block` unknowns each (AIJ for 1, BAIJ with
    /// that block size otherwise; the preallocation is the node pattern, in blocks).
    fn parts(
        &mut self,
        dist: &Decomposition,
        params: &Newton,
        prefix: &str,
        block: usize,
    ) -> Result<&mut Parts<'p>, PetscError> {
        let no = dist.n_owned_nodes();
        if self.parts.as_ref().is_none_or(|p| p.rows != no || p.block != block) {
            let comm = dist.comm();
            let pre = &dist.prealloc;
            // Blocked systems are BAIJ unless `-<prefix>mat_type aij` asks for scalar rows (GAMG
            // and SuperLU_DIST take AIJ only).
            let kind = match (block, self.petsc.option_string(prefix, "mat_type")?.as_deref()) {
                (1, _) => crate::petsc::MatKind::Aij,
                (b, Some("aij" | "mpiaij" | "seqaij")) => crate::petsc::MatKind::AijBlocks(b),
                (b, _) => crate::petsc::MatKind::Baij(b),
            };
            let a = Mat::new_square(self.petsc, &comm, kind, no, &pre.d_nnz, &pre.o_nnz)?;
            let b = Vector::new(self.petsc, &comm, no * block)?;
            let x = b.duplicate()?;
            let mut ksp = Ksp::new(self.petsc, &comm, &a, prefix)?;
            ksp.set_tolerances(params.ksp_rtol, 1e-300, params.ksp_max_iterations as usize)?;
            self.parts = Some(Parts { rows: no, block, a, b, x, ksp });
            self.held = None;
            self.pc_for = None;
        }
        Ok(self.parts.as_mut().expect("built above"))
    }
}

/// How a Newton solve ended.
#[derive(Debug, Clone, PartialEq)]
pub enum NewtonOutcome {
    /// Converged; `x` holds the solution.
    Converged(NewtonReport),
    /// Did not converge (`x` unchanged); the caller cuts the step.
    Diverged {
        /// Why.
        reason: String,
        /// The work done before giving up.
        report: NewtonReport,
    },
}

impl NewtonOutcome {
    /// The same outcome with `report` in place of its own.
    pub fn with_report(self, report: NewtonReport) -> Self {
        match self {
            Self::Converged(_) => Self::Converged(report),
            Self::Diverged { reason, .. } => Self::Diverged { reason, report },
        }
    }
}

/// Solves F(x) = 0 from the initial iterate `x` (local unknowns, ghosts current). `scale` is
/// the magnitude ‖F‖∞ is measured against; `prefix` the KSP options prefix. On convergence
/// `x` holds the solution (ghosts forwarded); otherwise it is unchanged.
#[allow(clippy::too_many_arguments)]
pub fn solve<S: NonlinearSystem>(
    ws: &mut LinearWorkspace<'_>,
    dist: &Decomposition,
    system: &mut S,
    x: &mut [f64],
    scale: f64,
    params: &Newton,
    prefix: &str,
    mallocs: &mut u64,
) -> Result<NewtonOutcome, SystemError> {
    let bs = system.block_size();
    let no = dist.n_owned_nodes() * bs;
    ws.parts(dist, params, prefix, bs)?;
    let LinearWorkspace { parts, held, pc_for, .. } = ws;
    let Parts { a, b, x: dxv, ksp, .. } = parts.as_mut().expect("built above");
    let linear = system.is_linear() && params.linear_steps != LinearSteps::Newton;
    let key = system.jacobian_key();
    // The key under which the matrix may be kept for a later step (a linear system's only).
    let hold = if linear && params.linear_steps == LinearSteps::Reuse { key } else { None };
    let context = key.map(|k| (k.system, k.dt_bits));
    // F(x + δx) = F(x) + J δx for an affine F.
    let affine = linear && !dist.any(system.needs_residual_at_solution());
    let mut th = x.to_vec();
    let mut f = vec![0.0; no];
    let mut report = NewtonReport::default();
    let clock = Instant::now();
    system.residual(&th, &mut f)?;
    report.assembly += clock.elapsed();
    let mut fmax = dist.max(inf_norm(&f));
    let search = params.line_search == LineSearch::Backtrack;
    let mut f2 = if search { dist.sum(sq_norm(&f)).sqrt() } else { 0.0 };
    let (mut e_first, mut e_last) = (0.0f64, f64::INFINITY);
    let mut trial = th.clone();
    let mut f_trial = vec![0.0; no];
    for it in 1..=params.max_iterations as usize {
        if !fmax.is_finite() {
            let why = system.not_finite_reason().map(|w| format!(": {w}")).unwrap_or_default();
            return Ok(NewtonOutcome::Diverged {
                reason: format!("residual not finite at Newton iteration {it}{why}"),
                report,
            });
        }
        report.history.push(fmax);
        let energy_ok = params.energy_rtol > 0.0 && e_last <= params.energy_rtol * e_first;
        if it > 1 && (fmax <= params.rtol * scale || energy_ok || linear) {
            if let Some(why) = system.inadmissible(&th, dist) {
                return Ok(NewtonOutcome::Diverged { reason: why, report });
            }
            x.copy_from_slice(&th);
            report.residual = fmax;
            return Ok(NewtonOutcome::Converged(report));
        }
        let clock = Instant::now();
        // A linear system's tangent is kept while its key is the one in the matrix (on every
        // rank); otherwise assembled.
        let kept = hold.is_some() && !dist.any(*held != hold);
        let mut assemble = |a: &mut Mat<'_>, report: &mut NewtonReport| -> Result<(), SystemError> {
            *held = None;
            a.zero()?;
            system.jacobian(a)?;
            a.assemble()?;
            *mallocs = (*mallocs).max(a.assembly_mallocs()?);
            *held = hold;
            report.tangent_assemblies += 1;
            Ok(())
        };
        if !kept {
            assemble(a, &mut report)?;
        }
        let rhs: Vec<f64> = f.iter().map(|v| -v).collect();
        b.set_local(&rhs)?;
        report.assembly += clock.elapsed();
        let clock = Instant::now();
        // A kept tangent keeps its preconditioner. Otherwise, as asked: the step's first
        // tangent's serves its later iterations ("step"), or the last one built for this
        // system and Δt serves on ("run").
        let reuse = kept
            || match params.reuse_preconditioner {
                PcReuse::Never => false,
                PcReuse::Step => it > 1,
                PcReuse::Run => !dist.any(*pc_for != Some(context)),
            };
        ksp.set_reuse_preconditioner(reuse)?;
        if !kept {
            ksp.set_operators(a)?;
        }
        let mut outcome = ksp.solve(b, dxv)?;
        if !reuse {
            report.pc_setups += 1;
            *pc_for = Some(context);
        }
        report.ksp += clock.elapsed();
        if let (true, KspOutcome::Diverged { reason, .. }) = (reuse, &outcome) {
            // A solve that fails with a kept preconditioner is repeated with a fresh one (and,
            // for a kept tangent, a fresh tangent: PETSc rebuilds only for a changed matrix).
            if dist.rank == 0 {
                eprintln!(
                    "note: KSP diverged (reason {reason}) with a kept preconditioner at Newton iteration {it}; rebuilding it"
                );
            }
            if kept {
                let clock = Instant::now();
                assemble(a, &mut report)?;
                report.assembly += clock.elapsed();
            }
            let clock = Instant::now();
            ksp.set_reuse_preconditioner(false)?;
            ksp.set_operators(a)?;
            outcome = ksp.solve(b, dxv)?;
            report.pc_setups += 1;
            *pc_for = Some(context);
            report.ksp += clock.elapsed();
        }
        match outcome {
            KspOutcome::Converged { iterations, .. } => report.ksp_iterations += iterations,
            KspOutcome::Diverged { reason, iterations } => {
                return Ok(NewtonOutcome::Diverged {
                    reason: format!(
                    "KSP diverged (reason {reason}) after {iterations} iterations at Newton iteration {it}"
                ),
                    report,
                })
            }
        }
        let dx = dxv.to_local()?;
        // |δx·F|, the energy norm of this update (the seed's convergence measure).
        let e = dist.sum(dx.iter().zip(&f).map(|(d, r)| d * r).sum::<f64>()).abs();
        if it == 1 {
            e_first = e;
        }
        e_last = e;
        let mut alpha = 1.0;
        let mut halvings = 0u32;
        loop {
            trial.copy_from_slice(&th);
            for i in 0..no {
                trial[i] += alpha * dx[i];
            }
            dist.forward_width(&mut trial, bs)?;
            let clock = Instant::now();
            if affine && alpha == 1.0 {
                a.mult(dxv, b)?;
                let jdx = b.to_local()?;
                for ((ft, fv), j) in f_trial.iter_mut().zip(&f).zip(&jdx) {
                    *ft = fv + j;
                }
            } else {
                system.residual(&trial, &mut f_trial)?;
            }
            report.assembly += clock.elapsed();
            if !search {
                break;
            }
            let t2 = dist.sum(sq_norm(&f_trial)).sqrt();
            if t2 <= (1.0 - 1e-4 * alpha) * f2 || halvings >= params.line_search_max_halvings {
                f2 = t2;
                break;
            }
            halvings += 1;
            alpha *= 0.5;
        }
        report.backtracks += halvings as usize;
        report.iterations = it;
        std::mem::swap(&mut th, &mut trial);
        std::mem::swap(&mut f, &mut f_trial);
        fmax = dist.max(inf_norm(&f));
    }
    Ok(NewtonOutcome::Diverged {
        reason: format!("Newton did not converge in {} iterations", params.max_iterations),
        report,
    })
}

/// max |v|, +∞ when a value is not finite.
fn inf_norm(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| if x.is_finite() { m.max(x.abs()) } else { f64::INFINITY })
}

/// Σ v².
fn sq_norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum()
}
