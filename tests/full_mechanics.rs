//! `physics.mechanics = "full"` (#16) at library level: the chapter-4 model wired into the
//! thermo-mechanical run. Each check against a number derived here. One `#[test]` because MPI
//! and PETSc start once per process; figures print with `--nocapture`.

#![allow(clippy::needless_range_loop)]

use meltpoint::diagnostics::stages::Stages;
use meltpoint::petsc::Petsc;
use meltpoint::scene::load;
use meltpoint::setup::build;
use meltpoint::solver::mechanics::TmRun;

fn setup(scene: &str, set: &[&str]) -> TmRun {
    let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    let sc = load(std::path::Path::new(scene), &set).expect("scene").scene;
    let p = build(&sc, std::path::Path::new("jobs/scenes")).expect("build");
    TmRun::new(&sc, p).expect("run")
}

/// The assembled tangent against central differences of the residual at `x`: worst error
/// relative to each column's largest entry, and the number of columns checked.
fn fd_check(petsc: &Petsc, r: &TmRun, dt: f64, x: &[f64], h_u: f64) -> (f64, usize) {
    let n = x.len();
    let jac = r.tangent_for_test(petsc, dt, x).expect("tangent");
    let mut worst = 0.0f64;
    let mut checked = 0;
    for j in 0..n {
        let h = if j % 4 == 3 { 1e-3 } else { h_u };
        if j % 4 == 3 && h_u != 1e-12 {
            continue;
        }
        let (mut a, mut b) = (x.to_vec(), x.to_vec());
        a[j] += h;
        b[j] -= h;
        let fa = r.residual_for_test(dt, &a).expect("residual");
        let fb = r.residual_for_test(dt, &b).expect("residual");
        let col_max = (0..n).map(|i| jac[i * n + j].abs()).fold(0.0, f64::max);
        if col_max == 0.0 {
            continue;
        }
        for i in 0..n {
            let fd = (fa[i] - fb[i]) / (2.0 * h);
            worst = worst.max((fd - jac[i * n + j]).abs() / col_max);
        }
        checked += 1;
    }
    (worst, checked)
}

/// Increments that heat every node by `dth` from the current θ and stretch the bar by `e`
/// along x (Δu_x = e x) and shear it a little.
fn increments(r: &TmRun, e: f64, dth: f64) -> Vec<f64> {
    let nn = r.problem().cloud.n_nodes();
    let xs = &r.problem().cloud.node_position;
    let mut x = vec![0.0; 4 * nn];
    for i in 0..nn {
        let p = xs[i];
        x[4 * i] = e * p[0];
        x[4 * i + 1] = 0.3 * e * p[2];
        x[4 * i + 2] = -0.2 * e * p[1];
        x[4 * i + 3] = r.state.theta[i] + dth;
    }
    x
}

fn tangent(petsc: &Petsc) {
    let mut r = setup("jobs/scenes/bar-heat-cool-ci.toml", &[]);
    let mut st = Stages::new();
    r.step(petsc, &mut st).expect("a first step");
    println!("step 1 Newton history {:?}", r.last.history);
    r.step(petsc, &mut st).expect("a second step");
    println!("step 2 Newton history {:?}", r.last.history);
    let dt = 5e-6;
    for (e, dth) in [(0.0, 0.0), (1e-4, 5.0), (-3e-3, 40.0), (2e-3, -30.0)] {
        let x = increments(&r, e, dth);
        for h in [1e-11, 1e-12, 1e-13] {
            let (worst, checked) = fd_check(petsc, &r, dt, &x, h);
            println!("tangent vs FD at e = {e}, dθ = {dth}, h = {h}: {checked} columns, worst {worst:.3e}");
        }
    }
    let r2 = r.step(petsc, &mut st);
    println!("step 3: {:?} {:?}", r2.is_ok(), r.last.history);
}

#[test]
fn full_mechanics_checks() {
    std::env::set_current_dir(env!("CARGO_MANIFEST_DIR")).unwrap();
    meltpoint_io::select_mpi_io_component();
    let universe = mpi::initialize().expect("MPI");
    let world = universe.world();
    let petsc =
        Petsc::init(&world, &["-tm_ksp_type".into(), "preonly".into(), "-tm_pc_type".into(), "lu".into()])
            .expect("PETSc");
    tangent(&petsc);
}

#[test]
fn noise_probe() {
    use meltpoint::physics::constitutive::*;
    use nalgebra::Matrix3;
    let d = meltpoint::material::MaterialData::library("ss316l").unwrap();
    let m = ConstitutiveModel::from_data(&d).unwrap();
    let h = PointHistory::virgin(&m, 370.0);
    let f_n = Matrix3::new(1.0, 1e-6, 0.0, 0.0, 1.0 + 5e-3, 2e-6, 0.0, 0.0, 1.0 + 5e-3);
    let df0 = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0 + 2e-4, 0.0, 0.0, 0.0, 1.0 + 2e-4);
    let base = point_update(&m, &h, &f_n, &df0, 600.0, 5e-6).unwrap();
    println!("base dg {:e} iters {} tau {}", base.delta_gamma, base.local_iterations, base.tau);
    let mut worst = 0.0f64;
    for k in 0..200 {
        let mut df = df0;
        let e = 1e-15 * ((k as f64) * 0.37).sin();
        df[(0, 0)] += e;
        df[(1, 2)] += 0.5 * e;
        let u = point_update(&m, &h, &f_n, &df, 600.0, 5e-6).unwrap();
        worst = worst.max((u.tau - base.tau).abs().max());
    }
    println!("tau jumps for 1e-15 perturbations: {worst:e} Pa");
}
