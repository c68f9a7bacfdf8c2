//! The thermo-elastic run's loop (one rank): set-up, steps, QoI table, fields, summary.
//! Checkpoints of a moving cloud are not written yet (the run says so at start); a stop
//! signal ends the run at the end of the current step, after its fields.

use std::collections::BTreeMap;
use std::sync::atomic::Ordering;

use mpi::traits::*;

use super::{Failure, RunContext, SimCadence, STOP_REQUESTED};
use crate::diagnostics::fields;
use crate::diagnostics::progress::Progress;
use crate::diagnostics::stages::Stages;
use crate::diagnostics::summary::{Counts, Energy};
use crate::petsc::Petsc;
use crate::scene::SceneError;
use crate::solver::mechanics::TmRun;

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
    if world.size() > 1 {
        return Err(Failure::Scene(SceneError::new(
            "physics.mechanics",
            format!(
                "thermo-elastic runs take one rank for now (points migrating between ranks is not \
                 built yet); run without mpirun or with -n 1 (got {} ranks)",
                world.size()
            ),
        )));
    }
    if ctx.restart.is_some() {
        return Err(Failure::Restart("restart of a thermo-elastic run is not built yet".into()));
    }
    let problem = stages
        .time("shape_functions", || crate::setup::build(sc, ctx.scene_dir))
        .map_err(|e| Failure::Failed(format!("setup: {e}")))?;
    let st = problem.shape.stats();
    println!("  nodes/points  : {} / {}", problem.cloud.n_nodes(), problem.cloud.n_points());
    println!("  supports/LME  : {st}");
    let mut run =
        TmRun::new(sc, problem).map_err(|e| Failure::Scene(SceneError::new("mechanics", e.to_string())))?;
    let s = *run.solid();
    println!(
        "  solid         : Neo-Hooke thermo-elastic (4.21)-(4.23), K = {:e} Pa, mu = {:e} Pa, alpha = {:e} 1/K, theta0 = {} K",
        s.bulk, s.shear, s.expansion, s.reference_temperature
    );
    let m = sc.mechanics.as_ref().expect("validated");
    println!(
        "  mechanics     : {}, stabilization eps_s = {:e} N, gravity {:?} m/s^2, {} fixed components",
        if m.inertia { "Newmark gamma = 0.5, beta = 0.25 (6.20)" } else { "quasi-static" },
        m.stabilization_N,
        m.gravity_m_s2,
        crate::setup::fixed_displacements(sc, &run.problem().bodies).len()
    );
    println!(
        "  checkpoints   : not written for thermo-elastic runs yet (restart of a moved cloud is not built)"
    );
    std::fs::create_dir_all(out).map_err(|e| Failure::Output(format!("{}: {e}", out.display())))?;
    let mut table = meltpoint_io::QoiTable::create(true, out.join("qoi.csv"), &TM_COLUMNS)
        .map_err(|e| Failure::Output(e.to_string()))?;
    let mut series = fields::series(&out.join("fields"), None).map_err(|e| Failure::Output(e.to_string()))?;
    let total = run.total_steps();
    let mut progress = Progress::new(total, sc.output.progress_every_s, world.rank());
    let mut fields_sim = SimCadence::new(sc.output.fields_every_s, 0.0);
    let every = |n: u64, step: u64| n > 0 && step % n == 0;
    let mut field_steps = 0u64;
    let q0 = run.qoi();
    let mut max_momentum_drift = 0.0f64;
    while run.state.step < total {
        run.step(petsc, stages).map_err(|e| Failure::Failed(e.to_string()))?;
        let q = run.qoi();
        for a in 0..3 {
            max_momentum_drift = max_momentum_drift.max((q.momentum[a] - q0.momentum[a]).abs());
        }
        if run.state.step % sc.output.qoi_every_steps.max(1) == 0 || run.state.step == total {
            let e = run.state.energy;
            let last = &run.last;
            table
                .row(&[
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
                ])
                .map_err(|e| Failure::Output(e.to_string()))?;
        }
        let fields_due = fields_sim.due(run.state.time);
        let stop = STOP_REQUESTED.load(Ordering::SeqCst);
        if every(sc.output.fields_every_steps, run.state.step)
            || fields_due
            || run.state.step == total
            || stop
        {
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
        if stop && run.state.step < total {
            return Err(Failure::Stopped(format!(
                "stopped by a signal at step {} (t = {:e} s); fields up to it are in {} (thermo-elastic \
                 runs write no checkpoint yet, so the run cannot continue)",
                run.state.step,
                run.state.time,
                series.xdmf_path().display()
            )));
        }
    }
    println!("fields: {}", series.xdmf_path().display());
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
    for (k, v) in [
        ("max_temperature_K", q.theta_max_K),
        ("min_temperature_K", q.theta_min_K),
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
    ] {
        qoi.insert(k.to_owned(), v);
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
    println!(
        "energy: input {:.6e} J, stored {:.6e} J (re-lumping {:.3e} J), boundary loss {:.6e} J, relative error {:.3e}",
        e.input, stored, run.relumping_J, e.boundary_loss, energy.relative_error
    );
    println!(
        "mechanics: |u|max {:.4e} m, von Mises max {:.4e} Pa, volume ratio {:.9}, momentum drift {:.3e} kg m/s, Newton per step {:?}",
        q.max_displacement_m, q.max_von_mises_Pa, q.volume_ratio, max_momentum_drift, run.newton_histogram
    );
    Ok((run.state.step, run.state.time))
}

fn write_fields<C: Communicator>(
    series: &mut meltpoint_io::XdmfSeries,
    world: &C,
    run: &TmRun,
    stages: &mut Stages,
) -> Result<(), Failure> {
    let c = &run.problem().cloud;
    let tp = run.point_temperatures();
    let (j, p, vm) = run.point_stress_fields();
    let nodes = fields::Owned { gid: &c.node_gid, position: &c.node_position, temperature: &run.state.theta };
    let points = fields::Owned { gid: &c.point_gid, position: &c.point_position, temperature: &tp };
    let m = fields::MechanicalFields {
        displacement: &run.mech.u,
        velocity: &run.mech.v,
        det_f: &j,
        pressure: &p,
        von_mises: &vm,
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
