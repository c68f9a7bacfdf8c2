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

use std::time::{Duration, Instant};

use crate::parallel::Decomposition;
use crate::petsc::{Ksp, KspOutcome, Mat, Petsc, PetscError, Vector};
use crate::scene::{LineSearch, Newton};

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
    }
}

/// The linear algebra of Newton solves, kept across iterations and steps: the matrix with
/// its preallocated nonzero pattern, right-hand side and update vectors, and the KSP with its
/// preconditioner. Built at the first solve; a new discretization needs a new workspace.
pub struct LinearWorkspace<'p> {
    petsc: &'p Petsc,
    parts: Option<Parts<'p>>,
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
        Self { petsc, parts: None }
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
    let Parts { a, b, x: dxv, ksp, .. } = ws.parts(dist, params, prefix, bs)?;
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
        if it > 1 && (fmax <= params.rtol * scale || energy_ok) {
            if let Some(why) = system.inadmissible(&th, dist) {
                return Ok(NewtonOutcome::Diverged { reason: why, report });
            }
            x.copy_from_slice(&th);
            report.residual = fmax;
            return Ok(NewtonOutcome::Converged(report));
        }
        let clock = Instant::now();
        a.zero()?;
        system.jacobian(a)?;
        a.assemble()?;
        *mallocs = (*mallocs).max(a.assembly_mallocs()?);
        let rhs: Vec<f64> = f.iter().map(|v| -v).collect();
        b.set_local(&rhs)?;
        report.assembly += clock.elapsed();
        let clock = Instant::now();
        // The preconditioner of the step's first tangent serves its later iterations when
        // asked; a solve that fails with a reused preconditioner is retried with a fresh one.
        let reuse = params.reuse_preconditioner && it > 1;
        ksp.set_reuse_preconditioner(reuse)?;
        ksp.set_operators(a)?;
        let mut outcome = ksp.solve(b, dxv)?;
        if reuse && matches!(outcome, KspOutcome::Diverged { .. }) {
            ksp.set_reuse_preconditioner(false)?;
            ksp.set_operators(a)?;
            outcome = ksp.solve(b, dxv)?;
        }
        report.ksp += clock.elapsed();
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
            system.residual(&trial, &mut f_trial)?;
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
