//! Heat conduction kernels (6.3)–(6.9), applied matrix-free per material point.
//!
//! Nodal sums are formed deterministically: each point writes its per-support-entry
//! contributions into a slot of an entry array (parallel over points, no races), then every
//! node sums the slots of its influence domain in ascending global point id
//! ([`Influence`]). The result is bitwise independent of the thread count and of how points
//! are laid out in memory, and — when a rank holds every point that touches its owned nodes —
//! of the rank count too.

use rayon::prelude::*;

use crate::discretization::ShapeFunctions;

/// Points per parallel work item: fixed, so the split never depends on the thread count.
pub const CHUNK: usize = 512;

/// Fewest items a loop hands to the thread pool: below it the loop runs on the calling
/// thread. A parallel region started outside the pool waits for a worker to take it up, which
/// on this project's 2-core VM costs ~0.1 ms, more than a loop over a few thousand nodes
/// (measured on the implicit linear bench, 7161 nodes: 0.12 ms of diagnostics per step).
pub const SERIAL_BELOW: usize = 16 * CHUNK;

/// `f(i, &mut out[i])` for every item, on the pool in runs of at least `min_len` items when
/// there are [`SERIAL_BELOW`] or more, else in order on this thread: the same values either
/// way (every item is computed alone).
pub fn for_each_item<T: Send>(out: &mut [T], min_len: usize, f: impl Fn(usize, &mut T) + Sync) {
    if out.len() < SERIAL_BELOW {
        out.iter_mut().enumerate().for_each(|(i, o)| f(i, o));
    } else {
        out.par_iter_mut().enumerate().with_min_len(min_len).for_each(|(i, o)| f(i, o));
    }
}

/// The transpose of the supports: for each node, the support entries (indices into
/// `ShapeFunctions::n`) of the points whose support holds it, sorted by global point id.
#[derive(Debug, Clone, Default)]
pub struct Influence {
    /// Node `i` owns `entries[offsets[i]..offsets[i + 1]]`.
    pub offsets: Vec<usize>,
    /// Entry indices.
    pub entries: Vec<u32>,
}

impl Influence {
    /// Build from shape functions over `n_nodes` local nodes, ordering each node's entries by
    /// the global id of their point.
    pub fn build(sf: &ShapeFunctions, point_gid: &[u64], n_nodes: usize) -> Self {
        let np = sf.n_points();
        let mut count = vec![0usize; n_nodes + 1];
        for &i in &sf.supports.nodes {
            count[i as usize + 1] += 1;
        }
        for i in 0..n_nodes {
            count[i + 1] += count[i];
        }
        let offsets = count.clone();
        // Visit points in ascending gid so each node's entries come out sorted by gid.
        let mut order: Vec<usize> = (0..np).collect();
        order.sort_by_key(|&p| point_gid[p]);
        let mut fill = count;
        let mut entries = vec![0u32; sf.supports.nodes.len()];
        for p in order {
            for e in sf.range(p) {
                let i = sf.supports.nodes[e] as usize;
                entries[fill[i]] = e as u32;
                fill[i] += 1;
            }
        }
        Self { offsets, entries }
    }

    /// `out[i] = Σ_{e ∈ influence(i)} vals[e]`, summed in ascending point id.
    pub fn gather(&self, vals: &[f64], out: &mut [f64]) {
        for_each_item(out, CHUNK, |i, o| {
            let mut s = 0.0;
            for &e in &self.entries[self.offsets[i]..self.offsets[i + 1]] {
                s += vals[e as usize];
            }
            *o = s;
        });
    }
}

/// Lumped nodal values Σ_p N_I(x_p) w_p (6.4): mass with w = m_p, and so on.
pub fn lump(sf: &ShapeFunctions, infl: &Influence, w: &[f64], scratch: &mut Vec<f64>, out: &mut [f64]) {
    scratch.resize(sf.n.len(), 0.0);
    for p in 0..sf.n_points() {
        for e in sf.range(p) {
            scratch[e] = sf.n[e] * w[p];
        }
    }
    infl.gather(scratch, out);
}

/// θ_p = Σ_I N_I θ_I and ∇θ_p = Σ_I ∇N_I θ_I of point `p`: the one sum every gather of the
/// point fields takes, so they agree bit for bit.
#[inline]
fn point_field(sf: &ShapeFunctions, theta: &[f64], p: usize) -> (f64, [f64; 3]) {
    let (mut tv, mut gv) = (0.0, [0.0; 3]);
    let r = sf.range(p);
    for ((&i, &n), dn) in sf.supports.nodes[r.clone()].iter().zip(&sf.n[r.clone()]).zip(&sf.grad_n[r]) {
        let th = theta[i as usize];
        tv += n * th;
        for (gk, &dk) in gv.iter_mut().zip(dn) {
            *gk += dk * th;
        }
    }
    (tv, gv)
}

/// Point temperatures and gradients: θ_p = Σ_I N_I θ_I, ∇θ_p = Σ_I ∇N_I θ_I.
pub fn point_fields(sf: &ShapeFunctions, theta: &[f64], theta_p: &mut [f64], grad_p: &mut [[f64; 3]]) {
    theta_p
        .par_iter_mut()
        .zip(grad_p.par_iter_mut())
        .enumerate()
        .with_min_len(CHUNK)
        .for_each(|(p, (t, g))| (*t, *g) = point_field(sf, theta, p));
}

/// [`point_fields`] (the same sums in the same order), with `f(points, θ_p, ∇θ_p)` called on
/// each chunk of [`CHUNK`] points right after its fields are gathered, while they are in
/// cache: the results in chunk order (a reduction folded in that order does not depend on
/// the thread count).
pub fn point_fields_then<T: Send>(
    sf: &ShapeFunctions,
    theta: &[f64],
    theta_p: &mut [f64],
    grad_p: &mut [[f64; 3]],
    f: impl Fn(std::ops::Range<usize>, &[f64], &[[f64; 3]]) -> T + Sync,
) -> Vec<T> {
    theta_p
        .par_chunks_mut(CHUNK)
        .zip(grad_p.par_chunks_mut(CHUNK))
        .enumerate()
        .map(|(c, (tc, gc))| {
            let start = c * CHUNK;
            for (k, (t, g)) in tc.iter_mut().zip(gc.iter_mut()).enumerate() {
                (*t, *g) = point_field(sf, theta, start + k);
            }
            f(start..start + tc.len(), tc, gc)
        })
        .collect()
}

/// [`point_fields_then`], and in the same pass over each chunk the conduction entries
/// −v_p k(θ_p) ∇N_I(x_p)·∇θ_p of (6.3) into `entries` (support-entry order), with k from
/// `conductivity`: bitwise the entries [`crate::physics::terms::Conduction`] adds to zeroed
/// entries. The shape-function gradients are read once for both while they are in cache (the
/// explicit Galerkin step: the fields at θ^{n+1} serve the step's QoIs and the next step's
/// rates).
#[allow(clippy::too_many_arguments)]
pub fn point_fields_conduction_then<T: Send>(
    sf: &ShapeFunctions,
    theta: &[f64],
    volume: &[f64],
    conductivity: impl Fn(f64) -> f64 + Sync,
    theta_p: &mut [f64],
    grad_p: &mut [[f64; 3]],
    entries: &mut [f64],
    f: impl Fn(std::ops::Range<usize>, &[f64], &[[f64; 3]]) -> T + Sync,
) -> Vec<T> {
    let offsets = &sf.supports.offsets;
    theta_p
        .par_chunks_mut(CHUNK)
        .zip(grad_p.par_chunks_mut(CHUNK))
        .zip(entry_chunks(sf, entries).into_par_iter())
        .enumerate()
        .map(|(c, ((tc, gc), (_, o)))| {
            let start = c * CHUNK;
            let e0 = offsets[start];
            for (k, (t, g)) in tc.iter_mut().zip(gc.iter_mut()).enumerate() {
                let p = start + k;
                let (tv, gv) = point_field(sf, theta, p);
                (*t, *g) = (tv, gv);
                let vk = volume[p] * conductivity(tv);
                let r = sf.range(p);
                for (o, dn) in o[r.start - e0..r.end - e0].iter_mut().zip(&sf.grad_n[r]) {
                    *o = 0.0 + -vk * (dn[0] * gv[0] + dn[1] * gv[1] + dn[2] * gv[2]);
                }
            }
            f(start..start + tc.len(), tc, gc)
        })
        .collect()
}

/// θ_p = Σ_I N_I(x_p) θ_I alone (the values of [`point_fields`], bitwise: the same sums in the
/// same order, without the gradients).
pub fn point_values(sf: &ShapeFunctions, theta: &[f64], theta_p: &mut [f64]) {
    for_each_item(theta_p, CHUNK, |p, t| {
        let r = sf.range(p);
        let mut tv = 0.0;
        for (&i, &n) in sf.supports.nodes[r.clone()].iter().zip(&sf.n[r]) {
            tv += n * theta[i as usize];
        }
        *t = tv;
    });
}

/// Calls `f(points, o)` for consecutive chunks of [`CHUNK`] points, in parallel, with `o`
/// the slice of `out` holding the support entries of those points (entry `e` of the cloud is
/// `o[e − offsets[points.start]]`). Every chunk writes only its own entries, so there are no
/// races and the result does not depend on the thread count.
pub fn for_each_chunk_entries(
    sf: &ShapeFunctions,
    out: &mut [f64],
    f: impl Fn(std::ops::Range<usize>, &mut [f64]) + Sync,
) {
    entry_chunks(sf, out).into_par_iter().for_each(|(r, o)| f(r, o));
}

/// `out` (one value per support entry) split into the entries of consecutive chunks of
/// [`CHUNK`] points, each with its points.
fn entry_chunks<'a>(sf: &ShapeFunctions, out: &'a mut [f64]) -> Vec<(std::ops::Range<usize>, &'a mut [f64])> {
    let offsets = &sf.supports.offsets;
    let np = sf.n_points();
    let mut rest = out;
    let mut chunks = Vec::with_capacity(np / CHUNK + 1);
    let mut p0 = 0;
    while p0 < np {
        let p1 = (p0 + CHUNK).min(np);
        let (a, b) = std::mem::take(&mut rest).split_at_mut(offsets[p1] - offsets[p0]);
        chunks.push((p0..p1, a));
        rest = b;
        p0 = p1;
    }
    chunks
}

/// Gershgorin bound of the largest eigenvalue of C⁻¹K (K of (6.3) with `k_max`, plus the
/// Robin diagonal α dA_I), so that forward Euler (6.9) is stable for Δt ≤ 2/λ_max:
/// λ_max ≤ max_I (Σ_J |K_IJ| + α_I dA_I) / C_I, with C_I = m_I c_min the smallest lumped
/// capacity the material can have. Costs O(N_sup²) per point: run once per shape-function
/// update, never per explicit step.
pub fn gershgorin_lambda_max(
    sf: &ShapeFunctions,
    volume: &[f64],
    k_max: f64,
    capacity_min: &[f64],
    robin_diag: &[f64],
) -> f64 {
    let n_nodes = capacity_min.len();
    let mut row = robin_diag.to_vec();
    for p in 0..sf.n_points() {
        let r = sf.range(p);
        let vk = volume[p] * k_max;
        for a in r.clone() {
            let ia = sf.supports.nodes[a] as usize;
            let ga = sf.grad_n[a];
            for b in r.clone() {
                let gb = sf.grad_n[b];
                row[ia] += (vk * (ga[0] * gb[0] + ga[1] * gb[1] + ga[2] * gb[2])).abs();
            }
        }
    }
    (0..n_nodes).map(|i| row[i] / capacity_min[i]).fold(0.0, f64::max)
}

/// The owned rows of the conduction matrix K_IJ = Σ_p v_p k ∇N_I(x_p)·∇N_J(x_p) (6.15) with one
/// conductivity k, assembled: row `i` holds `(cols, vals)[offsets[i]..offsets[i + 1]]`, columns
/// as local node indices in ascending global id, each value summed over the points of the
/// row's influence domain in ascending point id. The sums do not depend on the rank count
/// (a rank holds every point of its owned nodes' influence domains).
#[derive(Debug, Clone, Default)]
pub struct ConductionRows {
    /// Row `i` is `offsets[i]..offsets[i + 1]`.
    pub offsets: Vec<usize>,
    /// Local node of each entry.
    pub cols: Vec<u32>,
    /// K_IJ.
    pub vals: Vec<f64>,
}

impl ConductionRows {
    /// The first `n_rows` rows (owned nodes) of K with conductivity `k` over the local points.
    pub fn assemble(
        sf: &ShapeFunctions,
        infl: &Influence,
        volume: &[f64],
        k: f64,
        node_gid: &[u64],
        n_rows: usize,
    ) -> Self {
        let offsets = &sf.supports.offsets;
        let rows: Vec<Vec<(u32, f64)>> = (0..n_rows)
            .into_par_iter()
            .with_min_len(64)
            .map(|i| {
                let mut cols: Vec<(u32, f64)> = Vec::new();
                for &e in &infl.entries[infl.offsets[i]..infl.offsets[i + 1]] {
                    let e = e as usize;
                    let p = offsets.partition_point(|&o| o <= e) - 1;
                    let ga = sf.grad_n[e];
                    let vk = volume[p] * k;
                    for b in sf.range(p) {
                        let gb = sf.grad_n[b];
                        cols.push((
                            sf.supports.nodes[b],
                            vk * (ga[0] * gb[0] + ga[1] * gb[1] + ga[2] * gb[2]),
                        ));
                    }
                }
                // Stable: within a column the values keep the influence order (ascending point id).
                cols.sort_by_key(|c| node_gid[c.0 as usize]);
                let mut out: Vec<(u32, f64)> = Vec::with_capacity(cols.len());
                for (j, v) in cols {
                    match out.last_mut() {
                        Some(last) if last.0 == j => last.1 += v,
                        _ => out.push((j, v)),
                    }
                }
                out
            })
            .collect();
        let mut r = Self { offsets: Vec::with_capacity(n_rows + 1), ..Default::default() };
        r.offsets.push(0);
        for row in rows {
            for (j, v) in row {
                r.cols.push(j);
                r.vals.push(v);
            }
            r.offsets.push(r.cols.len());
        }
        r
    }

    /// Gershgorin's bound of the largest eigenvalue of C⁻¹(K + D), D the nodal diagonal
    /// `diag` (Robin α dA_I, radiation), on these rows: λ_max ≤ max_I (Σ_J |K_IJ| + D_I) / C_I.
    /// C⁻¹(K + D) is similar to the symmetric C^{−1/2}(K + D)C^{−1/2}, so λ is real and the
    /// disc of row I bounds it. With zero row sums (Σ_J ∇N_J = 0) Σ_J |K_IJ| = 2 Σ_{J≠I} max(−K_IJ, 0)
    /// — never above the sum of |per-point terms| of [`gershgorin_lambda_max`]. Rows whose
    /// capacity is infinite (orphans) do not count.
    pub fn gershgorin_lambda_max(&self, capacity: &[f64], diag: &[f64]) -> f64 {
        (0..self.offsets.len() - 1)
            .map(|i| {
                let s: f64 = self.vals[self.offsets[i]..self.offsets[i + 1]].iter().map(|v| v.abs()).sum();
                (s + diag[i]) / capacity[i]
            })
            .fold(0.0, f64::max)
    }

    /// Rayleigh quotient of C⁻¹(K + D) after `iterations` power iterations from a fixed
    /// start (one rank: all rows local): a lower bound of λ_max that approaches it.
    pub fn power_lambda_max(&self, capacity: &[f64], diag: &[f64], iterations: usize) -> f64 {
        let n = self.offsets.len() - 1;
        // A start with every mode in it: a deterministic scramble of the node index.
        let mut x: Vec<f64> = (0..n).map(|i| (i as f64 * 0.618_033_988_749_895).fract() - 0.5).collect();
        let mut y = vec![0.0; n];
        let mut lam = 0.0;
        for _ in 0..iterations {
            self.apply_scaled(capacity, diag, &x, &mut y);
            // λ = (x, A x)_C / (x, x)_C with (u, v)_C = Σ C_I u_I v_I (A is C-symmetric).
            let (mut num, mut den) = (0.0, 0.0);
            for i in 0..n {
                if capacity[i].is_finite() {
                    num += capacity[i] * x[i] * y[i];
                    den += capacity[i] * x[i] * x[i];
                }
            }
            lam = num / den;
            let norm = y.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !(norm > 0.0) {
                break;
            }
            for (xi, yi) in x.iter_mut().zip(&y) {
                *xi = yi / norm;
            }
        }
        lam
    }

    /// y = C⁻¹(K + D) x on the rows (x over the local nodes, y over the rows).
    pub fn apply_scaled(&self, capacity: &[f64], diag: &[f64], x: &[f64], y: &mut [f64]) {
        y.par_iter_mut().enumerate().with_min_len(CHUNK).for_each(|(i, yi)| {
            let r = self.offsets[i]..self.offsets[i + 1];
            let s: f64 =
                self.cols[r.clone()].iter().zip(&self.vals[r]).map(|(&j, &v)| v * x[j as usize]).sum();
            *yi = (s + diag[i] * x[i]) / capacity[i];
        });
    }
}

/// (6.10): Δt ≤ C ρ c / k h², h = (mean v_p)^(1/3) — reported beside the Gershgorin bound.
pub fn fried_rheinboldt_dt(rho: f64, c: f64, k: f64, mean_volume: f64, c_factor: f64) -> f64 {
    c_factor * rho * c / k * mean_volume.cbrt().powi(2)
}

/// Row `i` of the conduction matrix K_IJ = Σ_p v_p k_p ∇N_I(x_p)·∇N_J(x_p) (6.15), summarised:
/// how far the row is from that of an M-matrix (discrete maximum principle, (6.5)).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ConductionRow {
    /// K_II.
    pub diagonal: f64,
    /// Σ_{J≠I} |K_IJ| / K_II (1 for an M-matrix row with zero row sum).
    pub row_ratio: f64,
    /// Σ_{J≠I} max(K_IJ, 0) / K_II: the positive off-diagonal mass an M-matrix row lacks.
    pub positive_offdiag: f64,
    /// Points whose support holds the node.
    pub supports: usize,
    /// Whether a column of the row belongs to another body than the node (the body's heat
    /// exchange with a touching body runs through this row).
    pub contact: bool,
}

/// Row `i` of K with the conductivity `k_p(p)` of each point (1 for the geometry alone), from
/// the influence domain of node `i` (complete on owned nodes). `node_body` gives each local
/// node's body.
pub fn conduction_row(
    sf: &ShapeFunctions,
    infl: &Influence,
    volume: &[f64],
    k_p: impl Fn(usize) -> f64,
    node_body: &[u32],
    i: usize,
) -> ConductionRow {
    let offsets = &sf.supports.offsets;
    let mut cols: Vec<(u32, f64)> = Vec::new();
    let entries = &infl.entries[infl.offsets[i]..infl.offsets[i + 1]];
    for &e in entries {
        let e = e as usize;
        let p = offsets.partition_point(|&o| o <= e) - 1;
        let ga = sf.grad_n[e];
        let vk = volume[p] * k_p(p);
        for b in sf.range(p) {
            let gb = sf.grad_n[b];
            cols.push((sf.supports.nodes[b], vk * (ga[0] * gb[0] + ga[1] * gb[1] + ga[2] * gb[2])));
        }
    }
    cols.sort_unstable_by_key(|c| c.0);
    let (mut diag, mut abs_off, mut pos_off, mut contact) = (0.0, 0.0, 0.0, false);
    let mut k = 0;
    while k < cols.len() {
        let j = cols[k].0;
        let mut v = 0.0;
        while k < cols.len() && cols[k].0 == j {
            v += cols[k].1;
            k += 1;
        }
        if j as usize == i {
            diag = v;
        } else {
            abs_off += v.abs();
            pos_off += v.max(0.0);
            contact |= node_body[j as usize] != node_body[i];
        }
    }
    let d = if diag > 0.0 { diag } else { f64::NAN };
    ConductionRow {
        diagonal: diag,
        row_ratio: abs_off / d,
        positive_offdiag: pos_off / d,
        supports: entries.len(),
        contact,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discretization::Cloud;

    /// On a regular Kuhn cube the conduction rows have zero row sums (Σ_J ∇N_J = 0), so
    /// K_II = −Σ_{J≠I} K_IJ; hence row ratio = 1 + 2 × positive off-diagonal mass, exactly.
    #[test]
    fn conduction_rows_have_zero_sums_and_the_ratio_counts_positive_offdiagonals() {
        let mesh = crate::geometry::mesh_box_structured([0.0; 3], [4e-6; 3], 1e-6).unwrap();
        let body = crate::discretization::Body { name: "b".into(), mesh, density: 8000.0 };
        let cloud = Cloud::from_bodies(&[body]).unwrap();
        let sf = cloud.initial_shape_functions(&Default::default()).unwrap();
        let infl = Influence::build(&sf, &cloud.point_gid, cloud.n_nodes());
        let mut any_positive = false;
        for i in 0..cloud.n_nodes() {
            let r = conduction_row(&sf, &infl, &cloud.point_volume, |_| 1.0, &cloud.node_body, i);
            assert!(r.diagonal > 0.0 && r.supports > 0);
            assert!((r.row_ratio - (1.0 + 2.0 * r.positive_offdiag)).abs() < 1e-9, "{r:?}");
            assert!(!r.contact);
            any_positive |= r.positive_offdiag > 1e-12;
        }
        // LME supports hold more than 7 nodes: some off-diagonals are positive.
        assert!(any_positive);
    }

    /// The stable-step estimates against the exact λ_max of C⁻¹(K + D) on a tiny cloud: the
    /// dense eigenvalues of the similar symmetric C^{−1/2}(K + D)C^{−1/2} (nalgebra). Gershgorin
    /// on the assembled rows bounds λ_max from above and is no looser than the sum of
    /// |per-point terms|; power iteration approaches it from below.
    #[test]
    fn assembled_gershgorin_bounds_the_dense_lambda_max_and_is_sharper() {
        let mesh = crate::geometry::mesh_box_structured([0.0; 3], [4e-6; 3], 1e-6).unwrap();
        let body = crate::discretization::Body { name: "b".into(), mesh, density: 8000.0 };
        let cloud = Cloud::from_bodies(&[body]).unwrap();
        let sf = cloud.initial_shape_functions(&Default::default()).unwrap();
        let nn = cloud.n_nodes();
        let infl = Influence::build(&sf, &cloud.point_gid, nn);
        let (k, c) = (20.0, 500.0);
        let mut mass = vec![0.0; nn];
        lump(&sf, &infl, &cloud.point_mass, &mut Vec::new(), &mut mass);
        let cap: Vec<f64> = mass.iter().map(|m| m * c).collect();
        // A Robin-like diagonal on a few nodes, so that D takes part.
        let diag: Vec<f64> = (0..nn).map(|i| if i % 7 == 0 { 1e-7 } else { 0.0 }).collect();
        let rows = ConductionRows::assemble(&sf, &infl, &cloud.point_volume, k, &cloud.node_gid, nn);
        // Dense C^{-1/2}(K + D)C^{-1/2}, and K summed point by point as a check of the rows.
        let a = dense_scaled(&rows, &cap, &diag);
        let mut kd = nalgebra::DMatrix::<f64>::zeros(nn, nn);
        for p in 0..sf.n_points() {
            for ea in sf.range(p) {
                for eb in sf.range(p) {
                    let (ga, gb) = (sf.grad_n[ea], sf.grad_n[eb]);
                    kd[(sf.supports.nodes[ea] as usize, sf.supports.nodes[eb] as usize)] +=
                        cloud.point_volume[p] * k * (ga[0] * gb[0] + ga[1] * gb[1] + ga[2] * gb[2]);
                }
            }
        }
        let kmax = kd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for i in 0..nn {
            let mut row_sum = 0.0;
            for e in rows.offsets[i]..rows.offsets[i + 1] {
                let j = rows.cols[e] as usize;
                assert!((rows.vals[e] - kd[(i, j)]).abs() <= 1e-12 * kmax, "K[{i},{j}]");
                row_sum += rows.vals[e];
            }
            // Zero row sums (Σ_J ∇N_J = 0, to the LME tolerance).
            assert!(row_sum.abs() <= 1e-8 * kd[(i, i)], "row {i} sums to {row_sum:e}");
        }
        assert!((&a - a.transpose()).amax() <= 1e-12 * a.amax());
        let exact = nalgebra::SymmetricEigen::new(a).eigenvalues.max();
        let assembled = rows.gershgorin_lambda_max(&cap, &diag);
        let per_point = gershgorin_lambda_max(&sf, &cloud.point_volume, k, &cap, &diag);
        let power = rows.power_lambda_max(&cap, &diag, 500);
        println!(
            "λ_max: dense {exact:.6e}, power (500) {power:.6e}, Gershgorin assembled {assembled:.6e} ({:.3}×), per-point terms {per_point:.6e} ({:.3}×)",
            assembled / exact,
            per_point / exact
        );
        assert!(exact <= assembled * (1.0 + 1e-12), "assembled Gershgorin {assembled:e} < λ_max {exact:e}");
        assert!(assembled <= per_point * (1.0 + 1e-12));
        // Positive and negative per-point terms cancel within the assembled rows: sharper
        // (0.950 of the per-point bound on this cube; 0.67 on the bench's 1.05e5-point box).
        assert!(assembled < 0.96 * per_point, "{assembled:e} vs {per_point:e}");
        assert!(power <= exact * (1.0 + 1e-10) && power >= 0.9 * exact, "power {power:e}, exact {exact:e}");
    }

    /// The dense C^{-1/2}(K + D)C^{-1/2} of `rows`, similar to C⁻¹(K + D) and symmetric.
    fn dense_scaled(rows: &ConductionRows, cap: &[f64], diag: &[f64]) -> nalgebra::DMatrix<f64> {
        let nn = cap.len();
        let mut a = nalgebra::DMatrix::<f64>::zeros(nn, nn);
        for i in 0..nn {
            for e in rows.offsets[i]..rows.offsets[i + 1] {
                let j = rows.cols[e] as usize;
                a[(i, j)] += rows.vals[e] / (cap[i] * cap[j]).sqrt();
            }
            a[(i, i)] += diag[i] / cap[i];
        }
        a
    }

    /// `time.stable_step = "power"`: after [`crate::scene::POWER_ITERATIONS`] power iterations
    /// the Rayleigh quotient λ is within its margin of the dense λ_max on a structured and on
    /// a TetGen box (with a Robin diagonal), so the step POWER_STEP_MARGIN × 2/λ is below the
    /// largest stable step 2/λ_max of forward Euler — and longer than the Gershgorin step.
    #[test]
    fn the_power_step_is_stable_and_longer_than_gershgorin() {
        use crate::scene::{POWER_ITERATIONS, POWER_STEP_MARGIN};
        let meshes = [
            ("structured", crate::geometry::mesh_box_structured([0.0; 3], [4e-6; 3], 1e-6).unwrap()),
            ("TetGen", crate::geometry::mesh_box([0.0; 3], [5e-6; 3], 1e-6).unwrap()),
        ];
        for (name, mesh) in meshes {
            let body = crate::discretization::Body { name: "b".into(), mesh, density: 8000.0 };
            let cloud = Cloud::from_bodies(&[body]).unwrap();
            let sf = cloud.initial_shape_functions(&Default::default()).unwrap();
            let nn = cloud.n_nodes();
            let infl = Influence::build(&sf, &cloud.point_gid, nn);
            let mut mass = vec![0.0; nn];
            lump(&sf, &infl, &cloud.point_mass, &mut Vec::new(), &mut mass);
            let cap: Vec<f64> = mass.iter().map(|m| m * 500.0).collect();
            let diag: Vec<f64> = (0..nn).map(|i| if i % 5 == 0 { 2e-7 } else { 0.0 }).collect();
            let rows = ConductionRows::assemble(&sf, &infl, &cloud.point_volume, 20.0, &cloud.node_gid, nn);
            let exact = nalgebra::SymmetricEigen::new(dense_scaled(&rows, &cap, &diag)).eigenvalues.max();
            let power = rows.power_lambda_max(&cap, &diag, POWER_ITERATIONS);
            let gershgorin = rows.gershgorin_lambda_max(&cap, &diag);
            let (stable, step) = (2.0 / exact, POWER_STEP_MARGIN * 2.0 / power);
            println!(
                "{name} ({nn} nodes): power λ / λ_max = {:.6}, power step / largest stable step = {:.4}, Gershgorin step / largest stable = {:.4}",
                power / exact,
                step / stable,
                (2.0 / gershgorin) / stable
            );
            assert!(power <= exact * (1.0 + 1e-10), "{name}: from below");
            assert!(power >= 0.99 * exact, "{name}: {power:e} against {exact:e}");
            assert!(step < 0.95 * stable, "{name}: {step:e} against {stable:e}");
            assert!(step > 2.0 / gershgorin, "{name}: longer than the Gershgorin step");
        }
    }
}
