//! Cases launched with `mpirun -n N` (the rank count is in each test's name).

mod common;
use common::*;
use std::time::Duration;

fn stack_run(name: &str, n: usize, extra: &[&str]) -> (serde_json::Value, String, String) {
    let out = scratch(name);
    let mut c = mpirun(n);
    c.arg(bin()).arg("run").arg(root().join("jobs/scenes/stack-test.toml")).arg("--out").arg(&out);
    c.args(extra);
    let o = run_limited(c, Duration::from_secs(300));
    let (so, se) = text(&o);
    assert!(o.status.success(), "mpirun -n {n} failed:\n{so}\n{se}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    (s, so, se)
}

fn assert_summary_fields(s: &serde_json::Value, n: usize) {
    for k in [
        "version",
        "scene",
        "ranks",
        "threads",
        "steps",
        "simulated_time_s",
        "wall_s",
        "counts",
        "stages",
        "qoi",
        "energy",
    ] {
        assert!(s.get(k).is_some(), "summary.json lacks `{k}`");
    }
    assert_eq!(s["ranks"], n);
    for k in ["nodes", "points"] {
        assert!(s["counts"].get(k).is_some(), "counts lacks {k}");
    }
    for k in ["input_J", "stored_J", "boundary_loss_J", "relative_error"] {
        assert!(s["energy"].get(k).is_some(), "energy lacks {k}");
    }
    let st = &s["stages"]["stack_test"];
    assert!(st["seconds_min"].as_f64().unwrap() <= st["seconds_max"].as_f64().unwrap());
    assert_eq!(s["scene"]["stack_test"]["unknowns"], 20000);
    let q = &s["qoi"];
    assert!(q["stack_relative_error"].as_f64().unwrap() < 1e-6, "{q}");
    assert_eq!(q["stack_hdf5_max_error"].as_f64().unwrap(), 0.0);
    assert_eq!(q["stack_assembly_mallocs"].as_f64().unwrap(), 0.0);
    assert!(q["stack_baij_relative_error"].as_f64().unwrap() < 1e-6, "{q}");
    assert_eq!(q["stack_baij_assembly_mallocs"].as_f64().unwrap(), 0.0);
    assert_eq!(st["calls"], 2, "AIJ and BAIJ solves");
}

#[test]
fn stack_test_mpirun_n2_reaches_petsc_and_writes_summary() {
    let (s, out, _) = stack_run("stack-log-n2", 2, &["-ksp_type", "cg", "-pc_type", "hypre", "-log_view"]);
    assert_summary_fields(&s, 2);
    assert!(out.contains("PETSc Performance Summary"), "no -log_view output:\n{out}");
    assert!(out.contains("KSP cg / PC hypre"), "{out}");
    // The meltpoint stages appear as PETSc log stages.
    assert!(out.contains("stack_test"), "{out}");
}

#[test]
fn stack_test_mpirun_n1() {
    let (s, _, _) = stack_run("stack-n1", 1, &[]);
    assert_summary_fields(&s, 1);
}

#[test]
fn stack_test_mpirun_n3_oversubscribed() {
    let (s, out, _) = stack_run("stack-n3", 3, &["-pc_type", "bjacobi"]);
    assert_summary_fields(&s, 3);
    assert!(out.contains("PC bjacobi"), "{out}");
}

#[test]
fn unused_petsc_option_is_reported_mpirun_n2() {
    let (s, _, err) = stack_run("stack-unused-n2", 2, &["-ksp_tpye", "cg"]);
    assert!(err.contains("warning: PETSc option -ksp_tpye cg was not used"), "{err}");
    assert_eq!(s["qoi"]["petsc_unused_options"], 1.0);
}

#[test]
fn bad_scene_under_mpirun_n2_exits_2_without_hanging() {
    let mut c = mpirun(2);
    c.arg(bin())
        .arg("run")
        .arg(root().join("jobs/scenes/stack-test.toml"))
        .args(["--set", "stack_test.unknowns=1"]);
    let o = run_limited(c, Duration::from_secs(120));
    assert_eq!(o.status.code(), Some(2));
    let (_, err) = text(&o);
    let n = err.lines().filter(|l| l.starts_with("error: stack_test.unknowns: must be >= 2")).count();
    assert_eq!(n, 1, "one error line from rank 0 expected:\n{err}");
}

#[test]
fn binary_links_one_mpi_petsc_real_and_parallel_hdf5() {
    let o = std::process::Command::new("ldd").arg(bin()).output().expect("ldd");
    let out = String::from_utf8_lossy(&o.stdout);
    let count = |pat: &str| out.lines().filter(|l| l.trim_start().starts_with(pat)).count();
    assert_eq!(count("libmpi.so"), 1, "{out}");
    assert_eq!(count("libpetsc_real.so"), 1, "{out}");
    assert!(out.lines().any(|l| l.contains("libhdf5_openmpi.so")), "{out}");
    assert!(!out.lines().any(|l| l.contains("libhdf5_serial")), "{out}");
}

#[test]
fn cmake_deps_configures_with_no_variables() {
    let dir = scratch("cmake-deps");
    let mut c = std::process::Command::new("cmake");
    c.arg("-S").arg(root().join("cmake-deps")).arg("-B").arg(&dir);
    for v in ["PETSC_DIR", "PETSC_ARCH", "HDF5_DIR"] {
        c.env_remove(v);
    }
    let o = run_limited(c, Duration::from_secs(120));
    assert!(o.status.success(), "{:?}", text(&o));
    let deps = std::fs::read_to_string(dir.join("meltpoint-deps.txt")).unwrap();
    assert!(deps.contains("PETSC_LIBRARIES=petsc_real"), "{deps}");
    assert!(deps.contains("HDF5_INCLUDE_DIRS=") && deps.contains("openmpi"), "{deps}");
}
