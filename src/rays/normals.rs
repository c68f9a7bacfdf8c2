//! Material point normals from the color gradient (6.17)–(6.18), used by the reflection
//! normal (7.8).
//!
//! The nodal color gradient is the nodal gradient of the point masses (6.17),
//! `c_I = Σ_{p ∈ inf(I)} ∇N_I(x_p) m_p`, interpolated to the points (6.18),
//! `c_p = Σ_{I ∈ sup(p)} N_I(x_p) c_I`, and normalized, `n_p = c_p / |c_p|` (7.8). Since
//! `Σ_p ∇N_I m_p ≈ ρ ∫ ∇N_I dv = ρ ∮ N_I n da`, `c_I` vanishes in the interior and points along
//! the *outward* normal at the free surface; an incident ray therefore has `n_r · n_refl < 0`
//! (fig. 7.4(b)).
//!
//! In the interior `c_p` is round-off and discretization noise, whose direction is meaningless
//! once normalized; points with `|c_p| <= threshold · max_q |c_q|` get a zero normal (the seed's
//! ch. 9 uses the same kind of cut-off on the color gradient). With `threshold = 0` only exactly
//! vanishing gradients are zeroed, as in (7.8). On a regular Kuhn cloud the interior gradient
//! is round-off (≤ 1e-15 of the maximum) but systematic: normalized, it outweighs the surface
//! normals in (7.9) and tilts n_refl on a flat face by ~50°, so the scene default is 1e-8. On
//! TetGen clouds the interior gradient is discretization error of 1e-2 … 0.5 of the maximum
//! (fig. 9.4), which no cut-off separates from the surface; r_abs-weighting (7.9) averages it.
//!
//! One implementation with the surface geometry: [`point_normals_on`] is
//! [`crate::physics::surface::point_normals_on`], which on a partitioned cloud scatters `c_I`
//! from the owned points, reverse-adds it onto the owners and forwards it to the ghosts before
//! (6.18), and takes the cut-off's maximum over all ranks; [`point_normals`] is its one-rank
//! form (the ray targets are built on the whole cloud on every rank today).

use crate::discretization::ShapeFunctions;
use crate::physics::surface;

use super::error::{in_range, RayError, Result};
use super::params::NormalWeighting;

/// Nodal color gradients `c_I` (6.17) of `n_nodes` nodes from the shape functions and the
/// point colors (masses `m_p`, or volumes `v_p` as in ch. 9): the kernel of
/// [`crate::physics::surface`], shared with the surface tension. Sequential scatter in point
/// order, so the result is deterministic.
pub fn nodal_color_gradient(shape: &ShapeFunctions, color: &[f64], n_nodes: usize) -> Result<Vec<[f64; 3]>> {
    check(shape, color, n_nodes)?;
    Ok(surface::scatter_color_gradient(shape, color, n_nodes))
}

/// Point color gradients `c_p = Σ_I N_I(x_p) c_I` (6.18).
pub fn point_color_gradient(shape: &ShapeFunctions, nodal: &[[f64; 3]]) -> Result<Vec<[f64; 3]>> {
    if let Some(&bad) = shape.supports.nodes.iter().find(|&&i| i as usize >= nodal.len()) {
        return Err(RayError::Normals(format!("support node {bad} beyond {} nodal gradients", nodal.len())));
    }
    surface::point_color_gradient(shape, nodal).map_err(|e| RayError::Normals(e.to_string()))
}

/// Unit point normals `n_p = c_p / |c_p|` (7.8) from the color gradient (6.17)–(6.18), zero
/// where `|c_p| <= threshold · max_q |c_q|` (see the module documentation).
pub fn point_normals(
    shape: &ShapeFunctions,
    color: &[f64],
    n_nodes: usize,
    threshold: f64,
) -> Result<Vec<[f64; 3]>> {
    let halo = surface::OneRank { nodes: n_nodes, points: shape.n_points() };
    point_normals_on(shape, color, n_nodes, threshold, &halo)
}

/// [`point_normals`] on one rank's part of a partitioned cloud (local nodes and points, owned
/// first; `halo` is the decomposition): the normals of every local point are those of the
/// whole cloud up to round-off.
pub fn point_normals_on(
    shape: &ShapeFunctions,
    color: &[f64],
    n_nodes: usize,
    threshold: f64,
    halo: &dyn surface::SurfaceHalo,
) -> Result<Vec<[f64; 3]>> {
    in_range("normal_threshold", threshold, 0.0, 1.0, false, true, "[0, 1)")?;
    check(shape, color, n_nodes)?;
    surface::point_normals_on(shape, color, n_nodes, threshold, halo)
        .map_err(|e| RayError::Normals(e.to_string()))
}

fn check(shape: &ShapeFunctions, color: &[f64], n_nodes: usize) -> Result<()> {
    let np = shape.n_points();
    if color.len() != np {
        return Err(RayError::LengthMismatch { what: "color", expected: np, got: color.len() });
    }
    let ne = shape.supports.nodes.len();
    if shape.n.len() != ne || shape.grad_n.len() != ne {
        return Err(RayError::Normals(format!(
            "shape functions: {} support entries but {} N and {} ∇N",
            ne,
            shape.n.len(),
            shape.grad_n.len()
        )));
    }
    let off = &shape.supports.offsets;
    if off.first().copied().unwrap_or(0) != 0 || off.windows(2).any(|w| w[0] > w[1]) {
        return Err(RayError::Normals("support offsets are not ascending from 0".into()));
    }
    if off.last().copied().unwrap_or(0) != ne {
        return Err(RayError::Normals("support offsets do not end at the entry count".into()));
    }
    if let Some(&bad) = shape.supports.nodes.iter().find(|&&i| i as usize >= n_nodes) {
        return Err(RayError::Normals(format!("support node {bad} beyond {n_nodes} nodes")));
    }
    if let Some(i) = color.iter().position(|c| !c.is_finite()) {
        return Err(RayError::BadPoint { what: "color", index: i, reason: "not finite".into() });
    }
    Ok(())
}

/// Point normals for n_refl (7.9) with the weighting `w`: [`point_normals`] (unit, (7.8)) or,
/// for [`NormalWeighting::Gradient`], each unit normal scaled by |c_p| / max_q |c_q|, so that
/// the smoothed normal (7.9) is the Beer–Lambert-weighted mean of the color gradients
/// themselves. Interior points of an irregular cloud carry gradients of discretization noise
/// (|c_p| / max 8e-3…0.46 on a 4 µm TetGen box) whose unit normals point anywhere; scaled,
/// they count in proportion to their gradient against the surface points' (≈ 1). Normals
/// below the cut-off `threshold` stay zero in both.
pub fn weighted_point_normals(
    shape: &ShapeFunctions,
    color: &[f64],
    n_nodes: usize,
    threshold: f64,
    w: NormalWeighting,
) -> Result<Vec<[f64; 3]>> {
    match w {
        NormalWeighting::Unit => point_normals(shape, color, n_nodes, threshold),
        NormalWeighting::Gradient => {
            let unit = point_normals(shape, color, n_nodes, threshold)?;
            let cp = point_color_gradient(shape, &nodal_color_gradient(shape, color, n_nodes)?)?;
            let len = |g: &[f64; 3]| (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            let max = cp.iter().map(len).fold(0.0, f64::max);
            Ok(unit
                .iter()
                .zip(&cp)
                .map(|(n, g)| {
                    let f = if max > 0.0 { (len(g) / max).min(1.0) } else { 0.0 };
                    [n[0] * f, n[1] * f, n[2] * f]
                })
                .collect())
        }
    }
}
