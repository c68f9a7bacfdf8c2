//! Physics as terms: each term of the nodal balance gives its part of the rate R_I(θ) and of
//! the tangent −∂R_I/∂θ_J, over material points (per support entry) or over boundary nodes.
//! The assembler ([`crate::solver::thermal::ThermalSystem`]) knows block sizes and sums, not
//! physics; which terms exist is decided once from the scene ([`crate::model::Model`]), and
//! a term a scene does not need is never built.
//!
//! The capacity (storage) term m_I (h(θ_I) − h(θ_I^n)) and fixed values are the time scheme's
//! and the constraint's, not rate terms: the assembler applies them.

use std::ops::Range;

use rayon::prelude::*;

use crate::discretization::ShapeFunctions;
use crate::material::Thermal;
use crate::physics::thermal::CHUNK;

/// Point fields of the current iterate that the point terms read.
#[derive(Debug, Clone, Copy)]
pub struct PointFields<'a> {
    /// Shape functions N, ∇N and supports.
    pub sf: &'a ShapeFunctions,
    /// Point volumes v_p.
    pub volume: &'a [f64],
    /// θ_p = Σ N_I θ_I.
    pub theta_p: &'a [f64],
    /// ∇θ_p = Σ ∇N_I θ_I.
    pub grad_p: &'a [[f64; 3]],
    /// Source power of each point P_p [W] (6.7), averaged over the step.
    pub power_p: &'a [f64],
}

/// A term of the thermal balance.
pub trait ThermalTerm: Send + Sync {
    /// Name for the model header and stage tables.
    fn name(&self) -> &'static str;
    /// Per-iteration point-wise preparation (material properties at θ_p), before any
    /// `add_point_*` call at this iterate.
    fn prepare(&mut self, _f: &PointFields<'_>) {}
    /// Adds the contributions of the points `points` to R_I of their support nodes, one value
    /// per support entry, in W: entry `e` of the cloud is `o[e − offsets[points.start]]`.
    fn add_point_rates(&self, _points: Range<usize>, _f: &PointFields<'_>, _o: &mut [f64]) {}
    /// Per-iteration preparation of the tangent (property slopes at θ_p), before any
    /// `add_point_tangent_row` call at this iterate.
    fn prepare_tangent(&mut self, _f: &PointFields<'_>) {}
    /// Adds row `a` (the `a`-th node of point `p`'s support) of p's block of −∂R_a/∂θ_b:
    /// `row[k]` for the k-th support node b, in W/K.
    fn add_point_tangent_row(&self, _p: usize, _a: usize, _f: &PointFields<'_>, _row: &mut [f64]) {}
    /// The step's nodal source powers `(local node, W)` averaged over the step (a surface flux
    /// (5.3); owned nodes only), given before any evaluation in the step. Terms that do not
    /// take nodal sources ignore them.
    fn set_nodal_sources(&mut self, _q: &[(u32, f64)]) {}
    /// Adds to the nodal rates R_I after the point contributions are summed.
    fn add_nodal_rate(&self, _theta: &[f64], _rate: &mut [f64]) {}
    /// Nodal diagonal entries of −∂R_I/∂θ_I: `(node, value)` (temperature-independent ones).
    fn nodal_tangent(&self) -> &[(u32, f64)] {
        &[]
    }
    /// −∂R_I/∂θ_I of node `i` at θ_I = `theta_i` [W/K]; by default the entry of
    /// [`Self::nodal_tangent`].
    fn nodal_tangent_at(&self, i: u32, _theta_i: f64) -> f64 {
        let nt = self.nodal_tangent();
        nt.binary_search_by_key(&i, |e| e.0).map_or(0.0, |k| nt[k].1)
    }
    /// Power leaving the body through this term at θ [W], over the nodes where `counts(i)`.
    fn outflow(&self, _theta: &[f64], _counts: &dyn Fn(usize) -> bool) -> f64 {
        0.0
    }
    /// Whether the term's rate is affine in θ (its tangent does not depend on θ).
    fn is_linear(&self) -> bool {
        false
    }
    /// Whether the term has point contributions (the assembler skips the point loop of a
    /// model without any).
    fn has_point_terms(&self) -> bool {
        false
    }
}

/// Heat conduction (6.3): R_I += −v_p k(θ_p) ∇N_I·∇θ_p, tangent
/// v_p (k ∇N_a·∇N_b + k'(θ_p) N_b ∇N_a·∇θ_p).
pub struct Conduction {
    material: Thermal,
    k_p: Vec<f64>,
    dk_p: Vec<f64>,
}

impl Conduction {
    /// Conduction with the material's k(θ).
    pub fn new(material: Thermal, n_points: usize) -> Self {
        Self { material, k_p: vec![0.0; n_points], dk_p: vec![0.0; n_points] }
    }

    /// k(θ_p) of the last [`ThermalTerm::prepare`].
    pub fn conductivity(&self) -> &[f64] {
        &self.k_p
    }
}

impl ThermalTerm for Conduction {
    fn name(&self) -> &'static str {
        "conduction"
    }

    fn prepare(&mut self, f: &PointFields<'_>) {
        let m = &self.material;
        self.k_p
            .par_iter_mut()
            .zip(f.theta_p.par_iter())
            .with_min_len(CHUNK)
            .for_each(|(k, &t)| *k = m.conductivity(t));
    }

    fn add_point_rates(&self, points: Range<usize>, f: &PointFields<'_>, o: &mut [f64]) {
        let offsets = &f.sf.supports.offsets;
        let e0 = offsets[points.start];
        let grad_n = &f.sf.grad_n[e0..offsets[points.end]];
        for p in points {
            let g = f.grad_p[p];
            let vk = f.volume[p] * self.k_p[p];
            let r = offsets[p] - e0..offsets[p + 1] - e0;
            for (o, dn) in o[r.clone()].iter_mut().zip(&grad_n[r]) {
                *o += -vk * (dn[0] * g[0] + dn[1] * g[1] + dn[2] * g[2]);
            }
        }
    }

    fn prepare_tangent(&mut self, f: &PointFields<'_>) {
        for (dk, &t) in self.dk_p.iter_mut().zip(f.theta_p) {
            *dk = self.material.conductivity_slope(t);
        }
    }

    fn add_point_tangent_row(&self, p: usize, a: usize, f: &PointFields<'_>, row: &mut [f64]) {
        let sf = f.sf;
        let r = sf.range(p);
        let vk = f.volume[p] * self.k_p[p];
        let dk = f.volume[p] * self.dk_p[p];
        let g = f.grad_p[p];
        let ga = sf.grad_n[r.start + a];
        let ga_g = ga[0] * g[0] + ga[1] * g[1] + ga[2] * g[2];
        for (k, eb) in r.enumerate() {
            let gb = sf.grad_n[eb];
            row[k] += vk * (ga[0] * gb[0] + ga[1] * gb[1] + ga[2] * gb[2]) + dk * sf.n[eb] * ga_g;
        }
    }

    fn is_linear(&self) -> bool {
        self.material.is_constant()
    }

    fn has_point_terms(&self) -> bool {
        true
    }
}

/// A volumetric heat source given per point (laser sources of chapter 5, rays of chapter 7,
/// uniform heating): R_I += N_I(x_p) P_p (6.7).
pub struct PointSource;

impl ThermalTerm for PointSource {
    fn name(&self) -> &'static str {
        "source"
    }

    fn add_point_rates(&self, points: Range<usize>, f: &PointFields<'_>, o: &mut [f64]) {
        let offsets = &f.sf.supports.offsets;
        let e0 = offsets[points.start];
        let n = &f.sf.n[e0..offsets[points.end]];
        for p in points {
            let pw = f.power_p[p];
            let r = offsets[p] - e0..offsets[p + 1] - e0;
            for (o, n) in o[r.clone()].iter_mut().zip(&n[r]) {
                *o += n * pw;
            }
        }
    }

    fn is_linear(&self) -> bool {
        true
    }

    fn has_point_terms(&self) -> bool {
        true
    }
}

/// The Robin penalty flux (6.51)–(6.53) on boundary nodes: R_I −= α dA_I (θ_I − θ0), once
/// per boundary node.
pub struct Robin {
    /// (node, α dA_I).
    entries: Vec<(u32, f64)>,
    ambient: f64,
}

impl Robin {
    /// Robin entries (node, α dA_I) and the ambient θ0.
    pub fn new(entries: Vec<(u32, f64)>, ambient: f64) -> Self {
        Self { entries, ambient }
    }
}

impl ThermalTerm for Robin {
    fn name(&self) -> &'static str {
        "robin"
    }

    fn add_nodal_rate(&self, theta: &[f64], rate: &mut [f64]) {
        for &(i, a) in &self.entries {
            rate[i as usize] -= a * (theta[i as usize] - self.ambient);
        }
    }

    fn nodal_tangent(&self) -> &[(u32, f64)] {
        &self.entries
    }

    fn is_linear(&self) -> bool {
        true
    }

    fn outflow(&self, theta: &[f64], counts: &dyn Fn(usize) -> bool) -> f64 {
        self.entries
            .iter()
            .filter(|(i, _)| counts(*i as usize))
            .map(|&(i, a)| a * (theta[i as usize] - self.ambient))
            .sum()
    }
}

/// A laser surface flux (5.3) as nodal powers: R_I += Q_I = ∫_Γ N_I q dA
/// ([`crate::laser::SurfaceFlux::nodal_powers`]), once per owned boundary node. q does not
/// depend on θ, so the term has no tangent; its power is the step's input, not an outflow.
#[derive(Debug, Default)]
pub struct SurfaceFlux {
    /// (local node, Q_I [W]) of the current step.
    entries: Vec<(u32, f64)>,
}

impl ThermalTerm for SurfaceFlux {
    fn name(&self) -> &'static str {
        "surface_flux"
    }

    fn set_nodal_sources(&mut self, q: &[(u32, f64)]) {
        self.entries.clear();
        self.entries.extend_from_slice(q);
    }

    fn add_nodal_rate(&self, _theta: &[f64], rate: &mut [f64]) {
        for &(i, q) in &self.entries {
            rate[i as usize] += q;
        }
    }

    fn is_linear(&self) -> bool {
        true
    }
}

/// Stefan–Boltzmann constant σ [W/(m² K⁴)] (CODATA 2018, exact in SI).
pub const STEFAN_BOLTZMANN: f64 = 5.670_374_419e-8;

/// Surface radiation (4.38)₂ on boundary nodes: R_I −= σ ε dA_I (θ_I⁴ − θ0⁴), once per owned
/// boundary node; tangent 4 σ ε dA_I θ_I³.
pub struct Radiation {
    /// (node, σ ε dA_I), sorted by node.
    entries: Vec<(u32, f64)>,
    ambient4: f64,
}

impl Radiation {
    /// Radiation entries (node, σ ε dA_I) sorted by node, and the ambient θ0.
    pub fn new(entries: Vec<(u32, f64)>, ambient: f64) -> Self {
        Self { entries, ambient4: ambient.powi(4) }
    }
}

impl ThermalTerm for Radiation {
    fn name(&self) -> &'static str {
        "radiation"
    }

    fn add_nodal_rate(&self, theta: &[f64], rate: &mut [f64]) {
        for &(i, a) in &self.entries {
            rate[i as usize] -= a * (theta[i as usize].powi(4) - self.ambient4);
        }
    }

    fn nodal_tangent_at(&self, i: u32, theta_i: f64) -> f64 {
        self.entries
            .binary_search_by_key(&i, |e| e.0)
            .map_or(0.0, |k| 4.0 * self.entries[k].1 * theta_i.powi(3))
    }

    fn outflow(&self, theta: &[f64], counts: &dyn Fn(usize) -> bool) -> f64 {
        self.entries
            .iter()
            .filter(|(i, _)| counts(*i as usize))
            .map(|&(i, a)| a * (theta[i as usize].powi(4) - self.ambient4))
            .sum()
    }
}
