//! A run as a library call (the Executioner): the time loop, output cadences, checkpoints,
//! stop signals and the summary. The CLI only parses, prints and maps the [`Outcome`] or the
//! [`Failure`] to an exit status; tests, studies and benchmarks can drive a run the same way.
//!
//! `execute(world, Input::Scene(path), out, set, petsc)` runs a scene;
//! `execute(world, Input::Restart(chk), out, set, petsc)` continues from a checkpoint.
//!
//! Outputs in `out`: `summary.json`, `qoi.csv`, `fields/field.xdmf` (+ one HDF5 file per
//! output step, `output.fields_every_steps`, 0 = the last step only) and
//! `checkpoints/chk_NNNNNN.h5` with `checkpoints/latest.h5` (`output.checkpoint_every_steps`,
//! 0 = a final one only, and/or `output.checkpoint_every_s` of simulated time and
//! `output.checkpoint_wall_s` of wall time; `output.keep_checkpoints` kept). SIGUSR1 or
//! SIGTERM stop the run at the end of the current step, after a checkpoint
//! ([`Outcome::Stopped`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use mpi::traits::*;

use crate::diagnostics::progress::Progress;
use crate::diagnostics::stages::{format_table, Stages};
use crate::diagnostics::summary::{stage_map, Counts, Energy, Summary, Versions};
use crate::model::Model;
use crate::petsc::{Petsc, PetscError};
use crate::scene::{LoadedScene, SceneError};

use crate::diagnostics::fields;

mod tm;

/// Exit status of a failure during the run.
pub const EXIT_FAILURE: i32 = 1;
/// Exit status of bad input (scene, usage, refused checkpoint).
pub const EXIT_BAD_INPUT: i32 = 2;
/// Exit status of a run stopped by SIGUSR1 or SIGTERM after writing a checkpoint.
pub const EXIT_STOPPED: i32 = 3;

/// Why a run ended early. Ranks agree on the most severe [`Failure::exit_code`].
#[derive(Debug, thiserror::Error)]
pub enum Failure {
    /// The scene is invalid (names the key).
    #[error("{0}")]
    Scene(#[from] SceneError),
    /// A PETSc call failed.
    #[error("petsc: {0}")]
    Petsc(#[from] PetscError),
    /// Output could not be written.
    #[error("output: {0}")]
    Output(String),
    /// The run failed, or a check it performs on itself failed.
    #[error("{0}")]
    Failed(String),
    /// A restart was refused (bad checkpoint, other discretization, bad usage).
    #[error("{0}")]
    Restart(String),
    /// Stopped by a signal after a checkpoint; [`execute`] returns it as [`Outcome::Stopped`].
    #[error("{0}")]
    Stopped(String),
}

impl Failure {
    /// The process exit status of this failure.
    pub fn exit_code(&self) -> i32 {
        match self {
            Failure::Scene(_) | Failure::Restart(_) => EXIT_BAD_INPUT,
            Failure::Stopped(_) => EXIT_STOPPED,
            _ => EXIT_FAILURE,
        }
    }
}

/// How a run that did not fail ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Reached the end time (or the stack test passed); `summary.json` is written.
    Finished {
        /// What ran: `"thermal"` or `"stack-test"`.
        mode: String,
        /// Steps done in all (counting those before a restart).
        steps: u64,
        /// Simulated time reached [s].
        simulated_time_s: f64,
        /// Wall time of this invocation [s].
        wall_s: f64,
    },
    /// Stopped by SIGUSR1/SIGTERM at the end of a step; the message names the checkpoint and
    /// how to continue.
    Stopped {
        /// Where the checkpoint is and the command that continues the run.
        message: String,
    },
}

/// What `run` starts from.
#[derive(Debug, Clone, Copy)]
pub enum Input<'a> {
    /// A scene file.
    Scene(&'a Path),
    /// A checkpoint (the scene text comes from it).
    Restart(&'a Path),
    /// Neither was given.
    Missing,
}

/// Set by SIGUSR1 / SIGTERM.
static STOP_REQUESTED: AtomicBool = AtomicBool::new(false);

#[cfg(unix)]
extern "C" fn on_stop_signal(_sig: std::os::raw::c_int) {
    STOP_REQUESTED.store(true, Ordering::SeqCst);
}

#[cfg(target_os = "linux")]
const STOP_SIGNALS: [std::os::raw::c_int; 2] = [10 /* SIGUSR1 */, 15 /* SIGTERM */];
#[cfg(all(unix, not(target_os = "linux")))]
const STOP_SIGNALS: [std::os::raw::c_int; 2] = [30 /* SIGUSR1 (BSD) */, 15 /* SIGTERM */];

#[cfg(unix)]
extern "C" {
    fn signal(signum: std::os::raw::c_int, handler: extern "C" fn(std::os::raw::c_int)) -> usize;
}

/// Installs the SIGUSR1 / SIGTERM handlers (after MPI and PETSc, so that they win). The
/// handler only stores an atomic flag, which is async-signal-safe.
pub(crate) fn install_stop_handlers() {
    #[cfg(unix)]
    for s in STOP_SIGNALS {
        // SAFETY: `on_stop_signal` only performs an atomic store.
        unsafe {
            signal(s, on_stop_signal);
        }
    }
}

/// Keys that `--set` may not change on a restart (they change the discretization).
const FROZEN_ON_RESTART: [&str; 3] = ["geometry", "discretization", "material"];

/// The part of a checkpoint `run` needs before the problem is built, read collectively.
struct RestartFrom {
    path: PathBuf,
    step: u64,
}

/// Opens `path` on all ranks, verifies every checksum, and returns the scene (with `set`
/// applied) and the scene directory stored in it.
fn open_restart<C: Communicator>(
    world: &C,
    path: &Path,
    set: &[String],
) -> Result<(LoadedScene, PathBuf, RestartFrom), Failure> {
    for s in set {
        let key = s.split('=').next().unwrap_or("").trim();
        let top = key.split('.').next().unwrap_or("");
        if key == "time.dt_s" {
            return Err(Failure::Restart(
                "--set time.dt_s: a restart cannot change the time step (the step count and the explicit \
                 substeps depend on it)"
                    .into(),
            ));
        }
        if FROZEN_ON_RESTART.contains(&top) {
            return Err(Failure::Restart(format!(
                "--set {key}: a restart cannot change `{top}.*` (it changes the discretization); \
                 start a new run instead"
            )));
        }
    }
    let refuse =
        |e: &dyn std::fmt::Display| Failure::Restart(format!("cannot restart from {}: {e}", path.display()));
    let required = crate::solver::checkpoint::REQUIRED;
    let mut reader = meltpoint_io::CheckpointReader::open(world, path, &required).map_err(|e| refuse(&e))?;
    reader.file().verify_all().map_err(|e| refuse(&e))?;
    let meta = reader.meta().clone();
    let stored = reader.file().read_text("state/scene").map_err(|e| refuse(&e))?;
    let scene_dir = reader.file().attr_str("/", "scene_dir").map_err(|e| refuse(&e))?;
    reader.close().map_err(|e| refuse(&e))?;
    if stored != meta.scene {
        return Err(refuse(&"the scene attribute differs from the checksummed scene text"));
    }
    let mut loaded = crate::scene::parse(&stored, set)?;
    loaded.source = path.display().to_string();
    Ok((loaded, PathBuf::from(scene_dir), RestartFrom { path: path.to_path_buf(), step: meta.step }))
}

/// Split a scene's `solver.petsc_options` string into tokens.
fn tokens(s: &str) -> Vec<String> {
    s.split_whitespace().map(str::to_owned).collect()
}

/// Run a scene or continue a checkpoint. Scene options go to PETSc first, command-line
/// options after (they win). Collective over `world`.
pub fn execute<C>(
    world: &C,
    input: Input<'_>,
    out: &Path,
    set: &[String],
    petsc_cli: &[String],
) -> Result<Outcome, Failure>
where
    C: Communicator + AsRaw<Raw = mpi::ffi::MPI_Comm>,
{
    match run_inner(world, input, out, set, petsc_cli) {
        Ok(o) => Ok(o),
        Err(Failure::Stopped(message)) => Ok(Outcome::Stopped { message }),
        Err(e) => Err(e),
    }
}

fn run_inner<C>(
    world: &C,
    input: Input<'_>,
    out: &Path,
    set: &[String],
    petsc_cli: &[String],
) -> Result<Outcome, Failure>
where
    C: Communicator + AsRaw<Raw = mpi::ffi::MPI_Comm>,
{
    let t0 = Instant::now();
    let rank = world.rank();
    let (loaded, scene_dir, restart) = match input {
        Input::Scene(scene) => {
            let loaded = crate::scene::load(scene, set)?;
            let dir = scene.parent().map(Path::to_path_buf).unwrap_or_default();
            let dir = std::fs::canonicalize(&dir).unwrap_or(dir);
            (loaded, dir, None)
        }
        Input::Restart(path) => {
            let (l, d, r) = open_restart(world, path, set)?;
            (l, d, Some(r))
        }
        Input::Missing => return Err(Failure::Restart("run needs a SCENE or --restart FILE".into())),
    };
    let sc = &loaded.scene;
    let model = Model::of(sc);
    let mut opts = tokens(&sc.solver.petsc_options);
    opts.extend(petsc_cli.iter().cloned());
    let petsc = Petsc::init(world, &opts)?;
    let mut stages = Stages::new().with_petsc(&petsc)?;
    install_stop_handlers();
    if rank == 0 {
        println!("meltpoint {} — {}", crate::diagnostics::summary::version_line(), loaded.source);
        print!("{}", model.describe(sc, world.size()));
        println!("  threads/rank  : {}", rayon::current_num_threads());
        println!("  output        : {}", out.display());
        if let Some(r) = &restart {
            println!("  restart       : {} (step {})", r.path.display(), r.step);
        }
    }
    let mut qoi = BTreeMap::new();
    let mut counts = Counts::default();
    let mut energy = Energy::default();
    if sc.stack_test.is_some() && restart.is_some() {
        return Err(Failure::Restart("a stack-test scene has no checkpoints to restart from".into()));
    }
    let (mode, steps, sim_t) = if let Some(st) = &sc.stack_test {
        if rank == 0 {
            println!(
                "stack test: checks the native stack: distributed KSP solves of {} unknowns (AIJ and \
                 block-size-4 BAIJ) and a collective HDF5 round-trip",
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
        let bj = stages
            .time("stack_test", || crate::solver::stack_test::run_baij(&petsc, world, st.unknowns / 4))?;
        if rank == 0 {
            println!(
                "stack test: BAIJ bs=4, KSP {} / PC {}: {} iterations, reason {}, relative error {:.3e}, assembly mallocs {}",
                bj.ksp_type, bj.pc_type, bj.iterations, bj.reason, bj.relative_error, bj.assembly_mallocs
            );
        }
        qoi.insert("stack_baij_relative_error".to_owned(), bj.relative_error);
        qoi.insert("stack_baij_assembly_mallocs".to_owned(), bj.assembly_mallocs as f64);
        let h5 = stages.time("io", || crate::solver::stack_test::hdf5_roundtrip(world, out, st.hdf5_rows));
        let h5 = h5.map_err(|e| Failure::Output(e.to_string()))?;
        qoi.insert("stack_hdf5_max_error".to_owned(), h5);
        progress.update(2, 0.0, "hdf5 round-trip");
        if rep.reason <= 0
            || rep.relative_error > 1e-6
            || rep.assembly_mallocs != 0
            || bj.reason <= 0
            || bj.relative_error > 1e-6
            || bj.assembly_mallocs != 0
            || h5 != 0.0
        {
            return Err(Failure::Failed(format!(
                "stack test failed: KSP reason {}, error {:.3e}, mallocs {}, HDF5 max error {h5}",
                rep.reason, rep.relative_error, rep.assembly_mallocs
            )));
        }
        ("stack-test".to_owned(), 1u64, 0.0)
    } else if sc.physics.mechanics.is_mechanical() {
        let ctx = RunContext { loaded: &loaded, scene_dir: &scene_dir, out, restart: restart.as_ref() };
        let r = tm::run(&petsc, world, &ctx, &mut stages, &mut qoi, &mut counts, &mut energy)?;
        (sc.physics.mechanics.name().to_owned(), r.0, r.1)
    } else {
        let ctx = RunContext { loaded: &loaded, scene_dir: &scene_dir, out, restart: restart.as_ref() };
        let r = thermal_run(&petsc, world, &ctx, &mut stages, &mut qoi, &mut counts, &mut energy)?;
        ("thermal".to_owned(), r.0, r.1)
    };

    let rows = stages.reduce(world);
    let mine = crate::diagnostics::summary::peak_rss_bytes();
    let mut per_rank = vec![0u64; world.size() as usize];
    world.all_gather_into(&mine, &mut per_rank[..]);
    let peak = per_rank.iter().copied().max().unwrap_or(0);
    let wall_s = t0.elapsed().as_secs_f64();
    let unused = petsc.report_unused_options()?;
    qoi.insert("petsc_unused_options".to_owned(), unused as f64);
    if rank == 0 {
        let scene_json = serde_json::to_value(
            toml::from_str::<toml::Value>(&loaded.resolved_toml)
                .map_err(|e| Failure::Output(e.to_string()))?,
        )
        .map_err(|e| Failure::Output(e.to_string()))?;
        let summary = Summary {
            version: Versions {
                meltpoint: format!("{} (git {})", env!("CARGO_PKG_VERSION"), env!("MELTPOINT_GIT_HASH")),
                petsc: petsc.info().version.clone(),
                mpi: crate::diagnostics::summary::mpi_library_line(),
                hdf5: crate::hdf5_version(),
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
            mode: mode.clone(),
            peak_rss_bytes: peak,
            peak_rss_bytes_per_rank: per_rank,
        };
        summary.write(out).map_err(|e| Failure::Output(format!("{}: {e}", out.display())))?;
        println!("{}", format_table(&rows, wall_s, world.size()));
        println!("summary: {}", out.join("summary.json").display());
    }
    drop(stages);
    drop(petsc);
    Ok(Outcome::Finished { mode, steps, simulated_time_s: sim_t, wall_s })
}

/// What the thermal run starts from and writes to.
struct RunContext<'a> {
    loaded: &'a LoadedScene,
    scene_dir: &'a Path,
    out: &'a Path,
    restart: Option<&'a RestartFrom>,
}

/// Agreement of all ranks, once per step, by one MPI all-reduce (max): whether to stop (a
/// signal arrived on some rank) and whether a wall-time checkpoint is due (on some rank's
/// clock).
fn agree_on_step<C: Communicator>(world: &C, wall_due: bool) -> (bool, bool) {
    let local = [i32::from(STOP_REQUESTED.load(Ordering::SeqCst)), i32::from(wall_due)];
    let mut global = [0i32; 2];
    world.all_reduce_into(&local[..], &mut global[..], mpi::collective::SystemOperation::max());
    (global[0] != 0, global[1] != 0)
}

/// A cadence in simulated time: due at the first step at or past each multiple of `every`.
struct SimCadence {
    every: Option<f64>,
    next: f64,
}

impl SimCadence {
    fn new(every: Option<f64>, now: f64) -> Self {
        let next = every.map_or(f64::INFINITY, |e| ((now / e).floor() + 1.0) * e);
        Self { every, next }
    }

    /// Whether time `t` reached the next multiple (then the one after is scheduled).
    fn due(&mut self, t: f64) -> bool {
        let Some(e) = self.every else { return false };
        if t < self.next * (1.0 - 1e-12) {
            return false;
        }
        while self.next <= t * (1.0 + 1e-12) {
            self.next += e;
        }
        true
    }
}

/// The thermal run on every rank: each rank builds the (deterministic) global problem, keeps
/// its part of the decomposition and steps it; outputs are collective. All ranks end with the
/// same outcome (the most severe exit code of any rank).
fn thermal_run<C>(
    petsc: &Petsc,
    world: &C,
    ctx: &RunContext<'_>,
    stages: &mut Stages,
    qoi: &mut BTreeMap<String, f64>,
    counts: &mut Counts,
    energy: &mut Energy,
) -> Result<(u64, f64), Failure>
where
    C: Communicator + AsRaw<Raw = mpi::ffi::MPI_Comm>,
{
    let result = thermal_ranks(petsc, world, ctx, stages, qoi, counts, energy);
    let code = match &result {
        Ok(_) => 0,
        Err(e) => e.exit_code(),
    };
    let mut worst = 0i32;
    world.all_reduce_into(&code, &mut worst, mpi::collective::SystemOperation::max());
    match (result, worst) {
        (Err(e), _) => Err(e),
        (Ok(r), 0) => Ok(r),
        (Ok(_), EXIT_STOPPED) => Err(Failure::Stopped("stopped by a signal (see rank 0)".into())),
        (Ok(_), EXIT_BAD_INPUT) => {
            Err(Failure::Restart("another rank refused the input (see its error)".into()))
        }
        (Ok(_), _) => Err(Failure::Failed("another rank failed (see its error)".into())),
    }
}

/// Checkpoints and fields written so far.
#[derive(Default)]
struct OutputLog {
    checkpoints: Vec<serde_json::Value>,
    field_steps: u64,
    last_checkpoint: Option<(u64, PathBuf)>,
    /// The surface diagnostics of the last field step (`[diagnostics.surface]`).
    surface: Option<crate::diagnostics::surface::SurfaceReport>,
}

/// Writes a checkpoint of `run` (collective over `world`), timed under `io`.
fn write_checkpoint<C: Communicator>(
    world: &C,
    writer: &meltpoint_io::CheckpointWriter,
    run: &crate::solver::driver::ThermalRun<'_>,
    ctx: &RunContext<'_>,
    fingerprint: [u64; 4],
    stages: &mut Stages,
    log: &mut OutputLog,
) -> Result<PathBuf, Failure> {
    use crate::solver::checkpoint::write_state;
    if let Some((s, p)) = &log.last_checkpoint {
        if *s == run.state.step {
            return Ok(p.clone());
        }
    }
    let sc = &ctx.loaded.scene;
    let meta = meltpoint_io::CheckpointMeta {
        step: run.state.step,
        time: run.state.time,
        dt: sc.time.dt_s,
        seed: sc.laser.as_ref().and_then(|l| l.rays.as_ref()).map(|r| r.seed).unwrap_or(0),
        scene: ctx.loaded.resolved_toml.clone(),
        meltpoint_version: format!("{} (git {})", env!("CARGO_PKG_VERSION"), env!("MELTPOINT_GIT_HASH")),
    };
    let state = run.save_state();
    let root = world.rank() == 0;
    let path = stages
        .time("io", || -> Result<PathBuf, meltpoint_io::IoError> {
            let mut p = writer.begin(world, &meta)?;
            let dir = ctx.scene_dir.display().to_string();
            p.file().set_attr("/", "scene_dir", &meltpoint_io::AttrValue::Str(dir))?;
            write_state(p.file(), &state, sc.time.dt_s, fingerprint, &ctx.loaded.resolved_toml, root)?;
            p.commit()
        })
        .map_err(|e| Failure::Output(format!("checkpoint at step {}: {e}", run.state.step)))?;
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    log.checkpoints.push(serde_json::json!({"step": run.state.step, "bytes": bytes}));
    log.last_checkpoint = Some((run.state.step, path.clone()));
    Ok(path)
}

/// Reads the thermal state of a checkpoint (collective; every rank reads every node) and
/// checks it fits `problem`.
fn read_restart_state<C: Communicator>(
    world: &C,
    path: &Path,
    problem: &crate::setup::Problem,
    stages: &mut Stages,
) -> Result<crate::solver::driver::ThermalState, Failure> {
    use crate::solver::checkpoint::{fingerprint, read_state, REQUIRED};
    let refuse =
        |e: &dyn std::fmt::Display| Failure::Restart(format!("cannot restart from {}: {e}", path.display()));
    let (state, _dt, fp) = stages.time("io", || -> Result<_, Failure> {
        let mut reader =
            meltpoint_io::CheckpointReader::open(world, path, &REQUIRED).map_err(|e| refuse(&e))?;
        let r = read_state(reader.file()).map_err(|e| refuse(&e))?;
        reader.close().map_err(|e| refuse(&e))?;
        Ok(r)
    })?;
    let here = fingerprint(problem);
    if fp != here {
        return Err(refuse(&format!(
            "the scene does not rebuild the checkpointed discretization (fingerprint: stored {} nodes, \
             {} points, hashes {:016x}/{:016x}; rebuilt {} nodes, {} points, hashes {:016x}/{:016x})",
            fp[0], fp[1], fp[2], fp[3], here[0], here[1], here[2], here[3]
        )));
    }
    Ok(state)
}

#[allow(clippy::too_many_arguments)]
/// The axis closest to a ray-traced beam's direction (the RCB does not cut across it), or
/// `None` without rays.
/// `time.stop_when_cooled`: the run ends once the cooling time is known, as at its last step.
fn stops_cooled(sc: &crate::scene::Scene, qoi: &crate::diagnostics::qoi::ThermalQoi) -> bool {
    sc.time.stop_when_cooled && qoi.cooling_time.is_some()
}

/// The line rank 0 prints when `time.stop_when_cooled` ends a run.
fn announce_cooled(sc: &crate::scene::Scene, time: f64, step: u64) {
    println!(
        "cooled: every node within {} K of {} K at t = {:e} s (step {}); the run ends here (time.stop_when_cooled)",
        sc.diagnostics.cooled_within_K.unwrap_or_default(),
        sc.boundary.ambient_K,
        time,
        step
    );
}

fn ray_axis(sc: &crate::scene::Scene) -> Option<usize> {
    let l = sc.laser.as_ref().filter(|l| l.source == crate::scene::SourceModel::Rays)?;
    let d = l.rays.as_ref()?.direction;
    (0..3).max_by(|&a, &b| d[a].abs().total_cmp(&d[b].abs()).then(b.cmp(&a)))
}

fn thermal_ranks<C>(
    petsc: &Petsc,
    world: &C,
    ctx: &RunContext<'_>,
    stages: &mut Stages,
    qoi: &mut BTreeMap<String, f64>,
    counts: &mut Counts,
    energy: &mut Energy,
) -> Result<(u64, f64), Failure>
where
    C: Communicator + AsRaw<Raw = mpi::ffi::MPI_Comm>,
{
    use crate::solver::driver::ThermalRun;
    let loaded = ctx.loaded;
    let out = ctx.out;
    let sc = &loaded.scene;
    let rank = world.rank();
    let root = rank == 0;
    let problem = std::sync::Arc::new(
        stages
            .time("shape_functions", || crate::setup::build(sc, ctx.scene_dir))
            .map_err(|e| Failure::Failed(format!("setup: {e}")))?,
    );
    let st = problem.shape.stats();
    if root {
        println!("  nodes/points  : {} / {}", problem.cloud.n_nodes(), problem.cloud.n_points());
        println!("  supports/LME  : {st}");
    }
    // One rank steps the whole problem itself (no copy, no communicator); more ranks keep
    // their parts.
    let (local, dist) = if world.size() > 1 {
        let (l, d) = stages
            .time("decomposition", || crate::parallel::decompose_avoiding(world, &problem, ray_axis(sc)))
            .map_err(|e| Failure::Failed(e.to_string()))?;
        (std::sync::Arc::new(l), d)
    } else {
        (problem.clone(), stages.time("decomposition", || crate::parallel::Decomposition::serial(&problem)))
    };
    let per_rank = dist.rank_counts();
    if root && world.size() > 1 {
        for (r, c) in per_rank.iter().enumerate() {
            println!(
                "  rank {r:<4}     : {} nodes + {} ghosts, {} points + {} ghosts",
                c[0], c[1], c[2], c[3]
            );
        }
    }
    let mut run = ThermalRun::distributed(sc, problem.clone(), local, dist).map_err(|e| match e {
        crate::solver::driver::RunError::Unstable { .. }
        | crate::solver::driver::RunError::TooManySubsteps { .. } => {
            let msg = e.to_string();
            let reason = msg.strip_prefix("time.dt_s: ").unwrap_or(&msg).to_owned();
            Failure::Scene(crate::scene::SceneError::new("time.dt_s", reason))
        }
        // Building the sources only fails on their parameters (e.g. (7.6) asking for more
        // than 4e9 rays per level): bad input, exit 2.
        crate::solver::driver::RunError::Source(msg) => {
            Failure::Scene(crate::scene::SceneError::new("laser", msg))
        }
        e => Failure::Failed(e.to_string()),
    })?;
    let fingerprint = crate::solver::checkpoint::fingerprint(&problem);
    if let Some(r) = ctx.restart {
        let state = read_restart_state(world, &r.path, &problem, stages)?;
        run.restore_state(state)
            .map_err(|e| Failure::Restart(format!("cannot restart from {}: {e}", r.path.display())))?;
        if run.state.time > sc.time.end_s {
            return Err(Failure::Restart(format!(
                "cannot restart from {}: it is at t = {:e} s, past time.end_s = {:e} s",
                r.path.display(),
                run.state.time,
                sc.time.end_s
            )));
        }
        if root {
            println!("  restarted     : step {}, t = {:e} s", run.state.step, run.state.time);
        }
    }
    let s = run.stability;
    if root {
        println!(
            "  explicit dt   : Gershgorin bound 2/λmax(C⁻¹K) = {:.3e} s (assembled rows; {:.3e} s by the sum of |per-point terms|), (6.10) with C=1: {:.3e} s{}{}",
            s.gershgorin_dt,
            s.point_terms_dt,
            s.fried_rheinboldt_dt,
            if s.step_dt < s.gershgorin_dt {
                format!("; limited conduction keeps half: {:.3e} s", s.step_dt)
            } else if let Some(p) = s.power_dt {
                format!(
                    "; power iteration ({} its, {} of 2/λ): {p:.3e} s, the step bound {:.3e} s",
                    crate::scene::POWER_ITERATIONS,
                    crate::scene::POWER_STEP_MARGIN,
                    s.step_dt
                )
            } else {
                String::new()
            },
            if s.substeps > 1 && sc.time.scheme == crate::scene::Scheme::Explicit {
                format!(
                    " — dt = {:e} s is above the step bound: {} stable substeps per step",
                    sc.time.dt_s, s.substeps
                )
            } else {
                String::new()
            }
        );
    }
    if root && sc.time.scheme == crate::scene::Scheme::Implicit {
        let n = &sc.solver.newton;
        let how = match (run.implicit_is_linear(), n.linear_steps) {
            (false, _) => "nonlinear in θ: Newton to solver.newton.rtol, a tangent per update",
            (true, crate::scene::LinearSteps::Reuse) => {
                "linear in θ: one Newton update per step, tangent and preconditioner kept while dt is unchanged"
            }
            (true, crate::scene::LinearSteps::Reassemble) => {
                "linear in θ: one Newton update per step on a tangent assembled every step"
            }
            (true, crate::scene::LinearSteps::Newton) => {
                "linear in θ, solved as nonlinear (solver.newton.linear_steps = \"newton\")"
            }
        };
        println!("  implicit      : {how}");
        if run.implicit_is_linear_but_limiter() {
            // The peer benchmark: 5x the cost of the linear path for errors within 0.1 points.
            println!(
                "  hint          : constant properties and affine terms: only the limited conduction makes this nonlinear; physics.conduction = \"galerkin\" would assemble once and solve each step in one update (docs/accuracy.md, peer benchmark)"
            );
        }
    }
    if let (true, Some(line)) = (root, run.ray_description()) {
        println!("  rays          : {line}");
    }
    if let (true, Some(line)) = (root, run.surface_description()) {
        println!("  lit surface   : {line}");
    }
    let orphans = run.orphan_nodes();
    if root && orphans > 0 {
        eprintln!("warning: {orphans} nodes lie in no support and carry no capacity; they are held");
    }
    let total = run.total_steps();
    let mut progress = Progress::new(total, sc.output.progress_every_s, rank);
    let csv_cols = [
        "step",
        "time_s",
        "max_temperature_K",
        "input_J",
        "stored_J",
        "boundary_loss_J",
        "energy_relative_error",
        "min_temperature_K",
        "point_max_temperature_K",
        "point_min_temperature_K",
        "nodes_below_initial",
        "coldest_node_gid",
        "coldest_x_m",
        "coldest_y_m",
        "coldest_z_m",
        "coldest_body",
        "coldest_supports",
        "coldest_row_ratio",
        "coldest_mass_relative",
        "hottest_node_gid",
        "hottest_x_m",
        "hottest_y_m",
        "hottest_z_m",
        "hottest_body",
        "hottest_supports",
        "hottest_row_ratio",
        "hottest_mass_relative",
        "pool_length_m",
        "pool_width_m",
        "pool_depth_m",
        "pool_gradient_K_m",
        "pool_solidification_rate_m_s",
        "pool_cooling_rate_K_s",
    ];
    if root {
        for i in run.probes_outside() {
            let p = &sc.diagnostics.probes[i];
            eprintln!(
                "warning: diagnostics.probe.{i} (`{}` at {:?} m) lies outside the cloud: its column is NaN",
                p.name, p.position_m
            );
        }
    }
    // `[[diagnostics.probe]]`: θ interpolated at fixed points, one column each.
    let probe_cols: Vec<String> =
        sc.diagnostics.probes.iter().map(|p| format!("probe_{}_temperature_K", p.name)).collect();
    let csv_cols: Vec<&str> = csv_cols.iter().copied().chain(probe_cols.iter().map(String::as_str)).collect();
    let csv_path = out.join("qoi.csv");
    if root {
        std::fs::create_dir_all(out).map_err(|e| Failure::Output(format!("{}: {e}", out.display())))?;
    }
    world.barrier();
    let restart_step = ctx.restart.map(|_| run.state.step);
    let mut table = match restart_step {
        Some(s) if csv_path.exists() => {
            meltpoint_io::QoiTable::append(root, &csv_path, &csv_cols, Some(s as f64))
        }
        _ => meltpoint_io::QoiTable::create(root, &csv_path, &csv_cols),
    }
    .map_err(|e| Failure::Output(e.to_string()))?;
    let mut series =
        fields::series(&out.join("fields"), restart_step).map_err(|e| Failure::Output(e.to_string()))?;
    let mut ray_series = if sc.output.rays {
        Some(
            fields::named_series(&out.join("fields"), fields::RAY_SERIES, restart_step)
                .map_err(|e| Failure::Output(e.to_string()))?,
        )
    } else {
        None
    };
    let writer =
        meltpoint_io::CheckpointWriter::new(out.join("checkpoints"), sc.output.keep_checkpoints as usize)
            .map_err(|e| Failure::Output(e.to_string()))?;
    let mut log = OutputLog::default();
    let every = |n: u64, step: u64| n > 0 && step % n == 0;
    let mut fields_sim = SimCadence::new(sc.output.fields_every_s, run.state.time);
    let mut ckpt_sim = SimCadence::new(sc.output.checkpoint_every_s, run.state.time);
    let mut last_ckpt_wall = Instant::now();
    while run.state.step < total {
        // The stored energy and the current pool at the QoI cadence; running extremes and
        // integrals every step (`ThermalRun::step_at_cadence`).
        run.step_at_cadence(Some(petsc), stages).map_err(|e| Failure::Failed(e.to_string()))?;
        // `time.stop_when_cooled`: the cooling time ends the run like its last step.
        let cooled = stops_cooled(sc, &run.state.qoi);
        let final_step = run.state.step == total || cooled;
        if run.state.step % sc.output.qoi_every_steps.max(1) == 0 || final_step {
            run.observe();
            let e = run.state.energy;
            let q = &run.state.qoi;
            let mut row = vec![
                run.state.step as f64,
                run.state.time,
                q.max_temperature,
                e.input,
                e.stored - e.stored_start,
                e.boundary_loss,
                e.relative_error(),
                q.min_temperature,
                q.point_max_temperature,
                q.point_min_temperature,
                run.nodes_below_initial() as f64,
            ];
            for coldest in [true, false] {
                row.extend(extreme_columns(run.extreme_node(coldest), run.global_problem()));
            }
            row.extend(pool_columns(run.state.qoi.pool.as_ref()));
            row.extend(run.probe_temperatures());
            table.row(&row).map_err(|e| Failure::Output(e.to_string()))?;
        }
        let fields_due = fields_sim.due(run.state.time);
        if every(sc.output.fields_every_steps, run.state.step) || fields_due || final_step {
            write_fields(&mut series, ray_series.as_mut(), world, &mut run, sc, stages, &mut log)?;
        }
        let wall_due =
            sc.output.checkpoint_wall_s.is_some_and(|w| last_ckpt_wall.elapsed().as_secs_f64() >= w);
        let (stop, wall_due) = agree_on_step(world, wall_due);
        let sim_due = ckpt_sim.due(run.state.time);
        // The last step's checkpoint is the final one, written once after the loop.
        if (every(sc.output.checkpoint_every_steps, run.state.step) || sim_due || wall_due) && !final_step {
            run.observe();
            write_checkpoint(world, &writer, &run, ctx, fingerprint, stages, &mut log)?;
            if wall_due && root {
                println!("checkpoint at step {} (wall-time cadence)", run.state.step);
            }
            last_ckpt_wall = Instant::now();
        }
        progress.update(
            run.state.step,
            run.state.time,
            &format!("θmax {:.1} K", run.state.qoi.max_temperature),
        );
        if !final_step && stop {
            run.observe();
            let p = write_checkpoint(world, &writer, &run, ctx, fingerprint, stages, &mut log)?;
            if root {
                println!(
                    "stopped by signal at step {} (t = {:e} s): checkpoint {}",
                    run.state.step,
                    run.state.time,
                    p.display()
                );
            }
            return Err(Failure::Stopped(format!(
                "checkpoint at step {} written to {}; continue with `meltpoint run --restart {} --out {}`",
                run.state.step,
                p.display(),
                p.display(),
                out.display()
            )));
        }
        if cooled {
            if root {
                announce_cooled(sc, run.state.time, run.state.step);
            }
            break;
        }
    }
    if log.field_steps == 0 {
        // A restart from the final checkpoint: still leave the last step's fields.
        write_fields(&mut series, ray_series.as_mut(), world, &mut run, sc, stages, &mut log)?;
    }
    run.observe();
    let final_ckpt = write_checkpoint(world, &writer, &run, ctx, fingerprint, stages, &mut log)?;
    if root {
        println!("checkpoint: {}", final_ckpt.display());
        println!("fields: {}", series.xdmf_path().display());
        if let Some(rs) = &ray_series {
            println!("rays: {}", rs.xdmf_path().display());
        }
    }
    run.finish();
    qoi.extend(run.state.qoi.to_map());
    // The probes' end values (collective; NaN outside the cloud is left out).
    for (p, t) in sc.diagnostics.probes.iter().zip(run.probe_temperatures()) {
        if t.is_finite() {
            qoi.insert(format!("probe_{}_temperature_K", p.name), t);
        }
    }
    let extremes = serde_json::json!({
        "coldest": run.extreme_node(true),
        "hottest": run.extreme_node(false),
    });
    counts.extra.insert("extreme_nodes".into(), extremes);
    qoi.insert("absorbed_energy_J".into(), run.state.energy.input);
    if let Some(r) = &log.surface {
        // An undefined figure (no interior node, no surface point) is left out, not NaN.
        qoi.extend(r.qoi.iter().filter(|(_, v)| v.is_finite()).map(|&(k, v)| (k.to_owned(), v)));
        counts.extra.insert(
            "surface".into(),
            serde_json::json!({"surface_nodes": r.counts[0], "surface_points": r.counts[1],
                               "interior_nodes": r.counts[2]}),
        );
    }
    if sc.laser.is_some() {
        qoi.insert("emitted_energy_J".into(), run.emitted_energy());
    }
    let e = run.state.energy;
    *energy = Energy {
        input_J: e.input,
        stored_J: e.stored - e.stored_start,
        boundary_loss_J: e.boundary_loss,
        relative_error: e.relative_error(),
        extra: Default::default(),
    };
    if sc.time.integrator == crate::scene::Integrator::Bdf2 {
        // The audit closes with the two-step formula's memory; without it, what is left is the
        // O(Δt) lag of BDF2's stored energy behind ∫(P − L) dt.
        let without = crate::solver::driver::EnergyTotals { scheme_memory: 0.0, ..e };
        energy.extra.insert("scheme_memory_J".into(), e.scheme_memory);
        energy.extra.insert("relative_error_without_memory".into(), without.relative_error());
    }
    if let Some(a) = run.surface_audit() {
        // The discrete power on the laser-facing surface against the continuum integral of the
        // profile over the part of the beam that hits it.
        let x = &mut energy.extra;
        x.insert("laser_on_body_continuum_J".into(), a.continuum_j);
        x.insert("laser_on_body_discrete_J".into(), a.discrete_j);
        let rel = if a.continuum_j > 0.0 { (a.discrete_j - a.continuum_j) / a.continuum_j } else { 0.0 };
        qoi.insert("surface_power_relative_error".into(), rel);
        qoi.insert("surface_power_max_relative_error".into(), a.max_relative_error);
    }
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
    x.insert("newton_iterations".into(), serde_json::json!(run.state.counters.newton_iterations));
    x.insert("limiter_passes".into(), serde_json::json!(run.state.counters.limiter_passes));
    x.insert("limiter_unmet_steps".into(), serde_json::json!(run.state.counters.limiter_unmet_steps));
    x.insert("ksp_iterations".into(), serde_json::json!(run.state.counters.ksp_iterations));
    x.insert("dt_halvings".into(), serde_json::json!(run.state.counters.dt_halvings));
    x.insert("line_search_backtracks".into(), serde_json::json!(run.state.counters.line_search_backtracks));
    x.insert("tangent_assemblies".into(), serde_json::json!(run.linear_work.tangent_assemblies));
    x.insert("pc_setups".into(), serde_json::json!(run.linear_work.pc_setups));
    let mallocs = run.decomposition().gather_u64(run.assembly_mallocs()).into_iter().max().unwrap_or(0);
    x.insert("assembly_mallocs".into(), serde_json::json!(mallocs));
    x.insert("orphan_nodes".into(), serde_json::json!(orphans));
    x.insert("checkpoints".into(), serde_json::Value::Array(log.checkpoints));
    x.insert("field_steps".into(), serde_json::json!(log.field_steps));
    let (ray_steps, ray_targets) = run.ray_work_here();
    let d = run.decomposition();
    let rays_owned =
        run.rays_in_flight().map_or(0, |r| r.position.iter().filter(|x| d.owns_position(x)).count() as u64);
    let ray_work = (d.gather_u64(ray_steps), d.gather_u64(ray_targets as u64), d.gather_u64(rays_owned));
    // Read before the gathers below add to it: this process's traffic of the run.
    let tr = d.traffic();
    let traffic = [d.gather_u64(tr.halo_messages), d.gather_u64(tr.halo_bytes), d.gather_u64(tr.reductions)];
    let mut dec = decomposition_summary(&per_rank, &ray_work, run.decomposition());
    if let Some(ranks) = dec.get_mut("ranks").and_then(|r| r.as_array_mut()) {
        for (r, v) in ranks.iter_mut().enumerate() {
            v["halo_messages"] = serde_json::json!(traffic[0][r]);
            v["halo_bytes"] = serde_json::json!(traffic[1][r]);
            v["reductions"] = serde_json::json!(traffic[2][r]);
        }
    }
    x.insert("decomposition".into(), dec);
    if let Some(r) = ctx.restart {
        x.insert("restarted_from_step".into(), serde_json::json!(r.step));
    }
    qoi.insert("explicit_dt_bound_s".into(), s.gershgorin_dt);
    qoi.insert("explicit_dt_limit_s".into(), s.step_dt);
    if let Some(p) = s.power_dt {
        qoi.insert("explicit_dt_power_s".into(), p);
    }
    qoi.insert("fried_rheinboldt_dt_s".into(), s.fried_rheinboldt_dt);
    if root {
        println!(
            "energy: input {:.6e} J, stored {:.6e} J, boundary loss {:.6e} J, relative error {:.3e}",
            e.input,
            e.stored - e.stored_start,
            e.boundary_loss,
            e.relative_error()
        );
        if sc.time.integrator == crate::scene::Integrator::Bdf2 {
            println!("energy: BDF2 scheme memory {:.6e} J (in the audit above)", e.scheme_memory);
        }
    }
    Ok((run.state.step, run.state.time))
}

/// The CSV columns of the current melt pool (NaN where there is none, and for R and G·R while
/// the spot does not move along a track).
fn pool_columns(p: Option<&crate::diagnostics::qoi::MeltPool>) -> [f64; 6] {
    match p {
        Some(p) => [
            p.length,
            p.width,
            p.depth,
            p.gradient,
            p.rate.unwrap_or(f64::NAN),
            p.cooling_rate.unwrap_or(f64::NAN),
        ],
        None => [f64::NAN; 6],
    }
}

/// The CSV columns of an extreme node: gid, position, body index, supports, row ratio, mass
/// relative to its body's mean (NaN when there is none yet).
fn extreme_columns(n: Option<crate::solver::driver::ExtremeNode>, p: &crate::setup::Problem) -> [f64; 8] {
    match n {
        None => [f64::NAN; 8],
        Some(n) => [
            n.gid as f64,
            n.position[0],
            n.position[1],
            n.position[2],
            p.bodies.iter().position(|b| b.name == n.body).map_or(f64::NAN, |b| b as f64),
            n.supports as f64,
            n.row_ratio,
            n.mass_relative,
        ],
    }
}

/// Per-rank counts (nodes, points, ray steps done and ray targets held) and the imbalance of
/// the point cost (max / mean − 1) for `summary.json`.
fn decomposition_summary(
    per_rank: &[[u64; 4]],
    rays: &(Vec<u64>, Vec<u64>, Vec<u64>),
    dist: &crate::parallel::Decomposition,
) -> serde_json::Value {
    let ranks: Vec<serde_json::Value> = per_rank
        .iter()
        .enumerate()
        .map(|(r, c)| {
            serde_json::json!({"rank": r, "owned_nodes": c[0], "ghost_nodes": c[1],
                               "owned_points": c[2], "ghost_points": c[3],
                               "ray_steps": rays.0[r], "ray_targets": rays.1[r],
                               "rays_in_flight_owned": rays.2[r]})
        })
        .collect();
    let owned: Vec<f64> = per_rank.iter().map(|c| c[2] as f64).collect();
    let mean = owned.iter().sum::<f64>() / owned.len().max(1) as f64;
    let max = owned.iter().copied().fold(0.0, f64::max);
    let imbalance = if mean > 0.0 { max / mean - 1.0 } else { 0.0 };
    serde_json::json!({
        "method": "weighted RCB of material points (weight 1 + support size), nodes by position",
        "ranks": ranks,
        "point_imbalance": imbalance,
        "partition_fingerprint": format!("{:016x}", dist.partition.fingerprint()),
    })
}

/// Write the current step's owned node and point fields to the XDMF series (collective,
/// timed under `io`).
fn write_fields<C: Communicator>(
    series: &mut meltpoint_io::XdmfSeries,
    ray_series: Option<&mut meltpoint_io::XdmfSeries>,
    world: &C,
    run: &mut crate::solver::driver::ThermalRun<'_>,
    sc: &crate::scene::Scene,
    stages: &mut Stages,
    log: &mut OutputLog,
) -> Result<(), Failure> {
    // θ_p at the state (gathered when the last step did not keep them).
    run.point_temperatures();
    let d = run.decomposition();
    if let Some(params) = &sc.diagnostics.surface {
        let r = stages
            .time("surface", || {
                crate::diagnostics::surface::evaluate(run.problem(), run.global_problem(), d, params)
            })
            .map_err(|e| Failure::Failed(format!("surface diagnostics at step {}: {e}", run.state.step)))?;
        log.surface = Some(r);
    }
    let (no, np) = (d.n_owned_nodes(), d.n_owned_points());
    let c = &run.problem().cloud;
    let nodes = fields::Owned {
        gid: &c.node_gid[..no],
        position: &c.node_position[..no],
        temperature: &run.state.theta[..no],
    };
    let points = fields::Owned {
        gid: &c.point_gid[..np],
        position: &c.point_position[..np],
        temperature: &run.point_temperatures_kept()[..np],
    };
    stages
        .time("io", || {
            fields::write_step(
                series,
                world,
                run.state.step,
                run.state.time,
                &run.problem().material,
                nodes,
                points,
                log.surface.as_ref().filter(|_| sc.diagnostics.surface.is_some()),
            )
        })
        .map_err(|e| Failure::Output(format!("fields at step {}: {e}", run.state.step)))?;
    if let Some(rs) = ray_series {
        let rays = run.rays_in_flight().map(crate::rays::RayOutput::from_state);
        let mine = if world.rank() == 0 { rays.as_ref() } else { None };
        stages
            .time("io", || fields::write_rays(rs, world, run.state.step, run.state.time, mine))
            .map_err(|e| Failure::Output(format!("rays at step {}: {e}", run.state.step)))?;
    }
    log.field_steps += 1;
    Ok(())
}
