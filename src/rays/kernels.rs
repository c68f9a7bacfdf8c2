//! Pure kernels of the ray tracer (chapter 7): absorption and normal weights (7.4), (7.9),
//! anchor point by bisection (7.7), specular reflection (7.10)–(7.11), ray placement in the
//! laser spot (5.6)–(5.7). No loops over rays or points beyond one ray's neighbourhood.

use crate::geometry::random::uniform;
pub(crate) use crate::geometry::vec3::{dot, norm};

/// Random stream of ray placement: stream `RAY_STREAM + level`, index `2·i` and `2·i + 1` for
/// the two coordinates of ray `i` of the level. The high bits (`"RAYS"`) keep it apart from
/// the geometry streams of [`crate::geometry::random::streams`].
pub const RAY_STREAM: u64 = 0x5241_5953_0000_0000;

#[inline]
pub(crate) fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
pub(crate) fn axpy(x: &[f64; 3], s: f64, d: &[f64; 3]) -> [f64; 3] {
    [x[0] + s * d[0], x[1] + s * d[1], x[2] + s * d[2]]
}
#[inline]
pub(crate) fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    norm(&sub(a, b))
}

/// Unnormalized Beer–Lambert weight `Z_p = exp(−β |x_r − x_p| / r_abs)` for distance `d < r_abs`,
/// 0 otherwise: (7.4) with extinction `β` (the seed's `β = 1`), and with `β = 1` also (7.9).
#[inline]
pub fn beer_lambert_z(d: f64, r_abs: f64, beta: f64) -> f64 {
    if d < r_abs {
        (-beta * d / r_abs).exp()
    } else {
        0.0
    }
}

/// Absorption weights `w_p^abs = Z_p / Σ_q Z_q` (7.4) of the points at `distances` (all within
/// `r_abs`), written to `out` in the same order. If every `Z` is 0 (empty input) `out` is empty.
pub fn absorption_weights(distances: &[f64], r_abs: f64, beta: f64, out: &mut Vec<f64>) {
    out.clear();
    out.extend(distances.iter().map(|&d| beer_lambert_z(d, r_abs, beta)));
    let s: f64 = out.iter().sum();
    if s > 0.0 {
        for w in out.iter_mut() {
            *w /= s;
        }
    } else {
        out.clear();
    }
}

/// Smoothed surface normal at the ray (7.8)–(7.9): `n_refl = Σ_p n_p w_p^norm` with
/// `w_p^norm = Z_p / Σ_q Z_q`, `Z_p = exp(−|x_p − x_r| / r_abs)`, normalized to unit length
/// (the seed's "normalize n_refl", fig. 7.5). Returns `None` when the weighted sum vanishes
/// (no surface information within `r_abs`, e.g. only interior points with zero normals).
pub fn smoothed_normal(normals: &[[f64; 3]], distances: &[f64], r_abs: f64) -> Option<[f64; 3]> {
    let mut n = [0.0; 3];
    let mut zs = 0.0;
    for (m, &d) in normals.iter().zip(distances) {
        let z = beer_lambert_z(d, r_abs, 1.0);
        zs += z;
        for k in 0..3 {
            n[k] += z * m[k];
        }
    }
    if !(zs > 0.0) {
        return None;
    }
    let len = norm(&n);
    if !(len > 1e-12 * zs) || !len.is_finite() {
        return None;
    }
    Some([n[0] / len, n[1] / len, n[2] / len])
}

/// Anchor point `x_c` (7.7): the intersection of the ray's path in this step, the segment of
/// length `Δs` from `x_prev` to `x_now` along the unit direction `dir`, with the detection
/// sphere `(center, r_det)` of the detecting point, approached by `iterations` bisection steps
/// starting from `x_c⁰ = x_now`: step `j` moves `x_c` by `Δs/2^{j+1}` forward when
/// `|x_c − x_p| > r_det` and backward otherwise. Ten iterations suffice (§7.3).
pub fn anchor_point(
    x_prev: &[f64; 3],
    x_now: &[f64; 3],
    dir: &[f64; 3],
    center: &[f64; 3],
    r_det: f64,
    iterations: u32,
) -> [f64; 3] {
    let ds = dist(x_now, x_prev);
    let mut xc = *x_now;
    let mut step = ds;
    for _ in 0..iterations {
        step *= 0.5;
        let s = if dist(&xc, center) > r_det { step } else { -step };
        xc = axpy(&xc, s, dir);
    }
    xc
}

/// Specular reflection (7.10)–(7.11) at the anchor point `x_c` with unit surface normal
/// `n_refl`: the position is mirrored at the plane through `x_c` normal to `n_refl`,
/// `x_r(t⁺) = x_r(t⁻) + 2d`, `d = [(x_c − x_r(t⁻))·n_refl] n_refl`, and the direction is the
/// mirrored incident direction `n_r(t⁺) = n_r(t⁻) − 2(n_r(t⁻)·n_refl) n_refl`. The latter is
/// (7.11)₁, `(x_r(t⁺) − x_c)/|x_r(t⁺) − x_c|`, whenever `x_c` lies behind `x_r(t⁻)` on the
/// incident path, and stays defined when `x_c = x_r(t⁻)`.
pub fn reflect(x_now: &[f64; 3], dir: &[f64; 3], x_c: &[f64; 3], n_refl: &[f64; 3]) -> ([f64; 3], [f64; 3]) {
    let dn = dot(&sub(x_c, x_now), n_refl);
    let x_new = axpy(x_now, 2.0 * dn, n_refl);
    let c = dot(dir, n_refl);
    let d = axpy(dir, -2.0 * c, n_refl);
    let l = norm(&d);
    let d = if l > 0.0 { [d[0] / l, d[1] / l, d[2] / l] } else { *dir };
    (x_new, d)
}

/// Cosine of the incidence angle of (7.11)₂ for unit vectors: `cos θ_in = |n_r · n_refl|`.
/// (The printed (7.11)₂ divides the product by its own modulus, which would give 0 or π; the
/// angle between the two unit vectors is meant.)
#[inline]
pub fn cos_incidence(dir: &[f64; 3], n_refl: &[f64; 3]) -> f64 {
    dot(dir, n_refl).abs().min(1.0)
}

/// Lateral offset `(r cos φ, r sin φ)` of ray `index` of level `level`, uniformly distributed
/// in the disk of radius `spot_radius`: `r = R √u₁`, `φ = 2π u₂`, with `u₁, u₂` from the
/// counter-based generator keyed by `(seed, RAY_STREAM + level, 2·index + {0, 1})`. The same
/// rays on any rank count and after a restart.
pub fn spot_offset(seed: u64, level: u64, index: u32, spot_radius: f64) -> [f64; 2] {
    let stream = RAY_STREAM.wrapping_add(level);
    let u1 = uniform(seed, stream, 2 * index as u64);
    let u2 = uniform(seed, stream, 2 * index as u64 + 1);
    let r = spot_radius * u1.sqrt();
    let phi = 2.0 * std::f64::consts::PI * u2;
    [r * phi.cos(), r * phi.sin()]
}

/// Ray weights of one level (5.7): `w_r = I_rad(r_r) / Σ_q I_rad(r_q)` from the intensities
/// `i_rad` at the rays' radial distances, written to `out`. If all intensities are zero the
/// weights are uniform, `1/n`.
pub fn level_weights(i_rad: &[f64], out: &mut Vec<f64>) {
    out.clear();
    let s: f64 = i_rad.iter().sum();
    if s > 0.0 && s.is_finite() {
        out.extend(i_rad.iter().map(|&i| i / s));
    } else if !i_rad.is_empty() {
        let w = 1.0 / i_rad.len() as f64;
        out.extend(std::iter::repeat_n(w, i_rad.len()));
    }
}

/// An orthonormal pair `(e₁, e₂)` spanning the plane normal to the unit vector `d` (the laser
/// spot plane). For the default `d = −e_z` it is `(e_x, e_y)`, so spot offsets are the lateral
/// `(x, y)` offsets of §5.1.
pub fn spot_basis(d: &[f64; 3]) -> ([f64; 3], [f64; 3]) {
    // e1: the projection of e_x (or e_y when d is almost along e_x) onto the plane.
    let a = if d[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
    let e1 = axpy(&a, -dot(&a, d), d);
    let l = norm(&e1);
    let e1 = [e1[0] / l, e1[1] / l, e1[2] / l];
    // e2 = e1 × d, so that (e1, e2) = (e_x, e_y) for d = −e_z.
    let e2 = [e1[1] * d[2] - e1[2] * d[1], e1[2] * d[0] - e1[0] * d[2], e1[0] * d[1] - e1[1] * d[0]];
    (e1, e2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anchor_converges_to_the_sphere() {
        let c = [0.0, 0.0, 0.0];
        let prev = [0.3, 0.0, 2.0];
        let now = [0.3, 0.0, 0.5];
        let x = anchor_point(&prev, &now, &[0.0, 0.0, -1.0], &c, 1.0, 30);
        assert!((dist(&x, &c) - 1.0).abs() < 1e-8);
        assert!(x[2] > 0.9);
    }

    #[test]
    fn reflection_is_specular() {
        let n = [0.0, 0.0, 1.0];
        let d = [0.6, 0.0, -0.8];
        let (x, e) = reflect(&[0.6, 0.0, -0.8], &d, &[0.0, 0.0, 0.0], &n);
        assert!((e[0] - 0.6).abs() < 1e-15 && (e[2] - 0.8).abs() < 1e-15);
        assert!((x[2] - 0.8).abs() < 1e-15 && (x[0] - 0.6).abs() < 1e-15);
    }

    #[test]
    fn default_spot_basis_is_lateral() {
        let (e1, e2) = spot_basis(&[0.0, 0.0, -1.0]);
        assert_eq!(e1, [1.0, 0.0, 0.0]);
        assert_eq!(e2, [0.0, 1.0, 0.0]);
        let d = [0.6, 0.0, -0.8];
        let (a, b) = spot_basis(&d);
        assert!(dot(&a, &d).abs() < 1e-15 && dot(&b, &d).abs() < 1e-15 && dot(&a, &b).abs() < 1e-15);
    }
}
