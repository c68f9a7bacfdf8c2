//! The command line: `meltpoint check`, `meltpoint run`, `meltpoint study`, `meltpoint pack`,
//! `meltpoint --version`.
//!
//! PETSc's single-dash options (`-ksp_type cg`, `-log_view`) are split off before clap parses
//! the rest and go to PETSc's options database after the scene's `solver.petsc_options`.

mod check;
pub mod launch;
mod run;

use std::path::PathBuf;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

pub use crate::solver::run::{EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_STOPPED};

/// Everything that ends a command early: the library's [`crate::solver::run::Failure`], whose
/// `exit_code` is the process exit status.
pub type CliError = crate::solver::run::Failure;

#[derive(Parser, Debug)]
#[command(name = "meltpoint", about = "OTM meshfree solver for selective laser melting")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Validate a scene and print the model it builds.
    Check {
        /// Scene file (TOML).
        scene: PathBuf,
        /// Override a scene key before validation: `--set laser.power_W=30`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Run a scene (under mpirun for several ranks). SIGUSR1 or SIGTERM stop the run after
    /// a checkpoint (exit status 3).
    Run {
        /// Scene file (TOML); optional with --restart (the scene comes from the checkpoint).
        #[arg(required_unless_present = "restart")]
        scene: Option<PathBuf>,
        /// Continue from a checkpoint (`DIR/checkpoints/latest.h5` or `chk_NNNNNN.h5`).
        #[arg(long, value_name = "FILE", conflicts_with = "scene")]
        restart: Option<PathBuf>,
        /// Output directory (summary.json, fields, checkpoints).
        #[arg(long, default_value = "runs/out")]
        out: PathBuf,
        /// Override a scene key before validation: `--set time.dt_s=1e-8`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Sweep speed/accuracy knobs: run every case, write study.csv, study.json and plots.
    Study(crate::study::StudyArgs),
    /// Pack a powder layer (built-in or LIGGGHTS DEM): spheres.csv for a scene's
    /// geometry.spheres_file, with density and coordination in packing.json.
    Pack(crate::pack::PackArgs),
}

/// `meltpoint --version`: version, git hash, and the native libraries built against.
pub(crate) fn version_line() -> String {
    crate::diagnostics::summary::version_line()
}

/// Split PETSc options (single dash, e.g. `-ksp_type cg`, `-log_view`) from the rest.
/// A token after a PETSc option is its value unless it looks like another option.
pub fn split_petsc_args(args: &[String]) -> (Vec<String>, Vec<String>) {
    let is_petsc =
        |a: &str| a.starts_with('-') && !a.starts_with("--") && a.len() > 2 && a.parse::<f64>().is_err();
    let (mut rest, mut petsc) = (Vec::new(), Vec::new());
    let mut i = 0;
    while i < args.len() {
        let a = &args[i];
        if i > 0 && is_petsc(a) {
            petsc.push(a.clone());
            if let Some(v) = args.get(i + 1) {
                if !v.starts_with('-') || v.parse::<f64>().is_ok() {
                    petsc.push(v.clone());
                    i += 1;
                }
            }
        } else {
            rest.push(a.clone());
        }
        i += 1;
    }
    (rest, petsc)
}

/// Entry point: returns the process exit code. MPI is finalized before this returns.
pub fn main() -> i32 {
    // The stop flag's handlers go in first (a SIGUSR1 before them would kill the process) and
    // again after MPI and PETSc start (so that they win).
    crate::solver::run::install_stop_handlers();
    let args: Vec<String> = std::env::args().collect();
    let (rest, petsc_args) = split_petsc_args(&args);
    let parsed = Cli::command()
        .version(version_line())
        .try_get_matches_from(&rest)
        .and_then(|m| Cli::from_arg_matches(&m));
    let cli = match parsed {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { EXIT_BAD_INPUT } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    // A study only launches `meltpoint run` subprocesses: it must not be an MPI process itself.
    if let Command::Study(args) = &cli.command {
        return crate::study::main(args, &petsc_args);
    }
    // Packing runs LIGGGHTS as a subprocess (its own MPI singleton): no MPI here either.
    if let Command::Pack(args) = &cli.command {
        return crate::pack::main(args);
    }
    // Before MPI_Init: ROMIO, not OMPIO (whose shared-file-pointer semaphores hang a later open after a crash).
    meltpoint_io::select_mpi_io_component();
    // Before MPI_Init too: a rank waiting for a message yields its core (a shared machine).
    launch::prefer_yield_when_idle();
    let Some(universe) = mpi::initialize_with_threading(mpi::Threading::Funneled).map(|(u, _)| u) else {
        eprintln!("error: MPI could not be initialized");
        return EXIT_FAILURE;
    };
    let world = universe.world();
    use mpi::traits::Communicator;
    launch::size_thread_pool(&world);
    let rank = world.rank();
    let result = match cli.command {
        Command::Check { scene, set } => check::run(&world, &scene, &set),
        Command::Run { scene, restart, out, set } => {
            let input = match (&restart, &scene) {
                (Some(r), _) => run::Input::Restart(r),
                (None, Some(s)) => run::Input::Scene(s),
                (None, None) => run::Input::Missing,
            };
            run::run(&world, input, &out, &set, &petsc_args)
        }
        Command::Study(_) | Command::Pack(_) => unreachable!("dispatched before MPI initialization"),
    };
    let code = match result {
        Ok(()) => 0,
        Err(CliError::Stopped(msg)) => {
            if rank == 0 {
                eprintln!("stopped: {msg}");
            }
            EXIT_STOPPED
        }
        Err(e) => {
            if rank == 0 {
                eprintln!("error: {e}");
            }
            e.exit_code()
        }
    };
    drop(universe);
    code
}

#[cfg(test)]
mod tests {
    use super::split_petsc_args;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn petsc_options_are_split_with_their_values() {
        let (rest, petsc) = split_petsc_args(&s(&[
            "meltpoint",
            "run",
            "a.toml",
            "--out",
            "d",
            "-ksp_type",
            "cg",
            "-log_view",
            "-ksp_rtol",
            "1e-8",
            "--set",
            "x.y=-1",
            "-pc_type",
            "hypre",
        ]));
        assert_eq!(rest, s(&["meltpoint", "run", "a.toml", "--out", "d", "--set", "x.y=-1"]));
        assert_eq!(petsc, s(&["-ksp_type", "cg", "-log_view", "-ksp_rtol", "1e-8", "-pc_type", "hypre"]));
    }

    #[test]
    fn short_clap_flags_stay_with_clap() {
        let (rest, petsc) = split_petsc_args(&s(&["meltpoint", "-V"]));
        assert_eq!(rest, s(&["meltpoint", "-V"]));
        assert!(petsc.is_empty());
    }
}
