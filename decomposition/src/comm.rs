//! Small collective helpers on rsmpi: failure agreement, all-to-all-v and all-gather-v of
//! plain vectors. Private to the crate; every function is collective over `comm`.

use mpi::collective::SystemOperation;
use mpi::datatype::{Equivalence, Partition, PartitionMut};
use mpi::traits::*;
use mpi::Count;

use crate::error::{DecompError, Result};

/// Makes a local outcome collective: if any rank failed, every rank returns an error (its own,
/// or [`DecompError::RemoteFailure`]).
pub(crate) fn agree<C: Communicator, T>(comm: &C, local: Result<T>) -> Result<T> {
    let mine = i32::from(local.is_err());
    let mut any = 0i32;
    comm.all_reduce_into(&mine, &mut any, SystemOperation::max());
    match local {
        Err(e) => Err(e),
        Ok(_) if any != 0 => Err(DecompError::RemoteFailure),
        Ok(v) => Ok(v),
    }
}

/// A vector holding `len` defaults whose data pointer is a real allocation even when empty.
///
/// OpenMPI's `MPI_IN_PLACE` is `(void*)1`, exactly the dangling pointer of an empty `Vec<u8>`:
/// passing an unallocated empty buffer to a collective would be read as "in place"
/// (`MPI_ERR_ARG` in `MPI_Alltoallv`, silent misbehaviour in `MPI_Allgatherv`).
pub(crate) fn allocated<T: Copy + Default>(len: usize) -> Vec<T> {
    let mut v = Vec::with_capacity(len.max(1));
    v.resize(len, T::default());
    v
}

/// Copies `s` into an always-allocated vector (see [`allocated`]).
pub(crate) fn allocated_copy<T: Copy + Default>(s: &[T]) -> Vec<T> {
    let mut v = Vec::with_capacity(s.len().max(1));
    v.extend_from_slice(s);
    v
}

/// Converts a length to an MPI count.
pub(crate) fn count(len: usize) -> Result<Count> {
    Count::try_from(len).map_err(|_| DecompError::MessageTooLarge { len })
}

fn displacements(counts: &[Count]) -> Result<Vec<Count>> {
    let mut displs = Vec::with_capacity(counts.len());
    let mut acc: usize = 0;
    for &c in counts {
        displs.push(count(acc)?);
        acc += c as usize;
    }
    count(acc)?;
    Ok(displs)
}

/// Personalized all-to-all: `sends[q]` goes to rank `q`; returns what every rank sent here,
/// indexed by source rank. `sends.len()` must equal the communicator size.
pub(crate) fn exchange<C, T>(comm: &C, sends: &[Vec<T>]) -> Result<Vec<Vec<T>>>
where
    C: Communicator,
    T: Equivalence + Copy + Default,
{
    let size = comm.size() as usize;
    let local = (|| {
        crate::error::check_len("exchange destinations", size, sends.len())?;
        let counts: Vec<Count> = sends.iter().map(|v| count(v.len())).collect::<Result<_>>()?;
        displacements(&counts)?;
        Ok(counts)
    })();
    let send_counts = agree(comm, local)?;
    let mut recv_counts: Vec<Count> = vec![0; size];
    comm.all_to_all_into(&send_counts[..], &mut recv_counts[..]);
    let total_recv: usize = recv_counts.iter().map(|&c| c as usize).sum();
    let recv_displs = agree(comm, displacements(&recv_counts))?;
    let send_displs = displacements(&send_counts)?;
    let mut flat: Vec<T> = allocated(0);
    for v in sends {
        flat.extend_from_slice(v);
    }
    let mut buf: Vec<T> = allocated(total_recv);
    {
        let sp = Partition::new(&flat[..], &send_counts[..], &send_displs[..]);
        let mut rp = PartitionMut::new(&mut buf[..], &recv_counts[..], &recv_displs[..]);
        comm.all_to_all_varcount_into(&sp, &mut rp);
    }
    let mut out = Vec::with_capacity(size);
    let mut at = 0usize;
    for &c in &recv_counts {
        out.push(buf[at..at + c as usize].to_vec());
        at += c as usize;
    }
    Ok(out)
}

/// All-gather of variable-length vectors, concatenated in rank order.
pub(crate) fn gather_all<C, T>(comm: &C, mine: &[T]) -> Result<Vec<T>>
where
    C: Communicator,
    T: Equivalence + Copy + Default,
{
    let size = comm.size() as usize;
    let my_count = agree(comm, count(mine.len()))?;
    let mut counts: Vec<Count> = vec![0; size];
    comm.all_gather_into(&my_count, &mut counts[..]);
    let displs = agree(comm, displacements(&counts))?;
    let total: usize = counts.iter().map(|&c| c as usize).sum();
    let mut buf: Vec<T> = allocated(total);
    let mine = allocated_copy(mine);
    {
        let mut rp = PartitionMut::new(&mut buf[..], &counts[..], &displs[..]);
        comm.all_gather_varcount_into(&mine[..], &mut rp);
    }
    Ok(buf)
}

/// All-gather of one value per rank.
pub(crate) fn gather_one<C, T>(comm: &C, mine: T) -> Vec<T>
where
    C: Communicator,
    T: Equivalence + Copy + Default,
{
    let mut out = vec![T::default(); comm.size() as usize];
    comm.all_gather_into(&mine, &mut out[..]);
    out
}
