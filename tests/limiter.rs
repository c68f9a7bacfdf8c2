//! Flux-corrected conduction (issue #14): `physics.conduction = "limited"` on the README's
//! two-particle scene (22 W Gusarov track, implicit Δt = 2e-6 s, 10 µm edges, 0.3 ms) keeps
//! every node at or above the initial temperature − 1 K where Galerkin OTM undershoots by
//! more than 1000 K, never exceeds the Galerkin maximum, keeps the energy audit, and gives
//! the same answer on 1, 2 and 3 ranks. Figures print with `--nocapture`.

mod common;
use common::*;
use std::time::Duration;

fn run(name: &str, ranks: usize, conduction: &str) -> serde_json::Value {
    run_with(name, ranks, conduction, &["--set", "time.end_s=3e-4", "--set", "time.dt_s=2e-6"])
}

fn run_with(name: &str, ranks: usize, conduction: &str, set: &[&str]) -> serde_json::Value {
    let out = scratch(name);
    let mut c = meltpoint_on(ranks);
    c.current_dir(root())
        .args(["run", "jobs/scenes/two-particles-ci.toml", "--out"])
        .arg(&out)
        .args(set)
        .args(["--set", &format!("physics.conduction={conduction}")]);
    let o = run_limited(c, Duration::from_secs(900));
    let (so, se) = text(&o);
    assert!(o.status.success(), "{name}:\n{so}\n{se}");
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

#[test]
fn limited_conduction_keeps_the_maximum_principle_on_two_particles() {
    let g = run("limiter-galerkin", 1, "galerkin");
    let l = run("limiter-limited", 1, "limited");
    let l2 = run("limiter-limited-2", 2, "limited");
    let l3 = run("limiter-limited-3", 3, "limited");
    let t0 = f(&l["scene"]["material"]["initial_temperature_K"]);
    let q = |s: &serde_json::Value, k: &str| f(&s["qoi"][k]);
    println!(
        "two-particles 10 µm, 0.3 ms: Galerkin θ {:.1} .. {:.1} K ({} nodes below θ0 − 1 K), {} Newton; limited θ {:.3} .. {:.1} K, {} Newton, audit {:.2e}; 2 / 3 ranks max |Δ| of θmax {:.2e} / {:.2e}",
        q(&g, "min_temperature_K"),
        q(&g, "max_temperature_K"),
        q(&g, "max_nodes_below_initial"),
        g["counts"]["newton_iterations"],
        q(&l, "min_temperature_K"),
        q(&l, "max_temperature_K"),
        l["counts"]["newton_iterations"],
        f(&l["energy"]["relative_error"]),
        (q(&l, "max_temperature_K") - q(&l2, "max_temperature_K")).abs(),
        (q(&l, "max_temperature_K") - q(&l3, "max_temperature_K")).abs()
    );
    assert!(
        q(&g, "min_temperature_K") < t0 - 100.0,
        "the Galerkin baseline no longer undershoots: {}",
        g["qoi"]
    );
    assert!(q(&l, "min_temperature_K") >= t0 - 1.0, "limited undershoots: {}", l["qoi"]);
    assert_eq!(q(&l, "max_nodes_below_initial"), 0.0);
    assert!(q(&l, "max_temperature_K") <= q(&g, "max_temperature_K"), "{} vs {}", l["qoi"], g["qoi"]);
    assert!(f(&l["energy"]["relative_error"]) <= 1e-11, "{}", l["energy"]);
    for k in ["max_temperature_K", "min_temperature_K", "melt_depth_m", "molten_volume_m3"] {
        for (ranks, other) in [(2, &l2), (3, &l3)] {
            let (a, b) = (q(&l, k), q(other, k));
            assert!((a - b).abs() <= 1e-10 * a.abs().max(1e-30), "{k}: 1 rank {a}, {ranks} ranks {b}");
        }
    }
    assert!(f(&l2["energy"]["relative_error"]) <= 1e-11, "{}", l2["energy"]);
    assert!(f(&l3["energy"]["relative_error"]) <= 1e-11, "{}", l3["energy"]);
}

/// The explicit scheme (forward Euler at Δt = 2e-8 s, 40 µs of the same track): Galerkin
/// undershoots by tens of kelvin already; the limited rate keeps every node at or above θ0,
/// the maximum not above Galerkin's, the audit exact; 1 and 2 ranks agree.
#[test]
fn limited_conduction_explicit() {
    let set = ["--set", "time.scheme=explicit", "--set", "time.dt_s=2e-8", "--set", "time.end_s=4e-5"];
    let g = run_with("limiter-explicit-galerkin", 1, "galerkin", &set);
    let l = run_with("limiter-explicit-limited", 1, "limited", &set);
    let l2 = run_with("limiter-explicit-limited-2", 2, "limited", &set);
    let t0 = f(&l["scene"]["material"]["initial_temperature_K"]);
    let q = |s: &serde_json::Value, k: &str| f(&s["qoi"][k]);
    println!(
        "two-particles explicit 40 µs: Galerkin θ {:.1} .. {:.1} K; limited θ {:.3} .. {:.1} K, audit {:.2e}",
        q(&g, "min_temperature_K"),
        q(&g, "max_temperature_K"),
        q(&l, "min_temperature_K"),
        q(&l, "max_temperature_K"),
        f(&l["energy"]["relative_error"])
    );
    assert!(
        q(&g, "min_temperature_K") < t0 - 10.0,
        "the Galerkin baseline no longer undershoots: {}",
        g["qoi"]
    );
    assert!(q(&l, "min_temperature_K") >= t0 - 1.0, "limited undershoots: {}", l["qoi"]);
    assert!(q(&l, "max_temperature_K") <= q(&g, "max_temperature_K"));
    assert!(f(&l["energy"]["relative_error"]) <= 1e-11, "{}", l["energy"]);
    for k in ["max_temperature_K", "min_temperature_K"] {
        let (a, b) = (q(&l, k), q(&l2, k));
        assert!((a - b).abs() <= 1e-10 * a.abs(), "{k}: 1 rank {a}, 2 ranks {b}");
    }
}

/// At the README's own step (Δt = 1e-5 s, 5× the step above) α frozen after
/// `solver.newton.limiter_iterations` residuals is not the limiter of the converged
/// temperatures, and with the tightening passes off (`solver.newton.limiter_passes = 0`, the
/// default) a node ends below θ0 − 1 K. With 20 passes α is tightened to the limiter at the
/// solution until no node overshoots its neighbours by more than
/// `solver.newton.limiter_tolerance_K`: no node below θ0 − 1 K, the audit exact, the passes
/// counted in summary.json; 1 and 2 ranks agree.
#[test]
fn tightening_passes_keep_the_maximum_principle_at_large_dt() {
    let set =
        ["--set", "time.end_s=2e-4", "--set", "time.dt_s=1e-5", "--set", "solver.newton.limiter_passes=20"];
    let off =
        ["--set", "time.end_s=2e-4", "--set", "time.dt_s=1e-5", "--set", "solver.newton.limiter_passes=0"];
    let frozen = run_with("limiter-large-dt-frozen", 1, "limited", &off);
    let l = run_with("limiter-large-dt", 1, "limited", &set);
    let l2 = run_with("limiter-large-dt-2", 2, "limited", &set);
    let t0 = f(&l["scene"]["material"]["initial_temperature_K"]);
    let q = |s: &serde_json::Value, k: &str| f(&s["qoi"][k]);
    println!(
        "two-particles Δt 1e-5 s, 0.2 ms: frozen limiter θmin {:.3} K, {} Newton; tightened θmin {:.6} K θmax {:.1} K, {} Newton, {} passes, {} unmet, audit {:.2e}",
        q(&frozen, "min_temperature_K"),
        frozen["counts"]["newton_iterations"],
        q(&l, "min_temperature_K"),
        q(&l, "max_temperature_K"),
        l["counts"]["newton_iterations"],
        l["counts"]["limiter_passes"],
        l["counts"]["limiter_unmet_steps"],
        f(&l["energy"]["relative_error"])
    );
    assert!(
        q(&frozen, "min_temperature_K") < t0 - 1.0,
        "the frozen limiter no longer undershoots at this Δt (the test would not show the passes): {}",
        frozen["qoi"]
    );
    assert_eq!(frozen["counts"]["limiter_passes"], 0);
    assert!(q(&l, "min_temperature_K") >= t0 - 1.0, "tightened limiter undershoots: {}", l["qoi"]);
    assert_eq!(q(&l, "max_nodes_below_initial"), 0.0);
    assert!(l["counts"]["limiter_passes"].as_u64().unwrap() > 0, "{}", l["counts"]);
    assert_eq!(l["counts"]["limiter_unmet_steps"], 0, "{}", l["counts"]);
    assert!(f(&l["energy"]["relative_error"]) <= 1e-11, "{}", l["energy"]);
    for k in ["max_temperature_K", "min_temperature_K", "melt_depth_m"] {
        let (a, b) = (q(&l, k), q(&l2, k));
        assert!((a - b).abs() <= 1e-10 * a.abs().max(1e-30), "{k}: 1 rank {a}, 2 ranks {b}");
    }
    assert_eq!(l["counts"]["limiter_passes"], l2["counts"]["limiter_passes"]);
}
