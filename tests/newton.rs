//! The one Newton method (`solver::newton`) on real thermal scenes, at library level:
//! quadratic convergence of the full-step method, the backtracking line search against the
//! full step, and the energy-norm test. Everything runs in one `#[test]` because MPI and
//! PETSc are initialized once per process. Figures print with `--nocapture`.

use meltpoint::diagnostics::stages::Stages;
use meltpoint::petsc::Petsc;
use meltpoint::scene::load;
use meltpoint::setup::build;
use meltpoint::solver::driver::ThermalRun;

struct Finished {
    max_t: f64,
    energy_error: f64,
    newton: u64,
    halvings: u64,
    backtracks: u64,
    steps: u64,
    histories: Vec<Vec<f64>>,
}

fn run(petsc: &Petsc, scene: &str, set: &[&str], steps: Option<u64>) -> Finished {
    let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    let sc = load(std::path::Path::new(scene), &set).expect("scene").scene;
    let p = std::sync::Arc::new(build(&sc, std::path::Path::new("jobs/scenes")).expect("build"));
    let mut r = ThermalRun::new(&sc, p.clone()).expect("run");
    let mut st = Stages::new();
    let n = steps.unwrap_or_else(|| r.total_steps());
    let mut histories = Vec::new();
    while r.state.step < n {
        r.step(Some(petsc), &mut st).expect("step");
        histories.push(r.last_newton_history.clone());
    }
    Finished {
        max_t: r.state.qoi.max_temperature,
        energy_error: r.state.energy.relative_error(),
        newton: r.state.counters.newton_iterations,
        halvings: r.state.counters.dt_halvings,
        backtracks: r.state.counters.line_search_backtracks,
        steps: r.state.step,
        histories,
    }
}

/// Two-particles-ci (SS316L, temperature-dependent k and c, 22 W Gusarov track) with a direct
/// solve and the Galerkin conduction (the limited one freezes its limiter after
/// `solver.newton.limiter_iterations` residuals, and is not differentiable before): every
/// step converges in at most 5 Newton updates, and once the residual is out of the
/// pre-asymptotic range it falls quadratically: e_{k+1} ≤ 10 e_k² (e = ‖F‖∞ / ‖F_0‖∞) until
/// it reaches round-off.
fn quadratic_convergence(petsc: &Petsc) {
    let r = run(
        petsc,
        "jobs/scenes/two-particles-ci.toml",
        &["time.end_s=1e-4", "physics.conduction=\"galerkin\""],
        None,
    );
    assert_eq!(r.steps, 10);
    let mut pairs = 0;
    for (s, h) in r.histories.iter().enumerate() {
        let e: Vec<f64> = h.iter().map(|v| v / h[0]).collect();
        println!(
            "two-particles step {}: ‖F‖∞/‖F0‖∞ = {:?}",
            s + 1,
            e.iter().map(|v| format!("{v:.2e}")).collect::<Vec<_>>()
        );
        assert!(h.len() <= 6, "step {}: {} Newton updates", s + 1, h.len() - 1);
        for k in 1..e.len().saturating_sub(1) {
            // Quadratic from e_k < 1e-2 on, until the floor of round-off (1e-13 of ‖F0‖).
            if e[k] < 1e-2 && e[k + 1] > 1e-13 {
                assert!(
                    e[k + 1] <= 10.0 * e[k] * e[k],
                    "step {}: e_{} = {:e} after e_{} = {:e}",
                    s + 1,
                    k + 1,
                    e[k + 1],
                    k,
                    e[k]
                );
                pairs += 1;
            }
        }
    }
    println!("two-particles: {} Newton updates in 10 steps, {pairs} quadratic pairs checked", r.newton);
}

/// Plate-track-ci: the full step needs dt cuts where the track starts on the cold plate;
/// backtracking (`solver.newton.line_search = "backtrack"`) halves some updates instead and
/// cuts dt less often, with the same energy audit and the same temperatures to 1e-3.
fn line_search(petsc: &Petsc) {
    let full = run(petsc, "jobs/scenes/plate-track-ci.toml", &[], None);
    let ls =
        run(petsc, "jobs/scenes/plate-track-ci.toml", &["solver.newton.line_search=\"backtrack\""], None);
    println!(
        "plate-track: full step {} Newton, {} dt cuts, max T {:.4} K, energy error {:.2e}; backtracking {} Newton, {} halvings of updates, {} dt cuts, max T {:.4} K, energy error {:.2e}",
        full.newton, full.halvings, full.max_t, full.energy_error, ls.newton, ls.backtracks, ls.halvings, ls.max_t, ls.energy_error
    );
    assert_eq!(full.backtracks, 0, "the full-step method never halves an update");
    assert!(ls.backtracks > 0, "the line search never engaged");
    assert!(ls.halvings <= full.halvings);
    assert!(full.energy_error < 1e-12 && ls.energy_error < 1e-12);
    assert!((ls.max_t - full.max_t).abs() < 1e-3 * full.max_t);
}

/// The energy-norm test |δx·F| ≤ ε |δx_1·F_1| stops Newton earlier than the tight ‖F‖∞ test:
/// fewer iterations, the energy audit still exact (it is exact at any iterate of the
/// enthalpy form), temperatures within 1e-4.
fn energy_norm(petsc: &Petsc) {
    let tight = run(petsc, "jobs/scenes/two-particles-ci.toml", &["time.end_s=2e-4"], None);
    let loose = run(
        petsc,
        "jobs/scenes/two-particles-ci.toml",
        &["time.end_s=2e-4", "solver.newton.energy_rtol=1e-8"],
        None,
    );
    println!(
        "two-particles 20 steps: ‖F‖∞ test {} Newton, max T {:.6} K; energy test 1e-8: {} Newton, max T {:.6} K, energy error {:.2e}",
        tight.newton, tight.max_t, loose.newton, loose.max_t, loose.energy_error
    );
    assert!(loose.newton < tight.newton, "{} vs {}", loose.newton, tight.newton);
    assert!((loose.max_t - tight.max_t).abs() < 1e-4 * tight.max_t);
}

#[test]
fn newton_checks() {
    std::env::set_current_dir(env!("CARGO_MANIFEST_DIR")).unwrap();
    meltpoint_io::select_mpi_io_component();
    let universe = mpi::initialize().expect("MPI");
    let world = universe.world();
    let petsc = Petsc::init(
        &world,
        &["-thermal_ksp_type".into(), "preonly".into(), "-thermal_pc_type".into(), "lu".into()],
    )
    .expect("PETSc");
    quadratic_convergence(&petsc);
    line_search(&petsc);
    energy_norm(&petsc);
}
