//! Thermo-elastic OTM (#13) at library level, each check against a number derived here:
//! the assembled tangent against central differences of the residual, free thermal expansion
//! against the closed form of J_θ (4.2), constrained heating against the model's hydrostatic
//! pressure, the kinematic patch test, linear momentum without external forces, and Newton's
//! quadratic convergence. One `#[test]` because MPI and PETSc start once per process; figures
//! print with `--nocapture`.

#![allow(clippy::needless_range_loop)]

use meltpoint::diagnostics::stages::Stages;
use meltpoint::petsc::Petsc;
use meltpoint::scene::load;
use meltpoint::setup::build;
use meltpoint::solver::mechanics::TmRun;
use nalgebra::Matrix3;

fn setup(scene: &str, set: &[&str]) -> TmRun {
    let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    let sc = load(std::path::Path::new(scene), &set).expect("scene").scene;
    let p = build(&sc, std::path::Path::new("jobs/scenes")).expect("build");
    TmRun::new(&sc, p).expect("run")
}

/// The scaled residual's tangent (dense, from the assembled BAIJ matrix) against central
/// differences, at a state with F_n ≠ 1, v and a ≠ 0, temperatures from 300 K to 1500 K and
/// increments of a few per cent strain; inertia and a strong stabilization on.
fn tangent(petsc: &Petsc) {
    let mut r = setup(
        "jobs/scenes/cube-expansion-ci.toml",
        &["mechanics.inertia=true", "mechanics.stabilization_N=1e-3", "heating.power_W=20"],
    );
    r.set_temperature(|x| 300.0 + 1200.0 * (x[0] / 40e-6) * (0.5 + 0.5 * x[1] / 40e-6));
    let mut st = Stages::new();
    r.step(petsc, &mut st).expect("a first step");
    let nn = r.problem().cloud.n_nodes();
    let xs = r.problem().cloud.node_position.clone();
    let mut x = vec![0.0; 4 * nn];
    for i in 0..nn {
        let p = xs[i];
        let s = 2e-2 * 40e-6;
        x[4 * i] = s * (p[1] / 40e-6).powi(2);
        x[4 * i + 1] = -s * (p[0] * p[2] / 1.6e-9);
        x[4 * i + 2] = 0.5 * s * (p[0] / 40e-6 + p[1] / 40e-6).sin();
        x[4 * i + 3] = r.state.theta[i] + 50.0 * (p[2] / 40e-6);
    }
    let dt = 5e-6;
    let f0 = r.residual_for_test(dt, &x).expect("residual");
    let jac = r.tangent_for_test(petsc, dt, &x).expect("tangent");
    assert!(f0.iter().all(|v| v.is_finite()));
    let n = 4 * nn;
    let mut worst = 0.0f64;
    let mut checked = 0;
    for j in 0..n {
        let h = if j % 4 == 3 { 1e-3 } else { 1e-12 };
        let (mut a, mut b) = (x.clone(), x.clone());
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
    println!("tangent vs central differences: {checked} columns, worst relative error {worst:.3e}");
    assert!(checked > n / 2);
    assert!(worst <= 1e-6, "tangent error {worst:e}");
}

/// Free expansion on rollers, heated uniformly and quasi-statically: F = J_θ^{1/3} 1 is the
/// exact discrete solution, so every point is stress-free and det F = exp(3 α (θ_p − θ0)).
fn free_expansion(petsc: &Petsc) {
    let mut r = setup("jobs/scenes/cube-expansion-ci.toml", &[]);
    let mut st = Stages::new();
    let mut newton = Vec::new();
    while r.state.step < r.total_steps() {
        r.step(petsc, &mut st).expect("step");
        newton.push(r.last.history.clone());
    }
    let s = *r.solid();
    let th = r.point_temperatures();
    let dtheta = th.iter().fold(0.0f64, |m, &t| m.max(t - s.reference_temperature));
    assert!(dtheta > 90.0, "heated by {dtheta} K");
    let scale = s.bulk * s.expansion * dtheta;
    let (mut worst_j, mut worst_s) = (0.0f64, 0.0f64);
    for p in 0..th.len() {
        let f = Matrix3::from_row_slice(&r.mech.f[p]);
        let exact = (3.0 * s.expansion * (th[p] - s.reference_temperature)).exp();
        worst_j = worst_j.max((f.determinant() / exact - 1.0).abs());
        let sig = r.point_stress(p).expect("not inverted");
        worst_s = worst_s.max(sig.abs().max() / scale);
    }
    let q = r.qoi();
    let exact_v = (3.0 * s.expansion * dtheta).exp();
    println!(
        "free expansion: ΔT = {dtheta:.2} K, max |det F / J_θ − 1| = {worst_j:.2e}, max |σ| / (K α ΔT) = {worst_s:.2e}, \
         volume ratio {:.9} vs J_θ {:.9}; Newton ‖F‖∞ of the last step {:?}",
        q.volume_ratio,
        exact_v,
        newton.last().unwrap()
    );
    assert!(worst_j <= 1e-6, "det F vs J_θ: {worst_j:e}");
    assert!(worst_s <= 1e-6, "stress {worst_s:e} of K α ΔT");
    assert!((q.volume_ratio / exact_v - 1.0).abs() <= 1e-6);
    assert!(newton.iter().all(|h| h.len() <= 6), "at most 5 Newton updates per step");
    // A probe off every node, at a point x fixed in space: the material there came from
    // X = x / λ (λ = J_θ^{1/3}), so u(x) = (1 − 1/λ) x exactly, as LME reproduces linear fields.
    let x = [13e-6, 21e-6, 27e-6];
    let (u, t) = r.probe(&x).expect("inside the cloud");
    let stretch = 1.0 - 1.0 / exact_v.cbrt();
    let err = (0..3).map(|a| (u[a] - stretch * x[a]).abs()).fold(0.0, f64::max) / (stretch * 27e-6);
    println!("probe at {x:?}: u = {u:?} (closed form error {err:.1e}), θ = {t:.6} K");
    assert!(err <= 1e-9, "probe u off the closed form by {err:e}");
    assert!((t - th[0]).abs() <= 1e-9 * t);
}

/// All faces held, heated uniformly: with F = 1 the model gives ln J_e = −3 α (θ − θ0) and
/// σ = (K / J) ln J_e 1 (4.22), p = 3 K α (θ − θ0), no deviator. OTM's nodal integration does
/// not satisfy (9.13), so interior nodes move: measured and bounded here, not zero.
fn constrained(petsc: &Petsc) {
    let mut r = setup("jobs/scenes/cube-constrained-ci.toml", &[]);
    let mut st = Stages::new();
    while r.state.step < r.total_steps() {
        r.step(petsc, &mut st).expect("step");
    }
    let s = *r.solid();
    let q = r.qoi();
    // Uniform heating goes by current volume, which the integration error moves a little, so
    // θ is nearly but not exactly uniform: the closed form is taken point by point.
    println!("constrained cube: θ from {:.6} K to {:.6} K", q.theta_min_K, q.theta_max_K);
    assert!(
        q.theta_max_K - q.theta_min_K < 5e-4 * (q.theta_max_K - s.reference_temperature),
        "nearly uniform"
    );
    let th = r.point_temperatures();
    let c = &r.problem().cloud;
    let vol: f64 = c.point_volume.iter().sum();
    let p_exact = th
        .iter()
        .zip(&c.point_volume)
        .map(|(t, v)| 3.0 * s.bulk * s.expansion * (t - s.reference_temperature) * v)
        .sum::<f64>()
        / vol;
    let dtheta = q.theta_max_K - s.reference_temperature;
    let rel = (q.mean_pressure_Pa / p_exact - 1.0).abs();
    println!(
        "constrained cube: mean pressure {:.6e} Pa vs closed form {p_exact:.6e} Pa (relative {rel:.2e}); \
         von Mises max {:.3e} Pa = {:.2} p; max |u| {:.2e} m (interior nodes moved by the integration error)",
        q.mean_pressure_Pa,
        q.max_von_mises_Pa,
        q.max_von_mises_Pa / p_exact,
        q.max_displacement_m
    );
    assert!(rel <= 0.02, "mean pressure off by {rel:e}");
    // The cause, (9.13): c_I = Σ_p ∇N_I v_p at inner nodes, relative to the nodal area L².
    for h in ["10e-6", "7e-6", "5e-6"] {
        let sc = load(
            std::path::Path::new("jobs/scenes/cube-constrained-ci.toml"),
            &[format!("geometry.edge_length_m={h}")],
        )
        .unwrap()
        .scene;
        let p = build(&sc, std::path::Path::new("jobs/scenes")).unwrap();
        let mut cv = vec![[0.0; 3]; p.cloud.n_nodes()];
        meltpoint::physics::mechanics::integration_constraint(&p.shape, &p.cloud.point_volume, &mut cv);
        let l2 = (p.cloud.point_volume.iter().sum::<f64>() / p.cloud.n_points() as f64).powf(2.0 / 3.0);
        let inner: Vec<f64> = p
            .cloud
            .node_position
            .iter()
            .zip(&cv)
            .filter(|(x, _)| x.iter().all(|&v| v > 1e-9 && v < 40e-6 - 1e-9))
            .map(|(_, c)| (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt() / l2)
            .collect();
        let max = inner.iter().fold(0.0f64, |m, &v| m.max(v));
        let rms = (inner.iter().map(|v| v * v).sum::<f64>() / inner.len() as f64).sqrt();
        println!(
            "(9.13) at h = {h} m: {} inner nodes, |Σ ∇N_I v_p| / L² max {max:.3}, rms {rms:.3}",
            inner.len()
        );
        assert!(max > 1e-3, "OTM violates (9.13); a zero would mean the measure is broken");
    }
    assert!(q.max_displacement_m < 1e-3 * 40e-6 * 3.0 * s.expansion * dtheta * 1e3);
}

/// Nodal increments Δu_I = G x_I of the run's current nodes.
fn affine_increment(r: &TmRun, g: &Matrix3<f64>) -> Vec<[f64; 3]> {
    r.problem()
        .cloud
        .node_position
        .iter()
        .map(|x| {
            let v = g * nalgebra::Vector3::from(*x);
            [v[0], v[1], v[2]]
        })
        .collect()
}

/// The kinematic patch test: nodal increments Δu_I = G x_I move every point with ΔF = 1 + G
/// (LME reproduces linear fields), to round-off: F, positions and volumes.
fn kinematic_patch() {
    let mut r = setup("jobs/scenes/cube-expansion-ci.toml", &["mechanics.stabilization_N=1e-3"]);
    let g = Matrix3::new(0.02, -0.01, 0.005, 0.015, -0.03, 0.0, 0.002, 0.01, 0.04);
    let one_g = Matrix3::identity() + g;
    let c0 = r.problem().cloud.clone();
    let du = affine_increment(&r, &g);
    r.impose_increment(&du, 1e-6).expect("rebuild on the moved cloud");
    let c = &r.problem().cloud;
    let (mut ef, mut ex, mut ev) = (0.0f64, 0.0f64, 0.0f64);
    for p in 0..c.n_points() {
        let f = Matrix3::from_row_slice(&r.mech.f[p]);
        ef = ef.max((f - one_g).abs().max());
        let want = one_g * nalgebra::Vector3::from(c0.point_position[p]);
        for a in 0..3 {
            ex = ex.max((c.point_position[p][a] - want[a]).abs() / 40e-6);
        }
        ev = ev.max((c.point_volume[p] / (c0.point_volume[p] * one_g.determinant()) - 1.0).abs());
    }
    println!(
        "kinematic patch test: max |F − (1 + G)| = {ef:.2e}, positions {ex:.2e} (of 40 µm), volumes {ev:.2e}"
    );
    assert!(ef <= 1e-12 && ex <= 1e-12 && ev <= 1e-12);
}

/// A free cube heated off-centre with inertia and no external force: Σ M_I v_I does not
/// change over any step (with that step's masses), to round-off; with re-lumping between
/// steps and the stabilization on, the drift of the re-lumped momentum is reported.
fn momentum(petsc: &Petsc) {
    for eps in ["0", "1e-3"] {
        let mut r =
            setup("tests/scenes/cube-free-laser.toml", &[&format!("mechanics.stabilization_N={eps}")]);
        let mut st = Stages::new();
        let (mut worst, mut drift, mut scale) = (0.0f64, 0.0f64, 0.0f64);
        while r.state.step < r.total_steps() {
            r.step(petsc, &mut st).expect("step");
            worst = worst.max(r.last.momentum_change / r.last.momentum_scale.max(f64::MIN_POSITIVE));
            let p = r.momentum();
            drift = drift.max(p.iter().fold(0.0f64, |m, v| m.max(v.abs())));
            scale = scale.max(r.last.momentum_scale);
            assert!(r.last.newton.iter().all(|&n| n <= 5), "Newton {:?}", r.last.newton);
        }
        println!(
            "free cube, eps_s = {eps} N: momentum change per step ≤ {worst:.2e} of Σ M|v| = {scale:.3e} kg m/s; \
             re-lumped momentum drift {:.2e} of it",
            drift / scale
        );
        assert!(scale > 0.0);
        assert!(worst <= 1e-10, "momentum changed by {worst:e} of its scale");
    }
}

/// Free vibration at the reference temperature (no heating, no external force, ε_s = 0): a
/// cube released from a homogeneous 1 % stretch. Within a step the internal forces are the
/// gradient of the discrete elastic energy W = Σ_p v_p⁰ ψ(F_p), but the supports, N and ∇N
/// and the lumped masses change between steps, and ψ is nonlinear, so the trapezoidal rule
/// does not keep K + W exactly: the balance error is measured at two Δt and must fall with
/// Δt (measured: 18 %, 6.9 %, 1.3 % at 5e-8, 2.5e-8, 1e-8 s).
fn energy_balance(petsc: &Petsc) {
    let mut errors = Vec::new();
    for dt in [2e-8, 1e-8] {
        let mut r = setup(
            "tests/scenes/cube-free-laser.toml",
            &["laser.power_W=0", "time.end_s=2e-6", &format!("time.dt_s={dt:e}")],
        );
        let g = Matrix3::from_diagonal(&nalgebra::Vector3::new(0.01, 0.0, 0.0));
        let du = affine_increment(&r, &g);
        r.impose_increment(&du, 1.0).expect("stretch");
        // Released at rest.
        r.mech.v.iter_mut().for_each(|v| *v = [0.0; 3]);
        r.mech.a.iter_mut().for_each(|a| *a = [0.0; 3]);
        let e0 = r.qoi().elastic_J;
        let mut st = Stages::new();
        let (mut worst, mut k_max) = (0.0f64, 0.0f64);
        while r.state.step < r.total_steps() {
            r.step(petsc, &mut st).expect("step");
            let q = r.qoi();
            worst = worst.max((q.kinetic_J + q.elastic_J - e0).abs() / e0);
            k_max = k_max.max(q.kinetic_J / e0);
        }
        println!(
            "free vibration from a 1 % stretch, {} steps of {dt:e} s: max kinetic {k_max:.3} of W0 = {e0:.3e} J, \
             energy balance error max |K + W − W0| / W0 = {worst:.2e}",
            r.state.step
        );
        assert!(k_max > 0.1, "the cube vibrates");
        errors.push(worst);
    }
    let order = (errors[0] / errors[1]).log2();
    println!("energy balance error order in Δt: {order:.2}");
    assert!(order >= 1.3, "the energy error does not fall with Δt: {errors:?}");
    assert!(errors[1] <= 2e-2, "energy balance error {:e} at 1e-8 s", errors[1]);
}

/// A cube on a rigid wall (6.47)–(6.48) under a body force b, quasi-static: summing the
/// z-equations of all nodes, the internal forces cancel (Σ_I ∇N_I = 0), so the wall's penalty
/// forces carry exactly the weight, Σ ε_c g_I n = Σ_p m_p b.
fn rigid_wall(petsc: &Petsc) {
    let mut r = setup("tests/scenes/block-on-wall.toml", &[]);
    let mut st = Stages::new();
    r.step(petsc, &mut st).expect("step");
    let weight: f64 = r.problem().cloud.point_mass.iter().sum::<f64>() * -1e5;
    let q = r.qoi();
    let rel = (q.wall_force_N[2] / weight - 1.0).abs();
    println!(
        "rigid wall: penalty force {:.6e} N against the weight {weight:.6e} N (relative {rel:.1e}); |u|max {:.3e} m",
        q.wall_force_N[2], q.max_displacement_m
    );
    assert!(rel <= 1e-9, "the wall does not carry the weight: {rel:e}");
    assert!(q.wall_force_N[0].abs() + q.wall_force_N[1].abs() <= 1e-12 * weight.abs());
}

/// Two-particles-tm-ci (fig. 8.2, perfectly elastic): at most 5 Newton updates per step and
/// a quadratic fall once out of the pre-asymptotic range: e_{k+1} ≤ 10 e_k² until round-off
/// (1e-12 of the first residual).
fn quadratic(petsc: &Petsc) {
    let mut r = setup("jobs/scenes/two-particles-tm-ci.toml", &[]);
    let mut st = Stages::new();
    let mut pairs = 0;
    for _ in 0..4 {
        r.step(petsc, &mut st).expect("step");
        let h = &r.last.history;
        let e: Vec<f64> = h.iter().map(|v| v / h[0]).collect();
        println!(
            "two-particles-tm step {}: ‖F‖∞/‖F0‖∞ = {:?}",
            r.state.step,
            e.iter().map(|v| format!("{v:.2e}")).collect::<Vec<_>>()
        );
        assert!(h.len() <= 6, "{} Newton updates", h.len() - 1);
        for w in e.windows(2) {
            // Below 1e-12 of the first residual the sums over ~10⁴ point terms are at round-off.
            if w[0] < 1e-2 && w[1] > 1e-12 {
                assert!(w[1] <= 10.0 * w[0] * w[0], "not quadratic: {} after {}", w[1], w[0]);
                pairs += 1;
            }
        }
    }
    println!("quadratic pairs checked: {pairs}");
    assert!(pairs >= 2);
}

#[test]
fn thermo_elastic_checks() {
    std::env::set_current_dir(env!("CARGO_MANIFEST_DIR")).unwrap();
    meltpoint_io::select_mpi_io_component();
    let universe = mpi::initialize().expect("MPI");
    let world = universe.world();
    let petsc =
        Petsc::init(&world, &["-tm_ksp_type".into(), "preonly".into(), "-tm_pc_type".into(), "lu".into()])
            .expect("PETSc");
    kinematic_patch();
    free_expansion(&petsc);
    constrained(&petsc);
    momentum(&petsc);
    energy_balance(&petsc);
    rigid_wall(&petsc);
    tangent(&petsc);
    quadratic(&petsc);
}
