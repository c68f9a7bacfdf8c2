//! Scan strategies and several beams through the real binary (1 rank): `check` prints the
//! expanded path, bad keys exit 2, and a run emits exactly P × laser-on time per beam.
//! Figures print with `--nocapture`.

mod common;
use common::*;
use std::time::Duration;

fn cli(cmd: &str, scene: &str, set: &[&str], name: &str) -> (i32, serde_json::Value, String, String) {
    let out = scratch(name);
    let mut c = std::process::Command::new(bin());
    c.arg(cmd).arg(root().join(scene));
    for s in set {
        c.args(["--set", s]);
    }
    if cmd == "run" {
        c.arg("--out").arg(&out);
    }
    let o = run_limited(c, Duration::from_secs(600));
    let (so, se) = text(&o);
    let s = std::fs::read_to_string(out.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    (o.status.code().unwrap_or(-1), s, so, se)
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// `check` line `laser path : [beam i: ]N tracks, L m scanned, laser on T s, path ends at E s;
/// P = .. W emits .. J by time.end_s` → (N, L, T, E, emitted).
fn path_lines(stdout: &str) -> Vec<(usize, f64, f64, f64, f64)> {
    stdout
        .lines()
        .filter(|l| l.trim_start().starts_with("laser path"))
        .map(|l| {
            let num = |after: &str| -> f64 {
                let rest = &l[l.find(after).unwrap_or_else(|| panic!("no `{after}` in {l}")) + after.len()..];
                rest.trim_start().split([' ', ',', ';']).next().unwrap().parse().unwrap()
            };
            let tracks = l.split(": ").last().unwrap().split(' ').next().unwrap().parse().unwrap();
            (tracks, num("tracks,"), num("laser on"), num("ends at"), num("emits"))
        })
        .collect()
}

#[test]
fn check_prints_the_expanded_hatch() {
    let (code, _, so, se) = cli("check", "jobs/scenes/plate-hatch-ci.toml", &[], "scan-check");
    assert_eq!(code, 0, "{se}");
    let lines = path_lines(&so);
    assert_eq!(lines.len(), 1, "{so}");
    let (n, len, on, end, e) = lines[0];
    println!("plate-hatch-ci: {n} tracks, {len:e} m, on {on:e} s, ends {end:e} s, emits {e:e} J");
    // 4 contour tracks + the islands' hatch; the contour at 2 m/s like the hatch.
    assert!(n > 4, "{so}");
    assert!((on - len / 2.0).abs() <= 1e-12 * on, "on time {on} against length / speed {}", len / 2.0);
    assert!(end > on, "jumps take time at 5 m/s");
    assert!((e - 50.0 * on).abs() <= 1e-12 * e, "emitted {e} against P t_on {}", 50.0 * on);
    // Another layer: another angle, the same contour; rotation 0 gives the same path for
    // every layer.
    let (_, _, so2, _) =
        cli("check", "jobs/scenes/plate-hatch-ci.toml", &["laser.hatch.layer=2"], "scan-check-2");
    assert_ne!(path_lines(&so2)[0], lines[0]);
    let (_, _, a, _) = cli(
        "check",
        "jobs/scenes/plate-hatch-ci.toml",
        &["laser.hatch.rotation_deg=0", "laser.hatch.layer=5"],
        "scan-a",
    );
    let (_, _, b, _) = cli(
        "check",
        "jobs/scenes/plate-hatch-ci.toml",
        &["laser.hatch.rotation_deg=0", "laser.hatch.layer=0"],
        "scan-b",
    );
    assert_eq!(path_lines(&a), path_lines(&b));
}

#[test]
fn bad_hatch_and_beam_keys_exit_2_naming_the_key() {
    for (scene, set, key) in [
        (
            "jobs/scenes/plate-hatch-ci.toml",
            "laser.hatch.hatch_distance_m=-1",
            "laser.hatch.hatch_distance_m",
        ),
        ("jobs/scenes/plate-hatch-ci.toml", "laser.hatch.island_m=nan", "laser.hatch.island_m"),
        ("jobs/scenes/plate-hatch-ci.toml", "laser.hatch.contour_offset_m=1", "laser.hatch.contour_offset_m"),
        ("jobs/scenes/plate-hatch-ci.toml", "laser.spot_m=[0, 0]", "laser.spot_m"),
        ("jobs/scenes/plate-two-beams-ci.toml", "laser.beam.1.power_W=-3", "laser.beam.1.power_W"),
        (
            "jobs/scenes/plate-two-beams-ci.toml",
            "laser.beam.0.hatch.speed_m_s=0",
            "laser.beam.0.hatch.speed_m_s",
        ),
        (
            "jobs/scenes/plate-two-beams-ci.toml",
            "laser.track=[{from_m = [0, 0], to_m = [1e-4, 0], speed_m_s = 1}]",
            "laser.track",
        ),
    ] {
        let (code, _, _, se) = cli("check", scene, &[set], "scan-bad");
        assert_eq!(code, 2, "{set}: {se}");
        let lines: Vec<&str> = se.lines().filter(|l| l.starts_with("error: ")).collect();
        assert_eq!(lines.len(), 1, "{se}");
        assert!(lines[0].starts_with(&format!("error: {key}: ")), "{set}: {se}");
    }
}

/// A hatch run emits P × (laser-on time) = P × length / speed to round-off, the whole path
/// ending before `time.end_s`.
#[test]
fn a_hatch_run_emits_power_times_laser_on_time() {
    let (_, _, so, _) = cli("check", "jobs/scenes/plate-hatch-ci.toml", &[], "scan-run-check");
    let (n, len, on, end, _) = path_lines(&so)[0];
    let (code, s, _, se) = cli("run", "jobs/scenes/plate-hatch-ci.toml", &[], "scan-run");
    assert_eq!(code, 0, "{se}");
    assert!(end < 7e-4);
    let emitted = f(&s["qoi"]["emitted_energy_J"]);
    let want = 50.0 * len / 2.0;
    let rel = (emitted - want).abs() / want;
    println!(
        "plate-hatch-ci: {n} tracks, emitted {emitted:.15e} J, P L / v = {want:.15e} J (rel {rel:.2e}), \
         P t_on = {:.15e} J, absorbed {:e} J, energy relative error {:e}",
        50.0 * on,
        f(&s["qoi"]["absorbed_energy_J"]),
        f(&s["energy"]["relative_error"])
    );
    assert!(rel < 1e-12, "emitted {emitted} against {want}");
    assert!(f(&s["energy"]["relative_error"]).abs() < 1e-9, "{}", s["energy"]);
}

/// Two beams at once emit P1 t1 + P2 t2: a continuous 50 W beam on a 4-line hatch of 80 µm at
/// 1 m/s (t1 = 320 µs), and a 30 W beam pulsed at 50 % over 20 µs periods on an 80 µm track at
/// 0.5 m/s from 50 µs (160 µs lit, the pulses on for 8 × 10 µs: t2 = 80 µs).
#[test]
fn two_beams_emit_the_sum_of_their_energies() {
    let (code, _, so, se) = cli("check", "jobs/scenes/plate-two-beams-ci.toml", &[], "beams-check");
    assert_eq!(code, 0, "{se}");
    let lines = path_lines(&so);
    assert_eq!(lines.len(), 2, "{so}");
    assert_eq!((lines[0].0, lines[1].0), (4, 1));
    let (t1, t2) = (320e-6, 80e-6);
    let want = 50.0 * t1 + 30.0 * t2;
    assert!((lines[0].2 - t1).abs() < 1e-15 && (lines[1].2 - 160e-6).abs() < 1e-15, "{so}");
    assert!((lines[0].4 + lines[1].4 - want).abs() < 1e-12 * want, "{so}");
    let (code, s, _, se) = cli("run", "jobs/scenes/plate-two-beams-ci.toml", &[], "beams-run");
    assert_eq!(code, 0, "{se}");
    let emitted = f(&s["qoi"]["emitted_energy_J"]);
    let rel = (emitted - want).abs() / want;
    println!(
        "plate-two-beams-ci: emitted {emitted:.15e} J, P1 t1 + P2 t2 = {want:.15e} J (rel {rel:.2e}), absorbed {:e} J, \
         energy relative error {:e}",
        f(&s["qoi"]["absorbed_energy_J"]),
        f(&s["energy"]["relative_error"])
    );
    assert!(rel < 1e-12, "emitted {emitted} against {want}");
    assert!(f(&s["energy"]["relative_error"]).abs() < 1e-9, "{}", s["energy"]);
}
