//! `meltpoint pack PACK.toml --out DIR`: a powder layer with a size distribution, packed by
//! the built-in engine (rain deposition, then settling with overlap removal) or by the
//! LIGGGHTS DEM binary, measured (density in a window, coordination number) and written as
//! `DIR/spheres.csv` for a scene's `geometry.spheres_file`, with `DIR/packing.json`.
//!
//! The diameters are drawn by meltpoint for both engines (`(seed, stream, index)` keys), so
//! the two engines pack the same particles. Not an MPI process.

pub mod liggghts;
pub mod spec;

use std::path::{Path, PathBuf};

use crate::geometry::packing_stats::PackingReport;
use crate::geometry::{
    packing_report, rain_deposition, settle_bed, write_spheres_csv, GeometryError, PackingWindow, Particle,
    RainParams,
};
use crate::scene::SceneError;
pub use spec::{BuiltinPacking, Engine, Pack, PackSpec};

/// Exit code of bad input (the pack file or an override), naming the key.
pub const EXIT_BAD_INPUT: i32 = 2;
/// Exit code of a failed packing (LIGGGHTS missing or failing, files not written).
pub const EXIT_FAILURE: i32 = 1;

/// Command-line arguments of `meltpoint pack`.
#[derive(clap::Args, Debug, Clone)]
pub struct PackArgs {
    /// Pack file (TOML).
    pub spec: PathBuf,
    /// Output directory: spheres.csv, packing.json, liggghts/ (the DEM's input, log, dump).
    #[arg(long, default_value = "runs/pack")]
    pub out: PathBuf,
    /// The engine, overriding the file's `engine`.
    #[arg(long, value_enum)]
    pub engine: Option<Engine>,
    /// Override a key before validation: `--set count=300`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// Everything that stops `meltpoint pack`.
#[derive(Debug, thiserror::Error)]
pub enum PackError {
    /// The pack file is invalid: key path and reason.
    #[error("{0}")]
    Input(#[from] SceneError),
    /// The LIGGGHTS executable could not be started.
    #[error(
        "cannot start liggghts.binary = `{binary}`: {reason} (install the Debian package with `bash jobs/setup-debian.sh`, or set liggghts.binary)"
    )]
    LiggghtsMissing { binary: String, reason: String },
    /// LIGGGHTS ran and failed.
    #[error("liggghts failed in {dir}: {reason}; last output:\n{tail}")]
    LiggghtsFailed { dir: PathBuf, reason: String, tail: String },
    /// The LIGGGHTS dump could not be read back.
    #[error("liggghts dump {path}: {reason}")]
    Dump { path: PathBuf, reason: String },
    /// The built-in packing refused its input.
    #[error("{0}")]
    Geometry(#[from] GeometryError),
    /// A file could not be written or read.
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
}

impl PackError {
    /// An I/O error on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        PackError::Io { path: path.to_path_buf(), source }
    }

    /// The process exit code for this error.
    pub fn exit_code(&self) -> i32 {
        match self {
            PackError::Input(_) | PackError::Geometry(GeometryError::InvalidParameter { .. }) => {
                EXIT_BAD_INPUT
            }
            _ => EXIT_FAILURE,
        }
    }
}

/// A packed layer with its diagnostics.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PackResult {
    pub engine: Engine,
    pub seed: u64,
    /// Nominal median diameter the window is measured in (m).
    pub d50_m: f64,
    pub report: PackingReport,
    /// The DEM run (LIGGGHTS engine only).
    pub liggghts: Option<liggghts::DemOutcome>,
    pub liggghts_plan: Option<liggghts::DemPlan>,
    /// Wall-clock time of the packing (s).
    pub wall_s: f64,
    #[serde(skip)]
    pub particles: Vec<Particle>,
}

/// The diameters of a pack: `count` draws, or draws until their volume fills the layer at
/// [`spec::NOMINAL_FILL`].
pub fn diameters(pack: &Pack) -> Vec<f64> {
    let s = &pack.spec;
    let draw = |i: usize| pack.diameters.sample(s.seed, i as u64);
    match (s.count, s.layer_thickness_m) {
        (Some(n), _) => (0..n).map(draw).collect(),
        (None, Some(t)) => {
            let area = (s.region_max_m[0] - s.region_min_m[0]) * (s.region_max_m[1] - s.region_min_m[1]);
            let target = spec::NOMINAL_FILL * area * t;
            let (mut v, mut vol) = (Vec::new(), 0.0);
            while vol < target {
                let d = draw(v.len());
                vol += std::f64::consts::PI / 6.0 * d * d * d;
                v.push(d);
            }
            v
        }
        (None, None) => Vec::new(),
    }
}

/// Pack the layer of `pack` with `engine`; the DEM works in `dir/liggghts`.
pub fn pack(pack: &Pack, engine: Engine, dir: &Path) -> Result<PackResult, PackError> {
    let s = &pack.spec;
    let t0 = std::time::Instant::now();
    let d = diameters(pack);
    let d50 = pack.diameters.nominal_d50();
    let (particles, dem, plan) = match engine {
        Engine::Builtin => {
            let rain = rain_deposition(&RainParams {
                count: d.len(),
                diameters: pack.diameters,
                region_min: s.region_min_m,
                region_max: s.region_max_m,
                substrate_top: s.plate_z_m,
                seed: s.seed,
            })?;
            let bed = match s.builtin.packing {
                BuiltinPacking::Rain => rain,
                BuiltinPacking::Settled => settle_bed(&rain, &s.builtin.settle.params(), s.seed),
            };
            (bed.particles, None, None)
        }
        Engine::Liggghts => {
            let c = liggghts::Container {
                region_min: s.region_min_m,
                region_max: s.region_max_m,
                plate_z: s.plate_z_m,
            };
            let d_min = d.iter().copied().fold(f64::INFINITY, f64::min);
            let start = liggghts::initial_positions(&d, &c, 0.1 * d_min, s.seed);
            let (ps, out, plan) =
                liggghts::run(&d, &start, d50, &c, &s.liggghts, s.seed, &dir.join("liggghts"))?;
            (ps, Some(out), Some(plan))
        }
    };
    let w = &s.window;
    let window = PackingWindow::new(
        s.region_min_m,
        s.region_max_m,
        s.plate_z_m,
        d50,
        w.from_d50,
        w.to_d50,
        w.wall_margin_d50,
    );
    let report = packing_report(&particles, &window, s.plate_z_m, w.contact_tolerance);
    Ok(PackResult {
        engine,
        seed: s.seed,
        d50_m: d50,
        report,
        liggghts: dem,
        liggghts_plan: plan,
        wall_s: t0.elapsed().as_secs_f64(),
        particles,
    })
}

/// One line per figure, as `meltpoint pack` prints them.
pub fn describe(r: &PackResult) -> String {
    let p = &r.report;
    let mut s = format!(
        "  engine        : {:?} (seed {})\n  particles     : {} (bed height {:.1} µm, D50 {:.1} µm)\n  window        : x {:.1}..{:.1} µm, y {:.1}..{:.1} µm, z {:.1}..{:.1} µm ({} particle centres)\n  density       : {:.4} (solid fraction in the window, exact sphere–box volumes)\n  coordination  : {:.2} in the window, {:.2} over the bed (contacts with gap < {:e} (r_i + r_j))\n  max overlap   : {:.2e} of the smaller radius\n",
        r.engine,
        r.seed,
        p.particles,
        p.bed_height_m * 1e6,
        r.d50_m * 1e6,
        p.window_min_m[0] * 1e6,
        p.window_max_m[0] * 1e6,
        p.window_min_m[1] * 1e6,
        p.window_max_m[1] * 1e6,
        p.window_min_m[2] * 1e6,
        p.window_max_m[2] * 1e6,
        p.particles_in_window,
        p.density,
        p.coordination_window,
        p.coordination_all,
        p.contact_tolerance,
        p.max_relative_overlap,
    );
    if let (Some(o), Some(pl)) = (&r.liggghts, &r.liggghts_plan) {
        s.push_str(&format!(
            "  liggghts      : {} steps of {:.3e} s ({:.2} ms simulated), {}, kinetic energy {:.2e} J (stop {:.2e} J), {:.1} s wall\n",
            o.steps,
            pl.timestep_s,
            o.time_s * 1e3,
            if o.settled { "settled" } else { "NOT settled (time limit)" },
            o.kinetic_energy_J,
            pl.ke_stop_J,
            o.wall_s
        ));
    }
    s
}

/// Write `spheres.csv` and `packing.json` into `out`.
pub fn write_outputs(pack: &Pack, r: &PackResult, out: &Path) -> Result<(), PackError> {
    std::fs::create_dir_all(out).map_err(|e| PackError::io(out, e))?;
    let csv = out.join("spheres.csv");
    write_spheres_csv(&csv, &r.particles).map_err(|e| match e {
        GeometryError::Io { source, .. } => PackError::io(&csv, source),
        other => PackError::Geometry(other),
    })?;
    let json = serde_json::json!({
        "title": pack.spec.title,
        "result": r,
        "spheres_file": "spheres.csv",
        "pack_toml": pack.resolved_toml,
        "version": crate::diagnostics::summary::version_line(),
    });
    let path = out.join("packing.json");
    let text = serde_json::to_string_pretty(&json).expect("plain data serializes");
    std::fs::write(&path, text + "\n").map_err(|e| PackError::io(&path, e))
}

/// Entry point of `meltpoint pack`: returns the exit code.
pub fn main(args: &PackArgs) -> i32 {
    let run = || -> Result<(), PackError> {
        let pack = spec::load(&args.spec, &args.set)?;
        let engine = args.engine.unwrap_or(pack.spec.engine);
        println!("meltpoint pack: {} — {}", args.spec.display(), pack.spec.title);
        let r = self::pack(&pack, engine, &args.out)?;
        print!("{}", describe(&r));
        write_outputs(&pack, &r, &args.out)?;
        println!("  wrote         : {} and packing.json", args.out.join("spheres.csv").display());
        if r.liggghts.as_ref().is_some_and(|o| !o.settled) {
            eprintln!("warning: the DEM bed did not settle within liggghts.max_time_s");
        }
        Ok(())
    };
    match run() {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e}");
            e.exit_code()
        }
    }
}
