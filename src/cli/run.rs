//! `meltpoint run SCENE --out DIR [--set k=v]... [PETSc options]`.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use mpi::traits::*;

use super::CliError;
use crate::diagnostics::progress::Progress;
use crate::diagnostics::stages::{format_table, Stages};
use crate::diagnostics::summary::{stage_map, Counts, Energy, Summary, Versions};
use crate::model::Model;
use crate::petsc::Petsc;
use crate::scene::SceneError;

/// Split a scene's `solver.petsc_options` string into tokens.
fn tokens(s: &str) -> Vec<String> {
    s.split_whitespace().map(str::to_owned).collect()
}

/// Run a scene. Scene options go to PETSc first, command-line options after (they win).
pub fn run<C>(
    world: &C,
    scene: &Path,
    out: &Path,
    set: &[String],
    petsc_cli: &[String],
) -> Result<(), CliError>
where
    C: Communicator + AsRaw<Raw = mpi::ffi::MPI_Comm>,
{
    let t0 = Instant::now();
    let rank = world.rank();
    let loaded = crate::scene::load(scene, set)?;
    let sc = &loaded.scene;
    let model = Model::of(sc);
    let mut opts = tokens(&sc.solver.petsc_options);
    opts.extend(petsc_cli.iter().cloned());
    let petsc = Petsc::init(world, &opts)?;
    let mut stages = Stages::new().with_petsc(&petsc)?;
    if rank == 0 {
        println!("meltpoint {} — {}", super::version_line(), loaded.source);
        print!("{}", model.describe(sc, world.size()));
        println!("  threads/rank  : {}", rayon::current_num_threads());
        println!("  output        : {}", out.display());
    }
    let mut qoi = BTreeMap::new();
    let (mode, steps, sim_t) = if let Some(st) = &sc.stack_test {
        if rank == 0 {
            println!(
                "stack test: the thermal core is not built yet, so `run` exercises the stack: a \
                 distributed KSP solve of {} unknowns and a collective HDF5 round-trip",
                st.unknowns
            );
        }
        let mut progress = Progress::new(2, sc.output.progress_every_s, rank);
        let rep = stages.time("stack_test", || crate::solver::stack_test::run(&petsc, world, st.unknowns))?;
        progress.update(1, 0.0, "ksp solved");
        if rank == 0 {
            println!(
                "stack test: KSP {} / PC {}: {} iterations, reason {}, relative error {:.3e}, assembly mallocs {}",
                rep.ksp_type, rep.pc_type, rep.iterations, rep.reason, rep.relative_error, rep.assembly_mallocs
            );
        }
        qoi.insert("stack_ksp_iterations".to_owned(), rep.iterations as f64);
        qoi.insert("stack_relative_error".to_owned(), rep.relative_error);
        qoi.insert("stack_assembly_mallocs".to_owned(), rep.assembly_mallocs as f64);
        let h5 = stages.time("io", || crate::solver::stack_test::hdf5_roundtrip(world, out, st.hdf5_rows));
        let h5 = h5.map_err(|e| CliError::Output(e.to_string()))?;
        qoi.insert("stack_hdf5_max_error".to_owned(), h5);
        progress.update(2, 0.0, "hdf5 round-trip");
        if rep.reason <= 0 || rep.relative_error > 1e-6 || rep.assembly_mallocs != 0 || h5 != 0.0 {
            return Err(CliError::Failed(format!(
                "stack test failed: KSP reason {}, error {:.3e}, mallocs {}, HDF5 max error {h5}",
                rep.reason, rep.relative_error, rep.assembly_mallocs
            )));
        }
        ("stack-test".to_owned(), 1u64, 0.0)
    } else {
        return Err(SceneError::new(
            "physics.thermal",
            "the thermal solver is not part of this build yet; only stack-test scenes run \
             (jobs/scenes/stack-test.toml)",
        )
        .into());
    };

    let rows = stages.reduce(world);
    let wall_s = t0.elapsed().as_secs_f64();
    let unused = petsc.report_unused_options()?;
    qoi.insert("petsc_unused_options".to_owned(), unused as f64);
    if rank == 0 {
        let scene_json = serde_json::to_value(
            toml::from_str::<toml::Value>(&loaded.resolved_toml)
                .map_err(|e| CliError::Output(e.to_string()))?,
        )
        .map_err(|e| CliError::Output(e.to_string()))?;
        let summary = Summary {
            version: Versions {
                meltpoint: format!("{} (git {})", env!("CARGO_PKG_VERSION"), env!("MELTPOINT_GIT_HASH")),
                petsc: petsc.info().version.clone(),
                mpi: super::mpi_library_line(),
                hdf5: super::hdf5_line(),
            },
            scene: scene_json,
            scene_file: loaded.source.clone(),
            ranks: world.size(),
            threads: rayon::current_num_threads(),
            steps,
            simulated_time_s: sim_t,
            wall_s,
            counts: Counts::default(),
            stages: stage_map(&rows),
            qoi,
            energy: Energy::default(),
            mode,
        };
        summary.write(out).map_err(|e| CliError::Output(format!("{}: {e}", out.display())))?;
        println!("{}", format_table(&rows, wall_s, world.size()));
        println!("summary: {}", out.join("summary.json").display());
    }
    drop(stages);
    drop(petsc);
    Ok(())
}
