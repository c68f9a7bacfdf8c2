//! Thermo-elastic kernels at one material point (chapters 4 and 6): the Neo-Hooke
//! thermo-elastic solid (4.21)–(4.23) with the thermal Jacobian J_θ (4.2), written in the
//! updated-Lagrangian form of (6.15) and (6.22): the previous step is the reference, so the
//! point's residual needs the stress pulled back to it and the heat flux likewise.
//!
//! Every kernel is generic over the scalar (`f64` for residuals, a dual number for tangents):
//! the same code yields the value and, through [`point_tangent`], its exact derivatives with
//! respect to ΔF, θ_p and ∇θ_p (forward-mode automatic differentiation with `num-dual`). The
//! chain rule to nodal unknowns is written out by the assembler.

use nalgebra::{Matrix3, RealField, SMatrix, SVector, Vector3};
use num_dual::DualSVec64;

/// A Neo-Hooke thermo-elastic solid (4.9), (4.21)–(4.23) with constant parameters (the seed's
/// "perfectly elastic" material: K = 130 MPa, α_θ = 1.5e-5 1/K, ν = 0.25).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ElasticSolid {
    /// Compression modulus K [Pa].
    pub bulk: f64,
    /// Second Lamé constant μ [Pa].
    pub shear: f64,
    /// Thermal expansion coefficient α_θ [1/K] (4.2).
    pub expansion: f64,
    /// Reference temperature θ0 [K] (4.2): stress-free at θ0 and F = 1.
    pub reference_temperature: f64,
}

impl ElasticSolid {
    /// From K and Poisson's ratio ν: μ = 3K(1 − 2ν) / (2(1 + ν)) (8.4).
    pub fn from_bulk_poisson(bulk: f64, poisson: f64, expansion: f64, reference_temperature: f64) -> Self {
        let shear = 3.0 * bulk * (1.0 - 2.0 * poisson) / (2.0 * (1.0 + poisson));
        Self { bulk, shear, expansion, reference_temperature }
    }

    /// ln J_θ = 3 α_θ (θ − θ0) (4.2).
    pub fn ln_thermal_jacobian<D: RealField + Copy>(&self, theta: D) -> D {
        c::<D>(3.0 * self.expansion) * (theta - c(self.reference_temperature))
    }

    /// The P-wave modulus K + 4μ/3, the stiffness scale of the momentum rows.
    pub fn p_wave_modulus(&self) -> f64 {
        self.bulk + 4.0 / 3.0 * self.shear
    }
}

#[inline]
fn c<D: RealField + Copy>(v: f64) -> D {
    nalgebra::convert(v)
}

/// Kirchhoff stress τ = J σ of (4.21)–(4.23) with C_p = 1 (no plasticity):
/// τ = K ln J_e 1 + μ (b̄ − (tr b̄ / 3) 1), b̄ = J^{−2/3} F Fᵀ, ln J_e = ln J − ln J_θ.
/// `None` when det F ≤ 0 (an inverted point).
pub fn kirchhoff_stress<D: RealField + Copy>(
    s: &ElasticSolid,
    f: &Matrix3<D>,
    theta: D,
) -> Option<Matrix3<D>> {
    let j = f.determinant();
    if !(j > D::zero()) {
        return None;
    }
    let ln_je = j.ln() - s.ln_thermal_jacobian(theta);
    let b = f * f.transpose();
    let bbar = b * j.powf(c(-2.0 / 3.0));
    let tr3 = bbar.trace() / c(3.0);
    let mut tau = bbar * c::<D>(s.shear);
    for i in 0..3 {
        tau[(i, i)] += c::<D>(s.bulk) * ln_je - c::<D>(s.shear) * tr3;
    }
    Some(tau)
}

/// Cauchy stress σ = τ / det F (4.21).
pub fn cauchy_stress(s: &ElasticSolid, f: &Matrix3<f64>, theta: f64) -> Option<Matrix3<f64>> {
    kirchhoff_stress(s, f, theta).map(|t| t / f.determinant())
}

/// Pressure p = −tr σ / 3 and von Mises stress √(3/2) |dev σ| of a Cauchy stress.
pub fn pressure_and_von_mises(sigma: &Matrix3<f64>) -> (f64, f64) {
    let p = -sigma.trace() / 3.0;
    let mut dev = *sigma;
    for i in 0..3 {
        dev[(i, i)] += p;
    }
    (p, (1.5 * dev.norm_squared()).sqrt())
}

/// What one point contributes, per unit of its previous volume v_pn, to the nodal residuals
/// (6.15) in the previous configuration: with ∇N_I the gradients at x_pn,
///
/// - internal force R_u,I = v_pn P̃ ∇N_I, P̃ = det(ΔF) σ ΔF⁻ᵀ = τ ΔF⁻ᵀ / det F_n (the Piola
///   transform of σ ∇ₓN_I v_{n+1} with the push-forward (6.22) and v_{n+1} = det ΔF v_pn (6.26));
/// - conduction R_θ,I = v_pn ∇N_I·Q̃, Q̃ = det(ΔF) k ΔF⁻¹ ΔF⁻ᵀ ∇θ (∇θ in x_pn), which is
///   v_{n+1} k ∇ₓN_I·∇ₓθ of (6.15).
///
/// `df` = ΔF (6.25), `f_n` = F_n, `theta` = θ_p, `k` = k(θ_p) (a scalar of the same kind, so
/// its slope enters the tangent), `g` = Σ ∇N_J θ_J. `None` when det ΔF ≤ 0 or det F ≤ 0.
pub fn point_response<D: RealField + Copy>(
    s: &ElasticSolid,
    f_n: &Matrix3<f64>,
    df: &Matrix3<D>,
    theta: D,
    k: D,
    g: &Vector3<D>,
) -> Option<(Matrix3<D>, Vector3<D>)> {
    let jd = df.determinant();
    if !(jd > D::zero()) {
        return None;
    }
    let f = df * f_n.map(c::<D>);
    let tau = kirchhoff_stress(s, &f, theta)?;
    let inv = df.try_inverse()?;
    let p = tau * inv.transpose() * c::<D>(1.0 / f_n.determinant());
    let q = inv * (inv.transpose() * g) * (jd * k);
    Some((p, q))
}

/// The conduction part of [`point_response`] alone: Q̃ = det(ΔF) k ΔF⁻¹ ΔF⁻ᵀ ∇θ (6.15), for
/// solids whose stress comes from another kernel ([`crate::physics::constitutive`]). `None`
/// when det ΔF ≤ 0.
pub fn pulled_back_flux<D: RealField + Copy>(df: &Matrix3<D>, k: D, g: &Vector3<D>) -> Option<Vector3<D>> {
    let jd = df.determinant();
    if !(jd > D::zero()) {
        return None;
    }
    let inv = df.try_inverse()?;
    Some(inv * (inv.transpose() * g) * (jd * k))
}

/// [`pulled_back_flux`] with its exact derivatives with respect to the inputs of
/// [`point_tangent`] (ΔF row-major, θ_p, ∇θ_p); `k`, `dk` are k(θ_p) and its slope.
pub fn flux_tangent(
    df: &Matrix3<f64>,
    theta: f64,
    g: &Vector3<f64>,
    k: f64,
    dk: f64,
) -> Option<(Vector3<f64>, SMatrix<f64, 3, N_IN>)> {
    let x = tangent_inputs(df, theta, g);
    pulled_back_flux(df, k, g)?;
    let (v, jac) = num_dual::jacobian(
        |x: SVector<DualSVec64<N_IN>, N_IN>| {
            let df = Matrix3::from_fn(|i, j| x[3 * i + j]);
            let kd = (x[9] - DualSVec64::<N_IN>::from_re(theta)) * dk + k;
            let g = Vector3::new(x[10], x[11], x[12]);
            pulled_back_flux(&df, kd, &g).unwrap_or(Vector3::from_element(DualSVec64::from_re(f64::NAN)))
        },
        x,
    );
    Some((v, jac))
}

/// Inputs of [`point_tangent`]: ΔF row-major (9), θ_p, ∇θ_p (3).
pub const N_IN: usize = 13;

/// The input vector of [`point_tangent`] and [`flux_tangent`]: (ΔF_11, …, ΔF_33, θ, g_1, g_2, g_3).
fn tangent_inputs(df: &Matrix3<f64>, theta: f64, g: &Vector3<f64>) -> SVector<f64, N_IN> {
    let mut x = SVector::<f64, N_IN>::zeros();
    for i in 0..3 {
        for j in 0..3 {
            x[3 * i + j] = df[(i, j)];
        }
    }
    x[9] = theta;
    x.fixed_rows_mut::<3>(10).copy_from(g);
    x
}
/// Outputs: P̃ row-major (9), Q̃ (3).
pub const N_OUT: usize = 12;

/// Values and exact derivatives of [`point_response`]: `(values, d values / d inputs)` with
/// inputs (ΔF_11, ΔF_12, …, ΔF_33, θ, g_1, g_2, g_3) and outputs (P̃_11, …, P̃_33, Q̃_1,
/// Q̃_2, Q̃_3); `k` and `dk` are k(θ_p) and its slope. `None` for an inverted point.
pub fn point_tangent(
    s: &ElasticSolid,
    f_n: &Matrix3<f64>,
    df: &Matrix3<f64>,
    theta: f64,
    g: &Vector3<f64>,
    k: f64,
    dk: f64,
) -> Option<(SVector<f64, N_OUT>, SMatrix<f64, N_OUT, N_IN>)> {
    if !(df.determinant() > 0.0 && (df * f_n).determinant() > 0.0) {
        return None;
    }
    let x = tangent_inputs(df, theta, g);
    let (v, jac) = num_dual::jacobian(
        |x: SVector<DualSVec64<N_IN>, N_IN>| {
            let df = Matrix3::from_fn(|i, j| x[3 * i + j]);
            let th = x[9];
            // k(θ) to first order around θ_p: exact value and slope at θ_p.
            let kd = (th - DualSVec64::<N_IN>::from_re(theta)) * dk + k;
            let g = Vector3::new(x[10], x[11], x[12]);
            let mut out = SVector::<DualSVec64<N_IN>, N_OUT>::from_element(DualSVec64::from_re(f64::NAN));
            if let Some((p, q)) = point_response(s, f_n, &df, th, kd, &g) {
                for i in 0..3 {
                    for j in 0..3 {
                        out[3 * i + j] = p[(i, j)];
                    }
                    out[9 + i] = q[i];
                }
            }
            out
        },
        x,
    );
    Some((v, jac))
}

/// The stabilization (6.33)–(6.35) of one point in variational form. With dx_Ipn = x_In − x_pn
/// and the point's position and ΔF following the nodes (6.23), (6.25), the discrepancy (6.34)
/// is linear in the displacement increments: e_Ip = Σ_K A_IK Δu_K,
/// A_IK = δ_IK − N_K − ∇N_K·dx_Ipn. The penalty energy Π_p = Σ_I (w_I / 2) |e_Ip|²,
/// w_I = ε_s N_I / |dx_Ipn|, gives the force −∂Π_p/∂Δu_J = −Σ_I w_I A_IJ e_Ip on every support
/// node (the seed's E_I (6.35) is its I = J part), conserves linear momentum (Σ_K A_IK = 0
/// because Σ N_K = 1 and Σ ∇N_K = 0) and has the symmetric, constant tangent
/// Σ_I w_I A_IJ A_IK 1. Fills `a` (n×n row-major, row I) and `w` (n).
pub fn stabilization_operator(
    eps_s: f64,
    x_p: &[f64; 3],
    x_nodes: &[[f64; 3]],
    n: &[f64],
    grad: &[[f64; 3]],
    a: &mut Vec<f64>,
    w: &mut Vec<f64>,
) {
    let m = n.len();
    a.clear();
    a.resize(m * m, 0.0);
    w.clear();
    for i in 0..m {
        let dx = [x_nodes[i][0] - x_p[0], x_nodes[i][1] - x_p[1], x_nodes[i][2] - x_p[2]];
        let len = (dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2]).sqrt();
        w.push(if len > 0.0 { eps_s * n[i] / len } else { 0.0 });
        for k in 0..m {
            let gk = grad[k];
            let d = if i == k { 1.0 } else { 0.0 };
            a[i * m + k] = d - n[k] - (gk[0] * dx[0] + gk[1] * dx[1] + gk[2] * dx[2]);
        }
    }
}

/// The integration constraint (9.13) at every node: c_I = Σ_p ∇N_I(x_p) v_p, which must
/// vanish at inner nodes (and equal n da at outer ones) for a constant stress to be in
/// equilibrium. OTM's one-point nodal integration of LME functions violates it (§9.3); the
/// internal force of a constant stress σ at an inner node is exactly σ c_I. `c` (n_nodes)
/// is overwritten.
pub fn integration_constraint(
    sf: &crate::discretization::ShapeFunctions,
    volume: &[f64],
    c: &mut [[f64; 3]],
) {
    c.iter_mut().for_each(|v| *v = [0.0; 3]);
    for p in 0..sf.n_points() {
        for e in sf.range(p) {
            let i = sf.supports.nodes[e] as usize;
            for k in 0..3 {
                c[i][k] += sf.grad_n[e][k] * volume[p];
            }
        }
    }
}

/// Newmark constants (γ, β) for a step Δt (6.20): a_{n+1} = α1 (Δu) − α2 v_n − α3 a_n,
/// v_{n+1} = v_n + Δt ((1 − γ) a_n + γ a_{n+1}).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Newmark {
    /// γ (0.5 in the seed).
    pub gamma: f64,
    /// β (0.25 in the seed).
    pub beta: f64,
    /// Δt.
    pub dt: f64,
}

impl Newmark {
    /// The seed's trapezoidal rule: γ = 0.5, β = 0.25.
    pub fn trapezoidal(dt: f64) -> Self {
        Self { gamma: 0.5, beta: 0.25, dt }
    }
    /// a_{n+1} from the increment Δu and the previous v, a.
    pub fn acceleration(&self, du: f64, v: f64, a: f64) -> f64 {
        let (b, h) = (self.beta, self.dt);
        du / (b * h * h) - v / (b * h) - (0.5 / b - 1.0) * a
    }
    /// ∂a_{n+1}/∂Δu = 1 / (β Δt²).
    pub fn acceleration_slope(&self) -> f64 {
        1.0 / (self.beta * self.dt * self.dt)
    }
    /// v_{n+1}.
    pub fn velocity(&self, v: f64, a: f64, a_new: f64) -> f64 {
        v + self.dt * ((1.0 - self.gamma) * a + self.gamma * a_new)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn solid() -> ElasticSolid {
        ElasticSolid::from_bulk_poisson(130e6, 0.25, 1.5e-5, 300.0)
    }

    #[test]
    fn poisson_gives_the_seed_shear_modulus() {
        // E = 3K(1 − 2ν) = 195 MPa (the seed's liquid E, 8.3) and μ = E / (2(1 + ν)) = 78 MPa.
        let s = solid();
        assert!((s.shear - 78e6).abs() < 1e-6);
    }

    #[test]
    fn free_thermal_expansion_is_stress_free() {
        // F = J_θ^{1/3} 1: J_e = 1 and b̄ = 1, so τ = 0 to round-off.
        let s = solid();
        let th = 900.0;
        let f = Matrix3::identity() * (3.0 * s.expansion * (th - 300.0) / 3.0).exp();
        let tau = kirchhoff_stress(&s, &f, th).unwrap();
        assert!(tau.abs().max() < 1e-9 * s.bulk * s.expansion * 600.0, "{tau}");
    }

    #[test]
    fn constrained_heating_gives_the_closed_form_pressure() {
        // F = 1: ln J_e = −3α(θ − θ0), σ = −3 K α (θ − θ0) 1, deviator zero.
        let s = solid();
        let th = 500.0;
        let sig = cauchy_stress(&s, &Matrix3::identity(), th).unwrap();
        let (p, vm) = pressure_and_von_mises(&sig);
        let exact = 3.0 * s.bulk * s.expansion * (th - 300.0);
        assert!((p - exact).abs() <= 1e-12 * exact, "{p} vs {exact}");
        assert!(vm <= 1e-9 * exact);
    }

    #[test]
    fn simple_shear_has_the_neo_hooke_shear_stress() {
        // F = 1 + γ e1⊗e2 at θ0: J = 1, σ_12 = μ γ.
        let s = solid();
        let gam = 0.3;
        let mut f = Matrix3::identity();
        f[(0, 1)] = gam;
        let sig = cauchy_stress(&s, &f, 300.0).unwrap();
        assert!((sig[(0, 1)] - s.shear * gam).abs() < 1e-12 * s.shear, "{sig}");
    }

    #[test]
    fn inverted_points_are_refused() {
        let s = solid();
        let f = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -0.5));
        assert!(kirchhoff_stress(&s, &f, 300.0).is_none());
        let g = Vector3::zeros();
        assert!(point_tangent(&s, &Matrix3::identity(), &f, 300.0, &g, 20.0, 0.0).is_none());
    }

    /// The dual-number tangent against central differences of the f64 kernel, at several
    /// temperatures and finite strains.
    #[test]
    fn tangent_matches_central_differences() {
        let s = solid();
        let f_n = Matrix3::new(1.05, 0.1, 0.0, -0.02, 0.97, 0.04, 0.03, 0.0, 1.1);
        let (k0, dk) = (15.0, 0.0135);
        for (t, df) in [
            (300.0, Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)),
            (650.0, Matrix3::new(1.02, 0.15, -0.03, 0.05, 0.93, 0.02, -0.1, 0.04, 1.2)),
            (1400.0, Matrix3::new(0.8, -0.2, 0.1, 0.3, 1.3, 0.0, 0.05, -0.12, 0.9)),
        ] {
            let g = Vector3::new(1e5, -3e4, 2e6);
            let (v, jac) = point_tangent(&s, &f_n, &df, t, &g, k0, dk).unwrap();
            let eval = |x: &SVector<f64, N_IN>| -> SVector<f64, N_OUT> {
                let d = Matrix3::from_fn(|i, j| x[3 * i + j]);
                let th = x[9];
                let k = k0 + dk * (th - t);
                let (p, q) = point_response(&s, &f_n, &d, th, k, &Vector3::new(x[10], x[11], x[12])).unwrap();
                SVector::from_fn(|r, _| if r < 9 { p[(r / 3, r % 3)] } else { q[r - 9] })
            };
            let mut x = SVector::<f64, N_IN>::zeros();
            for r in 0..9 {
                x[r] = df[(r / 3, r % 3)];
            }
            x[9] = t;
            for l in 0..3 {
                x[10 + l] = g[l];
            }
            assert!((eval(&x) - v).abs().max() <= 1e-12 * v.abs().max());
            for col in 0..N_IN {
                let h = if col < 9 {
                    1e-6
                } else if col == 9 {
                    1e-3
                } else {
                    1.0
                };
                let (mut a, mut b) = (x, x);
                a[col] += h;
                b[col] -= h;
                let fd = (eval(&a) - eval(&b)) / (2.0 * h);
                for row in 0..N_OUT {
                    let scale = jac.row(row).abs().max().max(1e-30);
                    let err = (fd[row] - jac[(row, col)]).abs() / scale;
                    assert!(
                        err <= 1e-6,
                        "θ = {t}: d out[{row}] / d in[{col}]: {} vs FD {}",
                        jac[(row, col)],
                        fd[row]
                    );
                }
            }
        }
    }

    #[test]
    fn stabilization_vanishes_for_affine_increments_and_conserves_momentum() {
        // Four nodes of a tetrahedron with linear shape functions: e = 0 for any affine Δu,
        // and every column of A sums to zero over its rows… per row: Σ_K A_IK = 0.
        let x = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let xp = [0.25, 0.25, 0.25];
        let n = [0.25; 4];
        let grad = [[-1.0, -1.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let (mut a, mut w) = (Vec::new(), Vec::new());
        stabilization_operator(1e-8, &xp, &x, &n, &grad, &mut a, &mut w);
        for i in 0..4 {
            let row: f64 = (0..4).map(|k| a[i * 4 + k]).sum();
            assert!(row.abs() < 1e-15);
            // Affine Δu_K = G x_K + c (component-wise G x_K for one component).
            let du: Vec<f64> = x.iter().map(|p| 0.3 * p[0] - 0.7 * p[1] + 0.2 * p[2] + 0.5).collect();
            let e: f64 = (0..4).map(|k| a[i * 4 + k] * du[k]).sum();
            assert!(e.abs() < 1e-15, "{e}");
        }
    }

    #[test]
    fn newmark_reproduces_constant_acceleration() {
        // u = a t²/2 from rest: the trapezoidal rule is exact for constant acceleration.
        let nm = Newmark::trapezoidal(1e-3);
        let acc = 2.0;
        let (mut u, mut v, mut a) = (0.0, 0.0, acc);
        for k in 1..=10 {
            let t = k as f64 * nm.dt;
            let u_new = 0.5 * acc * t * t;
            let a_new = nm.acceleration(u_new - u, v, a);
            v = nm.velocity(v, a, a_new);
            a = a_new;
            u = u_new;
            assert!((a - acc).abs() < 1e-9 && (v - acc * t).abs() < 1e-12);
        }
    }
}
