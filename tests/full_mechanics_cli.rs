//! `physics.mechanics = "full"` through the CLI (issue #16): the scanned plate of
//! `plate-track-tm-ci` (melt pool without deviatoric stress, re-solidified material, residual
//! stress, the energy audit with a held bottom temperature), the cooling time of §8.5 with
//! `time.stop_when_cooled`, and a preheated start that is stress-free. Figures print with
//! `--nocapture`.

mod common;
use common::*;
use std::time::Duration;

fn run(name: &str, scene: &str, set: &[&str]) -> (serde_json::Value, Vec<Vec<(String, f64)>>) {
    let out = scratch(name);
    let mut c = meltpoint_on(1);
    c.current_dir(root()).args(["run", scene, "--out"]).arg(&out);
    for s in set {
        c.args(["--set", s]);
    }
    let o = run_limited(c, Duration::from_secs(900));
    let (so, se) = text(&o);
    assert!(o.status.success(), "{name}:\n{so}\n{se}");
    let summary = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let csv = std::fs::read_to_string(out.join("qoi.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(str::to_owned).collect();
    let rows = lines
        .map(|l| head.iter().cloned().zip(l.split(',').map(|v| v.parse::<f64>().unwrap())).collect())
        .collect();
    (summary, rows)
}

fn col(row: &[(String, f64)], k: &str) -> f64 {
    row.iter().find(|(c, _)| c == k).unwrap_or_else(|| panic!("no column {k}")).1
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// One Gaussian track over a plate whose bottom is held at 300 K. While the pool is open its
/// liquid points carry only viscous deviatoric stress (η = 0.1 Pa s: ≤ 1e-4 of the solid's
/// von Mises stress, which reaches the yield stress); material that melted is solid again
/// at the end and the plate keeps a residual stress of the order of the yield stress; the
/// heat the held bottom draws off closes the energy audit.
#[test]
fn plate_track_tm_melt_pool_and_residual_stress() {
    let (s, rows) = run("full-plate-track-tm", "jobs/scenes/plate-track-tm-ci.toml", &[]);
    let q = |k: &str| f(&s["qoi"][k]);
    let pool: Vec<_> = rows.iter().filter(|r| col(r, "phase_fraction_liquid") > 0.0).collect();
    let worst = pool
        .iter()
        .map(|r| col(r, "liquid_max_von_mises_Pa") / col(r, "max_von_mises_Pa"))
        .fold(0.0, f64::max);
    println!(
        "plate-track-tm-ci: {} of {} rows with liquid, liquid/solid von Mises ≤ {worst:.2e}; end: resolidified {:.3}, max von Mises {:.3e} Pa, max α {:.4}, peak θ {:.1} K, end θmax {:.1} K, melt depth {:.2} µm, audit {:.2e}, Newton {}",
        pool.len(),
        rows.len(),
        q("resolidified_fraction"),
        q("max_von_mises_Pa"),
        q("max_plastic_strain"),
        q("max_temperature_K"),
        q("end_max_temperature_K"),
        q("melt_depth_m") * 1e6,
        f(&s["energy"]["relative_error"]),
        s["counts"]["newton_histogram"]
    );
    assert!(pool.len() >= 3, "the track should open a pool for several rows");
    assert!(worst <= 1e-4, "deviatoric stress in the melt pool: {worst:e} of the solid's");
    assert_eq!(q("phase_fraction_liquid"), 0.0);
    assert!(q("resolidified_fraction") > 0.05, "{}", s["qoi"]);
    assert!(q("max_von_mises_Pa") > 1e8, "residual stress: {}", s["qoi"]);
    assert!(q("max_plastic_strain") > 0.0);
    assert!(q("max_temperature_K") > 2000.0 && q("end_max_temperature_K") < 1000.0, "{}", s["qoi"]);
    assert!(q("melt_depth_m") > 0.0);
    assert!(f(&s["energy"]["boundary_loss_J"]) > 0.5 * f(&s["energy"]["input_J"]), "{}", s["energy"]);
    assert!(f(&s["energy"]["relative_error"]) <= 1e-11, "{}", s["energy"]);
}

/// The insulated bar of `bar-heat-cool-ci` is heated uniformly for 50 µs and cooled by the
/// same power for the next 50 µs, so it returns to 300 K at 100 µs. With
/// `diagnostics.cooled_within_K = 10` and `time.stop_when_cooled` the run ends at the first
/// step end after the heating with every node within 10 K of the ambient (at 100 µs, not at
/// `end_s` = 200 µs), the row before it still above 310 K, and `cooling_time_s` is the end
/// of the run.
#[test]
fn cooling_time_ends_the_run() {
    let (s, rows) = run(
        "full-bar-cooled",
        "jobs/scenes/bar-heat-cool-ci.toml",
        &["diagnostics.cooled_within_K=10", "time.stop_when_cooled=true", "time.end_s=2e-4"],
    );
    let t_end = f(&s["simulated_time_s"]);
    let cooled = f(&s["qoi"]["cooling_time_s"]);
    let last = rows.last().unwrap();
    let before = &rows[rows.len() - 2];
    println!(
        "bar cooled within 10 K at {cooled:e} s (run ended at {t_end:e} s, {} steps); θmax {:.2} K there, {:.2} K a step before",
        s["steps"],
        col(last, "max_temperature_K"),
        col(before, "max_temperature_K")
    );
    assert_eq!(cooled, t_end);
    assert!(s["steps"].as_u64().unwrap() < 40, "the run went on to end_s: {}", s["steps"]);
    assert!(cooled > 5e-5 && cooled <= 1e-4 + 1e-12, "{cooled}");
    assert!(col(last, "max_temperature_K") <= 310.0 && col(last, "min_temperature_K") >= 290.0);
    assert!(col(before, "max_temperature_K") > 310.0);
    assert_eq!(col(last, "time_s"), t_end);
}

/// A bar preheated to §8.5's 823.15 K, held at both ends and not heated, stays stress-free:
/// the thermal strain is zero at the initial temperature (with (8.5)'s 300 K reference the
/// held bar would start at −K ln J_θ ≈ −2.5 GPa).
#[test]
fn a_preheated_start_is_stress_free() {
    let (s, _) = run(
        "full-bar-preheated",
        "jobs/scenes/bar-heat-cool-ci.toml",
        &[
            "material.initial_temperature_K=823.15",
            "heating.power_W=0",
            "heating.cooling_W=0",
            "time.end_s=1e-5",
        ],
    );
    let q = |k: &str| f(&s["qoi"][k]);
    println!(
        "preheated bar: von Mises {:.3e} Pa, mean pressure {:.3e} Pa",
        q("max_von_mises_Pa"),
        q("mean_pressure_Pa")
    );
    assert!(q("max_von_mises_Pa") < 1e3 && q("mean_pressure_Pa").abs() < 1e3, "{}", s["qoi"]);
}
