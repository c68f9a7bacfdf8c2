//! The thermal steppers: explicit forward Euler (6.9) in enthalpy form (or the seed's
//! apparent-capacity form), and implicit backward Euler solved by Newton on PETSc.
//!
//! Energy is audited every step: input (∫P dt of the sources), losses (Robin flux and the
//! flux absorbed by fixed-temperature nodes) and the exact change of the lumped nodal enthalpy
//! H_I(θ_I) = m_I h(θ_I), with m_I = Σ_p N_I(x_p) m_p.

use crate::discretization::ShapeFunctions;
use crate::material::Thermal;
use crate::petsc::{Ksp, KspOutcome, Mat, MatKind, Petsc, PetscError, Vector};
use crate::physics::thermal::{point_fields, rate_entries, Influence};
use crate::scene::CapacityForm;

/// Boundary data on local nodes.
#[derive(Debug, Clone, Default)]
pub struct ThermalBoundary {
    /// (node, α dA_I) of Robin nodes (6.51)–(6.53), one entry per node.
    pub robin: Vec<(u32, f64)>,
    /// Ambient θ0 of the Robin flux.
    pub ambient: f64,
    /// (node, θ) of fixed-temperature nodes, sorted by node.
    pub fixed: Vec<(u32, f64)>,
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
    /// Lumped nodal mass m_I.
    pub mass: Vec<f64>,
    boundary: ThermalBoundary,
    is_fixed: Vec<bool>,
    theta_p: Vec<f64>,
    grad_p: Vec<[f64; 3]>,
    k_p: Vec<f64>,
    entries: Vec<f64>,
    rate: Vec<f64>,
}

impl<'a> ThermalSystem<'a> {
    /// Build over shape functions, influence domains, point volumes and masses.
    pub fn new(
        sf: &'a ShapeFunctions,
        infl: &'a Influence,
        volume: &'a [f64],
        point_mass: &[f64],
        material: &'a Thermal,
        boundary: ThermalBoundary,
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
            boundary,
            is_fixed,
            theta_p: vec![0.0; np],
            grad_p: vec![[0.0; 3]; np],
            k_p: vec![0.0; np],
            entries: vec![0.0; sf.n.len()],
            rate: vec![0.0; n_nodes],
        }
    }

    /// Number of nodes.
    pub fn n_nodes(&self) -> usize {
        self.mass.len()
    }

    /// Nodes that lie in no support (zero lumped mass): they carry no capacity and are held.
    pub fn orphan_nodes(&self) -> usize {
        self.mass.iter().filter(|&&m| m <= 0.0).count()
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

    /// Total stored enthalpy Σ_I m_I h(θ_I), summed in node order.
    pub fn stored_energy(&self, theta: &[f64]) -> f64 {
        self.mass.iter().zip(theta).map(|(&m, &t)| m * self.material.enthalpy(t)).sum()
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

    /// Energy lost through the boundary at rates R(θ): Robin flux plus what fixed nodes absorb.
    fn boundary_power(&self, theta: &[f64]) -> f64 {
        let robin: f64 = self
            .boundary
            .robin
            .iter()
            .filter(|(i, _)| !self.is_fixed[*i as usize])
            .map(|&(i, a)| a * (theta[i as usize] - self.boundary.ambient))
            .sum();
        let fixed: f64 = self.boundary.fixed.iter().map(|&(i, _)| self.rate[i as usize]).sum();
        robin + fixed
    }

    /// One forward Euler step (6.9). In enthalpy form H_I += Δt R_I and θ_I = h⁻¹(H_I/m_I);
    /// in the seed's form θ_I += Δt R_I / (m_I (c + c_L)(θ_I)).
    pub fn explicit_step(
        &mut self,
        theta: &mut [f64],
        dt: f64,
        power_p: &[f64],
        form: CapacityForm,
    ) -> StepEnergy {
        self.rates(theta, power_p);
        let input = dt * power_p.iter().sum::<f64>();
        let boundary_loss = dt * self.boundary_power(theta);
        for i in 0..theta.len() {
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
        StepEnergy { input, boundary_loss }
    }

    /// One backward Euler step solved by Newton: F_I(θ) = m_I (h(θ_I) − h(θ_I^n)) − Δt R_I(θ),
    /// tangent m_I (c + c_L)(θ_I) δ_IL − Δt ∂R_I/∂θ_L with ∂R/∂θ including the dk/dθ term;
    /// linear solves by KSP (options prefix `thermal_`). `theta` holds θ^n on entry and θ^{n+1}
    /// on a converged exit (unchanged on divergence).
    #[allow(clippy::too_many_arguments)]
    pub fn implicit_step<C>(
        &mut self,
        petsc: &Petsc,
        comm: &C,
        theta: &mut [f64],
        dt: f64,
        power_p: &[f64],
        newton_rtol: f64,
        max_newton: usize,
    ) -> Result<(StepOutcome, StepEnergy), PetscError>
    where
        C: mpi::traits::Communicator + mpi::traits::AsRaw<Raw = mpi::ffi::MPI_Comm>,
    {
        let n = theta.len();
        let h_old: Vec<f64> = theta.iter().map(|&t| self.material.enthalpy(t)).collect();
        let mut th = theta.to_vec();
        self.apply_fixed(&mut th);
        let pattern = self.pattern();
        let d_nnz: Vec<usize> = pattern.iter().map(|r| r.len()).collect();
        let o_nnz = vec![0usize; n];
        let mut a = Mat::new_square(petsc, comm, MatKind::Aij, n, &d_nnz, &o_nnz)?;
        let mut b = Vector::new(petsc, comm, n)?;
        let mut x = b.duplicate()?;
        let input = dt * power_p.iter().sum::<f64>();
        let scale =
            self.mass.iter().zip(&h_old).map(|(m, h)| (m * h).abs()).fold(0.0, f64::max).max(input.abs());
        let mut ksp_total = 0;
        for it in 1..=max_newton {
            self.rates(&th, power_p);
            let f: Vec<f64> = (0..n)
                .map(|i| {
                    if self.is_fixed[i] || self.mass[i] <= 0.0 {
                        0.0
                    } else {
                        self.mass[i] * (self.material.enthalpy(th[i]) - h_old[i]) - dt * self.rate[i]
                    }
                })
                .collect();
            let fmax = f.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if !fmax.is_finite() {
                return Ok((
                    StepOutcome::Diverged { reason: format!("residual not finite at Newton iteration {it}") },
                    StepEnergy::default(),
                ));
            }
            if fmax <= newton_rtol * scale && it > 1 {
                // The end pieces of c(θ) extend linearly (SS316L: c < 0 below −1459 K), so
                // h(θ) turns back up and has a second, unphysical root there. A long step can
                // converge to it (cube-uniform, dt = 1e-4 s: every node at −9949 K with the
                // energy audit exact). Reject a root where h is not increasing, so that the
                // driver halves dt.
                let bad = |i: usize| {
                    !self.is_fixed[i] && self.mass[i] > 0.0 && !(self.material.apparent_capacity(th[i]) > 0.0)
                };
                if let Some(i) = (0..n).find(|&i| bad(i)) {
                    return Ok((
                        StepOutcome::Diverged {
                            reason: format!(
                                "Newton converged to an unphysical temperature {:e} K at node {i} (dh/dθ <= 0 there)",
                                th[i]
                            ),
                        },
                        StepEnergy::default(),
                    ));
                }
                let boundary_loss = dt * self.boundary_power(&th);
                theta.copy_from_slice(&th);
                return Ok((
                    StepOutcome::Converged { newton: it - 1, ksp: ksp_total, residual: fmax },
                    StepEnergy { input, boundary_loss },
                ));
            }
            a.zero()?;
            self.assemble_tangent(&mut a, &th, dt)?;
            a.assemble()?;
            let rhs: Vec<f64> = f.iter().map(|v| -v).collect();
            b.set_local(&rhs)?;
            let mut ksp = Ksp::new(petsc, comm, &a, "thermal_")?;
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
            for i in 0..n {
                th[i] += dx[i];
            }
            if fmax <= newton_rtol * scale {
                // Converged on entry of the first iteration (nothing changes): accept.
            }
        }
        Ok((
            StepOutcome::Diverged { reason: format!("Newton did not converge in {max_newton} iterations") },
            StepEnergy::default(),
        ))
    }

    /// Column pattern of each node row: the union of the supports of its influence domain.
    fn pattern(&self) -> Vec<Vec<u32>> {
        let n = self.n_nodes();
        let sf = self.sf;
        // point of each entry
        let mut point_of = vec![0u32; sf.n.len()];
        for p in 0..sf.n_points() {
            for e in sf.range(p) {
                point_of[e] = p as u32;
            }
        }
        (0..n)
            .map(|i| {
                let mut cols: Vec<u32> = vec![i as u32];
                for &e in &self.infl.entries[self.infl.offsets[i]..self.infl.offsets[i + 1]] {
                    let p = point_of[e as usize] as usize;
                    cols.extend(sf.range(p).map(|f| sf.supports.nodes[f]));
                }
                cols.sort_unstable();
                cols.dedup();
                cols
            })
            .collect()
    }

    fn assemble_tangent(&self, a: &mut Mat<'_>, th: &[f64], dt: f64) -> Result<(), PetscError> {
        let sf = self.sf;
        let n = th.len();
        // Diagonal: capacity + Robin; rows of fixed/orphan nodes are the identity.
        for i in 0..n {
            let d = if self.is_fixed[i] || self.mass[i] <= 0.0 {
                1.0
            } else {
                self.mass[i] * self.material.apparent_capacity(th[i])
            };
            a.add_values(&[i as i32], &[i as i32], &[d])?;
        }
        for &(i, al) in &self.boundary.robin {
            if !self.is_fixed[i as usize] && self.mass[i as usize] > 0.0 {
                a.add_values(&[i as i32], &[i as i32], &[dt * al])?;
            }
        }
        let mut rows = Vec::new();
        let mut cols = Vec::new();
        let mut vals = Vec::new();
        for p in 0..sf.n_points() {
            let r = sf.range(p);
            let vk = self.volume[p] * self.k_p[p];
            let dk = self.volume[p] * self.material.conductivity_slope(self.theta_p[p]);
            let g = self.grad_p[p];
            rows.clear();
            cols.clear();
            vals.clear();
            for ea in r.clone() {
                let ia = sf.supports.nodes[ea] as usize;
                rows.push(if self.is_fixed[ia] || self.mass[ia] <= 0.0 { -1 } else { ia as i32 });
            }
            for eb in r.clone() {
                cols.push(sf.supports.nodes[eb] as i32);
            }
            for ea in r.clone() {
                let ga = sf.grad_n[ea];
                let ga_g = ga[0] * g[0] + ga[1] * g[1] + ga[2] * g[2];
                for eb in r.clone() {
                    let gb = sf.grad_n[eb];
                    // −Δt ∂R_a/∂θ_b = Δt v_p (k ∇N_a·∇N_b + k' N_b ∇N_a·∇θ_p)
                    vals.push(
                        dt * (vk * (ga[0] * gb[0] + ga[1] * gb[1] + ga[2] * gb[2]) + dk * sf.n[eb] * ga_g),
                    );
                }
            }
            // Negative row indices are ignored by PETSc (fixed/orphan rows stay identity).
            a.add_values(&rows, &cols, &vals)?;
        }
        Ok(())
    }
}
