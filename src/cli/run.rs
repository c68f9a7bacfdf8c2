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
use crate::scene::LoadedScene;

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
    let mut counts = Counts::default();
    let mut energy = Energy::default();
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
        let r = thermal_run(&petsc, world, &loaded, out, &mut stages, &mut qoi, &mut counts, &mut energy)?;
        ("thermal".to_owned(), r.0, r.1)
    };

    let rows = stages.reduce(world);
    let mut peak = 0u64;
    world.all_reduce_into(
        &crate::diagnostics::summary::peak_rss_bytes(),
        &mut peak,
        mpi::collective::SystemOperation::max(),
    );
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
            counts,
            stages: stage_map(&rows),
            qoi,
            energy,
            mode,
            peak_rss_bytes: peak,
        };
        summary.write(out).map_err(|e| CliError::Output(format!("{}: {e}", out.display())))?;
        println!("{}", format_table(&rows, wall_s, world.size()));
        println!("summary: {}", out.join("summary.json").display());
    }
    drop(stages);
    drop(petsc);
    Ok(())
}

/// The thermal run. Until the decomposition lands, rank 0 does all the work and the other
/// ranks wait; the output says so.
#[allow(clippy::too_many_arguments)]
fn thermal_run<C>(
    petsc: &Petsc,
    world: &C,
    loaded: &LoadedScene,
    out: &Path,
    stages: &mut Stages,
    qoi: &mut BTreeMap<String, f64>,
    counts: &mut Counts,
    energy: &mut Energy,
) -> Result<(u64, f64), CliError>
where
    C: Communicator + AsRaw<Raw = mpi::ffi::MPI_Comm>,
{
    let rank = world.rank();
    let sc = &loaded.scene;
    let scene_dir = Path::new(&loaded.source).parent().map(Path::to_path_buf).unwrap_or_default();
    if world.size() > 1 && rank == 0 {
        println!(
            "note: the domain decomposition is not built yet: rank 0 computes the whole problem, \
             the other {} rank(s) wait",
            world.size() - 1
        );
    }
    let mut result = Ok((0u64, 0.0f64));
    if rank == 0 {
        result = thermal_rank0(petsc, loaded, &scene_dir, out, stages, qoi, counts, energy);
    }
    // Every rank learns whether rank 0 succeeded, so none hangs or exits early.
    let mut ok = i32::from(result.is_ok());
    world.process_at_rank(0).broadcast_into(&mut ok);
    if ok == 0 && rank != 0 {
        return Err(CliError::Failed("rank 0 failed (see its error)".into()));
    }
    let _ = sc;
    result
}

#[allow(clippy::too_many_arguments)]
fn thermal_rank0(
    petsc: &Petsc,
    loaded: &LoadedScene,
    scene_dir: &Path,
    out: &Path,
    stages: &mut Stages,
    qoi: &mut BTreeMap<String, f64>,
    counts: &mut Counts,
    energy: &mut Energy,
) -> Result<(u64, f64), CliError> {
    use crate::solver::driver::ThermalRun;
    let sc = &loaded.scene;
    let self_comm = mpi::topology::SimpleCommunicator::self_comm();
    let problem = stages
        .time("shape_functions", || crate::setup::build(sc, scene_dir))
        .map_err(|e| CliError::Failed(format!("setup: {e}")))?;
    let st = problem.shape.stats();
    println!("  nodes/points  : {} / {}", problem.cloud.n_nodes(), problem.cloud.n_points());
    println!("  supports/LME  : {st}");
    let mut run = ThermalRun::new(sc, &problem).map_err(|e| match e {
        crate::solver::driver::RunError::Unstable { .. }
        | crate::solver::driver::RunError::TooManySubsteps { .. } => {
            let msg = e.to_string();
            let reason = msg.strip_prefix("time.dt_s: ").unwrap_or(&msg).to_owned();
            CliError::Scene(crate::scene::SceneError::new("time.dt_s", reason))
        }
        e => CliError::Failed(e.to_string()),
    })?;
    let s = run.stability;
    println!(
        "  explicit dt   : Gershgorin bound 2/λmax(C⁻¹K) = {:.3e} s, (6.10) with C=1: {:.3e} s{}",
        s.gershgorin_dt,
        s.fried_rheinboldt_dt,
        if s.substeps > 1 && sc.time.scheme == crate::scene::Scheme::Explicit {
            format!(" — dt = {:e} s is above it: {} stable substeps per step", sc.time.dt_s, s.substeps)
        } else {
            String::new()
        }
    );
    if run.orphan_nodes() > 0 {
        eprintln!(
            "warning: {} nodes lie in no support and carry no capacity; they are held",
            run.orphan_nodes()
        );
    }
    let total = run.total_steps();
    let mut progress = Progress::new(total, sc.output.progress_every_s, 0);
    let csv_cols = [
        "step",
        "time_s",
        "max_temperature_K",
        "input_J",
        "stored_J",
        "boundary_loss_J",
        "energy_relative_error",
    ];
    let csv_path = out.join("qoi.csv");
    std::fs::create_dir_all(out).map_err(|e| CliError::Output(format!("{}: {e}", out.display())))?;
    let mut table = meltpoint_io::QoiTable::create(true, &csv_path, &csv_cols)
        .map_err(|e| CliError::Output(e.to_string()))?;
    while run.step < total {
        run.step(Some((petsc, &self_comm)), stages).map_err(|e| CliError::Failed(e.to_string()))?;
        if run.step % sc.output.qoi_every_steps.max(1) == 0 || run.step == total {
            let e = run.energy;
            table
                .row(&[
                    run.step as f64,
                    run.time,
                    run.qoi.max_temperature,
                    e.input,
                    e.stored - e.stored_start,
                    e.boundary_loss,
                    e.relative_error(),
                ])
                .map_err(|e| CliError::Output(e.to_string()))?;
        }
        progress.update(run.step, run.time, &format!("θmax {:.1} K", run.qoi.max_temperature));
    }
    run.finish();
    qoi.extend(run.qoi.to_map());
    qoi.insert("absorbed_energy_J".into(), run.energy.input);
    if sc.laser.is_some() {
        qoi.insert("emitted_energy_J".into(), run.emitted_energy());
    }
    let e = run.energy;
    *energy = Energy {
        input_J: e.input,
        stored_J: e.stored - e.stored_start,
        boundary_loss_J: e.boundary_loss,
        relative_error: e.relative_error(),
        extra: Default::default(),
    };
    if let Some(a) = run.ray_audit() {
        let x = &mut energy.extra;
        x.insert("rays_emitted_J".into(), a.emitted_j);
        x.insert("rays_absorbed_J".into(), a.absorbed_j);
        x.insert("rays_escaped_J".into(), a.escaped_j);
        x.insert("rays_terminated_J".into(), a.terminated_j);
        x.insert("rays_in_flight_J".into(), a.in_flight_j);
        x.insert("rays_residual_J".into(), a.residual_j);
        qoi.insert("absorbed_fraction".into(), a.absorbed_j / a.emitted_j.max(f64::MIN_POSITIVE));
    }
    counts.nodes = problem.cloud.n_nodes() as u64;
    counts.points = problem.cloud.n_points() as u64;
    let x = &mut counts.extra;
    x.insert("support_size_min_median_max".into(), serde_json::json!(st.support_size));
    x.insert("lme_newton_min_median_max".into(), serde_json::json!(st.newton_iterations));
    x.insert("lme_fallback_points".into(), serde_json::json!(st.fallback_points));
    x.insert("support_enlarged_points".into(), serde_json::json!(st.enlarged_points));
    x.insert("lme_retry_points".into(), serde_json::json!(st.lme_retry_points));
    x.insert("explicit_substeps".into(), serde_json::json!(s.substeps));
    x.insert("newton_iterations".into(), serde_json::json!(run.newton_iterations));
    x.insert("ksp_iterations".into(), serde_json::json!(run.ksp_iterations));
    x.insert("dt_halvings".into(), serde_json::json!(run.halvings));
    x.insert("orphan_nodes".into(), serde_json::json!(run.orphan_nodes()));
    qoi.insert("explicit_dt_bound_s".into(), s.gershgorin_dt);
    qoi.insert("fried_rheinboldt_dt_s".into(), s.fried_rheinboldt_dt);
    println!(
        "energy: input {:.6e} J, stored {:.6e} J, boundary loss {:.6e} J, relative error {:.3e}",
        e.input,
        e.stored - e.stored_start,
        e.boundary_loss,
        e.relative_error()
    );
    Ok((run.step, run.time))
}
