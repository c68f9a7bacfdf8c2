//! `DIR/summary.json`: what ran, on what, how long, what came out.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use super::stages::StageRow;

/// Entity counts.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Counts {
    /// Nodes (global).
    pub nodes: u64,
    /// Material points (global).
    pub points: u64,
    /// Rays emitted, when rays are on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rays_emitted: Option<u64>,
    /// Further counts (LME iterations, fallbacks, enlargements, per-rank counts...).
    #[serde(flatten)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// The energy audit.
#[allow(non_snake_case)]
#[derive(Debug, Clone, Default, Serialize)]
pub struct Energy {
    /// Energy put in by sources.
    pub input_J: f64,
    /// Change of stored (lumped nodal) enthalpy.
    pub stored_J: f64,
    /// Energy lost through boundaries.
    pub boundary_loss_J: f64,
    /// |input − stored − loss| / max(|input|, tiny).
    pub relative_error: f64,
    /// Further terms (rays emitted/absorbed/escaped/...).
    #[serde(flatten)]
    pub extra: BTreeMap<String, f64>,
}

/// Versions of meltpoint and the native libraries it runs on.
#[derive(Debug, Clone, Serialize)]
pub struct Versions {
    /// meltpoint's version and git hash.
    pub meltpoint: String,
    /// The PETSc library loaded.
    pub petsc: String,
    /// The MPI library.
    pub mpi: String,
    /// The HDF5 library.
    pub hdf5: String,
}

/// The run summary.
#[allow(non_snake_case)]
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Versions.
    pub version: Versions,
    /// The resolved scene (after `--set`), as a JSON tree.
    pub scene: serde_json::Value,
    /// The scene file.
    pub scene_file: String,
    /// MPI ranks.
    pub ranks: i32,
    /// Rayon threads per rank.
    pub threads: usize,
    /// Steps taken.
    pub steps: u64,
    /// Simulated time reached.
    pub simulated_time_s: f64,
    /// Wall time of the run.
    pub wall_s: f64,
    /// Entity counts.
    pub counts: Counts,
    /// Stage name → min/max seconds over ranks and calls.
    pub stages: BTreeMap<String, StageRow>,
    /// Quantities of interest, unit as key suffix (`max_temperature_K`).
    pub qoi: BTreeMap<String, f64>,
    /// Energy audit.
    pub energy: Energy,
    /// What the run was (e.g. "stack-test", "thermal").
    pub mode: String,
    /// Peak resident memory of the largest rank [bytes] (VmHWM).
    pub peak_rss_bytes: u64,
    /// Peak resident memory of every rank [bytes], in rank order (issue #18: memory per rank
    /// should fall as (N/P + halo); while the set-up is replicated it does not).
    pub peak_rss_bytes_per_rank: Vec<u64>,
}

/// This process's peak resident set size (VmHWM of /proc/self/status) in bytes; 0 if unknown.
pub fn peak_rss_bytes() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        })
        .map(|kb| kb * 1024)
        .unwrap_or(0)
}

impl Summary {
    /// Write `dir/summary.json` (rank 0 calls this).
    pub fn write(&self, dir: &Path) -> std::io::Result<()> {
        std::fs::create_dir_all(dir)?;
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        let tmp = dir.join("summary.json.tmp");
        std::fs::write(&tmp, text)?;
        std::fs::rename(tmp, dir.join("summary.json"))
    }
}

/// Stage rows keyed by name for the summary.
pub fn stage_map(rows: &[StageRow]) -> BTreeMap<String, StageRow> {
    rows.iter().map(|r| (r.name.to_owned(), r.clone())).collect()
}

/// The version line of `meltpoint --version` and of the run header: version, git hash, and
/// the native libraries built against.
pub fn version_line() -> String {
    format!(
        "{} (git {}) PETSc {} via {}, {}, {}",
        env!("CARGO_PKG_VERSION"),
        env!("MELTPOINT_GIT_HASH"),
        env!("MELTPOINT_PETSC_VERSION_BUILT"),
        env!("MELTPOINT_DEPS_ROUTE"),
        mpi_library_line(),
        crate::hdf5_version()
    )
}

/// The first line of the MPI library's version string.
pub fn mpi_library_line() -> String {
    let v = mpi::environment::library_version().unwrap_or_else(|_| "MPI (unknown)".into());
    v.lines().next().unwrap_or("").trim().trim_end_matches(',').to_owned()
}
