//! On-disk layout of a run's checkpoint (on top of `meltpoint_io`'s root attributes): the run
//! state ([`super::driver::RunState`]) and the cloud it lives on, every value a named,
//! checksummed column (attributes carry no checksum), no positional arrays.
//!
//! | column | type | content |
//! | --- | --- | --- |
//! | `nodes/{gid,temperature}` | u64 / f64 `[n]` | each rank's owned nodes, ascending gid, in rank order |
//! | `nodes/position` | f64 `[n, 3]` | their positions |
//! | `points/{gid,volume,mass}` | u64 / f64 `[p]` | each rank's owned material points |
//! | `points/position` | f64 `[p, 3]` | their positions |
//! | `state/{time_s,dt_s,emitted_J}` | f64 `[1]` | time, step length, laser energy emitted |
//! | `state/{step,rays_on}` | u64 `[1]` | steps done; 1 when the `rays/` group exists |
//! | `energy/{input,boundary_loss,stored_start,stored}_J` | f64 `[1]` | energy totals |
//! | `qoi/{max_temperature_K,min_temperature_K,molten_volume_m3,melt_depth_m,consolidation_time_s,equilibrium_time_s}` | f64 `[1]` | QoI trackers (NaN = not reached) |
//! | `qoi/{point_max_temperature_K,point_min_temperature_K}` | f64 `[1]` | point-temperature extremes |
//! | `qoi/{melted,coldest_node,hottest_node,max_nodes_below_initial}` | u64 `[1]` | 1 once anything melted; gids of the extreme nodes (2⁶⁴−1 = none); most nodes below θ0 − 1 K |
//! | `counters/{newton_iterations,ksp_iterations,dt_halvings,line_search_backtracks}` | u64 `[1]` | work counters |
//! | `state/fingerprint` | u64 `[4]` | node count, point count, XXH64 of the initial node / point data |
//! | `state/scene` | text | the resolved scene TOML (also the root attribute `scene`) |
//! | `rays/scalars` | f64 `[10]` | (sum, compensation) of emitted/absorbed/escaped/terminated, speed, max move |
//! | `rays/counters` | u64 `[6]` | next level, rays created, reflections, terminated, escaped, rays in flight |
//! | `rays/{position,direction}` | f64 `[r, 3]` | rays in flight (only when `r > 0`: HDF5 cannot write an empty column collectively) |
//! | `rays/{energy,initial_energy}` | f64 `[r]` | |
//! | `rays/{reflections,level,index}` | u64 `[r]` | |
//! | `surface/audit` | f64 `[3]` | with a lit surface (surface flux, on-body layer): discrete and continuum energy on it [J], largest relative error of a step |
//! | `surface/deposits` | u64 `[1]` | deposits it counted (optional group: files without it restart the audit from zero) |
//! | `qoi/cooling_time_s` | f64 `[1]` | first time every node is within `diagnostics.cooled_within_K` of the ambient (NaN = not reached; optional: files without it restart it unreached) |
//! | `counters/limiter` | u64 `[2]` | limited conduction: tightening passes, steps that ran out of them (optional: files without it restart them from zero) |
//! | `qoi/pool_extents_m` | f64 `[2]` | longest and widest melt pool seen (optional: files without it restart them from zero) |
//! | `nodes/previous_temperature` | f64 `[n]` | θ^{n−1} of a two-step integrator (`time.integrator = "bdf2"`), aligned with `nodes/gid`; θ^n when `state/previous_dt_s` is 0 (optional: files without it restart without a previous step) |
//! | `state/previous_dt_s` | f64 `[1]` | Δt_{n−1} of a two-step integrator, 0 = none (the next step is backward Euler) |
//! | `energy/scheme_memory_J` | f64 `[1]` | BDF2: energy the two-step formula holds back against ∫(P − L) dt (optional: files without it restart it from zero) |
//!
//! The root attribute `scene_dir` is the directory relative scene paths are resolved against,
//! `state_version` is [`STATE_VERSION`]. The writer chunk tables of `nodes/*` and `points/*`
//! (`_meltpoint_io/chunks/...`: offset, count, hash per rank) are the partition of the run that
//! wrote the file; a restart on any rank count reads every node and point by id.

use meltpoint_io::{AttrValue, IoError, ParFile};

use super::driver::{Counters, EnergyTotals, ThermalState};
use crate::diagnostics::qoi::ThermalQoi;
use crate::rays::{CompensatedSum, RayCheckpoint, RayState, RayTotals};
use crate::setup::Problem;

/// Version of this layout (root attribute `state_version`): 4 = named columns with the cloud
/// (3 had positional `state/scalars` and `state/counters` and no cloud).
pub const STATE_VERSION: u32 = 4;

/// Columns every checkpoint holds.
pub const REQUIRED: [&str; 10] = [
    "nodes/gid",
    "nodes/temperature",
    "nodes/position",
    "points/gid",
    "points/position",
    "state/time_s",
    "state/step",
    "energy/stored_J",
    "state/fingerprint",
    "state/scene",
];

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

/// Longest and widest melt pool seen [m] (optional: files without it restart them from zero).
const POOL_EXTENTS: &str = "qoi/pool_extents_m";
const LIMITER_COUNTERS: &str = "counters/limiter";
const COOLING_TIME: &str = "qoi/cooling_time_s";
/// θ^{n−1}, Δt_{n−1} and the scheme's energy memory of a two-step integrator (optional: files
/// without them restart with no previous step).
const PREVIOUS_THETA: &str = "nodes/previous_temperature";
const PREVIOUS_DT: &str = "state/previous_dt_s";
const SCHEME_MEMORY: &str = "energy/scheme_memory_J";

/// The replicated f64 scalars of a state, by column name.
fn f64_scalars(s: &ThermalState, dt: f64) -> [(&'static str, f64); 17] {
    let (e, q) = (&s.energy, &s.qoi);
    [
        ("state/time_s", s.time),
        ("state/dt_s", dt),
        ("state/emitted_J", s.emitted),
        ("energy/input_J", e.input),
        ("energy/boundary_loss_J", e.boundary_loss),
        ("energy/stored_start_J", e.stored_start),
        ("energy/stored_J", e.stored),
        ("qoi/max_temperature_K", q.max_temperature),
        ("qoi/min_temperature_K", q.min_temperature),
        ("qoi/point_max_temperature_K", q.point_max_temperature),
        ("qoi/point_min_temperature_K", q.point_min_temperature),
        ("qoi/molten_volume_m3", q.molten_volume),
        ("qoi/melt_depth_m", q.melt_depth),
        ("qoi/consolidation_time_s", opt(q.consolidation_time)),
        ("qoi/equilibrium_time_s", opt(q.equilibrium_time)),
        // Written for readers of the file; a restart takes them from the scene.
        ("qoi/top_z_m", q.top_z),
        ("qoi/melting_temperature_K", opt(q.melting_temperature)),
    ]
}

/// The replicated u64 scalars of a state, by column name.
fn u64_scalars(s: &ThermalState) -> [(&'static str, u64); 10] {
    let c = &s.counters;
    [
        ("state/step", s.step),
        ("state/rays_on", u64::from(s.rays.is_some())),
        ("qoi/melted", u64::from(s.qoi.melted)),
        ("qoi/coldest_node", s.qoi.coldest_node.unwrap_or(u64::MAX)),
        ("qoi/hottest_node", s.qoi.hottest_node.unwrap_or(u64::MAX)),
        ("qoi/max_nodes_below_initial", s.qoi.max_nodes_below_initial),
        ("counters/newton_iterations", c.newton_iterations),
        ("counters/ksp_iterations", c.ksp_iterations),
        ("counters/dt_halvings", c.dt_halvings),
        ("counters/line_search_backtracks", c.line_search_backtracks),
    ]
}

/// Writes the state columns into an open checkpoint (collective over the file's communicator):
/// every rank its owned nodes and points, `root` (one rank) the replicated scalars and rays.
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
    f.write_column("nodes/position", 3, &flat3(&s.node_position))?;
    f.write_column("points/gid", 1, &s.point_gid)?;
    f.write_column("points/position", 3, &flat3(&s.point_position))?;
    f.write_column("points/volume", 1, &s.point_volume)?;
    f.write_column("points/mass", 1, &s.point_mass)?;
    let only = |v: &[f64]| if root { v.to_vec() } else { Vec::new() };
    let only_u = |v: &[u64]| if root { v.to_vec() } else { Vec::new() };
    for (name, v) in f64_scalars(s, dt) {
        f.write_column(name, 1, &only(&[v]))?;
    }
    for (name, v) in u64_scalars(s) {
        f.write_column(name, 1, &only_u(&[v]))?;
    }
    f.write_column("state/fingerprint", 1, &only_u(&fingerprint))?;
    f.write_text("state/scene", scene)?;
    f.write_column(POOL_EXTENTS, 1, &only(&[s.qoi.max_pool_length, s.qoi.max_pool_width]))?;
    let c = &s.counters;
    f.write_column(LIMITER_COUNTERS, 1, &only_u(&[c.limiter_passes, c.limiter_unmet_steps]))?;
    f.write_column(COOLING_TIME, 1, &only(&[s.qoi.cooling_time.unwrap_or(f64::NAN)]))?;
    let previous = if s.history.dt_s > 0.0 { &s.history.theta } else { &s.theta };
    f.write_column(PREVIOUS_THETA, 1, previous)?;
    f.write_column(PREVIOUS_DT, 1, &only(&[s.history.dt_s]))?;
    f.write_column(SCHEME_MEMORY, 1, &only(&[s.energy.scheme_memory]))?;
    if let Some(a) = &s.surface {
        f.write_column("surface/audit", 1, &only(&[a.discrete_j, a.continuum_j, a.max_relative_error]))?;
        f.write_column("surface/deposits", 1, &only_u(&[a.deposits]))?;
    }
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
            "{}: state_version {v}, this build reads {STATE_VERSION}{}",
            f.path().display(),
            if v < u64::from(STATE_VERSION) {
                " (written by an older meltpoint: rerun the scene from the start)"
            } else {
                " (written by a newer meltpoint)"
            }
        )));
    }
    let node_gid = f.read_all::<u64>("nodes/gid")?;
    let n = node_gid.len();
    let theta = exact(f.read_all::<f64>("nodes/temperature")?, n, "nodes/temperature")?;
    let node_position = unflat3(&exact(f.read_all::<f64>("nodes/position")?, 3 * n, "nodes/position")?);
    let point_gid = f.read_all::<u64>("points/gid")?;
    let p = point_gid.len();
    let point_position = unflat3(&exact(f.read_all::<f64>("points/position")?, 3 * p, "points/position")?);
    let point_volume = exact(f.read_all::<f64>("points/volume")?, p, "points/volume")?;
    let point_mass = exact(f.read_all::<f64>("points/mass")?, p, "points/mass")?;
    let mut x = std::collections::BTreeMap::new();
    // Names only: the values of a template state are ignored.
    let template = ThermalState {
        node_gid: Vec::new(),
        node_position: Vec::new(),
        theta: Vec::new(),
        point_gid: Vec::new(),
        point_position: Vec::new(),
        point_volume: Vec::new(),
        point_mass: Vec::new(),
        time: 0.0,
        step: 0,
        energy: EnergyTotals::default(),
        qoi: ThermalQoi::default(),
        counters: Counters::default(),
        emitted: 0.0,
        rays: None,
        surface: None,
        history: Default::default(),
    };
    for (name, _) in f64_scalars(&template, 0.0) {
        x.insert(name, exact(f.read_all::<f64>(name)?, 1, name)?[0]);
    }
    let mut u = std::collections::BTreeMap::new();
    for (name, _) in u64_scalars(&template) {
        u.insert(name, exact(f.read_all::<u64>(name)?, 1, name)?[0]);
    }
    let fp = exact(f.read_all::<u64>("state/fingerprint")?, 4, "state/fingerprint")?;
    let surface = if f.exists("surface/audit")? {
        let a = exact(f.read_all::<f64>("surface/audit")?, 3, "surface/audit")?;
        let d = exact(f.read_all::<u64>("surface/deposits")?, 1, "surface/deposits")?;
        Some(crate::solver::sources::SurfaceAudit {
            discrete_j: a[0],
            continuum_j: a[1],
            max_relative_error: a[2],
            deposits: d[0],
        })
    } else {
        None
    };
    // Written since session 6; older checkpoints have not seen a pool's extents.
    let pool_extents = if f.exists(POOL_EXTENTS)? {
        exact(f.read_all::<f64>(POOL_EXTENTS)?, 2, POOL_EXTENTS)?
    } else {
        vec![0.0, 0.0]
    };
    let cooling_time = if f.exists(COOLING_TIME)? {
        unopt(exact(f.read_all::<f64>(COOLING_TIME)?, 1, COOLING_TIME)?[0])
    } else {
        None
    };
    let limiter = if f.exists(LIMITER_COUNTERS)? {
        exact(f.read_all::<u64>(LIMITER_COUNTERS)?, 2, LIMITER_COUNTERS)?
    } else {
        vec![0, 0]
    };
    let previous_dt =
        if f.exists(PREVIOUS_DT)? { exact(f.read_all::<f64>(PREVIOUS_DT)?, 1, PREVIOUS_DT)?[0] } else { 0.0 };
    let history = if previous_dt > 0.0 && f.exists(PREVIOUS_THETA)? {
        crate::solver::driver::StepHistory {
            theta: exact(f.read_all::<f64>(PREVIOUS_THETA)?, n, PREVIOUS_THETA)?,
            dt_s: previous_dt,
        }
    } else {
        Default::default()
    };
    let scheme_memory = if f.exists(SCHEME_MEMORY)? {
        exact(f.read_all::<f64>(SCHEME_MEMORY)?, 1, SCHEME_MEMORY)?[0]
    } else {
        0.0
    };
    let rays = if u["state/rays_on"] != 0 {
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
    let qoi = ThermalQoi {
        max_temperature: x["qoi/max_temperature_K"],
        min_temperature: x["qoi/min_temperature_K"],
        molten_volume: x["qoi/molten_volume_m3"],
        melt_depth: x["qoi/melt_depth_m"],
        consolidation_time: unopt(x["qoi/consolidation_time_s"]),
        equilibrium_time: unopt(x["qoi/equilibrium_time_s"]),
        gap_indicator: None,
        top_z: x["qoi/top_z_m"],
        melting_temperature: unopt(x["qoi/melting_temperature_K"]),
        melted: u["qoi/melted"] != 0,
        coldest_node: Some(u["qoi/coldest_node"]).filter(|&g| g != u64::MAX),
        hottest_node: Some(u["qoi/hottest_node"]).filter(|&g| g != u64::MAX),
        point_max_temperature: x["qoi/point_max_temperature_K"],
        point_min_temperature: x["qoi/point_min_temperature_K"],
        max_nodes_below_initial: u["qoi/max_nodes_below_initial"],
        pool: None,
        max_pool_length: pool_extents[0],
        max_pool_width: pool_extents[1],
        cooled_within: None,
        cooling_time,
    };
    let state = ThermalState {
        node_gid,
        node_position,
        theta,
        point_gid,
        point_position,
        point_volume,
        point_mass,
        time: x["state/time_s"],
        step: u["state/step"],
        energy: EnergyTotals {
            input: x["energy/input_J"],
            boundary_loss: x["energy/boundary_loss_J"],
            stored_start: x["energy/stored_start_J"],
            stored: x["energy/stored_J"],
            scheme_memory,
        },
        qoi,
        counters: Counters {
            newton_iterations: u["counters/newton_iterations"],
            ksp_iterations: u["counters/ksp_iterations"],
            dt_halvings: u["counters/dt_halvings"],
            line_search_backtracks: u["counters/line_search_backtracks"],
            limiter_passes: limiter[0],
            limiter_unmet_steps: limiter[1],
        },
        emitted: x["state/emitted_J"],
        rays,
        surface,
        history,
    };
    Ok((state, x["state/dt_s"], [fp[0], fp[1], fp[2], fp[3]]))
}

/// Version of the mechanical columns (root attribute `mechanics_state`), present only in
/// checkpoints of thermo-mechanical runs: 2 adds the constitutive history of
/// `physics.mechanics = "full"` (version 1, without it, still restarts thermo-elastic scenes).
pub const MECHANICS_VERSION: u32 = 2;

/// What a thermo-elastic checkpoint holds beyond the thermal columns. A moved cloud's
/// supports, N, ∇N and λ are stored with it: each support search starts from the previous
/// support (6.36) and each LME solve from the previous λ, so they depend on the path of the
/// run, not on the positions alone, and storing them makes a restart continue bitwise.
///
/// | column | type | content |
/// | --- | --- | --- |
/// | `nodes/{displacement,velocity,acceleration}` | f64 `[n, 3]` | u, v, a |
/// | `points/deformation_gradient` | f64 `[p, 9]` | F (row-major) |
/// | `points/initial_volume` | f64 `[p]` | v_p⁰ |
/// | `points/lambda` | f64 `[p, 3]` | the LME multiplier λ_p (6.40) |
/// | `points/support_size` | u64 `[p]` | nodes in each support |
/// | `shape/node_gid` | u64 `[s]` | the supports, concatenated in point order |
/// | `shape/n`, `shape/grad_n` | f64 `[s]`, `[s, 3]` | N_I(x_p), ∇N_I(x_p) |
/// | `mechanics/scalars` | f64 `[1]` | enthalpy moved by re-lumping [J] |
/// | `mechanics/counters` | u64 `[2 + 2k]` | support enlargements, assembly mallocs, then (Newton iterations, steps) pairs |
///
/// and under `physics.mechanics = "full"` the history of [`crate::physics::constitutive::PointHistory`]:
///
/// | column | type | content |
/// | --- | --- | --- |
/// | `points/plastic_metric` | f64 `[p, 9]` | C_p⁻¹ (row-major) |
/// | `points/plastic_strain` | f64 `[p]` | α |
/// | `points/mechanical_phase` | u64 `[p]` | phase code ([`crate::physics::constitutive::Phase::code`]) |
/// | `points/melt_count` | u64 `[p]` | times melted |
/// | `points/resolidified` | u64 `[p]` | 1 if re-solidified |
/// | `points/kirchhoff_stress` | f64 `[p, 9]` | τ at the end of the step (row-major) |
#[derive(Debug, Clone, PartialEq)]
pub struct MechanicsState {
    /// u_I.
    pub displacement: Vec<[f64; 3]>,
    /// v_I.
    pub velocity: Vec<[f64; 3]>,
    /// a_I.
    pub acceleration: Vec<[f64; 3]>,
    /// F_p row-major.
    pub deformation_gradient: Vec<[f64; 9]>,
    /// v_p⁰.
    pub initial_volume: Vec<f64>,
    /// λ_p.
    pub lambda: Vec<[f64; 3]>,
    /// Support sizes.
    pub support_size: Vec<u64>,
    /// Support node gids, concatenated.
    pub support_gid: Vec<u64>,
    /// N.
    pub n: Vec<f64>,
    /// ∇N.
    pub grad_n: Vec<[f64; 3]>,
    /// Re-lumping energy [J].
    pub relumping_j: f64,
    /// Support enlargements over all rebuilds.
    pub enlargements: u64,
    /// Assembly mallocs.
    pub mallocs: u64,
    /// Newton iterations → steps.
    pub newton_histogram: Vec<(u64, u64)>,
    /// Whether the run carries the constitutive history (the same on every rank).
    pub constitutive: bool,
    /// Per-point history (`"full"`; empty otherwise and on ranks that write no rows).
    pub history: Vec<crate::physics::constitutive::PointHistory>,
    /// Per-point τ (`"full"`).
    pub tau: Vec<[f64; 9]>,
}

const HISTORY_COLUMNS: [&str; 6] = [
    "points/plastic_metric",
    "points/plastic_strain",
    "points/mechanical_phase",
    "points/melt_count",
    "points/resolidified",
    "points/kirchhoff_stress",
];

/// Writes the mechanical columns. The state of a thermo-elastic run is replicated: `root`
/// passes every row (and the scalars), the other ranks an empty state.
pub fn write_mechanics(f: &mut ParFile, m: &MechanicsState, root: bool) -> Result<(), IoError> {
    f.set_attr("/", "mechanics_state", &AttrValue::U32(MECHANICS_VERSION))?;
    f.write_column("nodes/displacement", 3, &flat3(&m.displacement))?;
    f.write_column("nodes/velocity", 3, &flat3(&m.velocity))?;
    f.write_column("nodes/acceleration", 3, &flat3(&m.acceleration))?;
    let fl: Vec<f64> = m.deformation_gradient.iter().flatten().copied().collect();
    f.write_column("points/deformation_gradient", 9, &fl)?;
    f.write_column("points/initial_volume", 1, &m.initial_volume)?;
    f.write_column("points/lambda", 3, &flat3(&m.lambda))?;
    f.write_column("points/support_size", 1, &m.support_size)?;
    f.write_column("shape/node_gid", 1, &m.support_gid)?;
    f.write_column("shape/n", 1, &m.n)?;
    f.write_column("shape/grad_n", 3, &flat3(&m.grad_n))?;
    let scalars = [m.relumping_j];
    f.write_column("mechanics/scalars", 1, if root { &scalars[..] } else { &[] })?;
    let mut c = vec![m.enlargements, m.mallocs];
    for &(k, v) in &m.newton_histogram {
        c.extend([k, v]);
    }
    f.write_column("mechanics/counters", 1, if root { &c[..] } else { &[] })?;
    if m.constitutive {
        let h = &m.history;
        let cp: Vec<f64> = h.iter().flat_map(|h| (0..9).map(move |k| h.c_p_inv[(k / 3, k % 3)])).collect();
        f.write_column(HISTORY_COLUMNS[0], 9, &cp)?;
        f.write_column(HISTORY_COLUMNS[1], 1, &h.iter().map(|h| h.alpha).collect::<Vec<_>>())?;
        f.write_column(HISTORY_COLUMNS[2], 1, &h.iter().map(|h| h.phase.code() as u64).collect::<Vec<_>>())?;
        f.write_column(HISTORY_COLUMNS[3], 1, &h.iter().map(|h| h.melt_count as u64).collect::<Vec<_>>())?;
        f.write_column(HISTORY_COLUMNS[4], 1, &h.iter().map(|h| h.resolidified as u64).collect::<Vec<_>>())?;
        let tau: Vec<f64> = m.tau.iter().flatten().copied().collect();
        f.write_column(HISTORY_COLUMNS[5], 9, &tau)?;
    }
    Ok(())
}

/// Reads what [`write_mechanics`] wrote, for `n` nodes and `p` points; refuses a checkpoint
/// without mechanical columns (a thermal run's) or of another version.
pub fn read_mechanics(f: &mut ParFile, n: usize, p: usize) -> Result<MechanicsState, CheckpointError> {
    let v = f.attr_u64("/", "mechanics_state").map_err(|_| {
        CheckpointError::Refused(format!(
            "{}: no mechanical state (a thermal run's checkpoint cannot continue a thermo-elastic scene)",
            f.path().display()
        ))
    })?;
    if !(1..=u64::from(MECHANICS_VERSION)).contains(&v) {
        return Err(CheckpointError::Refused(format!(
            "{}: mechanics_state {v}, this build reads 1 to {MECHANICS_VERSION}",
            f.path().display()
        )));
    }
    let v3 = |f: &mut ParFile, name: &str, k: usize| -> Result<Vec<[f64; 3]>, CheckpointError> {
        Ok(unflat3(&exact(f.read_all::<f64>(name)?, 3 * k, name)?))
    };
    let displacement = v3(f, "nodes/displacement", n)?;
    let velocity = v3(f, "nodes/velocity", n)?;
    let acceleration = v3(f, "nodes/acceleration", n)?;
    let fl = exact(f.read_all::<f64>("points/deformation_gradient")?, 9 * p, "points/deformation_gradient")?;
    let deformation_gradient =
        fl.chunks_exact(9).map(|c| std::array::from_fn(|i| c[i])).collect::<Vec<[f64; 9]>>();
    let initial_volume = exact(f.read_all::<f64>("points/initial_volume")?, p, "points/initial_volume")?;
    let lambda = v3(f, "points/lambda", p)?;
    let support_size = exact(f.read_all::<u64>("points/support_size")?, p, "points/support_size")?;
    let s = support_size.iter().sum::<u64>() as usize;
    let support_gid = exact(f.read_all::<u64>("shape/node_gid")?, s, "shape/node_gid")?;
    let nn = exact(f.read_all::<f64>("shape/n")?, s, "shape/n")?;
    let grad_n = v3(f, "shape/grad_n", s)?;
    let sc = exact(f.read_all::<f64>("mechanics/scalars")?, 1, "mechanics/scalars")?;
    let c = f.read_all::<u64>("mechanics/counters")?;
    if c.len() < 2 || c.len() % 2 != 0 {
        return Err(CheckpointError::Refused("mechanics/counters: bad length".into()));
    }
    let constitutive = v >= 2 && f.exists(HISTORY_COLUMNS[0])?;
    let (mut history, mut tau) = (Vec::new(), Vec::new());
    if constitutive {
        use crate::physics::constitutive::{Phase, PointHistory};
        let cp = exact(f.read_all::<f64>(HISTORY_COLUMNS[0])?, 9 * p, HISTORY_COLUMNS[0])?;
        let alpha = exact(f.read_all::<f64>(HISTORY_COLUMNS[1])?, p, HISTORY_COLUMNS[1])?;
        let phase = exact(f.read_all::<u64>(HISTORY_COLUMNS[2])?, p, HISTORY_COLUMNS[2])?;
        let melts = exact(f.read_all::<u64>(HISTORY_COLUMNS[3])?, p, HISTORY_COLUMNS[3])?;
        let resol = exact(f.read_all::<u64>(HISTORY_COLUMNS[4])?, p, HISTORY_COLUMNS[4])?;
        let t = exact(f.read_all::<f64>(HISTORY_COLUMNS[5])?, 9 * p, HISTORY_COLUMNS[5])?;
        for k in 0..p {
            let phase = Phase::from_code(phase[k]).ok_or_else(|| {
                CheckpointError::Refused(format!(
                    "{}: phase code {} of point {k}",
                    HISTORY_COLUMNS[2], phase[k]
                ))
            })?;
            history.push(PointHistory {
                c_p_inv: nalgebra::Matrix3::from_row_slice(&cp[9 * k..9 * k + 9]),
                alpha: alpha[k],
                phase,
                melt_count: u32::try_from(melts[k]).unwrap_or(u32::MAX),
                resolidified: resol[k] != 0,
            });
            tau.push(std::array::from_fn(|i| t[9 * k + i]));
        }
    }
    Ok(MechanicsState {
        constitutive,
        history,
        tau,
        displacement,
        velocity,
        acceleration,
        deformation_gradient,
        initial_volume,
        lambda,
        support_size,
        support_gid,
        n: nn,
        grad_n,
        relumping_j: sc[0],
        enlargements: c[0],
        mallocs: c[1],
        newton_histogram: c[2..].chunks_exact(2).map(|w| (w[0], w[1])).collect(),
    })
}
