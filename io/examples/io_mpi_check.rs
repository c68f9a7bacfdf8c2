//! Multi-rank check of meltpoint-io. Run with e.g.
//! `mpirun -n 2 target/debug/examples/io_mpi_check` (also `-n 1`, `-n 3 --oversubscribe`).
//! Prints one PASS/FAIL line per check and `io_mpi_check: N passed, M failed`; exits non-zero
//! on any failure. Set `MELTPOINT_IO_KEEP=1` to keep the scratch directory.

#[path = "../tests/common/checks.rs"]
mod checks;

use mpi::traits::*;

fn main() {
    meltpoint_io::select_mpi_io_component();
    let Some(universe) = mpi::initialize() else {
        eprintln!("io_mpi_check: MPI initialization failed");
        std::process::exit(2);
    };
    let world = universe.world();
    let dir = checks::shared_tmp_dir(&world);
    let (passed, failed) = checks::run_all(&world, &dir);
    if world.rank() == 0 {
        if failed == 0 && std::env::var_os("MELTPOINT_IO_KEEP").is_none() {
            let _ = std::fs::remove_dir_all(&dir);
        } else {
            println!("scratch files kept in {}", dir.display());
        }
        println!("io_mpi_check: {passed} passed, {failed} failed ({} ranks)", world.size());
    }
    drop(universe);
    std::process::exit(i32::from(failed > 0));
}
