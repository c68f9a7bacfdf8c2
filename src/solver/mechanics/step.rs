//! One thermo-mechanical step as the nonlinear system Newton solves (fig. 6.3, (6.13)–(6.21)):
//! the residual and the tangent of the internal forces, conduction, inertia, stabilization,
//! gravity, walls and fixed values over the points and nodes of this rank.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::parallel::Decomposition;
use crate::petsc::{Mat, PetscError};
use crate::physics::constitutive::{self, ConstitutiveModel, PointHistory};
use crate::physics::mechanics::{
    flux_tangent, point_response, point_tangent, pulled_back_flux, stabilization_operator, ElasticSolid,
    Newmark, N_IN, N_OUT,
};
use crate::physics::thermal::CHUNK;
use crate::setup::Problem;
use crate::solver::newton::{NonlinearSystem, SystemError};

pub(super) enum Solved {
    /// `fixed_heat`: heat [J] the fixed temperatures put in over the step (all ranks).
    Converged {
        x: Vec<f64>,
        newton: usize,
        ksp: usize,
        history: Vec<f64>,
        fixed_heat: f64,
    },
    Diverged(String),
}

/// The solid law of a step.
pub(super) enum Law<'a> {
    /// The Neo-Hooke thermo-elastic solid (4.21)–(4.23).
    Elastic(&'a ElasticSolid),
    /// The phase-change model of chapter 4 with each local point's history at t_n (read,
    /// never written: Newton iterates commit nothing).
    Full { model: &'a ConstitutiveModel, history: Vec<PointHistory> },
}

/// What the law of point `p` gives at (ΔF, θ_p, ∇θ_p): P̃ and Q̃ of (6.15), or why not.
#[allow(clippy::too_many_arguments)]
fn law_response(
    law: &Law<'_>,
    p: usize,
    f_n: &Matrix3<f64>,
    df: &Matrix3<f64>,
    th: f64,
    k: f64,
    g: &Vector3<f64>,
    dt: f64,
) -> Result<(Matrix3<f64>, Vector3<f64>), String> {
    match law {
        Law::Elastic(s) => point_response(s, f_n, df, th, k, g)
            .ok_or_else(|| "is inverted (det ΔF or det F <= 0)".to_owned()),
        Law::Full { model, history } => {
            let u = constitutive::point_update(model, &history[p], f_n, df, th, dt)
                .map_err(|e| format!("({e})"))?;
            let inv = df.try_inverse().ok_or_else(|| "is inverted (det ΔF <= 0)".to_owned())?;
            let pk = u.tau * inv.transpose() * (1.0 / f_n.determinant());
            let q = pulled_back_flux(df, k, g).ok_or_else(|| "is inverted (det ΔF <= 0)".to_owned())?;
            Ok((pk, q))
        }
    }
}

/// d(P̃, Q̃)/d(ΔF, θ_p, ∇θ_p) of [`law_response`] (rows P̃ row-major then Q̃, columns as
/// [`crate::physics::mechanics::point_tangent`]'s inputs). The phase is frozen at θ_p's.
#[allow(clippy::too_many_arguments)]
fn law_tangent(
    law: &Law<'_>,
    p: usize,
    f_n: &Matrix3<f64>,
    df: &Matrix3<f64>,
    th: f64,
    g: &Vector3<f64>,
    k: f64,
    dk: f64,
    dt: f64,
) -> Option<nalgebra::SMatrix<f64, N_OUT, N_IN>> {
    match law {
        Law::Elastic(s) => point_tangent(s, f_n, df, th, g, k, dk).map(|(_, j)| j),
        Law::Full { model, history } => {
            let t = constitutive::point_tangent(model, &history[p], f_n, df, th, dt).ok()?;
            let (_, jq) = flux_tangent(df, th, g, k, dk)?;
            let mut jac = nalgebra::SMatrix::<f64, N_OUT, N_IN>::zeros();
            for r in 0..9 {
                for c in 0..constitutive::N_IN {
                    jac[(r, c)] = t.dp_tilde[(r, c)];
                }
            }
            for r in 0..3 {
                for c in 0..N_IN {
                    jac[(9 + r, c)] = jq[(r, c)];
                }
            }
            Some(jac)
        }
    }
}

/// One thermo-mechanical step as the nonlinear system Newton solves: unknowns per node
/// (Δu_x, Δu_y, Δu_z, θ); rows scaled by `s_u` (momentum) and `s_th` (energy).
pub(super) struct TmStep<'a> {
    pub(super) p: &'a Problem,
    pub(super) law: Law<'a>,
    pub(super) f_n: Vec<Matrix3<f64>>,
    pub(super) mass: Vec<f64>,
    pub(super) v_n: Vec<[f64; 3]>,
    pub(super) a_n: Vec<[f64; 3]>,
    pub(super) h_n: Vec<f64>,
    /// Newmark (6.20) for u; `None` = quasi-static.
    pub(super) newmark: Option<Newmark>,
    pub(super) dt: f64,
    pub(super) power: Vec<f64>,
    pub(super) gravity: [f64; 3],
    /// External nodal loads of the local nodes frozen over the step (the CSF load (6.16));
    /// empty = none. No tangent.
    pub(super) load: Vec<[f64; 3]>,
    pub(super) eps_s: f64,
    /// Rows held at `target` (fixed components and temperatures, nodes in no support).
    pub(super) constrained: Vec<bool>,
    pub(super) target: Vec<f64>,
    pub(super) s_u: f64,
    pub(super) s_th: f64,
    /// Length scale of the cloud (mean point volume^⅓): constrained u rows are (Δu − Δū)/L.
    pub(super) len: f64,
    /// Rigid-wall entries `(local owned node, unit normal, ε_c)` (6.47).
    pub(super) walls: Vec<(usize, [f64; 3], f64)>,
    /// u_n of the local nodes (the wall gap (6.48) is (u_n + Δu)·n).
    pub(super) u_n: Vec<[f64; 3]>,
    /// Nodes whose rows this rank assembles (the first local ones).
    pub(super) n_owned: usize,
    /// Global block row of every local node.
    pub(super) rows: Vec<u64>,
    pub(super) x: Vec<f64>,
    pub(super) bad: Option<String>,
    pub(super) entries: Vec<[f64; 4]>,
    /// Σ over this rank's owned fixed-temperature nodes (with mass) of their unconstrained
    /// energy residual m_I (h(θ_I) − h_I^n) + Δt (Robin) − Δt R_I at the last residual: the
    /// heat [J] the held temperature put into the body in the step (its negative leaves
    /// through the fixed face), for the energy audit.
    pub(super) fixed_heat: f64,
}

/// Kinematics of a point from the nodal increments: ΔF (6.25), θ_p, ∇θ_p in x_pn.
pub(super) fn point_kinematics(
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
        let jac = law_tangent(&self.law, p, &self.f_n[p], &df, th, &g, k, dk, self.dt)?;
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
    pub(super) fn with_f_n(mut self, f: &[[f64; 9]]) -> Self {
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
        let bad: Option<(u64, String)> = chunks
            .into_par_iter()
            .map(|(range, o)| {
                let e0 = offsets[range.start];
                let (mut xs, mut sa, mut sw) = (Vec::new(), Vec::new(), Vec::new());
                for p in range {
                    let (df, th, g) = point_kinematics(sf, p, x);
                    let k = mat.conductivity(th);
                    let (pk, q) = match law_response(&this.law, p, &this.f_n[p], &df, th, k, &g, this.dt) {
                        Ok(r) => r,
                        Err(why) => return Some((cloud.point_gid[p], why)),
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
                    (Some(x), Some(y)) => Some(if x.0 <= y.0 { x } else { y }),
                    (a, b) => a.or(b),
                },
            );
        self.entries = entries;
        self.bad = bad.map(|(g, why)| format!("material point {g} {why}"));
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
        self.fixed_heat = 0.0;
        for i in 0..self.n_owned {
            let mut s = [wall[i][0], wall[i][1], wall[i][2], 0.0];
            if let Some(p) = self.load.get(i) {
                for c in 0..3 {
                    s[c] -= p[c];
                }
            }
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
            if self.constrained[4 * i + 3] && self.mass[i] > 0.0 {
                self.fixed_heat += s[3];
            }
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
