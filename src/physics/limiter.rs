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
        let (q_plus, q_minus) = (q * (hi - ti), q * (lo - ti));
        r_plus[i] = if p_plus > 0.0 { (q_plus / p_plus).min(1.0) } else { 1.0 };
        r_minus[i] = if p_minus < 0.0 { (q_minus / p_minus).min(1.0) } else { 1.0 };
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
                alpha[e] = if f > 0.0 { r_plus[i].min(r_minus[j]) } else { r_minus[i].min(r_plus[j]) };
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
}
