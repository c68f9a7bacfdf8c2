//! The thermal assembler and steppers: explicit forward Euler (6.9) in enthalpy form (or the
//! seed's apparent-capacity form), and implicit backward Euler solved by the one Newton method
//! ([`crate::solver::newton`]) on PETSc.
//!
//! The rate R_I(θ) and the tangent are sums of the model's terms
//! ([`crate::physics::terms`]): conduction, the point source, the surface flux, Robin,
//! radiation. The assembler adds
//! them in a fixed order (point terms per support entry, then nodal terms), applies the
//! storage term m_I (h(θ_I) − h(θ_I^n)) and the fixed values, and knows the block size (1:
//! θ per node), not the physics.
//!
//! Energy is audited every step: input (∫P dt of the sources), losses (Robin flux and the
//! flux absorbed by fixed-temperature nodes) and the exact change of the lumped nodal enthalpy
//! H_I(θ_I) = m_I h(θ_I), with m_I = Σ_p N_I(x_p) m_p.

use std::sync::Arc;

use rayon::prelude::*;

use crate::parallel::Decomposition;
use crate::petsc::{Mat, PetscError};
pub use crate::physics::boundary::ThermalBoundary;
use crate::physics::terms::{
    Conduction, PointFields, PointSource, Radiation, Robin, SurfaceFlux, ThermalTerm,
};
use crate::physics::thermal::{for_each_chunk_entries, point_fields};
use crate::scene::{CapacityForm, Newton};
use crate::setup::Problem;
pub use crate::solver::newton::SystemError;
use crate::solver::newton::{JacobianKey, LinearWorkspace, NewtonOutcome, NewtonReport, NonlinearSystem};

/// Identities of thermal systems, for [`JacobianKey::system`].
static NEXT_SYSTEM_ID: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Energy bookkeeping of one step [J].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepEnergy {
    /// Energy put in by the sources.
    pub input: f64,
    /// Energy leaving through Robin surfaces and fixed-temperature nodes.
    pub boundary_loss: f64,
    /// BDF2 only (0 for backward Euler): ΔH − input + loss of the step, the energy the
    /// two-step formula moves between steps ([`Bdf2`]); computed from θ^n, θ^{n−1} and the
    /// step's powers, not from θ^{n+1}, so the audit still checks the solve.
    pub scheme_memory: f64,
}

/// Coefficients of one variable-step BDF2 step in enthalpy form,
/// dH/dt(t_{n+1}) ≈ (a₀ H^{n+1} − a₁ H^n + a₂ H^{n−1}) / Δt_n, with ω = Δt_n / Δt_{n−1}:
/// a₀ = (1 + 2ω)/(1 + ω), a₁ = 1 + ω, a₂ = ω²/(1 + ω).
///
/// Derivation: the quadratic p through (t_{n−1}, H^{n−1}), (t_n, H^n), (t_{n+1}, H^{n+1}),
/// with τ = Δt_n, σ = Δt_{n−1}, has (Lagrange basis, differentiated at t_{n+1})
/// p'(t_{n+1}) = H^{n+1} (1/τ + 1/(τ+σ)) − H^n (τ+σ)/(τσ) + H^{n−1} τ/(σ(τ+σ)).
/// Times τ: a₀ = 1 + τ/(τ+σ) = 1 + ω/(1+ω) = (1+2ω)/(1+ω); a₁ = (τ+σ)/σ = 1 + ω;
/// a₂ = τ²/(σ(τ+σ)) = ω²/(1+ω). Checks: a₀ − a₁ + a₂ = 0 (a constant has no rate), and on
/// H = t: a₀ (t_n + τ) − a₁ t_n + a₂ (t_n − σ) = a₀ τ − a₂ σ = τ (a₀ − ω/(1+ω)) = τ, the exact
/// rate; the error is O(τ²) (the formula is exact on quadratics). ω = 1 gives 3/2, 2, 1/2.
/// The step solves the seed's balance (6.9) with this rate instead of backward Euler's
/// (H^{n+1} − H^n)/Δt: m_I (a₀ h(θ_I) − a₁ h(θ_I^n) + a₂ h(θ_I^{n−1})) − Δt_n R_I(θ) = 0, which,
/// divided by a₀, is backward Euler's system m_I (h(θ_I) − h*_I) − (Δt_n/a₀) R_I(θ) with
/// h* = (a₁ h^n − a₂ h^{n−1})/a₀: the same residual and tangent with Δt_n/a₀ for Δt and h*
/// for h(θ^n) ([`ThermalSystem::implicit_step`]). Zero-stable for ω < 1 + √2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bdf2 {
    /// a₀.
    pub a0: f64,
    /// a₁.
    pub a1: f64,
    /// a₂.
    pub a2: f64,
}

impl Bdf2 {
    /// The coefficients for Δt_n = `dt` after Δt_{n−1} = `dt_prev`.
    pub fn new(dt: f64, dt_prev: f64) -> Self {
        let w = dt / dt_prev;
        Self { a0: (1.0 + 2.0 * w) / (1.0 + w), a1: 1.0 + w, a2: w * w / (1.0 + w) }
    }
}

/// How an implicit step ended.
#[derive(Debug, Clone, PartialEq)]
pub enum StepOutcome {
    /// Converged in `newton` iterations with `ksp` Krylov iterations in all.
    Converged {
        /// Newton iterations.
        newton: usize,
        /// Krylov iterations over all Newton steps.
        ksp: usize,
        /// Final ‖F‖_∞ [J].
        residual: f64,
        /// Line-search halvings.
        backtracks: usize,
        /// ‖F‖∞ before each Newton update and at convergence.
        history: Vec<f64>,
    },
    /// Did not converge; the caller retries with a shorter step.
    Diverged {
        /// Why.
        reason: String,
    },
}

/// The nodal thermal system of one cloud: its terms, the storage term and fixed values, and
/// the assembler's scratch buffers.
pub struct ThermalSystem {
    /// The discretization the system is assembled over (this rank's part): supports, N, ∇N,
    /// influence domains, point volumes, material. Replaced by [`ThermalSystem::new`] when the
    /// cloud moves.
    disc: Arc<Problem>,
    /// Lumped nodal mass m_I (complete on owned nodes; partial on ghosts).
    pub mass: Vec<f64>,
    n_owned: usize,
    boundary: ThermalBoundary,
    is_fixed: Vec<bool>,
    /// The rate terms, in assembly order.
    terms: Vec<Box<dyn ThermalTerm>>,
    theta_p: Vec<f64>,
    grad_p: Vec<[f64; 3]>,
    /// The nodal θ `theta_p` and `grad_p` were last computed at (empty before the first), so
    /// that a second request at the same θ — the run's QoIs after a step, then the next
    /// step's rates — does not gather them again.
    fields_of: Vec<f64>,
    /// Whether `grad_p` is that of `fields_of` too (false after [`Self::point_values_at`]).
    grads_valid: bool,
    /// R_I(0) of the affine terms besides conduction, at the last [`Self::matrix_residual`].
    rate_zero: Vec<f64>,
    /// Per-node scratch (the stored-energy terms).
    node_scratch: Vec<f64>,
    entries: Vec<f64>,
    /// Take the conduction entries where θ_p and ∇θ_p are gathered for a step's QoIs
    /// ([`Self::point_fields_at_then`]; the explicit Galerkin step, [`Self::gather_conduction_ahead`]).
    ahead: bool,
    /// Whether `entries` hold the conduction entries alone at `fields_of` (the next rates then
    /// add the other point terms to them).
    conduction_ahead: bool,
    rate: Vec<f64>,
    /// Largest `MatGetInfo` malloc count of an assembled tangent (0 with exact preallocation).
    pub assembly_mallocs: u64,
    /// Wall time of implicit residual/Jacobian evaluation and assembly, not yet reported.
    pub assembly_time: std::time::Duration,
    /// Wall time of implicit KSP set-up and solves, not yet reported.
    pub ksp_time: std::time::Duration,
    /// Implicit tangents assembled and preconditioners built, not yet reported.
    pub tangent_assemblies: u64,
    /// See `tangent_assemblies`.
    pub pc_setups: u64,
    /// Whether the backward Euler system is linear in θ ([`Self::is_linear`]).
    linear: bool,
    /// Linear but for the flux-corrected conduction (whose α follows θ).
    linear_but_limiter: bool,
    /// Identity of this system (its Jacobians are not another system's).
    id: u64,
    /// Row-compressed pattern of the tangent's owned rows, built at the first implicit step.
    tangent: Option<TangentRows>,
    /// Flux-corrected conduction ([`crate::physics::limiter`]) instead of Galerkin.
    limited: bool,
    /// Zalesak's R^± of the local nodes, and the correction of the owned rows.
    r_plus: Vec<f64>,
    r_minus: Vec<f64>,
    correction: Vec<f64>,
    /// Implicit limited steps: tightening passes taken, steps that ran out of passes, and the
    /// largest bound excess (K) a step was taken with, not yet reported.
    pub limiter: LimiterStats,
}

/// What the limiter's tightening passes did ([`ThermalSystem::implicit_step`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[allow(non_snake_case)] // units are part of names
pub struct LimiterStats {
    /// Newton solves repeated with a tightened α.
    pub passes: u64,
    /// Steps taken with a bound excess above `solver.newton.limiter_tolerance_K` because
    /// `solver.newton.limiter_passes` ran out.
    pub unmet: u64,
    /// The largest bound excess a step was taken with (K).
    pub max_excess_K: f64,
}

/// The owned rows of the implicit tangent in row-compressed form: sorted global columns per
/// row, and for every (point, a, b) support pair the slot of its entry. The tangent is summed
/// here in point order and handed to PETSc one row at a time with sorted columns — the same
/// sums in the same order as adding each point's block to the matrix, without PETSc's
/// per-value column search (it was 70 % of an implicit step).
#[derive(Debug)]
struct TangentRows {
    /// Row `i`'s entries are `offsets[i]..offsets[i + 1]`.
    offsets: Vec<usize>,
    /// Global column of each entry, ascending within a row.
    cols: Vec<i32>,
    /// The diagonal entry of each row.
    diag: Vec<usize>,
    /// Point `p`'s pairs start at `pair_offsets[p]`, `len(sup p)²` of them, row-major.
    pair_offsets: Vec<usize>,
    /// Entry of each pair, `u32::MAX` where the row is not assembled here (ghost, fixed or
    /// orphan row).
    slot: Vec<u32>,
    /// Entry values of the current tangent.
    vals: Vec<f64>,
    /// The point of each support entry.
    entry_point: Vec<u32>,
    /// Local node index of each entry's column.
    col_local: Vec<u32>,
    /// A linear system's −Δt ∂R_I/∂θ_J of each entry (the tangent without the storage term,
    /// summed apart so that it carries no round-off of m_I c), and the Δt (bits) it was
    /// assembled with; empty and `None` otherwise.
    rate_vals: Vec<f64>,
    rate_dt: Option<u64>,
    /// The nodal terms' part of each owned row's diagonal, Δt Σ −∂R_I/∂θ_I (Robin), kept apart
    /// from `rate_vals` (which then hold the point terms only, rows summing to zero).
    rate_nodal: Vec<f64>,
    /// K_IJ of each entry at the last limited residual (flux correction only).
    kvals: Vec<f64>,
    /// α_IJ of each entry at the last limited residual (flux correction only).
    alpha: Vec<f64>,
}

impl ThermalSystem {
    /// Whether the conduction is flux-corrected (`physics.conduction = "limited"`).
    pub fn limited(&self) -> bool {
        self.limited
    }

    /// Whether the backward Euler system F(θ) = m (h(θ) − h(θ^n)) − Δt R(θ) is linear in θ:
    /// constant properties without latent heat (h linear, k constant), Galerkin conduction
    /// (the limiter's α follows the iterate) and only terms affine in θ (sources, surface
    /// flux, Robin; not radiation). Its tangent then depends on Δt only.
    pub fn is_linear(&self) -> bool {
        self.linear
    }

    /// Whether the system would be linear with Galerkin conduction: constant properties and
    /// affine terms, nonlinear only through the limiter.
    pub fn is_linear_but_limiter(&self) -> bool {
        self.linear_but_limiter
    }

    /// Build over a discretization (shape functions, influence domains, point volumes and
    /// masses, material, boundary sets); the first `n_owned` nodes are owned (all of them on
    /// one rank). `with_source`: the scene has a volumetric heat source (else no point source
    /// term is built); `surface_flux`: it has a laser surface flux (5.3) (nodal powers given
    /// every step by [`Self::set_nodal_sources`]).
    pub fn new(
        disc: Arc<Problem>,
        n_owned: usize,
        with_source: bool,
        surface_flux: bool,
        limited: bool,
    ) -> Self {
        let (sf, infl, point_mass, material) =
            (&disc.shape, &disc.influence, &disc.cloud.point_mass, &disc.material);
        let boundary = disc.boundary.clone();
        let n_nodes = infl.offsets.len() - 1;
        let mut mass = vec![0.0; n_nodes];
        let mut scratch = Vec::new();
        crate::physics::thermal::lump(sf, infl, point_mass, &mut scratch, &mut mass);
        let mut is_fixed = vec![false; n_nodes];
        for &(i, _) in &boundary.fixed {
            is_fixed[i as usize] = true;
        }
        let np = sf.n_points();
        let mut terms: Vec<Box<dyn ThermalTerm>> = vec![Box::new(Conduction::new(material.clone(), np))];
        if with_source {
            terms.push(Box::new(PointSource));
        }
        if surface_flux {
            terms.push(Box::new(SurfaceFlux::default()));
        }
        if !boundary.robin.is_empty() {
            terms.push(Box::new(Robin::new(boundary.robin.clone(), boundary.ambient)));
        }
        if !boundary.radiation.is_empty() {
            terms.push(Box::new(Radiation::new(boundary.radiation.clone(), boundary.ambient)));
        }
        let linear_but_limiter = disc.material.is_constant() && terms.iter().all(|t| t.is_linear());
        let linear = !limited && linear_but_limiter;
        Self {
            disc: disc.clone(),
            mass,
            n_owned,
            boundary,
            is_fixed,
            terms,
            theta_p: vec![0.0; np],
            grad_p: vec![[0.0; 3]; np],
            fields_of: Vec::new(),
            grads_valid: false,
            ahead: false,
            conduction_ahead: false,
            rate_zero: Vec::new(),
            node_scratch: Vec::new(),
            entries: vec![0.0; sf.n.len()],
            rate: vec![0.0; n_nodes],
            assembly_mallocs: 0,
            assembly_time: Default::default(),
            ksp_time: Default::default(),
            tangent_assemblies: 0,
            pc_setups: 0,
            linear,
            linear_but_limiter,
            id: NEXT_SYSTEM_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            tangent: None,
            limited,
            r_plus: vec![0.0; n_nodes],
            r_minus: vec![0.0; n_nodes],
            correction: vec![0.0; n_owned],
            limiter: LimiterStats::default(),
        }
    }

    /// True where node `i`'s row is assembled from the points (owned, not fixed, not an
    /// orphan); the other owned rows are the identity.
    fn assembles_row(&self, i: usize) -> bool {
        i < self.n_owned && !self.is_fixed[i] && self.mass[i] > 0.0
    }

    /// The row-compressed pattern of the owned rows (global numbering `rows_of`).
    fn tangent_rows(&self, rows_of: &[u64]) -> Result<TangentRows, PetscError> {
        let sf = &self.disc.shape;
        let no = self.n_owned;
        let col = |i: usize| -> Result<i32, PetscError> {
            i32::try_from(rows_of[i])
                .map_err(|_| PetscError::BadOption(format!("row {} beyond i32", rows_of[i])))
        };
        let mut per_row: Vec<Vec<i32>> =
            (0..no).map(|i| col(i).map(|c| vec![c])).collect::<Result<_, _>>()?;
        for p in 0..sf.n_points() {
            let r = sf.range(p);
            for ea in r.clone() {
                let ia = sf.supports.nodes[ea] as usize;
                if self.assembles_row(ia) {
                    for eb in r.clone() {
                        per_row[ia].push(col(sf.supports.nodes[eb] as usize)?);
                    }
                }
            }
        }
        let mut offsets = Vec::with_capacity(no + 1);
        offsets.push(0);
        let mut cols = Vec::new();
        let mut diag = Vec::with_capacity(no);
        for (i, mut c) in per_row.into_iter().enumerate() {
            c.sort_unstable();
            c.dedup();
            let d = c.binary_search(&col(i)?).expect("the diagonal is in its row");
            diag.push(cols.len() + d);
            cols.extend(c);
            offsets.push(cols.len());
        }
        let mut pair_offsets = Vec::with_capacity(sf.n_points() + 1);
        let mut slot = Vec::new();
        for p in 0..sf.n_points() {
            pair_offsets.push(slot.len());
            let r = sf.range(p);
            for ea in r.clone() {
                let ia = sf.supports.nodes[ea] as usize;
                for eb in r.clone() {
                    if self.assembles_row(ia) {
                        let c = col(sf.supports.nodes[eb] as usize)?;
                        let row = &cols[offsets[ia]..offsets[ia + 1]];
                        let k = row.binary_search(&c).expect("pattern holds every support pair");
                        slot.push((offsets[ia] + k) as u32);
                    } else {
                        slot.push(u32::MAX);
                    }
                }
            }
        }
        pair_offsets.push(slot.len());
        if cols.len() >= u32::MAX as usize {
            return Err(PetscError::BadOption(format!("{} tangent entries on one rank", cols.len())));
        }
        let vals = vec![0.0; cols.len()];
        let mut entry_point = vec![0u32; sf.supports.nodes.len()];
        for p in 0..sf.n_points() {
            for e in sf.range(p) {
                entry_point[e] = p as u32;
            }
        }
        let mut col_local = vec![0u32; cols.len()];
        for p in 0..sf.n_points() {
            let r = sf.range(p);
            let m = r.len();
            for (a, ea) in r.clone().enumerate() {
                if !self.assembles_row(sf.supports.nodes[ea] as usize) {
                    continue;
                }
                for (b, eb) in r.clone().enumerate() {
                    col_local[slot[pair_offsets[p] + a * m + b] as usize] = sf.supports.nodes[eb];
                }
            }
        }
        // Rows that are not assembled hold only their diagonal.
        for i in 0..no {
            col_local[diag[i]] = i as u32;
        }
        Ok(TangentRows {
            offsets,
            cols,
            diag,
            pair_offsets,
            slot,
            vals,
            entry_point,
            col_local,
            rate_vals: Vec::new(),
            rate_dt: None,
            rate_nodal: Vec::new(),
            kvals: Vec::new(),
            alpha: Vec::new(),
        })
    }

    /// Number of nodes.
    pub fn n_nodes(&self) -> usize {
        self.mass.len()
    }

    /// Owned nodes that lie in no support (zero lumped mass): they carry no capacity and are
    /// held.
    pub fn orphan_nodes(&self) -> usize {
        self.mass[..self.n_owned].iter().filter(|&&m| m <= 0.0).count()
    }

    /// Owned nodes.
    pub fn n_owned(&self) -> usize {
        self.n_owned
    }

    /// Apply fixed temperatures to θ.
    pub fn apply_fixed(&self, theta: &mut [f64]) {
        for &(i, t) in &self.boundary.fixed {
            theta[i as usize] = t;
        }
    }

    /// Lumped nodal enthalpy H_I = m_I h(θ_I).
    pub fn nodal_enthalpy(&self, theta: &[f64], out: &mut [f64]) {
        for ((o, &m), &t) in out.iter_mut().zip(&self.mass).zip(theta) {
            *o = m * self.disc.material.enthalpy(t);
        }
    }

    /// Total stored enthalpy Σ_I m_I h(θ_I): owned nodes in local order, then over ranks.
    /// The terms m_I h(θ_I) are evaluated in parallel, then summed in order.
    pub fn stored_energy(&mut self, theta: &[f64], dist: &Decomposition) -> f64 {
        let local = self.stored_energy_local(theta);
        dist.sum(local)
    }

    /// This rank's part of [`Self::stored_energy`] (its owned nodes), for a packed reduction.
    pub fn stored_energy_local(&mut self, theta: &[f64]) -> f64 {
        let no = self.n_owned;
        let material = &self.disc.material;
        self.node_scratch.resize(no, 0.0);
        let mass = &self.mass;
        crate::physics::thermal::for_each_item(
            &mut self.node_scratch,
            crate::physics::thermal::CHUNK,
            |i, o| *o = mass[i] * material.enthalpy(theta[i]),
        );
        self.node_scratch.iter().sum()
    }

    /// The step's nodal source powers `(local owned node, W)` (a surface flux), for every term
    /// that takes them; they hold until the next call.
    pub fn set_nodal_sources(&mut self, q: &[(u32, f64)]) {
        for t in &mut self.terms {
            t.set_nodal_sources(q);
        }
    }

    /// Names of the rate terms, in assembly order.
    pub fn term_names(&self) -> Vec<&'static str> {
        self.terms.iter().map(|t| t.name()).collect()
    }

    /// Point temperatures θ_p = Σ_I N_I θ_I and gradients ∇θ_p = Σ_I ∇N_I θ_I at `theta`: gathered
    /// unless they were last gathered at the same θ (bit for bit), so they are the same
    /// numbers either way.
    fn update_point_fields(&mut self, theta: &[f64]) {
        if !(self.grads_valid && self.fields_at(theta)) {
            self.conduction_ahead = false;
            point_fields(&self.disc.shape, theta, &mut self.theta_p, &mut self.grad_p);
            self.fields_of.clear();
            self.fields_of.extend_from_slice(theta);
            self.grads_valid = true;
        }
    }

    /// [`Self::point_fields_at`], with `f(points, θ_p, ∇θ_p)` on each chunk of
    /// [`crate::physics::thermal::CHUNK`] local points, taken where the fields are gathered
    /// ([`crate::physics::thermal::point_fields_then`]) or over the current ones: the results
    /// in chunk order.
    pub fn point_fields_at_then<T: Send>(
        &mut self,
        theta: &[f64],
        f: impl Fn(std::ops::Range<usize>, &[f64], &[[f64; 3]]) -> T + Sync,
    ) -> Vec<T> {
        use crate::physics::thermal::CHUNK;
        if self.grads_valid && self.fields_at(theta) {
            let (tp, gp) = (&self.theta_p, &self.grad_p);
            return tp
                .par_chunks(CHUNK)
                .zip(gp.par_chunks(CHUNK))
                .enumerate()
                .map(|(c, (t, g))| f(c * CHUNK..c * CHUNK + t.len(), t, g))
                .collect();
        }
        let out = if self.ahead && !self.limited {
            let m = &self.disc.material;
            let out = crate::physics::thermal::point_fields_conduction_then(
                &self.disc.shape,
                theta,
                &self.disc.cloud.point_volume,
                |t| m.conductivity(t),
                &mut self.theta_p,
                &mut self.grad_p,
                &mut self.entries,
                f,
            );
            self.conduction_ahead = true;
            out
        } else {
            self.conduction_ahead = false;
            crate::physics::thermal::point_fields_then(
                &self.disc.shape,
                theta,
                &mut self.theta_p,
                &mut self.grad_p,
                f,
            )
        };
        self.fields_of.clear();
        self.fields_of.extend_from_slice(theta);
        self.grads_valid = true;
        out
    }

    /// From now on, take the conduction entries of the next rates where θ_p and ∇θ_p are
    /// gathered for a step's QoIs ([`Self::point_fields_at_then`]), reading the shape-function
    /// gradients once for both: for the explicit Galerkin step, whose rates at θ^{n+1} follow
    /// its QoIs at θ^{n+1}. No effect with the limited conduction.
    pub fn gather_conduction_ahead(&mut self) {
        self.ahead = true;
    }

    /// Whether `theta_p` was last gathered at `theta`, bit for bit.
    fn fields_at(&self, theta: &[f64]) -> bool {
        self.fields_of.len() == theta.len()
            && self.fields_of.iter().zip(theta).all(|(a, b)| a.to_bits() == b.to_bits())
    }

    /// θ_p of the local points at `theta` (bitwise those of [`Self::point_fields_at`]): gathered
    /// alone, without ∇θ_p, unless they are current. The point extremes of a step that is not
    /// observed need no more (after a linear implicit step, whose residual came from the matrix).
    pub fn point_values_at(&mut self, theta: &[f64]) -> &[f64] {
        if !self.fields_at(theta) {
            self.conduction_ahead = false;
            crate::physics::thermal::point_values(&self.disc.shape, theta, &mut self.theta_p);
            self.fields_of.clear();
            self.fields_of.extend_from_slice(theta);
            self.grads_valid = false;
        }
        &self.theta_p
    }

    /// The smallest and largest θ_p of the owned points `..np` at `theta` among those that can
    /// lie outside (`lo`, `hi`), the running point extremes: θ_p = Σ_I N_I θ_I is a convex
    /// combination of its support's nodal values (LME: N_I > 0, Σ_I N_I = 1), so a point whose
    /// support holds no node beyond `lo` − m or `hi` + m, m = 1e-12 max(|lo|, |hi|), passes
    /// neither extreme by more than m and round-off; only the others are gathered (by the sums
    /// of [`Self::point_values_at`], so bitwise the same θ_p), unless they are more than a
    /// quarter of the points, when all are. ±∞ when none is a candidate. The extremes updated
    /// with these are those of every point to 1e-12 relative. θ_p is not kept
    /// ([`Self::point_values_at`] gathers them again).
    pub fn point_extremes_outside(&self, theta: &[f64], np: usize, lo: f64, hi: f64) -> (f64, f64) {
        let (sf, infl) = (&self.disc.shape, &self.disc.influence);
        let m = 1e-12 * lo.abs().max(hi.abs());
        let (lo_m, hi_m) = (lo - m, hi + m);
        let theta_p = |p: usize| {
            let r = sf.range(p);
            let mut tv = 0.0;
            for (&i, &n) in sf.supports.nodes[r.clone()].iter().zip(&sf.n[r]) {
                tv += n * theta[i as usize];
            }
            tv
        };
        let offsets = &sf.supports.offsets;
        let mut points = Vec::new();
        for (i, &t) in theta.iter().enumerate().take(infl.offsets.len().saturating_sub(1)) {
            if !(t > lo_m && t < hi_m) {
                for &e in &infl.entries[infl.offsets[i]..infl.offsets[i + 1]] {
                    let p = offsets.partition_point(|&o| o <= e as usize) - 1;
                    if p < np {
                        points.push(p);
                    }
                }
                if points.len() > np {
                    break;
                }
            }
        }
        let fold = |(a, b): (f64, f64), v: f64| (a.min(v), b.max(v));
        if points.len() > np / 4 {
            return (0..np)
                .into_par_iter()
                .map(theta_p)
                .fold(|| (f64::INFINITY, f64::NEG_INFINITY), fold)
                .reduce(|| (f64::INFINITY, f64::NEG_INFINITY), |x, y| (x.0.min(y.0), x.1.max(y.1)));
        }
        points.sort_unstable();
        points.dedup();
        points.into_iter().map(theta_p).fold((f64::INFINITY, f64::NEG_INFINITY), fold)
    }

    /// Whether θ_p and ∇θ_p are current at `theta` (no gather needed).
    pub fn fields_current(&self, theta: &[f64]) -> bool {
        self.grads_valid && self.fields_at(theta)
    }

    /// θ_p and ∇θ_p of the local points at `theta` (see [`Self::update_point_fields`]): the
    /// fields the next explicit step's rates start from when θ is not changed in between.
    pub fn point_fields_at(&mut self, theta: &[f64]) -> (&[f64], &[[f64; 3]]) {
        self.update_point_fields(theta);
        (&self.theta_p, &self.grad_p)
    }

    /// θ_p and ∇θ_p of the last [`Self::point_fields_at`] or rate evaluation (∇θ_p stale after
    /// [`Self::point_values_at`]).
    pub fn point_fields(&self) -> (&[f64], &[[f64; 3]]) {
        (&self.theta_p, &self.grad_p)
    }

    /// [`TangentRows::rate_vals`] for Δt = `dt` (the pattern built first if needed), unless
    /// they are current: the rows of −Δt ∂R/∂θ summed as the tangent's rows of
    /// [`Self::assemble_tangent`] but without the storage term. A linear system's only.
    fn ensure_rate_vals(&mut self, x: &[f64], dt: f64, rows_of: &[u64]) -> Result<(), PetscError> {
        if self.tangent.is_none() {
            self.tangent = Some(self.tangent_rows(rows_of)?);
        }
        if self.tangent.as_ref().is_some_and(|t| t.rate_dt == Some(dt.to_bits())) {
            return Ok(());
        }
        let mut t = self.tangent.take().expect("built above");
        let sf = &self.disc.shape;
        let infl = &self.disc.influence;
        let no = self.n_owned;
        let f = PointFields {
            sf,
            volume: &self.disc.cloud.point_volume,
            theta_p: &self.theta_p,
            grad_p: &self.grad_p,
            power_p: &[],
        };
        // Constant properties: k and dk/dθ = 0 whatever θ_p the fields hold.
        for term in &mut self.terms {
            term.prepare(&f);
            term.prepare_tangent(&f);
        }
        let th = x;
        let TangentRows { offsets, pair_offsets, slot, entry_point, rate_vals, rate_dt, rate_nodal, .. } =
            &mut t;
        let sys = &*self;
        {
            rate_nodal.clear();
            rate_nodal.extend((0..no).map(|i| {
                if sys.assembles_row(i) {
                    sys.terms.iter().map(|term| dt * term.nodal_tangent_at(i as u32, th[i])).sum()
                } else {
                    0.0
                }
            }));
            rate_vals.resize(offsets[no], 0.0);
            let rrows = split_rows(rate_vals, offsets, no);
            rrows.into_par_iter().with_min_len(64).for_each_init(Vec::new, |buf: &mut Vec<f64>, (i, row)| {
                row.iter_mut().for_each(|v| *v = 0.0);
                if !sys.assembles_row(i) {
                    return;
                }
                for &e in &infl.entries[infl.offsets[i]..infl.offsets[i + 1]] {
                    let p = entry_point[e as usize] as usize;
                    let r = sf.range(p);
                    let (a, m) = (e as usize - r.start, r.len());
                    buf.clear();
                    buf.resize(m, 0.0);
                    for term in &sys.terms {
                        term.add_point_tangent_row(p, a, &f, buf);
                    }
                    let k0 = pair_offsets[p] + a * m;
                    for (k, &v) in buf.iter().enumerate() {
                        row[slot[k0 + k] as usize - offsets[i]] += dt * v;
                    }
                }
            });
            *rate_dt = Some(dt.to_bits());
        }
        self.tangent = Some(t);
        Ok(())
    }

    /// Δt R_I(x) of a linear system (owned rows) from its assembled rows of −Δt ∂R/∂θ
    /// ([`TangentRows::rate_vals`], built at the first call with a Δt): Δt R_I(0) − Σ_J
    /// (−Δt ∂R_I/∂θ_J) x_J (the point terms' part as Σ_J K_IJ (x_J − x_I), their rows summing
    /// to zero), with R(0) the affine terms' rates at θ = 0 besides conduction
    /// (which vanishes there: sources, surface flux, Robin's α dA θ∞). One sparse product
    /// over the owned rows (172 k entries on peer-halfspace-ci) instead of the point pass of
    /// [`Self::rates`] (the gather of θ_p and ∇θ_p, the conduction entries and their nodal
    /// sums over 216 k support entries); the same R(x) up to the round-off of the other
    /// summation order.
    fn matrix_rates(
        &mut self,
        x: &[f64],
        dt: f64,
        power_p: &[f64],
        rows_of: &[u64],
    ) -> Result<Vec<f64>, PetscError> {
        self.ensure_rate_vals(x, dt, rows_of)?;
        let n = self.mass.len();
        let np = self.disc.shape.n_points();
        // R(0) of the terms after conduction (terms[0]).
        self.rate_zero.clear();
        self.rate_zero.resize(n, 0.0);
        let zeros_p = vec![0.0; if self.terms[1..].iter().any(|t| t.has_point_terms()) { np } else { 0 }];
        if !zeros_p.is_empty() {
            self.conduction_ahead = false;
            let zeros_g = vec![[0.0; 3]; np];
            let f = PointFields {
                sf: &self.disc.shape,
                volume: &self.disc.cloud.point_volume,
                theta_p: &zeros_p,
                grad_p: &zeros_g,
                power_p,
            };
            for t in &mut self.terms[1..] {
                t.prepare(&f);
            }
            let terms: Vec<&dyn ThermalTerm> =
                self.terms[1..].iter().filter(|t| t.has_point_terms()).map(|t| t.as_ref()).collect();
            for_each_chunk_entries(&self.disc.shape, &mut self.entries, |points, o| {
                o.iter_mut().for_each(|v| *v = 0.0);
                for t in &terms {
                    t.add_point_rates(points.clone(), &f, o);
                }
            });
            self.disc.influence.gather(&self.entries, &mut self.rate_zero);
        }
        let zeros = vec![0.0; n];
        for t in &self.terms[1..] {
            t.add_nodal_rate(&zeros, &mut self.rate_zero);
        }
        let t = self.tangent.as_ref().expect("checked above");
        let r0 = &self.rate_zero;
        let mut out = vec![0.0; self.n_owned];
        crate::physics::thermal::for_each_item(&mut out, 256, |i, o| {
            // Σ_J K_IJ x_J of the point terms as Σ_J K_IJ (x_J − x_I): their rows sum to zero
            // (Σ_J ∇N_J = 0, a partition of unity), so a uniform field has exactly no flux
            // instead of the round-off of Σ_J K_IJ x_J (a few ulps of θ).
            let e = t.offsets[i]..t.offsets[i + 1];
            let xi = x[i];
            let kx: f64 = t.rate_vals[e.clone()]
                .iter()
                .zip(&t.col_local[e])
                .map(|(&k, &j)| k * (x[j as usize] - xi))
                .sum();
            *o = dt * r0[i] - (kx + t.rate_nodal[i] * xi);
        });
        Ok(out)
    }

    /// Nodal rates R_I(θ) (6.9), the sum of the terms, into `self.rate`: per support entry
    /// the point terms in order, summed per node in ascending point id, then the nodal terms.
    /// When the conduction entries were taken ahead at this θ (with the fields,
    /// [`Self::gather_conduction_ahead`]) the other point terms are added to them: the same
    /// sums in the same order.
    fn rates(&mut self, theta: &[f64], power_p: &[f64]) {
        self.update_point_fields(theta);
        let ahead = std::mem::take(&mut self.conduction_ahead) && !self.limited;
        let f = PointFields {
            sf: &self.disc.shape,
            volume: &self.disc.cloud.point_volume,
            theta_p: &self.theta_p,
            grad_p: &self.grad_p,
            power_p,
        };
        // Conduction is terms[0]; taken ahead, its k(θ_p) and entries are already in.
        let skip = usize::from(ahead);
        for t in &mut self.terms[skip..] {
            t.prepare(&f);
        }
        let terms: Vec<&dyn ThermalTerm> =
            self.terms[skip..].iter().filter(|t| t.has_point_terms()).map(|t| t.as_ref()).collect();
        for_each_chunk_entries(&self.disc.shape, &mut self.entries, |points, o| {
            if !ahead {
                o.iter_mut().for_each(|v| *v = 0.0);
            }
            for t in &terms {
                t.add_point_rates(points.clone(), &f, o);
            }
        });
        self.disc.influence.gather(&self.entries, &mut self.rate);
        for t in &self.terms {
            t.add_nodal_rate(theta, &mut self.rate);
        }
    }

    /// Energy lost through the boundary at rates R(θ): the terms' outflow (Robin, radiation) plus what
    /// fixed nodes absorb (owned nodes, summed over ranks).
    fn boundary_power(&self, theta: &[f64], dist: &Decomposition) -> f64 {
        dist.sum(self.boundary_power_local(theta))
    }

    /// This rank's part of [`Self::boundary_power`].
    fn boundary_power_local(&self, theta: &[f64]) -> f64 {
        let free = |i: usize| !self.is_fixed[i];
        let robin: f64 = self.terms.iter().map(|t| t.outflow(theta, &free)).sum();
        let fixed: f64 = self
            .boundary
            .fixed
            .iter()
            .filter(|(i, _)| (*i as usize) < self.n_owned)
            .map(|&(i, _)| self.rate[i as usize])
            .sum();
        robin + fixed
    }

    /// Replaces the conduction part of `self.rate` (Galerkin, from [`Self::rates`] at `theta`)
    /// on the owned rows by the flux-corrected one ([`crate::physics::limiter`]): assembles
    /// K_IJ at k(θ_p) row by row, computes Zalesak's ratios, forwards them to the ghost copies
    /// and adds the correction −Σ_J (1 − α_IJ) f_IJ. Collective.
    fn limit(
        &mut self,
        theta: &[f64],
        dist: &Decomposition,
        rows_of: &[u64],
        frozen: bool,
    ) -> Result<(), SystemError> {
        if self.tangent.is_none() {
            self.tangent = Some(self.tangent_rows(rows_of)?);
        }
        let mut t = self.tangent.take().expect("built above");
        let sf = &self.disc.shape;
        let infl = &self.disc.influence;
        let (volume, material, theta_p) = (&self.disc.cloud.point_volume, &self.disc.material, &self.theta_p);
        t.kvals.resize(t.cols.len(), 0.0);
        t.alpha.resize(t.cols.len(), 1.0);
        let TangentRows { offsets, pair_offsets, slot, entry_point, kvals, .. } = &mut t;
        let rows = split_rows(kvals, offsets, self.n_owned);
        // v_p k(θ_p) once per point, not once per (row, point) pair.
        let vk: Vec<f64> =
            theta_p.iter().zip(volume).map(|(&th, &v)| v * material.conductivity(th)).collect();
        let sys = &*self;
        rows.into_par_iter().with_min_len(64).for_each(|(i, row)| {
            row.iter_mut().for_each(|v| *v = 0.0);
            if !sys.assembles_row(i) {
                return;
            }
            for &e in &infl.entries[infl.offsets[i]..infl.offsets[i + 1]] {
                let p = entry_point[e as usize] as usize;
                let r = sf.range(p);
                let (a, m) = (e as usize - r.start, r.len());
                let vk = vk[p];
                let ga = sf.grad_n[e as usize];
                for (b, eb) in r.enumerate() {
                    let gb = sf.grad_n[eb];
                    row[slot[pair_offsets[p] + a * m + b] as usize - offsets[i]] +=
                        vk * (ga[0] * gb[0] + ga[1] * gb[1] + ga[2] * gb[2]);
                }
            }
        });
        let is_fixed = &self.is_fixed;
        let free = |j: usize| !is_fixed[j];
        let owned_offsets = &t.offsets[..=self.n_owned];
        if !frozen {
            ratios_at(owned_offsets, &t, theta, &free, dist, (&mut self.r_plus, &mut self.r_minus))?;
        }
        let ratios = (!frozen).then_some((&self.r_plus[..], &self.r_minus[..]));
        crate::physics::limiter::limited_correction(
            owned_offsets,
            &t.col_local,
            &t.kvals,
            theta,
            &free,
            ratios,
            &mut t.alpha,
            &mut self.correction,
        );
        for (r, c) in self.rate.iter_mut().zip(&self.correction) {
            *r += c;
        }
        self.tangent = Some(t);
        Ok(())
    }

    /// After a converged limited step at `theta` (the last residual evaluated there, so K is
    /// at θ^{n+1}): the largest bound excess, all ranks, of the frozen α at θ
    /// ([`crate::physics::limiter::bound_excess`], in K with capacity m_I (c + c_L)(θ_I)/Δt).
    /// When it is above `tol`, α is tightened to min(α, Zalesak's α at θ) for another solve.
    /// α only decreases, so the passes end; a step whose α is at most the limiter's at its
    /// solution satisfies the discrete maximum principle there. Collective.
    fn tighten_limiter(
        &mut self,
        theta: &[f64],
        dist: &Decomposition,
        dt: f64,
        tol: f64,
    ) -> Result<f64, SystemError> {
        let Some(mut t) = self.tangent.take() else {
            return Ok(0.0);
        };
        let is_fixed = &self.is_fixed;
        let free = |j: usize| !is_fixed[j];
        let no = self.n_owned;
        let owned_offsets = &t.offsets[..=no];
        let (mass, material) = (&self.mass, &self.disc.material);
        let capacity = |i: usize| mass[i] * material.apparent_capacity(theta[i]) / dt;
        let mut excess = vec![0.0; theta.len()];
        crate::physics::limiter::bound_excess(
            owned_offsets,
            &t.col_local,
            &t.kvals,
            theta,
            &free,
            &t.alpha,
            &capacity,
            &mut excess[..no],
        );
        let worst = dist.max(excess[..no].iter().fold(0.0, |m: f64, &x| m.max(x)));
        if worst > tol {
            let forwarded =
                ratios_at(owned_offsets, &t, theta, &free, dist, (&mut self.r_plus, &mut self.r_minus))
                    .and_then(|_| dist.forward(&mut excess).map_err(SystemError::from));
            if let Err(e) = forwarded {
                self.tangent = Some(t);
                return Err(e);
            }
            crate::physics::limiter::tighten(
                owned_offsets,
                &t.col_local,
                &t.kvals,
                theta,
                &free,
                &|i| excess[i] > tol,
                (&self.r_plus, &self.r_minus),
                &mut t.alpha,
            );
        }
        self.tangent = Some(t);
        Ok(worst)
    }

    /// One forward Euler step (6.9). In enthalpy form H_I += Δt R_I and θ_I = h⁻¹(H_I/m_I);
    /// in the seed's form θ_I += Δt R_I / (m_I (c + c_L)(θ_I)). Owned nodes are updated, then
    /// forwarded to their ghost copies. `input_w` is the total source power of all ranks.
    pub fn explicit_step(
        &mut self,
        theta: &mut [f64],
        dt: f64,
        power_p: &[f64],
        input_w: f64,
        form: CapacityForm,
        dist: &Decomposition,
    ) -> Result<StepEnergy, SystemError> {
        let (input, power) = self.explicit_step_local(theta, dt, power_p, input_w, form, dist)?;
        Ok(StepEnergy { input, boundary_loss: dt * dist.sum(power), scheme_memory: 0.0 })
    }

    /// [`Self::explicit_step`] without its one all-reduce: returns the input Δt P and this
    /// rank's part of the boundary power [W] (at θ^n), which the caller sums over the ranks
    /// with the step's other scalars ([`crate::parallel::Packed`]) and multiplies by Δt.
    pub fn explicit_step_local(
        &mut self,
        theta: &mut [f64],
        dt: f64,
        power_p: &[f64],
        input_w: f64,
        form: CapacityForm,
        dist: &Decomposition,
    ) -> Result<(f64, f64), SystemError> {
        self.rates(theta, power_p);
        if self.limited {
            self.limit(theta, dist, &dist.dofs.rows, false)?;
        }
        let input = dt * input_w;
        let boundary_power = self.boundary_power_local(theta);
        let (material, mass, is_fixed, rate) = (&self.disc.material, &self.mass, &self.is_fixed, &self.rate);
        theta[..self.n_owned]
            .par_iter_mut()
            .enumerate()
            .with_min_len(crate::physics::thermal::CHUNK)
            .for_each(|(i, th)| {
                let m = mass[i];
                if is_fixed[i] || m <= 0.0 {
                    return;
                }
                *th = match form {
                    CapacityForm::Enthalpy => {
                        let h = m * material.enthalpy(*th) + dt * rate[i];
                        material.temperature(h / m)
                    }
                    CapacityForm::Seed => *th + dt * rate[i] / (m * material.apparent_capacity(*th)),
                };
            });
        dist.forward(theta)?;
        Ok((input, boundary_power))
    }

    /// One backward Euler step solved by Newton: F_I(θ) = m_I (h(θ_I) − h(θ_I^n)) − Δt R_I(θ),
    /// or with `previous` = (θ^{n−1}, Δt_{n−1}) one BDF2 step ([`Bdf2`]): the same system with
    /// Δt/a₀ for Δt and h* = (a₁ h(θ^n) − a₂ h(θ^{n−1}))/a₀ for h(θ^n);
    /// tangent m_I (c + c_L)(θ_I) δ_IL − Δt ∂R_I/∂θ_L with ∂R/∂θ including the dk/dθ term;
    /// linear solves by KSP (options prefix `thermal_`) on an MPIAIJ matrix whose owned rows
    /// each rank assembles completely from its local points (no off-rank entries). `theta`
    /// holds θ^n on entry and θ^{n+1} on a converged exit (unchanged on divergence); every
    /// decision uses all-reduced norms, so all ranks take the same branch.
    #[allow(clippy::too_many_arguments)]
    pub fn implicit_step(
        &mut self,
        ws: &mut LinearWorkspace<'_>,
        dist: &Decomposition,
        theta: &mut [f64],
        dt: f64,
        power_p: &[f64],
        input_w: f64,
        newton: &Newton,
        previous: Option<(&[f64], f64)>,
    ) -> Result<(StepOutcome, StepEnergy), SystemError> {
        let no = self.n_owned;
        let material = &self.disc.material;
        let mut h_old: Vec<f64> = theta.iter().map(|&t| material.enthalpy(t)).collect();
        // BDF2: Δt/a₀ and h*; the local part of Σ m (h* − h^n), the two-step formula's memory.
        let (dt_bdf, memory_local) = match previous {
            None => (dt, 0.0),
            Some((theta_prev, dt_prev)) => {
                let c = Bdf2::new(dt, dt_prev);
                let mut memory = 0.0;
                for (i, (h, &tp)) in h_old.iter_mut().zip(theta_prev).enumerate() {
                    let star = (c.a1 * *h - c.a2 * material.enthalpy(tp)) / c.a0;
                    if self.assembles_row(i) {
                        memory += self.mass[i] * (star - *h);
                    }
                    *h = star;
                }
                (dt / c.a0, memory)
            }
        };
        let mut th = theta.to_vec();
        self.apply_fixed(&mut th);
        let input = dt * input_w;
        let local_scale = self.mass[..no].iter().zip(&h_old).map(|(m, h)| (m * h).abs()).fold(0.0, f64::max);
        let scale = dist.max(local_scale).max(input.abs());
        let rows = dist.dofs.rows.clone();
        let mut mallocs = self.assembly_mallocs;
        let matrix_residual = self.linear
            && newton.linear_steps != crate::scene::LinearSteps::Newton
            && self.boundary.fixed.is_empty();
        let outcome = {
            let limited = self.limited;
            let mut step = ImplicitStep {
                sys: self,
                dist,
                h_old: &h_old,
                dt: dt_bdf,
                power_p,
                rows: &rows,
                theta: Vec::new(),
                evaluations: 0,
                limiter_evaluations: newton.limiter_iterations,
                first: true,
                matrix_residual,
            };
            let mut total = NewtonReport::default();
            let mut pass = 0u32;
            loop {
                let outcome = crate::solver::newton::solve(
                    ws,
                    dist,
                    &mut step,
                    &mut th,
                    scale,
                    newton,
                    "thermal_",
                    &mut mallocs,
                )?;
                let (NewtonOutcome::Converged(r) | NewtonOutcome::Diverged { report: r, .. }) = &outcome;
                total.absorb(r);
                let NewtonOutcome::Converged(_) = &outcome else { break outcome.with_report(total) };
                if !limited || newton.limiter_passes == 0 {
                    break outcome.with_report(total);
                }
                // The limiter was frozen at an iterate: does its α keep the bounds at the
                // solution? If not, tighten it there and solve again from the solution.
                let tol = newton.limiter_tolerance_K;
                let excess = step.sys.tighten_limiter(&th, dist, dt_bdf, tol)?;
                if excess <= tol || pass >= newton.limiter_passes {
                    let stats = &mut step.sys.limiter;
                    stats.passes += pass as u64;
                    stats.unmet += (excess > tol) as u64;
                    stats.max_excess_K = stats.max_excess_K.max(if excess > tol { excess } else { 0.0 });
                    break outcome.with_report(total);
                }
                pass += 1;
                step.evaluations = 0;
                step.limiter_evaluations = 0;
            }
        };
        self.assembly_mallocs = mallocs;
        let (NewtonOutcome::Converged(report) | NewtonOutcome::Diverged { report, .. }) = &outcome;
        self.assembly_time += report.assembly;
        self.ksp_time += report.ksp;
        self.tangent_assemblies += report.tangent_assemblies as u64;
        self.pc_setups += report.pc_setups as u64;
        match outcome {
            NewtonOutcome::Converged(r) => {
                // The residual of the last iterate was evaluated at `th` (or, for a linear
                // system without fixed nodes, taken as F + J δθ): self.rate is R(θ^{n+1}) at
                // the fixed nodes, the only rates boundary_power reads.
                let loss_w = self.boundary_power(&th, dist);
                let boundary_loss = dt * loss_w;
                // Σ_free rows: Σ m (h^{n+1} − h*) = (Δt/a₀)(P − L), so ΔH − Δt (P − L) =
                // Σ m (h* − h^n) + (Δt/a₀ − Δt)(P − L).
                let scheme_memory = if previous.is_some() {
                    dist.sum(memory_local) + (dt_bdf - dt) * (input_w - loss_w)
                } else {
                    0.0
                };
                theta.copy_from_slice(&th);
                Ok((
                    StepOutcome::Converged {
                        newton: r.iterations,
                        ksp: r.ksp_iterations,
                        residual: r.residual,
                        backtracks: r.backtracks,
                        history: r.history,
                    },
                    StepEnergy { input, boundary_loss, scheme_memory },
                ))
            }
            NewtonOutcome::Diverged { reason, .. } => {
                Ok((StepOutcome::Diverged { reason }, StepEnergy::default()))
            }
        }
    }

    /// The tangent's owned rows, in global PETSc numbering `rows_of` (of every local node):
    /// each local point adds its block to the rows of its owned support nodes only, so every
    /// owned row gets each point of its influence domain exactly once.
    fn assemble_tangent(
        &mut self,
        a: &mut Mat<'_>,
        th: &[f64],
        dt: f64,
        rows_of: &[u64],
    ) -> Result<(), PetscError> {
        if self.tangent.is_none() {
            self.tangent = Some(self.tangent_rows(rows_of)?);
        }
        let mut t = self.tangent.take().expect("built above");
        let sf = &self.disc.shape;
        let infl = &self.disc.influence;
        let no = self.n_owned;
        let f = PointFields {
            sf,
            volume: &self.disc.cloud.point_volume,
            theta_p: &self.theta_p,
            grad_p: &self.grad_p,
            power_p: &[],
        };
        for term in &mut self.terms {
            term.prepare_tangent(&f);
        }
        // Row by row, in parallel: row i's diagonal gets the storage term's capacity, then
        // the nodal terms (Robin); then every point of its influence domain adds its row of
        // −Δt ∂R/∂θ, in ascending point id (on one rank, the order of a point-by-point loop,
        // so the sums are those of summing point blocks). Rows of fixed/orphan nodes are the
        // identity.
        let TangentRows {
            offsets, diag, pair_offsets, slot, vals, entry_point, col_local, kvals, alpha, ..
        } = &mut t;
        let rows = split_rows(vals, offsets, no);
        let sys = &*self;
        rows.into_par_iter().with_min_len(64).for_each_init(Vec::new, |buf: &mut Vec<f64>, (i, row)| {
            row.iter_mut().for_each(|v| *v = 0.0);
            let d = diag[i] - offsets[i];
            if !sys.assembles_row(i) {
                row[d] += 1.0;
                return;
            }
            row[d] += sys.mass[i] * sys.disc.material.apparent_capacity(th[i]);
            for term in &sys.terms {
                row[d] += dt * term.nodal_tangent_at(i as u32, th[i]);
            }
            for &e in &infl.entries[infl.offsets[i]..infl.offsets[i + 1]] {
                let p = entry_point[e as usize] as usize;
                let r = sf.range(p);
                let (a, m) = (e as usize - r.start, r.len());
                buf.clear();
                buf.resize(m, 0.0);
                for term in &sys.terms {
                    term.add_point_tangent_row(p, a, &f, buf);
                }
                let k0 = pair_offsets[p] + a * m;
                for (k, &v) in buf.iter().enumerate() {
                    row[slot[k0 + k] as usize - offsets[i]] += dt * v;
                }
            }
            if sys.limited {
                // The limited part with α frozen at the residual's iterate: each limited pair
                // takes (1 − α) K⁺ off the Galerkin coupling.
                for (k, e) in (offsets[i]..offsets[i + 1]).enumerate() {
                    let j = col_local[e] as usize;
                    let kij = kvals[e];
                    if j != i && kij > 0.0 && !sys.is_fixed[j] {
                        let w = dt * (1.0 - alpha[e]) * kij;
                        row[d] += w;
                        row[k] -= w;
                    }
                }
            }
        });
        let mut result = Ok(());
        for i in 0..no {
            let e = t.offsets[i]..t.offsets[i + 1];
            result = a.add_values(&[rows_of[i] as i32], &t.cols[e.clone()], &t.vals[e]);
            if result.is_err() {
                break;
            }
        }
        self.tangent = Some(t);
        result
    }
}

/// The first `n` rows of a row-compressed value array, each as its own mutable slice (row
/// `i` is `vals[offsets[i]..offsets[i + 1]]`), so that rows can be filled in parallel.
/// Zalesak's ratios R_I^± of the owned rows at `theta` ([`crate::physics::limiter::zalesak_ratios`],
/// from the assembled K_IJ in `t`), forwarded to their ghost copies. Collective.
fn ratios_at(
    owned_offsets: &[usize],
    t: &TangentRows,
    theta: &[f64],
    free: &dyn Fn(usize) -> bool,
    dist: &Decomposition,
    (r_plus, r_minus): (&mut [f64], &mut [f64]),
) -> Result<(), SystemError> {
    crate::physics::limiter::zalesak_ratios(
        owned_offsets,
        &t.col_local,
        &t.kvals,
        theta,
        free,
        r_plus,
        r_minus,
    );
    dist.forward(r_plus)?;
    dist.forward(r_minus)?;
    Ok(())
}

fn split_rows<'v>(vals: &'v mut [f64], offsets: &[usize], n: usize) -> Vec<(usize, &'v mut [f64])> {
    let mut rest = vals;
    let mut rows = Vec::with_capacity(n);
    for i in 0..n {
        let (r, b) = std::mem::take(&mut rest).split_at_mut(offsets[i + 1] - offsets[i]);
        rows.push((i, r));
        rest = b;
    }
    rows
}

/// One backward Euler step as the nonlinear system Newton solves.
struct ImplicitStep<'s> {
    sys: &'s mut ThermalSystem,
    dist: &'s Decomposition,
    h_old: &'s [f64],
    dt: f64,
    power_p: &'s [f64],
    rows: &'s [u64],
    /// The iterate of the last residual (the tangent is taken there).
    theta: Vec<f64>,
    /// Residual evaluations so far in this step.
    evaluations: u32,
    /// Evaluations during which the limiter is recomputed (`solver.newton.limiter_iterations`).
    limiter_evaluations: u32,
    /// Whether the next residual is the step's first (at θⁿ).
    first: bool,
    /// Whether a first residual may come from the kept tangent ([`ThermalSystem::matrix_rates`]):
    /// a linear system whose tangent is kept (`linear_steps = "reuse"`) and that has no fixed
    /// nodes (whose absorbed flux the audit reads from the evaluated rates).
    matrix_residual: bool,
}

impl NonlinearSystem for ImplicitStep<'_> {
    fn residual(&mut self, x: &[f64], f: &mut [f64]) -> Result<(), SystemError> {
        let s = &mut *self.sys;
        // A linear step's first residual, F(θⁿ), from the kept tangent (one sparse product).
        let first = std::mem::take(&mut self.first);
        if first && self.matrix_residual {
            {
                let dt_r = s.matrix_rates(x, self.dt, self.power_p, self.rows)?;
                for (i, fi) in f.iter_mut().enumerate() {
                    *fi = if s.is_fixed[i] || s.mass[i] <= 0.0 {
                        0.0
                    } else {
                        s.mass[i] * (s.disc.material.enthalpy(x[i]) - self.h_old[i]) - dt_r[i]
                    };
                }
                self.theta.clear();
                self.theta.extend_from_slice(x);
                return Ok(());
            }
        }
        s.rates(x, self.power_p);
        if s.limited {
            // The limiter follows the iterate for the first evaluations of a step, then is
            // frozen so that Newton converges on a smooth residual.
            self.evaluations += 1;
            let frozen = self.evaluations > self.limiter_evaluations;
            s.limit(x, self.dist, self.rows, frozen)?;
        }
        for (i, fi) in f.iter_mut().enumerate() {
            *fi = if s.is_fixed[i] || s.mass[i] <= 0.0 {
                0.0
            } else {
                s.mass[i] * (s.disc.material.enthalpy(x[i]) - self.h_old[i]) - self.dt * s.rate[i]
            };
        }
        self.theta.clear();
        self.theta.extend_from_slice(x);
        Ok(())
    }

    fn jacobian(&mut self, a: &mut Mat<'_>) -> Result<(), PetscError> {
        let th = std::mem::take(&mut self.theta);
        let r = self.sys.assemble_tangent(a, &th, self.dt, self.rows);
        self.theta = th;
        r
    }

    fn is_linear(&self) -> bool {
        self.sys.linear
    }

    fn needs_residual_at_solution(&self) -> bool {
        // The energy audit reads the rates at the solution at fixed nodes (the flux they
        // absorb); Robin and radiation losses are evaluated from θ.
        !self.sys.boundary.fixed.is_empty()
    }

    fn jacobian_key(&self) -> Option<JacobianKey> {
        Some(JacobianKey { system: self.sys.id, dt_bits: self.dt.to_bits(), version: 0 })
    }

    fn inadmissible(&self, x: &[f64], dist: &Decomposition) -> Option<String> {
        // A material law whose capacity is not positive somewhere gives h(θ) a second,
        // unphysical root (it happened with SS316L's c(θ) extended linearly below 0 K:
        // cube-uniform, dt = 1e-4 s, converged with every node at −9949 K). c + c_L is now
        // held constant below the first breakpoint, but reject a root where h is not
        // increasing anyway, so that the driver cuts dt.
        let s = &*self.sys;
        let bad =
            |i: usize| !s.is_fixed[i] && s.mass[i] > 0.0 && !(s.disc.material.apparent_capacity(x[i]) > 0.0);
        let first_bad = (0..s.n_owned).find(|&i| bad(i));
        if !dist.any(first_bad.is_some()) {
            return None;
        }
        let what = match first_bad {
            Some(i) => format!("{:e} K at node {}", x[i], dist.nodes.global_ids[i]),
            None => "on another rank".to_owned(),
        };
        Some(format!("Newton converged to an unphysical temperature {what} (dh/dθ <= 0 there)"))
    }
}
