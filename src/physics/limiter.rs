//! Algebraic flux correction of the conduction operator (Kuzmin, Löhner and Turek,
//! "Flux-Corrected Transport"; Kuzmin, Shashkov and Svyatskiy, J. Comput. Phys. 228 (2009)
//! 3448): a discrete maximum principle for OTM conduction.
//!
//! K_IJ = Σ_p v_p k_p ∇N_I·∇N_J (6.15) has zero row sums, so its rate is
//! R_I = Σ_{J≠I} (−K_IJ)(θ_J − θ_I). Positive off-diagonals K_IJ > 0 (every point with 7 or
//! more support nodes adds some) make it anti-diffusive. The low-order operator drops them:
//! R^L_I = Σ_{J≠I} max(−K_IJ, 0)(θ_J − θ_I), an M-matrix with zero row sums, and
//! R_I = R^L_I + Σ_J f_IJ with the antidiffusive fluxes f_IJ = K⁺_IJ (θ_I − θ_J) = −f_JI.
//! The limited rate is R^L_I + Σ_J α_IJ f_IJ with symmetric α_IJ ∈ [0, 1] (Zalesak's limiter):
//! P_I^± = Σ_J max/min(0, f_IJ), Q_I^± = q_I (θ_I^max/min − θ_I) with q_I = Σ_{J≠I} max(−K_IJ, 0)
//! and θ_I^max/min over I and its columns, R_I^± = min(1, Q_I^±/P_I^±), and
//! α_IJ = min(R_I^+, R_J^−) where f_IJ > 0, min(R_I^−, R_J^+) where f_IJ < 0. Then
//! Σ_J α_IJ f_IJ ∈ [Q_I^−, Q_I^+]: at a local maximum no antidiffusive flux enters, at a local
//! minimum none leaves, so the operator is local-extremum diminishing. Fluxes are
//! antisymmetric and α symmetric, so Σ_I of the correction is zero: the energy audit stays
//! exact.
//!
//! Rows are the owned nodes, in row-compressed form: entries `offsets[i]..offsets[i + 1]`,
//! column `col[e]` (a local node index), value `k[e]` = K_IJ.

/// Row `i`'s Zalesak sums at θ: P_I^+ ≥ 0, P_I^− ≤ 0 of its unlimited antidiffusive fluxes,
/// and the bounds Q_I^+ = q_I (θ_I^max − θ_I) ≥ 0, Q_I^− = q_I (θ_I^min − θ_I) ≤ 0, with q_I.
struct RowBounds {
    p_plus: f64,
    p_minus: f64,
    q_plus: f64,
    q_minus: f64,
    q: f64,
}

fn row_bounds(
    i: usize,
    offsets: &[usize],
    col: &[u32],
    k: &[f64],
    theta: &[f64],
    free: &dyn Fn(usize) -> bool,
) -> RowBounds {
    let ti = theta[i];
    let (mut hi, mut lo) = (ti, ti);
    let (mut p_plus, mut p_minus, mut q) = (0.0, 0.0, 0.0);
    for e in offsets[i]..offsets[i + 1] {
        let j = col[e] as usize;
        if j == i {
            continue;
        }
        let tj = theta[j];
        hi = hi.max(tj);
        lo = lo.min(tj);
        let kij = k[e];
        if kij < 0.0 {
            q -= kij;
        } else if kij > 0.0 && free(i) && free(j) {
            let f = kij * (ti - tj);
            if f > 0.0 {
                p_plus += f;
            } else {
                p_minus += f;
            }
        }
    }
    RowBounds { p_plus, p_minus, q_plus: q * (hi - ti), q_minus: q * (lo - ti), q }
}

/// Zalesak's R_I^± of every owned row from K and θ (all local nodes, ghosts current);
/// `free(j)` is false for nodes whose value is prescribed (their fluxes are not limited).
pub fn zalesak_ratios(
    offsets: &[usize],
    col: &[u32],
    k: &[f64],
    theta: &[f64],
    free: &dyn Fn(usize) -> bool,
    r_plus: &mut [f64],
    r_minus: &mut [f64],
) {
    for i in 0..offsets.len() - 1 {
        let b = row_bounds(i, offsets, col, k, theta, free);
        r_plus[i] = if b.p_plus > 0.0 { (b.q_plus / b.p_plus).min(1.0) } else { 1.0 };
        r_minus[i] = if b.p_minus < 0.0 { (b.q_minus / b.p_minus).min(1.0) } else { 1.0 };
    }
}

/// Zalesak's α of the pair (I, J) with antidiffusive flux `f` = f_IJ.
fn zalesak_alpha(f: f64, i: usize, j: usize, r_plus: &[f64], r_minus: &[f64]) -> f64 {
    if f > 0.0 {
        r_plus[i].min(r_minus[j])
    } else {
        r_minus[i].min(r_plus[j])
    }
}

/// How far the limited flux of every owned row with the α given leaves its bounds at θ:
/// `excess[i]` = max(0, Σ_J α_IJ f_IJ − Q_I^+, Q_I^− − Σ_J α_IJ f_IJ) / (`capacity(i)` + q_I),
/// in kelvin when `capacity(i)` is m_I (c + c_L)(θ_I)/Δt (the temperature by which node I
/// can overshoot its neighbours through it). Zero for every row when α ≤ Zalesak's α at θ
/// (then Σ_J α_IJ f_IJ ∈ [Q_I^−, Q_I^+]): α frozen at an earlier iterate keeps the discrete
/// maximum principle at the solution only where this is small.
#[allow(clippy::too_many_arguments)]
pub fn bound_excess(
    offsets: &[usize],
    col: &[u32],
    k: &[f64],
    theta: &[f64],
    free: &dyn Fn(usize) -> bool,
    alpha: &[f64],
    capacity: &dyn Fn(usize) -> f64,
    excess: &mut [f64],
) {
    for i in 0..offsets.len() - 1 {
        let b = row_bounds(i, offsets, col, k, theta, free);
        let mut flux = 0.0;
        for e in offsets[i]..offsets[i + 1] {
            let j = col[e] as usize;
            if j != i && k[e] > 0.0 && free(i) && free(j) {
                flux += alpha[e] * k[e] * (theta[i] - theta[j]);
            }
        }
        let over = (flux - b.q_plus).max(b.q_minus - flux).max(0.0);
        excess[i] = if over > 0.0 { over / (capacity(i) + b.q) } else { 0.0 };
    }
}

/// α_IJ ← min(α_IJ, Zalesak's α at θ) on the owned rows, for the pairs with an end that
/// `needs(i)` (`r_plus`/`r_minus` at θ, ghosts forwarded; `needs` the same for a node on
/// every rank). Symmetric when α was, so the correction stays conservative. Only the pairs
/// at rows that leave their bounds are tightened: elsewhere α stays as it was, which keeps
/// round-off in nearly flat regions (where Zalesak's ratios Q/P are ill-conditioned) from
/// being amplified into α.
#[allow(clippy::too_many_arguments)]
pub fn tighten(
    offsets: &[usize],
    col: &[u32],
    k: &[f64],
    theta: &[f64],
    free: &dyn Fn(usize) -> bool,
    needs: &dyn Fn(usize) -> bool,
    (r_plus, r_minus): (&[f64], &[f64]),
    alpha: &mut [f64],
) {
    for i in 0..offsets.len() - 1 {
        for e in offsets[i]..offsets[i + 1] {
            let j = col[e] as usize;
            if j != i && k[e] > 0.0 && free(i) && free(j) && (needs(i) || needs(j)) {
                let z = zalesak_alpha(k[e] * (theta[i] - theta[j]), i, j, r_plus, r_minus);
                alpha[e] = alpha[e].min(z);
            }
        }
    }
}

/// The limited correction of every owned row, `corr[i] = −Σ_J (1 − α_IJ) f_IJ` (the limited
/// rate is the Galerkin rate plus it), and α of every entry (1 where nothing is limited).
/// `r_plus`/`r_minus` hold R^± of every local node (ghosts forwarded from their owners);
/// `None` keeps the α given (a frozen limiter: the correction is then smooth in θ).
#[allow(clippy::too_many_arguments)]
pub fn limited_correction(
    offsets: &[usize],
    col: &[u32],
    k: &[f64],
    theta: &[f64],
    free: &dyn Fn(usize) -> bool,
    ratios: Option<(&[f64], &[f64])>,
    alpha: &mut [f64],
    corr: &mut [f64],
) {
    for i in 0..offsets.len() - 1 {
        let mut c = 0.0;
        for e in offsets[i]..offsets[i + 1] {
            let j = col[e] as usize;
            let kij = k[e];
            if j == i || !(kij > 0.0) || !free(i) || !free(j) {
                alpha[e] = 1.0;
                continue;
            }
            let f = kij * (theta[i] - theta[j]);
            if let Some((r_plus, r_minus)) = ratios {
                alpha[e] = zalesak_alpha(f, i, j, r_plus, r_minus);
            }
            c -= (1.0 - alpha[e]) * f;
        }
        corr[i] = c;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three nodes in a row with a positive coupling between the outer two (a non-M-matrix
    /// K with zero row sums). Galerkin drives the hottest node hotter through the
    /// antidiffusive pair; the limited rate keeps every extremum from growing and sums to
    /// zero, and leaves a row with no limited pair at its Galerkin rate.
    #[test]
    fn limiter_keeps_extrema_and_conserves() {
        // K = [[2, -3, 1], [-3, 6, -3], [1, -3, 2]]: rows sum to zero, K_13 = 1 > 0.
        let offsets = [0, 3, 6, 9];
        let col = [0u32, 1, 2, 0, 1, 2, 0, 1, 2];
        let k = [2.0, -3.0, 1.0, -3.0, 6.0, -3.0, 1.0, -3.0, 2.0];
        let free = |_: usize| true;
        let galerkin = |th: &[f64]| -> Vec<f64> {
            (0..3).map(|i| -(0..3).map(|j| k[3 * i + j] * th[j]).sum::<f64>()).collect()
        };
        let limited = |th: &[f64]| -> Vec<f64> {
            let (mut rp, mut rm) = (vec![0.0; 3], vec![0.0; 3]);
            zalesak_ratios(&offsets, &col, &k, th, &free, &mut rp, &mut rm);
            let (mut a, mut c) = (vec![0.0; 9], vec![0.0; 3]);
            limited_correction(&offsets, &col, &k, th, &free, Some((&rp, &rm)), &mut a, &mut c);
            galerkin(th).iter().zip(&c).map(|(g, c)| g + c).collect()
        };
        // Node 0 is the hottest: Galerkin heats it further (R_0 > 0), the limited rate not.
        let th = [10.0, 9.5, 0.0];
        let g = galerkin(&th);
        assert!(g[0] > 0.0, "{g:?}");
        let l = limited(&th);
        assert!(l[0] <= 1e-12, "a maximum must not grow: {l:?}");
        assert!(l[2] >= -1e-12, "a minimum must not fall: {l:?}");
        assert!(l.iter().sum::<f64>().abs() < 1e-12, "conservative: {l:?}");
        // Node 1 the coldest: the pair (0, 2) sends heat into the hottest node 2, limited
        // there; the rate of the middle node is the Galerkin one.
        let th = [5.0, 0.0, 10.0];
        let (g, l) = (galerkin(&th), limited(&th));
        assert!(g[2] > l[2] && l[2] <= 1e-12 && (g[1] - l[1]).abs() < 1e-12, "{g:?} {l:?}");
    }

    /// An M-matrix K has nothing to correct.
    #[test]
    fn m_matrix_rows_are_left_alone() {
        let offsets = [0, 2, 5, 7];
        let col = [0u32, 1, 0, 1, 2, 1, 2];
        let k = [1.0, -1.0, -1.0, 2.0, -1.0, -1.0, 1.0];
        let th = [3.0, -1.0, 7.0];
        let (mut rp, mut rm) = (vec![0.0; 3], vec![0.0; 3]);
        zalesak_ratios(&offsets, &col, &k, &th, &|_| true, &mut rp, &mut rm);
        let (mut a, mut c) = (vec![0.0; 7], vec![0.0; 3]);
        limited_correction(&offsets, &col, &k, &th, &|_| true, Some((&rp, &rm)), &mut a, &mut c);
        assert_eq!(c, vec![0.0; 3]);
        assert!(a.iter().all(|&x| x == 1.0));
    }

    /// α frozen at an iterate where nothing needed limiting (α = 1, the Galerkin fluxes) does
    /// not keep the bounds at a θ where the hottest node is pushed hotter: `bound_excess`
    /// measures by how much (the flux beyond Q^+ over capacity + q), and after `tighten` the
    /// excess is zero, α stays symmetric and in [0, 1], and the correction sums to zero.
    #[test]
    fn tightening_a_frozen_alpha_restores_the_bounds() {
        let offsets = [0, 3, 6, 9];
        let col = [0u32, 1, 2, 0, 1, 2, 0, 1, 2];
        let k = [2.0, -3.0, 1.0, -3.0, 6.0, -3.0, 1.0, -3.0, 2.0];
        let free = |_: usize| true;
        let th = [10.0, 9.5, 0.0];
        let mut alpha = vec![1.0; 9];
        let cap = |_: usize| 4.0;
        let mut excess = vec![0.0; 3];
        bound_excess(&offsets, &col, &k, &th, &free, &alpha, &cap, &mut excess);
        // Row 0: f_02 = K_02 (θ_0 − θ_2) = 10 enters the maximum, Q_0^+ = 0, q_0 = 3.
        assert!((excess[0] - 10.0 / (4.0 + 3.0)).abs() < 1e-12, "{excess:?}");
        let (mut rp, mut rm) = (vec![0.0; 3], vec![0.0; 3]);
        zalesak_ratios(&offsets, &col, &k, &th, &free, &mut rp, &mut rm);
        tighten(&offsets, &col, &k, &th, &free, &|i| excess[i] > 0.0, (&rp, &rm), &mut alpha);
        assert!(alpha.iter().all(|a| (0.0..=1.0).contains(a)));
        assert_eq!(alpha[2], alpha[6], "symmetric");
        bound_excess(&offsets, &col, &k, &th, &free, &alpha, &cap, &mut excess);
        assert!(excess.iter().all(|&x| x == 0.0), "{excess:?}");
        let mut c = vec![0.0; 3];
        limited_correction(&offsets, &col, &k, &th, &free, None, &mut alpha, &mut c);
        assert!(c.iter().sum::<f64>().abs() < 1e-12, "{c:?}");
    }
}
