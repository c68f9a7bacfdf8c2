//! Named timing stages, reduced over ranks into one `-log_view`-like table.

use std::time::{Duration, Instant};

use mpi::collective::SystemOperation;
use mpi::traits::*;
use serde::Serialize;

/// Every stage meltpoint times, in table order. All ranks share this list, so the reduction
/// over ranks needs no agreement on names.
pub const STAGES: &[&str] = &[
    "setup",
    "search",
    "shape_functions",
    "decomposition",
    "assembly",
    "ksp",
    "point_update",
    "sources",
    "explicit_update",
    "rays",
    "surface",
    "diagnostics",
    "halo_exchange",
    "io",
    "stack_test",
];

/// Accumulated wall time and call count per stage on this rank.
#[derive(Debug, Clone)]
pub struct Stages {
    seconds: Vec<f64>,
    calls: Vec<u64>,
    petsc: Option<Vec<crate::petsc::LogStage>>,
}

/// One row of the reduced table.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StageRow {
    /// Stage name.
    #[serde(skip)]
    pub name: &'static str,
    /// Smallest total over ranks.
    pub seconds_min: f64,
    /// Largest total over ranks.
    pub seconds_max: f64,
    /// Calls on the rank with the most.
    pub calls: u64,
}

impl Default for Stages {
    fn default() -> Self {
        Self::new()
    }
}

impl Stages {
    /// Empty timers.
    pub fn new() -> Self {
        Self { seconds: vec![0.0; STAGES.len()], calls: vec![0; STAGES.len()], petsc: None }
    }

    /// Also push each stage as a PETSc log stage, so `-log_view` splits its events by stage.
    pub fn with_petsc(mut self, petsc: &crate::petsc::Petsc) -> Result<Self, crate::petsc::PetscError> {
        let v = STAGES.iter().map(|s| petsc.register_stage(s)).collect::<Result<_, _>>()?;
        self.petsc = Some(v);
        Ok(self)
    }

    fn index(name: &str) -> usize {
        STAGES.iter().position(|s| *s == name).unwrap_or_else(|| panic!("unknown stage {name}"))
    }

    /// Time `f` under stage `name`.
    pub fn time<T>(&mut self, name: &'static str, f: impl FnOnce() -> T) -> T {
        let i = Self::index(name);
        if let Some(p) = &self.petsc {
            let _ = p[i].push();
        }
        let t0 = Instant::now();
        let out = f();
        self.add(name, t0.elapsed());
        if let Some(p) = &self.petsc {
            let _ = p[i].pop();
        }
        out
    }

    /// Add a measured duration to `name`.
    pub fn add(&mut self, name: &'static str, d: Duration) {
        let i = Self::index(name);
        self.seconds[i] += d.as_secs_f64();
        self.calls[i] += 1;
    }

    /// Move `d` of the time measured under `from` to `into` (a part timed inside another
    /// stage, such as the halo exchanges inside an explicit update).
    pub fn carve(&mut self, from: &'static str, into: &'static str, d: Duration) {
        let (i, j) = (Self::index(from), Self::index(into));
        let d = d.as_secs_f64().min(self.seconds[i]);
        self.seconds[i] -= d;
        self.seconds[j] += d;
        self.calls[j] += 1;
    }

    /// Seconds measured on this rank under `name`.
    pub fn seconds(&self, name: &str) -> f64 {
        self.seconds[Self::index(name)]
    }

    /// Min/max over ranks of every stage that ran somewhere (collective).
    pub fn reduce<C: Communicator>(&self, comm: &C) -> Vec<StageRow> {
        let n = STAGES.len();
        let (mut mn, mut mx) = (vec![0.0; n], vec![0.0; n]);
        let mut calls = vec![0u64; n];
        comm.all_reduce_into(&self.seconds[..], &mut mn[..], SystemOperation::min());
        comm.all_reduce_into(&self.seconds[..], &mut mx[..], SystemOperation::max());
        comm.all_reduce_into(&self.calls[..], &mut calls[..], SystemOperation::max());
        (0..n)
            .filter(|&i| calls[i] > 0)
            .map(|i| StageRow { name: STAGES[i], seconds_min: mn[i], seconds_max: mx[i], calls: calls[i] })
            .collect()
    }
}

/// The stage table as text, with the share of `wall_s`.
pub fn format_table(rows: &[StageRow], wall_s: f64, ranks: i32) -> String {
    let mut s = format!(
        "------------------------------------------------------------------------------\n\
         meltpoint stages ({ranks} rank{})              min [s]      max [s]   max/wall    calls\n",
        if ranks == 1 { "" } else { "s" }
    );
    for r in rows {
        s += &format!(
            "  {:<32} {:>12.4e} {:>12.4e} {:>9.1}% {:>8}\n",
            r.name,
            r.seconds_min,
            r.seconds_max,
            100.0 * r.seconds_max / wall_s.max(1e-30),
            r.calls
        );
    }
    s += &format!("  {:<32} {:>12.4e}\n", "wall", wall_s);
    s += "------------------------------------------------------------------------------";
    s
}
