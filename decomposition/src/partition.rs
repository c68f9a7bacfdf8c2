//! Weighted recursive coordinate bisection (RCB) and the cut tree that maps any position to
//! its owner rank.
//!
//! # Why RCB
//!
//! * **Axis-aligned parts with a cut tree.** Every part is a box (half-open, ties on a cut
//!   plane broken by global id), so any position — a ray, a node, a moved point — maps to its
//!   owner by descending `log2(P)` cuts, and "which parts lie within `w` of `x`" is a pruned
//!   tree walk. Geometric ghost layers and ray hand-off need exactly these two queries.
//! * **Hilbert curves** give comparable balance but parts with fractal boundaries: the owner of
//!   an arbitrary position needs the curve key plus a search over splitters, and the distance
//!   from a point to a part has no cheap closed form. coupe 0.1's Hilbert curve is 2D only.
//! * **PETSc's partitioners** (`MatPartitioning`, ParMETIS/PT-Scotch) partition a graph, not
//!   space; they neither give a point-location structure nor guarantee reproducibility across
//!   runs, and would make the decomposition depend on the solver's matrix.
//! * **Written here rather than with coupe**: coupe's RCB parallelizes with rayon and splits on
//!   floating-point values only; determinism needs every tie broken by global id, which is a
//!   dozen lines in a hand-written bisection.
//!
//! # Determinism
//!
//! [`Partition::compute`] gathers `(gid, position, weight)` of every point onto every rank,
//! sorts by global id and runs the same serial bisection everywhere; the result is a pure
//! function of the global point set and the part count — independent of which rank held which
//! point, of memory layout and of the previous partition. Weighted prefix sums run in a fixed
//! order (sorted by coordinate, then gid), so the cuts are bit-identical on every rank.
//! The cost is `40 bytes x points` on every rank and `O(N log N log P)` work per
//! repartition — fine up to a few million points; beyond that a parallel bisection with
//! exact integer weight reductions would be the upgrade path.

use mpi::traits::Communicator;
use serde::{Deserialize, Serialize};

use crate::comm::{agree, gather_all};
use crate::error::{check_len, check_positions, DecompError, Result};

/// One weighted entity offered to the partitioner.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Weighted {
    /// Stable global id (ties between equal coordinates are broken by it).
    pub gid: u64,
    /// Position.
    pub position: [f64; 3],
    /// Deterministic cost of the entity (from a cost model, never from timings).
    pub weight: f64,
}

/// How an entity is placed when it lies exactly on a cut plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Placement {
    /// Compare `(coordinate, gid)` lexicographically with the cut: the rule the partition was
    /// built with, so every partitioned point lands in the part it was assigned to. Use for
    /// material points.
    ByGid,
    /// Compare the coordinate only; on the plane the entity goes to the upper side. Use for
    /// nodes and rays, whose ids are not the points' ids.
    ByPosition,
}

/// An axis-aligned box; bounds may be infinite (outer parts are unbounded).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// Lower corner.
    pub lo: [f64; 3],
    /// Upper corner.
    pub hi: [f64; 3],
}

impl Aabb {
    /// The whole space.
    pub fn everything() -> Self {
        Self { lo: [f64::NEG_INFINITY; 3], hi: [f64::INFINITY; 3] }
    }

    /// Euclidean distance from `x` to the closed box (0 inside).
    pub fn distance(&self, x: &[f64; 3]) -> f64 {
        let mut d2 = 0.0;
        for ((&xa, &lo), &hi) in x.iter().zip(&self.lo).zip(&self.hi) {
            let d = if xa < lo {
                lo - xa
            } else if xa > hi {
                xa - hi
            } else {
                0.0
            };
            d2 += d * d;
        }
        d2.sqrt()
    }
}

/// One node of the cut tree.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
enum TreeNode {
    Leaf {
        part: usize,
    },
    Cut {
        axis: usize,
        /// Entities with `(x[axis], gid) < (value, tie_gid)` go left.
        value: f64,
        tie_gid: u64,
        left: usize,
        right: usize,
    },
}

/// A partition of space into `n_parts` axis-aligned parts (one per rank), as a tree of cuts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Partition {
    n_parts: usize,
    nodes: Vec<TreeNode>,
    boxes: Vec<Aabb>,
}

impl Partition {
    /// The trivial partition: one part owning all of space.
    pub fn single() -> Self {
        Self { n_parts: 1, nodes: vec![TreeNode::Leaf { part: 0 }], boxes: vec![Aabb::everything()] }
    }

    /// Collective: gathers every rank's `items` and bisects them into `comm.size()` parts.
    /// Identical on every rank (see the module documentation).
    pub fn compute<C: Communicator>(comm: &C, items: &[Weighted]) -> Result<Self> {
        agree(comm, validate(items))?;
        let gids: Vec<u64> = items.iter().map(|w| w.gid).collect();
        let coords: Vec<f64> = items.iter().flat_map(|w| w.position).collect();
        let weights: Vec<f64> = items.iter().map(|w| w.weight).collect();
        let gids = gather_all(comm, &gids)?;
        let coords = gather_all(comm, &coords)?;
        let weights = gather_all(comm, &weights)?;
        let all: Vec<Weighted> = gids
            .iter()
            .enumerate()
            .map(|(i, &gid)| Weighted {
                gid,
                position: [coords[3 * i], coords[3 * i + 1], coords[3 * i + 2]],
                weight: weights[i],
            })
            .collect();
        // Every rank sees the same data, so the outcome (also an error) is the same everywhere.
        Self::rcb(&all, comm.size() as usize)
    }

    /// Serial weighted RCB of `items` (any order; ids must be unique) into `n_parts` parts.
    ///
    /// At each level the set is split across the longest extent of its bounding box (ties:
    /// lowest axis) so that the left side's weight is closest to `k_left / k` of the total
    /// (`k_left = k / 2`; ties: fewer items left); entities are ordered by `(coordinate, gid)`.
    /// A cut between two distinct coordinates sits at their midpoint, so nodes between points
    /// fall on the nearer side. Parts may be empty (more parts than items).
    pub fn rcb(items: &[Weighted], n_parts: usize) -> Result<Self> {
        Self::rcb_avoiding(items, n_parts, None)
    }

    /// [`Self::rcb`] that never cuts across axis `avoid` while another axis has a nonzero
    /// extent. A ray-traced laser along that axis then crosses every part instead of landing
    /// on the top one: cutting across the beam hands all ray work to one rank.
    pub fn rcb_avoiding(items: &[Weighted], n_parts: usize, avoid: Option<usize>) -> Result<Self> {
        if let Some(a) = avoid {
            if a > 2 {
                return Err(DecompError::BadParameter {
                    what: "avoided axis",
                    value: a as f64,
                    why: "must be 0, 1 or 2",
                });
            }
        }
        if n_parts == 0 {
            return Err(DecompError::BadParameter { what: "n_parts", value: 0.0, why: "must be >= 1" });
        }
        validate(items)?;
        let mut sorted: Vec<Weighted> = items.to_vec();
        sorted.sort_by_key(|w| w.gid);
        if let Some(w) = sorted.windows(2).find(|w| w[0].gid == w[1].gid) {
            return Err(DecompError::DuplicateId { what: "partitioned points", gid: w[0].gid });
        }
        let mut p = Self { n_parts, nodes: Vec::new(), boxes: vec![Aabb::everything(); n_parts] };
        let idx: Vec<usize> = (0..sorted.len()).collect();
        p.bisect(&sorted, idx, 0, n_parts, Aabb::everything(), avoid);
        Ok(p)
    }

    fn bisect(
        &mut self,
        items: &[Weighted],
        mut idx: Vec<usize>,
        first: usize,
        k: usize,
        region: Aabb,
        avoid: Option<usize>,
    ) -> usize {
        let me = self.nodes.len();
        if k == 1 {
            self.nodes.push(TreeNode::Leaf { part: first });
            self.boxes[first] = region;
            return me;
        }
        self.nodes.push(TreeNode::Leaf { part: first }); // placeholder, replaced below
        let axis = longest_axis(items, &idx, avoid);
        idx.sort_by(|&a, &b| {
            items[a].position[axis].total_cmp(&items[b].position[axis]).then(items[a].gid.cmp(&items[b].gid))
        });
        let k_left = k / 2;
        let m = split_index(items, &idx, k_left, k);
        let (value, tie_gid) = cut_key(items, &idx, m, axis);
        let mut lbox = region;
        let mut rbox = region;
        // Intersect with the region: a cut at +inf (everything left) must not widen the left
        // box, and leaves the right one empty.
        lbox.hi[axis] = region.hi[axis].min(value);
        rbox.lo[axis] = region.lo[axis].max(value);
        let right_idx = idx.split_off(m);
        let left = self.bisect(items, idx, first, k_left, lbox, avoid);
        let right = self.bisect(items, right_idx, first + k_left, k - k_left, rbox, avoid);
        self.nodes[me] = TreeNode::Cut { axis, value, tie_gid, left, right };
        me
    }

    /// Number of parts (ranks).
    pub fn n_parts(&self) -> usize {
        self.n_parts
    }

    /// Bounding box of part `part` (closed; infinite on the outside of the domain).
    pub fn part_box(&self, part: usize) -> Option<&Aabb> {
        self.boxes.get(part)
    }

    /// Owner part of an entity at `position` with id `gid`, under the given placement rule.
    pub fn owner(&self, position: &[f64; 3], gid: u64, placement: Placement) -> usize {
        let tie = match placement {
            Placement::ByGid => gid,
            Placement::ByPosition => u64::MAX,
        };
        let mut at = 0usize;
        loop {
            match self.nodes[at] {
                TreeNode::Leaf { part } => return part,
                TreeNode::Cut { axis, value, tie_gid, left, right } => {
                    let x = position[axis];
                    at = if x < value || (x == value && tie < tie_gid) { left } else { right };
                }
            }
        }
    }

    /// Owner part of a position (nodes, rays): [`Placement::ByPosition`].
    pub fn owner_of_position(&self, position: &[f64; 3]) -> usize {
        self.owner(position, u64::MAX, Placement::ByPosition)
    }

    /// Parts whose closed box lies within distance `w` of `position`, ascending.
    pub fn parts_within(&self, position: &[f64; 3], w: f64) -> Vec<usize> {
        let mut out = Vec::new();
        let mut stack = vec![0usize];
        while let Some(at) = stack.pop() {
            match self.nodes[at] {
                TreeNode::Leaf { part } => {
                    if self.boxes[part].distance(position) <= w {
                        out.push(part);
                    }
                }
                TreeNode::Cut { axis, value, left, right, .. } => {
                    if position[axis] + w >= value {
                        stack.push(right);
                    }
                    if position[axis] - w <= value {
                        stack.push(left);
                    }
                }
            }
        }
        out.sort_unstable();
        out
    }

    /// A stable 64-bit fingerprint of the partition (FNV-1a over its serialized form), for
    /// checking that every rank holds the same partition.
    pub fn fingerprint(&self) -> u64 {
        let bytes = bincode::serialize(self).unwrap_or_default();
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
        h
    }
}

fn validate(items: &[Weighted]) -> Result<()> {
    let gids: Vec<u64> = items.iter().map(|w| w.gid).collect();
    let pos: Vec<[f64; 3]> = items.iter().map(|w| w.position).collect();
    check_len("positions", gids.len(), pos.len())?;
    check_positions(&gids, &pos)?;
    for w in items {
        if !(w.weight.is_finite() && w.weight >= 0.0) {
            return Err(DecompError::BadWeight { gid: w.gid, weight: w.weight });
        }
    }
    Ok(())
}

/// The axis of the longest extent of `idx`'s bounding box (ties: lowest axis), other than
/// `avoid` unless every other extent is zero.
fn longest_axis(items: &[Weighted], idx: &[usize], avoid: Option<usize>) -> usize {
    if idx.is_empty() {
        return 0;
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &i in idx {
        for a in 0..3 {
            lo[a] = lo[a].min(items[i].position[a]);
            hi[a] = hi[a].max(items[i].position[a]);
        }
    }
    let ext = |a: usize| hi[a] - lo[a];
    let mut best = 0;
    for a in 1..3 {
        if ext(a) > ext(best) {
            best = a;
        }
    }
    if let Some(av) = avoid.filter(|&av| av == best) {
        let others: Vec<usize> = (0..3).filter(|&a| a != av).collect();
        let alt = if ext(others[1]) > ext(others[0]) { others[1] } else { others[0] };
        if ext(alt) > 0.0 {
            return alt;
        }
    }
    best
}

/// Number of (sorted) items that go left so the left weight is closest to `k_left / k`.
fn split_index(items: &[Weighted], idx: &[usize], k_left: usize, k: usize) -> usize {
    let total: f64 = idx.iter().map(|&i| items[i].weight).sum();
    let unit = total <= 0.0;
    let w = |i: usize| if unit { 1.0 } else { items[i].weight };
    let total = if unit { idx.len() as f64 } else { total };
    let target = total * k_left as f64 / k as f64;
    let mut best = 0usize;
    let mut best_err = target.abs();
    let mut prefix = 0.0;
    for (m, &i) in idx.iter().enumerate() {
        prefix += w(i);
        let err = (prefix - target).abs();
        if err < best_err {
            best = m + 1;
            best_err = err;
        }
    }
    best
}

/// The cut key separating `idx[..m]` (left) from `idx[m..]` (right).
fn cut_key(items: &[Weighted], idx: &[usize], m: usize, axis: usize) -> (f64, u64) {
    if m >= idx.len() {
        return (f64::INFINITY, 0);
    }
    let b = items[idx[m]].position[axis];
    if m == 0 {
        return (b, items[idx[m]].gid);
    }
    let a = items[idx[m - 1]].position[axis];
    if a < b {
        let mid = a + 0.5 * (b - a);
        let mid = if mid > a && mid <= b { mid } else { b };
        (mid, 0)
    } else {
        (b, items[idx[m]].gid)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize) -> Vec<Weighted> {
        let mut v = Vec::new();
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let gid = (i + n * (j + n * k)) as u64;
                    v.push(Weighted {
                        gid,
                        position: [i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5],
                        weight: 1.0,
                    });
                }
            }
        }
        v
    }

    #[test]
    fn rcb_splits_a_line_at_the_weighted_median() {
        let items: Vec<Weighted> =
            (0..10).map(|i| Weighted { gid: i, position: [i as f64, 0.0, 0.0], weight: 1.0 }).collect();
        let p = Partition::rcb(&items, 2).unwrap();
        for it in &items {
            let expect = usize::from(it.gid >= 5);
            assert_eq!(p.owner(&it.position, it.gid, Placement::ByGid), expect);
        }
        // midpoint cut between 4 and 5
        assert_eq!(p.part_box(0).unwrap().hi[0], 4.5);
        assert_eq!(p.owner_of_position(&[4.49, 7.0, -3.0]), 0);
        assert_eq!(p.owner_of_position(&[4.5, 0.0, 0.0]), 1);
        // heavy last item pulls the cut
        let mut heavy = items.clone();
        heavy[9].weight = 9.0;
        let p = Partition::rcb(&heavy, 2).unwrap();
        assert_eq!(p.owner(&heavy[8].position, 8, Placement::ByGid), 0);
        assert_eq!(p.owner(&heavy[9].position, 9, Placement::ByGid), 1);
    }

    #[test]
    fn rcb_balances_a_grid_and_is_order_independent() {
        let items = grid(6);
        for parts in 1..=7 {
            let p = Partition::rcb(&items, parts).unwrap();
            let mut counts = vec![0usize; parts];
            for it in &items {
                counts[p.owner(&it.position, it.gid, Placement::ByGid)] += 1;
            }
            let (mn, mx) = (*counts.iter().min().unwrap(), *counts.iter().max().unwrap());
            assert!(mx - mn <= 1, "{parts} parts: {counts:?}");
            let mut rev = items.clone();
            rev.reverse();
            assert_eq!(Partition::rcb(&rev, parts).unwrap(), p);
            // every point's box contains it
            for it in &items {
                let o = p.owner(&it.position, it.gid, Placement::ByGid);
                assert_eq!(p.part_box(o).unwrap().distance(&it.position), 0.0);
            }
        }
    }

    #[test]
    fn an_avoided_axis_is_never_cut_while_another_has_extent() {
        // A box tallest in z: plain RCB cuts z first; avoiding z cuts only x and y, so every
        // part spans the whole height (a beam along z crosses all of them).
        let mut items = grid(6);
        for it in &mut items {
            it.position[2] *= 3.0;
        }
        let plain = Partition::rcb(&items, 4).unwrap();
        assert!(plain.nodes.iter().any(|n| matches!(n, TreeNode::Cut { axis: 2, .. })));
        let p = Partition::rcb_avoiding(&items, 4, Some(2)).unwrap();
        assert!(p.nodes.iter().all(|n| !matches!(n, TreeNode::Cut { axis: 2, .. })), "{:?}", p.nodes);
        let mut counts = [0usize; 4];
        for it in &items {
            counts[p.owner(&it.position, it.gid, Placement::ByGid)] += 1;
        }
        assert!(counts.iter().all(|&c| c == 54), "{counts:?}");
        // Points on a vertical line: z is the only axis with extent, so it is cut after all.
        let line: Vec<Weighted> =
            (0..8).map(|i| Weighted { gid: i, position: [0.0, 0.0, i as f64], weight: 1.0 }).collect();
        let p = Partition::rcb_avoiding(&line, 2, Some(2)).unwrap();
        assert_ne!(
            p.owner(&line[0].position, 0, Placement::ByGid),
            p.owner(&line[7].position, 7, Placement::ByGid)
        );
        assert!(Partition::rcb_avoiding(&line, 2, Some(3)).is_err());
    }

    #[test]
    fn ties_on_a_plane_are_broken_by_gid() {
        // 4 points with equal x: the split must separate them by gid.
        let items: Vec<Weighted> = [7u64, 3, 5, 1]
            .iter()
            .map(|&g| Weighted { gid: g, position: [1.0, 0.0, 0.0], weight: 1.0 })
            .collect();
        let p = Partition::rcb(&items, 2).unwrap();
        let own = |g: u64| p.owner(&[1.0, 0.0, 0.0], g, Placement::ByGid);
        assert_eq!((own(1), own(3), own(5), own(7)), (0, 0, 1, 1));
    }

    #[test]
    fn more_parts_than_points_leaves_parts_empty() {
        let items = vec![
            Weighted { gid: 0, position: [0.0; 3], weight: 1.0 },
            Weighted { gid: 1, position: [1.0, 0.0, 0.0], weight: 1.0 },
        ];
        let p = Partition::rcb(&items, 5).unwrap();
        let a = p.owner(&items[0].position, 0, Placement::ByGid);
        let b = p.owner(&items[1].position, 1, Placement::ByGid);
        assert_ne!(a, b);
        assert!(a < 5 && b < 5);
        assert_eq!(Partition::rcb(&[], 3).unwrap().owner_of_position(&[1.0, 2.0, 3.0]), 0);
    }

    #[test]
    fn parts_within_matches_brute_force() {
        for (n, parts) in [(5, 6), (1, 4), (2, 7)] {
            let items = grid(n);
            let p = Partition::rcb(&items, parts).unwrap();
            for it in &grid(n + 2) {
                let x = [it.position[0] - 1.3, it.position[1] - 0.9, it.position[2] - 1.0];
                for w in [0.0, 0.3, 1.0, 2.5] {
                    let brute: Vec<usize> =
                        (0..parts).filter(|&q| p.part_box(q).unwrap().distance(&x) <= w).collect();
                    assert_eq!(p.parts_within(&x, w), brute, "{n} {parts} {x:?} {w}");
                }
                // the owner's box contains the position
                let o = p.owner_of_position(&x);
                assert_eq!(p.part_box(o).unwrap().distance(&x), 0.0);
            }
        }
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        let bad = [Weighted { gid: 4, position: [f64::NAN, 0.0, 0.0], weight: 1.0 }];
        assert!(matches!(Partition::rcb(&bad, 2), Err(DecompError::NonFinitePosition { gid: 4, .. })));
        let bad = [Weighted { gid: 4, position: [0.0; 3], weight: -1.0 }];
        assert!(matches!(Partition::rcb(&bad, 2), Err(DecompError::BadWeight { gid: 4, .. })));
        let dup = [Weighted { gid: 4, position: [0.0; 3], weight: 1.0 }; 2];
        assert!(matches!(Partition::rcb(&dup, 2), Err(DecompError::DuplicateId { gid: 4, .. })));
        assert!(Partition::rcb(&[], 0).is_err());
    }
}
