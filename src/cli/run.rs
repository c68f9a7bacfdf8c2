//! `meltpoint run SCENE --out DIR [--set k=v]... [PETSc options]` and
//! `meltpoint run --restart DIR/checkpoints/latest.h5 --out DIR [--set k=v]...`: the run
//! itself is [`crate::solver::run::execute`]; this maps its outcome to the CLI's errors
//! (and so to exit statuses).

use std::path::Path;

use mpi::traits::*;

use super::CliError;
pub use crate::solver::run::Input;
use crate::solver::run::{execute, Outcome};

/// Run a scene or continue a checkpoint (collective over `world`).
pub fn run<C>(
    world: &C,
    input: Input<'_>,
    out: &Path,
    set: &[String],
    petsc_cli: &[String],
) -> Result<(), CliError>
where
    C: Communicator + AsRaw<Raw = mpi::ffi::MPI_Comm>,
{
    match execute(world, input, out, set, petsc_cli)? {
        Outcome::Finished { .. } => Ok(()),
        Outcome::Stopped { message } => Err(CliError::Stopped(message)),
    }
}
