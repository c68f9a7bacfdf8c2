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

/// `check` prints the laser discretization of a ray scene: the (7.5)–(7.6) defaults where the
/// scene leaves Δt_r and n_rpl out (sphere-rays-ci: Δt = 1e-7 s → Δt_r = 1e-6 s; R = 20 µm,
/// r_abs = 8 µm → n_rpl = ⌈15 · 400 / 64⌉ = 94, §7.4), and the scene's values where it sets
/// them — also where (7.6) would overflow (r_abs = 1 nm with an explicit n_rpl).
#[test]
fn check_prints_the_ray_discretization() {
    let run = |set: &[&str]| {
        let mut c = std::process::Command::new(bin());
        c.arg("check").arg(root().join("jobs/scenes/sphere-rays-ci.toml"));
        for s in set {
            c.args(["--set", s]);
        }
        let o = run_limited(c, Duration::from_secs(120));
        let (so, se) = text(&o);
        assert_eq!(o.status.code(), Some(0), "{so}\n{se}");
        so.lines()
            .find(|l| l.trim_start().starts_with("rays "))
            .unwrap_or_else(|| panic!("no rays line:\n{so}"))
            .to_owned()
    };
    let line = run(&[]);
    assert!(line.contains("Δt_r = 1e-6 s ((7.5): 10 × Δt"), "{line}");
    assert!(line.contains("n_rpl = 94 ((7.6)"), "{line}");
    assert!(line.contains("9.400e7 rays/s"), "{line}");
    assert!(line.contains("r_abs = 8e-6 m"), "{line}");
    assert!(line.contains("Fresnel (7.12) n̂ = 2.4, μ̂ = 1"), "{line}");
    let line = run(&["laser.rays.dt_r_s=2e-7", "laser.rays.rays_per_level=500", "laser.rays.r_abs_m=1e-9"]);
    assert!(line.contains("Δt_r = 2e-7 s (scene, Δt_r/Δt = 2.000), n_rpl = 500 (scene)"), "{line}");
}

/// Ray parameters that only fail once the cloud is known ((7.6) with r_abs = 1 nm asks for
/// 6e9 rays per level) are bad input: `check` and `run` exit 2 naming the parameter, before
/// any step.
#[test]
fn impossible_ray_discretization_exits_2() {
    for cmd in ["check", "run"] {
        let out = scratch(&format!("cli-rays-{cmd}"));
        let mut c = std::process::Command::new(bin());
        c.arg(cmd)
            .arg(root().join("jobs/scenes/sphere-rays-ci.toml"))
            .args(["--set", "laser.rays.r_abs_m=1e-9"]);
        if cmd == "run" {
            c.arg("--out").arg(&out);
        }
        let o = run_limited(c, Duration::from_secs(120));
        assert_eq!(o.status.code(), Some(2), "{cmd}: {:?}", text(&o));
        assert_one_error_line(
            &text(&o).1,
            "error: laser: ray parameter `rays_per_level` = 6000000000 is outside",
        );
    }
}

/// `output.rays` is for ray-traced lasers only: on a volumetric source it is bad input.
#[test]
fn ray_output_without_rays_exits_2() {
    let mut c = std::process::Command::new(bin());
    c.arg("check")
        .arg(root().join("jobs/scenes/sphere-beer-lambert-ci.toml"))
        .args(["--set", "output.rays=true"]);
    let o = run_limited(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2), "{:?}", text(&o));
    assert_one_error_line(&text(&o).1, "error: output.rays: needs a ray-traced laser");
}

/// `meltpoint check|run SCENE --set ...`: exit code and stderr.
fn cli_on(cmd: &str, scene: &std::path::Path, set: &[&str], name: &str) -> (i32, String) {
    let mut c = std::process::Command::new(bin());
    c.arg(cmd).arg(scene);
    for s in set {
        c.args(["--set", s]);
    }
    if cmd == "run" {
        c.arg("--out").arg(scratch(name));
    }
    let o = run_limited(c, Duration::from_secs(120));
    let (_, err) = text(&o);
    (o.status.code().unwrap_or(-1), err)
}

/// Physics that is not built is refused by `check` and `run` alike, before any setup:
/// `mechanics = "thermo-elastic"` without its table, the former boolean, surface tension and
/// thermal = false.
#[test]
fn unbuilt_physics_exits_2() {
    let cases = [
        (
            "mechanics = \"thermo-elastic\"",
            "error: mechanics: physics.mechanics = \"thermo-elastic\" needs a [mechanics] table",
        ),
        (
            "mechanics = true",
            "error: physics.mechanics: is a choice, not a switch: expected \"off\" | \"thermo-elastic\"",
        ),
        (
            "surface_tension_N_m = 1.7",
            "error: physics.surface_tension_N_m: is not a key (got 1.7 N/m): surface tension (CSF, 6.16) is the table",
        ),
        (
            "surface_tension = { gamma_N_m = 1.7 }",
            "error: physics.surface_tension: is a load of the mechanics: needs physics.mechanics",
        ),
        ("thermal = false", "error: physics.thermal: false leaves nothing to solve"),
    ];
    for (i, (line, want)) in cases.iter().enumerate() {
        let dir = scratch(&format!("cli-physics-{i}"));
        let p = dir.join("scene.toml");
        std::fs::write(&p, format!("{}\n[physics]\n{line}\n", stack_scene())).unwrap();
        for cmd in ["check", "run"] {
            let (code, err) = cli_on(cmd, &p, &[], &format!("cli-physics-{i}-{cmd}"));
            assert_eq!(code, 2, "{cmd} {line}: {err}");
            assert_one_error_line(&err, want);
        }
    }
    let scene = root().join("jobs/scenes/stack-test.toml");
    let (code, err) = cli_on("check", &scene, &["physics.mechanics=off"], "cli-physics-off");
    assert_eq!(code, 0, "{err}");
}

/// NaN and infinity reach the scene through the file (`nan`, `inf` are TOML literals) and
/// through `--set`; both are refused at the key.
#[test]
fn non_finite_numbers_exit_2() {
    let scene = root().join("jobs/scenes/sphere-beer-lambert-ci.toml");
    let text = std::fs::read_to_string(&scene).unwrap();
    assert!(text.contains("[laser]\n"), "sphere-beer-lambert-ci has no [laser] table");
    let dir = scratch("cli-nan-file");
    let p = dir.join("scene.toml");
    std::fs::write(&p, text.replace("[laser]\n", "[laser]\nlayer_thickness_m = nan\n")).unwrap();
    let (code, err) = cli_on("check", &p, &[], "cli-nan-file");
    assert_eq!(code, 2, "{err}");
    assert_one_error_line(&err, "error: laser.layer_thickness_m: must be a finite number of m, got NaN");
    for (set, want) in [
        (
            "laser.beer_lambert.extinction_per_m=inf",
            "error: laser.beer_lambert.extinction_per_m: must be a finite",
        ),
        ("laser.beer_lambert.depth_m=nan", "error: laser.beer_lambert.depth_m: must be a finite"),
        ("geometry.edge_length_m=-inf", "error: geometry.edge_length_m: must be a finite"),
    ] {
        for cmd in ["check", "run"] {
            let (code, err) = cli_on(cmd, &scene, &[set], &format!("cli-nan-{cmd}"));
            assert_eq!(code, 2, "{cmd} {set}: {err}");
            assert_one_error_line(&err, want);
        }
    }
}

/// The pool threshold of a constant material (`material.constant.melting_temperature_K`) is
/// a temperature: NaN and values ≤ 0 are refused at the key.
#[test]
fn constant_material_melting_temperature_is_checked() {
    let scene = root().join("jobs/scenes/peer-halfspace-ci.toml");
    for (set, want) in [
        (
            "material.constant.melting_temperature_K=nan",
            "error: material.constant.melting_temperature_K: must be a finite",
        ),
        (
            "material.constant.melting_temperature_K=-5",
            "error: material.constant.melting_temperature_K: must be > 0 K",
        ),
    ] {
        let (code, err) = cli_on("check", &scene, &[set], "cli-constant-melt");
        assert_eq!(code, 2, "{set}: {err}");
        assert_one_error_line(&err, want);
    }
}

/// An edge length larger than every body (1 m on 40 µm particles) used to mesh each body
/// with its corners and run; it is bad input, at the key the value came from.
#[test]
fn edge_length_larger_than_the_body_exits_2() {
    let scene = root().join("jobs/scenes/two-particles-ci.toml");
    for cmd in ["check", "run"] {
        let (code, err) = cli_on(cmd, &scene, &["geometry.edge_length_m=1.0"], &format!("cli-edge-{cmd}"));
        assert_eq!(code, 2, "{cmd}: {err}");
        assert_one_error_line(
            &err,
            "error: geometry.edge_length_m: 1 m exceeds the largest side of box `plate` (0.00012 m)",
        );
    }
    let (code, err) = cli_on("check", &scene, &["geometry.sphere.1.edge_length_m=5e-5"], "cli-edge-sphere");
    assert_eq!(code, 2, "{err}");
    assert_one_error_line(
        &err,
        "error: geometry.sphere.1.edge_length_m: 0.00005 m exceeds the diameter of sphere `p2` (0.00004 m)",
    );
}

/// A thermo-elastic run from the CLI: exit 0, mode and mechanical QoIs in summary.json, the
/// mechanical columns in qoi.csv and displacement / stress arrays in the ParaView fields.
#[test]
fn thermo_elastic_run_writes_its_fields_and_qois() {
    let out = scratch("cli-thermo-elastic");
    let mut c = std::process::Command::new(bin());
    c.current_dir(root()).args(["run", "jobs/scenes/cube-expansion-ci.toml", "--out"]).arg(&out);
    let o = run_limited(c, Duration::from_secs(300));
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{so}\n{se}");
    assert!(so.contains("solid         : Neo-Hooke thermo-elastic"), "{so}");
    let s = summary_of(&out);
    assert_eq!(s["mode"], "thermo-elastic");
    let vr = s["qoi"]["volume_ratio"].as_f64().unwrap();
    assert!(vr > 1.004 && vr < 1.006, "volume ratio {vr}");
    assert_eq!(s["counts"]["assembly_mallocs"].as_u64(), Some(0));
    assert!(s["energy"]["relative_error"].as_f64().unwrap() < 1e-12);
    let csv = std::fs::read_to_string(out.join("qoi.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    for col in
        ["max_displacement_m", "max_von_mises_Pa", "volume_ratio", "momentum_x_kg_m_s", "newton_iterations"]
    {
        assert!(header.split(',').any(|h| h == col), "{col} missing from {header}");
    }
    let last = csv.lines().last().unwrap();
    assert_eq!(last.split(',').next().unwrap().parse::<f64>().unwrap(), 10.0, "the last step's row: {last}");
    let h5 = out.join("fields/field_000010.h5");
    let u = h5_f64(&h5, "/nodes/displacement");
    let x = h5_f64(&h5, "/nodes/positions");
    assert_eq!(u.len(), x.len());
    assert!(u.iter().any(|&v| v > 1e-8), "the cube expanded");
    assert_eq!(h5_f64(&h5, "/points/det_F").len(), h5_f64(&h5, "/points/von_mises").len());
}

/// An inverted material point is caught and named; a step that inverts points is retried
/// with half the step (logged) and the run finishes; when the halvings run out the run exits
/// 1 naming the point.
#[test]
fn inverted_points_are_named_and_recovered_from() {
    let scene = root().join("tests/scenes/cube-crush.toml");
    let out = scratch("cli-crush");
    let mut c = std::process::Command::new(bin());
    c.current_dir(root()).arg("run").arg(&scene).arg("--out").arg(&out);
    let o = run_limited(c, Duration::from_secs(300));
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{so}\n{se}");
    assert!(se.contains("is inverted (det ΔF or det F <= 0); retrying with dt ="), "{se}");
    let s = summary_of(&out);
    assert!(s["counts"]["dt_halvings"].as_u64().unwrap() >= 1);
    let vr = s["qoi"]["volume_ratio"].as_f64().unwrap();
    assert!(vr > 0.6 && vr < 0.9, "compressed to half its height: volume ratio {vr}");
    // No ramp: the whole 20 µm at once inverts points at every halving.
    let (code, err) = cli_on(
        "run",
        &scene,
        &["mechanics.fixed.3.ramp_s=1e-12", "solver.newton.max_dt_cuts=2"],
        "cli-crush-fail",
    );
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("failed after 3 halvings of dt"), "{err}");
    assert!(err.lines().last().unwrap().contains("material point") && err.contains("is inverted"), "{err}");
}

/// A thermo-elastic run restarted from a checkpoint after motion (step 3 of 5) ends bitwise
/// where the uninterrupted run ends: the moved cloud, its supports and shape functions, u, v,
/// a, F and θ come from the file.
#[test]
fn thermo_elastic_restart_after_motion_is_bitwise() {
    let straight = scratch("cli-tm-straight");
    let resumed = scratch("cli-tm-resumed");
    let mut c = std::process::Command::new(bin());
    c.current_dir(root())
        .args([
            "run",
            "tests/scenes/cube-free-laser.toml",
            "--set",
            "output.checkpoint_every_steps=3",
            "--out",
        ])
        .arg(&straight);
    let o = run_limited(c, Duration::from_secs(300));
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    let mut c = std::process::Command::new(bin());
    c.current_dir(root()).arg("run").arg("--restart").arg(straight.join("checkpoints/chk_000003.h5"));
    c.arg("--out").arg(&resumed);
    let o = run_limited(c, Duration::from_secs(300));
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{so}\n{se}");
    assert!(so.contains("restarted     : step 3"), "{so}");
    let (a, b) = (straight.join("fields/field_000005.h5"), resumed.join("fields/field_000005.h5"));
    for set in
        ["/nodes/displacement", "/nodes/velocity", "/nodes/temperature", "/nodes/positions", "/points/det_F"]
    {
        let (x, y) = (h5_f64(&a, set), h5_f64(&b, set));
        assert_eq!(x.len(), y.len());
        assert!(x.iter().zip(&y).all(|(p, q)| p.to_bits() == q.to_bits()), "{set} differs after restart");
    }
    let (sa, sb) = (summary_of(&straight), summary_of(&resumed));
    assert_eq!(sa["energy"]["input_J"], sb["energy"]["input_J"]);
    assert_eq!(sa["counts"]["newton_histogram"], sb["counts"]["newton_histogram"]);
}

/// `physics.mechanics = "full"` through the binary across melting and re-solidification: the
/// free bar of `bar-heat-cool-ci` (the x+ end released) heated to the liquid and cooled back,
/// restarted from the checkpoint of step 10 (liquid) ends bitwise where the uninterrupted run
/// ends — u, θ, positions, F, the stress tensor, plastic strain, phase and re-solidified flag
/// come from the file (`mechanics_state` 2).
#[test]
fn full_mechanics_restart_across_a_phase_change_is_bitwise() {
    let straight = scratch("cli-full-straight");
    let resumed = scratch("cli-full-resumed");
    let set = [
        "heating.power_W=7",
        "heating.cooling_W=7",
        "mechanics.fixed.1.face=\"x-\"",
        "solver.petsc_options=\"-tm_ksp_type preonly -tm_pc_type lu\"",
        "output.checkpoint_every_steps=10",
    ];
    let mut c = std::process::Command::new(bin());
    c.current_dir(root()).args(["run", "jobs/scenes/bar-heat-cool-ci.toml"]);
    for s in set {
        c.args(["--set", s]);
    }
    c.arg("--out").arg(&straight);
    let o = run_limited(c, Duration::from_secs(300));
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{so}\n{se}");
    assert!(so.contains("solid         : chapter 4"), "{so}");
    let sa = summary_of(&straight);
    assert_eq!(sa["mode"], "full");
    // It melted (the qoi table saw liquid) and came back re-solidified, as solid.
    let csv = std::fs::read_to_string(straight.join("qoi.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("{name}"));
    let rows: Vec<Vec<f64>> =
        csv.lines().skip(1).map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    let liquid = col("phase_fraction_liquid");
    assert!(rows.iter().any(|r| r[liquid] == 1.0), "the bar melted");
    assert!(
        rows[9][liquid] == 1.0 && rows[10][liquid] == 1.0,
        "liquid at the checkpoint (step 10) and after"
    );
    assert_eq!(sa["qoi"]["resolidified_fraction"].as_f64(), Some(1.0));
    assert_eq!(sa["qoi"]["phase_fraction_solid"].as_f64(), Some(1.0));
    let mut c = std::process::Command::new(bin());
    c.current_dir(root()).arg("run").arg("--restart").arg(straight.join("checkpoints/chk_000010.h5"));
    c.arg("--out").arg(&resumed);
    let o = run_limited(c, Duration::from_secs(300));
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{so}\n{se}");
    assert!(so.contains("restarted     : step 10"), "{so}");
    let (a, b) = (straight.join("fields/field_000020.h5"), resumed.join("fields/field_000020.h5"));
    for set in [
        "/nodes/displacement",
        "/nodes/temperature",
        "/nodes/positions",
        "/points/det_F",
        "/points/stress",
        "/points/plastic_strain",
        "/points/von_mises",
    ] {
        let (x, y) = (h5_f64(&a, set), h5_f64(&b, set));
        assert!(!x.is_empty() && x.len() == y.len(), "{set}");
        assert!(x.iter().zip(&y).all(|(p, q)| p.to_bits() == q.to_bits()), "{set} differs after restart");
    }
    for set in ["/points/mechanical_phase", "/points/resolidified"] {
        let (x, y) = (h5_bytes(&a, set), h5_bytes(&b, set));
        assert!(!x.is_empty() && x == y, "{set} differs after restart");
        if set.ends_with("resolidified") {
            assert!(x.iter().all(|&v| v == 1), "every point re-solidified");
        }
    }
    let sb = summary_of(&resumed);
    assert_eq!(sa["counts"]["newton_histogram"], sb["counts"]["newton_histogram"]);
    assert_eq!(sa["qoi"]["max_von_mises_Pa"], sb["qoi"]["max_von_mises_Pa"]);
}

/// `"full"` refuses the thermo-elastic solid's keys and `"melt-pool"` is not built: exit 2.
#[test]
fn full_mechanics_keys_exit_2() {
    let scene = root().join("jobs/scenes/bar-heat-cool-ci.toml");
    let (code, err) = cli_on("check", &scene, &["mechanics.bulk_modulus_Pa=130e6"], "cli-full-bulk");
    assert_eq!(code, 2, "{err}");
    assert_one_error_line(&err, "error: mechanics.bulk_modulus_Pa: belongs to the thermo-elastic solid");
    let (code, err) = cli_on("run", &scene, &["physics.mechanics=melt-pool"], "cli-full-melt-pool");
    assert_eq!(code, 2, "{err}");
    assert_one_error_line(&err, "error: physics.mechanics: \"melt-pool\"");
    assert!(err.contains("not built yet"), "{err}");
}
