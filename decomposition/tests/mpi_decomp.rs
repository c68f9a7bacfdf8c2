//! Multi-rank checks of the decomposition crate against brute force on a synthetic cloud.
//!
//! `decomposition_checks` runs on however many ranks this binary was started with (one MPI
//! singleton rank under plain `cargo test`); the `_mpirun_nN` tests relaunch this same binary
//! under `mpirun -n N`. Every check runs on all ranks in the same order; its collective work
//! comes first and its local verification last, and the outcome is agreed with an
//! all-reduce so every rank counts the same passes and failures.

use std::collections::{BTreeMap, BTreeSet};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use meltpoint_decomposition::{
    build_ghosts, forward, forward_serialized, gather_stats, migrate, preallocation, rebalance, reverse_add,
    DecompError, DofNumbering, Entity, Ghosts, GhostsAfter, Owned, Partition, Placement, Weighted,
    DEFAULT_IMBALANCE_THRESHOLD,
};
use mpi::collective::SystemOperation;
use mpi::datatype::PartitionMut;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use mpi::Count;
use serde::{Deserialize, Serialize};

const CHILD: &str = "MELTPOINT_DECOMP_MPI_CHILD";

type Check = Result<(), String>;

fn ensure(cond: bool, msg: impl FnOnce() -> String) -> Check {
    if cond {
        Ok(())
    } else {
        Err(msg())
    }
}

fn lib<T>(r: meltpoint_decomposition::Result<T>, what: &str) -> Result<T, String> {
    r.map_err(|e| format!("{what}: {e}"))
}

struct Runner<'a> {
    world: &'a SimpleCommunicator,
    passed: u32,
    failed: u32,
}

impl Runner<'_> {
    fn run(&mut self, name: &str, f: impl FnOnce() -> Check) {
        let local = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f))
            .unwrap_or_else(|_| Err("panicked".into()));
        let ok = i32::from(local.is_ok());
        let mut all = 0i32;
        self.world.all_reduce_into(&ok, &mut all, SystemOperation::min());
        if let Err(msg) = &local {
            eprintln!("[rank {}] {name}: {msg}", self.world.rank());
        }
        if all == 1 {
            self.passed += 1;
            if self.world.rank() == 0 {
                println!("PASS {name}");
            }
        } else {
            self.failed += 1;
            if self.world.rank() == 0 {
                println!("FAIL {name}");
            }
        }
        self.world.barrier();
    }
}

/// All-gather of variable-length u64 vectors, concatenated in rank order.
fn gather_u64(world: &SimpleCommunicator, mine: &[u64]) -> Vec<u64> {
    let n = world.size() as usize;
    let c = mine.len() as Count;
    let mut counts = vec![0 as Count; n];
    world.all_gather_into(&c, &mut counts[..]);
    let displs: Vec<Count> = counts.iter().scan(0, |a, &x| Some(std::mem::replace(a, *a + x))).collect();
    let mut buf = vec![0u64; counts.iter().sum::<Count>() as usize];
    world.all_gather_varcount_into(mine, &mut PartitionMut::new(&mut buf[..], &counts[..], &displs[..]));
    buf
}

fn sum_f64(world: &SimpleCommunicator, x: f64) -> f64 {
    let mut s = 0.0;
    world.all_reduce_into(&x, &mut s, SystemOperation::sum());
    s
}

fn sum_u64(world: &SimpleCommunicator, x: u64) -> u64 {
    let mut s = 0u64;
    world.all_reduce_into(&x, &mut s, SystemOperation::sum());
    s
}

// ---------------------------------------------------------------------------------------------
// Synthetic cloud: grid nodes, one point per cell at its center, support = 8 corners.

#[derive(Clone)]
struct Cloud {
    /// (gid, position)
    nodes: Vec<(u64, [f64; 3])>,
    /// (gid, position, support)
    points: Vec<(u64, [f64; 3], Vec<u64>)>,
    extent: [f64; 3],
}

fn node_gid(i: usize, j: usize, k: usize, n: [usize; 3]) -> u64 {
    1000 + 3 * (i + (n[0] + 1) * (j + (n[1] + 1) * k)) as u64
}

fn cloud(n: [usize; 3]) -> Cloud {
    let mut nodes = Vec::new();
    for k in 0..=n[2] {
        for j in 0..=n[1] {
            for i in 0..=n[0] {
                nodes.push((node_gid(i, j, k, n), [i as f64, j as f64, k as f64]));
            }
        }
    }
    let mut points = Vec::new();
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let gid = 7 * (i + n[0] * (j + n[1] * k)) as u64 + 2;
                let mut sup = Vec::new();
                for (di, dj, dk) in
                    [(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0), (0, 0, 1), (1, 0, 1), (0, 1, 1), (1, 1, 1)]
                {
                    sup.push(node_gid(i + di, j + dj, k + dk, n));
                }
                sup.sort_unstable();
                points.push((gid, [i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5], sup));
            }
        }
    }
    nodes.sort_by_key(|e| e.0);
    points.sort_by_key(|e| e.0);
    Cloud { nodes, points, extent: [n[0] as f64, n[1] as f64, n[2] as f64] }
}

fn mass_of(gid: u64) -> f64 {
    1.0 + 0.001 * (gid % 13) as f64
}

fn cost_of(gid: u64) -> f64 {
    1.0 + 0.5 * (gid % 3) as f64
}

/// Point payload as the solver would carry it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct PointData {
    mass: f64,
    support: Vec<u64>,
}

/// Prescribed motion: a shear in x growing with z, crossing part boundaries.
fn moved(x: [f64; 3], ext: [f64; 3]) -> [f64; 3] {
    [x[0] + 0.45 * ext[0] * (x[2] / ext[2]), x[1], x[2]]
}

/// The state of one rank after distribution.
struct Dist {
    partition: Partition,
    points: Vec<Entity<PointData>>,
    nodes: Vec<Entity<()>>,
}

/// Initial scatter: round-robin by index (an arbitrary distribution, unrelated to space).
fn scatter(world: &SimpleCommunicator, c: &Cloud) -> (Vec<Entity<PointData>>, Vec<Entity<()>>) {
    let (me, n) = (world.rank() as usize, world.size() as usize);
    let points = c
        .points
        .iter()
        .enumerate()
        .filter(|(i, _)| i % n == (n - 1 - me))
        .map(|(_, (g, x, s))| Entity {
            gid: *g,
            position: *x,
            weight: cost_of(*g),
            payload: PointData { mass: mass_of(*g), support: s.clone() },
        })
        .collect();
    let nodes = c
        .nodes
        .iter()
        .enumerate()
        .filter(|(i, _)| i % n == me)
        .map(|(_, (g, x))| Entity { gid: *g, position: *x, weight: 0.0, payload: () })
        .collect();
    (points, nodes)
}

fn distribute(world: &SimpleCommunicator, c: &Cloud) -> Result<Dist, String> {
    let (points, nodes) = scatter(world, c);
    let w: Vec<Weighted> =
        points.iter().map(|e| Weighted { gid: e.gid, position: e.position, weight: e.weight }).collect();
    let partition = lib(Partition::compute(world, &w), "partition")?;
    let (points, _) = lib(migrate(world, &partition, points, Placement::ByGid), "migrate points")?;
    let (nodes, _) = lib(migrate(world, &partition, nodes, Placement::ByPosition), "migrate nodes")?;
    Ok(Dist { partition, points, nodes })
}

fn ghosts_of(world: &SimpleCommunicator, d: &Dist, width: Option<f64>) -> Result<Ghosts, String> {
    let ng: Vec<u64> = d.nodes.iter().map(|e| e.gid).collect();
    let nx: Vec<[f64; 3]> = d.nodes.iter().map(|e| e.position).collect();
    let pg: Vec<u64> = d.points.iter().map(|e| e.gid).collect();
    let px: Vec<[f64; 3]> = d.points.iter().map(|e| e.position).collect();
    let sup: Vec<Vec<u64>> = d.points.iter().map(|e| e.payload.support.clone()).collect();
    lib(
        build_ghosts(
            world,
            &d.partition,
            Owned { gids: &ng, positions: &nx },
            Owned { gids: &pg, positions: &px },
            &sup,
            width,
        ),
        "build_ghosts",
    )
}

/// Brute force from globally gathered ownership: (point owner, node owner) maps.
fn gathered_owners(world: &SimpleCommunicator, d: &Dist) -> (BTreeMap<u64, usize>, BTreeMap<u64, usize>) {
    let mut po = BTreeMap::new();
    let mut no = BTreeMap::new();
    let mine_p: Vec<u64> = d.points.iter().flat_map(|e| [e.gid, world.rank() as u64]).collect();
    let mine_n: Vec<u64> = d.nodes.iter().flat_map(|e| [e.gid, world.rank() as u64]).collect();
    for c in gather_u64(world, &mine_p).chunks_exact(2) {
        po.insert(c[0], c[1] as usize);
    }
    for c in gather_u64(world, &mine_n).chunks_exact(2) {
        no.insert(c[0], c[1] as usize);
    }
    (po, no)
}

/// Checks a ghost layout against brute force on the (current) positions in `c`.
fn verify_ghosts(
    me: usize,
    c: &Cloud,
    d: &Dist,
    g: &Ghosts,
    width: Option<f64>,
    po: &BTreeMap<u64, usize>,
    no: &BTreeMap<u64, usize>,
) -> Check {
    let my_box = d.partition.part_box(me).ok_or("no box")?;
    let mut want_nodes = BTreeSet::new();
    let mut want_points = BTreeSet::new();
    for (pg, px, sup) in &c.points {
        if po[pg] == me {
            want_nodes.extend(sup.iter().copied().filter(|n| no[n] != me));
        } else {
            if sup.iter().any(|n| no[n] == me) {
                want_points.insert(*pg);
            }
            if width.is_some_and(|w| my_box.distance(px) <= w) {
                want_points.insert(*pg);
            }
        }
    }
    if let Some(w) = width {
        for (ng, nx) in &c.nodes {
            if no[ng] != me && my_box.distance(nx) <= w {
                want_nodes.insert(*ng);
            }
        }
    }
    let own_n: Vec<u64> = d.nodes.iter().map(|e| e.gid).collect();
    let own_p: Vec<u64> = d.points.iter().map(|e| e.gid).collect();
    ensure(g.nodes.owned() == own_n.as_slice(), || "owned nodes changed".into())?;
    ensure(g.points.owned() == own_p.as_slice(), || "owned points changed".into())?;
    let got_n: Vec<u64> = g.nodes.ghosts().to_vec();
    let got_p: Vec<u64> = g.points.ghosts().to_vec();
    let want_n: Vec<u64> = want_nodes.into_iter().collect();
    let want_p: Vec<u64> = want_points.into_iter().collect();
    ensure(got_n == want_n, || format!("ghost nodes {} vs expected {}", got_n.len(), want_n.len()))?;
    ensure(got_p == want_p, || format!("ghost points {} vs expected {}", got_p.len(), want_p.len()))?;
    for (k, gid) in g.nodes.ghosts().iter().enumerate() {
        ensure(g.nodes.ghost_owners[k] == no[gid], || format!("ghost node {gid}: wrong owner"))?;
    }
    for (k, gid) in g.points.ghosts().iter().enumerate() {
        ensure(g.points.ghost_owners[k] == po[gid], || format!("ghost point {gid}: wrong owner"))?;
    }
    Ok(())
}

/// Per-point nodal contributions, two components per node.
fn contribution(pg: u64, k: usize, ng: u64) -> [f64; 2] {
    let c = mass_of(pg) * (0.1 + 0.1 * k as f64) + 1e-3 * (ng % 7) as f64;
    [c, c * c * 1e-3 + 1.0e-7 * pg as f64]
}

/// Reverse-add of owned-point contributions; returns the local node array after `Refresh`.
fn nodal_sums(world: &SimpleCommunicator, d: &Dist, g: &Ghosts) -> Result<Vec<f64>, String> {
    let mut data = vec![0.0; 2 * g.nodes.len()];
    let mut missing = None;
    for p in &d.points {
        for (k, &n) in p.payload.support.iter().enumerate() {
            match g.nodes.local_index(n) {
                Some(i) => {
                    let c = contribution(p.gid, k, n);
                    data[2 * i] += c[0];
                    data[2 * i + 1] += c[1];
                }
                None => missing = Some(n),
            }
        }
    }
    lib(reverse_add(world, &g.node_plan, &mut data, 2, GhostsAfter::Refresh), "reverse_add")?;
    match missing {
        Some(n) => Err(format!("support node {n} not local")),
        None => Ok(data),
    }
}

/// Serial reference nodal sums over the whole cloud, in point-gid order.
fn serial_sums(c: &Cloud) -> BTreeMap<u64, [f64; 2]> {
    let mut m: BTreeMap<u64, [f64; 2]> = BTreeMap::new();
    for (pg, _, sup) in &c.points {
        for (k, &n) in sup.iter().enumerate() {
            let v = contribution(*pg, k, n);
            let e = m.entry(n).or_insert([0.0; 2]);
            e[0] += v[0];
            e[1] += v[1];
        }
    }
    m
}

fn rel_err(a: f64, b: f64) -> f64 {
    if b == 0.0 {
        a.abs()
    } else {
        ((a - b) / b).abs()
    }
}

/// The cloud after the prescribed motion.
fn current_cloud(base: &Cloud) -> Cloud {
    let mut c = base.clone();
    for e in &mut c.nodes {
        e.1 = moved(e.1, base.extent);
    }
    for e in &mut c.points {
        e.1 = moved(e.1, base.extent);
    }
    c
}

fn brute_prealloc(
    me: usize,
    c: &Cloud,
    no: &BTreeMap<u64, usize>,
    owned: &[u64],
) -> (Vec<usize>, Vec<usize>) {
    let mut cols: BTreeMap<u64, BTreeSet<u64>> = BTreeMap::new();
    for (_, _, sup) in &c.points {
        for i in sup {
            if no[i] == me {
                cols.entry(*i).or_default().extend(sup.iter().copied());
            }
        }
    }
    let mut d = Vec::new();
    let mut o = Vec::new();
    for i in owned {
        let s = cols.get(i).cloned().unwrap_or_default();
        let dn = s.iter().filter(|j| no[*j] == me).count();
        d.push(dn.max(1));
        o.push(s.len() - dn);
    }
    (d, o)
}

// ---------------------------------------------------------------------------------------------

fn check_pipeline(r: &mut Runner<'_>, world: &SimpleCommunicator, label: &str, n: [usize; 3], width: f64) {
    let me = world.rank() as usize;
    let size = world.size() as usize;
    let c = cloud(n);
    let mut dist: Option<Dist> = None;
    let mut ghosts: Option<Ghosts> = None;

    r.run(&format!("{label}: partition identical on all ranks, covers every point once"), || {
        let d = distribute(world, &c)?;
        let fp = d.partition.fingerprint();
        let all = gather_u64(world, &[fp]);
        let np = sum_u64(world, d.points.len() as u64);
        let nn = sum_u64(world, d.nodes.len() as u64);
        let (po, _) = gathered_owners(world, &d);
        ensure(all.iter().all(|&f| f == fp), || format!("fingerprints differ: {all:?}"))?;
        let all_items: Vec<Weighted> = c
            .points
            .iter()
            .map(|(g, x, _)| Weighted { gid: *g, position: *x, weight: cost_of(*g) })
            .collect();
        let serial = lib(Partition::rcb(&all_items, size), "serial rcb")?;
        ensure(serial == d.partition, || {
            "parallel partition differs from serial RCB of the whole set".into()
        })?;
        ensure(np as usize == c.points.len(), || format!("{np} points held, {} exist", c.points.len()))?;
        ensure(nn as usize == c.nodes.len(), || format!("{nn} nodes held, {} exist", c.nodes.len()))?;
        ensure(po.len() == c.points.len(), || "some point held twice or never".into())?;
        for e in &d.points {
            ensure(d.partition.owner(&e.position, e.gid, Placement::ByGid) == me, || {
                format!("point {} misplaced", e.gid)
            })?;
        }
        for e in &d.nodes {
            ensure(d.partition.owner_of_position(&e.position) == me, || format!("node {} misplaced", e.gid))?;
        }
        dist = Some(d);
        Ok(())
    });
    let Some(d) = dist.as_mut() else { return };

    for (name, w) in [("topological", None), ("with geometric layer", Some(width))] {
        r.run(&format!("{label}: ghost sets ({name}) equal brute force"), || {
            let g = ghosts_of(world, d, w)?;
            let (po, no) = gathered_owners(world, d);
            verify_ghosts(me, &c, d, &g, w, &po, &no)?;
            ghosts = Some(g);
            Ok(())
        });
    }
    let Some(g) = ghosts.clone() else { return };

    r.run(&format!("{label}: forward gives ghosts their owners' values"), || {
        let val = |gid: u64| [gid as f64 * 1.5 + 0.25, -(gid as f64)];
        let mut nd: Vec<f64> = (0..g.nodes.len())
            .flat_map(|i| if i < g.nodes.n_owned { val(g.nodes.global_ids[i]) } else { [f64::NAN; 2] })
            .collect();
        let r1 = forward(world, &g.node_plan, &mut nd, 2);
        let mut pd: Vec<u64> = (0..g.points.len())
            .map(|i| if i < g.points.n_owned { g.points.global_ids[i] * 3 } else { 0 })
            .collect();
        let r2 = forward(world, &g.point_plan, &mut pd, 1);
        let mut sup: Vec<Vec<u64>> = (0..g.points.len())
            .map(|i| if i < g.points.n_owned { d.points[i].payload.support.clone() } else { Vec::new() })
            .collect();
        let r3 = forward_serialized(world, &g.point_plan, &mut sup);
        lib(r1, "forward nodes")?;
        lib(r2, "forward points")?;
        lib(r3, "forward supports")?;
        for (i, &gid) in g.nodes.global_ids.iter().enumerate() {
            ensure(nd[2 * i..2 * i + 2] == val(gid), || format!("node {gid}: {:?}", &nd[2 * i..2 * i + 2]))?;
        }
        let want: BTreeMap<u64, &Vec<u64>> = c.points.iter().map(|(g, _, s)| (*g, s)).collect();
        for (i, &gid) in g.points.global_ids.iter().enumerate() {
            ensure(pd[i] == gid * 3, || format!("point {gid}: {}", pd[i]))?;
            ensure(&sup[i] == want[&gid], || format!("point {gid}: support {:?}", sup[i]))?;
        }
        let mut bad = vec![0.0; 3];
        let e = forward(world, &g.node_plan, &mut bad, 2);
        ensure(matches!(e, Err(DecompError::DataLength { .. })), || format!("wrong length accepted: {e:?}"))?;
        Ok(())
    });

    r.run(&format!("{label}: reverse-add equals the one-rank sum to 1e-12, reproducibly"), || {
        let a = nodal_sums(world, d, &g)?;
        let b = nodal_sums(world, d, &g)?;
        let mut sup: Vec<Vec<u64>> = (0..g.points.len())
            .map(|i| if i < g.points.n_owned { d.points[i].payload.support.clone() } else { Vec::new() })
            .collect();
        lib(forward_serialized(world, &g.point_plan, &mut sup), "forward supports")?;
        let reference = serial_sums(&c);
        ensure(a == b, || "two identical reverse-adds differ bitwise".into())?;
        let mut worst: f64 = 0.0;
        for (i, gid) in g.nodes.global_ids.iter().enumerate() {
            let want = reference[gid];
            worst = worst.max(rel_err(a[2 * i], want[0])).max(rel_err(a[2 * i + 1], want[1]));
        }
        ensure(worst <= 1e-12, || format!("relative error {worst:e}"))?;
        // The local alternative: owned + ghost points cover every owned node's influence domain.
        let mut local = vec![[0.0f64; 2]; g.nodes.n_owned];
        for (p, s) in g.points.global_ids.iter().zip(&sup) {
            for (k, &n) in s.iter().enumerate() {
                if let Ok(i) = g.nodes.owned().binary_search(&n) {
                    let v = contribution(*p, k, n);
                    local[i][0] += v[0];
                    local[i][1] += v[1];
                }
            }
        }
        for (i, gid) in g.nodes.owned().iter().enumerate() {
            let want = reference[gid];
            let e = rel_err(local[i][0], want[0]).max(rel_err(local[i][1], want[1]));
            ensure(e <= 1e-12, || format!("local influence-domain sum at {gid}: {e:e}"))?;
        }
        Ok(())
    });

    r.run(&format!("{label}: dof numbering contiguous per rank, ghosts get owners' rows"), || {
        let num = lib(DofNumbering::new(world, &g.nodes, &g.node_plan), "numbering")?;
        let (_, no) = gathered_owners(world, d);
        // brute force: sort by (owner, gid)
        let mut order: Vec<(usize, u64)> = no.iter().map(|(g, o)| (*o, *g)).collect();
        order.sort_unstable();
        let row: BTreeMap<u64, u64> = order.iter().enumerate().map(|(r, (_, g))| (*g, r as u64)).collect();
        ensure(num.n_global as usize == c.nodes.len(), || format!("n_global {}", num.n_global))?;
        for (i, gid) in g.nodes.global_ids.iter().enumerate() {
            ensure(num.rows[i] == row[gid], || format!("node {gid}: row {} vs {}", num.rows[i], row[gid]))?;
            ensure(num.row_of(*gid) == Some(row[gid]), || format!("row_of({gid})"))?;
        }
        ensure(num.row_of(1).is_none(), || "row_of unknown gid".into())?;
        if num.n_owned > 0 {
            ensure(num.rows[0] == num.first_row, || "first row".into())?;
        }
        Ok(())
    });

    r.run(&format!("{label}: preallocation equals brute-force count"), || {
        let sup: Vec<Vec<u64>> = d.points.iter().map(|e| e.payload.support.clone()).collect();
        let pre = lib(preallocation(world, &g.nodes, &sup), "preallocation")?;
        let (_, no) = gathered_owners(world, d);
        let (dn, on) = brute_prealloc(me, &c, &no, g.nodes.owned());
        ensure(pre.d_nnz == dn, || format!("d_nnz {:?} vs {:?}", pre.d_nnz, dn))?;
        ensure(pre.o_nnz == on, || format!("o_nnz {:?} vs {:?}", pre.o_nnz, on))?;
        Ok(())
    });

    r.run(&format!("{label}: stats consistent"), || {
        let cost: f64 = d.points.iter().map(|e| e.weight).sum();
        let s = lib(gather_stats(world, &g.nodes, &g.points, cost), "stats")?;
        let all = gather_u64(world, &[s.cost_imbalance.to_bits()]);
        ensure(all.iter().all(|&b| b == all[0]), || "stats differ across ranks".into())?;
        ensure(s.per_rank.len() == size, || "per-rank length".into())?;
        let on: usize = s.per_rank.iter().map(|x| x.owned_nodes).sum();
        let op: usize = s.per_rank.iter().map(|x| x.owned_points).sum();
        ensure(on == c.nodes.len() && op == c.points.len(), || format!("{on} nodes, {op} points"))?;
        ensure(s.per_rank[me].ghost_nodes == g.nodes.n_ghost(), || "ghost count".into())?;
        if me == 0 {
            println!("  {label}: {}", serde_json::to_string(&s).unwrap_or_default());
        }
        Ok(())
    });

    r.run(&format!("{label}: motion migrates, rebalance repartitions; counts and mass conserved"), || {
        let mass0 = sum_f64(world, d.points.iter().map(|e| e.payload.mass).sum());
        let pts = std::mem::take(&mut d.points);
        let nds = std::mem::take(&mut d.nodes);
        let moved_pts: Vec<Entity<PointData>> = pts
            .into_iter()
            .map(|mut e| {
                e.position = moved(e.position, c.extent);
                // Heavier on the far side in x after the motion: unbalances the old partition.
                if e.position[0] > 0.6 * c.extent[0] {
                    e.weight *= 4.0;
                }
                e
            })
            .collect();
        let moved_nds: Vec<Entity<()>> = nds
            .into_iter()
            .map(|mut e| {
                e.position = moved(e.position, c.extent);
                e
            })
            .collect();
        let (pts, mc) =
            lib(migrate(world, &d.partition, moved_pts, Placement::ByGid), "migrate after motion")?;
        let sent = sum_u64(world, mc.sent as u64);
        let np1 = sum_u64(world, pts.len() as u64);
        let mut part = d.partition.clone();
        let (pts, rep) = lib(
            rebalance(world, &mut part, pts, Placement::ByGid, DEFAULT_IMBALANCE_THRESHOLD),
            "rebalance",
        )?;
        // A second call on the balanced state changes nothing.
        let part_before = part.clone();
        let (pts, rep2) = lib(
            rebalance(world, &mut part, pts, Placement::ByGid, DEFAULT_IMBALANCE_THRESHOLD),
            "second rebalance",
        )?;
        let sent2 = sum_u64(world, rep2.counts.sent as u64);
        let (nds, _) = lib(migrate(world, &part, moved_nds, Placement::ByPosition), "migrate nodes")?;
        let np2 = sum_u64(world, pts.len() as u64);
        let nn2 = sum_u64(world, nds.len() as u64);
        let mass1 = sum_f64(world, pts.iter().map(|e| e.payload.mass).sum());
        let fps = gather_u64(world, &[part.fingerprint()]);
        let mut ok_payload = true;
        for e in &pts {
            ok_payload &=
                e.payload.mass == mass_of(e.gid) && part.owner(&e.position, e.gid, Placement::ByGid) == me;
        }
        let same_as_before = part == part_before;
        d.partition = part;
        d.points = pts;
        d.nodes = nds;
        if me == 0 {
            println!(
                "  {label}: {sent} points crossed parts; imbalance {:.3} -> {:.3}, repartitioned {}",
                rep.imbalance_before, rep.imbalance_after, rep.repartitioned
            );
        }
        ensure(size == 1 || sent > 0 || c.points.len() < 2 * size, || {
            "motion moved no point across a part".into()
        })?;
        ensure(np1 as usize == c.points.len() && np2 as usize == c.points.len(), || {
            format!("{np1}, {np2} points")
        })?;
        ensure(nn2 as usize == c.nodes.len(), || format!("{nn2} nodes"))?;
        ensure(rel_err(mass1, mass0) <= 1e-12, || format!("mass {mass0} -> {mass1}"))?;
        ensure(ok_payload, || "payload corrupted or point misplaced".into())?;
        ensure(fps.iter().all(|&f| f == fps[0]), || "new partitions differ".into())?;
        if size > 1 && c.points.len() >= 2 * size {
            ensure(rep.imbalance_before > DEFAULT_IMBALANCE_THRESHOLD && rep.repartitioned, || {
                format!("expected a repartition, imbalance {}", rep.imbalance_before)
            })?;
            ensure(rep.imbalance_after < rep.imbalance_before, || format!("{rep:?}"))?;
            ensure(!rep2.repartitioned && sent2 == 0 && same_as_before, || format!("second: {rep2:?}"))?;
        }
        if size > 1 && c.points.len() == 1 {
            ensure(!rep.repartitioned, || "repartitioned although one point cannot be balanced".into())?;
        }
        Ok(())
    });

    r.run(&format!("{label}: after rebalance, ghosts and preallocation equal brute force"), || {
        let cc = current_cloud(&c);
        let g = ghosts_of(world, d, Some(width))?;
        let sup: Vec<Vec<u64>> = d.points.iter().map(|e| e.payload.support.clone()).collect();
        let pre = lib(preallocation(world, &g.nodes, &sup), "preallocation")?;
        let data = nodal_sums(world, d, &g)?;
        let (po, no) = gathered_owners(world, d);
        verify_ghosts(me, &cc, d, &g, Some(width), &po, &no)?;
        let (dn, on) = brute_prealloc(me, &cc, &no, g.nodes.owned());
        ensure(pre.d_nnz == dn && pre.o_nnz == on, || "preallocation differs".into())?;
        let reference = serial_sums(&cc);
        for (i, gid) in g.nodes.global_ids.iter().enumerate() {
            let e = rel_err(data[2 * i], reference[gid][0]);
            ensure(e <= 1e-12, || format!("node {gid}: {e:e}"))?;
        }
        Ok(())
    });
}

fn check_errors(r: &mut Runner<'_>, world: &SimpleCommunicator) {
    r.run("bad input on one rank is an error on every rank (no hang)", || {
        let me = world.rank();
        let gids: Vec<u64> = if me == 0 { vec![5, 3] } else { vec![] };
        let pos = vec![[0.0; 3]; gids.len()];
        let res = build_ghosts(
            world,
            &Partition::rcb(&[], world.size() as usize).map_err(|e| e.to_string())?,
            Owned { gids: &gids, positions: &pos },
            Owned { gids: &[], positions: &[] },
            &[],
            None,
        );
        let w = [Weighted { gid: 1, position: [f64::NAN, 0.0, 0.0], weight: 1.0 }];
        let bad: &[Weighted] = if me == 0 { &w } else { &[] };
        let res2 = Partition::compute(world, bad);
        if me == 0 {
            ensure(matches!(res, Err(DecompError::Unsorted { .. })), || format!("{res:?}"))?;
            ensure(matches!(res2, Err(DecompError::NonFinitePosition { .. })), || format!("{res2:?}"))?;
        } else {
            ensure(matches!(res, Err(DecompError::RemoteFailure)), || format!("{res:?}"))?;
            ensure(matches!(res2, Err(DecompError::RemoteFailure)), || format!("{res2:?}"))?;
        }
        let unknown = build_ghosts(
            world,
            &Partition::rcb(&[], world.size() as usize).map_err(|e| e.to_string())?,
            Owned { gids: &[], positions: &[] },
            Owned { gids: &[9], positions: &[[0.0; 3]] },
            &[vec![12345]],
            None,
        );
        ensure(unknown.is_err(), || "support on a node nobody owns accepted".into())?;
        Ok(())
    });
}

/// Runs every check; returns (passed, failed), identical on all ranks.
fn run_all(world: &SimpleCommunicator) -> (u32, u32) {
    let mut r = Runner { world, passed: 0, failed: 0 };
    check_pipeline(&mut r, world, "grid 6x5x4", [6, 5, 4], 1.2);
    // One point: every rank but one owns nothing.
    check_pipeline(&mut r, world, "tiny 1x1x1", [1, 1, 1], 0.5);
    check_pipeline(&mut r, world, "tiny 2x1x1", [2, 1, 1], 0.5);
    check_errors(&mut r, world);
    (r.passed, r.failed)
}

#[test]
fn decomposition_checks() {
    let universe = mpi::initialize().expect("MPI initialization");
    let world = universe.world();
    let (passed, failed) = run_all(&world);
    if world.rank() == 0 {
        println!("decomposition checks {passed} passed, {failed} failed ({} ranks)", world.size());
    }
    assert_eq!(failed, 0, "{failed} checks failed, {passed} passed (see PASS/FAIL lines)");
    assert!(passed >= 30, "only {passed} checks ran");
}

fn relaunch(n: usize) {
    if std::env::var_os(CHILD).is_some() {
        return; // inside mpirun: only `decomposition_checks` is selected anyway
    }
    let exe = std::env::current_exe().expect("test binary path");
    let mut c = Command::new("mpirun");
    c.env(CHILD, "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .args(["-n", &n.to_string(), "--oversubscribe", "--bind-to", "none"])
        .arg(exe)
        .args(["--exact", "decomposition_checks", "--test-threads", "1", "--nocapture"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    scrub_singleton_env(&mut c);
    let mut child = c.spawn().expect("spawn mpirun");
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            let out = child.wait_with_output().expect("output");
            let so = String::from_utf8_lossy(&out.stdout);
            let se = String::from_utf8_lossy(&out.stderr);
            assert!(status.success(), "mpirun -n {n} failed:\n{so}\n{se}");
            let needle = format!("passed, 0 failed ({n} ranks)");
            assert!(so.contains(&needle), "no `{needle}` line:\n{so}");
            return;
        }
        if start.elapsed() > Duration::from_secs(300) {
            let _ = child.kill();
            panic!("mpirun -n {n} timed out");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn decomposition_checks_mpirun_n2() {
    relaunch(2);
}

#[test]
fn decomposition_checks_mpirun_n3() {
    relaunch(3);
}

#[test]
fn decomposition_checks_mpirun_n4() {
    relaunch(4);
}

/// Remove from `cmd` the variables an MPI singleton puts into this process's environment
/// (`MPI_Init` without mpirun: `OMPI_MCA_ess=singleton`, `OMPI_MCA_orte_*`, `PMIX_*`, …).
/// An `mpirun` that inherits them exits at once with status 1 and prints nothing; a test
/// binary whose in-process MPI check initializes while another of its tests spawns `mpirun`
/// hits exactly that. Variables the command sets itself, and the user's other `OMPI_MCA_*`
/// choices, are kept. Call just before spawning.
fn scrub_singleton_env(cmd: &mut Command) {
    let own: Vec<std::ffi::OsString> = cmd.get_envs().map(|(k, _)| k.to_owned()).collect();
    for (k, _) in std::env::vars_os() {
        let Some(name) = k.to_str() else { continue };
        let singleton = name.starts_with("PMIX_")
            || name.starts_with("ORTE_")
            || name.starts_with("OMPI_MCA_orte_")
            || matches!(name, "OMPI_MCA_ess" | "OMPI_MCA_pmix" | "OMPI_COMMAND" | "OMPI_APP_CTX_NUM_PROCS");
        if singleton && !own.contains(&k) {
            cmd.env_remove(&k);
        }
    }
}
