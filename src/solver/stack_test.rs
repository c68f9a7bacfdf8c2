//! The stack test: a distributed solve through the PETSc safe layer (and, with the `io`
//! crate, a collective HDF5 round-trip), checked against known answers.
//!
//! The linear system is the 1D Dirichlet Poisson matrix tridiag(−1, 2, −1) of size n, rows
//! split contiguously over ranks, with the right-hand side b = A x* for a known x*; the
//! solution must come back as x* to the KSP tolerance times the condition number.

use mpi::traits::*;
use serde::Serialize;

use crate::petsc::{Ksp, KspOutcome, Mat, MatKind, Petsc, PetscError, Vector};

/// What the stack test measured.
#[derive(Debug, Clone, Serialize)]
pub struct StackReport {
    /// Global unknowns.
    pub unknowns: usize,
    /// KSP type used (from the options database).
    pub ksp_type: String,
    /// PC type used.
    pub pc_type: String,
    /// Krylov iterations.
    pub iterations: usize,
    /// ‖x − x*‖₂ / ‖x*‖₂.
    pub relative_error: f64,
    /// Mallocs during assembly (0 with exact preallocation).
    pub assembly_mallocs: u64,
    /// PETSc's converged reason.
    pub reason: i32,
}

/// Rows `[lo, hi)` owned by `rank` when `n` rows are split contiguously over `size` ranks.
pub fn block_range(n: usize, rank: usize, size: usize) -> (usize, usize) {
    let base = n / size;
    let extra = n % size;
    let lo = rank * base + rank.min(extra);
    (lo, lo + base + usize::from(rank < extra))
}

/// The known solution x*_i.
fn exact(i: usize, n: usize) -> f64 {
    let s = (i + 1) as f64 / (n + 1) as f64;
    (std::f64::consts::PI * s).sin() + 0.25 * s
}

/// Assemble, solve and check. Errors are PETSc failures; a wrong answer is reported in the
/// returned numbers and judged by the caller.
pub fn run<C: Communicator + AsRaw<Raw = mpi::ffi::MPI_Comm>>(
    petsc: &Petsc,
    comm: &C,
    n: usize,
) -> Result<StackReport, PetscError> {
    let (lo, hi) = block_range(n, comm.rank() as usize, comm.size() as usize);
    let local = hi - lo;
    let cols = |i: usize| (i.saturating_sub(1)..(i + 2).min(n)).collect::<Vec<_>>();
    let d_nnz: Vec<usize> =
        (lo..hi).map(|i| cols(i).iter().filter(|&&j| j >= lo && j < hi).count()).collect();
    let o_nnz: Vec<usize> = (lo..hi).map(|i| cols(i).len()).zip(&d_nnz).map(|(a, d)| a - d).collect();
    let mut a = Mat::new_square(petsc, comm, MatKind::Aij, local, &d_nnz, &o_nnz)?;
    for i in lo..hi {
        let c = cols(i);
        let vals: Vec<f64> = c.iter().map(|&j| if j == i { 2.0 } else { -1.0 }).collect();
        let ci: Vec<i32> = c.iter().map(|&j| j as i32).collect();
        a.add_values(&[i as i32], &ci, &vals)?;
    }
    a.assemble()?;
    let mallocs = a.assembly_mallocs()?;

    let xs: Vec<f64> = (lo..hi).map(|i| exact(i, n)).collect();
    let b_local: Vec<f64> = (lo..hi)
        .map(|i| {
            let l = if i > 0 { exact(i - 1, n) } else { 0.0 };
            let r = if i + 1 < n { exact(i + 1, n) } else { 0.0 };
            2.0 * exact(i, n) - l - r
        })
        .collect();
    let mut b = Vector::new(petsc, comm, local)?;
    b.set_local(&b_local)?;
    let mut x = b.duplicate()?;
    let mut ksp = Ksp::new(petsc, comm, &a, "")?;
    ksp.set_tolerances(1e-12, 1e-50, 100_000)?;
    let outcome = ksp.solve(&b, &mut x)?;
    let (ksp_type, pc_type) = ksp.types()?;
    let got = x.to_local()?;
    let mut xstar = b.duplicate()?;
    xstar.set_local(&xs)?;
    let diff: Vec<f64> = got.iter().zip(&xs).map(|(g, e)| g - e).collect();
    let mut dv = b.duplicate()?;
    dv.set_local(&diff)?;
    let relative_error = dv.norm2()? / xstar.norm2()?;
    let (iterations, reason) = match outcome {
        KspOutcome::Converged { iterations, reason, .. } => (iterations, reason),
        KspOutcome::Diverged { iterations, reason } => (iterations, reason),
    };
    Ok(StackReport {
        unknowns: n,
        ksp_type,
        pc_type,
        iterations,
        relative_error,
        assembly_mallocs: mallocs,
        reason,
    })
}

/// The same check on a block-size-4 BAIJ matrix (the layout of `ux uy uz θ`): block row i
/// couples to blocks i−1, i, i+1 with the 4×4 blocks 2B and −B, B = I + 0.1·(ones − I)
/// (symmetric positive definite), b = A x*, solved with KSP.
pub fn run_baij<C: Communicator + AsRaw<Raw = mpi::ffi::MPI_Comm>>(
    petsc: &Petsc,
    comm: &C,
    n_blocks: usize,
) -> Result<StackReport, PetscError> {
    const BS: usize = 4;
    let (lo, hi) = block_range(n_blocks, comm.rank() as usize, comm.size() as usize);
    let cols = |i: usize| (i.saturating_sub(1)..(i + 2).min(n_blocks)).collect::<Vec<_>>();
    let d_nnz: Vec<usize> =
        (lo..hi).map(|i| cols(i).iter().filter(|&&j| j >= lo && j < hi).count()).collect();
    let o_nnz: Vec<usize> = (lo..hi).map(|i| cols(i).len()).zip(&d_nnz).map(|(a, d)| a - d).collect();
    let mut a = Mat::new_square(petsc, comm, MatKind::Baij(BS), hi - lo, &d_nnz, &o_nnz)?;
    let b_entry = |r: usize, c: usize| if r == c { 1.0 } else { 0.1 };
    let x_exact = |g: usize| exact(g, BS * n_blocks);
    let mut b_local = vec![0.0; BS * (hi - lo)];
    for i in lo..hi {
        for j in cols(i) {
            let f = if i == j { 2.0 } else { -1.0 };
            let rows: Vec<i32> = (0..BS).map(|r| (BS * i + r) as i32).collect();
            let cs: Vec<i32> = (0..BS).map(|c| (BS * j + c) as i32).collect();
            let mut vals = Vec::with_capacity(BS * BS);
            for r in 0..BS {
                for c in 0..BS {
                    let v = f * b_entry(r, c);
                    vals.push(v);
                    b_local[BS * (i - lo) + r] += v * x_exact(BS * j + c);
                }
            }
            a.add_values(&rows, &cs, &vals)?;
        }
    }
    a.assemble()?;
    let mallocs = a.assembly_mallocs()?;
    let mut b = Vector::new(petsc, comm, BS * (hi - lo))?;
    b.set_local(&b_local)?;
    let mut x = b.duplicate()?;
    let mut ksp = Ksp::new(petsc, comm, &a, "baij_")?;
    ksp.set_tolerances(1e-12, 1e-50, 100_000)?;
    let outcome = ksp.solve(&b, &mut x)?;
    let (ksp_type, pc_type) = ksp.types()?;
    let got = x.to_local()?;
    let xs: Vec<f64> = (BS * lo..BS * hi).map(x_exact).collect();
    let mut dv = b.duplicate()?;
    dv.set_local(&got.iter().zip(&xs).map(|(g, e)| g - e).collect::<Vec<_>>())?;
    let mut xv = b.duplicate()?;
    xv.set_local(&xs)?;
    let relative_error = dv.norm2()? / xv.norm2()?;
    let (iterations, reason) = match outcome {
        KspOutcome::Converged { iterations, reason, .. } | KspOutcome::Diverged { iterations, reason } => {
            (iterations, reason)
        }
    };
    Ok(StackReport {
        unknowns: BS * n_blocks,
        ksp_type,
        pc_type,
        iterations,
        relative_error,
        assembly_mallocs: mallocs,
        reason,
    })
}

/// Write a distributed dataset collectively (row g holds `sqrt(g) + 0.5 g`), read back each
/// rank's own rows and, on every rank, the whole dataset; return the largest deviation from
/// the expected values (0 when the round-trip is exact).
pub fn hdf5_roundtrip<C: Communicator>(
    comm: &C,
    dir: &std::path::Path,
    rows: usize,
) -> Result<f64, meltpoint_io::IoError> {
    let (lo, hi) = block_range(rows, comm.rank() as usize, comm.size() as usize);
    let value = |g: usize| (g as f64).sqrt() + 0.5 * g as f64;
    let local: Vec<f64> = (lo..hi).map(value).collect();
    if comm.rank() == 0 {
        std::fs::create_dir_all(dir).map_err(|e| meltpoint_io::IoError::Fs {
            path: dir.to_path_buf(),
            op: "create output directory",
            source: e,
        })?;
    }
    comm.barrier();
    let path = dir.join("stack_test.h5");
    let mut f = meltpoint_io::ParFile::create(comm, &path)?;
    f.write_column("stack/values", 1, &local)?;
    f.close()?;
    let mut f = meltpoint_io::ParFile::open(comm, &path)?;
    let own: Vec<f64> = f.read_rows("stack/values", lo as u64..hi as u64)?;
    let all: Vec<f64> = f.read_all("stack/values")?;
    f.verify_all()?;
    f.close()?;
    let mut err: f64 = 0.0;
    for (k, v) in own.iter().enumerate() {
        err = err.max((v - value(lo + k)).abs());
    }
    if all.len() != rows {
        err = f64::INFINITY;
    }
    for (g, v) in all.iter().enumerate() {
        err = err.max((v - value(g)).abs());
    }
    Ok(err)
}

#[cfg(test)]
mod tests {
    use super::block_range;

    #[test]
    fn block_ranges_tile_the_rows() {
        for n in [0usize, 1, 7, 10] {
            for size in 1..5 {
                let mut next = 0;
                for r in 0..size {
                    let (lo, hi) = block_range(n, r, size);
                    assert_eq!(lo, next);
                    assert!(hi - lo <= n / size + 1);
                    next = hi;
                }
                assert_eq!(next, n);
            }
        }
    }
}
