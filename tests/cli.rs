//! `meltpoint check`/`run` on bad input: exit code 2 and one `error: <key.path>: ...` line.

mod common;
use common::*;
use std::time::Duration;

fn check_scene(scene: &str, name: &str) -> (i32, String) {
    let dir = scratch(name);
    let p = dir.join("scene.toml");
    std::fs::write(&p, scene).unwrap();
    let mut c = std::process::Command::new(bin());
    c.arg("check").arg(&p);
    let o = run_limited(c, Duration::from_secs(60));
    let (_, err) = text(&o);
    (o.status.code().unwrap_or(-1), err)
}

fn stack_scene() -> String {
    std::fs::read_to_string(root().join("jobs/scenes/stack-test.toml")).unwrap()
}

fn assert_one_error_line(err: &str, prefix: &str) {
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error: ")).collect();
    assert_eq!(lines.len(), 1, "exactly one error line expected:\n{err}");
    assert!(lines[0].starts_with(prefix), "expected `{prefix}...`, got:\n{err}");
    assert!(!err.contains("panicked") && !err.contains("RUST_BACKTRACE"), "{err}");
}

#[test]
fn check_misspelled_key_exits_2() {
    let s = stack_scene().replace("edge_length_m = 5e-6", "edge_lenght_m = 5e-6");
    let (code, err) = check_scene(&s, "misspelled");
    assert_eq!(code, 2);
    assert_one_error_line(&err, "error: geometry.edge_lenght_m: unknown key");
}

#[test]
fn check_negative_laser_power_exits_2() {
    let s = stack_scene()
        + "\n[laser]\npower_W = -3.0\nradius_m = 2e-5\nsource = \"gusarov\"\nspot_m = [2e-5, 2e-5]\n";
    let (code, err) = check_scene(&s, "negative-power");
    assert_eq!(code, 2);
    assert_one_error_line(&err, "error: laser.power_W: must be >= 0 W, got -3 W");
}

#[test]
fn check_missing_section_exits_2() {
    let s = stack_scene().replace("[time]\nend_s = 1e-6\ndt_s = 1e-8\n", "");
    let (code, err) = check_scene(&s, "missing-section");
    assert_eq!(code, 2);
    assert_one_error_line(&err, "error: time: missing required section");
}

#[test]
fn check_missing_file_exits_2() {
    let mut c = std::process::Command::new(bin());
    c.args(["check", "/nonexistent/scene.toml"]);
    let o = run_limited(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2));
    assert_one_error_line(&text(&o).1, "error: <file>: cannot read /nonexistent/scene.toml");
}

#[test]
fn set_override_is_validated_like_the_file() {
    let mut c = std::process::Command::new(bin());
    c.arg("check").arg(root().join("jobs/scenes/stack-test.toml")).args(["--set", "time.dt_s=-1"]);
    let o = run_limited(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2));
    assert_one_error_line(&text(&o).1, "error: time.dt_s: must be > 0 s");
}

#[test]
fn version_names_the_native_libraries() {
    let mut c = std::process::Command::new(bin());
    c.arg("--version");
    let o = run_limited(c, Duration::from_secs(60));
    assert!(o.status.success());
    let (out, _) = text(&o);
    for want in ["PETSc 3.", "Open MPI", "HDF5 1.", "git "] {
        assert!(out.contains(want), "--version lacks {want}: {out}");
    }
}
