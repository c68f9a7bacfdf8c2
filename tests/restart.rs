//! Checkpoints, restart, field output and stop signals through the real binary.
//!
//! A straight run that writes checkpoints along the way is compared with a restart from one
//! of its middle checkpoints: the final summary (QoIs, energy) and the final nodal θ (in the
//! checkpoint and in the field file) must be identical bit for bit. Damaged checkpoints must
//! be refused with exit status 2, and SIGUSR1 must leave a checkpoint and exit status 3.
//! Bitwise dataset comparisons use `h5dump -b` (HDF5 tools); they are skipped, with a note,
//! when `h5dump` is not installed.

mod common;
use common::*;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const UNIFORM: &str = "jobs/scenes/cube-uniform-ci.toml";
const RAYS: &str = "jobs/scenes/cube-rays-ci.toml";
const LIMIT: Duration = Duration::from_secs(600);

/// `meltpoint run ARGS` → (exit code, stdout, stderr).
fn meltpoint(args: &[&str]) -> (i32, String, String) {
    let mut c = Command::new(bin());
    c.current_dir(root()).arg("run").args(args);
    let o = run_limited(c, LIMIT);
    let (so, se) = text(&o);
    (o.status.code().unwrap_or(-1), so, se)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn summary(dir: &Path) -> serde_json::Value {
    let t = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&t).expect("summary json")
}

fn h5dump_available() -> bool {
    Command::new("h5dump").arg("--version").output().is_ok_and(|o| o.status.success())
}

/// File offset of a contiguous dataset (from `h5dump -p -H`).
fn dataset_offset(file: &Path, dataset: &str) -> u64 {
    let o = Command::new("h5dump").args(["-p", "-H", "-d", dataset, s(file)]).output().expect("h5dump");
    let t = String::from_utf8_lossy(&o.stdout);
    t.lines()
        .find_map(|l| l.trim().strip_prefix("OFFSET ").and_then(|v| v.trim().parse().ok()))
        .unwrap_or_else(|| panic!("no OFFSET for {dataset} in h5dump output:\n{t}"))
}

/// Asserts that the two runs ended with the same QoIs and energy (exact JSON equality, i.e.
/// the same shortest round-trip decimal of every f64).
fn assert_same_result(a: &Path, b: &Path) {
    let (sa, sb) = (summary(a), summary(b));
    assert_eq!(sa["qoi"], sb["qoi"], "QoIs differ:\n{}\n{}", sa["qoi"], sb["qoi"]);
    assert_eq!(sa["energy"], sb["energy"], "energy differs:\n{}\n{}", sa["energy"], sb["energy"]);
    assert_eq!(sa["steps"], sb["steps"]);
    assert_eq!(sa["simulated_time_s"], sb["simulated_time_s"]);
}

/// Asserts that the final checkpoint's θ and the final field file's arrays are bitwise equal.
fn assert_same_fields(a: &Path, b: &Path, final_step: u64) {
    if !h5dump_available() {
        eprintln!("note: h5dump not installed: bitwise dataset comparison skipped");
        return;
    }
    let chk = format!("checkpoints/chk_{final_step:06}.h5");
    let ta = h5_bytes(&a.join(&chk), "/nodes/temperature");
    let tb = h5_bytes(&b.join(&chk), "/nodes/temperature");
    assert!(!ta.is_empty());
    assert!(ta == tb, "final checkpoint θ differs bitwise");
    let field = format!("fields/field_{final_step:06}.h5");
    for d in ["/nodes/temperature", "/points/temperature", "/points/phase", "/points/positions"] {
        let fa = h5_bytes(&a.join(&field), d);
        let fb = h5_bytes(&b.join(&field), d);
        assert!(!fa.is_empty(), "{d} empty");
        assert!(fa == fb, "final field {d} differs bitwise");
    }
    assert!(ta == h5_bytes(&a.join(&field), "/nodes/temperature"), "checkpoint and field θ differ");
}

#[test]
fn uniform_heating_restart_from_a_middle_checkpoint_is_bitwise_identical() {
    let straight = scratch("restart-uniform-straight");
    let (code, _, se) = meltpoint(&[
        UNIFORM,
        "--out",
        s(&straight),
        "--set",
        "output.checkpoint_every_steps=250",
        "--set",
        "output.keep_checkpoints=10",
        "--set",
        "output.fields_every_steps=250",
    ]);
    assert_eq!(code, 0, "{se}");
    for step in [250, 500, 750, 1000] {
        assert!(straight.join(format!("checkpoints/chk_{step:06}.h5")).exists(), "checkpoint {step}");
        assert!(straight.join(format!("fields/field_{step:06}.h5")).exists(), "field {step}");
    }
    let latest = std::fs::read_link(straight.join("checkpoints/latest.h5")).expect("latest link");
    assert_eq!(latest, PathBuf::from("chk_001000.h5"));
    let sum = summary(&straight);
    let chks = sum["counts"]["checkpoints"].as_array().expect("counts.checkpoints");
    assert_eq!(chks.len(), 4, "{chks:?}");
    assert!(chks.iter().all(|c| c["bytes"].as_u64().is_some_and(|b| b > 0)), "{chks:?}");
    assert!(sum["stages"]["io"].is_object(), "io stage: {}", sum["stages"]);

    let restarted = scratch("restart-uniform-restarted");
    let mid = straight.join("checkpoints/chk_000500.h5");
    let (code, so, se) = meltpoint(&["--restart", s(&mid), "--out", s(&restarted)]);
    assert_eq!(code, 0, "{se}");
    assert!(so.contains("restarted     : step 500"), "{so}");
    assert_same_result(&straight, &restarted);
    assert_same_fields(&straight, &restarted, 1000);
    assert_eq!(summary(&restarted)["counts"]["restarted_from_step"], 500);
}

#[test]
fn ray_traced_restart_with_rays_in_flight_is_bitwise_identical() {
    let straight = scratch("restart-rays-straight");
    let (code, _, se) = meltpoint(&[
        RAYS,
        "--out",
        s(&straight),
        "--set",
        "output.checkpoint_every_steps=1000",
        "--set",
        "output.keep_checkpoints=10",
    ]);
    assert_eq!(code, 0, "{se}");
    // Step 1000 lies inside the irradiation (off after 2e-5 s = step 2000): rays are in flight.
    let restarted = scratch("restart-rays-restarted");
    let mid = straight.join("checkpoints/chk_001000.h5");
    let (code, _, se) = meltpoint(&["--restart", s(&mid), "--out", s(&restarted)]);
    assert_eq!(code, 0, "{se}");
    assert_same_result(&straight, &restarted);
    assert_same_fields(&straight, &restarted, 4000);
    assert!(summary(&restarted)["energy"]["rays_emitted_J"].as_f64().is_some_and(|e| e > 0.0));
}

// Restarts across rank counts (1 → 2, 2 → 1, 2 → 3, thermal and rays) are in tests/parallel.rs.

#[test]
fn damaged_checkpoints_and_discretization_changes_are_refused_with_exit_2() {
    let dir = scratch("restart-refusals");
    let run = dir.join("run");
    let (code, _, se) = meltpoint(&[
        UNIFORM,
        "--out",
        s(&run),
        "--set",
        "time.end_s=2e-6",
        "--set",
        "output.checkpoint_every_steps=100",
    ]);
    assert_eq!(code, 0, "{se}");
    let good = run.join("checkpoints/chk_000100.h5");
    let bytes = std::fs::read(&good).expect("checkpoint");

    let expect_refused = |file: &Path, extra: &[&str], needle: &str| {
        let out = dir.join(format!("out-{}", file.file_name().unwrap().to_string_lossy()));
        let mut args = vec!["--restart", s(file), "--out", s(&out)];
        args.extend_from_slice(extra);
        let (code, _, se) = meltpoint(&args);
        assert_eq!(code, 2, "{}: {se}", file.display());
        let line =
            se.lines().find(|l| l.starts_with("error: ")).unwrap_or_else(|| panic!("no error line: {se}"));
        assert!(line.contains(needle), "expected `{needle}` in: {line}");
        assert!(!out.join("summary.json").exists(), "a refused restart must not run");
    };

    // Truncated.
    let truncated = dir.join("truncated.h5");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    expect_refused(&truncated, &[], "truncated");

    // Not an HDF5 file at all.
    let garbage = dir.join("garbage.h5");
    std::fs::write(&garbage, b"this is not a checkpoint").unwrap();
    expect_refused(&garbage, &[], "cannot restart from");

    // Missing file.
    expect_refused(&dir.join("missing.h5"), &[], "cannot restart from");

    // --set of a discretization key.
    expect_refused(&good, &["--set", "geometry.edge_length_m=5e-6"], "geometry");
    expect_refused(&good, &["--set", "discretization.support_factor=2"], "discretization");
    expect_refused(&good, &["--set", "material.initial_temperature_K=400"], "material");
    expect_refused(&good, &["--set", "time.dt_s=2e-8"], "time.dt_s");

    // One flipped bit inside the nodal temperatures.
    if h5dump_available() {
        let off = dataset_offset(&good, "/nodes/temperature") as usize;
        let mut flipped = bytes.clone();
        flipped[off + 13] ^= 0x10;
        let path = dir.join("flipped.h5");
        std::fs::write(&path, &flipped).unwrap();
        expect_refused(&path, &[], "checksum mismatch");
        // ... and in a state scalar (the stored enthalpy of the energy audit).
        let off = dataset_offset(&good, "/energy/stored_J") as usize;
        let mut flipped = bytes.clone();
        flipped[off + 3] ^= 0x01;
        let path = dir.join("flipped-scalars.h5");
        std::fs::write(&path, &flipped).unwrap();
        expect_refused(&path, &[], "checksum mismatch");
    } else {
        eprintln!("note: h5dump not installed: flipped-byte check skipped");
    }

    // The intact checkpoint still restarts.
    let (code, _, se) = meltpoint(&["--restart", s(&good), "--out", s(&dir.join("ok"))]);
    assert_eq!(code, 0, "{se}");
}

#[test]
fn sigusr1_leaves_a_checkpoint_exits_3_and_the_restart_matches_the_straight_run() {
    let straight = scratch("restart-signal-straight");
    let (code, _, se) = meltpoint(&[RAYS, "--out", s(&straight)]);
    assert_eq!(code, 0, "{se}");

    let out = scratch("restart-signal-stopped");
    let mut c = Command::new(bin());
    c.current_dir(root())
        .args(["run", RAYS, "--out", s(&out)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .stdin(Stdio::null());
    let mut child = c.spawn().expect("spawn");
    let pid = child.id();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    std::thread::spawn(move || {
        for l in std::io::BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    let start = Instant::now();
    let mut lines = Vec::new();
    // The time loop starts right after the `explicit dt` line; the handlers are installed
    // before the banner.
    loop {
        let l = rx.recv_timeout(Duration::from_secs(120)).expect("run printed no `explicit dt` line");
        let go = l.contains("explicit dt");
        lines.push(l);
        if go {
            break;
        }
    }
    let k = Command::new("kill").args(["-USR1", &pid.to_string()]).status().expect("kill");
    assert!(k.success());
    let status = loop {
        if let Some(st) = child.try_wait().expect("wait") {
            break st;
        }
        if start.elapsed() > LIMIT {
            let _ = child.kill();
            panic!("run did not stop after SIGUSR1");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut se = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut se).unwrap();
    lines.extend(rx.try_iter());
    assert_eq!(status.code(), Some(3), "stdout:\n{}\nstderr:\n{se}", lines.join("\n"));
    assert!(se.contains("stopped: checkpoint at step"), "{se}");
    assert!(se.contains("checkpoints/chk_"), "{se}");
    assert!(!out.join("summary.json").exists());
    let latest = out.join("checkpoints/latest.h5");
    assert!(latest.exists());

    // Continue into the same directory: the CSV and the field series are resumed.
    let (code, so, se) = meltpoint(&["--restart", s(&latest), "--out", s(&out)]);
    assert_eq!(code, 0, "{so}\n{se}");
    assert_same_result(&straight, &out);
    assert_same_fields(&straight, &out, 4000);
    let csv_a = std::fs::read_to_string(straight.join("qoi.csv")).unwrap();
    let csv_b = std::fs::read_to_string(out.join("qoi.csv")).unwrap();
    assert_eq!(csv_a, csv_b, "qoi.csv of the stopped + restarted run differs");
}

#[test]
fn xdmf_series_references_the_written_datasets() {
    let out = scratch("restart-xdmf");
    let (code, _, se) = meltpoint(&[
        UNIFORM,
        "--out",
        s(&out),
        "--set",
        "time.end_s=1e-6",
        "--set",
        "output.fields_every_steps=50",
    ]);
    assert_eq!(code, 0, "{se}");
    let x = std::fs::read_to_string(out.join("fields/field.xdmf")).expect("field.xdmf");
    assert!(x.starts_with("<?xml"), "{x}");
    assert!(x.contains("CollectionType=\"Temporal\""));
    assert_eq!(x.matches("CollectionType=\"Spatial\"").count(), 2, "{x}");
    for step in [50u64, 100] {
        let h5 = format!("field_{step:06}.h5");
        assert!(out.join("fields").join(&h5).exists(), "{h5}");
        for d in
            ["nodes/positions", "nodes/temperature", "points/positions", "points/temperature", "points/phase"]
        {
            assert!(x.contains(&format!("{h5}:/{d}<")), "{h5}:/{d} missing from\n{x}");
        }
        if h5dump_available() {
            let phase = h5_bytes(&out.join("fields").join(&h5), "/points/phase");
            assert!(!phase.is_empty() && phase.iter().all(|&p| p <= 3), "phase codes {phase:?}");
        }
    }
    assert!(x.contains("NumberType=\"UChar\""), "phase is stored as u8");
    // Every element that is opened is closed.
    for tag in ["Grid", "Attribute", "Geometry", "DataItem"] {
        let open = x.matches(&format!("<{tag} ")).count() + x.matches(&format!("<{tag}>")).count();
        assert_eq!(open, x.matches(&format!("</{tag}>")).count(), "<{tag}> not balanced");
    }
}

#[test]
fn checkpoints_follow_simulated_time_and_wall_time_cadences() {
    // Simulated time: every 2.5e-6 s of a 1e-5 s run with dt = 1e-8 s → steps 250, 500, 750 and
    // the final 1000.
    let out = scratch("cadence-sim");
    let (code, _, se) = meltpoint(&[
        UNIFORM,
        "--out",
        s(&out),
        "--set",
        "output.checkpoint_every_s=2.5e-6",
        "--set",
        "output.keep_checkpoints=10",
        "--set",
        "output.fields_every_s=4e-6",
    ]);
    assert_eq!(code, 0, "{se}");
    let mut fields: Vec<String> = std::fs::read_dir(out.join("fields"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".h5"))
        .collect();
    fields.sort();
    assert_eq!(
        fields,
        ["field_000400.h5", "field_000800.h5", "field_001000.h5"],
        "fields every 4e-6 s + last"
    );
    let mut names: Vec<String> = std::fs::read_dir(out.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("chk_"))
        .collect();
    names.sort();
    assert_eq!(names, ["chk_000250.h5", "chk_000500.h5", "chk_000750.h5", "chk_001000.h5"]);

    // Wall time, on two ranks: a checkpoint whenever 0.3 s have passed; the ranks agree on the
    // step by an all-reduce, so the run neither hangs nor writes a checkpoint on one rank only.
    let out = scratch("cadence-wall");
    let mut c = mpirun(2);
    c.current_dir(root()).arg(bin()).args([
        "run",
        "jobs/scenes/two-particles-ci.toml",
        "--out",
        s(&out),
        "--set",
        "output.checkpoint_wall_s=0.3",
        "--set",
        "output.keep_checkpoints=100",
    ]);
    let o = run_limited(c, LIMIT);
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{so}\n{se}");
    let wall = summary(&out)["wall_s"].as_f64().unwrap();
    let by_wall = so.matches("(wall-time cadence)").count();
    let written = summary(&out)["counts"]["checkpoints"].as_array().unwrap().len();
    eprintln!("wall-time cadence: {by_wall} checkpoints in {wall:.2} s of wall time");
    assert!(by_wall >= 2, "expected wall-time checkpoints in a {wall:.1} s run:\n{so}");
    assert!((by_wall as f64) <= wall / 0.3 + 1.0, "{by_wall} wall-time checkpoints in {wall:.1} s");
    assert_eq!(written, by_wall + 1, "wall-time checkpoints plus the final one");
    let (code, _, se) = meltpoint(&[UNIFORM, "--out", s(&out), "--set", "output.checkpoint_wall_s=0"]);
    assert_eq!(code, 2, "a zero wall-time cadence must be refused: {se}");
    assert!(se.contains("output.checkpoint_wall_s"), "{se}");
}
