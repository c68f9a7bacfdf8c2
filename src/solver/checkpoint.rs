//! On-disk layout of a thermal run's checkpoint (on top of `meltpoint_io`'s root attributes).
//!
//! Every value that the run continues from is a checksummed column, so a flipped bit is
//! detected (attributes carry no checksum):
//!
//! | column | type | content |
//! | --- | --- | --- |
//! | `nodes/gid` | u64 `[n]` | global node ids: each rank's owned nodes, ascending, in rank order |
//! | `nodes/temperature` | f64 `[n]` | nodal θ, aligned with `nodes/gid` |
//! | `state/scalars` | f64 `[SCALARS.len()]` | time, dt, energy totals, QoI trackers (NaN = none) |
//! | `state/counters` | u64 `[COUNTERS.len()]` | step, Newton/KSP iterations, halvings, rays on |
//! | `state/fingerprint` | u64 `[4]` | node count, point count, XXH64 of node / point data |
//! | `state/scene` | text | the resolved scene TOML (also the root attribute `scene`) |
//! | `rays/scalars` | f64 `[10]` | (sum, compensation) of emitted/absorbed/escaped/terminated, speed, max move |
//! | `rays/counters` | u64 `[6]` | next level, rays created, reflections, terminated, escaped, rays in flight |
//! | `rays/{position,direction}` | f64 `[r, 3]` | rays in flight (only when `r > 0`: HDF5 cannot write an empty column collectively) |
//! | `rays/{energy,initial_energy}` | f64 `[r]` | |
//! | `rays/{reflections,level,index}` | u64 `[r]` | |
//!
//! The `rays/` group exists when the scene traces rays (`state/counters[4] = 1`). The root
//! attribute `scene_dir` is the directory relative scene paths are resolved against.
//!
//! The root attribute `state_version` is [`STATE_VERSION`]. The writer chunk table of
//! `nodes/*` (`_meltpoint_io/chunks/nodes/*`: offset, count, hash per rank) is the partition
//! of the run that wrote the file; a restart on any rank count reads every node by id.

use meltpoint_io::{AttrValue, IoError, ParFile};

use super::driver::ThermalState;
use crate::rays::{CompensatedSum, RayCheckpoint, RayState, RayTotals};
use crate::setup::Problem;

/// Version of this layout (root attribute `state_version`).
pub const STATE_VERSION: u32 = 3;

/// Names of the entries of `state/scalars`, in order.
pub const SCALARS: [&str; 13] = [
    "time_s",
    "dt_s",
    "input_J",
    "boundary_loss_J",
    "stored_start_J",
    "stored_J",
    "max_temperature_K",
    "molten_volume_m3",
    "melt_depth_m",
    "consolidation_time_s",
    "equilibrium_time_s",
    "emitted_J",
    "min_temperature_K",
];

/// Names of the entries of `state/counters`, in order.
pub const COUNTERS: [&str; 5] = ["step", "newton_iterations", "ksp_iterations", "dt_halvings", "rays"];

/// Columns every thermal checkpoint holds.
pub const REQUIRED: [&str; 6] =
    ["nodes/gid", "nodes/temperature", "state/scalars", "state/counters", "state/fingerprint", "state/scene"];

/// Why a checkpoint cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The io layer refused the file (truncated, corrupt, checksum, version, missing).
    #[error("{0}")]
    Io(#[from] IoError),
    /// The file is readable but does not fit this build or this problem.
    #[error("{0}")]
    Refused(String),
}

/// Identity of a discretization: node count, point count, XXH64 of the node positions and of
/// the point positions, volumes and masses (little-endian bytes).
pub fn fingerprint(problem: &Problem) -> [u64; 4] {
    let c = &problem.cloud;
    let mut hn = meltpoint_io::hash::Xxh64::new(0);
    for x in &c.node_position {
        for v in x {
            hn.update(&v.to_le_bytes());
        }
    }
    let mut hp = meltpoint_io::hash::Xxh64::new(0);
    for x in &c.point_position {
        for v in x {
            hp.update(&v.to_le_bytes());
        }
    }
    for v in c.point_volume.iter().chain(&c.point_mass) {
        hp.update(&v.to_le_bytes());
    }
    [c.n_nodes() as u64, c.n_points() as u64, hn.digest(), hp.digest()]
}

fn opt(v: Option<f64>) -> f64 {
    v.unwrap_or(f64::NAN)
}

fn unopt(v: f64) -> Option<f64> {
    if v.is_nan() {
        None
    } else {
        Some(v)
    }
}

fn flat3(v: &[[f64; 3]]) -> Vec<f64> {
    v.iter().flatten().copied().collect()
}

fn unflat3(v: &[f64]) -> Vec<[f64; 3]> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// Writes the state columns into an open checkpoint (collective over the file's communicator):
/// every rank its owned nodes, `root` (one rank) the replicated scalars and rays.
pub fn write_state(
    f: &mut ParFile,
    s: &ThermalState,
    dt: f64,
    fingerprint: [u64; 4],
    scene: &str,
    root: bool,
) -> Result<(), IoError> {
    f.set_attr("/", "state_version", &AttrValue::U32(STATE_VERSION))?;
    f.write_column("nodes/gid", 1, &s.node_gid)?;
    f.write_column("nodes/temperature", 1, &s.theta)?;
    let only = |v: &[f64]| if root { v.to_vec() } else { Vec::new() };
    let only_u = |v: &[u64]| if root { v.to_vec() } else { Vec::new() };
    let scalars = [
        s.time,
        dt,
        s.input,
        s.boundary_loss,
        s.stored_start,
        s.stored,
        s.max_temperature,
        s.molten_volume,
        s.melt_depth,
        opt(s.consolidation_time),
        opt(s.equilibrium_time),
        s.emitted,
        s.min_temperature,
    ];
    f.write_column("state/scalars", 1, &only(&scalars))?;
    let counters = [s.step, s.newton_iterations, s.ksp_iterations, s.halvings, u64::from(s.rays.is_some())];
    f.write_column("state/counters", 1, &only_u(&counters))?;
    f.write_column("state/fingerprint", 1, &only_u(&fingerprint))?;
    f.write_text("state/scene", scene)?;
    if let Some(r) = &s.rays {
        let st = &r.rays;
        // HDF5 cannot write an empty contiguous dataset collectively: the per-ray columns
        // are written only when rays are in flight (their count is in `rays/counters`).
        if !st.is_empty() {
            write_rays(f, st, root)?;
        }
        let t = &r.totals;
        let sums = [
            t.emitted.sum,
            t.emitted.comp,
            t.absorbed.sum,
            t.absorbed.comp,
            t.escaped.sum,
            t.escaped.comp,
            t.terminated.sum,
            t.terminated.comp,
            r.speed_m_s,
            r.max_move_m,
        ];
        f.write_column("rays/scalars", 1, &only(&sums))?;
        let counts =
            [r.next_level, t.rays_created, t.reflections, t.rays_terminated, t.rays_escaped, st.len() as u64];
        f.write_column("rays/counters", 1, &only_u(&counts))?;
    }
    Ok(())
}

/// The rays in flight (replicated on every rank: `root` writes them).
fn write_rays(f: &mut ParFile, st: &RayState, root: bool) -> Result<(), IoError> {
    let f64s = |v: Vec<f64>| if root { v } else { Vec::new() };
    let u64s = |v: Vec<u64>| if root { v } else { Vec::new() };
    f.write_column("rays/position", 3, &f64s(flat3(&st.position)))?;
    f.write_column("rays/direction", 3, &f64s(flat3(&st.direction)))?;
    f.write_column("rays/energy", 1, &f64s(st.energy.clone()))?;
    f.write_column("rays/initial_energy", 1, &f64s(st.initial_energy.clone()))?;
    f.write_column("rays/reflections", 1, &u64s(st.reflections.iter().map(|&v| u64::from(v)).collect()))?;
    f.write_column("rays/level", 1, &u64s(st.level.clone()))?;
    f.write_column("rays/index", 1, &u64s(st.index.iter().map(|&v| u64::from(v)).collect()))
}

fn read_rays(f: &mut ParFile, n: usize) -> Result<RayState, CheckpointError> {
    if n == 0 {
        return Ok(RayState::default());
    }
    let position = unflat3(&exact(f.read_all::<f64>("rays/position")?, 3 * n, "rays/position")?);
    let direction = unflat3(&exact(f.read_all::<f64>("rays/direction")?, 3 * n, "rays/direction")?);
    let energy = exact(f.read_all::<f64>("rays/energy")?, n, "rays/energy")?;
    let initial_energy = exact(f.read_all::<f64>("rays/initial_energy")?, n, "rays/initial_energy")?;
    let reflections =
        to_u32(exact(f.read_all::<u64>("rays/reflections")?, n, "rays/reflections")?, "rays/reflections")?;
    let level = exact(f.read_all::<u64>("rays/level")?, n, "rays/level")?;
    let index = to_u32(exact(f.read_all::<u64>("rays/index")?, n, "rays/index")?, "rays/index")?;
    Ok(RayState { position, direction, energy, initial_energy, reflections, level, index })
}

fn exact<T>(v: Vec<T>, n: usize, what: &str) -> Result<Vec<T>, CheckpointError> {
    if v.len() == n {
        Ok(v)
    } else {
        Err(CheckpointError::Refused(format!("{what} holds {} values, expected {n}", v.len())))
    }
}

fn to_u32(v: Vec<u64>, what: &str) -> Result<Vec<u32>, CheckpointError> {
    v.into_iter()
        .map(|x| u32::try_from(x).map_err(|_| CheckpointError::Refused(format!("{what}: {x} out of range"))))
        .collect()
}

/// Reads what [`write_state`] wrote: the state, the stored dt and the fingerprint. Every
/// column's checksum is verified on the way.
pub fn read_state(f: &mut ParFile) -> Result<(ThermalState, f64, [u64; 4]), CheckpointError> {
    let v = f.attr_u64("/", "state_version").map_err(|_| {
        CheckpointError::Refused(format!(
            "{}: no state_version attribute (not a thermal checkpoint)",
            f.path().display()
        ))
    })?;
    if v != u64::from(STATE_VERSION) {
        return Err(CheckpointError::Refused(format!(
            "{}: state_version {v}, this build reads {STATE_VERSION}",
            f.path().display()
        )));
    }
    let node_gid = f.read_all::<u64>("nodes/gid")?;
    let theta = exact(f.read_all::<f64>("nodes/temperature")?, node_gid.len(), "nodes/temperature")?;
    let sc = exact(f.read_all::<f64>("state/scalars")?, SCALARS.len(), "state/scalars")?;
    let ct = exact(f.read_all::<u64>("state/counters")?, COUNTERS.len(), "state/counters")?;
    let fp = exact(f.read_all::<u64>("state/fingerprint")?, 4, "state/fingerprint")?;
    let rays = if ct[4] != 0 {
        let s = exact(f.read_all::<f64>("rays/scalars")?, 10, "rays/scalars")?;
        let c = exact(f.read_all::<u64>("rays/counters")?, 6, "rays/counters")?;
        let n = usize::try_from(c[5])
            .map_err(|_| CheckpointError::Refused("rays/counters: bad ray count".into()))?;
        let rays = read_rays(f, n)?;
        let cs = |i: usize| CompensatedSum { sum: s[i], comp: s[i + 1] };
        Some(RayCheckpoint {
            next_level: c[0],
            rays,
            totals: RayTotals {
                emitted: cs(0),
                absorbed: cs(2),
                escaped: cs(4),
                terminated: cs(6),
                rays_created: c[1],
                reflections: c[2],
                rays_terminated: c[3],
                rays_escaped: c[4],
            },
            speed_m_s: s[8],
            max_move_m: s[9],
        })
    } else {
        None
    };
    let state = ThermalState {
        node_gid,
        theta,
        time: sc[0],
        step: ct[0],
        input: sc[2],
        boundary_loss: sc[3],
        stored_start: sc[4],
        stored: sc[5],
        max_temperature: sc[6],
        min_temperature: sc[12],
        molten_volume: sc[7],
        melt_depth: sc[8],
        consolidation_time: unopt(sc[9]),
        equilibrium_time: unopt(sc[10]),
        newton_iterations: ct[1],
        ksp_iterations: ct[2],
        halvings: ct[3],
        emitted: sc[11],
        rays,
    };
    Ok((state, sc[1], [fp[0], fp[1], fp[2], fp[3]]))
}
