//! Support domain search (6.36)–(6.37), fig. 6.5, for one material point.

use super::cell_list::CellList;
use super::hull::{hull_volume_and_depth, HullScratch};
use super::DiscretizationError;

/// Parameters of the support search.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SearchParams {
    /// Initial search radius extension factor `α_ext` (6.36): radius `α_ext · r_p`.
    /// Not given in the seed; a speed/accuracy knob.
    pub alpha_ext: f64,
    /// Enlarge factor `c_enla` (fig. 6.5): `α_ext ← c_enla · α_ext` on each retry
    /// (1.01 in fig. D.3).
    pub c_enla: f64,
    /// Upper bound on enlargements per point before giving up with an error.
    pub max_enlargements: u32,
    /// The point must lie at least `min_depth · r_p` inside the support's convex hull
    /// ("strictly inside").
    pub min_depth: f64,
    /// Relative margin of (6.37): accept when v_sup > (1 + margin) v_p. A support that is just
    /// the point's tetrahedron, moved nearly affinely, has v_sup = v_p to round-off, and a
    /// strict `>` then decides by round-off — which differs between rank counts once the
    /// positions come from distributed solves. 0 (the plain (6.37)) at set-up, where every
    /// rank computes the same supports; [`MOVED_CLOUD_VOLUME_MARGIN`] on moved clouds.
    #[serde(default)]
    pub volume_margin: f64,
}

/// The margin of (6.37) on moved clouds: ties of v_sup and v_p within 1e-9 count as failures.
pub const MOVED_CLOUD_VOLUME_MARGIN: f64 = 1e-9;

impl Default for SearchParams {
    fn default() -> Self {
        SearchParams {
            alpha_ext: 2.0,
            c_enla: 1.1,
            max_enlargements: 200,
            min_depth: 1e-6,
            volume_margin: 0.0,
        }
    }
}

impl SearchParams {
    /// Rejects values that would loop forever or are non-physical.
    pub fn validate(&self) -> Result<(), DiscretizationError> {
        let bad = |name, reason: String| Err(DiscretizationError::InvalidInput { name, reason });
        if !(self.alpha_ext.is_finite() && self.alpha_ext >= 1.0) {
            return bad("search.alpha_ext", format!("must be ≥ 1, got {}", self.alpha_ext));
        }
        if !(self.c_enla.is_finite() && self.c_enla > 1.0) {
            return bad("search.c_enla", format!("must be > 1, got {}", self.c_enla));
        }
        if !(self.min_depth.is_finite() && self.min_depth >= 0.0) {
            return bad("search.min_depth", format!("must be ≥ 0, got {}", self.min_depth));
        }
        if !(self.volume_margin >= 0.0 && self.volume_margin < 1e-3) {
            return bad("search.volume_margin", format!("must be in [0, 1e-3), got {}", self.volume_margin));
        }
        Ok(())
    }
}

/// Reusable buffers of [`search_support`].
#[derive(Debug, Default, Clone)]
pub struct SearchScratch {
    pub(crate) y: Vec<[f64; 3]>,
    pub(crate) hull: HullScratch,
    pub(crate) keyed: Vec<(u64, u32)>,
}

/// Result of a successful search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchOutcome {
    /// The `α_ext` finally used.
    pub alpha_ext: f64,
    /// Number of enlargements `α_ext ← c_enla α_ext` taken.
    pub enlargements: u32,
    /// Support volume `v_sup` (convex hull of the support nodes).
    pub hull_volume: f64,
    /// Depth of the point inside the hull, in units of `r_p`.
    pub depth: f64,
}

/// `r_p` of (6.36): distance from `x_p` to the nearest node of the previous support; nodes
/// that coincide with the point are skipped (a zero radius would never grow). `None` if
/// every node coincides or the support is empty.
pub fn nearest_node_distance(x_p: &[f64; 3], previous: &[u32], nodes: &[[f64; 3]]) -> Option<f64> {
    let mut best = f64::INFINITY;
    for &i in previous {
        let x = &nodes[i as usize];
        let d = ((x[0] - x_p[0]).powi(2) + (x[1] - x_p[1]).powi(2) + (x[2] - x_p[2]).powi(2)).sqrt();
        if d > 0.0 && d < best {
            best = d;
        }
    }
    best.is_finite().then_some(best)
}

/// Support search of fig. 6.5 for one point: all nodes within `α_ext · r_p` (6.36),
/// accepted when there are ≥ 4 of them, the point lies strictly inside their convex hull
/// (at depth ≥ `min_depth · r_p`; equivalent to an enclosing tetrahedron of support nodes,
/// see [`super::hull`]) and the hull volume exceeds the point volume `v_sup > v_p` (6.37);
/// otherwise `α_ext ← c_enla · α_ext` and retry. Starts at `alpha_start` and, when `min_count`
/// is given, also enlarges until more than `min_count` nodes are found (used to grow a support
/// after an LME failure). `out` receives the local node indices sorted by global id.
#[allow(clippy::too_many_arguments)]
pub fn search_support(
    x_p: &[f64; 3],
    v_p: f64,
    r_p: f64,
    alpha_start: f64,
    min_count: usize,
    nodes: &[[f64; 3]],
    node_gid: &[u64],
    cells: &CellList,
    params: &SearchParams,
    s: &mut SearchScratch,
    out: &mut Vec<u32>,
) -> Result<SearchOutcome, String> {
    let mut alpha = alpha_start;
    let mut enlargements = 0u32;
    let mut last_reason: String;
    loop {
        out.clear();
        cells.within(nodes, x_p, alpha * r_p, out);
        let n = out.len();
        if n >= 4 && n > min_count {
            s.y.clear();
            let inv = 1.0 / r_p;
            s.y.extend(out.iter().map(|&i| {
                let x = &nodes[i as usize];
                [(x[0] - x_p[0]) * inv, (x[1] - x_p[1]) * inv, (x[2] - x_p[2]) * inv]
            }));
            match hull_volume_and_depth(&s.y, 1e-12 * alpha, &mut s.hull) {
                Some(h) => {
                    let v_sup = h.volume * r_p * r_p * r_p;
                    if h.depth >= params.min_depth && v_sup > v_p * (1.0 + params.volume_margin) {
                        s.keyed.clear();
                        s.keyed.extend(out.iter().map(|&i| (node_gid[i as usize], i)));
                        s.keyed.sort_unstable();
                        out.clear();
                        out.extend(s.keyed.iter().map(|&(_, i)| i));
                        return Ok(SearchOutcome {
                            alpha_ext: alpha,
                            enlargements,
                            hull_volume: v_sup,
                            depth: h.depth,
                        });
                    }
                    last_reason =
                        format!("{n} nodes, depth {:.3e} r_p, v_sup/v_p = {:.3e}", h.depth, v_sup / v_p);
                }
                None => last_reason = format!("{n} nodes, all coplanar"),
            }
        } else {
            last_reason = format!("{n} nodes within {alpha:.4} r_p");
        }
        if n == nodes.len() {
            return Err(format!("not admissible even with all {n} nodes ({last_reason})"));
        }
        if enlargements >= params.max_enlargements {
            return Err(format!("{enlargements} enlargements reached α_ext = {alpha:.4e} ({last_reason})"));
        }
        alpha *= params.c_enla;
        enlargements += 1;
    }
}
