//! The thermal steppers: explicit forward Euler (6.9) in enthalpy form (or the seed's
//! apparent-capacity form), and implicit backward Euler solved by Newton on PETSc.
//!
//! Energy is audited every step: input (∫P dt of the sources), losses (Robin flux and the
//! flux absorbed by fixed-temperature nodes) and the exact change of the lumped nodal enthalpy
//! H_I(θ_I) = m_I h(θ_I), with m_I = Σ_p N_I(x_p) m_p.

use crate::discretization::ShapeFunctions;
use crate::material::Thermal;
use crate::parallel::Decomposition;
use crate::petsc::{Ksp, KspOutcome, Mat, MatKind, Petsc, PetscError, Vector};
use crate::physics::thermal::{point_fields, rate_entries, Influence};
use crate::scene::CapacityForm;

/// Boundary data on local nodes (on a rank of a distributed run: Robin entries of owned nodes,
/// fixed entries of all local nodes).
#[derive(Debug, Clone, Default)]
pub struct ThermalBoundary {
    /// (node, α dA_I) of Robin nodes (6.51)–(6.53), one entry per node.
    pub robin: Vec<(u32, f64)>,
    /// Ambient θ0 of the Robin flux.
    pub ambient: f64,
    /// (node, θ) of fixed-temperature nodes, sorted by node.
    pub fixed: Vec<(u32, f64)>,
}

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

/// Energy bookkeeping of one step [J].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepEnergy {
    /// Energy put in by the sources.
    pub input: f64,
    /// Energy leaving through Robin surfaces and fixed-temperature nodes.
    pub boundary_loss: f64,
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
    },
    /// Did not converge; the caller retries with a shorter step.
    Diverged {
        /// Why.
        reason: String,
    },
}

/// The nodal thermal system of one cloud and its scratch buffers.
pub struct ThermalSystem<'a> {
    sf: &'a ShapeFunctions,
    infl: &'a Influence,
    volume: &'a [f64],
    material: &'a Thermal,
    /// Lumped nodal mass m_I (complete on owned nodes; partial on ghosts).
    pub mass: Vec<f64>,
    n_owned: usize,
    boundary: ThermalBoundary,
    is_fixed: Vec<bool>,
    theta_p: Vec<f64>,
    grad_p: Vec<[f64; 3]>,
    k_p: Vec<f64>,
    entries: Vec<f64>,
    rate: Vec<f64>,
    /// Largest `MatGetInfo` malloc count of an assembled tangent (0 with exact preallocation).
    pub assembly_mallocs: u64,
    /// Row-compressed pattern of the tangent's owned rows, built at the first implicit step.
    tangent: Option<TangentRows>,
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
}

impl<'a> ThermalSystem<'a> {
    /// Build over shape functions, influence domains, point volumes and masses; the first
    /// `n_owned` nodes are owned (all of them on one rank).
    pub fn new(
        sf: &'a ShapeFunctions,
        infl: &'a Influence,
        volume: &'a [f64],
        point_mass: &[f64],
        material: &'a Thermal,
        boundary: ThermalBoundary,
        n_owned: usize,
    ) -> Self {
        let n_nodes = infl.offsets.len() - 1;
        let mut mass = vec![0.0; n_nodes];
        let mut scratch = Vec::new();
        crate::physics::thermal::lump(sf, infl, point_mass, &mut scratch, &mut mass);
        let mut is_fixed = vec![false; n_nodes];
        for &(i, _) in &boundary.fixed {
            is_fixed[i as usize] = true;
        }
        let np = sf.n_points();
        Self {
            sf,
            infl,
            volume,
            material,
            mass,
            n_owned,
            boundary,
            is_fixed,
            theta_p: vec![0.0; np],
            grad_p: vec![[0.0; 3]; np],
            k_p: vec![0.0; np],
            entries: vec![0.0; sf.n.len()],
            rate: vec![0.0; n_nodes],
            assembly_mallocs: 0,
            tangent: None,
        }
    }

    /// True where node `i`'s row is assembled from the points (owned, not fixed, not an
    /// orphan); the other owned rows are the identity.
    fn assembles_row(&self, i: usize) -> bool {
        i < self.n_owned && !self.is_fixed[i] && self.mass[i] > 0.0
    }

    /// The row-compressed pattern of the owned rows (global numbering `rows_of`).
    fn tangent_rows(&self, rows_of: &[u64]) -> Result<TangentRows, PetscError> {
        let sf = self.sf;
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
        Ok(TangentRows { offsets, cols, diag, pair_offsets, slot, vals })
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
            *o = m * self.material.enthalpy(t);
        }
    }

    /// Total stored enthalpy Σ_I m_I h(θ_I): owned nodes in local order, then over ranks.
    pub fn stored_energy(&self, theta: &[f64], dist: &Decomposition) -> f64 {
        let local: f64 =
            self.mass[..self.n_owned].iter().zip(theta).map(|(&m, &t)| m * self.material.enthalpy(t)).sum();
        dist.sum(local)
    }

    /// Nodal rates R_I(θ) = conduction + source − Robin (6.9), into `self.rate`.
    fn rates(&mut self, theta: &[f64], power_p: &[f64]) {
        point_fields(self.sf, theta, &mut self.theta_p, &mut self.grad_p);
        for (k, &t) in self.k_p.iter_mut().zip(&self.theta_p) {
            *k = self.material.conductivity(t);
        }
        rate_entries(self.sf, self.volume, &self.k_p, &self.grad_p, power_p, &mut self.entries);
        self.infl.gather(&self.entries, &mut self.rate);
        for &(i, a) in &self.boundary.robin {
            self.rate[i as usize] -= a * (theta[i as usize] - self.boundary.ambient);
        }
    }

    /// Energy lost through the boundary at rates R(θ): Robin flux plus what fixed nodes absorb
    /// (owned nodes, summed over ranks).
    fn boundary_power(&self, theta: &[f64], dist: &Decomposition) -> f64 {
        let robin: f64 = self
            .boundary
            .robin
            .iter()
            .filter(|(i, _)| !self.is_fixed[*i as usize])
            .map(|&(i, a)| a * (theta[i as usize] - self.boundary.ambient))
            .sum();
        let fixed: f64 = self
            .boundary
            .fixed
            .iter()
            .filter(|(i, _)| (*i as usize) < self.n_owned)
            .map(|&(i, _)| self.rate[i as usize])
            .sum();
        dist.sum(robin + fixed)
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
        self.rates(theta, power_p);
        let input = dt * input_w;
        let boundary_loss = dt * self.boundary_power(theta, dist);
        for i in 0..self.n_owned {
            let m = self.mass[i];
            if self.is_fixed[i] || m <= 0.0 {
                continue;
            }
            theta[i] = match form {
                CapacityForm::Enthalpy => {
                    let h = m * self.material.enthalpy(theta[i]) + dt * self.rate[i];
                    self.material.temperature(h / m)
                }
                CapacityForm::Seed => {
                    theta[i] + dt * self.rate[i] / (m * self.material.apparent_capacity(theta[i]))
                }
            };
        }
        dist.forward(theta)?;
        Ok(StepEnergy { input, boundary_loss })
    }

    /// One backward Euler step solved by Newton: F_I(θ) = m_I (h(θ_I) − h(θ_I^n)) − Δt R_I(θ),
    /// tangent m_I (c + c_L)(θ_I) δ_IL − Δt ∂R_I/∂θ_L with ∂R/∂θ including the dk/dθ term;
    /// linear solves by KSP (options prefix `thermal_`) on an MPIAIJ matrix whose owned rows
    /// each rank assembles completely from its local points (no off-rank entries). `theta`
    /// holds θ^n on entry and θ^{n+1} on a converged exit (unchanged on divergence); every
    /// decision uses all-reduced norms, so all ranks take the same branch.
    #[allow(clippy::too_many_arguments)]
    pub fn implicit_step(
        &mut self,
        petsc: &Petsc,
        dist: &Decomposition,
        theta: &mut [f64],
        dt: f64,
        power_p: &[f64],
        input_w: f64,
        newton_rtol: f64,
        max_newton: usize,
    ) -> Result<(StepOutcome, StepEnergy), SystemError> {
        let no = self.n_owned;
        let comm = dist.comm();
        let h_old: Vec<f64> = theta.iter().map(|&t| self.material.enthalpy(t)).collect();
        let mut th = theta.to_vec();
        self.apply_fixed(&mut th);
        let pre = &dist.prealloc;
        let mut a = Mat::new_square(petsc, &comm, MatKind::Aij, no, &pre.d_nnz, &pre.o_nnz)?;
        let mut b = Vector::new(petsc, &comm, no)?;
        let mut x = b.duplicate()?;
        let input = dt * input_w;
        let local_scale = self.mass[..no].iter().zip(&h_old).map(|(m, h)| (m * h).abs()).fold(0.0, f64::max);
        let scale = dist.max(local_scale).max(input.abs());
        let mut ksp_total = 0;
        for it in 1..=max_newton {
            self.rates(&th, power_p);
            let f: Vec<f64> = (0..no)
                .map(|i| {
                    if self.is_fixed[i] || self.mass[i] <= 0.0 {
                        0.0
                    } else {
                        self.mass[i] * (self.material.enthalpy(th[i]) - h_old[i]) - dt * self.rate[i]
                    }
                })
                .collect();
            let local_max =
                f.iter().fold(0.0f64, |m, v| if v.is_finite() { m.max(v.abs()) } else { f64::INFINITY });
            let fmax = dist.max(local_max);
            if !fmax.is_finite() {
                return Ok((
                    StepOutcome::Diverged { reason: format!("residual not finite at Newton iteration {it}") },
                    StepEnergy::default(),
                ));
            }
            if fmax <= newton_rtol * scale && it > 1 {
                // A material law whose capacity is not positive somewhere gives h(θ) a second,
                // unphysical root (it happened with SS316L's c(θ) extended linearly below 0 K:
                // cube-uniform, dt = 1e-4 s, converged with every node at −9949 K). c + c_L is
                // now held constant below the first breakpoint, but reject a root where h is
                // not increasing anyway, so that the driver halves dt.
                let bad = |i: usize| {
                    !self.is_fixed[i] && self.mass[i] > 0.0 && !(self.material.apparent_capacity(th[i]) > 0.0)
                };
                let first_bad = (0..no).find(|&i| bad(i));
                if dist.any(first_bad.is_some()) {
                    let what = match first_bad {
                        Some(i) => format!("{:e} K at node {}", th[i], dist.nodes.global_ids[i]),
                        None => "on another rank".to_owned(),
                    };
                    return Ok((
                        StepOutcome::Diverged {
                            reason: format!(
                                "Newton converged to an unphysical temperature {what} (dh/dθ <= 0 there)"
                            ),
                        },
                        StepEnergy::default(),
                    ));
                }
                let boundary_loss = dt * self.boundary_power(&th, dist);
                theta.copy_from_slice(&th);
                return Ok((
                    StepOutcome::Converged { newton: it - 1, ksp: ksp_total, residual: fmax },
                    StepEnergy { input, boundary_loss },
                ));
            }
            a.zero()?;
            self.assemble_tangent(&mut a, &th, dt, &dist.dofs.rows)?;
            a.assemble()?;
            self.assembly_mallocs = self.assembly_mallocs.max(a.assembly_mallocs()?);
            let rhs: Vec<f64> = f.iter().map(|v| -v).collect();
            b.set_local(&rhs)?;
            let mut ksp = Ksp::new(petsc, &comm, &a, "thermal_")?;
            ksp.set_tolerances(1e-13, 1e-300, 10_000)?;
            match ksp.solve(&b, &mut x)? {
                KspOutcome::Converged { iterations, .. } => ksp_total += iterations,
                KspOutcome::Diverged { reason, iterations } => {
                    return Ok((
                        StepOutcome::Diverged { reason: format!("KSP diverged (reason {reason}) after {iterations} iterations at Newton iteration {it}") },
                        StepEnergy::default(),
                    ))
                }
            }
            let dx = x.to_local()?;
            for i in 0..no {
                th[i] += dx[i];
            }
            dist.forward(&mut th)?;
        }
        Ok((
            StepOutcome::Diverged { reason: format!("Newton did not converge in {max_newton} iterations") },
            StepEnergy::default(),
        ))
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
        let sf = self.sf;
        let no = self.n_owned;
        t.vals.iter_mut().for_each(|v| *v = 0.0);
        // Diagonal: capacity + Robin; rows of fixed/orphan nodes are the identity.
        for i in 0..no {
            t.vals[t.diag[i]] += if self.assembles_row(i) {
                self.mass[i] * self.material.apparent_capacity(th[i])
            } else {
                1.0
            };
        }
        for &(i, al) in &self.boundary.robin {
            let i = i as usize;
            if self.assembles_row(i) {
                t.vals[t.diag[i]] += dt * al;
            }
        }
        for p in 0..sf.n_points() {
            let r = sf.range(p);
            let vk = self.volume[p] * self.k_p[p];
            let dk = self.volume[p] * self.material.conductivity_slope(self.theta_p[p]);
            let g = self.grad_p[p];
            let mut k = t.pair_offsets[p];
            for ea in r.clone() {
                let ga = sf.grad_n[ea];
                let ga_g = ga[0] * g[0] + ga[1] * g[1] + ga[2] * g[2];
                for eb in r.clone() {
                    let slot = t.slot[k];
                    k += 1;
                    if slot == u32::MAX {
                        continue; // ghost rows are assembled by their owners
                    }
                    let gb = sf.grad_n[eb];
                    // −Δt ∂R_a/∂θ_b = Δt v_p (k ∇N_a·∇N_b + k' N_b ∇N_a·∇θ_p)
                    t.vals[slot as usize] +=
                        dt * (vk * (ga[0] * gb[0] + ga[1] * gb[1] + ga[2] * gb[2]) + dk * sf.n[eb] * ga_g);
                }
            }
        }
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
