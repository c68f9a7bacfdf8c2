//! Local maximum-entropy (LME) shape functions of one material point (6.38)–(6.41),
//! Arroyo & Ortiz (2006), and the push-forward of their gradients (6.22).
//!
//! With `y_I = x_p − x_I`, `Z_I = exp(−β|y_I|² + λ·y_I)` (6.38), `N_I = Z_I / Z` (6.39), the
//! multiplier λ minimizes the convex function `log Z(λ)`, whose gradient is the consistency
//! residual `r = Σ N_I y_I` (6.40) and whose Hessian is `J = Σ N_I y_I ⊗ y_I − r ⊗ r` (6.41).
//! `log Z` has a minimizer exactly when `x_p` lies strictly inside the convex hull of the
//! support (Gordan's alternative), so a failed solve means "support not admissible".
//! At the converged λ, holding the support and β fixed, `∇N_I = −N_I J⁻¹ y_I`
//! (Arroyo & Ortiz 2006, eq. 22; derived from `∂r/∂x + J ∂λ/∂x = 0`, `∂r/∂x = I − 2βJ`).
//!
//! The solve works in coordinates scaled by `h`: `ŷ = y/h`, `λ̂ = λh`, `β̂ = βh²`, so the
//! tolerances are relative to the nodal spacing.

/// Parameters of the LME solve.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LmeParams {
    /// Locality `γ_LME = β_p h_p²` (table 8.2: 1.2; useful range [0.8, 4]).
    pub gamma: f64,
    /// Convergence: `‖r‖ ≤ tolerance · h_p`.
    pub tolerance: f64,
    /// Maximum Newton iterations.
    pub max_iterations: u32,
}

impl Default for LmeParams {
    fn default() -> Self {
        LmeParams { gamma: 1.2, tolerance: 1e-14, max_iterations: 100 }
    }
}

impl LmeParams {
    /// Rejects non-physical parameters.
    pub fn validate(&self) -> Result<(), super::DiscretizationError> {
        let bad = |name, reason: String| Err(super::DiscretizationError::InvalidInput { name, reason });
        if !(self.gamma.is_finite() && self.gamma > 0.0) {
            return bad("lme.gamma", format!("must be > 0, got {}", self.gamma));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0 && self.tolerance < 1e-3) {
            return bad("lme.tolerance", format!("must be in (0, 1e-3), got {}", self.tolerance));
        }
        if self.max_iterations == 0 {
            return bad("lme.max_iterations", "must be ≥ 1".into());
        }
        Ok(())
    }
}

/// A converged solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmeOutcome {
    /// Newton iterations taken.
    pub iterations: u32,
    /// Whether a safeguard was needed: a shortened (backtracked) step or a regularized Hessian.
    pub fallback: bool,
    /// Final `‖r‖ / h`.
    pub residual: f64,
}

/// Why a solve failed (the point is outside or at the edge of the support's hull, or the
/// support is degenerate); the caller enlarges the support and retries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LmeFailure {
    /// Iteration limit reached with `‖r‖/h = residual`.
    NotConverged { iterations: u32, residual: f64 },
    /// `|λ| h` exceeded 1e8: `log Z` unbounded below, the point is not inside the hull.
    Diverged { iterations: u32 },
    /// No descent step found, or non-finite values.
    LineSearch { iterations: u32, residual: f64 },
    /// The Hessian at the solution is singular (support in a plane).
    SingularHessian,
}

impl std::fmt::Display for LmeFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LmeFailure::NotConverged { iterations, residual } => {
                write!(f, "Newton not converged after {iterations} iterations (|r|/h = {residual:.3e})")
            }
            LmeFailure::Diverged { iterations } => {
                write!(f, "λ diverged after {iterations} iterations (point outside the support hull)")
            }
            LmeFailure::LineSearch { iterations, residual } => {
                write!(f, "line search failed at iteration {iterations} (|r|/h = {residual:.3e})")
            }
            LmeFailure::SingularHessian => write!(f, "singular Hessian (degenerate support)"),
        }
    }
}

/// `log Z`, `r̂` and `Ĵ` at `λ̂`; writes the normalized `N` into `n`. Exponents are shifted by
/// their maximum for stability.
#[inline]
fn evaluate(yh: &[[f64; 3]], beta_h: f64, lam: &[f64; 3], n: &mut [f64]) -> (f64, [f64; 3], [[f64; 3]; 3]) {
    let mut fmax = f64::NEG_INFINITY;
    for (y, ni) in yh.iter().zip(n.iter_mut()) {
        let f = -beta_h * (y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
            + lam[0] * y[0]
            + lam[1] * y[1]
            + lam[2] * y[2];
        *ni = f;
        fmax = fmax.max(f);
    }
    let mut z = 0.0;
    for ni in n.iter_mut() {
        *ni = (*ni - fmax).exp();
        z += *ni;
    }
    let inv = 1.0 / z;
    let mut r = [0.0; 3];
    let mut m = [[0.0; 3]; 3];
    for (y, ni) in yh.iter().zip(n.iter_mut()) {
        *ni *= inv;
        let w = *ni;
        for a in 0..3 {
            r[a] += w * y[a];
            for b in a..3 {
                m[a][b] += w * y[a] * y[b];
            }
        }
    }
    for a in 0..3 {
        for b in a..3 {
            m[a][b] -= r[a] * r[b];
            m[b][a] = m[a][b];
        }
    }
    (fmax + z.ln(), r, m)
}

/// Cholesky solve of the SPD 3×3 system `(m + μI) x = b`; `None` if not positive definite.
#[inline]
fn cholesky_solve(m: &[[f64; 3]; 3], mu: f64, b: &[f64; 3]) -> Option<[f64; 3]> {
    let a00 = m[0][0] + mu;
    if a00.is_nan() || a00 <= 0.0 {
        return None;
    }
    let l00 = a00.sqrt();
    let l10 = m[1][0] / l00;
    let l20 = m[2][0] / l00;
    let a11 = m[1][1] + mu - l10 * l10;
    if a11.is_nan() || a11 <= 0.0 {
        return None;
    }
    let l11 = a11.sqrt();
    let l21 = (m[2][1] - l20 * l10) / l11;
    let a22 = m[2][2] + mu - l20 * l20 - l21 * l21;
    if a22.is_nan() || a22 <= 0.0 {
        return None;
    }
    let l22 = a22.sqrt();
    let z0 = b[0] / l00;
    let z1 = (b[1] - l10 * z0) / l11;
    let z2 = (b[2] - l20 * z0 - l21 * z1) / l22;
    let x2 = z2 / l22;
    let x1 = (z1 - l21 * x2) / l11;
    let x0 = (z0 - l10 * x1 - l20 * x2) / l00;
    Some([x0, x1, x2])
}

#[inline]
fn norm3(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// LME shape functions (6.38)–(6.40) with the Newton iteration (6.41) of one material point.
///
/// * `x_p` — the material point; `support` — coordinates of its support nodes;
/// * `beta` — locality `β_p` (6.38); `h` — length scale of the tolerances (`h_p = 2 r_p`);
/// * `lambda` — in: warm start (e.g. the previous step's λ, or zero), out: the converged λ;
/// * `n`, `grad` — outputs `N_I` and `∇N_I`, same length as `support`.
///
/// Safeguards: backtracking line search on the convex `log Z` (a step is accepted when it
/// satisfies Armijo's condition or decreases `‖r‖`), and a regularized Hessian `J + μI` when
/// `J` is not numerically positive definite. `grad` is used as scratch during the iteration,
/// so the kernel allocates nothing.
#[allow(clippy::too_many_arguments)]
pub fn lme_shape_functions(
    x_p: &[f64; 3],
    support: &[[f64; 3]],
    beta: f64,
    h: f64,
    lambda: &mut [f64; 3],
    n: &mut [f64],
    grad: &mut [[f64; 3]],
    params: &LmeParams,
) -> Result<LmeOutcome, LmeFailure> {
    assert_eq!(support.len(), n.len());
    assert_eq!(support.len(), grad.len());
    if support.len() < 4 {
        return Err(LmeFailure::SingularHessian);
    }
    let inv_h = 1.0 / h;
    for (y, x) in grad.iter_mut().zip(support) {
        *y = [(x_p[0] - x[0]) * inv_h, (x_p[1] - x[1]) * inv_h, (x_p[2] - x[2]) * inv_h];
    }
    let yh: &mut [[f64; 3]] = grad;
    let beta_h = beta * h * h;
    let mut lam = [lambda[0] * h, lambda[1] * h, lambda[2] * h];
    if !lam.iter().all(|v| v.is_finite()) {
        lam = [0.0; 3];
    }
    let (mut log_z, mut r, mut jac) = evaluate(yh, beta_h, &lam, n);
    let mut fallback = false;
    let mut it = 0u32;
    let tol = params.tolerance;
    loop {
        let rn = norm3(&r);
        if !rn.is_finite() || !log_z.is_finite() {
            return Err(LmeFailure::LineSearch { iterations: it, residual: rn });
        }
        if rn <= tol {
            break;
        }
        if it >= params.max_iterations {
            return Err(LmeFailure::NotConverged { iterations: it, residual: rn });
        }
        it += 1;
        // Newton direction d = −J⁻¹ r, regularized when J is not numerically SPD.
        let tr = jac[0][0] + jac[1][1] + jac[2][2];
        let neg_r = [-r[0], -r[1], -r[2]];
        let mut mu = 0.0;
        let d = loop {
            match cholesky_solve(&jac, mu, &neg_r) {
                Some(d) if d.iter().all(|v| v.is_finite()) => break d,
                _ => {
                    fallback = true;
                    mu = if mu == 0.0 { 1e-12 * tr.abs().max(1e-300) } else { 10.0 * mu };
                    if !mu.is_finite() || mu > 1e12 * tr.abs().max(1e-300) {
                        return Err(LmeFailure::SingularHessian);
                    }
                }
            }
        };
        let slope = r[0] * d[0] + r[1] * d[1] + r[2] * d[2]; // < 0 for a descent direction
        let mut t = 1.0;
        loop {
            let trial = [lam[0] + t * d[0], lam[1] + t * d[1], lam[2] + t * d[2]];
            let (lz, rt, jt) = evaluate(yh, beta_h, &trial, n);
            let armijo = lz <= log_z + 1e-4 * t * slope;
            if lz.is_finite() && (armijo || norm3(&rt) < rn) {
                lam = trial;
                log_z = lz;
                r = rt;
                jac = jt;
                break;
            }
            fallback = true;
            t *= 0.5;
            if t < 1e-10 {
                // Round-off floor: accept a residual within 1000× the tolerance.
                let (lz, rt, jt) = evaluate(yh, beta_h, &lam, n);
                if norm3(&rt) <= 1e3 * tol {
                    log_z = lz;
                    r = rt;
                    jac = jt;
                    break;
                }
                return Err(LmeFailure::LineSearch { iterations: it, residual: rn });
            }
        }
        if norm3(&lam) > 1e8 {
            return Err(LmeFailure::Diverged { iterations: it });
        }
        if norm3(&r) > tol && t < 1e-10 {
            break; // accepted at the round-off floor
        }
    }
    // ∇N_I = −N_I J⁻¹ y_I, with J = h² Ĵ and y = h ŷ: ∇N_I = −N_I Ĵ⁻¹ ŷ_I / h.
    let inv = invert_spd(&jac).ok_or(LmeFailure::SingularHessian)?;
    for (g, ni) in yh.iter_mut().zip(n.iter()) {
        let y = *g;
        let s = -ni * inv_h;
        *g = [
            s * (inv[0][0] * y[0] + inv[0][1] * y[1] + inv[0][2] * y[2]),
            s * (inv[1][0] * y[0] + inv[1][1] * y[1] + inv[1][2] * y[2]),
            s * (inv[2][0] * y[0] + inv[2][1] * y[1] + inv[2][2] * y[2]),
        ];
    }
    *lambda = [lam[0] * inv_h, lam[1] * inv_h, lam[2] * inv_h];
    Ok(LmeOutcome { iterations: it, fallback, residual: norm3(&r) })
}

/// Inverse of a symmetric 3×3 matrix by cofactors; `None` if (relatively) singular.
fn invert_spd(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let c00 = m[1][1] * m[2][2] - m[1][2] * m[2][1];
    let c01 = m[1][2] * m[2][0] - m[1][0] * m[2][2];
    let c02 = m[1][0] * m[2][1] - m[1][1] * m[2][0];
    let det = m[0][0] * c00 + m[0][1] * c01 + m[0][2] * c02;
    let scale = (m[0][0] + m[1][1] + m[2][2]).powi(3);
    if det.is_nan() || det <= 1e-14 * scale {
        return None;
    }
    let id = 1.0 / det;
    Some([
        [
            c00 * id,
            (m[0][2] * m[2][1] - m[0][1] * m[2][2]) * id,
            (m[0][1] * m[1][2] - m[0][2] * m[1][1]) * id,
        ],
        [
            c01 * id,
            (m[0][0] * m[2][2] - m[0][2] * m[2][0]) * id,
            (m[0][2] * m[1][0] - m[0][0] * m[1][2]) * id,
        ],
        [
            c02 * id,
            (m[0][1] * m[2][0] - m[0][0] * m[2][1]) * id,
            (m[0][0] * m[1][1] - m[0][1] * m[1][0]) * id,
        ],
    ])
}

/// Push-forward of shape function gradients (6.22): `∇N_{n+1} = ΔF⁻ᵀ ∇N_n`, i.e. the row
/// vector `∂N/∂x_{n+1} = ∂N/∂x_n · ΔF⁻¹`. `delta_f[i][j] = ΔF_ij`. Returns `false` (and leaves
/// `out` untouched) when `det ΔF ≤ 0` or is not finite.
pub fn push_forward_gradients(delta_f: &[[f64; 3]; 3], grad_prev: &[[f64; 3]], out: &mut [[f64; 3]]) -> bool {
    assert_eq!(grad_prev.len(), out.len());
    let m = delta_f;
    let c00 = m[1][1] * m[2][2] - m[1][2] * m[2][1];
    let c01 = m[1][2] * m[2][0] - m[1][0] * m[2][2];
    let c02 = m[1][0] * m[2][1] - m[1][1] * m[2][0];
    let det = m[0][0] * c00 + m[0][1] * c01 + m[0][2] * c02;
    if !(det.is_finite() && det > 0.0) {
        return false;
    }
    let id = 1.0 / det;
    // inv[i][j] = (ΔF⁻¹)_ij
    let inv = [
        [
            c00 * id,
            (m[0][2] * m[2][1] - m[0][1] * m[2][2]) * id,
            (m[0][1] * m[1][2] - m[0][2] * m[1][1]) * id,
        ],
        [
            c01 * id,
            (m[0][0] * m[2][2] - m[0][2] * m[2][0]) * id,
            (m[0][2] * m[1][0] - m[0][0] * m[1][2]) * id,
        ],
        [
            c02 * id,
            (m[0][1] * m[2][0] - m[0][0] * m[2][1]) * id,
            (m[0][0] * m[1][1] - m[0][1] * m[1][0]) * id,
        ],
    ];
    for (o, g) in out.iter_mut().zip(grad_prev) {
        // (ΔF⁻ᵀ g)_j = Σ_i (ΔF⁻¹)_ij g_i
        *o = std::array::from_fn(|j| inv[0][j] * g[0] + inv[1][j] * g[1] + inv[2][j] * g[2]);
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lattice() -> Vec<[f64; 3]> {
        let mut v = Vec::new();
        for i in -1..=1 {
            for j in -1..=1 {
                for k in -1..=1 {
                    v.push([i as f64, j as f64 * 1.1, k as f64 * 0.9]);
                }
            }
        }
        v
    }

    #[test]
    fn consistency_and_gradient_identities() {
        let sup = lattice();
        let x = [0.31, -0.22, 0.17];
        let (mut n, mut g) = (vec![0.0; sup.len()], vec![[0.0; 3]; sup.len()]);
        let mut lam = [0.0; 3];
        let p = LmeParams::default();
        let out = lme_shape_functions(&x, &sup, 1.2 / 4.0, 2.0, &mut lam, &mut n, &mut g, &p).unwrap();
        assert!(out.iterations < 20);
        let s: f64 = n.iter().sum();
        assert!((s - 1.0).abs() < 1e-14);
        for a in 0..3 {
            let xa: f64 = n.iter().zip(&sup).map(|(ni, xi)| ni * xi[a]).sum();
            assert!((xa - x[a]).abs() < 1e-13);
            for b in 0..3 {
                let m: f64 = g.iter().zip(&sup).map(|(gi, xi)| gi[b] * xi[a]).sum();
                let want = if a == b { 1.0 } else { 0.0 };
                assert!((m - want).abs() < 1e-12, "{a}{b}: {m}");
            }
        }
        // warm start from the converged λ needs no iteration
        let out2 = lme_shape_functions(&x, &sup, 1.2 / 4.0, 2.0, &mut lam, &mut n, &mut g, &p).unwrap();
        assert_eq!(out2.iterations, 0);
    }

    #[test]
    fn outside_point_fails_inside_edge_point_converges() {
        let sup = lattice();
        let (mut n, mut g) = (vec![0.0; sup.len()], vec![[0.0; 3]; sup.len()]);
        let p = LmeParams::default();
        let mut lam = [0.0; 3];
        let e =
            lme_shape_functions(&[1.2, 0.0, 0.0], &sup, 0.3, 2.0, &mut lam, &mut n, &mut g, &p).unwrap_err();
        assert!(
            matches!(
                e,
                LmeFailure::Diverged { .. } | LmeFailure::LineSearch { .. } | LmeFailure::NotConverged { .. }
            ),
            "{e:?}"
        );
        let mut lam = [0.0; 3];
        let ok =
            lme_shape_functions(&[0.999, 0.0, 0.0], &sup, 0.3, 2.0, &mut lam, &mut n, &mut g, &p).unwrap();
        assert!(ok.residual <= 1e-11);
    }

    #[test]
    fn push_forward_inverts_a_stretch() {
        let f = [[2.0, 0.0, 0.0], [0.0, 1.0, 0.5], [0.0, 0.0, 1.0]];
        let g = [[1.0, 1.0, 1.0]];
        let mut o = [[0.0; 3]];
        assert!(push_forward_gradients(&f, &g, &mut o));
        // ΔFᵀ o = g
        for j in 0..3 {
            let back: f64 = (0..3).map(|i| f[i][j] * o[0][i]).sum();
            assert!((back - g[0][j]).abs() < 1e-15);
        }
        assert!(!push_forward_gradients(&[[0.0; 3]; 3], &g, &mut o));
    }
}
