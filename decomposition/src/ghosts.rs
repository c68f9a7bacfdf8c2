//! Ghost layers of nodes and material points, built with personalized all-to-all exchanges.
//!
//! Three reasons make an entity a ghost on rank `r` (the union is taken):
//!
//! * **ghost node**: a node in the support of a point `r` owns, owned by another rank;
//! * **ghost point**: a point owned elsewhere whose support contains a node `r` owns — with
//!   these, a nodal sum over a node's whole influence domain can be formed locally, or
//!   equivalently by [`reverse_add`](crate::reverse_add) of owned-point contributions;
//! * **geometric ghost** (optional width `w`): a node or point owned elsewhere lying within
//!   distance `w` of `r`'s part box (e.g. `w = r_abs + r_det + one ray step`).
//!
//! Node owners are found through a distributed directory (node `g` is registered on rank
//! `g mod P`), so no rank ever holds global data. Every list exchanged is sorted by gid,
//! and each ghost is described to its receiver by its owner, so send and receive lists match
//! by construction.

use std::collections::BTreeSet;

use mpi::traits::Communicator;

use crate::comm::{agree, exchange};
use crate::error::{check_len, check_positions, check_sorted, DecompError, Result};
use crate::halo::{HaloPlan, Neighbour};
use crate::layout::Layout;
use crate::partition::Partition;

/// Borrowed view of the entities a rank owns: strictly increasing gids and their positions.
#[derive(Debug, Clone, Copy)]
pub struct Owned<'a> {
    /// Global ids, strictly increasing.
    pub gids: &'a [u64],
    /// One position per gid.
    pub positions: &'a [[f64; 3]],
}

/// Layouts and halo plans of both entity kinds on this rank.
#[derive(Debug, Clone, PartialEq)]
pub struct Ghosts {
    /// Nodes: owned (as given), then ghost nodes.
    pub nodes: Layout,
    /// Material points: owned (as given), then ghost points.
    pub points: Layout,
    /// Halo plan over `nodes`.
    pub node_plan: HaloPlan,
    /// Halo plan over `points`.
    pub point_plan: HaloPlan,
}

fn validate(nodes: &Owned<'_>, points: &Owned<'_>, supports: &[Vec<u64>], width: Option<f64>) -> Result<()> {
    check_len("node positions", nodes.gids.len(), nodes.positions.len())?;
    check_len("point positions", points.gids.len(), points.positions.len())?;
    check_len("supports", points.gids.len(), supports.len())?;
    check_sorted("owned nodes", nodes.gids)?;
    check_sorted("owned points", points.gids)?;
    check_positions(nodes.gids, nodes.positions)?;
    check_positions(points.gids, points.positions)?;
    if let Some(w) = width {
        if !(w.is_finite() && w >= 0.0) {
            return Err(DecompError::BadParameter {
                what: "ghost width",
                value: w,
                why: "must be finite and >= 0",
            });
        }
    }
    Ok(())
}

fn owned_index(gids: &[u64], g: u64) -> Option<usize> {
    gids.binary_search(&g).ok()
}

/// Collective: builds the node and point layouts with their ghost layers and halo plans.
///
/// `supports[p]` lists the global node ids of owned point `p` (any order). `width` adds the
/// geometric ghost layer (`None`: topological ghosts only). `partition` must be the one all
/// ranks share; it is used only for the geometric layer.
pub fn build_ghosts<C: Communicator>(
    comm: &C,
    partition: &Partition,
    nodes: Owned<'_>,
    points: Owned<'_>,
    supports: &[Vec<u64>],
    width: Option<f64>,
) -> Result<Ghosts> {
    let size = comm.size() as usize;
    let me = comm.rank() as usize;
    agree(comm, validate(&nodes, &points, supports, width))?;
    let p_size = partition.n_parts();
    agree(
        comm,
        if p_size == size {
            Ok(())
        } else {
            Err(DecompError::LengthMismatch { what: "partition parts vs ranks", expected: size, got: p_size })
        },
    )?;

    // 1. Directory of node owners: node g registered on rank g mod P.
    let dir_rank = |g: u64| (g % size as u64) as usize;
    let mut reg: Vec<Vec<u64>> = vec![Vec::new(); size];
    for &g in nodes.gids {
        reg[dir_rank(g)].push(g);
    }
    let reg_in = exchange(comm, &reg)?;
    let mut directory: Vec<(u64, usize)> =
        reg_in.iter().enumerate().flat_map(|(src, v)| v.iter().map(move |&g| (g, src))).collect();
    directory.sort_unstable();
    let dup = directory.windows(2).find(|w| w[0].0 == w[1].0).map(|w| w[0].0);
    agree(comm, dup.map_or(Ok(()), |gid| Err(DecompError::DuplicateId { what: "owned nodes", gid })))?;

    // 2. Owners of the support nodes this rank does not own.
    let needed: BTreeSet<u64> =
        supports.iter().flatten().copied().filter(|&g| owned_index(nodes.gids, g).is_none()).collect();
    let mut queries: Vec<Vec<u64>> = vec![Vec::new(); size];
    for &g in &needed {
        queries[dir_rank(g)].push(g);
    }
    let queries_in = exchange(comm, &queries)?;
    let mut missing = None;
    let answers: Vec<Vec<u64>> = queries_in
        .iter()
        .map(|qs| {
            qs.iter()
                .map(|&g| match directory.binary_search_by_key(&g, |e| e.0) {
                    Ok(i) => directory[i].1 as u64,
                    Err(_) => {
                        missing.get_or_insert(g);
                        u64::MAX
                    }
                })
                .collect()
        })
        .collect();
    agree(comm, missing.map_or(Ok(()), |gid| Err(DecompError::UnknownNode { gid })))?;
    let answers_in = exchange(comm, &answers)?;
    // owner of each needed node (sorted by gid)
    let mut node_owner: Vec<(u64, usize)> = Vec::with_capacity(needed.len());
    for (q, qs) in queries.iter().enumerate() {
        for (k, &g) in qs.iter().enumerate() {
            node_owner.push((g, answers_in[q][k] as usize));
        }
    }
    node_owner.sort_unstable();
    let owner_of = |g: u64| -> usize {
        if owned_index(nodes.gids, g).is_some() {
            me
        } else {
            node_owner.binary_search_by_key(&g, |e| e.0).map_or(me, |i| node_owner[i].1)
        }
    };

    // 3. Node send sets: requested ghost nodes + geometric pushes.
    let mut requests: Vec<Vec<u64>> = vec![Vec::new(); size];
    for &(g, q) in &node_owner {
        requests[q].push(g);
    }
    let requested = exchange(comm, &requests)?;
    let mut node_send: Vec<BTreeSet<u64>> = requested.into_iter().map(|v| v.into_iter().collect()).collect();
    let mut point_send: Vec<BTreeSet<u64>> = vec![BTreeSet::new(); size];
    if let Some(w) = width {
        for (&g, x) in nodes.gids.iter().zip(nodes.positions) {
            for r in partition.parts_within(x, w) {
                if r != me {
                    node_send[r].insert(g);
                }
            }
        }
        for (&g, x) in points.gids.iter().zip(points.positions) {
            for r in partition.parts_within(x, w) {
                if r != me {
                    point_send[r].insert(g);
                }
            }
        }
    }
    // 4. Point send sets: points whose support touches another rank's node.
    for (&g, sup) in points.gids.iter().zip(supports) {
        for &n in sup {
            let q = owner_of(n);
            if q != me {
                point_send[q].insert(g);
            }
        }
    }
    let node_send: Vec<Vec<u64>> = node_send.into_iter().map(|s| s.into_iter().collect()).collect();
    let point_send: Vec<Vec<u64>> = point_send.into_iter().map(|s| s.into_iter().collect()).collect();

    // 5. Tell every receiver what it gets.
    let node_recv = exchange(comm, &node_send)?;
    let point_recv = exchange(comm, &point_send)?;
    let (node_layout, node_plan) = assemble(me, "ghost nodes", nodes.gids, &node_send, &node_recv);
    let (point_layout, point_plan) = assemble(me, "ghost points", points.gids, &point_send, &point_recv);
    let node_layout = agree(comm, node_layout)?;
    let point_layout = agree(comm, point_layout)?;
    Ok(Ghosts { nodes: node_layout, points: point_layout, node_plan, point_plan })
}

/// Builds the layout (owned, then ghosts by gid) and the plan from the exchanged gid lists.
fn assemble(
    me: usize,
    what: &'static str,
    owned: &[u64],
    send: &[Vec<u64>],
    recv: &[Vec<u64>],
) -> (Result<Layout>, HaloPlan) {
    let mut ghosts: Vec<(u64, usize)> =
        recv.iter().enumerate().flat_map(|(q, v)| v.iter().map(move |&g| (g, q))).collect();
    ghosts.sort_unstable();
    let mut err = None;
    if let Some(w) = ghosts.windows(2).find(|w| w[0].0 == w[1].0) {
        err = Some(DecompError::DuplicateId { what, gid: w[0].0 });
    }
    if let Some(&(g, _)) = ghosts.iter().find(|(g, q)| *q == me || owned_index(owned, *g).is_some()) {
        err = Some(DecompError::DuplicateId { what, gid: g });
    }
    let n_owned = owned.len();
    let ghost_ids: Vec<u64> = ghosts.iter().map(|e| e.0).collect();
    let mut neighbours = Vec::new();
    for q in 0..send.len() {
        if send[q].is_empty() && recv[q].is_empty() {
            continue;
        }
        let s: Vec<usize> = send[q].iter().filter_map(|&g| owned_index(owned, g)).collect();
        let r: Vec<usize> =
            recv[q].iter().filter_map(|&g| ghost_ids.binary_search(&g).ok().map(|i| i + n_owned)).collect();
        if s.len() != send[q].len() {
            err.get_or_insert(DecompError::LengthMismatch {
                what: "send list entries owned here",
                expected: send[q].len(),
                got: s.len(),
            });
        }
        neighbours.push(Neighbour { rank: q, send: s, recv: r });
    }
    let mut global_ids = owned.to_vec();
    global_ids.extend_from_slice(&ghost_ids);
    let layout = Layout { global_ids, n_owned, ghost_owners: ghosts.iter().map(|e| e.1).collect() };
    let plan = HaloPlan { n_local: layout.len(), neighbours };
    (err.map_or(Ok(layout), Err), plan)
}

/// Collective: the halo plan of a layout whose ghosts (and their owners) are already known,
/// e.g. when every rank derived its layout from the same replicated data. Each rank asks the
/// owner of each of its ghosts for it; the owners build their send lists from the requests.
/// Fails on every rank if some rank asks for an entry its owner does not own.
pub fn plan_for_layout<C: Communicator>(comm: &C, layout: &Layout) -> Result<HaloPlan> {
    let size = comm.size() as usize;
    let me = comm.rank() as usize;
    let mut bad = None;
    if layout.ghost_owners.len() != layout.n_ghost() {
        bad = Some(DecompError::LengthMismatch {
            what: "ghost owners",
            expected: layout.n_ghost(),
            got: layout.ghost_owners.len(),
        });
    }
    let mut requests: Vec<Vec<u64>> = vec![Vec::new(); size];
    if bad.is_none() {
        for (&g, &q) in layout.ghosts().iter().zip(&layout.ghost_owners) {
            if q >= size || q == me {
                bad = Some(DecompError::NotLocal { gid: g });
                break;
            }
            requests[q].push(g);
        }
    }
    agree(comm, bad.map_or(Ok(()), Err))?;
    // Ghost gids are ascending, so every request list is ascending too.
    let requested = exchange(comm, &requests)?;
    let (l, plan) = assemble(me, "ghosts of a layout", layout.owned(), &requested, &requests);
    let l = agree(comm, l)?;
    let same = if l.global_ids == layout.global_ids {
        Ok(())
    } else {
        Err(DecompError::LengthMismatch {
            what: "ghost layout rebuilt from requests",
            expected: layout.len(),
            got: l.len(),
        })
    };
    agree(comm, same)?;
    Ok(plan)
}
