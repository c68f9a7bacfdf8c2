//! Halo exchange over a neighbour plan with non-blocking point-to-point messages.
//!
//! Local arrays follow a [`Layout`](crate::Layout): entry `i` occupies
//! `data[i * width..(i + 1) * width]`, owned entries first, then ghosts.
//!
//! # Determinism of `reverse_add`
//!
//! The owner keeps its own partial sum (accumulated by the caller in local gid order) and then
//! adds the ghost contributions neighbour by neighbour in ascending rank order, each
//! neighbour's values in its gid-sorted slot order. All messages are received before any
//! addition, so the floating-point result does not depend on message arrival order: the same
//! rank count gives bit-identical sums on every run. Across rank counts the sum of a node's
//! influence domain is re-associated (partial sums per rank), so one rank and `P` ranks agree
//! to round-off — each nodal value is a sum of `n` terms of mostly one sign, with relative
//! error bounded by about `n * eps` — not bitwise; the solver's 1e-10 relative tolerance
//! covers this with many orders of magnitude to spare.

use mpi::datatype::Equivalence;
use mpi::traits::*;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::{DecompError, Result};

const TAG_FORWARD: i32 = 7101;
const TAG_REVERSE: i32 = 7102;
const TAG_SIZES: i32 = 7103;
const TAG_BYTES: i32 = 7104;

/// Exchange lists with one neighbour rank.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Neighbour {
    /// The neighbour's rank.
    pub rank: usize,
    /// Local indices of owned entries whose values this rank sends to `rank` (ascending gid).
    pub send: Vec<usize>,
    /// Local ghost slots this rank receives from `rank` (ascending gid; `rank` owns them).
    pub recv: Vec<usize>,
}

/// Who sends what to whom in a halo exchange of one entity kind; built by
/// [`build_ghosts`](crate::build_ghosts). Neighbours are sorted by rank; for every pair of
/// ranks `q`'s send list to `r` and `r`'s receive list from `q` name the same gids in the
/// same (ascending) order.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct HaloPlan {
    pub(crate) n_local: usize,
    pub(crate) neighbours: Vec<Neighbour>,
}

/// What [`reverse_add`] leaves in the ghost entries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GhostsAfter {
    /// Ghost entries are set to zero (ready for the next accumulation).
    Zero,
    /// Ghost entries receive the owners' summed values (a forward exchange follows).
    Refresh,
}

impl HaloPlan {
    /// A plan with no neighbours over `n_local` entries (one rank).
    pub fn empty(n_local: usize) -> Self {
        Self { n_local, neighbours: Vec::new() }
    }

    /// Local entries (owned + ghost) the plan's arrays have.
    pub fn n_local(&self) -> usize {
        self.n_local
    }

    /// Neighbours in ascending rank order.
    pub fn neighbours(&self) -> &[Neighbour] {
        &self.neighbours
    }

    /// Total values sent and received per unit width (for statistics).
    pub fn volume(&self) -> (usize, usize) {
        let s = self.neighbours.iter().map(|n| n.send.len()).sum();
        let r = self.neighbours.iter().map(|n| n.recv.len()).sum();
        (s, r)
    }

    fn check<T>(&self, data: &[T], width: usize) -> Result<()> {
        let expected = self.n_local * width;
        if data.len() != expected || width == 0 {
            return Err(DecompError::DataLength { got: data.len(), expected, n_local: self.n_local, width });
        }
        Ok(())
    }
}

/// Posts all sends and receives non-blocking, then waits for all of them.
fn post_and_wait<C, T>(comm: &C, tag: i32, out: &[(usize, Vec<T>)], inc: &mut [(usize, Vec<T>)])
where
    C: Communicator,
    T: Equivalence,
{
    mpi::request::scope(|scope| {
        let mut reqs = Vec::with_capacity(out.len() + inc.len());
        for (rank, buf) in inc.iter_mut() {
            let p = comm.process_at_rank(*rank as i32);
            reqs.push(p.immediate_receive_into_with_tag(scope, &mut buf[..], tag));
        }
        for (rank, buf) in out {
            let p = comm.process_at_rank(*rank as i32);
            reqs.push(p.immediate_send_with_tag(scope, &buf[..], tag));
        }
        for r in reqs {
            r.wait();
        }
    });
}

/// Owner → ghost copies: every ghost entry receives its owner's `width` values.
/// Collective over the ranks of the plan (each must call it with the same `width`).
pub fn forward<C, T>(comm: &C, plan: &HaloPlan, data: &mut [T], width: usize) -> Result<()>
where
    C: Communicator,
    T: Equivalence + Copy + Default,
{
    plan.check(data, width)?;
    let mut out = Vec::new();
    let mut inc = Vec::new();
    for n in &plan.neighbours {
        if !n.send.is_empty() {
            let mut buf = Vec::with_capacity(n.send.len() * width);
            for &i in &n.send {
                buf.extend_from_slice(&data[i * width..(i + 1) * width]);
            }
            out.push((n.rank, buf));
        }
        if !n.recv.is_empty() {
            inc.push((n.rank, vec![T::default(); n.recv.len() * width]));
        }
    }
    post_and_wait(comm, TAG_FORWARD, &out, &mut inc);
    let recv_lists = plan.neighbours.iter().filter(|n| !n.recv.is_empty());
    for (n, (_, buf)) in recv_lists.zip(&inc) {
        for (k, &slot) in n.recv.iter().enumerate() {
            data[slot * width..(slot + 1) * width].copy_from_slice(&buf[k * width..(k + 1) * width]);
        }
    }
    Ok(())
}

/// Ghost → owner accumulation: every ghost entry's `width` values are added to its owner's
/// entry (deterministic order, see the module documentation); the ghosts are then zeroed or
/// refreshed with the summed owner values.
pub fn reverse_add<C>(
    comm: &C,
    plan: &HaloPlan,
    data: &mut [f64],
    width: usize,
    then: GhostsAfter,
) -> Result<()>
where
    C: Communicator,
{
    plan.check(data, width)?;
    let mut out = Vec::new();
    let mut inc = Vec::new();
    for n in &plan.neighbours {
        if !n.recv.is_empty() {
            let mut buf = Vec::with_capacity(n.recv.len() * width);
            for &i in &n.recv {
                buf.extend_from_slice(&data[i * width..(i + 1) * width]);
            }
            out.push((n.rank, buf));
        }
        if !n.send.is_empty() {
            inc.push((n.rank, vec![0.0f64; n.send.len() * width]));
        }
    }
    post_and_wait(comm, TAG_REVERSE, &out, &mut inc);
    // Ascending neighbour rank, then ascending gid within a neighbour.
    let send_lists = plan.neighbours.iter().filter(|n| !n.send.is_empty());
    for (n, (_, buf)) in send_lists.zip(&inc) {
        for (k, &i) in n.send.iter().enumerate() {
            for c in 0..width {
                data[i * width + c] += buf[k * width + c];
            }
        }
    }
    match then {
        GhostsAfter::Zero => {
            for n in &plan.neighbours {
                for &i in &n.recv {
                    data[i * width..(i + 1) * width].fill(0.0);
                }
            }
            Ok(())
        }
        GhostsAfter::Refresh => forward(comm, plan, data, width),
    }
}

/// Owner → ghost copies of arbitrary serializable values (e.g. a point's support list or its
/// history record), one value per local entry. Two non-blocking rounds: byte counts, then
/// bincode-encoded bytes.
pub fn forward_serialized<C, T>(comm: &C, plan: &HaloPlan, data: &mut [T]) -> Result<()>
where
    C: Communicator,
    T: Serialize + DeserializeOwned,
{
    plan.check(data, 1)?;
    let mut payloads = Vec::new();
    let mut failed = None;
    for n in plan.neighbours.iter().filter(|n| !n.send.is_empty()) {
        let vals: Vec<&T> = n.send.iter().map(|&i| &data[i]).collect();
        // On failure an empty message still goes out so no neighbour waits forever; the
        // receiver then fails to decode it and reports the error too.
        let bytes = bincode::serialize(&vals).unwrap_or_else(|e| {
            failed = Some(DecompError::Serialization(e.to_string()));
            crate::comm::allocated(0)
        });
        payloads.push((n.rank, bytes));
    }
    let sizes_out: Vec<(usize, Vec<u64>)> =
        payloads.iter().map(|(r, b)| (*r, vec![b.len() as u64])).collect();
    let mut sizes_in: Vec<(usize, Vec<u64>)> =
        plan.neighbours.iter().filter(|n| !n.recv.is_empty()).map(|n| (n.rank, vec![0u64])).collect();
    post_and_wait(comm, TAG_SIZES, &sizes_out, &mut sizes_in);
    let mut inc: Vec<(usize, Vec<u8>)> =
        sizes_in.iter().map(|(r, s)| (*r, crate::comm::allocated(s[0] as usize))).collect();
    post_and_wait(comm, TAG_BYTES, &payloads, &mut inc);
    if let Some(e) = failed {
        return Err(e);
    }
    let recv_lists = plan.neighbours.iter().filter(|n| !n.recv.is_empty());
    for (n, (_, bytes)) in recv_lists.zip(&inc) {
        let vals: Vec<T> =
            bincode::deserialize(bytes).map_err(|e| DecompError::Serialization(e.to_string()))?;
        if vals.len() != n.recv.len() {
            return Err(DecompError::LengthMismatch {
                what: "serialized halo values",
                expected: n.recv.len(),
                got: vals.len(),
            });
        }
        for (v, &slot) in vals.into_iter().zip(&n.recv) {
            data[slot] = v;
        }
    }
    Ok(())
}
