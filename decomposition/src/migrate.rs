//! Migration of entities (points, nodes, rays) to the rank whose part contains them, and
//! cost-driven repartitioning.

use mpi::traits::Communicator;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::comm::{agree, exchange, gather_all, gather_one};
use crate::error::{check_positions, DecompError, Result};
use crate::partition::{Partition, Placement, Weighted};

/// Default imbalance threshold of [`rebalance`]: repartition when `max/avg - 1 > 0.10`.
pub const DEFAULT_IMBALANCE_THRESHOLD: f64 = 0.10;

/// One entity with its opaque payload, as it travels between ranks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Entity<T> {
    /// Stable global id.
    pub gid: u64,
    /// Current position (decides the owner).
    pub position: [f64; 3],
    /// Deterministic cost weight (used by [`rebalance`]).
    pub weight: f64,
    /// Everything else the solver keeps for the entity (mass, history, support, ...).
    pub payload: T,
}

/// Counts of one migration on this rank.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct MigrationCounts {
    /// Entities that left this rank.
    pub sent: usize,
    /// Entities that arrived on this rank.
    pub received: usize,
    /// Entities held after the migration.
    pub held: usize,
}

/// Collective: sends every entity to `partition.owner(position, gid, placement)` with its
/// payload (bincode). Returns the entities now owned here, sorted by gid. Counts are
/// conserved exactly (every entity goes to exactly one rank); duplicate gids are an error.
pub fn migrate<C, T>(
    comm: &C,
    partition: &Partition,
    items: Vec<Entity<T>>,
    placement: Placement,
) -> Result<(Vec<Entity<T>>, MigrationCounts)>
where
    C: Communicator,
    T: Serialize + DeserializeOwned,
{
    let size = comm.size() as usize;
    let me = comm.rank() as usize;
    let check = (|| {
        if partition.n_parts() != size {
            return Err(DecompError::LengthMismatch {
                what: "partition parts vs ranks",
                expected: size,
                got: partition.n_parts(),
            });
        }
        for e in &items {
            check_positions(&[e.gid], &[e.position])?;
        }
        Ok(())
    })();
    agree(comm, check)?;
    let mut staying = Vec::new();
    let mut leaving: Vec<Vec<Entity<T>>> = (0..size).map(|_| Vec::new()).collect();
    for e in items {
        let q = partition.owner(&e.position, e.gid, placement);
        if q == me {
            staying.push(e);
        } else {
            leaving[q].push(e);
        }
    }
    let sent = leaving.iter().map(Vec::len).sum();
    let mut failed = None;
    let bytes: Vec<Vec<u8>> = leaving
        .iter()
        .map(|v| {
            if v.is_empty() {
                return Vec::new();
            }
            bincode::serialize(v).unwrap_or_else(|e| {
                failed.get_or_insert(DecompError::Serialization(e.to_string()));
                Vec::new()
            })
        })
        .collect();
    agree(comm, failed.map_or(Ok(()), Err))?;
    drop(leaving);
    let incoming = exchange(comm, &bytes)?;
    let mut received = 0;
    let decoded = (|| {
        for buf in incoming.iter().filter(|b| !b.is_empty()) {
            let v: Vec<Entity<T>> =
                bincode::deserialize(buf).map_err(|e| DecompError::Serialization(e.to_string()))?;
            received += v.len();
            staying.extend(v);
        }
        staying.sort_by_key(|e| e.gid);
        if let Some(w) = staying.windows(2).find(|w| w[0].gid == w[1].gid) {
            return Err(DecompError::DuplicateId { what: "migrated entities", gid: w[0].gid });
        }
        Ok(())
    })();
    agree(comm, decoded)?;
    let held = staying.len();
    Ok((staying, MigrationCounts { sent, received, held }))
}

/// Cost imbalance `max/avg - 1` of per-rank costs (0 when all costs are zero).
pub fn imbalance(costs: &[f64]) -> f64 {
    if costs.is_empty() {
        return 0.0;
    }
    let total: f64 = costs.iter().fold(0.0, |acc, c| acc + c);
    let avg = total / costs.len() as f64;
    if avg <= 0.0 {
        return 0.0;
    }
    let max = costs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    max / avg - 1.0
}

/// Collective: per-rank cost (sum of weights in gid order) gathered to every rank.
pub fn rank_costs<C: Communicator, T>(comm: &C, items: &[Entity<T>]) -> Vec<f64> {
    let mut sorted: Vec<(u64, f64)> = items.iter().map(|e| (e.gid, e.weight)).collect();
    sorted.sort_unstable_by_key(|e| e.0);
    let mine: f64 = sorted.iter().fold(0.0, |acc, e| acc + e.1);
    gather_one(comm, mine)
}

/// Collective: per-part cost if `items` were owned according to `partition`; every rank's
/// per-part sums (gid order) are gathered and added in rank order, so the result is identical
/// on every rank.
fn predicted_costs<C: Communicator, T>(
    comm: &C,
    partition: &Partition,
    items: &[Entity<T>],
    placement: Placement,
) -> Result<Vec<f64>> {
    let n = partition.n_parts();
    let mut sorted: Vec<(u64, usize)> = items.iter().enumerate().map(|(i, e)| (e.gid, i)).collect();
    sorted.sort_unstable();
    let mut mine = vec![0.0f64; n];
    for &(_, i) in &sorted {
        let e = &items[i];
        mine[partition.owner(&e.position, e.gid, placement)] += e.weight;
    }
    let all = gather_all(comm, &mine)?;
    let mut total = vec![0.0f64; n];
    for chunk in all.chunks_exact(n) {
        for (t, c) in total.iter_mut().zip(chunk) {
            *t += c;
        }
    }
    Ok(total)
}

/// What [`rebalance`] did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RebalanceReport {
    /// Imbalance of the ownership the call started from.
    pub imbalance_before: f64,
    /// Imbalance after the call.
    pub imbalance_after: f64,
    /// True when a new partition was computed (nodes must then migrate with it too, and
    /// ghost layers be rebuilt).
    pub repartitioned: bool,
    /// Migration counts on this rank.
    pub counts: MigrationCounts,
}

/// Collective: if the cost imbalance of the current ownership exceeds `threshold`
/// (e.g. [`DEFAULT_IMBALANCE_THRESHOLD`]), computes a new partition by RCB over the entities'
/// positions and weights and adopts it when it lowers the imbalance; in every case migrates
/// the entities to their owners under the (possibly new) partition. The decision is the same
/// on every rank (from gathered costs, summed in rank order).
pub fn rebalance<C, T>(
    comm: &C,
    partition: &mut Partition,
    items: Vec<Entity<T>>,
    placement: Placement,
    threshold: f64,
) -> Result<(Vec<Entity<T>>, RebalanceReport)>
where
    C: Communicator,
    T: Serialize + DeserializeOwned,
{
    let bad = if threshold.is_finite() && threshold >= 0.0 {
        Ok(())
    } else {
        Err(DecompError::BadParameter {
            what: "imbalance threshold",
            value: threshold,
            why: "must be finite and >= 0",
        })
    };
    agree(comm, bad)?;
    let before = imbalance(&rank_costs(comm, &items));
    let mut repartitioned = false;
    if before > threshold {
        let w: Vec<Weighted> =
            items.iter().map(|e| Weighted { gid: e.gid, position: e.position, weight: e.weight }).collect();
        let candidate = Partition::compute(comm, &w)?;
        // Adopt the candidate only if it actually lowers the imbalance (a cloud with fewer
        // points than ranks, or one very heavy point, cannot be balanced).
        let predicted = imbalance(&predicted_costs(comm, &candidate, &items, placement)?);
        if predicted < before {
            *partition = candidate;
            repartitioned = true;
        }
    }
    let (items, counts) = migrate(comm, partition, items, placement)?;
    let after = imbalance(&rank_costs(comm, &items));
    Ok((items, RebalanceReport { imbalance_before: before, imbalance_after: after, repartitioned, counts }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn imbalance_is_max_over_avg_minus_one() {
        assert_eq!(imbalance(&[1.0, 1.0]), 0.0);
        assert!((imbalance(&[3.0, 1.0]) - 0.5).abs() < 1e-15);
        assert_eq!(imbalance(&[0.0, 0.0]), 0.0);
        assert_eq!(imbalance(&[]), 0.0);
    }
}
