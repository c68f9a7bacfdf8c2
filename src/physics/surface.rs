//! Free-surface geometry of the CSF model (6.12), fig. 6.2: color, nodal color gradient,
//! smoothing, nodal normals and the curvature of the free surface. No forces here.
//!
//! # The seed's method (fig. 6.2, ch. 9)
//!
//! 1. Nodal color gradient (6.17), (9.9): `c_I = Σ_{p ∈ inf(I)} ∇N_I(x_p) w_p` with the color
//!    `w_p` the point mass (ch. 6) or volume (ch. 9), and the nodal color
//!    `c̃_I = Σ_p N_I(x_p) w_p` (the color interpolated in the influence domain).
//! 2. Cut-off (9.9)–(9.10): `c_I = 0` where `|c_I| < ε_I = C v_I^{1/3}`, `v_I = Σ_p N_I v_p`.
//! 3. `n_s` smoothing passes (6.19) of `c_I` and `c̃_I` over the nodal neighbours (nodes that
//!    share a material point).
//! 4. Nodal normals `n_I = c_I / |c_I|` (6.17), zero where `c_I = 0`.
//! 5. Curvature at the points, by the divergence (4.42), (9.3), `κ_p = Σ_I ∇N_I(x_p) · n_I`,
//!    or by the principal curvatures (9.4)–(9.8) of `K = Σ_I n_I ⊗ ∇N_I(x_p)` in the tangent
//!    plane of the point normal `n_p = c_p / |c_p|`, `c_p = Σ_I N_I(x_p) c_I` (6.18), (7.8).
//! 6. `n_κ` smoothing passes (6.19) of `κ_p` over the point neighbours (points sharing a node)
//!    that are surface points.
//!
//! # The convention
//!
//! On a sphere of radius `R` with outward normals, (4.42) gives `κ = div n = 2/R` while the
//! mean curvature (9.4) is `H = (κ_1 + κ_2)/2 = 1/R`. The Laplace jump of (4.39) is `2γ/R`, so
//! the `κ` that enters the traction (4.40), `t = −γ κ n`, and the CSF force (6.16) is the sum of
//! the principal curvatures, `κ = div n = 2H`: [`SurfaceGeometry::kappa`] is `κ_div` for
//! [`CurvatureMethod::Divergence`] and `2 H` for [`CurvatureMethod::Principal`]; the fields
//! keep `κ_div` and `H` under their own names.
//!
//! # The improvement: the color field's level set
//!
//! The seed found (fig. 9.4, §9.3) that `c_I` does not vanish inside the body: one-point OTM
//! quadrature of `∫ ∇N_I dv` breaks the integration constraint (9.13), so interior nodes carry
//! a color gradient of 10 … 50 % of the surface's, and no cut-off `C` separates it reliably
//! (table 9.1). The fix chosen here replaces the weak-form gradient by the gradient of a
//! *smoothed color field*, the volume fraction
//!
//! `φ(x) = Σ_p v_p W(|x − x_p|, r_φ)`, `W(q) = 21/(2π r_φ³) (1 − q)⁴ (1 + 4q)` (Wendland C²,
//! `∫ W dv = 1`), `r_φ = f_φ v̄^{1/3}`,
//!
//! evaluated at the nodes, with `c_I = −w̄ ∇φ(x_I)`, `w̄` the mean nodal color (same units and orientation as (9.9), so
//! the cut-off (9.10) and the rest of fig. 6.2 apply unchanged) and surface nodes/points where
//! `φ < φ_s`. Why this and not a corrected `∇N_I`: (9.13) can only be restored exactly with
//! the boundary integral `∮ N_I n da`, i.e. with the surface one is trying to find (VCI and
//! SCNI need it); `φ` needs none. Its interior value `Σ_p v_p W ≈ ∫ W dv = 1` is a quadrature
//! of a smooth kernel over ~10² points instead of a one-point quadrature of a support-truncated
//! `∇N_I`, so `∇φ` vanishes inside to a few per cent of its surface value (measured in
//! tests/surface.rs), while at the surface `φ ≈ 1/2` and `−∇φ` is the outward normal of the
//! level set, smooth and defined in a band of width `r_φ` — which the curvature operators
//! (9.3), (9.5) need at the interior nodes of a surface point's support. It is the SPH color
//! function of Morris (2000), which the seed cites for its cut-off.
//!
//! # On a partitioned cloud
//!
//! [`surface_geometry_on`] runs fig. 6.2 on one rank's part (owned nodes and points first, then
//! ghosts, as [`crate::parallel`] lays them out) through a [`SurfaceHalo`]; the result at every
//! owned entity is that of one rank up to the re-association of the nodal sums (round-off):
//!
//! - nodal sums (`c_I` of (9.9), `c̃_I`, `v_I`) are scattered from the *owned* points only,
//!   reverse-added onto the owners and forwarded to the ghosts ([`SurfaceHalo::reverse_add`]);
//! - each smoothing pass (6.19) of nodal values updates the owned nodes (whose neighbour lists
//!   are complete: every point of an owned node's influence domain is local) and forwards;
//! - point quantities (6.18), (4.42), (9.5)–(9.8) only read the nodes of the point's support,
//!   all local and current after the forward;
//! - the level set φ and the curvature smoothing over point neighbours reach further than the
//!   one-support ghost layer (radius `r_φ`; neighbours of neighbours), so the owned points'
//!   positions, volumes, supports (by node gid) and curvatures are all-gathered and those
//!   steps run on the gathered cloud in global-id order — O(global points) per rank, like the
//!   setup today; a point halo of width `r_φ` is the scalable form (not done).
//!
//! [`surface_geometry`] is the one-rank call ([`OneRank`]): the same code with no exchanges.

use crate::geometry::vec3::{cross, dot, norm};
use rayon::prelude::*;

use crate::discretization::{CellList, ShapeFunctions, Supports};

/// Points (or nodes) per parallel work item (fixed, so the split never depends on the thread
/// count and results are bitwise reproducible).
const CHUNK: usize = 512;

/// Hard errors of the surface geometry: inputs that do not fit together.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SurfaceError {
    /// Input slices of one call have different lengths.
    #[error("surface geometry: `{what}` has length {got}, expected {expected}")]
    LengthMismatch { what: &'static str, expected: usize, got: usize },
    /// The shape functions are inconsistent (offsets, node indices, array lengths).
    #[error("surface geometry: shape functions: {0}")]
    Shape(String),
    /// A per-point or per-node input is not finite (or a volume is not positive).
    #[error("surface geometry: `{what}` {index} is {reason}")]
    BadValue { what: &'static str, index: usize, reason: &'static str },
    /// A parameter outside its admissible range.
    #[error("surface parameter `{name}` = {value} is outside {range}")]
    OutOfRange { name: &'static str, value: f64, range: &'static str },
    /// Two parameters that do not go together: `name` is the one refused.
    #[error("surface parameter `{name}`: {reason}")]
    Incompatible { name: &'static str, reason: &'static str },
    /// A point's tetrahedron has a node that is not local (the level-set area needs all four).
    #[error("surface geometry: node {node} of the tetrahedron of point {point} is not on this rank")]
    MissingTetNode { point: usize, node: u64 },
    /// A halo exchange or gather of the partitioned cloud failed.
    #[error("surface geometry: halo exchange: {0}")]
    Halo(String),
}

/// Result of the surface kernels.
pub type Result<T> = std::result::Result<T, SurfaceError>;

/// What the color function is (ch. 6 uses the mass, ch. 9 the volume; at constant density
/// the normals and curvatures are the same).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ColorKind {
    /// Point masses `m_p` (6.17).
    Mass,
    /// Point volumes `v_p` (9.9).
    #[default]
    Volume,
}

/// Which color gradient feeds the normals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GradientKind {
    /// The seed's weak-form nodal gradient (6.17), (9.9).
    Seed,
    /// The gradient of the smoothed color field φ (module documentation).
    #[default]
    LevelSet,
}

/// Which curvature enters the force (and `kappa`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CurvatureMethod {
    /// `κ = div n` (4.42), (9.3).
    Divergence,
    /// `κ = κ_1 + κ_2 = 2H` from the principal curvatures (9.4)–(9.8).
    #[default]
    Principal,
}

/// Which surface delta `δ_p` of (6.12), (6.16) the CSF load uses ([`SurfaceGeometry::delta`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DeltaKind {
    /// `δ_p v_p = a_p`, the area of the φ = ½ level set inside point p's tetrahedron (φ
    /// linear between its four nodes: marching tetrahedra), so `∫ δ dv = Σ_p a_p` is the area
    /// of that level set by construction ([`level_set_area_in_tet`]).
    #[default]
    LevelSetArea,
    /// `δ_p = |∇φ|_p / (φ_s − ½)` on the surface points, the band's color jump by the coarea
    /// formula (level-set gradient only); over-counts the area by 21–23 % on the sphere.
    Band,
    /// `δ_p = s |∇φ|_p / (φ_s − ½)`: the band's δ scaled by one factor `s` so that
    /// `∫ δ dv` over the surface points is the area of the φ = ½ level set (the level-set
    /// area's total with the band's smoother distribution; level-set gradient only).
    BandArea,
    /// `δ_p = |c_p| / c̃_p`, as (6.16) reads (the seed's).
    Color,
}

fn default_smoothing_passes() -> u32 {
    5
}
fn default_cutoff_c() -> f64 {
    0.0
}
fn default_radius_factor() -> f64 {
    4.0
}
fn default_surface_level() -> f64 {
    0.75
}

/// Parameters of [`surface_geometry`]; every default is one of the functions above.
#[allow(non_snake_case)]
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceParams {
    /// Color function (default volume, as in ch. 9).
    #[serde(default)]
    pub color: ColorKind,
    /// Color gradient (default the level set; `"seed"` is (9.9)).
    #[serde(default)]
    pub gradient: GradientKind,
    /// Curvature entering `kappa` (default principal).
    #[serde(default)]
    pub curvature: CurvatureMethod,
    /// Smoothing passes (6.19) of the color gradient and nodal color (default 5, §6.2).
    #[serde(default = "default_smoothing_passes")]
    pub smoothing_passes: u32,
    /// Smoothing passes (6.19) of the curvature (default 5).
    #[serde(default = "default_smoothing_passes")]
    pub curvature_passes: u32,
    /// Cut-off constant `C` [m] of (9.10), `ε_I = C v_I^{1/3}` (default 0: no cut-off).
    #[serde(default = "default_cutoff_c")]
    pub cutoff_c_m: f64,
    /// Level set: kernel radius `r_φ = f_φ v̄^{1/3}` in units of the mean point volume's cube
    /// root (default 4, about two edge lengths of a TetGen mesh).
    #[serde(default = "default_radius_factor")]
    pub radius_factor: f64,
    /// Level set: nodes and points with `φ < φ_s` are surface (default 0.75; the surface itself
    /// is φ ≈ 1/2, the interior φ ≈ 1).
    #[serde(default = "default_surface_level")]
    pub surface_level: f64,
    /// Surface delta of the CSF load (default the area of the φ = ½ level set per point).
    #[serde(default)]
    pub delta: DeltaKind,
    /// Curvature of the CSF load taken to the φ = ½ level set: `κ_s = κ / (1 + d κ/2)` with
    /// the depth `d = (φ(x_p) − ½)/|∇φ|` of the point below it (parallel surfaces of a
    /// sphere; default false: it lowers the virial pressure on the sphere, docs/accuracy.md).
    #[serde(default)]
    pub depth_correction: bool,
    /// The load of each point moved to the point's own parallel surface: `δ_p` scaled by
    /// `(1 − d κ_s/2)²` (the area of the level-set piece at the point's depth d), so that a
    /// drop whose load sits at the points' radius r_p < R has the level set's Laplace pressure
    /// inside (F / 4π r_p² = γ κ_s); default false.
    #[serde(default)]
    pub parallel_area: bool,
    /// Smoothing passes (6.19) of δ over the surface points' point neighbours, then one
    /// factor (summed over ranks) restoring `Σ_p δ_p v_p` over the surface points: a smoother
    /// load with the same total (default 0).
    #[serde(default)]
    pub delta_passes: u32,
    /// Run diagnostics only: a constant surface tension γ [N/m] for which the CSF load (6.16)
    /// is evaluated and reported (net force, the pressure jump by the virial), not applied
    /// (default none: no CSF diagnostics).
    #[serde(default)]
    pub csf_gamma_N_m: Option<f64>,
}

impl Default for SurfaceParams {
    fn default() -> Self {
        Self {
            color: ColorKind::default(),
            gradient: GradientKind::default(),
            curvature: CurvatureMethod::default(),
            smoothing_passes: default_smoothing_passes(),
            curvature_passes: default_smoothing_passes(),
            cutoff_c_m: default_cutoff_c(),
            radius_factor: default_radius_factor(),
            surface_level: default_surface_level(),
            delta: DeltaKind::default(),
            depth_correction: false,
            parallel_area: false,
            delta_passes: 0,
            csf_gamma_N_m: None,
        }
    }
}

impl SurfaceParams {
    /// Rejects parameters outside their ranges.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value: f64, ok: bool, range| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(SurfaceError::OutOfRange { name, value, range })
            }
        };
        bad("cutoff_c_m", self.cutoff_c_m, self.cutoff_c_m >= 0.0, "[0, ∞)")?;
        bad("radius_factor", self.radius_factor, self.radius_factor > 0.0, "(0, ∞)")?;
        bad(
            "surface_level",
            self.surface_level,
            self.surface_level > 0.0 && self.surface_level < 1.0,
            "(0, 1)",
        )?;
        if let Some(g) = self.csf_gamma_N_m {
            bad("csf_gamma_N_m", g, g > 0.0, "(0, ∞)")?;
        }
        if matches!(self.delta, DeltaKind::Band | DeltaKind::BandArea) && self.gradient == GradientKind::Seed
        {
            return Err(SurfaceError::Incompatible {
                name: "delta",
                reason: "\"band\" and \"band-area\" need gradient = \"level-set\" (the band is one of φ)",
            });
        }
        Ok(())
    }
}

// ------------------------------------------------------------------------------------------------
// The exchanges of a partitioned cloud

/// What the surface geometry needs from the decomposition of a partitioned cloud (local nodes
/// and points: owned first, then ghosts). [`OneRank`] is the no-exchange form;
/// `crate::parallel::Decomposition` implements it over MPI.
pub trait SurfaceHalo {
    /// Owned nodes (the first local nodes).
    fn owned_nodes(&self) -> usize;
    /// Owned points (the first local points).
    fn owned_points(&self) -> usize;
    /// Ghost → owner sum of a nodal field of `width` values per node (the owners' values
    /// become the complete sums), then owner → ghost copy.
    fn reverse_add(&self, data: &mut [f64], width: usize) -> Result<()>;
    /// Owner → ghost copy of a nodal field of `width` values per node.
    fn forward(&self, data: &mut [f64], width: usize) -> Result<()>;
    /// Σ over ranks.
    fn sum(&self, x: f64) -> f64;
    /// Max over ranks.
    fn max(&self, x: f64) -> f64;
    /// Every rank's `mine`, concatenated in rank order, on every rank.
    fn all_gather_f64(&self, mine: &[f64]) -> Result<Vec<f64>>;
    /// [`Self::all_gather_f64`] for integers.
    fn all_gather_u64(&self, mine: &[u64]) -> Result<Vec<u64>>;
}

/// The one-rank "decomposition": everything owned, no exchanges.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OneRank {
    /// Nodes.
    pub nodes: usize,
    /// Points.
    pub points: usize,
}

impl SurfaceHalo for OneRank {
    fn owned_nodes(&self) -> usize {
        self.nodes
    }
    fn owned_points(&self) -> usize {
        self.points
    }
    fn reverse_add(&self, _: &mut [f64], _: usize) -> Result<()> {
        Ok(())
    }
    fn forward(&self, _: &mut [f64], _: usize) -> Result<()> {
        Ok(())
    }
    fn sum(&self, x: f64) -> f64 {
        x
    }
    fn max(&self, x: f64) -> f64 {
        x
    }
    fn all_gather_f64(&self, mine: &[f64]) -> Result<Vec<f64>> {
        Ok(mine.to_vec())
    }
    fn all_gather_u64(&self, mine: &[u64]) -> Result<Vec<u64>> {
        Ok(mine.to_vec())
    }
}

fn flat(v: &[[f64; 3]]) -> Vec<f64> {
    v.iter().flatten().copied().collect()
}

fn unflat(v: &[f64]) -> Vec<[f64; 3]> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// Reverse-add of nodal vectors (see [`SurfaceHalo::reverse_add`]).
fn reverse_add_vectors(halo: &dyn SurfaceHalo, v: &mut Vec<[f64; 3]>) -> Result<()> {
    let mut f = flat(v);
    halo.reverse_add(&mut f, 3)?;
    *v = unflat(&f);
    Ok(())
}

/// Forward of nodal vectors (see [`SurfaceHalo::forward`]).
fn forward_vectors(halo: &dyn SurfaceHalo, v: &mut Vec<[f64; 3]>) -> Result<()> {
    let mut f = flat(v);
    halo.forward(&mut f, 3)?;
    *v = unflat(&f);
    Ok(())
}

/// Checks the halo's owned counts against the local ones.
fn check_halo(halo: &dyn SurfaceHalo, n_nodes: usize, n_points: usize) -> Result<()> {
    if halo.owned_nodes() > n_nodes || halo.owned_points() > n_points {
        return Err(SurfaceError::Halo(format!(
            "{} owned nodes and {} owned points of {n_nodes} local nodes and {n_points} local points",
            halo.owned_nodes(),
            halo.owned_points()
        )));
    }
    Ok(())
}

/// Nodal sums `Σ_{p owned} N_I(x_p) w_p` over the owned points, reverse-added: the nodal
/// color `c̃_I` (or volume `v_I`) of a partitioned cloud.
fn nodal_color_on(
    shape: &ShapeFunctions,
    color: &[f64],
    n_nodes: usize,
    halo: &dyn SurfaceHalo,
) -> Result<Vec<f64>> {
    let mut c = vec![0.0; n_nodes];
    for (p, &m) in color.iter().enumerate().take(halo.owned_points()) {
        for e in shape.range(p) {
            c[shape.supports.nodes[e] as usize] += shape.n[e] * m;
        }
    }
    halo.reverse_add(&mut c, 1)?;
    Ok(c)
}

/// The nodal color gradient (6.17), (9.9) of a partitioned cloud: scattered from the owned
/// points, reverse-added onto the owners and forwarded to the ghosts. Checked.
pub fn nodal_color_gradient_on(
    shape: &ShapeFunctions,
    color: &[f64],
    n_nodes: usize,
    halo: &dyn SurfaceHalo,
) -> Result<Vec<[f64; 3]>> {
    check_shape(shape, n_nodes)?;
    check_len("color", shape.n_points(), color.len())?;
    check_finite("color", color)?;
    check_halo(halo, n_nodes, shape.n_points())?;
    let mut c = scatter_color_gradient(shape, &color[..halo.owned_points()], n_nodes);
    reverse_add_vectors(halo, &mut c)?;
    Ok(c)
}

/// Unit point normals `n_p = c_p / |c_p|` (7.8) from the color gradient (6.17)–(6.18) on a
/// partitioned cloud, zero where `|c_p| <= threshold · max_q |c_q|` (max over the owned points
/// of all ranks): the normals of the ray tracer ([`crate::rays::normals`]).
pub fn point_normals_on(
    shape: &ShapeFunctions,
    color: &[f64],
    n_nodes: usize,
    threshold: f64,
    halo: &dyn SurfaceHalo,
) -> Result<Vec<[f64; 3]>> {
    let nodal = nodal_color_gradient_on(shape, color, n_nodes, halo)?;
    let cp = interpolate_unchecked(shape, &nodal);
    let mine = cp[..halo.owned_points()].iter().map(norm).fold(0.0, f64::max);
    let cut = threshold * halo.max(mine);
    Ok(cp
        .iter()
        .map(|g| {
            let l = norm(g);
            if l > cut && l > 0.0 && l.is_finite() {
                [g[0] / l, g[1] / l, g[2] / l]
            } else {
                [0.0; 3]
            }
        })
        .collect())
}

// ------------------------------------------------------------------------------------------------
// Checks

/// Checks the shape functions against `n_nodes` nodes.
pub fn check_shape(shape: &ShapeFunctions, n_nodes: usize) -> Result<()> {
    let ne = shape.supports.nodes.len();
    if shape.n.len() != ne || shape.grad_n.len() != ne {
        return Err(SurfaceError::Shape(format!(
            "{} support entries but {} N and {} ∇N",
            ne,
            shape.n.len(),
            shape.grad_n.len()
        )));
    }
    let off = &shape.supports.offsets;
    if off.first().copied().unwrap_or(0) != 0 || off.windows(2).any(|w| w[0] > w[1]) {
        return Err(SurfaceError::Shape("support offsets are not ascending from 0".into()));
    }
    if off.last().copied().unwrap_or(0) != ne {
        return Err(SurfaceError::Shape("support offsets do not end at the entry count".into()));
    }
    if let Some(&bad) = shape.supports.nodes.iter().find(|&&i| i as usize >= n_nodes) {
        return Err(SurfaceError::Shape(format!("support node {bad} beyond {n_nodes} nodes")));
    }
    Ok(())
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(SurfaceError::LengthMismatch { what, expected, got })
    }
}

fn check_finite(what: &'static str, v: &[f64]) -> Result<()> {
    match v.iter().position(|c| !c.is_finite()) {
        Some(index) => Err(SurfaceError::BadValue { what, index, reason: "not finite" }),
        None => Ok(()),
    }
}

// ------------------------------------------------------------------------------------------------
// Small vector helpers

#[inline]
fn unit(a: &[f64; 3]) -> [f64; 3] {
    let l = norm(a);
    if l > 0.0 && l.is_finite() {
        [a[0] / l, a[1] / l, a[2] / l]
    } else {
        [0.0; 3]
    }
}

/// Runs `f(p)` for `p in 0..n` in fixed chunks and concatenates in order.
fn par_map<T: Send, F: Fn(usize) -> T + Sync>(n: usize, f: F) -> Vec<T> {
    let out: Vec<Vec<T>> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| (c * CHUNK..((c + 1) * CHUNK).min(n)).map(&f).collect())
        .collect();
    out.into_iter().flatten().collect()
}

// ------------------------------------------------------------------------------------------------
// Color and color gradient (6.17), (6.18), (9.9), (9.10)

/// Nodal color gradients `c_I = Σ_{p ∈ inf(I)} ∇N_I(x_p) w_p` (6.17), (9.9) of `n_nodes`
/// nodes from the point colors `w_p` (masses or volumes). Sequential scatter in point order,
/// so the result is deterministic. The shape functions must have passed [`check_shape`].
pub fn scatter_color_gradient(shape: &ShapeFunctions, color: &[f64], n_nodes: usize) -> Vec<[f64; 3]> {
    let mut c = vec![[0.0; 3]; n_nodes];
    for (p, &m) in color.iter().enumerate().take(shape.n_points()) {
        for e in shape.range(p) {
            let i = shape.supports.nodes[e] as usize;
            let g = shape.grad_n[e];
            for k in 0..3 {
                c[i][k] += g[k] * m;
            }
        }
    }
    c
}

/// Checked [`scatter_color_gradient`].
pub fn nodal_color_gradient(shape: &ShapeFunctions, color: &[f64], n_nodes: usize) -> Result<Vec<[f64; 3]>> {
    check_shape(shape, n_nodes)?;
    check_len("color", shape.n_points(), color.len())?;
    check_finite("color", color)?;
    Ok(scatter_color_gradient(shape, color, n_nodes))
}

/// Nodal color `c̃_I = Σ_{p ∈ inf(I)} N_I(x_p) w_p` (the color interpolated in the influence
/// domain, ch. 9; with `w = v` the nodal volume `v_I` of (9.10)).
pub fn nodal_color(shape: &ShapeFunctions, color: &[f64], n_nodes: usize) -> Result<Vec<f64>> {
    check_shape(shape, n_nodes)?;
    check_len("color", shape.n_points(), color.len())?;
    check_finite("color", color)?;
    let mut c = vec![0.0; n_nodes];
    for (p, &m) in color.iter().enumerate() {
        for e in shape.range(p) {
            c[shape.supports.nodes[e] as usize] += shape.n[e] * m;
        }
    }
    Ok(c)
}

/// Nodal vectors interpolated to the points, `c_p = Σ_{I ∈ sup(p)} N_I(x_p) c_I` (6.18).
/// The shape functions must have passed [`check_shape`] against `nodal.len()`.
pub fn interpolate_unchecked(shape: &ShapeFunctions, nodal: &[[f64; 3]]) -> Vec<[f64; 3]> {
    par_map(shape.n_points(), |p| {
        let mut g = [0.0; 3];
        for e in shape.range(p) {
            let ci = nodal[shape.supports.nodes[e] as usize];
            for k in 0..3 {
                g[k] += shape.n[e] * ci[k];
            }
        }
        g
    })
}

/// Checked [`interpolate_unchecked`] (6.18).
pub fn point_color_gradient(shape: &ShapeFunctions, nodal: &[[f64; 3]]) -> Result<Vec<[f64; 3]>> {
    check_shape(shape, nodal.len())?;
    Ok(interpolate_unchecked(shape, nodal))
}

/// Nodal scalars interpolated to the points, `s_p = Σ_I N_I(x_p) s_I`.
pub fn interpolate_scalar(shape: &ShapeFunctions, nodal: &[f64]) -> Result<Vec<f64>> {
    check_shape(shape, nodal.len())?;
    Ok(par_map(shape.n_points(), |p| {
        shape.range(p).map(|e| shape.n[e] * nodal[shape.supports.nodes[e] as usize]).sum()
    }))
}

/// The cut-off (9.9)–(9.10): `c_I = 0` where `|c_I| < C v_I^{1/3}`. Returns how many were cut.
pub fn apply_cutoff(c: &mut [[f64; 3]], nodal_volume: &[f64], cutoff_c: f64) -> Result<usize> {
    check_len("nodal_volume", c.len(), nodal_volume.len())?;
    let mut cut = 0;
    for (ci, &v) in c.iter_mut().zip(nodal_volume) {
        if norm(ci) < cutoff_c * v.max(0.0).cbrt() {
            *ci = [0.0; 3];
            cut += 1;
        }
    }
    Ok(cut)
}

// ------------------------------------------------------------------------------------------------
// Neighbours and smoothing (6.19)

/// Neighbour lists in compressed rows: entity `i` owns `list[offsets[i]..offsets[i + 1]]`,
/// ascending, including `i` itself.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Neighbours {
    pub offsets: Vec<usize>,
    pub list: Vec<u32>,
}

impl Neighbours {
    /// Neighbours of `i`.
    pub fn of(&self, i: usize) -> &[u32] {
        &self.list[self.offsets[i]..self.offsets[i + 1]]
    }
    /// Number of entities.
    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Points of each node's influence domain (the transpose of the supports), ascending.
fn influence_points(supports: &Supports, n_nodes: usize) -> Neighbours {
    let mut offsets = vec![0usize; n_nodes + 1];
    for &i in &supports.nodes {
        offsets[i as usize + 1] += 1;
    }
    for i in 0..n_nodes {
        offsets[i + 1] += offsets[i];
    }
    let mut fill = offsets.clone();
    let mut list = vec![0u32; supports.nodes.len()];
    for p in 0..supports.len() {
        for e in supports.offsets[p]..supports.offsets[p + 1] {
            let i = supports.nodes[e] as usize;
            list[fill[i]] = p as u32;
            fill[i] += 1;
        }
    }
    Neighbours { offsets, list }
}

/// Node neighbours of (6.19): nodes `J` that share at least one material point with `I`.
pub fn node_neighbours(shape: &ShapeFunctions, n_nodes: usize) -> Result<Neighbours> {
    check_shape(shape, n_nodes)?;
    let infl = influence_points(&shape.supports, n_nodes);
    Ok(union_lists(n_nodes, n_nodes, |i| infl.of(i), |p| shape.supports.of(p as usize)))
}

/// Point neighbours of (6.19): points whose supports share at least one node with `p`'s.
pub fn point_neighbours(shape: &ShapeFunctions, n_nodes: usize) -> Result<Neighbours> {
    check_shape(shape, n_nodes)?;
    Ok(point_neighbours_of(&shape.supports, n_nodes))
}

/// [`point_neighbours`] of bare supports (node indices below `n_nodes`, unchecked).
fn point_neighbours_of(supports: &Supports, n_nodes: usize) -> Neighbours {
    let infl = influence_points(supports, n_nodes);
    let np = supports.len();
    union_lists(np, np, |p| supports.of(p), |i| infl.of(i as usize))
}

/// `out[i] = ⋃_{a ∈ first(i)} second(a)` over `n` entities with targets in `0..n_targets`,
/// deduplicated and ascending; fixed chunks, so deterministic.
fn union_lists<'a, F, G>(n: usize, n_targets: usize, first: F, second: G) -> Neighbours
where
    F: Fn(usize) -> &'a [u32] + Sync,
    G: Fn(u32) -> &'a [u32] + Sync,
{
    let rows: Vec<Vec<Vec<u32>>> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut mark = vec![u32::MAX; n_targets];
            (c * CHUNK..((c + 1) * CHUNK).min(n))
                .map(|i| {
                    let mut row = Vec::new();
                    for &a in first(i) {
                        for &b in second(a) {
                            if mark[b as usize] != i as u32 {
                                mark[b as usize] = i as u32;
                                row.push(b);
                            }
                        }
                    }
                    row.sort_unstable();
                    row
                })
                .collect()
        })
        .collect();
    let mut offsets = Vec::with_capacity(n + 1);
    offsets.push(0);
    let mut list = Vec::new();
    for row in rows.into_iter().flatten() {
        list.extend_from_slice(&row);
        offsets.push(list.len());
    }
    Neighbours { offsets, list }
}

/// `passes` smoothing passes (6.19) of nodal or point scalars: each value becomes the mean
/// over its neighbours (itself included) of the previous pass. Entities with `active[i] =
/// false` keep their value and are left out of their neighbours' means (`None`: all active).
pub fn smooth_scalars(
    nbr: &Neighbours,
    v: &mut Vec<f64>,
    passes: u32,
    active: Option<&[bool]>,
) -> Result<()> {
    check_len("smoothed values", nbr.len(), v.len())?;
    if let Some(a) = active {
        check_len("active", nbr.len(), a.len())?;
    }
    let on = |i: usize| active.is_none_or(|a| a[i]);
    for _ in 0..passes {
        let prev = std::mem::take(v);
        *v = par_map(prev.len(), |i| {
            if !on(i) {
                return prev[i];
            }
            let (mut s, mut k) = (0.0, 0usize);
            for &j in nbr.of(i) {
                if on(j as usize) {
                    s += prev[j as usize];
                    k += 1;
                }
            }
            if k > 0 {
                s / k as f64
            } else {
                prev[i]
            }
        });
    }
    Ok(())
}

/// [`smooth_scalars`] for vectors (all entities active).
pub fn smooth_vectors(nbr: &Neighbours, v: &mut Vec<[f64; 3]>, passes: u32) -> Result<()> {
    check_len("smoothed vectors", nbr.len(), v.len())?;
    for _ in 0..passes {
        let prev = std::mem::take(v);
        *v = par_map(prev.len(), |i| {
            let row = nbr.of(i);
            let mut s = [0.0; 3];
            for &j in row {
                for k in 0..3 {
                    s[k] += prev[j as usize][k];
                }
            }
            let k = row.len().max(1) as f64;
            [s[0] / k, s[1] / k, s[2] / k]
        });
    }
    Ok(())
}

/// Unit vectors `n = c / |c|` (6.17), (7.8); zero where `c` is zero or not finite.
pub fn normalize(c: &[[f64; 3]]) -> Vec<[f64; 3]> {
    c.iter().map(unit).collect()
}

// ------------------------------------------------------------------------------------------------
// Curvature (4.42), (9.3)–(9.8)

/// Curvature by the divergence of the nodal normals (4.42), (9.3), (6.17):
/// `κ_p = Σ_{I ∈ sup(p)} ∇N_I(x_p) · n_I` (`2/R` on a sphere).
pub fn divergence_curvature(shape: &ShapeFunctions, nodal_normals: &[[f64; 3]]) -> Result<Vec<f64>> {
    check_shape(shape, nodal_normals.len())?;
    Ok(par_map(shape.n_points(), |p| {
        shape.range(p).map(|e| dot(&shape.grad_n[e], &nodal_normals[shape.supports.nodes[e] as usize])).sum()
    }))
}

/// First tangent (9.6): `n × e_2`, or `n × e_1` when `|n × e_2| < 0.01`; normalized (the
/// seed's (9.6) leaves it at length `|n × e|`, which would scale the curvature matrix (9.8)).
pub fn tangents(n: &[f64; 3]) -> ([f64; 3], [f64; 3]) {
    let t = cross(n, &[0.0, 1.0, 0.0]);
    let t1 = if norm(&t) >= 0.01 { unit(&t) } else { unit(&cross(n, &[1.0, 0.0, 0.0])) };
    let t2 = cross(n, &t1);
    (t1, t2)
}

/// Principal curvatures `(κ_1, κ_2)`, `κ_1 ≥ κ_2`, of one point (9.5)–(9.8): the global
/// curvature matrix `K = Σ_I n_I ⊗ ∇N_I(x_p)` (9.5) in the local basis `(n_p, t_1, t_2)`
/// (9.6)–(9.8), `K_local = Tᵀ K T`, with the normal row and column deleted; the eigenvalues
/// of the symmetric part of the remaining 2×2 block (a shape operator is symmetric; the
/// discrete one is only nearly so). Zero where `n_p = 0`.
pub fn principal_curvatures_at(k: &[[f64; 3]; 3], n_p: &[f64; 3]) -> [f64; 2] {
    if norm(n_p) == 0.0 {
        return [0.0; 2];
    }
    let (t1, t2) = tangents(n_p);
    let kv = |a: &[f64; 3], b: &[f64; 3]| -> f64 {
        let mut s = 0.0;
        for i in 0..3 {
            for j in 0..3 {
                s += a[i] * k[i][j] * b[j];
            }
        }
        s
    };
    let (a, d) = (kv(&t1, &t1), kv(&t2, &t2));
    let b = 0.5 * (kv(&t1, &t2) + kv(&t2, &t1));
    let m = 0.5 * (a + d);
    let r = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    [m + r, m - r]
}

/// Principal curvatures (9.5)–(9.8) at every point from the nodal normals and the point
/// normals `n_p` (7.8). The mean curvature (9.4) is their average (`1/R` on a sphere).
pub fn principal_curvatures(
    shape: &ShapeFunctions,
    nodal_normals: &[[f64; 3]],
    point_normals: &[[f64; 3]],
) -> Result<Vec<[f64; 2]>> {
    check_shape(shape, nodal_normals.len())?;
    check_len("point_normals", shape.n_points(), point_normals.len())?;
    Ok(par_map(shape.n_points(), |p| {
        let mut k = [[0.0; 3]; 3];
        for e in shape.range(p) {
            let n = nodal_normals[shape.supports.nodes[e] as usize];
            let g = shape.grad_n[e];
            for i in 0..3 {
                for j in 0..3 {
                    k[i][j] += n[i] * g[j];
                }
            }
        }
        principal_curvatures_at(&k, &point_normals[p])
    }))
}

// ------------------------------------------------------------------------------------------------
// The improvement: the smoothed color field φ and its gradient

/// Wendland C² kernel in 3D with support radius `r`, `∫ W dv = 1`: `W(d)`.
#[inline]
pub fn wendland(d: f64, r: f64) -> f64 {
    let q = d / r;
    if q >= 1.0 {
        return 0.0;
    }
    21.0 / (2.0 * std::f64::consts::PI * r * r * r) * (1.0 - q).powi(4) * (1.0 + 4.0 * q)
}

/// `∇_x W(|x − y|)` of [`wendland`] for `dx = x − y`: `−420/(2π r⁵) (1 − q)³ dx`.
#[inline]
pub fn wendland_gradient(dx: &[f64; 3], r: f64) -> [f64; 3] {
    let q = norm(dx) / r;
    if q >= 1.0 {
        return [0.0; 3];
    }
    let f = -420.0 / (2.0 * std::f64::consts::PI * r.powi(5)) * (1.0 - q).powi(3);
    [f * dx[0], f * dx[1], f * dx[2]]
}

/// The smoothed color field (volume fraction) `φ(x_I) = Σ_p v_p W(|x_I − x_p|, r)` and its
/// gradient at each of `at`, from the points `(x_p, v_p)`; summed in ascending point index.
pub fn level_set_color(
    at: &[[f64; 3]],
    point_position: &[[f64; 3]],
    point_volume: &[f64],
    radius: f64,
) -> Result<(Vec<f64>, Vec<[f64; 3]>)> {
    check_len("point_volume", point_position.len(), point_volume.len())?;
    if !(radius > 0.0 && radius.is_finite()) {
        return Err(SurfaceError::OutOfRange { name: "level-set radius", value: radius, range: "(0, ∞)" });
    }
    if let Some(index) = point_volume.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
        return Err(SurfaceError::BadValue {
            what: "point_volume",
            index,
            reason: "not finite and positive",
        });
    }
    if let Some(index) = point_position.iter().position(|x| !x.iter().all(|c| c.is_finite())) {
        return Err(SurfaceError::BadValue { what: "point_position", index, reason: "not finite" });
    }
    let cells = CellList::new(point_position, radius);
    let out = par_map(at.len(), |i| {
        let x = at[i];
        let mut near = Vec::new();
        cells.within(point_position, &x, radius, &mut near);
        near.sort_unstable();
        let (mut phi, mut g) = (0.0, [0.0; 3]);
        for &p in &near {
            let y = point_position[p as usize];
            let dx = [x[0] - y[0], x[1] - y[1], x[2] - y[2]];
            let v = point_volume[p as usize];
            phi += v * wendland(norm(&dx), radius);
            let w = wendland_gradient(&dx, radius);
            for k in 0..3 {
                g[k] += v * w[k];
            }
        }
        (phi, g)
    });
    Ok(out.into_iter().unzip())
}

/// Area of the level set `φ = level` of the linear interpolant of the vertex values `phi` in
/// the tetrahedron `x` (marching tetrahedra): a triangle when one vertex lies on the other
/// side of the level, a planar quadrilateral when two do (area ½ |d₁ × d₂| of its diagonals).
/// Vertices with `φ < level` are below; a face shared by two tetrahedra is cut the same way
/// from both, so the pieces tile the level set of the piecewise-linear field.
pub fn level_set_area_in_tet(x: &[[f64; 3]; 4], phi: &[f64; 4], level: f64) -> f64 {
    let cut = |a: usize, b: usize| -> [f64; 3] {
        let t = (level - phi[a]) / (phi[b] - phi[a]);
        [
            x[a][0] + t * (x[b][0] - x[a][0]),
            x[a][1] + t * (x[b][1] - x[a][1]),
            x[a][2] + t * (x[b][2] - x[a][2]),
        ]
    };
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let below: Vec<usize> = (0..4).filter(|&k| phi[k] < level).collect();
    let above: Vec<usize> = (0..4).filter(|&k| phi[k] >= level).collect();
    match below.len() {
        1 | 3 => {
            let (lone, rest) = if below.len() == 1 { (below[0], &above) } else { (above[0], &below) };
            let p: Vec<[f64; 3]> = rest.iter().map(|&k| cut(lone, k)).collect();
            0.5 * norm(&cross(&sub(p[1], p[0]), &sub(p[2], p[0])))
        }
        2 => {
            let (a, b, c, d) = (below[0], below[1], above[0], above[1]);
            // The cycle ac, ad, bd, bc: diagonals ac–bd and ad–bc.
            0.5 * norm(&cross(&sub(cut(a, c), cut(b, d)), &sub(cut(a, d), cut(b, c))))
        }
        _ => 0.0,
    }
}

/// The linear interpolant of the vertex values `phi` in the tetrahedron `x` at `at`: its value
/// and (constant) gradient; `None` for a degenerate tetrahedron.
pub fn tet_linear(x: &[[f64; 3]; 4], phi: &[f64; 4], at: &[f64; 3]) -> Option<(f64, [f64; 3])> {
    let e: Vec<[f64; 3]> =
        (1..4).map(|k| [x[k][0] - x[0][0], x[k][1] - x[0][1], x[k][2] - x[0][2]]).collect();
    let j = nalgebra::Matrix3::new(
        e[0][0], e[0][1], e[0][2], e[1][0], e[1][1], e[1][2], e[2][0], e[2][1], e[2][2],
    );
    // Rows of J are the edges: J ∇φ = (φ_k − φ_0)_k.
    let inv = j.try_inverse()?;
    let g = inv * nalgebra::Vector3::new(phi[1] - phi[0], phi[2] - phi[0], phi[3] - phi[0]);
    let d = [at[0] - x[0][0], at[1] - x[0][1], at[2] - x[0][2]];
    Some((phi[0] + g[0] * d[0] + g[1] * d[1] + g[2] * d[2], [g[0], g[1], g[2]]))
}

/// Per point: the area `a_p` of the level set φ = `level[p]` in its tetrahedron and the depth
/// `d_p = (φ(x_p) − level[p])/|∇φ|` of the point below it, φ linear in the tetrahedron between
/// the nodal values `phi`; points with a tetrahedron node off this rank get `(0, 0)` (an error
/// for the first `n_owned`).
fn level_set_cells(
    input: &SurfaceInput,
    phi: &[f64],
    level: &[f64],
    n_owned: usize,
) -> Result<Vec<(f64, f64)>> {
    let np = input.point_position.len();
    check_len("point_tet_nodes", np, input.point_tet_nodes.len())?;
    check_len("node_gid", input.node_position.len(), input.node_gid.len())?;
    let mut by_gid: Vec<(u64, usize)> = input.node_gid.iter().enumerate().map(|(i, &g)| (g, i)).collect();
    by_gid.sort_unstable();
    let out = par_map(np, |p| {
        let mut x = [[0.0; 3]; 4];
        let mut f = [0.0; 4];
        for (k, &g) in input.point_tet_nodes[p].iter().enumerate() {
            match by_gid.binary_search_by_key(&g, |e| e.0) {
                Ok(j) => {
                    x[k] = input.node_position[by_gid[j].1];
                    f[k] = phi[by_gid[j].1];
                }
                Err(_) if p >= n_owned => return Ok((0.0, 0.0)),
                Err(_) => return Err(SurfaceError::MissingTetNode { point: p, node: g }),
            }
        }
        let area = level_set_area_in_tet(&x, &f, level[p]);
        let depth = match tet_linear(&x, &f, &input.point_position[p]) {
            Some((v, g)) if norm(&g) > 0.0 => (v - level[p]) / norm(&g),
            _ => 0.0,
        };
        Ok((area, depth))
    });
    out.into_iter().collect()
}

// ------------------------------------------------------------------------------------------------
// Fig. 6.2 as one call

/// The inputs of [`surface_geometry`]: one rank's nodes and points.
#[derive(Debug, Clone, Copy)]
pub struct SurfaceInput<'a> {
    pub shape: &'a ShapeFunctions,
    pub node_position: &'a [[f64; 3]],
    pub point_position: &'a [[f64; 3]],
    pub point_volume: &'a [f64],
    pub point_mass: &'a [f64],
    /// Global ids of the local nodes (the tetrahedra below name nodes by gid).
    pub node_gid: &'a [u64],
    /// The four node gids of the tetrahedron each point was made from (its volume's cell).
    pub point_tet_nodes: &'a [[u64; 4]],
}

impl<'a> SurfaceInput<'a> {
    /// The inputs of a cloud and its shape functions (color by mass or volume chosen later).
    pub fn of(shape: &'a ShapeFunctions, cloud: &'a crate::discretization::Cloud) -> Self {
        Self {
            shape,
            node_position: &cloud.node_position,
            point_position: &cloud.point_position,
            point_volume: &cloud.point_volume,
            point_mass: &cloud.point_mass,
            node_gid: &cloud.node_gid,
            point_tet_nodes: &cloud.point_tet_nodes,
        }
    }
}

/// Everything fig. 6.2 computes, per node and per point.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SurfaceGeometry {
    /// Raw nodal color gradient before the cut-off and smoothing ((9.9), or `−w̄ ∇φ`).
    pub raw_color_gradient: Vec<[f64; 3]>,
    /// Smoothed nodal color gradient `c_I` after the cut-off (9.10) and (6.19).
    pub color_gradient: Vec<[f64; 3]>,
    /// Smoothed nodal color `c̃_I` (6.19).
    pub nodal_color: Vec<f64>,
    /// Nodal volume `v_I = Σ_p N_I v_p`.
    pub nodal_volume: Vec<f64>,
    /// Smoothed color field φ at the nodes (when the gradient, the delta or the depth
    /// correction needs it, else empty).
    pub phi: Vec<f64>,
    /// Nodal normals `n_I` (6.17).
    pub nodal_normals: Vec<[f64; 3]>,
    /// Point normals `n_p` (7.8) from `c_p` (6.18).
    pub point_normals: Vec<[f64; 3]>,
    /// Surface nodes: `φ_I < φ_s` (level set) or `c_I ≠ 0` after the cut-off (seed).
    pub surface_node: Vec<bool>,
    /// Surface points: `φ_p < φ_s` (level set) or `|c_p| ≥ C v_p^{1/3}` and `c_p ≠ 0` (seed).
    pub surface_point: Vec<bool>,
    /// `κ = div n` (4.42), (9.3), smoothed over surface points; 0 off the surface.
    pub kappa_div: Vec<f64>,
    /// Mean curvature `H` (9.4), smoothed over surface points; 0 off the surface.
    pub kappa_mean: Vec<f64>,
    /// The κ of (4.40) and (6.16): `kappa_div` or `2 kappa_mean` by the method.
    pub kappa: Vec<f64>,
    /// The surface delta `δ_p = |c_p| / [c̃]` of (6.16) [1/m], meant to give `∫ δ dv` = the
    /// area over the surface points. Level set: the force acts on the points between the
    /// level sets `φ = ½` (the surface) and `φ = φ_s` (the inner edge of the surface band),
    /// across which the color changes by `[c̃] = w̄ (φ_s − ½)` (Brackbill et al.'s jump `[c]`
    /// of the band; by the coarea formula `∫_band |∇φ| dv = (φ_s − ½) A`), so
    /// `δ_p = |∇φ|_p / (φ_s − ½)` (zero when `φ_s ≤ ½`). Seed's gradient: `[c̃] = c̃_p`, the
    /// smoothed nodal color interpolated to the point, as (6.16) reads. Level-set area
    /// ([`DeltaKind::LevelSetArea`], the default): `δ_p = a_p / v_p` with `a_p` the area of
    /// the φ = ½ level set in the point's tetrahedron, so `Σ_p δ_p v_p` is that level set's
    /// area; exact at the owned points (a ghost point with a tetrahedron node off this rank
    /// gets 0).
    pub delta: Vec<f64>,
    /// The κ of the CSF load: [`Self::kappa`] taken to the φ = ½ level set when
    /// `depth_correction` is on (`κ / (1 + d κ/2)`), else equal to it.
    pub kappa_csf: Vec<f64>,
}

/// Fig. 6.2 (no forces) on one rank: color, color gradient, cut-off, smoothing, normals,
/// curvatures ([`surface_geometry_on`] with [`OneRank`] and global ids `0..n`).
pub fn surface_geometry(input: &SurfaceInput, params: &SurfaceParams) -> Result<SurfaceGeometry> {
    let gid: Vec<u64> = (0..input.point_position.len() as u64).collect();
    let halo = OneRank { nodes: input.node_position.len(), points: input.point_position.len() };
    surface_geometry_on(input, &gid, params, &halo)
}

/// Fig. 6.2 (no forces) on one rank's part of a partitioned cloud (module documentation, "On a
/// partitioned cloud"): `point_gid` are the global ids of the local points (owned first); the
/// values at every local node and point are those of the whole cloud.
pub fn surface_geometry_on(
    input: &SurfaceInput,
    point_gid: &[u64],
    params: &SurfaceParams,
    halo: &dyn SurfaceHalo,
) -> Result<SurfaceGeometry> {
    params.validate()?;
    let shape = input.shape;
    let nn = input.node_position.len();
    let np = shape.n_points();
    check_shape(shape, nn)?;
    check_len("point_position", np, input.point_position.len())?;
    check_len("point_volume", np, input.point_volume.len())?;
    check_len("point_mass", np, input.point_mass.len())?;
    check_len("point_gid", np, point_gid.len())?;
    check_halo(halo, nn, np)?;
    let color = match params.color {
        ColorKind::Mass => input.point_mass,
        ColorKind::Volume => input.point_volume,
    };
    check_finite("color", color)?;
    check_finite("point_volume", input.point_volume)?;
    let (nno, npo) = (halo.owned_nodes(), halo.owned_points());
    let nodal_volume = nodal_color_on(shape, input.point_volume, nn, halo)?;
    let mut nodal_c = nodal_color_on(shape, color, nn, halo)?;
    // φ and ∇φ at the local nodes: the level-set gradient, the level-set area delta and the
    // depth correction need them.
    let need_phi = params.gradient == GradientKind::LevelSet
        || params.delta == DeltaKind::LevelSetArea
        || params.depth_correction;
    let (phi, grad_phi) = if need_phi {
        let n_points = halo.sum(npo as f64);
        let mean_v = halo.sum(input.point_volume[..npo].iter().sum::<f64>()) / n_points.max(1.0);
        let r = params.radius_factor * mean_v.cbrt();
        // φ reaches r_φ beyond the supports: evaluated at the owned nodes from the points
        // of all ranks (in global-id order), then forwarded.
        let (x, v) = gather_points(input, point_gid, halo)?;
        let (phi_o, g_o) = level_set_color(&input.node_position[..nno], &x, &v, r)?;
        let mut pg = vec![0.0; 4 * nn];
        for i in 0..nno {
            pg[4 * i] = phi_o[i];
            pg[4 * i + 1..4 * i + 4].copy_from_slice(&g_o[i]);
        }
        halo.forward(&mut pg, 4)?;
        let phi: Vec<f64> = pg.chunks_exact(4).map(|c| c[0]).collect();
        let grad: Vec<[f64; 3]> = pg.chunks_exact(4).map(|g| [g[1], g[2], g[3]]).collect();
        (phi, grad)
    } else {
        (Vec::new(), Vec::new())
    };
    let mut jump = 0.0;
    let raw = match params.gradient {
        GradientKind::Seed => nodal_color_gradient_on(shape, color, nn, halo)?,
        GradientKind::LevelSet => {
            // Same units and orientation as (9.9): c_I = −w̄ ∇φ with the mean nodal color
            // w̄ = Σ_p w_p / n_nodes (a constant: scaling by the local v_I would inflate the
            // interior, where TetGen's nodal volumes are ~10× the surface's).
            let scale = halo.sum(color[..npo].iter().sum::<f64>()) / halo.sum(nno as f64).max(1.0);
            jump = scale;
            grad_phi.iter().map(|g| [-scale * g[0], -scale * g[1], -scale * g[2]]).collect()
        }
    };
    let mut c = raw.clone();
    apply_cutoff(&mut c, &nodal_volume, params.cutoff_c_m)?;
    // (6.19) pass by pass: the owned nodes' neighbour lists are complete, the ghosts are
    // refreshed after each pass.
    let node_nbr = node_neighbours(shape, nn)?;
    for _ in 0..params.smoothing_passes {
        smooth_vectors(&node_nbr, &mut c, 1)?;
        forward_vectors(halo, &mut c)?;
        smooth_scalars(&node_nbr, &mut nodal_c, 1, None)?;
        halo.forward(&mut nodal_c, 1)?;
    }
    let nodal_normals = normalize(&c);
    let cp = interpolate_unchecked(shape, &c);
    let point_normals = normalize(&cp);
    let (surface_node, surface_point) = match params.gradient {
        GradientKind::LevelSet => {
            let phi_p = interpolate_scalar(shape, &phi)?;
            (
                phi.iter().map(|&f| f < params.surface_level).collect(),
                phi_p.iter().zip(&cp).map(|(&f, c)| f < params.surface_level && norm(c) > 0.0).collect(),
            )
        }
        GradientKind::Seed => (
            c.iter().map(|c| norm(c) > 0.0).collect(),
            cp.iter()
                .zip(input.point_volume)
                .map(|(c, v)| norm(c) > 0.0 && norm(c) >= params.cutoff_c_m * v.cbrt())
                .collect::<Vec<bool>>(),
        ),
    };
    let mut kappa_div = divergence_curvature(shape, &nodal_normals)?;
    let pc = principal_curvatures(shape, &nodal_normals, &point_normals)?;
    let mut kappa_mean: Vec<f64> = pc.iter().map(|k| 0.5 * (k[0] + k[1])).collect();
    for (p, &s) in surface_point.iter().enumerate() {
        if !s {
            kappa_div[p] = 0.0;
            kappa_mean[p] = 0.0;
        }
    }
    if params.curvature_passes > 0 {
        smooth_point_curvatures(
            shape,
            point_gid,
            &surface_point,
            [&mut kappa_div, &mut kappa_mean],
            params.curvature_passes,
            halo,
        )?;
    }
    let kappa = match params.curvature {
        CurvatureMethod::Divergence => kappa_div.clone(),
        CurvatureMethod::Principal => kappa_mean.iter().map(|h| 2.0 * h).collect(),
    };
    let cells = if matches!(params.delta, DeltaKind::LevelSetArea | DeltaKind::BandArea)
        || params.depth_correction
        || params.parallel_area
    {
        level_set_cells(input, &phi, &vec![0.5; np], npo)?
    } else {
        Vec::new()
    };
    let mut delta: Vec<f64> = match params.delta {
        DeltaKind::LevelSetArea => cells.iter().zip(input.point_volume).map(|(c, v)| c.0 / v).collect(),
        DeltaKind::Band | DeltaKind::BandArea => {
            let band = jump * (params.surface_level - 0.5);
            let mut d: Vec<f64> = cp.iter().map(|c| if band > 0.0 { norm(c) / band } else { 0.0 }).collect();
            if params.delta == DeltaKind::BandArea {
                let area = halo.sum(cells[..npo].iter().map(|c| c.0).sum::<f64>());
                let got = halo.sum(
                    (0..npo).filter(|&p| surface_point[p]).map(|p| d[p] * input.point_volume[p]).sum::<f64>(),
                );
                let scale = if got > 0.0 { area / got } else { 0.0 };
                d.iter_mut().for_each(|x| *x *= scale);
            }
            d
        }
        DeltaKind::Color => {
            let cs = interpolate_scalar(shape, &nodal_c)?;
            cp.iter().zip(&cs).map(|(c, &w)| if w > 0.0 { norm(c) / w } else { 0.0 }).collect()
        }
    };
    // Parallel surfaces of a sphere: at depth d below the level set a principal curvature is
    // k = 1/(R − d), the level set's k_s = 1/R = k/(1 + d k); with κ = 2k, κ_s = κ/(1 + d κ/2)
    // (the denominator kept ≥ ½ for points far outside the level set).
    let kappa_csf = if params.depth_correction {
        kappa.iter().zip(&cells).map(|(&k, c)| k / (1.0 + 0.5 * c.1 * k).max(0.5)).collect()
    } else {
        kappa.clone()
    };
    if params.parallel_area {
        for ((d, c), &k) in delta.iter_mut().zip(&cells).zip(&kappa_csf) {
            *d *= (1.0 - 0.5 * c.1 * k).clamp(0.5, 1.5).powi(2);
        }
    }
    if params.delta_passes > 0 {
        let total = |d: &[f64]| {
            halo.sum(
                (0..npo).filter(|&p| surface_point[p]).map(|p| d[p] * input.point_volume[p]).sum::<f64>(),
            )
        };
        let before = total(&delta);
        let mut unused = vec![0.0; np];
        smooth_point_curvatures(
            shape,
            point_gid,
            &surface_point,
            [&mut delta, &mut unused],
            params.delta_passes,
            halo,
        )?;
        let after = total(&delta);
        let f = if after > 0.0 { before / after } else { 0.0 };
        delta.iter_mut().for_each(|d| *d *= f);
    }
    Ok(SurfaceGeometry {
        raw_color_gradient: raw,
        color_gradient: c,
        nodal_color: nodal_c,
        nodal_volume,
        phi,
        nodal_normals,
        point_normals,
        surface_node,
        surface_point,
        kappa_div,
        kappa_mean,
        kappa,
        delta,
        kappa_csf,
    })
}

// ------------------------------------------------------------------------------------------------
// The CSF force (4.40), (6.12), (6.16)

/// The nodal surface-tension load of (6.16) without the Marangoni term: the traction (4.40)
/// `t = −γ κ n` as the volumetric force `f_p δ_p` of the CSF model (6.12), `f_p = −γ_p κ_p n_p`,
/// `δ_p` of [`SurfaceGeometry::delta`] (by default the level-set area per volume), scattered
/// with the shape functions,
///
/// `P_I = Σ_p N_I(x_p) (−γ_p κ_p n_p) δ_p v_p` (6.16),
///
/// over the first `n_points` points (the owned ones: on a partitioned cloud reverse-add the
/// result, [`SurfaceHalo::reverse_add`]). Pass [`SurfaceGeometry::kappa_csf`]; κ is the sum of the principal curvatures (`2/R` on a
/// sphere, the module's convention), so a sphere feels the Laplace pressure `γ κ = 2γ/R`.
/// Points with `κ_p = 0` (off the surface) carry no force. By the partition of unity
/// `Σ_I P_I = Σ_p f_p δ_p v_p` exactly. Sequential scatter in point order.
#[allow(clippy::too_many_arguments)]
pub fn csf_nodal_forces(
    shape: &ShapeFunctions,
    n_nodes: usize,
    n_points: usize,
    gamma: &[f64],
    kappa: &[f64],
    normals: &[[f64; 3]],
    delta: &[f64],
    volume: &[f64],
) -> Result<Vec<[f64; 3]>> {
    check_shape(shape, n_nodes)?;
    if n_points > shape.n_points() {
        return Err(SurfaceError::LengthMismatch {
            what: "points",
            expected: shape.n_points(),
            got: n_points,
        });
    }
    for (what, v) in [("gamma", gamma), ("kappa", kappa), ("delta", delta), ("volume", volume)] {
        check_len(what, shape.n_points(), v.len())?;
        check_finite(what, v)?;
    }
    check_len("normals", shape.n_points(), normals.len())?;
    let mut p_out = vec![[0.0; 3]; n_nodes];
    for p in 0..n_points {
        let w = -gamma[p] * kappa[p] * delta[p] * volume[p];
        if w == 0.0 {
            continue;
        }
        let f = [w * normals[p][0], w * normals[p][1], w * normals[p][2]];
        for e in shape.range(p) {
            let i = shape.supports.nodes[e] as usize;
            for k in 0..3 {
                p_out[i][k] += shape.n[e] * f[k];
            }
        }
    }
    Ok(p_out)
}

/// Positions and volumes of the owned points of all ranks, in ascending global id.
fn gather_points(
    input: &SurfaceInput,
    point_gid: &[u64],
    halo: &dyn SurfaceHalo,
) -> Result<(Vec<[f64; 3]>, Vec<f64>)> {
    let npo = halo.owned_points();
    let gid = halo.all_gather_u64(&point_gid[..npo])?;
    let x = unflat(&halo.all_gather_f64(&flat(&input.point_position[..npo]))?);
    let v = halo.all_gather_f64(&input.point_volume[..npo])?;
    if x.len() != gid.len() || v.len() != gid.len() {
        return Err(SurfaceError::Halo(format!(
            "gathered {} ids, {} positions, {} volumes",
            gid.len(),
            x.len(),
            v.len()
        )));
    }
    let mut order: Vec<usize> = (0..gid.len()).collect();
    order.sort_by_key(|&k| gid[k]);
    Ok((order.iter().map(|&k| x[k]).collect(), order.iter().map(|&k| v[k]).collect()))
}

/// `passes` smoothing passes (6.19) of point curvatures over the surface points among the
/// point neighbours (points sharing a node). The neighbours of an owned point reach beyond the
/// ghost layer, so the owned points' supports (by node gid), flags and values are gathered and
/// smoothed in global-id order on every rank; the local points take their values back.
fn smooth_point_curvatures(
    shape: &ShapeFunctions,
    point_gid: &[u64],
    surface_point: &[bool],
    values: [&mut Vec<f64>; 2],
    passes: u32,
    halo: &dyn SurfaceHalo,
) -> Result<()> {
    let npo = halo.owned_points();
    let bad = |what: &str| SurfaceError::Halo(format!("gathered {what} do not match the gathered ids"));
    let gid = halo.all_gather_u64(&point_gid[..npo])?;
    let len: Vec<u64> = (0..npo).map(|p| shape.range(p).len() as u64).collect();
    let len = halo.all_gather_u64(&len)?;
    let sup = halo.all_gather_u64(&shape.node_gid[..shape.supports.offsets[npo]])?;
    let flag: Vec<u64> = surface_point[..npo].iter().map(|&b| u64::from(b)).collect();
    let flag = halo.all_gather_u64(&flag)?;
    if len.len() != gid.len() || flag.len() != gid.len() || len.iter().sum::<u64>() as usize != sup.len() {
        return Err(bad("supports"));
    }
    let mut start = Vec::with_capacity(gid.len() + 1);
    start.push(0usize);
    for &l in &len {
        start.push(start.last().unwrap() + l as usize);
    }
    let mut order: Vec<usize> = (0..gid.len()).collect();
    order.sort_by_key(|&k| gid[k]);
    let mut nodes_by_gid = sup.clone();
    nodes_by_gid.sort_unstable();
    nodes_by_gid.dedup();
    let dense = |g: u64| nodes_by_gid.binary_search(&g).unwrap_or(0) as u32;
    let mut supports = Supports { offsets: vec![0], nodes: Vec::with_capacity(sup.len()) };
    for &k in &order {
        supports.nodes.extend(sup[start[k]..start[k + 1]].iter().map(|&g| dense(g)));
        supports.offsets.push(supports.nodes.len());
    }
    let nbr = point_neighbours_of(&supports, nodes_by_gid.len());
    let active: Vec<bool> = order.iter().map(|&k| flag[k] != 0).collect();
    let sorted_gid: Vec<u64> = order.iter().map(|&k| gid[k]).collect();
    for v in values {
        let all = halo.all_gather_f64(&v[..npo])?;
        if all.len() != gid.len() {
            return Err(bad("curvatures"));
        }
        let mut s: Vec<f64> = order.iter().map(|&k| all[k]).collect();
        smooth_scalars(&nbr, &mut s, passes, Some(&active))?;
        for (p, x) in v.iter_mut().enumerate() {
            let k = sorted_gid.binary_search(&point_gid[p]).map_err(|_| bad("points"))?;
            *x = s[k];
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wendland_integrates_to_one_and_gradient_matches() {
        let r = 2.0;
        // ∫ 4π d² W(d) dd by the midpoint rule.
        let n = 20000;
        let s: f64 = (0..n)
            .map(|i| {
                let d = (i as f64 + 0.5) * r / n as f64;
                4.0 * std::f64::consts::PI * d * d * wendland(d, r) * r / n as f64
            })
            .sum();
        assert!((s - 1.0).abs() < 1e-8, "{s}");
        let dx = [0.3, -0.4, 0.5];
        let g = wendland_gradient(&dx, r);
        for k in 0..3 {
            let mut a = dx;
            let mut b = dx;
            a[k] += 1e-6;
            b[k] -= 1e-6;
            let fd = (wendland(norm(&a), r) - wendland(norm(&b), r)) / 2e-6;
            assert!((fd - g[k]).abs() < 1e-8, "{k}: {fd} vs {}", g[k]);
        }
    }

    #[test]
    fn principal_curvatures_of_a_sphere_gradient() {
        // K = ∇(x/|x|) = (1 − n⊗n)/r at x = r n: both principal curvatures 1/r.
        let r = 2.0;
        for n in [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.6, 0.0, 0.8], [1.0 / 3f64.sqrt(); 3]] {
            let mut k = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    k[i][j] = (f64::from(u8::from(i == j)) - n[i] * n[j]) / r;
                }
            }
            let [k1, k2] = principal_curvatures_at(&k, &n);
            assert!((k1 - 0.5).abs() < 1e-14 && (k2 - 0.5).abs() < 1e-14, "{n:?}: {k1} {k2}");
            let (t1, t2) = tangents(&n);
            assert!(dot(&t1, &n).abs() < 1e-15 && dot(&t2, &n).abs() < 1e-15 && dot(&t1, &t2).abs() < 1e-15);
            assert!((norm(&t1) - 1.0).abs() < 1e-15 && (norm(&t2) - 1.0).abs() < 1e-15);
        }
        // A cylinder of radius r about e3 seen at n = e1: κ = (1/r, 0).
        let k = [[0.0; 3], [0.0, 1.0 / r, 0.0], [0.0; 3]];
        let [k1, k2] = principal_curvatures_at(&k, &[1.0, 0.0, 0.0]);
        assert!((k1 - 0.5).abs() < 1e-15 && k2.abs() < 1e-15, "{k1} {k2}");
    }

    #[test]
    fn params_validate_and_default() {
        let p: SurfaceParams = toml::from_str("").unwrap();
        assert_eq!(p, SurfaceParams::default());
        assert_eq!(p.smoothing_passes, 5);
        let bad = SurfaceParams { surface_level: 1.0, ..Default::default() };
        assert!(matches!(bad.validate(), Err(SurfaceError::OutOfRange { name: "surface_level", .. })));
        let bad = SurfaceParams { cutoff_c_m: -1.0, ..Default::default() };
        assert!(matches!(bad.validate(), Err(SurfaceError::OutOfRange { name: "cutoff_c_m", .. })));
        assert!(toml::from_str::<SurfaceParams>("cut_off = 1.0").is_err());
    }
}
