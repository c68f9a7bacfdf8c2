//! `[diagnostics.surface]` (#17): the free-surface geometry of fig. 6.2 on a run's (partitioned)
//! cloud, as fields and QoIs.
//!
//! Fields (owned rows, see [`crate::diagnostics::fields`]): nodes `surface` (u8, 1 on the
//! surface nodes of the method), `normal [n, 3]` (6.17), `color_gradient [n, 3]` (smoothed
//! `c_I`), `phi` (the level-set color, 0 with the seed's gradient); points `surface` (u8),
//! `normal [p, 3]` (7.8), `kappa` (the κ of (4.40): `div n` or `κ_1 + κ_2`, so `2/R` on a
//! sphere), `kappa_div` (4.42), `mean_curvature` (H of (9.4), `1/R` on a sphere), all in 1/m.
//!
//! QoIs (summary.json; a figure that is undefined — no interior node, no surface point — is
//! left out): `surface_kappa_mean_1_m` and `surface_kappa_std_1_m` (mean and
//! population standard deviation of `kappa` over the surface points of the method),
//! `surface_kappa_div_mean_1_m`, `surface_mean_curvature_mean_1_m`, and
//! `surface_interior_gradient_ratio`: rms |c_I| of the raw color gradient (before cut-off and
//! smoothing) over the *interior* nodes divided by its rms over the mesh-boundary nodes (fig.
//! 9.4: 0 if the integration constraint (9.13) held). Interior: farther than two edges `2 h`
//! from every mesh-boundary vertex, `h = (6√2 v̄)^{1/3}` the edge of a regular tetrahedron of
//! the mean point volume `v̄` (tests/surface.rs measures the depth from the exact sphere
//! instead, so its figures differ slightly).
//!
//! With `csf_gamma_N_m = γ` also the CSF load (6.16) of [`csf_nodal_forces`] (evaluated, not
//! applied), reverse-added onto the owners: `surface_csf_pressure_Pa`, the pressure jump of
//! its virial `Δp = −Σ_I P_I·x_I / 3V` (Laplace: `2γ/R` on a sphere), and
//! `surface_csf_net_force_relative`, `|Σ_I P_I| / Σ_p |γ κ_p δ_p v_p|` (0 on a closed surface).

use crate::discretization::CellList;
use crate::parallel::Decomposition;
use crate::physics::boundary::{surface_vertices, SurfaceSelect};
use crate::physics::surface::{
    csf_nodal_forces, surface_geometry_on, SurfaceError, SurfaceGeometry, SurfaceHalo, SurfaceInput,
    SurfaceParams,
};
use crate::setup::Problem;

/// The owned rows of the surface fields and the global statistics of one evaluation.
#[derive(Debug, Clone, Default)]
pub struct SurfaceReport {
    /// Nodes: 1 on the surface.
    pub node_surface: Vec<u8>,
    /// Nodes: normal, flattened `[n, 3]`.
    pub node_normal: Vec<f64>,
    /// Nodes: smoothed color gradient, flattened `[n, 3]`.
    pub node_color_gradient: Vec<f64>,
    /// Nodes: level-set color φ (0 with the seed's gradient).
    pub node_phi: Vec<f64>,
    /// Points: 1 on the surface.
    pub point_surface: Vec<u8>,
    /// Points: normal, flattened `[p, 3]`.
    pub point_normal: Vec<f64>,
    /// Points: κ of (4.40) [1/m].
    pub point_kappa: Vec<f64>,
    /// Points: div n (4.42) [1/m].
    pub point_kappa_div: Vec<f64>,
    /// Points: mean curvature H (9.4) [1/m].
    pub point_mean_curvature: Vec<f64>,
    /// Global QoIs by name (module documentation).
    pub qoi: Vec<(&'static str, f64)>,
    /// Global counts: surface nodes, surface points, interior nodes.
    pub counts: [u64; 3],
}

/// Fig. 6.2 on this rank's part of `local` (collective over the decomposition), with the
/// mesh-boundary nodes of `global`'s bodies for the interior measure.
pub fn evaluate(
    local: &Problem,
    global: &Problem,
    dist: &Decomposition,
    params: &SurfaceParams,
) -> Result<SurfaceReport, SurfaceError> {
    let c = &local.cloud;
    let input = SurfaceInput::of(&local.shape, c);
    let g = surface_geometry_on(&input, &c.point_gid, params, dist)?;
    let (no, np) = (dist.n_owned_nodes(), dist.n_owned_points());
    let mut r = SurfaceReport {
        node_surface: g.surface_node[..no].iter().map(|&b| u8::from(b)).collect(),
        node_normal: g.nodal_normals[..no].iter().flatten().copied().collect(),
        node_color_gradient: g.color_gradient[..no].iter().flatten().copied().collect(),
        node_phi: if g.phi.is_empty() { vec![0.0; no] } else { g.phi[..no].to_vec() },
        point_surface: g.surface_point[..np].iter().map(|&b| u8::from(b)).collect(),
        point_normal: g.point_normals[..np].iter().flatten().copied().collect(),
        point_kappa: g.kappa[..np].to_vec(),
        point_kappa_div: g.kappa_div[..np].to_vec(),
        point_mean_curvature: g.kappa_mean[..np].to_vec(),
        ..Default::default()
    };
    let stats = curvature_stats(&g, np, dist);
    let (ratio, n_interior) = interior_ratio(&g, local, global, dist);
    r.qoi = vec![
        ("surface_kappa_mean_1_m", stats.kappa[0]),
        ("surface_kappa_std_1_m", stats.kappa[1]),
        ("surface_kappa_div_mean_1_m", stats.kappa_div),
        ("surface_mean_curvature_mean_1_m", stats.mean_curvature),
        ("surface_interior_gradient_ratio", ratio),
    ];
    if let Some(gamma) = params.csf_gamma_N_m {
        let [dp, net] = csf_load(&g, local, dist, gamma)?;
        r.qoi.push(("surface_csf_pressure_Pa", dp));
        r.qoi.push(("surface_csf_net_force_relative", net));
    }
    let surface_nodes = g.surface_node[..no].iter().filter(|&&b| b).count() as u64;
    r.counts = [dist.sum_u64(surface_nodes), stats.n, n_interior];
    Ok(r)
}

struct Stats {
    n: u64,
    kappa: [f64; 2],
    kappa_div: f64,
    mean_curvature: f64,
}

/// Mean and spread of the curvatures over the owned surface points of all ranks.
fn curvature_stats(g: &SurfaceGeometry, np: usize, dist: &Decomposition) -> Stats {
    let on: Vec<usize> = (0..np).filter(|&p| g.surface_point[p]).collect();
    let n = dist.sum_u64(on.len() as u64);
    // No surface point: undefined (NaN, left out of summary.json).
    let nf = if n > 0 { n as f64 } else { f64::NAN };
    let mean = |v: &[f64]| dist.sum(on.iter().map(|&p| v[p]).sum::<f64>()) / nf;
    let m = mean(&g.kappa);
    let var = dist.sum(on.iter().map(|&p| (g.kappa[p] - m).powi(2)).sum::<f64>()) / nf;
    Stats { n, kappa: [m, var.sqrt()], kappa_div: mean(&g.kappa_div), mean_curvature: mean(&g.kappa_mean) }
}

/// rms |raw c_I| over the interior nodes / rms over the mesh-boundary nodes (owned nodes of
/// all ranks), and the number of interior nodes.
fn interior_ratio(
    g: &SurfaceGeometry,
    local: &Problem,
    global: &Problem,
    dist: &Decomposition,
) -> (f64, u64) {
    let gc = &global.cloud;
    let mut boundary_gid: Vec<u64> = Vec::new();
    for b in &global.bodies {
        boundary_gid
            .extend(surface_vertices(&b.mesh, SurfaceSelect::All).iter().map(|&v| b.first_node + v as u64));
    }
    boundary_gid.sort_unstable();
    boundary_gid.dedup();
    // Global node gids are the global node indices (setup numbers them in order).
    let boundary_x: Vec<[f64; 3]> =
        boundary_gid.iter().filter_map(|&id| gc.node_position.get(id as usize).copied()).collect();
    if boundary_x.is_empty() {
        return (f64::NAN, 0);
    }
    let np_global = gc.n_points().max(1) as f64;
    let mean_v = gc.point_volume.iter().sum::<f64>() / np_global;
    let depth = 2.0 * (6.0 * std::f64::consts::SQRT_2 * mean_v).cbrt();
    let cells = CellList::new(&boundary_x, depth.max(f64::MIN_POSITIVE));
    let c = &local.cloud;
    let (mut s_in, mut n_in, mut s_b, mut n_b) = (0.0, 0u64, 0.0, 0u64);
    let mut near = Vec::new();
    for i in 0..dist.n_owned_nodes() {
        let c2: f64 = g.raw_color_gradient[i].iter().map(|x| x * x).sum();
        if boundary_gid.binary_search(&c.node_gid[i]).is_ok() {
            s_b += c2;
            n_b += 1;
            continue;
        }
        near.clear();
        cells.within(&boundary_x, &c.node_position[i], depth, &mut near);
        if near.is_empty() {
            s_in += c2;
            n_in += 1;
        }
    }
    let (s_in, n_in, s_b, n_b) = (dist.sum(s_in), dist.sum_u64(n_in), dist.sum(s_b), dist.sum_u64(n_b));
    if n_in == 0 || n_b == 0 || s_b == 0.0 {
        return (f64::NAN, n_in);
    }
    (((s_in / n_in as f64) / (s_b / n_b as f64)).sqrt(), n_in)
}

/// The virial pressure and the relative net force of the CSF load (6.16) at a constant γ:
/// scattered from the owned points, reverse-added onto the owned nodes, summed over ranks.
fn csf_load(
    g: &SurfaceGeometry,
    local: &Problem,
    dist: &Decomposition,
    gamma: f64,
) -> Result<[f64; 2], SurfaceError> {
    let c = &local.cloud;
    let (nn, np, no) = (c.n_nodes(), c.n_points(), dist.n_owned_points());
    let gam = vec![gamma; np];
    let p = csf_nodal_forces(
        &local.shape,
        nn,
        no,
        &gam,
        &g.kappa_csf,
        &g.point_normals,
        &g.delta,
        &c.point_volume,
    )?;
    let mut flat: Vec<f64> = p.iter().flatten().copied().collect();
    SurfaceHalo::reverse_add(dist, &mut flat, 3)?;
    let (mut virial, mut total) = (0.0, [0.0; 3]);
    for (f, x) in flat.chunks_exact(3).zip(&c.node_position).take(dist.n_owned_nodes()) {
        virial += f[0] * x[0] + f[1] * x[1] + f[2] * x[2];
        for k in 0..3 {
            total[k] += f[k];
        }
    }
    let scale: f64 = (0..no).map(|q| (gamma * g.kappa_csf[q] * g.delta[q] * c.point_volume[q]).abs()).sum();
    let volume: f64 = c.point_volume[..no].iter().sum();
    let (virial, scale, volume) = (dist.sum(virial), dist.sum(scale), dist.sum(volume));
    let total = total.map(|t| dist.sum(t));
    let net = total.iter().map(|t| t * t).sum::<f64>().sqrt() / scale.max(f64::MIN_POSITIVE);
    Ok([-virial / (3.0 * volume), net])
}
