//! Orchestration over material points: support search + LME shape functions with automatic
//! support enlargement on failure, parallel over points with rayon.
//!
//! Results are bitwise independent of the thread count: every point is computed by the same
//! sequence of operations from the same inputs, points are processed in fixed chunks and the
//! chunks are concatenated in point order.

use rayon::prelude::*;

use super::cell_list::CellList;
use super::cloud::{Cloud, Supports};
use super::lme::{lme_shape_functions, LmeFailure, LmeParams};
use super::search::{nearest_node_distance, search_support, SearchParams, SearchScratch};
use super::DiscretizationError;

/// Points per parallel work item (fixed, so the work split never depends on thread count).
const CHUNK: usize = 256;

/// Parameters of [`compute_shape_functions`].
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShapeParams {
    pub search: SearchParams,
    pub lme: LmeParams,
}

/// Supports, LME shape functions and their gradients of all material points
/// (compressed rows: point `p` owns entries `supports.offsets[p]..supports.offsets[p+1]`).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShapeFunctions {
    /// Local node indices of each support, sorted by global node id.
    pub supports: Supports,
    /// Global node ids, same layout as `supports.nodes`.
    pub node_gid: Vec<u64>,
    /// `N_I(x_p)` (6.39).
    pub n: Vec<f64>,
    /// `∇N_I(x_p)`.
    pub grad_n: Vec<[f64; 3]>,
    /// Converged Lagrange multiplier λ_p (6.40), warm start of the next solve.
    pub lambda: Vec<[f64; 3]>,
    /// `r_p` (6.36).
    pub r_p: Vec<f64>,
    /// `β_p = γ_LME / (2 r_p)²` (6.38).
    pub beta: Vec<f64>,
    /// Final `α_ext` of each point.
    pub alpha_ext: Vec<f64>,
    /// Newton iterations of the accepted solve.
    pub newton_iterations: Vec<u32>,
    /// Whether the accepted solve needed a safeguard (line search / regularization).
    pub fallback: Vec<bool>,
    /// Support enlargements `α_ext ← c_enla α_ext` (search criteria and LME failures).
    pub enlargements: Vec<u32>,
    /// LME failures recovered by enlarging the support.
    pub lme_retries: Vec<u32>,
}

impl ShapeFunctions {
    /// Number of points.
    pub fn n_points(&self) -> usize {
        self.supports.len()
    }
    /// Range of point `p`'s entries.
    #[inline]
    pub fn range(&self, p: usize) -> std::ops::Range<usize> {
        self.supports.offsets[p]..self.supports.offsets[p + 1]
    }
    /// Bytes per point of the support, `N` and `∇N` arrays (local + global ids, offsets).
    pub fn support_bytes_per_point(&self) -> f64 {
        let b = self.supports.nodes.len() * 4
            + self.node_gid.len() * 8
            + self.n.len() * 8
            + self.grad_n.len() * 24
            + self.supports.offsets.len() * 8;
        b as f64 / self.n_points().max(1) as f64
    }
    /// Bytes per point of all arrays of this struct.
    pub fn total_bytes_per_point(&self) -> f64 {
        let per_point = 24 + 8 + 8 + 8 + 4 + 1 + 4 + 4;
        self.support_bytes_per_point() + per_point as f64
    }
    /// Statistics for `meltpoint check` and run logs.
    pub fn stats(&self) -> ShapeStats {
        let mut sizes: Vec<usize> = (0..self.n_points()).map(|p| self.range(p).len()).collect();
        let mut its = self.newton_iterations.clone();
        sizes.sort_unstable();
        its.sort_unstable();
        let mm = |v: &[usize]| -> [usize; 3] {
            if v.is_empty() {
                [0; 3]
            } else {
                [v[0], v[v.len() / 2], v[v.len() - 1]]
            }
        };
        let its_us: Vec<usize> = its.iter().map(|&i| i as usize).collect();
        ShapeStats {
            points: self.n_points(),
            support_size: mm(&sizes),
            support_mean: sizes.iter().sum::<usize>() as f64 / sizes.len().max(1) as f64,
            newton_iterations: mm(&its_us),
            fallback_points: self.fallback.iter().filter(|&&f| f).count(),
            enlarged_points: self.enlargements.iter().filter(|&&e| e > 0).count(),
            total_enlargements: self.enlargements.iter().map(|&e| e as u64).sum(),
            lme_retry_points: self.lme_retries.iter().filter(|&&e| e > 0).count(),
            max_enlargements: self.enlargements.iter().copied().max().unwrap_or(0),
        }
    }
}

/// Summary statistics of a shape-function evaluation.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShapeStats {
    pub points: usize,
    /// min / median / max support size.
    pub support_size: [usize; 3],
    pub support_mean: f64,
    /// min / median / max Newton iterations.
    pub newton_iterations: [usize; 3],
    /// Points whose Newton solve used a safeguard (line search or regularization).
    pub fallback_points: usize,
    /// Points whose support was enlarged at least once.
    pub enlarged_points: usize,
    /// Sum of all enlargements.
    pub total_enlargements: u64,
    /// Points whose LME solve failed once and was recovered by enlarging the support.
    pub lme_retry_points: usize,
    /// Largest number of enlargements of one point.
    pub max_enlargements: u32,
}

impl std::fmt::Display for ShapeStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [s0, s1, s2] = self.support_size;
        let [i0, i1, i2] = self.newton_iterations;
        write!(
            f,
            "points {} | support min/median/max {s0}/{s1}/{s2} (mean {:.1}) | Newton min/median/max {i0}/{i1}/{i2} | \
             fallback {} | enlarged {} points ({} enlargements, max {}) | LME retries {}",
            self.points,
            self.support_mean,
            self.fallback_points,
            self.enlarged_points,
            self.total_enlargements,
            self.max_enlargements,
            self.lme_retry_points
        )
    }
}

struct PointInputs<'a> {
    nodes: &'a [[f64; 3]],
    node_gid: &'a [u64],
    points: &'a [[f64; 3]],
    volume: &'a [f64],
    point_gid: &'a [u64],
    previous: &'a Supports,
    lambda_prev: Option<&'a [[f64; 3]]>,
    cells: &'a CellList,
    params: &'a ShapeParams,
}

#[derive(Default)]
struct Scratch {
    search: SearchScratch,
    support: Vec<u32>,
    coords: Vec<[f64; 3]>,
    n: Vec<f64>,
    grad: Vec<[f64; 3]>,
}

fn validate_inputs(inp: &PointInputs) -> Result<(), DiscretizationError> {
    inp.params.search.validate()?;
    inp.params.lme.validate()?;
    let bad = |name, reason: String| Err(DiscretizationError::InvalidInput { name, reason });
    let np = inp.points.len();
    if inp.nodes.len() != inp.node_gid.len() {
        return bad("node_gid", "length differs from node positions".into());
    }
    if inp.volume.len() != np || inp.point_gid.len() != np || inp.previous.len() != np {
        return bad("points", "position, volume, gid and previous-support lengths differ".into());
    }
    if inp.lambda_prev.is_some_and(|l| l.len() != np) {
        return bad("lambda_prev", "length differs from the number of points".into());
    }
    if inp.previous.nodes.iter().any(|&i| i as usize >= inp.nodes.len()) {
        return bad("previous", "support references a node beyond the node arrays".into());
    }
    if inp.nodes.len() > u32::MAX as usize {
        return bad("nodes", "more than 2³² nodes on one rank".into());
    }
    Ok(())
}

fn default_cell_size(inp: &PointInputs) -> f64 {
    let mut r: Vec<f64> = (0..inp.points.len())
        .filter_map(|p| nearest_node_distance(&inp.points[p], inp.previous.of(p), inp.nodes))
        .collect();
    if r.is_empty() {
        return 0.0;
    }
    let mid = r.len() / 2;
    let (_, m, _) = r.select_nth_unstable_by(mid, f64::total_cmp);
    inp.params.search.alpha_ext * *m
}

/// Processes one point: search, LME, enlargement on failure. Appends its row to `out`.
fn one_point(
    p: usize,
    inp: &PointInputs,
    s: &mut Scratch,
    out: &mut ShapeFunctions,
) -> Result<(), DiscretizationError> {
    let x = &inp.points[p];
    let gid = inp.point_gid[p];
    let sp = &inp.params.search;
    let r_p = nearest_node_distance(x, inp.previous.of(p), inp.nodes).ok_or_else(|| {
        DiscretizationError::SupportSearch {
            point_gid: gid,
            reason: "previous support is empty or coincides with the point".into(),
        }
    })?;
    let h = 2.0 * r_p;
    let beta = inp.params.lme.gamma / (h * h);
    let mut alpha = sp.alpha_ext;
    let mut min_count = 0usize;
    let mut enlargements = 0u32;
    let mut retries = 0u32;
    let mut last_failure: Option<LmeFailure> = None;
    loop {
        let found = search_support(
            x,
            inp.volume[p],
            r_p,
            alpha,
            min_count,
            inp.nodes,
            inp.node_gid,
            inp.cells,
            sp,
            &mut s.search,
            &mut s.support,
        )
        .map_err(|reason| match last_failure {
            None => DiscretizationError::SupportSearch { point_gid: gid, reason },
            Some(f) => DiscretizationError::Lme {
                point_gid: gid,
                enlargements,
                reason: format!("{f}; then the search failed: {reason}"),
            },
        })?;
        enlargements += found.enlargements;
        alpha = found.alpha_ext;
        let k = s.support.len();
        s.coords.clear();
        s.coords.extend(s.support.iter().map(|&i| inp.nodes[i as usize]));
        s.n.resize(k, 0.0);
        s.grad.resize(k, [0.0; 3]);
        let mut lam = match (retries, inp.lambda_prev) {
            (0, Some(l)) => l[p],
            _ => [0.0; 3],
        };
        match lme_shape_functions(x, &s.coords, beta, h, &mut lam, &mut s.n, &mut s.grad, &inp.params.lme) {
            Ok(o) => {
                out.supports.nodes.extend_from_slice(&s.support);
                out.supports.offsets.push(out.supports.nodes.len());
                out.node_gid.extend(s.support.iter().map(|&i| inp.node_gid[i as usize]));
                out.n.extend_from_slice(&s.n);
                out.grad_n.extend_from_slice(&s.grad);
                out.lambda.push(lam);
                out.r_p.push(r_p);
                out.beta.push(beta);
                out.alpha_ext.push(alpha);
                out.newton_iterations.push(o.iterations);
                out.fallback.push(o.fallback);
                out.enlargements.push(enlargements);
                out.lme_retries.push(retries);
                return Ok(());
            }
            Err(f) => {
                last_failure = Some(f);
                retries += 1;
                enlargements += 1;
                if enlargements > sp.max_enlargements || k == inp.nodes.len() {
                    return Err(DiscretizationError::Lme {
                        point_gid: gid,
                        enlargements,
                        reason: f.to_string(),
                    });
                }
                min_count = k;
                alpha *= sp.c_enla;
            }
        }
    }
}

fn empty_rows(n: usize, with_offset0: bool) -> ShapeFunctions {
    let mut o = ShapeFunctions::default();
    o.supports.offsets.reserve(n + 1);
    if with_offset0 {
        o.supports.offsets.push(0);
    }
    o
}

fn concat(parts: Vec<ShapeFunctions>, n_points: usize) -> ShapeFunctions {
    let mut all = empty_rows(n_points, true);
    for part in parts {
        let base = all.supports.nodes.len();
        all.supports.offsets.extend(part.supports.offsets.iter().map(|o| o + base));
        all.supports.nodes.extend_from_slice(&part.supports.nodes);
        all.node_gid.extend_from_slice(&part.node_gid);
        all.n.extend_from_slice(&part.n);
        all.grad_n.extend_from_slice(&part.grad_n);
        all.lambda.extend_from_slice(&part.lambda);
        all.r_p.extend_from_slice(&part.r_p);
        all.beta.extend_from_slice(&part.beta);
        all.alpha_ext.extend_from_slice(&part.alpha_ext);
        all.newton_iterations.extend_from_slice(&part.newton_iterations);
        all.fallback.extend_from_slice(&part.fallback);
        all.enlargements.extend_from_slice(&part.enlargements);
        all.lme_retries.extend_from_slice(&part.lme_retries);
    }
    all
}

/// Support search (6.36)–(6.37) and LME shape functions (6.38)–(6.41) of every material
/// point, with automatic support enlargement when the Newton iteration fails.
///
/// * `nodes`, `node_gid` — node positions and global ids (the ids order each support);
/// * `points`, `volume`, `point_gid` — material points;
/// * `previous` — each point's previous support (local node indices), e.g.
///   [`Cloud::initial_supports`]; it defines `r_p` (6.36);
/// * `lambda_prev` — warm start of λ (previous step), or `None` for zero.
///
/// A point fails (hard error) only when no admissible support exists within
/// `max_enlargements` enlargements (e.g. it lies outside the hull of all nodes).
#[allow(clippy::too_many_arguments)]
pub fn compute_shape_functions(
    nodes: &[[f64; 3]],
    node_gid: &[u64],
    points: &[[f64; 3]],
    volume: &[f64],
    point_gid: &[u64],
    previous: &Supports,
    lambda_prev: Option<&[[f64; 3]]>,
    params: &ShapeParams,
) -> Result<ShapeFunctions, DiscretizationError> {
    let dummy = CellList::new(&[], 1.0);
    let inp = PointInputs {
        nodes,
        node_gid,
        points,
        volume,
        point_gid,
        previous,
        lambda_prev,
        cells: &dummy,
        params,
    };
    validate_inputs(&inp)?;
    let cells = CellList::new(nodes, default_cell_size(&inp));
    let inp = PointInputs { cells: &cells, ..inp };
    let np = points.len();
    let n_chunks = np.div_ceil(CHUNK);
    let parts: Vec<Result<ShapeFunctions, DiscretizationError>> = (0..n_chunks)
        .into_par_iter()
        .map(|c| {
            let range = c * CHUNK..((c + 1) * CHUNK).min(np);
            let mut out = empty_rows(range.len(), false);
            let mut s = Scratch::default();
            for p in range {
                one_point(p, &inp, &mut s, &mut out)?;
            }
            Ok(out)
        })
        .collect();
    let parts: Result<Vec<_>, _> = parts.into_iter().collect();
    Ok(concat(parts?, np))
}

/// Support lengths, concatenated supports and enlargement counts of one chunk of points.
type SearchChunk = (Vec<usize>, Vec<u32>, Vec<u32>);

/// Search only (fig. 6.5, no LME): the admissible supports and each point's enlargement count.
/// Used for benchmarks and diagnostics.
pub fn search_supports(
    nodes: &[[f64; 3]],
    node_gid: &[u64],
    points: &[[f64; 3]],
    volume: &[f64],
    point_gid: &[u64],
    previous: &Supports,
    params: &SearchParams,
) -> Result<(Supports, Vec<u32>), DiscretizationError> {
    let sp = ShapeParams { search: *params, lme: LmeParams::default() };
    let dummy = CellList::new(&[], 1.0);
    let inp = PointInputs {
        nodes,
        node_gid,
        points,
        volume,
        point_gid,
        previous,
        lambda_prev: None,
        cells: &dummy,
        params: &sp,
    };
    validate_inputs(&inp)?;
    let cells = CellList::new(nodes, default_cell_size(&inp));
    let np = points.len();
    let parts: Vec<Result<SearchChunk, DiscretizationError>> = (0..np.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut s = SearchScratch::default();
            let mut sup = Vec::new();
            let (mut lens, mut all, mut enl) = (Vec::new(), Vec::new(), Vec::new());
            for p in c * CHUNK..((c + 1) * CHUNK).min(np) {
                let gid = point_gid[p];
                let r_p = nearest_node_distance(&points[p], previous.of(p), nodes).ok_or_else(|| {
                    DiscretizationError::SupportSearch {
                        point_gid: gid,
                        reason: "empty or coincident previous support".into(),
                    }
                })?;
                let o = search_support(
                    &points[p],
                    volume[p],
                    r_p,
                    params.alpha_ext,
                    0,
                    nodes,
                    node_gid,
                    &cells,
                    params,
                    &mut s,
                    &mut sup,
                )
                .map_err(|reason| DiscretizationError::SupportSearch { point_gid: gid, reason })?;
                lens.push(sup.len());
                all.extend_from_slice(&sup);
                enl.push(o.enlargements);
            }
            Ok((lens, all, enl))
        })
        .collect();
    let mut supports = Supports { offsets: vec![0], nodes: Vec::new() };
    let mut enlargements = Vec::with_capacity(np);
    for part in parts {
        let (lens, all, enl) = part?;
        for l in lens {
            supports.offsets.push(supports.offsets.last().copied().unwrap_or(0) + l);
        }
        supports.nodes.extend_from_slice(&all);
        enlargements.extend_from_slice(&enl);
    }
    Ok((supports, enlargements))
}

/// LME shape functions (6.38)–(6.41) on fixed supports (no search, no enlargement):
/// `r_p` from `previous`, a failure is an error. Used for benchmarks and when supports are
/// kept fixed.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_lme_on_supports(
    nodes: &[[f64; 3]],
    node_gid: &[u64],
    points: &[[f64; 3]],
    point_gid: &[u64],
    previous: &Supports,
    supports: &Supports,
    lambda_prev: Option<&[[f64; 3]]>,
    params: &LmeParams,
) -> Result<ShapeFunctions, DiscretizationError> {
    params.validate()?;
    let np = points.len();
    if supports.len() != np || previous.len() != np || point_gid.len() != np || nodes.len() != node_gid.len()
    {
        return Err(DiscretizationError::InvalidInput { name: "supports", reason: "lengths differ".into() });
    }
    if supports.nodes.iter().chain(&previous.nodes).any(|&i| i as usize >= nodes.len()) {
        return Err(DiscretizationError::InvalidInput {
            name: "supports",
            reason: "node index out of range".into(),
        });
    }
    let parts: Vec<Result<ShapeFunctions, DiscretizationError>> = (0..np.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let range = c * CHUNK..((c + 1) * CHUNK).min(np);
            let mut out = empty_rows(range.len(), false);
            let mut s = Scratch::default();
            for p in range {
                let gid = point_gid[p];
                let r_p = nearest_node_distance(&points[p], previous.of(p), nodes).ok_or_else(|| {
                    DiscretizationError::SupportSearch {
                        point_gid: gid,
                        reason: "empty or coincident previous support".into(),
                    }
                })?;
                let h = 2.0 * r_p;
                let beta = params.gamma / (h * h);
                let sup = supports.of(p);
                s.coords.clear();
                s.coords.extend(sup.iter().map(|&i| nodes[i as usize]));
                s.n.resize(sup.len(), 0.0);
                s.grad.resize(sup.len(), [0.0; 3]);
                let mut lam = lambda_prev.map_or([0.0; 3], |l| l[p]);
                let o = lme_shape_functions(
                    &points[p],
                    &s.coords,
                    beta,
                    h,
                    &mut lam,
                    &mut s.n,
                    &mut s.grad,
                    params,
                )
                .map_err(|f| DiscretizationError::Lme {
                    point_gid: gid,
                    enlargements: 0,
                    reason: f.to_string(),
                })?;
                out.supports.nodes.extend_from_slice(sup);
                out.supports.offsets.push(out.supports.nodes.len());
                out.node_gid.extend(sup.iter().map(|&i| node_gid[i as usize]));
                out.n.extend_from_slice(&s.n);
                out.grad_n.extend_from_slice(&s.grad);
                out.lambda.push(lam);
                out.r_p.push(r_p);
                out.beta.push(beta);
                out.alpha_ext.push(f64::NAN);
                out.newton_iterations.push(o.iterations);
                out.fallback.push(o.fallback);
                out.enlargements.push(0);
                out.lme_retries.push(0);
            }
            Ok(out)
        })
        .collect();
    let parts: Result<Vec<_>, _> = parts.into_iter().collect();
    Ok(concat(parts?, np))
}

impl Cloud {
    /// Shape functions of the cloud at its initial configuration: previous supports are the
    /// tetrahedra (6.36), λ starts at zero.
    pub fn initial_shape_functions(
        &self,
        params: &ShapeParams,
    ) -> Result<ShapeFunctions, DiscretizationError> {
        let prev = self.initial_supports()?;
        compute_shape_functions(
            &self.node_position,
            &self.node_gid,
            &self.point_position,
            &self.point_volume,
            &self.point_gid,
            &prev,
            None,
            params,
        )
    }
}

/// Interpolation weights of a fixed point `x` in space (a probe): the LME shape functions
/// (6.38)–(6.41) at x on the union of the supports of the material points nearest to x (the
/// nearest [`PROBE_NEIGHBOURS`]), with the nearest point's h (2 × the distance from it to its
/// nearest support node) and β = γ_LME / h², as at the points. The union puts x inside the
/// hull of its support where one point's support (a Kuhn cell's few nodes) need not. Returns
/// the (node index, N_I(x)) pairs, Σ N_I = 1, in ascending node index; a single (node, 1) when
/// x is a node (to 1e-9 of the nearest point's node distance: a probe written as
/// 1.4000000000000001e-4 is the node at 1.4e-4); `None` when the cloud is empty or LME has no
/// solution at x (outside the hull). On the hull's boundary (a probe on a face of the body)
/// LME's λ diverges; x is then moved towards the nearest point by PROBE_INWARD of its
/// distance, an error of that fraction of a spacing times |∇θ|.
pub fn probe_weights(
    node_position: &[[f64; 3]],
    point_position: &[[f64; 3]],
    supports: &Supports,
    gamma_lme: f64,
    x: &[f64; 3],
) -> Option<Vec<(u32, f64)>> {
    let d2 = |a: &[f64; 3], b: &[f64; 3]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>();
    let mut near: Vec<usize> = (0..point_position.len()).collect();
    near.sort_by(|&a, &b| d2(&point_position[a], x).total_cmp(&d2(&point_position[b], x)).then(a.cmp(&b)));
    near.truncate(PROBE_NEIGHBOURS);
    let p = *near.first()?;
    let mut sup: Vec<u32> = near.iter().flat_map(|&q| supports.of(q).iter().copied()).collect();
    sup.sort_unstable();
    sup.dedup();
    let xp = &point_position[p];
    let r = supports
        .of(p)
        .iter()
        .map(|&i| d2(&node_position[i as usize], xp).sqrt())
        .fold(f64::INFINITY, f64::min);
    let snap = (1e-9 * r) * (1e-9 * r);
    if let Some(&i) = sup.iter().find(|&&i| d2(&node_position[i as usize], x) <= snap) {
        return Some(vec![(i, 1.0)]);
    }
    let coords: Vec<[f64; 3]> = sup.iter().map(|&i| node_position[i as usize]).collect();
    let h = 2.0 * r;
    let lme = LmeParams { gamma: gamma_lme, ..Default::default() };
    let beta = lme.gamma / (h * h);
    let (mut n, mut grad) = (vec![0.0; sup.len()], vec![[0.0; 3]; sup.len()]);
    let mut lam = [0.0; 3];
    if lme_shape_functions(x, &coords, beta, h, &mut lam, &mut n, &mut grad, &lme).is_err() {
        let inward: [f64; 3] = std::array::from_fn(|k| x[k] + PROBE_INWARD * (xp[k] - x[k]));
        lam = [0.0; 3];
        lme_shape_functions(&inward, &coords, beta, h, &mut lam, &mut n, &mut grad, &lme).ok()?;
    }
    Some(sup.into_iter().zip(n).collect())
}

/// How far a probe on the hull's boundary is moved towards its nearest point, as a fraction
/// of the distance ([`probe_weights`]).
pub const PROBE_INWARD: f64 = 1e-6;

/// How many nearest material points lend their supports to a probe ([`probe_weights`]).
pub const PROBE_NEIGHBOURS: usize = 8;
