//! Migration under prescribed motion (issue #6): the distributed state of real scenes — owned
//! nodes with θ and lumped mass, owned material points with volume, mass and θ_p, and the rays
//! in flight — is moved rigidly (along the diagonal) across the part boundaries step by step; every step migrates the
//! entities to the owners of their new positions and rebalances when the cost imbalance
//! exceeds 10 %. Counts must be conserved exactly (and every id owned exactly once), and the
//! stored enthalpy Σ m_I h(θ_I) and the ray energy to 1e-12 relative.
//!
//! The checks run in `migration_checks` on however many ranks launched the binary (one under
//! plain `cargo test`); `migration_mpirun_n2/_n3` relaunch it under mpirun.

mod common;
use common::*;

use std::path::Path;

use std::time::Duration;

use meltpoint::diagnostics::stages::Stages;
use meltpoint::parallel::decompose;
use meltpoint::solver::driver::ThermalRun;
use meltpoint_decomposition::{migrate, rebalance, Entity, Placement, DEFAULT_IMBALANCE_THRESHOLD};
use mpi::collective::SystemOperation;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;

const CHILD: &str = "MELTPOINT_MIGRATION_MPI_CHILD";

fn sum(world: &SimpleCommunicator, x: f64) -> f64 {
    let mut g = 0.0;
    world.all_reduce_into(&x, &mut g, SystemOperation::sum());
    g
}

fn count(world: &SimpleCommunicator, x: usize) -> u64 {
    let mut g = 0u64;
    world.all_reduce_into(&(x as u64), &mut g, SystemOperation::sum());
    g
}

/// All gids owned over the ranks, gathered on every rank (sorted).
fn all_gids<T>(world: &SimpleCommunicator, items: &[Entity<T>]) -> Vec<u64> {
    let mine: Vec<u64> = items.iter().map(|e| e.gid).collect();
    let n = world.size() as usize;
    let mut counts = vec![0i32; n];
    world.all_gather_into(&(mine.len() as i32), &mut counts[..]);
    let total: i32 = counts.iter().sum();
    let displs: Vec<i32> = counts
        .iter()
        .scan(0, |a, &c| {
            let d = *a;
            *a += c;
            Some(d)
        })
        .collect();
    let mut all = vec![0u64; total.max(1) as usize];
    let mine = if mine.is_empty() { vec![0u64; 0] } else { mine };
    {
        let mut part = mpi::datatype::PartitionMut::new(&mut all[..], &counts[..], &displs[..]);
        world.all_gather_varcount_into(&mine[..], &mut part);
    }
    all.truncate(total as usize);
    all.sort_unstable();
    all
}

/// Runs `scene` a few steps on all ranks, then moves its state rigidly along (1, 1, 1) by
/// `shift_fraction` of its x extent per
/// step for `steps` steps (migrate + rebalance each step), checking conservation.
fn move_scene(world: &SimpleCommunicator, scene: &str, warm_steps: u64, shift_fraction: f64, steps: usize) {
    let me = world.rank();
    let text = std::fs::read_to_string(root().join(scene)).unwrap();
    let sc = meltpoint::scene::parse(&text, &[]).expect("scene").scene;
    let dir = root().join(Path::new(scene).parent().unwrap());
    let global = std::sync::Arc::new(meltpoint::setup::build(&sc, &dir).expect("build"));
    let (local, dist) = decompose(world, &global).expect("decompose");
    let local = std::sync::Arc::new(local);
    let mut partition = dist.partition.clone();
    let mut run = ThermalRun::distributed(&sc, global.clone(), local.clone(), dist).expect("run");
    let mut st = Stages::new();
    for _ in 0..warm_steps {
        run.step(None, &mut st).expect("step");
    }
    let material = &global.material;
    run.point_temperatures();
    let d = run.decomposition();
    let (no, np) = (d.n_owned_nodes(), d.n_owned_points());
    let c = &run.problem().cloud;
    let mass = run.nodal_mass();
    let mut nodes: Vec<Entity<(f64, f64)>> = (0..no)
        .map(|i| Entity {
            gid: c.node_gid[i],
            position: c.node_position[i],
            weight: 1.0,
            payload: (run.state.theta[i], mass[i]),
        })
        .collect();
    let theta_p = run.point_temperatures_kept();
    let mut points: Vec<Entity<(f64, f64, f64)>> = (0..np)
        .map(|p| Entity {
            gid: c.point_gid[p],
            position: c.point_position[p],
            weight: 1.0 + local.shape.range(p).len() as f64,
            payload: (c.point_volume[p], c.point_mass[p], theta_p[p]),
        })
        .collect();
    // Rays are replicated in the tracer: rank r starts with those whose position its part holds.
    let mut rays: Vec<Entity<f64>> = Vec::new();
    let mut ray_total = 0usize;
    if let Some(r) = run.rays_in_flight() {
        ray_total = r.len();
        for k in 0..r.len() {
            if partition.owner(&r.position[k], 0, Placement::ByPosition) == me as usize {
                rays.push(Entity {
                    gid: (r.level[k] << 32) | u64::from(r.index[k]),
                    position: r.position[k],
                    weight: 1.0,
                    payload: r.energy[k],
                });
            }
        }
    }
    let energy = |nodes: &[Entity<(f64, f64)>]| -> f64 {
        sum(world, nodes.iter().map(|e| e.payload.1 * material.enthalpy(e.payload.0)).sum::<f64>())
    };
    let volume = |pts: &[Entity<(f64, f64, f64)>]| sum(world, pts.iter().map(|e| e.payload.0).sum::<f64>());
    let ray_energy = |rays: &[Entity<f64>]| sum(world, rays.iter().map(|e| e.payload).sum::<f64>());
    let (n_nodes, n_points) = (global.cloud.n_nodes() as u64, global.cloud.n_points() as u64);
    let node_ids = all_gids(world, &nodes);
    let point_ids = all_gids(world, &points);
    let ray_ids = all_gids(world, &rays);
    assert_eq!(ray_ids.len(), ray_total, "{scene}: rays split over the parts");
    let (e0, v0, r0) = (energy(&nodes), volume(&points), ray_energy(&rays));
    assert!(e0 > 0.0 && v0 > 0.0);
    let (lo, hi) = global
        .cloud
        .node_position
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x[0]), b.max(x[0])));
    let dx = shift_fraction * (hi - lo);
    let mut moved = 0u64;
    let mut repartitions = 0;
    for step in 0..steps {
        // Diagonal, so the motion crosses a cut whatever its axis.
        for x in nodes.iter_mut().map(|e| &mut e.position).chain(points.iter_mut().map(|e| &mut e.position)) {
            x.iter_mut().for_each(|v| *v += dx);
        }
        for e in rays.iter_mut() {
            e.position.iter_mut().for_each(|v| *v += dx);
        }
        let (p, rep) =
            rebalance(world, &mut partition, points, Placement::ByGid, DEFAULT_IMBALANCE_THRESHOLD)
                .expect("rebalance");
        points = p;
        moved += count(world, rep.counts.sent);
        if rep.repartitioned {
            repartitions += 1;
            assert!(
                rep.imbalance_after <= DEFAULT_IMBALANCE_THRESHOLD + 1e-12 || world.size() == 1,
                "{scene} step {step}: imbalance {} after repartitioning",
                rep.imbalance_after
            );
        }
        let (n, _) = migrate(world, &partition, nodes, Placement::ByPosition).expect("migrate nodes");
        nodes = n;
        let (r, _) = migrate(world, &partition, rays, Placement::ByPosition).expect("migrate rays");
        rays = r;
        assert_eq!(count(world, nodes.len()), n_nodes, "{scene} step {step}: node count");
        assert_eq!(count(world, points.len()), n_points, "{scene} step {step}: point count");
        assert_eq!(all_gids(world, &nodes), node_ids, "{scene} step {step}: node ids");
        assert_eq!(all_gids(world, &points), point_ids, "{scene} step {step}: point ids");
        assert_eq!(all_gids(world, &rays), ray_ids, "{scene} step {step}: ray ids");
        for e in &points {
            assert_eq!(partition.owner(&e.position, e.gid, Placement::ByGid), me as usize);
        }
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(f64::MIN_POSITIVE);
        assert!(rel(energy(&nodes), e0) <= 1e-12, "{scene} step {step}: enthalpy {} vs {e0}", energy(&nodes));
        assert!(rel(volume(&points), v0) <= 1e-12, "{scene} step {step}: volume");
        if ray_total > 0 {
            assert!(rel(ray_energy(&rays), r0) <= 1e-12, "{scene} step {step}: ray energy");
        }
    }
    if me == 0 {
        println!(
            "{scene} on {} ranks: {n_nodes} nodes, {n_points} points, {ray_total} rays moved {steps} × {dx:.3e} m along (1,1,1); \
             {moved} point moves between ranks, {repartitions} repartitions; enthalpy {e0:.6e} J conserved",
            world.size()
        );
    }
    if world.size() > 1 {
        assert!(moved > 0, "{scene}: no point crossed a part boundary");
        assert!(repartitions > 0, "{scene}: no rebalance happened");
    }
}

/// The checks themselves, run only in the `mpirun` children of the tests below: the parent
/// test binary must not initialize MPI while its other test threads spawn processes
/// (OpenMPI's registered memory makes fork fail with EFAULT, "Bad address").
#[test]
fn migration_checks() {
    if std::env::var_os(CHILD).is_none() {
        return;
    }
    meltpoint_io::select_mpi_io_component();
    let universe = mpi::initialize().expect("MPI initialization");
    let world = universe.world();
    move_scene(&world, "jobs/scenes/cube-uniform-ci.toml", 200, 0.15, 6);
    move_scene(&world, "jobs/scenes/cube-rays-ci.toml", 300, 0.15, 6);
    if world.rank() == 0 {
        println!("migration checks passed ({} ranks)", world.size());
    }
}

fn relaunch(n: usize) {
    if std::env::var_os(CHILD).is_some() {
        return;
    }
    let exe = std::env::current_exe().expect("test binary path");
    let mut c = mpirun(n);
    c.env(CHILD, "1").current_dir(root()).arg(exe).args([
        "--exact",
        "migration_checks",
        "--test-threads",
        "1",
        "--nocapture",
    ]);
    let o = run_limited(c, Duration::from_secs(300));
    let (so, se) = text(&o);
    assert!(o.status.success(), "mpirun -n {n}:\n{so}\n{se}");
    let needle = format!("migration checks passed ({n} ranks)");
    assert!(so.contains(&needle), "no `{needle}` line:\n{so}\n{se}");
    eprintln!("{so}");
}

#[test]
fn migration_mpirun_n1() {
    relaunch(1);
}

#[test]
fn migration_mpirun_n2() {
    relaunch(2);
}

#[test]
fn migration_mpirun_n3() {
    relaunch(3);
}
