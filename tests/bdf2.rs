//! `time.integrator = "bdf2"` (variable-step BDF2 in enthalpy form, `solver::thermal::Bdf2`)
//! against backward Euler:
//!
//! - `bdf2_is_second_order_and_backward_euler_first` (library, PETSc): the slowest cosine mode
//!   of an insulated bar, θ = θ0 + A cos(πz/L) e^{−λt}, λ = κπ²/L², at fixed h with Δt halved 3
//!   times. Each integrator's amplitude is compared with the closed form of the same integrator
//!   on the scalar mode equation a' = −λ_h a (derived below), λ_h the cloud's decay rate taken
//!   from a run at Δt/64: the measured time error follows the scalar one, and its order is 1
//!   for backward Euler and 2 for BDF2. The energy audit of a bar with a held face (a varying
//!   boundary flux, so BDF2's memory term is not zero) closes to round-off.
//!
//! The runs through the CLI (restart, ranks) are in tests/bdf2_cli.rs: a test binary that
//! has MPI initialized in-process must not also spawn processes from its other test threads
//! (OpenMPI's registered memory makes fork fail with EFAULT, "Bad address"). Figures print
//! with `--nocapture`.

use meltpoint::diagnostics::stages::Stages;
use meltpoint::petsc::Petsc;
use meltpoint::scene::parse;
use meltpoint::setup::build;
use meltpoint::solver::driver::ThermalRun;
use std::path::Path;

const KAPPA: f64 = 20.0 / (8000.0 * 500.0);
const L: f64 = 100e-6;
const AMPLITUDE: f64 = 100.0;

fn bar(dt: f64, end: f64, integrator: &str, fixed: &str) -> String {
    format!(
        r#"
[geometry]
edge_length_m = 5e-6
[[geometry.box]]
name = "bar"
min_m = [0.0, 0.0, 0.0]
max_m = [20e-6, 20e-6, {L:e}]
structured = true
[material]
initial_temperature_K = 300.0
[material.constant]
density_kg_m3 = 8000.0
conductivity_W_mK = 20.0
heat_capacity_J_kgK = 500.0
{fixed}
[physics]
conduction = "galerkin"
[time]
end_s = {end:e}
dt_s = {dt:e}
scheme = "implicit"
integrator = "{integrator}"
"#
    )
}

struct Mode {
    /// Least-squares amplitude of cos(πz/L) in θ − θ0 at the end.
    amplitude: f64,
    /// Nodal θ at the end.
    theta: Vec<f64>,
    energy_error: f64,
    energy_error_without_memory: f64,
    memory: f64,
    turnover: f64,
}

fn run(petsc: &Petsc, text: &str, cosine: bool) -> Mode {
    let sc = parse(text, &[]).expect("scene").scene;
    let p = std::sync::Arc::new(build(&sc, Path::new(".")).expect("build"));
    let mut r = ThermalRun::new(&sc, p.clone()).expect("run");
    let shape = |x: [f64; 3]| (std::f64::consts::PI * x[2] / L).cos();
    if cosine {
        r.set_temperature(|x| 300.0 + AMPLITUDE * shape(x));
    }
    let mut st = Stages::new();
    while r.state.step < r.total_steps() {
        r.step(Some(petsc), &mut st).expect("step");
    }
    let (mut num, mut den) = (0.0, 0.0);
    for (x, t) in p.cloud.node_position.iter().zip(&r.state.theta) {
        num += (t - 300.0) * shape(*x);
        den += shape(*x).powi(2);
    }
    let e = r.state.energy;
    let without = meltpoint::solver::driver::EnergyTotals { scheme_memory: 0.0, ..e };
    Mode {
        amplitude: num / den,
        theta: r.state.theta.clone(),
        energy_error: e.relative_error(),
        energy_error_without_memory: without.relative_error(),
        memory: e.scheme_memory,
        turnover: (e.stored - e.stored_start).abs(),
    }
}

/// The integrators on a' = −λ a, a(0) = A, after n steps of Δt (the closed forms the cloud's
/// amplitude is held against). Backward Euler: (1 + λΔt) a_{k+1} = a_k, so a_n = A (1 + λΔt)^{−n}.
/// BDF2 with a backward Euler first step: a_1 = A/(1 + λΔt), then, with ω = 1 (a₀, a₁, a₂ =
/// 3/2, 2, 1/2), (3/2 + λΔt) a_{k+1} = 2 a_k − a_{k−1}/2. Its local error: the exact
/// a(t_{k+1}) = e^{−λΔt} a(t_k) put in gives a residual O((λΔt)³) per step, so the global error
/// is O(Δt²); backward Euler's is O((λΔt)²) per step, O(Δt) globally.
fn scalar(bdf2: bool, lambda: f64, dt: f64, n: usize) -> f64 {
    let z = lambda * dt;
    let (mut prev, mut a) = (AMPLITUDE, AMPLITUDE / (1.0 + z));
    for _ in 1..n {
        let next = if bdf2 { (2.0 * a - 0.5 * prev) / (1.5 + z) } else { a / (1.0 + z) };
        prev = a;
        a = next;
    }
    a
}

fn order(e: &[f64]) -> Vec<f64> {
    e.windows(2).map(|w| (w[0] / w[1]).log2()).collect()
}

#[test]
fn bdf2_is_second_order_and_backward_euler_first() {
    std::env::set_current_dir(env!("CARGO_MANIFEST_DIR")).unwrap();
    meltpoint_io::select_mpi_io_component();
    let universe = mpi::initialize().expect("MPI");
    let world = universe.world();
    let petsc = Petsc::init(
        &world,
        &["-thermal_ksp_type".into(), "preonly".into(), "-thermal_pc_type".into(), "lu".into()],
    )
    .expect("PETSc");
    let lambda = KAPPA * std::f64::consts::PI.powi(2) / (L * L);
    let end = 2e-4; // λ t = 0.99
    let dts = [4e-5, 2e-5, 1e-5, 5e-6];
    // The cloud's own decay rate λ_h: from BDF2 at Δt/64 of the finest (its time error is
    // ~(1/64)² of the finest's).
    let fine = run(&petsc, &bar(dts[3] / 64.0, end, "bdf2", ""), true);
    let lambda_h = -(fine.amplitude / AMPLITUDE).ln() / end;
    println!(
        "cosine mode, h = 5 µm, L = 100 µm: λ = {lambda:.5e} 1/s (continuum), λ_h = {lambda_h:.5e} 1/s (cloud), λ_h/λ − 1 = {:.3e}",
        lambda_h / lambda - 1.0
    );
    // The spatial part: the cloud's decay rate is the continuum's to O(h²).
    assert!((lambda_h / lambda - 1.0).abs() < 0.02, "λ_h/λ = {}", lambda_h / lambda);
    println!(
        "{:>14} {:>9} {:>8} {:>14} {:>14} {:>8} {:>14}",
        "integrator", "dt [s]", "steps", "amp − ref [K]", "scalar [K]", "ratio", "max|θ−θref| K"
    );
    for (name, bdf2) in [("backward-euler", false), ("bdf2", true)] {
        let (mut errors, mut nodal) = (Vec::new(), Vec::new());
        for &dt in &dts {
            let n = (end / dt).round() as usize;
            let m = run(&petsc, &bar(dt, end, name, ""), true);
            let measured = m.amplitude - fine.amplitude;
            let predicted = scalar(bdf2, lambda_h, dt, n) - AMPLITUDE * (-lambda_h * end).exp();
            let dtheta = m.theta.iter().zip(&fine.theta).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            println!(
                "{name:>14} {dt:>9.2e} {n:>8} {measured:>14.6e} {predicted:>14.6e} {:>8.4} {dtheta:>14.6e}",
                measured / predicted
            );
            // The cloud's time error is the scalar integrator's on its slowest mode.
            assert!(
                (measured / predicted - 1.0).abs() < 0.05,
                "{name} dt = {dt:e}: time error {measured:e} K against the scalar {predicted:e} K"
            );
            errors.push(measured.abs());
            nodal.push(dtheta);
        }
        let (o, on) = (order(&errors), order(&nodal));
        println!("{name:>14}: order of the amplitude error {o:.3?}, of max nodal |θ − θ_ref| {on:.3?}");
        // The coarsest pair (λΔt = 0.2) is still pre-asymptotic (the scalar closed form gives
        // the same orders, see the ratio column): the order of the finest pair, within 0.1.
        let want = if bdf2 { 2.0 } else { 1.0 };
        for v in [o[2], on[2]] {
            assert!((v - want).abs() < 0.1, "{name}: order {v:.3} not {want} ± 0.1 ({o:?}, {on:?})");
        }
        assert!(o.iter().all(|v| (v - want).abs() < 0.25), "{name}: orders {o:?}");
    }
    // The energy audit with a varying boundary flux: the top face held at 1300 K.
    let fixed = "[[boundary.fixed]]\nbody = \"bar\"\nface = \"z+\"\ntemperature_K = 1300.0\n";
    for dt in [2e-6, 1e-6] {
        let m = run(&petsc, &bar(dt, 2e-5, "bdf2", fixed), false);
        println!(
            "held face, BDF2, dt = {dt:e} s: audit {:.3e}, without the memory term {:.3e}, memory {:.4e} J of ΔH {:.4e} J",
            m.energy_error, m.energy_error_without_memory, m.memory, m.turnover
        );
        assert!(m.energy_error < 1e-10, "BDF2 energy audit {:e}", m.energy_error);
        // The memory term is what closes it: without it the audit is off by the lag.
        assert!(m.energy_error_without_memory > 1e3 * m.energy_error.max(1e-14));
    }
}
