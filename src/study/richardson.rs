//! Richardson extrapolation: observed order of convergence and the extrapolated value from
//! three solutions on successively finer discretizations.
//!
//! For sizes h1 > h2 > h3 and values q1, q2, q3 of a quantity that behaves like
//! q(h) = q* + b·h^p, the observed order p solves
//! (q1 − q2)/(q2 − q3) = (h1^p − h2^p)/(h2^p − h3^p). With a constant ratio r = h1/h2 = h2/h3
//! that is p = ln((q1 − q2)/(q2 − q3))/ln r; otherwise it is solved numerically (the right-hand
//! side is monotone in p). Then q* = q3 + (q3 − q2)/(r^p − 1) with r = h2/h3.
//!
//! Everything here is a pure function on slices; the study applies it per QoI and per group.

use serde::Serialize;

/// Relative tolerance under which two size ratios count as equal (closed-form order).
const RATIO_TOL: f64 = 1e-6;
/// Differences below this multiple of |q| are round-off: the sequence has converged.
const ROUNDOFF: f64 = 1e-12;
/// Orders searched by the numerical solve for non-constant ratios.
const ORDER_RANGE: (f64, f64) = (-32.0, 32.0);

/// Why three values gave no extrapolation, or that they did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Convergence {
    /// Monotone convergence with a positive observed order: p and q* are meaningful.
    Monotone,
    /// The differences are at round-off: q* is the finest value, p is undefined.
    Converged,
    /// The differences change sign: no order can be observed.
    Oscillatory,
    /// The differences grow under refinement (observed order ≤ 0).
    Diverging,
    /// The sizes are not distinct and positive, or a value is not finite.
    Invalid,
}

/// The result of one three-point Richardson estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    /// How the three values behave.
    pub convergence: Convergence,
    /// Observed order p (only for `Monotone`).
    pub order: Option<f64>,
    /// Extrapolated value q* (for `Monotone` and `Converged`).
    pub extrapolated: Option<f64>,
    /// Refinement ratio of the two finest sizes, h2/h3.
    pub ratio: f64,
}

/// Observed order and extrapolated value from three (size, value) pairs, in any order.
pub fn three_point(h: [f64; 3], q: [f64; 3]) -> Estimate {
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| h[b].total_cmp(&h[a]));
    let (h1, h2, h3) = (h[idx[0]], h[idx[1]], h[idx[2]]);
    let (q1, q2, q3) = (q[idx[0]], q[idx[1]], q[idx[2]]);
    let invalid =
        Estimate { convergence: Convergence::Invalid, order: None, extrapolated: None, ratio: f64::NAN };
    let finite = [h1, h2, h3, q1, q2, q3].iter().all(|v| v.is_finite());
    if !finite || !(h3 > 0.0) || !(h2 > h3) || !(h1 > h2) {
        return invalid;
    }
    let ratio = h2 / h3;
    let (d21, d32) = (q1 - q2, q2 - q3);
    let scale = q1.abs().max(q2.abs()).max(q3.abs()).max(f64::MIN_POSITIVE);
    if d21.abs() <= ROUNDOFF * scale && d32.abs() <= ROUNDOFF * scale {
        return Estimate { convergence: Convergence::Converged, order: None, extrapolated: Some(q3), ratio };
    }
    let e = d21 / d32;
    if !(e > 0.0) || !e.is_finite() {
        return Estimate { convergence: Convergence::Oscillatory, order: None, extrapolated: None, ratio };
    }
    let p = match observed_order(h1, h2, h3, e) {
        Some(p) => p,
        None => {
            return Estimate { convergence: Convergence::Diverging, order: None, extrapolated: None, ratio }
        }
    };
    if !(p > 0.0) {
        return Estimate { convergence: Convergence::Diverging, order: Some(p), extrapolated: None, ratio };
    }
    let extrapolated = q3 + (q3 - q2) / (ratio.powf(p) - 1.0);
    Estimate { convergence: Convergence::Monotone, order: Some(p), extrapolated: Some(extrapolated), ratio }
}

/// The order p with (h1^p − h2^p)/(h2^p − h3^p) = e, for h1 > h2 > h3 > 0 and e > 0.
/// Closed form for a constant ratio, bisection otherwise; `None` when outside the search range.
pub fn observed_order(h1: f64, h2: f64, h3: f64, e: f64) -> Option<f64> {
    let (r21, r32) = (h1 / h2, h2 / h3);
    if ((r21 - r32) / r32).abs() < RATIO_TOL {
        let p = e.ln() / r32.ln();
        return p.is_finite().then_some(p);
    }
    // g(p) = (x^p − y^p)/(y^p − 1) with x = h1/h3 > y = h2/h3 > 1 rises monotonically from 0
    // (p → −∞) to ∞ (p → ∞); solve ln g(p) = ln e by bisection.
    let (lx, ly) = ((h1 / h3).ln(), (h2 / h3).ln());
    let ln_g = |p: f64| -> f64 {
        if p.abs() < 1e-12 {
            return ((lx - ly) / ly).ln();
        }
        // x^p − y^p = y^p·expm1(p(lx − ly)), y^p − 1 = expm1(p·ly); the signs cancel.
        p * ly + (p * (lx - ly)).exp_m1().abs().ln() - (p * ly).exp_m1().abs().ln()
    };
    let target = e.ln();
    let (mut lo, mut hi) = ORDER_RANGE;
    if !(ln_g(lo) <= target && target <= ln_g(hi)) {
        return None;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if ln_g(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-14 * (1.0 + mid.abs()) {
            break;
        }
    }
    Some(0.5 * (lo + hi))
}

/// Richardson along a whole refinement sequence: the estimate of every consecutive triple,
/// coarse to fine, and the final one (from the three finest sizes).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Sequence {
    /// Sizes, coarse to fine.
    pub sizes: Vec<f64>,
    /// Values at those sizes.
    pub values: Vec<f64>,
    /// Estimates of the triples (0,1,2), (1,2,3), … (coarse to fine).
    pub triples: Vec<Estimate>,
    /// The estimate from the three finest sizes, if there are at least three.
    pub finest: Option<Estimate>,
}

/// Richardson along (size, value) pairs, in any order; repeated sizes are rejected by the
/// per-triple check (their estimates are `Invalid`).
pub fn sequence(pairs: &[(f64, f64)]) -> Sequence {
    let mut p: Vec<(f64, f64)> = pairs.to_vec();
    p.sort_by(|a, b| b.0.total_cmp(&a.0));
    let sizes: Vec<f64> = p.iter().map(|x| x.0).collect();
    let values: Vec<f64> = p.iter().map(|x| x.1).collect();
    let triples: Vec<Estimate> =
        p.windows(3).map(|w| three_point([w[0].0, w[1].0, w[2].0], [w[0].1, w[1].1, w[2].1])).collect();
    let finest = triples.last().copied();
    Sequence { sizes, values, triples, finest }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(a: f64, b: f64, p: f64) -> impl Fn(f64) -> f64 {
        move |h| a + b * h.powf(p)
    }

    #[test]
    fn constant_ratio_is_exact_on_power_law() {
        for &(p, r) in &[(1.0, 2.0), (2.0, 2.0), (1.0, 1.0 / 0.7), (3.0, 1.5), (0.5, 2.0)] {
            let f = model(300.0, 5.0e3, p);
            let h = [1e-2, 1e-2 / r, 1e-2 / (r * r)];
            let est = three_point(h, [f(h[0]), f(h[1]), f(h[2])]);
            assert_eq!(est.convergence, Convergence::Monotone);
            assert!((est.order.unwrap() - p).abs() < 1e-6, "p {p} r {r}: {est:?}");
            assert!((est.extrapolated.unwrap() - 300.0).abs() < 1e-8, "p {p} r {r}: {est:?}");
            assert!((est.ratio - r).abs() < 1e-12);
        }
    }

    #[test]
    fn varying_ratio_is_solved_numerically() {
        for &p in &[0.7, 1.0, 2.0, 4.0] {
            let f = model(-2.0, 0.3, p);
            let h = [1.0, 0.6, 0.2];
            let est = three_point(h, [f(h[0]), f(h[1]), f(h[2])]);
            assert_eq!(est.convergence, Convergence::Monotone);
            assert!((est.order.unwrap() - p).abs() < 1e-9, "{est:?}");
            assert!((est.extrapolated.unwrap() + 2.0).abs() < 1e-9, "{est:?}");
        }
    }

    #[test]
    fn decreasing_values_and_any_input_order() {
        let f = model(10.0, -4.0, 1.0);
        let h = [0.25, 1.0, 0.5];
        let est = three_point(h, [f(h[0]), f(h[1]), f(h[2])]);
        assert!((est.order.unwrap() - 1.0).abs() < 1e-12);
        assert!((est.extrapolated.unwrap() - 10.0).abs() < 1e-12);
    }

    #[test]
    fn degenerate_cases_are_classified() {
        let h = [4.0, 2.0, 1.0];
        assert_eq!(three_point(h, [5.0, 5.0, 5.0]).convergence, Convergence::Converged);
        assert_eq!(three_point(h, [5.0, 5.0, 5.0]).extrapolated, Some(5.0));
        assert_eq!(three_point(h, [1.0, 2.0, 1.5]).convergence, Convergence::Oscillatory);
        assert_eq!(three_point(h, [1.0, 1.1, 1.3]).convergence, Convergence::Diverging);
        assert_eq!(three_point([1.0, 1.0, 0.5], [1.0, 2.0, 3.0]).convergence, Convergence::Invalid);
        assert_eq!(three_point([1.0, 0.5, 0.0], [1.0, 2.0, 3.0]).convergence, Convergence::Invalid);
        assert_eq!(three_point(h, [f64::NAN, 2.0, 3.0]).convergence, Convergence::Invalid);
    }

    #[test]
    fn sequence_uses_the_finest_triple() {
        // q = 1 + h + 10 h^3: the order tends to 1 under refinement.
        let f = |h: f64| 1.0 + h + 10.0 * h.powi(3);
        let pairs: Vec<(f64, f64)> = [1.0, 0.5, 0.25, 0.125, 0.0625].iter().map(|&h| (h, f(h))).collect();
        let s = sequence(&pairs);
        assert_eq!(s.triples.len(), 3);
        let p: Vec<f64> = s.triples.iter().map(|e| e.order.unwrap()).collect();
        assert!((p[2] - 1.0).abs() < (p[0] - 1.0).abs());
        assert_eq!(s.finest, s.triples.last().copied());
        assert!(sequence(&pairs[..2]).finest.is_none());
    }
}
