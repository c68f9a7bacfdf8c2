//! PETSc-ready numbering: contiguous global rows per rank and exact MPIAIJ preallocation.
//!
//! Rows are per node; with `d` dofs per node use block size `d` (`MatMPIBAIJ` / `MatMPISBAIJ`
//! take these counts directly) or, for scalar AIJ rows, multiply `d_nnz`/`o_nnz` by `d` and
//! number scalar row `d * row + c`.

use mpi::traits::Communicator;
use serde::{Deserialize, Serialize};

use crate::comm::{agree, exchange, gather_one};
use crate::error::{DecompError, Result};
use crate::halo::{forward, HaloPlan};
use crate::layout::Layout;

/// Global node numbering: the owned nodes of rank `r` get rows
/// `first_row..first_row + n_owned` in gid order, after all owned nodes of ranks `< r`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DofNumbering {
    /// First row owned by this rank.
    pub first_row: u64,
    /// Rows owned by this rank.
    pub n_owned: usize,
    /// Rows over all ranks.
    pub n_global: u64,
    /// Row of every local node (owned and ghost), aligned with the node layout.
    pub rows: Vec<u64>,
    gids: Vec<u64>,
    n_owned_gids: usize,
}

impl DofNumbering {
    /// Collective: numbers owned nodes contiguously per rank and forwards ghost rows.
    pub fn new<C: Communicator>(comm: &C, nodes: &Layout, plan: &HaloPlan) -> Result<Self> {
        let me = comm.rank() as usize;
        let check = if plan.n_local() == nodes.len() {
            Ok(())
        } else {
            Err(DecompError::LengthMismatch {
                what: "node plan entries",
                expected: nodes.len(),
                got: plan.n_local(),
            })
        };
        agree(comm, check)?;
        let (firsts, n_global) = row_offsets(&gather_one(comm, nodes.n_owned as u64));
        let first_row = firsts[me];
        let mut rows: Vec<u64> = (0..nodes.len() as u64).map(|i| first_row + i).collect();
        forward(comm, plan, &mut rows, 1)?;
        Ok(Self {
            first_row,
            n_owned: nodes.n_owned,
            n_global,
            rows,
            gids: nodes.global_ids.clone(),
            n_owned_gids: nodes.n_owned,
        })
    }

    /// The numbering of one rank owning nodes with gids `0..n` (rows = gids), built without
    /// any communication.
    pub fn serial(n: usize) -> Self {
        Self {
            first_row: 0,
            n_owned: n,
            n_global: n as u64,
            rows: (0..n as u64).collect(),
            gids: (0..n as u64).collect(),
            n_owned_gids: n,
        }
    }

    /// Global row of node `gid` if it is owned or a ghost here.
    pub fn row_of(&self, gid: u64) -> Option<u64> {
        let (owned, ghosts) = self.gids.split_at(self.n_owned_gids);
        if let Ok(i) = owned.binary_search(&gid) {
            return Some(self.rows[i]);
        }
        ghosts.binary_search(&gid).ok().map(|i| self.rows[self.n_owned_gids + i])
    }
}

/// Exact nonzero counts per owned node row: `d_nnz` columns owned by this rank (the diagonal
/// block, including the row itself), `o_nnz` columns owned elsewhere.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Preallocation {
    /// Diagonal-block nonzeros per owned row.
    pub d_nnz: Vec<usize>,
    /// Off-diagonal-block nonzeros per owned row.
    pub o_nnz: Vec<usize>,
}

/// Collective: exact preallocation from the supports of the owned points. Row `I` couples
/// with every node `J` that shares some point's support with `I`; the diagonal entry is
/// always counted (a node in no support gets `d_nnz = 1`). The owner of each point
/// sends the point's support (with the owner rank of each support node) to every other rank
/// owning one of its nodes, so rows get the couplings of points owned anywhere.
///
/// `nodes` must contain every support node (owned or ghost), as [`build_ghosts`] makes it.
///
/// [`build_ghosts`]: crate::build_ghosts
pub fn preallocation<C: Communicator>(
    comm: &C,
    nodes: &Layout,
    supports: &[Vec<u64>],
) -> Result<Preallocation> {
    let size = comm.size() as usize;
    let me = comm.rank() as usize;
    // Local records: support with owner ranks, flattened as [len, (gid, owner)*].
    let mut outgoing: Vec<Vec<u64>> = vec![Vec::new(); size];
    let mut local: Vec<u64> = Vec::new();
    let built = (|| {
        for sup in supports {
            let mut rec = Vec::with_capacity(1 + 2 * sup.len());
            rec.push(sup.len() as u64);
            let mut dest: Vec<usize> = Vec::new();
            for &g in sup {
                let i = nodes.local_index(g).ok_or(DecompError::NotLocal { gid: g })?;
                let q = nodes.owner_of_local(i, me).ok_or(DecompError::NotLocal { gid: g })?;
                rec.push(g);
                rec.push(q as u64);
                dest.push(q);
            }
            dest.sort_unstable();
            dest.dedup();
            for q in dest {
                if q == me {
                    local.extend_from_slice(&rec);
                } else {
                    outgoing[q].extend_from_slice(&rec);
                }
            }
        }
        Ok(())
    })();
    agree(comm, built)?;
    let incoming = exchange(comm, &outgoing)?;
    let records = std::iter::once(local.as_slice()).chain(incoming.iter().map(Vec::as_slice));
    agree(comm, count_couplings(me, nodes.owned(), records))
}

/// Counts the couplings of the owned rows (`owned`, ascending gids) from support records
/// `[len, (gid, owner rank) x len]*` (the kernel of [`preallocation`]).
fn count_couplings<'a>(
    me: usize,
    owned: &[u64],
    records: impl Iterator<Item = &'a [u64]>,
) -> Result<Preallocation> {
    let n = owned.len();
    let mut diag: Vec<Vec<u64>> = vec![Vec::new(); n];
    let mut off: Vec<Vec<u64>> = vec![Vec::new(); n];
    for buf in records {
        let mut at = 0usize;
        while at < buf.len() {
            let len = buf[at] as usize;
            let rec = buf.get(at + 1..at + 1 + 2 * len).ok_or(DecompError::LengthMismatch {
                what: "preallocation record",
                expected: 2 * len,
                got: buf.len() - at - 1,
            })?;
            at += 1 + 2 * len;
            for pair in rec.chunks_exact(2) {
                if pair[1] as usize != me {
                    continue;
                }
                let Ok(row) = owned.binary_search(&pair[0]) else {
                    return Err(DecompError::NotLocal { gid: pair[0] });
                };
                for col in rec.chunks_exact(2) {
                    if col[1] as usize == me {
                        diag[row].push(col[0]);
                    } else {
                        off[row].push(col[0]);
                    }
                }
                compact(&mut diag[row]);
                compact(&mut off[row]);
            }
        }
    }
    let count = |v: &mut Vec<u64>| {
        v.sort_unstable();
        v.dedup();
        v.len()
    };
    // A node in no support still has its diagonal entry.
    let d_nnz: Vec<usize> = diag.iter_mut().map(|v| count(v).max(1)).collect();
    let o_nnz: Vec<usize> = off.iter_mut().map(count).collect();
    Ok(Preallocation { d_nnz, o_nnz })
}

/// First global row of every rank from the owned counts (exclusive prefix sum), and the total.
pub fn row_offsets(owned_counts: &[u64]) -> (Vec<u64>, u64) {
    let mut first = Vec::with_capacity(owned_counts.len());
    let mut acc = 0u64;
    for &c in owned_counts {
        first.push(acc);
        acc += c;
    }
    (first, acc)
}

/// Keeps a row's column list from growing far beyond its distinct count.
fn compact(v: &mut Vec<u64>) {
    if v.len() > 64 && 4 * v.len() > 3 * v.capacity() {
        v.sort_unstable();
        v.dedup();
        if 2 * v.len() > v.capacity() {
            v.reserve(v.len());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_contiguous_per_rank() {
        assert_eq!(row_offsets(&[3, 0, 2, 4]), (vec![0, 3, 3, 5], 9));
        assert_eq!(row_offsets(&[]), (vec![], 0));
    }

    #[test]
    fn couplings_count_distinct_columns_by_owner() {
        // Rank 0 owns nodes 10, 20, 30; node 40 belongs to rank 1.
        // Point a: {10, 20}; point b: {20, 30, 40}; point c (owned elsewhere): {30, 40}.
        let rec = |nodes: &[(u64, u64)]| {
            let mut v = vec![nodes.len() as u64];
            for &(g, o) in nodes {
                v.extend([g, o]);
            }
            v
        };
        let mut local = rec(&[(10, 0), (20, 0)]);
        local.extend(rec(&[(20, 0), (30, 0), (40, 1)]));
        let remote = rec(&[(40, 1), (30, 0)]);
        let p = count_couplings(0, &[10, 20, 30], [local.as_slice(), remote.as_slice()].into_iter()).unwrap();
        assert_eq!(p.d_nnz, vec![2, 3, 2]); // 10:{10,20} 20:{10,20,30} 30:{20,30}
        assert_eq!(p.o_nnz, vec![0, 1, 1]); // 20:{40} 30:{40}
                                            // a node in no support keeps its diagonal
        let p = count_couplings(0, &[10, 99], std::iter::once(rec(&[(10, 0)]).as_slice())).unwrap();
        assert_eq!(p.d_nnz, vec![1, 1]);
        // truncated record, unknown owned row
        assert!(count_couplings(0, &[10], std::iter::once(&[3u64, 10, 0][..])).is_err());
        assert!(count_couplings(0, &[10], std::iter::once(rec(&[(11, 0)]).as_slice())).is_err());
    }
}
