//! The thermo-elastic run's loop (one rank): set-up or restart, steps, QoI table, fields,
//! checkpoints of the moved cloud (the cadences of `output.*`, a final one, and one on a stop
//! signal), summary.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Instant;

use mpi::traits::*;

use super::{announce_cooled, stops_cooled, Failure, RunContext, SimCadence, STOP_REQUESTED};
use crate::diagnostics::fields;
use crate::diagnostics::progress::Progress;
use crate::diagnostics::stages::Stages;
use crate::diagnostics::summary::{Counts, Energy};
use crate::petsc::Petsc;
use crate::scene::SceneError;
use crate::solver::mechanics::TmRun;

/// `println!` on rank 0 only.
macro_rules! say {
    ($root:expr, $($t:tt)*) => {
        if $root {
            println!($($t)*);
        }
    };
}

/// Columns of `qoi.csv` of a thermo-elastic run.
pub const TM_COLUMNS: [&str; 20] = [
    "step",
    "time_s",
    "max_temperature_K",
    "min_temperature_K",
    "input_J",
    "stored_J",
    "boundary_loss_J",
    "relumping_J",
    "max_displacement_m",
    "max_von_mises_Pa",
    "mean_pressure_Pa",
    "volume_ratio",
    "min_det_F",
    "momentum_x_kg_m_s",
    "momentum_y_kg_m_s",
    "momentum_z_kg_m_s",
    "kinetic_J",
    "elastic_J",
    "newton_iterations",
    "ksp_iterations",
];

/// Columns `qoi.csv` adds under `physics.mechanics = "full"` (after [`TM_COLUMNS`]).
pub const FULL_COLUMNS: [&str; 9] = [
    "liquid_max_von_mises_Pa",
    "plastic_strain_m3",
    "max_plastic_strain",
    "phase_fraction_solid",
    "phase_fraction_visco_plastic",
    "phase_fraction_mushy",
    "phase_fraction_liquid",
    "phase_fraction_vapor",
    "resolidified_fraction",
];

/// The values of [`FULL_COLUMNS`].
fn full_values(c: &crate::solver::mechanics::ConstitutiveQoi) -> [f64; 9] {
    let f = c.phase_fraction;
    [
        c.liquid_max_von_mises_Pa,
        c.plastic_strain_m3,
        c.max_plastic_strain,
        f[0],
        f[1],
        f[2],
        f[3],
        f[4],
        c.resolidified_fraction,
    ]
}

/// Runs a thermo-elastic scene on one rank; returns (steps, simulated time).
pub(super) fn run<C>(
    petsc: &Petsc,
    world: &C,
    ctx: &RunContext<'_>,
    stages: &mut Stages,
    qoi: &mut BTreeMap<String, f64>,
    counts: &mut Counts,
    energy: &mut Energy,
) -> Result<(u64, f64), Failure>
where
    C: Communicator,
{
    let sc = &ctx.loaded.scene;
    let out = ctx.out;
    let root = world.rank() == 0;
    let problem = stages
        .time("shape_functions", || crate::setup::build(sc, ctx.scene_dir))
        .map_err(|e| Failure::Failed(format!("setup: {e}")))?;
    let fingerprint = crate::solver::checkpoint::fingerprint(&problem);
    let st = problem.shape.stats();
    if root {
        say!(root, "  nodes/points  : {} / {}", problem.cloud.n_nodes(), problem.cloud.n_points());
        say!(root, "  supports/LME  : {st}");
    }
    let mut run =
        TmRun::new(sc, problem).map_err(|e| Failure::Scene(SceneError::new("mechanics", e.to_string())))?;
    if world.size() > 1 {
        // Every rank holds the whole (replicated) state; the assembly and the solves are
        // shared, and the moved cloud is partitioned afresh every step.
        run = run.with_ranks(world.duplicate());
    }
    let s = *run.solid();
    if let Some(cm) = run.model() {
        say!(
            root,
            "  solid         : chapter 4: J2 on Neo-Hooke with thermal softening (4.25)-(4.27), Bingham eta_p = {:e} Pa s (4.33) from {:.0} K, mushy [{}, {}) K, Newtonian liquid eta = {:e} Pa s (4.24), fading memory (4.5); sigma_Y0 = {:e} Pa at {} K, H = {:e} Pa, E({} K) = {:e} Pa, nu = {}",
            cm.plastic_viscosity,
            0.5 * cm.melting_temperature,
            cm.solidus,
            cm.liquidus,
            cm.liquid_viscosity,
            cm.yield_stress,
            cm.yield_reference_temperature,
            cm.hardening,
            s.reference_temperature,
            cm.young_modulus(s.reference_temperature),
            cm.poisson
        );
    } else {
        say!(
            root,
            "  solid         : Neo-Hooke thermo-elastic (4.21)-(4.23), K = {:e} Pa, mu = {:e} Pa, alpha = {:e} 1/K, theta0 = {} K",
            s.bulk, s.shear, s.expansion, s.reference_temperature
        );
    }
    let m = sc.mechanics.as_ref().expect("validated");
    say!(
        root,
        "  mechanics     : {}, stabilization eps_s = {:e} N, gravity {:?} m/s^2, {} fixed components",
        if m.inertia { "Newmark gamma = 0.5, beta = 0.25 (6.20)" } else { "quasi-static" },
        m.stabilization_N,
        m.gravity_m_s2,
        crate::setup::fixed_displacements(sc, &run.problem().bodies).len()
    );
    if let Some(r) = ctx.restart {
        let refuse = |e: &dyn std::fmt::Display| {
            Failure::Restart(format!("cannot restart from {}: {e}", r.path.display()))
        };
        let (t, m, fp) = stages.time("io", || -> Result<_, Failure> {
            use crate::solver::checkpoint::{read_mechanics, read_state, REQUIRED};
            let mut reader =
                meltpoint_io::CheckpointReader::open(world, &r.path, &REQUIRED).map_err(|e| refuse(&e))?;
            let (t, _dt, fp) = read_state(reader.file()).map_err(|e| refuse(&e))?;
            let m =
                read_mechanics(reader.file(), t.node_gid.len(), t.point_gid.len()).map_err(|e| refuse(&e))?;
            reader.close().map_err(|e| refuse(&e))?;
            Ok((t, m, fp))
        })?;
        if fp != fingerprint {
            return Err(refuse(&"the scene does not rebuild the run's initial cloud (fingerprint differs)"));
        }
        run.restore(t, m).map_err(|e| refuse(&e))?;
        if run.state.time > sc.time.end_s {
            return Err(refuse(&format!(
                "it is at t = {:e} s, past time.end_s = {:e} s",
                run.state.time, sc.time.end_s
            )));
        }
        say!(
            root,
            "  restarted     : step {}, t = {:e} s (moved cloud, stored supports and shape functions)",
            run.state.step,
            run.state.time
        );
    }
    std::fs::create_dir_all(out).map_err(|e| Failure::Output(format!("{}: {e}", out.display())))?;
    let restart_step = ctx.restart.map(|_| run.state.step);
    let csv_path = out.join("qoi.csv");
    let probes = &sc.diagnostics.probes;
    let mut columns: Vec<String> = TM_COLUMNS.iter().map(|c| c.to_string()).collect();
    if run.model().is_some() {
        columns.extend(FULL_COLUMNS.iter().map(|c| c.to_string()));
    }
    for p in probes {
        for q in ["ux_m", "uy_m", "uz_m", "temperature_K"] {
            columns.push(format!("probe_{}_{q}", p.name));
        }
    }
    let columns: Vec<&str> = columns.iter().map(String::as_str).collect();
    let mut table = match restart_step {
        Some(s) if csv_path.exists() => {
            meltpoint_io::QoiTable::append(root, &csv_path, &columns, Some(s as f64))
        }
        _ => meltpoint_io::QoiTable::create(root, &csv_path, &columns),
    }
    .map_err(|e| Failure::Output(e.to_string()))?;
    let mut series =
        fields::series(&out.join("fields"), restart_step).map_err(|e| Failure::Output(e.to_string()))?;
    let writer =
        meltpoint_io::CheckpointWriter::new(out.join("checkpoints"), sc.output.keep_checkpoints as usize)
            .map_err(|e| Failure::Output(e.to_string()))?;
    let mut checkpoints = Vec::new();
    let mut ckpt_sim = SimCadence::new(sc.output.checkpoint_every_s, run.state.time);
    let mut last_ckpt_wall = Instant::now();
    let total = run.total_steps();
    let mut progress = Progress::new(total, sc.output.progress_every_s, world.rank());
    let mut fields_sim = SimCadence::new(sc.output.fields_every_s, run.state.time);
    let every = |n: u64, step: u64| n > 0 && step % n == 0;
    let mut field_steps = 0u64;
    let q0 = run.qoi();
    let mut max_momentum_drift = 0.0f64;
    while run.state.step < total {
        run.step(petsc, stages).map_err(|e| Failure::Failed(e.to_string()))?;
        // `time.stop_when_cooled`: the cooling time ends the run like its last step.
        let cooled = stops_cooled(sc, &run.state.qoi);
        let final_step = run.state.step == total || cooled;
        let q = run.qoi();
        for a in 0..3 {
            max_momentum_drift = max_momentum_drift.max((q.momentum[a] - q0.momentum[a]).abs());
        }
        if run.state.step % sc.output.qoi_every_steps.max(1) == 0 || final_step {
            let e = run.state.energy;
            let last = &run.last;
            let mut row = vec![
                run.state.step as f64,
                run.state.time,
                q.theta_max_K,
                q.theta_min_K,
                e.input,
                e.stored - e.stored_start,
                e.boundary_loss,
                run.relumping_J,
                q.max_displacement_m,
                q.max_von_mises_Pa,
                q.mean_pressure_Pa,
                q.volume_ratio,
                q.min_det_f,
                q.momentum[0],
                q.momentum[1],
                q.momentum[2],
                q.kinetic_J,
                q.elastic_J,
                last.newton.iter().sum::<usize>() as f64,
                last.ksp as f64,
            ];
            if let Some(c) = &q.constitutive {
                row.extend(full_values(c));
            }
            for p in probes {
                let (u, t) = run.probe(&p.position_m).unwrap_or(([f64::NAN; 3], f64::NAN));
                row.extend([u[0], u[1], u[2], t]);
            }
            table.row(&row).map_err(|e| Failure::Output(e.to_string()))?;
        }
        let fields_due = fields_sim.due(run.state.time);
        let stop = STOP_REQUESTED.load(Ordering::SeqCst);
        if every(sc.output.fields_every_steps, run.state.step) || fields_due || final_step || stop {
            write_fields(&mut series, world, &run, stages)?;
            field_steps += 1;
        }
        progress.update(
            run.state.step,
            run.state.time,
            &format!(
                "θmax {:.1} K, |u|max {:.3e} m, Newton {:?}",
                q.theta_max_K, q.max_displacement_m, run.last.newton
            ),
        );
        let wall_due =
            sc.output.checkpoint_wall_s.is_some_and(|w| last_ckpt_wall.elapsed().as_secs_f64() >= w);
        let sim_due = ckpt_sim.due(run.state.time);
        if (every(sc.output.checkpoint_every_steps, run.state.step) || sim_due || wall_due || stop)
            && !final_step
        {
            let p = write_checkpoint(world, &writer, &run, ctx, fingerprint, stages)?;
            checkpoints.push(serde_json::json!({"step": run.state.step, "path": p.display().to_string()}));
            last_ckpt_wall = Instant::now();
            if stop {
                say!(
                    root,
                    "stopped by signal at step {} (t = {:e} s): checkpoint {}",
                    run.state.step,
                    run.state.time,
                    p.display()
                );
                return Err(Failure::Stopped(format!(
                    "checkpoint at step {} written to {}; continue with `meltpoint run --restart {} --out {}`",
                    run.state.step,
                    p.display(),
                    p.display(),
                    out.display()
                )));
            }
        }
        if cooled {
            if root {
                announce_cooled(sc, run.state.time, run.state.step);
            }
            break;
        }
    }
    if field_steps == 0 {
        write_fields(&mut series, world, &run, stages)?;
        field_steps += 1;
    }
    let p = write_checkpoint(world, &writer, &run, ctx, fingerprint, stages)?;
    checkpoints.push(serde_json::json!({"step": run.state.step, "path": p.display().to_string()}));
    say!(root, "checkpoint: {}", p.display());
    say!(root, "fields: {}", series.xdmf_path().display());
    let q = run.qoi();
    let e = run.state.energy;
    let stored = e.stored - e.stored_start;
    // Re-lumping on new supports moves nodal enthalpy without a source; the audit counts it.
    let balance = e.input - e.boundary_loss - (stored - run.relumping_J);
    *energy = Energy {
        input_J: e.input,
        stored_J: stored,
        boundary_loss_J: e.boundary_loss,
        relative_error: balance.abs() / e.input.abs().max(stored.abs()).max(f64::MIN_POSITIVE),
        extra: [
            ("relumping_J".to_owned(), run.relumping_J),
            ("kinetic_J".to_owned(), q.kinetic_J),
            ("elastic_J".to_owned(), q.elastic_J),
        ]
        .into_iter()
        .collect(),
    };
    // Peak and lowest θ over the run, melt depth, consolidation and cooling times.
    qoi.extend(run.state.qoi.to_map());
    for (k, v) in [
        ("end_max_temperature_K", q.theta_max_K),
        ("end_min_temperature_K", q.theta_min_K),
        ("max_displacement_m", q.max_displacement_m),
        ("max_von_mises_Pa", q.max_von_mises_Pa),
        ("mean_pressure_Pa", q.mean_pressure_Pa),
        ("volume_ratio", q.volume_ratio),
        ("min_det_F", q.min_det_f),
        ("momentum_x_kg_m_s", q.momentum[0]),
        ("momentum_y_kg_m_s", q.momentum[1]),
        ("momentum_z_kg_m_s", q.momentum[2]),
        ("max_momentum_drift_kg_m_s", max_momentum_drift),
        ("kinetic_J", q.kinetic_J),
        ("elastic_J", q.elastic_J),
        ("absorbed_energy_J", e.input),
        ("wall_force_x_N", q.wall_force_N[0]),
        ("wall_force_y_N", q.wall_force_N[1]),
        ("wall_force_z_N", q.wall_force_N[2]),
    ] {
        qoi.insert(k.to_owned(), v);
    }
    if let Some(c) = &q.constitutive {
        for (k, v) in FULL_COLUMNS.iter().zip(full_values(c)) {
            qoi.insert((*k).to_owned(), v);
        }
    }
    counts.nodes = run.problem().cloud.n_nodes() as u64;
    counts.points = run.problem().cloud.n_points() as u64;
    let x = &mut counts.extra;
    x.insert("support_size_min_median_max".into(), serde_json::json!(st.support_size));
    x.insert("newton_iterations".into(), serde_json::json!(run.state.counters.newton_iterations));
    x.insert("ksp_iterations".into(), serde_json::json!(run.state.counters.ksp_iterations));
    x.insert("dt_halvings".into(), serde_json::json!(run.state.counters.dt_halvings));
    x.insert("newton_histogram".into(), serde_json::json!(run.newton_histogram));
    x.insert("assembly_mallocs".into(), serde_json::json!(run.assembly_mallocs));
    x.insert("rebuild_support_enlargements".into(), serde_json::json!(run.rebuild_enlargements));
    x.insert("field_steps".into(), serde_json::json!(field_steps));
    x.insert("checkpoints".into(), serde_json::Value::Array(checkpoints));
    if let Some(r) = ctx.restart {
        x.insert("restarted_from_step".into(), serde_json::json!(r.step));
    }
    say!(
        root,
        "energy: input {:.6e} J, stored {:.6e} J (re-lumping {:.3e} J), boundary loss {:.6e} J, relative error {:.3e}",
        e.input, stored, run.relumping_J, e.boundary_loss, energy.relative_error
    );
    say!(
        root,
        "mechanics: |u|max {:.4e} m, von Mises max {:.4e} Pa, volume ratio {:.9}, momentum drift {:.3e} kg m/s, Newton per step {:?}",
        q.max_displacement_m, q.max_von_mises_Pa, q.volume_ratio, max_momentum_drift, run.newton_histogram
    );
    Ok((run.state.step, run.state.time))
}

/// Writes a checkpoint of the moved cloud (thermal columns + mechanical ones), timed as `io`.
fn write_checkpoint<C: Communicator>(
    world: &C,
    writer: &meltpoint_io::CheckpointWriter,
    run: &TmRun,
    ctx: &RunContext<'_>,
    fingerprint: [u64; 4],
    stages: &mut Stages,
) -> Result<PathBuf, Failure> {
    let sc = &ctx.loaded.scene;
    let meta = meltpoint_io::CheckpointMeta {
        step: run.state.step,
        time: run.state.time,
        dt: sc.time.dt_s,
        seed: 0,
        scene: ctx.loaded.resolved_toml.clone(),
        meltpoint_version: format!("{} (git {})", env!("CARGO_PKG_VERSION"), env!("MELTPOINT_GIT_HASH")),
    };
    let root = world.rank() == 0;
    let (t, m) = if root { run.save() } else { run.save_nothing() };
    stages
        .time("io", || -> Result<PathBuf, meltpoint_io::IoError> {
            let mut p = writer.begin(world, &meta)?;
            let dir = ctx.scene_dir.display().to_string();
            p.file().set_attr("/", "scene_dir", &meltpoint_io::AttrValue::Str(dir))?;
            crate::solver::checkpoint::write_state(
                p.file(),
                &t,
                sc.time.dt_s,
                fingerprint,
                &ctx.loaded.resolved_toml,
                root,
            )?;
            crate::solver::checkpoint::write_mechanics(p.file(), &m, root)?;
            p.commit()
        })
        .map_err(|e| Failure::Output(format!("checkpoint at step {}: {e}", run.state.step)))
}

fn write_fields<C: Communicator>(
    series: &mut meltpoint_io::XdmfSeries,
    world: &C,
    run: &TmRun,
    stages: &mut Stages,
) -> Result<(), Failure> {
    // The state is replicated: rank 0 writes every row, the others none.
    let c = &run.problem().cloud;
    let tp = run.point_temperatures();
    let (j, p, vm) = run.point_stress_fields();
    let (n, np) = if world.rank() == 0 { (c.n_nodes(), c.n_points()) } else { (0, 0) };
    let nodes = fields::Owned {
        gid: &c.node_gid[..n],
        position: &c.node_position[..n],
        temperature: &run.state.theta[..n],
    };
    let points =
        fields::Owned { gid: &c.point_gid[..np], position: &c.point_position[..np], temperature: &tp[..np] };
    let full = run.model().is_some();
    let hist = &run.mech.history;
    let alpha: Vec<f64> = hist.iter().map(|h| h.alpha).collect();
    let phase: Vec<u8> = hist.iter().map(|h| h.phase.code()).collect();
    let resol: Vec<u8> = hist.iter().map(|h| h.resolidified as u8).collect();
    let stress: Vec<f64> = if full {
        (0..c.n_points()).flat_map(|k| run.point_stress(k).map_or([f64::NAN; 9], |s| row9(&s))).collect()
    } else {
        Vec::new()
    };
    let m = fields::MechanicalFields {
        displacement: &run.mech.u[..n],
        velocity: &run.mech.v[..n],
        det_f: &j[..np],
        pressure: &p[..np],
        von_mises: &vm[..np],
        constitutive: full.then(|| fields::ConstitutiveFields {
            plastic_strain: &alpha[..np],
            mechanical_phase: &phase[..np],
            resolidified: &resol[..np],
            stress: &stress[..9 * np],
        }),
    };
    stages
        .time("io", || {
            fields::write_mechanical_step(
                series,
                world,
                run.state.step,
                run.state.time,
                &run.problem().material,
                nodes,
                points,
                m,
            )
        })
        .map_err(|e| Failure::Output(format!("fields at step {}: {e}", run.state.step)))?;
    Ok(())
}

fn row9(a: &nalgebra::Matrix3<f64>) -> [f64; 9] {
    std::array::from_fn(|k| a[(k / 3, k % 3)])
}
