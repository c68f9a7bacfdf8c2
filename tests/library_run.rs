//! A run driven through the library, without a subprocess: `solver::run::execute` returns an
//! `Outcome` (or a `Failure` with its exit status) to the caller. One `#[test]`: MPI and
//! PETSc are initialized once per process.

use meltpoint::solver::run::{execute, Failure, Input, Outcome, EXIT_BAD_INPUT};

#[test]
fn execute_runs_a_scene_and_returns_its_outcome() {
    std::env::set_current_dir(env!("CARGO_MANIFEST_DIR")).unwrap();
    meltpoint_io::select_mpi_io_component();
    let universe = mpi::initialize().expect("MPI");
    let world = universe.world();
    let out = std::env::temp_dir().join(format!("meltpoint-library-run-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    // Refusals come back as values with their exit status, before PETSc starts.
    match execute(&world, Input::Missing, &out, &[], &[]) {
        Err(e @ Failure::Restart(_)) => assert_eq!(e.exit_code(), EXIT_BAD_INPUT),
        other => panic!("a run without input must be refused, got {other:?}"),
    }
    let scene = std::path::Path::new("jobs/scenes/cube-uniform-ci.toml");
    match execute(&world, Input::Scene(scene), &out, &["time.scheme=\"explicit\"".into()], &[]) {
        Err(e) => panic!("{e}"),
        Ok(Outcome::Stopped { message }) => panic!("stopped: {message}"),
        Ok(Outcome::Finished { mode, steps, simulated_time_s, .. }) => {
            let s: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
            assert_eq!(mode, "thermal");
            assert_eq!(s["steps"].as_u64(), Some(steps));
            let end = s["scene"]["time"]["end_s"].as_f64().unwrap();
            assert!((simulated_time_s - end).abs() <= 1e-12 * end, "{simulated_time_s} vs {end}");
            let e = s["energy"]["relative_error"].as_f64().unwrap();
            assert!(e < 1e-10, "energy audit {e}");
            assert!(out.join("checkpoints/latest.h5").exists());
            println!("library run: {steps} steps to {simulated_time_s:e} s, energy error {e:.2e}");
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}
