//! `meltpoint study STUDY.toml --out DIR`: sweep the knobs that trade speed for accuracy.
//!
//! A study names a base scene, the knobs to sweep (any scene key, `--set` semantics) and the
//! quantities of interest to record. Every case runs as its own `meltpoint run` subprocess
//! (under `mpirun -n ranks` when ranks > 1) into `DIR/cases/NN/`; a case that fails or times
//! out is recorded, not fatal. The study then writes `DIR/study.csv`, `DIR/study.json` (with
//! the Richardson estimates along refinement knobs) and PNG plots in `DIR/plots/`.
//!
//! The pieces: [`spec`] (study files), [`runner`] (subprocesses), [`richardson`] (pure
//! extrapolation), [`analysis`] (QoIs, references, errors), [`report`] (CSV/JSON), [`plot`].

pub mod analysis;
pub mod plot;
pub mod report;
pub mod richardson;
pub mod runner;
pub mod spec;

use std::path::{Path, PathBuf};

pub use spec::{Case, Knob, Mode, SizeMap, Study};

/// Exit code of bad input (the study or its scenes).
pub const EXIT_BAD_INPUT: i32 = 2;
/// Exit code when no case succeeded or the outputs could not be written.
pub const EXIT_FAILURE: i32 = 1;

/// Command-line arguments of `meltpoint study`.
#[derive(clap::Args, Debug, Clone)]
pub struct StudyArgs {
    /// Study file (TOML).
    pub study: PathBuf,
    /// Output directory: study.csv, study.json, plots/, cases/NN/.
    #[arg(long, default_value = "runs/study")]
    pub out: PathBuf,
    /// Override a scene key in every case, after the study's `set`: `--set time.end_s=1e-6`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// List the cases and their commands without running them.
    #[arg(long)]
    pub dry_run: bool,
}

/// Everything that stops a study.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The study file (or the scene every case shares) is invalid: key path and reason.
    #[error("{path}: {reason}")]
    Input {
        /// Dotted key path in the study file (`knob.0.values`), or `<file>`.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A plot could not be drawn.
    #[error("plot {path}: {reason}")]
    Plot {
        /// The PNG.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// No case succeeded.
    #[error("no case succeeded ({0} failed); see the stderr tails above and in study.json")]
    AllFailed(usize),
}

impl StudyError {
    /// A bad-input error at `path`.
    pub fn input(path: impl Into<String>, reason: impl Into<String>) -> Self {
        StudyError::Input { path: path.into(), reason: reason.into() }
    }

    /// An I/O error on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        StudyError::Io { path: path.to_path_buf(), source }
    }

    /// The process exit code for this error.
    pub fn exit_code(&self) -> i32 {
        match self {
            StudyError::Input { .. } => EXIT_BAD_INPUT,
            _ => EXIT_FAILURE,
        }
    }
}

/// Entry point of `meltpoint study`: returns the exit code. Not an MPI process itself.
pub fn main(args: &StudyArgs, petsc_args: &[String]) -> i32 {
    match run(args, petsc_args) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e}");
            e.exit_code()
        }
    }
}

/// Load the study, run every case, analyse, write the outputs.
pub fn run(args: &StudyArgs, petsc_args: &[String]) -> Result<(), StudyError> {
    let mut study = spec::load(&args.study)?;
    study.set.extend(args.set.iter().cloned());
    let cases = spec::cases(&study);
    let exe = std::env::current_exe().map_err(|e| StudyError::io(Path::new("<current exe>"), e))?;
    let plan = runner::Plan::new(&study, &exe, &args.out, petsc_args);
    println!(
        "study {}: {} case{} of {} ({} rank{} each, timeout {} s) → {}",
        study.source.display(),
        cases.len(),
        if cases.len() == 1 { "" } else { "s" },
        study.base.display(),
        study.ranks,
        if study.ranks == 1 { "" } else { "s" },
        study.timeout_s,
        args.out.display()
    );
    // Validate every case's scene in-process first: a bad override is recorded without a run;
    // a scene that no case can load is bad input for the whole study.
    let checks: Vec<Result<(), String>> = cases
        .iter()
        .map(|c| crate::scene::load(&study.base, &plan.overrides(c)).map(|_| ()).map_err(|e| e.to_string()))
        .collect();
    if let Some(Err(first)) = checks.first() {
        if checks.iter().all(Result::is_err) {
            return Err(StudyError::input("<scene>", format!("no case loads: {first}")));
        }
    }
    if args.dry_run {
        for (c, chk) in cases.iter().zip(&checks) {
            println!("case {}/{}: {}", c.index, cases.len(), plan.command_line(c));
            if let Err(e) = chk {
                println!("  invalid: {e}");
            }
        }
        return Ok(());
    }
    std::fs::create_dir_all(args.out.join("cases")).map_err(|e| StudyError::io(&args.out, e))?;
    let mut results = Vec::with_capacity(cases.len());
    let mut qoi_checked = false;
    for (c, chk) in cases.iter().zip(checks) {
        let r = plan.run_case(c, cases.len(), chk.err())?;
        // A misspelt QoI would otherwise show up only as empty columns after the whole sweep.
        if !qoi_checked && r.is_ok() {
            analysis::check_qoi_paths(&study, &r)?;
            qoi_checked = true;
        }
        results.push(r);
    }
    let analysis = analysis::analyse(&study, &cases, &results);
    report::write_csv(&args.out.join("study.csv"), &study, &cases, &results, &analysis)?;
    report::write_json(&args.out.join("study.json"), &study, &plan, &cases, &results, &analysis)?;
    let plots = plot::write_all(&args.out.join("plots"), &study, &cases, &results, &analysis);
    let plots = match plots {
        Ok(p) => p,
        Err(e) => {
            eprintln!("warning: {e}; study.csv and study.json are written");
            Vec::new()
        }
    };
    report::print_summary(&analysis);
    println!("wrote {} and {}", args.out.join("study.csv").display(), args.out.join("study.json").display());
    for p in &plots {
        println!("plot  {}", p.display());
    }
    let failed = results.iter().filter(|r| !r.is_ok()).count();
    if failed == results.len() {
        return Err(StudyError::AllFailed(failed));
    }
    Ok(())
}
