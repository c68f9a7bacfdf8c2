//! The multi-rank checks of `tests/common/checks.rs`. `parallel_hdf5_checks` runs on however
//! many ranks this binary was started with (one, an MPI singleton, under plain `cargo test`);
//! the `_mpirun_nN` tests relaunch this same test binary under `mpirun -n N`.

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const CHILD: &str = "MELTPOINT_IO_MPI_CHILD";

#[test]
fn parallel_hdf5_checks() {
    meltpoint_io::select_mpi_io_component();
    let universe = mpi::initialize().expect("MPI initialization");
    let world = universe.world();
    let dir = common::checks::shared_tmp_dir(&world);
    let (passed, failed) = common::checks::run_all(&world, &dir);
    if mpi::traits::Communicator::rank(&world) == 0 {
        println!(
            "io checks {passed} passed, {failed} failed ({} ranks)",
            mpi::traits::Communicator::size(&world)
        );
    }
    assert_eq!(failed, 0, "{failed} checks failed, {passed} passed (see PASS/FAIL lines)");
    assert!(passed >= 15, "only {passed} checks ran");
    let _ = std::fs::remove_dir_all(&dir);
}

fn relaunch(n: usize) {
    if std::env::var_os(CHILD).is_some() {
        return; // inside mpirun: only `parallel_hdf5_checks` is selected anyway
    }
    let exe = std::env::current_exe().expect("test binary path");
    let mut c = Command::new("mpirun");
    c.env(CHILD, "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .args(["-n", &n.to_string(), "--oversubscribe", "--bind-to", "none"])
        .arg(exe)
        .args(["--exact", "parallel_hdf5_checks", "--test-threads", "1", "--nocapture"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    scrub_singleton_env(&mut c);
    let mut child = c.spawn().expect("spawn mpirun");
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            let out = child.wait_with_output().expect("output");
            let so = String::from_utf8_lossy(&out.stdout);
            let se = String::from_utf8_lossy(&out.stderr);
            assert!(status.success(), "mpirun -n {n} failed:\n{so}\n{se}");
            let needle = format!("passed, 0 failed ({n} ranks)");
            assert!(so.contains(&needle), "no `{needle}` line:\n{so}");
            return;
        }
        if start.elapsed() > Duration::from_secs(300) {
            let _ = child.kill();
            panic!("mpirun -n {n} timed out");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn parallel_hdf5_checks_mpirun_n2() {
    relaunch(2);
}

#[test]
fn parallel_hdf5_checks_mpirun_n3() {
    relaunch(3);
}

/// Remove from `cmd` the variables an MPI singleton puts into this process's environment
/// (`MPI_Init` without mpirun: `OMPI_MCA_ess=singleton`, `OMPI_MCA_orte_*`, `PMIX_*`, …).
/// An `mpirun` that inherits them exits at once with status 1 and prints nothing; a test
/// binary whose in-process MPI check initializes while another of its tests spawns `mpirun`
/// hits exactly that. Variables the command sets itself, and the user's other `OMPI_MCA_*`
/// choices, are kept. Call just before spawning.
fn scrub_singleton_env(cmd: &mut Command) {
    let own: Vec<std::ffi::OsString> = cmd.get_envs().map(|(k, _)| k.to_owned()).collect();
    for (k, _) in std::env::vars_os() {
        let Some(name) = k.to_str() else { continue };
        let singleton = name.starts_with("PMIX_")
            || name.starts_with("ORTE_")
            || name.starts_with("OMPI_MCA_orte_")
            || matches!(name, "OMPI_MCA_ess" | "OMPI_MCA_pmix" | "OMPI_COMMAND" | "OMPI_APP_CTX_NUM_PROCS");
        if singleton && !own.contains(&k) {
            cmd.env_remove(&k);
        }
    }
}
