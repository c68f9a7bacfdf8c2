//! Per-rank decomposition statistics for the run summary.

use mpi::traits::Communicator;
use serde::{Deserialize, Serialize};

use crate::comm::gather_all;
use crate::error::Result;
use crate::layout::Layout;
use crate::migrate::imbalance;

/// Counts of one rank.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RankStats {
    /// The rank.
    pub rank: usize,
    /// Owned nodes.
    pub owned_nodes: usize,
    /// Ghost nodes.
    pub ghost_nodes: usize,
    /// Owned material points.
    pub owned_points: usize,
    /// Ghost material points.
    pub ghost_points: usize,
    /// Cost of the owned points (sum of weights).
    pub cost: f64,
}

/// Statistics over all ranks, identical on every rank.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecompositionStats {
    /// One entry per rank, in rank order.
    pub per_rank: Vec<RankStats>,
    /// Cost imbalance `max/avg - 1`.
    pub cost_imbalance: f64,
    /// Owned-point count imbalance `max/avg - 1`.
    pub point_imbalance: f64,
    /// Ghost nodes over owned nodes, summed over ranks (halo overhead).
    pub ghost_node_ratio: f64,
}

/// Collective: gathers the counts of every rank.
pub fn gather_stats<C: Communicator>(
    comm: &C,
    nodes: &Layout,
    points: &Layout,
    cost: f64,
) -> Result<DecompositionStats> {
    let mine =
        [nodes.n_owned as f64, nodes.n_ghost() as f64, points.n_owned as f64, points.n_ghost() as f64, cost];
    let all = gather_all(comm, &mine)?;
    let per_rank: Vec<RankStats> = all
        .chunks_exact(5)
        .enumerate()
        .map(|(rank, c)| RankStats {
            rank,
            owned_nodes: c[0] as usize,
            ghost_nodes: c[1] as usize,
            owned_points: c[2] as usize,
            ghost_points: c[3] as usize,
            cost: c[4],
        })
        .collect();
    let costs: Vec<f64> = per_rank.iter().map(|r| r.cost).collect();
    let counts: Vec<f64> = per_rank.iter().map(|r| r.owned_points as f64).collect();
    let owned: usize = per_rank.iter().map(|r| r.owned_nodes).sum();
    let ghost: usize = per_rank.iter().map(|r| r.ghost_nodes).sum();
    Ok(DecompositionStats {
        cost_imbalance: imbalance(&costs),
        point_imbalance: imbalance(&counts),
        ghost_node_ratio: if owned == 0 { 0.0 } else { ghost as f64 / owned as f64 },
        per_rank,
    })
}
