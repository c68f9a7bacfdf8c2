//! The distributed layout of a thermal problem over MPI ranks (DESIGN, "Parallel model").
//!
//! Every rank builds the same global [`Problem`] (meshing, supports and LME are
//! deterministic), partitions it identically, and keeps a local problem of
//!
//! - **nodes**: the ones it owns (its RCB part), then ghost nodes — every other node in the
//!   support of a local point — each part sorted by global id;
//! - **points**: the ones it owns, then ghost points — every point, owned elsewhere, whose
//!   support holds an owned node — each part sorted by global id.
//!
//! So the influence domain of every owned node is complete on its rank, and the nodal sums of
//! [`Influence::gather`] (ascending point gid) are bitwise those of one rank. A step computes
//! rates on local points, updates owned nodes, and forwards the new owned values to the ghost
//! copies ([`Decomposition::forward`]); global totals are MPI all-reduces.
//!
//! Partition: weighted recursive coordinate bisection of the material points (the
//! `meltpoint-decomposition` crate), weight = 1 + support size, a deterministic cost model of
//! the per-point work (point fields, rate entries and tangent blocks all scale with it). Nodes
//! go to the part that holds their position. RCB rather than a graph partitioner: the supports
//! are geometric balls, so axis-aligned parts have near-minimal halos, the cut tree places
//! rays and moved points in O(log P) without communication, and the result depends only on
//! positions, ids and weights — the same on every machine.
//!
//! Rays are traced by the rank whose part holds them at the start of a step, over a local
//! subset of the ray targets (see [`crate::solver::sources::Sources::localize_rays`]); the
//! outcomes are all-gathered ([`Decomposition::all_gather_bytes`]) and applied in ray order.
//!
//! What is not distributed yet: the setup (each rank meshes and computes the shape functions
//! of the whole cloud, then drops to its local part) and the volumetric laser sources
//! (evaluated for all points on every rank and sliced): both cost O(global points) per rank.

use meltpoint_decomposition::{
    plan_for_layout, preallocation, DecompError, DofNumbering, HaloPlan, Layout, Partition, Placement,
    Preallocation, Weighted,
};
use mpi::collective::SystemOperation;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;

use crate::discretization::{Cloud, ShapeFunctions, Supports};
use crate::physics::boundary::ThermalBoundary;
use crate::physics::thermal::Influence;
use crate::setup::Problem;

/// The distributed layout of one rank, and its communicator (none on a serial run).
pub struct Decomposition {
    comm: Option<SimpleCommunicator>,
    /// This rank.
    pub rank: usize,
    /// Ranks.
    pub size: usize,
    /// The RCB cut tree.
    pub partition: Partition,
    /// Local nodes (owned, then ghosts).
    pub nodes: Layout,
    /// Local points (owned, then ghosts).
    pub points: Layout,
    /// Owner → ghost exchange of nodal values.
    pub node_plan: HaloPlan,
    /// Global PETSc rows of the local nodes, contiguous per rank.
    pub dofs: DofNumbering,
    /// Exact MPIAIJ preallocation of the owned rows of the thermal tangent.
    pub prealloc: Preallocation,
    /// Index in the global cloud of every local node.
    pub node_global: Vec<usize>,
    /// Index in the global cloud of every local point.
    pub point_global: Vec<usize>,
    halo_time: std::cell::Cell<std::time::Duration>,
    traffic: std::cell::Cell<Traffic>,
}

/// What this rank sent since set-up: halo messages and bytes (owner → ghost copies, and the
/// ghost → owner sums of a reverse-add, which send as much again), and all-reduces.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Traffic {
    /// Point-to-point halo messages sent (one per neighbour and exchange).
    pub halo_messages: u64,
    /// Bytes of those messages.
    pub halo_bytes: u64,
    /// All-reduces of scalars (sums, maxima, minima, counts).
    pub reductions: u64,
}

/// Scalars of one step reduced over the ranks together (issue #18 item 6): every sum in one
/// `MPI_Allreduce` of a small array, every maximum and minimum in one more (a minimum as the
/// negated maximum of the negated values, −max(−a, −b) = min(a, b) exactly and with the same
/// choice between equal values; a maximum carries a NaN flag in the same array, so a NaN on
/// any rank gives NaN on every rank as [`Decomposition::max`] does). Add values, call
/// [`Decomposition::reduce_packed`], read them back by the handles the adders returned.
#[derive(Debug, Clone, Default)]
pub struct Packed {
    sums: Vec<f64>,
    maxima: Vec<f64>,
    reduced: bool,
}

/// Handle of a packed sum.
#[derive(Debug, Clone, Copy)]
pub struct SumSlot(usize);
/// Handle of a packed maximum (value, then its NaN flag).
#[derive(Debug, Clone, Copy)]
pub struct MaxSlot(usize);
/// Handle of a packed minimum (stored negated).
#[derive(Debug, Clone, Copy)]
pub struct MinSlot(usize);

impl Packed {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `x` to the sums.
    pub fn sum(&mut self, x: f64) -> SumSlot {
        self.sums.push(x);
        SumSlot(self.sums.len() - 1)
    }

    /// Adds `x` to the maxima (NaN-propagating).
    pub fn max(&mut self, x: f64) -> MaxSlot {
        self.maxima.push(x);
        self.maxima.push(if x.is_nan() { 1.0 } else { 0.0 });
        MaxSlot(self.maxima.len() - 2)
    }

    /// Adds `x` to the minima.
    pub fn min(&mut self, x: f64) -> MinSlot {
        self.maxima.push(-x);
        MinSlot(self.maxima.len() - 1)
    }

    /// Adds a flag that is true on every rank when it is true on some rank.
    pub fn any(&mut self, b: bool) -> MaxSlot {
        self.max(if b { 1.0 } else { 0.0 })
    }

    /// Whether nothing was added.
    pub fn is_empty(&self) -> bool {
        self.sums.is_empty() && self.maxima.is_empty()
    }

    /// A reduced sum.
    pub fn get_sum(&self, s: SumSlot) -> f64 {
        debug_assert!(self.reduced);
        self.sums[s.0]
    }

    /// A reduced maximum (NaN when it was NaN on some rank).
    pub fn get_max(&self, s: MaxSlot) -> f64 {
        debug_assert!(self.reduced);
        if self.maxima[s.0 + 1] > 0.0 {
            f64::NAN
        } else {
            self.maxima[s.0]
        }
    }

    /// A reduced minimum.
    pub fn get_min(&self, s: MinSlot) -> f64 {
        debug_assert!(self.reduced);
        -self.maxima[s.0]
    }

    /// A reduced flag.
    pub fn get_any(&self, s: MaxSlot) -> bool {
        self.get_max(s) > 0.0
    }
}

impl Decomposition {
    /// Reduces `p` over the ranks: one all-reduce for its sums and one for its maxima and
    /// minima (none for a kind with no values). Collective; every rank must add the same
    /// values in the same order.
    pub fn reduce_packed(&self, p: &mut Packed) {
        if let Some(c) = self.comm.as_ref().filter(|_| self.size > 1) {
            if !p.sums.is_empty() {
                let mut g = vec![0.0; p.sums.len()];
                c.all_reduce_into(&p.sums[..], &mut g[..], SystemOperation::sum());
                p.sums = g;
                self.count_reduction();
            }
            if !p.maxima.is_empty() {
                let mut g = vec![0.0; p.maxima.len()];
                c.all_reduce_into(&p.maxima[..], &mut g[..], SystemOperation::max());
                p.maxima = g;
                self.count_reduction();
            }
        }
        p.reduced = true;
    }

    /// The one-rank layout of `problem` with no communicator: no MPI calls at all.
    pub fn serial(problem: &Problem) -> Self {
        let (nn, np) = (problem.cloud.n_nodes(), problem.cloud.n_points());
        let nodes = Layout { global_ids: problem.cloud.node_gid.clone(), n_owned: nn, ghost_owners: vec![] };
        let points =
            Layout { global_ids: problem.cloud.point_gid.clone(), n_owned: np, ghost_owners: vec![] };
        let prealloc = serial_prealloc(&problem.shape, nn);
        Self {
            comm: None,
            rank: 0,
            size: 1,
            partition: Partition::single(),
            dofs: DofNumbering::serial(nn),
            nodes,
            points,
            node_plan: HaloPlan::empty(nn),
            prealloc,
            node_global: (0..nn).collect(),
            point_global: (0..np).collect(),
            halo_time: Default::default(),
            traffic: Default::default(),
        }
    }

    /// Owned nodes (the first `n_owned_nodes` local nodes).
    pub fn n_owned_nodes(&self) -> usize {
        self.nodes.n_owned
    }

    /// Owned points.
    pub fn n_owned_points(&self) -> usize {
        self.points.n_owned
    }

    /// The communicator of the linear solves (this rank's self communicator when serial).
    pub fn comm(&self) -> SimpleCommunicator {
        match &self.comm {
            Some(c) => c.duplicate(),
            None => SimpleCommunicator::self_comm(),
        }
    }

    /// Whether this layout spans more than one rank.
    pub fn is_distributed(&self) -> bool {
        self.comm.is_some() && self.size > 1
    }

    /// What this rank has sent so far ([`Traffic`]).
    pub fn traffic(&self) -> Traffic {
        self.traffic.get()
    }

    /// Counts one exchange of `width` f64 per node over the node plan, `passes` times.
    fn count_halo(&self, width: usize, passes: u64) {
        let (send, _) = self.node_plan.volume();
        let mut t = self.traffic.get();
        t.halo_messages += passes * self.node_plan.neighbours().len() as u64;
        t.halo_bytes += passes * (send * width * std::mem::size_of::<f64>()) as u64;
        self.traffic.set(t);
    }

    fn count_reduction(&self) {
        let mut t = self.traffic.get();
        t.reductions += 1;
        self.traffic.set(t);
    }

    /// Owner → ghost copy of a nodal field of width 1 (timed: see [`Self::take_halo_time`]).
    pub fn forward(&self, data: &mut [f64]) -> Result<(), DecompError> {
        match &self.comm {
            Some(c) if self.size > 1 => {
                let t = std::time::Instant::now();
                let r = meltpoint_decomposition::forward(c, &self.node_plan, data, 1);
                self.halo_time.set(self.halo_time.get() + t.elapsed());
                self.count_halo(1, 1);
                r
            }
            _ => Ok(()),
        }
    }

    /// Owner → ghost copy of a nodal field of `width` values per node (timed like
    /// [`Self::forward`]).
    pub fn forward_width(&self, data: &mut [f64], width: usize) -> Result<(), DecompError> {
        match &self.comm {
            Some(c) if self.size > 1 => {
                let t = std::time::Instant::now();
                let r = meltpoint_decomposition::forward(c, &self.node_plan, data, width);
                self.halo_time.set(self.halo_time.get() + t.elapsed());
                self.count_halo(width, 1);
                r
            }
            _ => Ok(()),
        }
    }

    /// Ghost → owner sum of a nodal field of `width` values per node (each rank scattered its
    /// owned points' contributions into its local nodes), then owner → ghost copy of the sums
    /// (timed like [`Self::forward`]). Deterministic (see `meltpoint_decomposition::reverse_add`);
    /// across rank counts equal to round-off.
    pub fn reverse_add_width(&self, data: &mut [f64], width: usize) -> Result<(), DecompError> {
        match &self.comm {
            Some(c) if self.size > 1 => {
                let t = std::time::Instant::now();
                let r = meltpoint_decomposition::reverse_add(
                    c,
                    &self.node_plan,
                    data,
                    width,
                    meltpoint_decomposition::GhostsAfter::Refresh,
                );
                self.halo_time.set(self.halo_time.get() + t.elapsed());
                self.count_halo(width, 2);
                r
            }
            _ => Ok(()),
        }
    }

    /// Every rank's `mine`, concatenated in rank order, on every rank.
    pub fn all_gather_f64(&self, mine: &[f64]) -> Vec<f64> {
        let bytes: Vec<u8> = mine.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.gather_words(bytes).into_iter().map(f64::from_le_bytes).collect()
    }

    /// [`Self::all_gather_f64`] for integers.
    pub fn all_gather_u64(&self, mine: &[u64]) -> Vec<u64> {
        let bytes: Vec<u8> = mine.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.gather_words(bytes).into_iter().map(u64::from_le_bytes).collect()
    }

    fn gather_words(&self, bytes: Vec<u8>) -> Vec<[u8; 8]> {
        // all_gather_bytes wants a non-empty blob: a one-byte tag leads every rank's words.
        let mut blob = vec![0u8];
        blob.extend(bytes);
        self.all_gather_bytes(blob)
            .into_iter()
            .flat_map(|b| b[1..].chunks_exact(8).map(|w| w.try_into().unwrap()).collect::<Vec<[u8; 8]>>())
            .collect()
    }

    /// Wall time spent in halo exchanges since the last call.
    pub fn take_halo_time(&self) -> std::time::Duration {
        self.halo_time.take()
    }

    fn reduce(&self, x: f64, op: SystemOperation) -> f64 {
        match &self.comm {
            Some(c) if self.size > 1 => {
                let mut g = 0.0;
                c.all_reduce_into(&x, &mut g, op);
                self.count_reduction();
                g
            }
            _ => x,
        }
    }

    /// Σ over ranks.
    pub fn sum(&self, x: f64) -> f64 {
        self.reduce(x, SystemOperation::sum())
    }

    /// Max over ranks (NaN-propagating: a NaN anywhere gives NaN everywhere): one all-reduce
    /// of the value and its NaN flag ([`Packed::max`]).
    pub fn max(&self, x: f64) -> f64 {
        let mut p = Packed::new();
        let m = p.max(x);
        self.reduce_packed(&mut p);
        p.get_max(m)
    }

    /// Min over ranks.
    pub fn min(&self, x: f64) -> f64 {
        self.reduce(x, SystemOperation::min())
    }

    /// True on every rank when it is true on some rank.
    pub fn any(&self, b: bool) -> bool {
        self.reduce(if b { 1.0 } else { 0.0 }, SystemOperation::max()) > 0.0
    }

    /// Σ over ranks of a count.
    pub fn sum_u64(&self, x: u64) -> u64 {
        match &self.comm {
            Some(c) if self.size > 1 => {
                let mut g = 0u64;
                c.all_reduce_into(&x, &mut g, SystemOperation::sum());
                self.count_reduction();
                g
            }
            _ => x,
        }
    }

    /// All-gather of one byte blob per rank (in rank order); must not be empty.
    pub fn all_gather_bytes(&self, blob: Vec<u8>) -> Vec<Vec<u8>> {
        let c = match &self.comm {
            Some(c) if self.size > 1 => c,
            _ => return vec![blob],
        };
        let mut counts = vec![0i32; self.size];
        c.all_gather_into(&(blob.len() as i32), &mut counts[..]);
        let displs: Vec<i32> = counts
            .iter()
            .scan(0i32, |acc, &n| {
                let d = *acc;
                *acc += n;
                Some(d)
            })
            .collect();
        let total: i32 = counts.iter().sum();
        let mut all = vec![0u8; total.max(1) as usize];
        {
            let mut part = mpi::datatype::PartitionMut::new(&mut all[..], &counts[..], &displs[..]);
            c.all_gather_varcount_into(&blob[..], &mut part);
        }
        (0..self.size).map(|r| all[displs[r] as usize..(displs[r] + counts[r]) as usize].to_vec()).collect()
    }

    /// One count per rank, gathered on every rank.
    pub fn gather_u64(&self, x: u64) -> Vec<u64> {
        match &self.comm {
            Some(c) if self.size > 1 => {
                let mut all = vec![0u64; self.size];
                c.all_gather_into(&x, &mut all[..]);
                all
            }
            _ => vec![x],
        }
    }

    /// Whether this rank owns a ray (or any entity placed by position) at `x`.
    pub fn owns_position(&self, x: &[f64; 3]) -> bool {
        self.partition.owner(x, 0, Placement::ByPosition) == self.rank
    }

    /// Per-rank counts gathered on every rank: (owned nodes, ghost nodes, owned points, ghost
    /// points) of each rank.
    pub fn rank_counts(&self) -> Vec<[u64; 4]> {
        let mine = [
            self.nodes.n_owned as u64,
            self.nodes.n_ghost() as u64,
            self.points.n_owned as u64,
            self.points.n_ghost() as u64,
        ];
        match &self.comm {
            Some(c) if self.size > 1 => {
                let mut all = vec![0u64; 4 * self.size];
                c.all_gather_into(&mine[..], &mut all[..]);
                all.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect()
            }
            _ => vec![mine],
        }
    }
}

/// The exchanges of the free-surface geometry ([`crate::physics::surface`]) over this layout.
impl crate::physics::surface::SurfaceHalo for Decomposition {
    fn owned_nodes(&self) -> usize {
        self.nodes.n_owned
    }
    fn owned_points(&self) -> usize {
        self.points.n_owned
    }
    fn reverse_add(&self, data: &mut [f64], width: usize) -> crate::physics::surface::Result<()> {
        self.reverse_add_width(data, width)
            .map_err(|e| crate::physics::surface::SurfaceError::Halo(e.to_string()))
    }
    fn forward(&self, data: &mut [f64], width: usize) -> crate::physics::surface::Result<()> {
        self.forward_width(data, width)
            .map_err(|e| crate::physics::surface::SurfaceError::Halo(e.to_string()))
    }
    fn sum(&self, x: f64) -> f64 {
        Decomposition::sum(self, x)
    }
    fn max(&self, x: f64) -> f64 {
        Decomposition::max(self, x)
    }
    fn all_gather_f64(&self, mine: &[f64]) -> crate::physics::surface::Result<Vec<f64>> {
        Ok(Decomposition::all_gather_f64(self, mine))
    }
    fn all_gather_u64(&self, mine: &[u64]) -> crate::physics::surface::Result<Vec<u64>> {
        Ok(Decomposition::all_gather_u64(self, mine))
    }
}

/// Preallocation of the one-rank tangent: every row couples with the supports of its influence
/// domain.
fn serial_prealloc(sf: &ShapeFunctions, n_nodes: usize) -> Preallocation {
    let mut cols: Vec<Vec<u32>> = (0..n_nodes).map(|i| vec![i as u32]).collect();
    for p in 0..sf.n_points() {
        let s = sf.supports.of(p);
        for &a in s {
            cols[a as usize].extend_from_slice(s);
        }
    }
    let d_nnz = cols
        .iter_mut()
        .map(|c| {
            c.sort_unstable();
            c.dedup();
            c.len()
        })
        .collect();
    Preallocation { d_nnz, o_nnz: vec![0; n_nodes] }
}

/// Why the problem could not be distributed.
#[derive(Debug, thiserror::Error)]
pub enum ParallelError {
    /// The decomposition crate refused.
    #[error("decomposition: {0}")]
    Decomposition(#[from] DecompError),
}

/// Collective over `world`: partition `global` (identical on every rank) and return this rank's
/// local problem and layout. On one rank the local problem is the global one.
pub fn decompose<C: Communicator>(
    world: &C,
    global: &Problem,
) -> Result<(Problem, Decomposition), ParallelError> {
    decompose_avoiding(world, global, None)
}

/// [`decompose`] with RCB cuts never across axis `avoid` (while another axis has extent): the
/// axis of a ray-traced beam, so that every rank's part reaches the irradiated surface and the
/// ray work is shared instead of falling on the top part.
pub fn decompose_avoiding<C: Communicator>(
    world: &C,
    global: &Problem,
    avoid: Option<usize>,
) -> Result<(Problem, Decomposition), ParallelError> {
    let comm = world.duplicate();
    let size = comm.size() as usize;
    let me = comm.rank() as usize;
    let c = &global.cloud;
    let sf = &global.shape;
    let items: Vec<Weighted> = (0..c.n_points())
        .map(|p| Weighted {
            gid: c.point_gid[p],
            position: c.point_position[p],
            weight: 1.0 + sf.range(p).len() as f64,
        })
        .collect();
    let partition = Partition::rcb_avoiding(&items, size, avoid)?;
    let node_owner: Vec<usize> = (0..c.n_nodes())
        .map(|i| partition.owner(&c.node_position[i], c.node_gid[i], Placement::ByPosition))
        .collect();
    let point_owner: Vec<usize> = (0..c.n_points())
        .map(|p| partition.owner(&c.point_position[p], c.point_gid[p], Placement::ByGid))
        .collect();

    // Local points: owned, then those whose support holds an owned node.
    let by_gid = |mut v: Vec<usize>, gid: &[u64]| {
        v.sort_by_key(|&i| gid[i]);
        v
    };
    let owned_p = by_gid((0..c.n_points()).filter(|&p| point_owner[p] == me).collect(), &c.point_gid);
    let ghost_p = by_gid(
        (0..c.n_points())
            .filter(|&p| {
                point_owner[p] != me && sf.supports.of(p).iter().any(|&i| node_owner[i as usize] == me)
            })
            .collect(),
        &c.point_gid,
    );
    let owned_n = by_gid((0..c.n_nodes()).filter(|&i| node_owner[i] == me).collect(), &c.node_gid);
    let mut is_local_node = vec![false; c.n_nodes()];
    for &i in &owned_n {
        is_local_node[i] = true;
    }
    let mut ghost_n = Vec::new();
    for &p in owned_p.iter().chain(&ghost_p) {
        for &i in sf.supports.of(p) {
            if !is_local_node[i as usize] {
                is_local_node[i as usize] = true;
                ghost_n.push(i as usize);
            }
        }
    }
    let ghost_n = by_gid(ghost_n, &c.node_gid);
    let node_global: Vec<usize> = owned_n.iter().chain(&ghost_n).copied().collect();
    let point_global: Vec<usize> = owned_p.iter().chain(&ghost_p).copied().collect();
    let nodes = Layout {
        global_ids: node_global.iter().map(|&i| c.node_gid[i]).collect(),
        n_owned: owned_n.len(),
        ghost_owners: ghost_n.iter().map(|&i| node_owner[i]).collect(),
    };
    let points = Layout {
        global_ids: point_global.iter().map(|&p| c.point_gid[p]).collect(),
        n_owned: owned_p.len(),
        ghost_owners: ghost_p.iter().map(|&p| point_owner[p]).collect(),
    };
    let node_plan = plan_for_layout(&comm, &nodes)?;
    let dofs = DofNumbering::new(&comm, &nodes, &node_plan)?;
    let owned_supports: Vec<Vec<u64>> = owned_p
        .iter()
        .map(|&p| sf.supports.of(p).iter().map(|&i| c.node_gid[i as usize]).collect())
        .collect();
    let prealloc = preallocation(&comm, &nodes, &owned_supports)?;
    let local = restrict(global, &node_global, &point_global, owned_n.len());
    let d = Decomposition {
        comm: Some(comm),
        rank: me,
        size,
        partition,
        nodes,
        points,
        node_plan,
        dofs,
        prealloc,
        node_global,
        point_global,
        halo_time: Default::default(),
        traffic: Default::default(),
    };
    Ok((local, d))
}

/// The sub-problem of the given local nodes and points (global indices): node indices of the
/// supports are renumbered, the order of each support's entries is kept (so every per-point
/// sum is bitwise that of the global problem), and the boundary keeps the Robin and radiation nodes among
/// the first `n_owned` local nodes and the fixed nodes among all local nodes.
fn restrict(global: &Problem, node_global: &[usize], point_global: &[usize], n_owned: usize) -> Problem {
    let c = &global.cloud;
    let sf = &global.shape;
    let mut local_of = vec![u32::MAX; c.n_nodes()];
    for (l, &g) in node_global.iter().enumerate() {
        local_of[g] = l as u32;
    }
    let pick = |v: &[[f64; 3]], idx: &[usize]| idx.iter().map(|&i| v[i]).collect::<Vec<_>>();
    let cloud = Cloud {
        node_position: pick(&c.node_position, node_global),
        node_gid: node_global.iter().map(|&i| c.node_gid[i]).collect(),
        node_body: node_global.iter().map(|&i| c.node_body[i]).collect(),
        point_position: pick(&c.point_position, point_global),
        point_volume: point_global.iter().map(|&p| c.point_volume[p]).collect(),
        point_mass: point_global.iter().map(|&p| c.point_mass[p]).collect(),
        point_gid: point_global.iter().map(|&p| c.point_gid[p]).collect(),
        point_body: point_global.iter().map(|&p| c.point_body[p]).collect(),
        point_tet_nodes: point_global.iter().map(|&p| c.point_tet_nodes[p]).collect(),
    };
    let mut offsets = vec![0usize];
    let mut nodes = Vec::new();
    let mut node_gid = Vec::new();
    let mut n = Vec::new();
    let mut grad_n = Vec::new();
    for &p in point_global {
        for e in sf.range(p) {
            nodes.push(local_of[sf.supports.nodes[e] as usize]);
            node_gid.push(sf.node_gid[e]);
            n.push(sf.n[e]);
            grad_n.push(sf.grad_n[e]);
        }
        offsets.push(nodes.len());
    }
    let per = |v: &[u32]| point_global.iter().map(|&p| v[p]).collect::<Vec<_>>();
    let shape = ShapeFunctions {
        supports: Supports { offsets, nodes },
        node_gid,
        n,
        grad_n,
        lambda: point_global.iter().map(|&p| sf.lambda[p]).collect(),
        r_p: point_global.iter().map(|&p| sf.r_p[p]).collect(),
        beta: point_global.iter().map(|&p| sf.beta[p]).collect(),
        alpha_ext: point_global.iter().map(|&p| sf.alpha_ext[p]).collect(),
        newton_iterations: per(&sf.newton_iterations),
        fallback: point_global.iter().map(|&p| sf.fallback[p]).collect(),
        enlargements: per(&sf.enlargements),
        lme_retries: per(&sf.lme_retries),
    };
    let influence = Influence::build(&shape, &cloud.point_gid, cloud.n_nodes());
    let b = &global.boundary;
    let robin = b
        .robin
        .iter()
        .filter_map(|&(i, a)| {
            let l = local_of[i as usize];
            (l != u32::MAX && (l as usize) < n_owned).then_some((l, a))
        })
        .collect();
    let radiation = b
        .radiation
        .iter()
        .filter_map(|&(i, a)| {
            let l = local_of[i as usize];
            (l != u32::MAX && (l as usize) < n_owned).then_some((l, a))
        })
        .collect();
    let mut fixed: Vec<(u32, f64)> = b
        .fixed
        .iter()
        .filter_map(|&(i, t)| {
            let l = local_of[i as usize];
            (l != u32::MAX).then_some((l, t))
        })
        .collect();
    fixed.sort_by_key(|e| e.0);
    Problem {
        bodies: Vec::new(),
        cloud,
        shape,
        influence,
        material: global.material.clone(),
        data: None,
        boundary: ThermalBoundary { robin, ambient: b.ambient, fixed, radiation },
    }
}
