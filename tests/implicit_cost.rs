//! The cost of implicit steps (issue #15, item 2), through the real binary: a step whose
//! system is linear in θ (constant properties, Galerkin conduction, a surface flux on an
//! insulated box: the peer benchmark's problem at 20 µm edges) is one Newton update on a
//! tangent and preconditioner built once per Δt, and gives bitwise the temperatures of a run
//! that assembles them every step; a Δt change rebuilds them; a restart equals the straight
//! run; one and two ranks agree; on a nonlinear scene `reuse_preconditioner = "run"` builds
//! fewer preconditioners and converges to the same solution. The work counts are read from
//! summary.json `counts` (`tangent_assemblies`, `pc_setups`, `newton_iterations`).

mod common;
use common::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

const PEER: &str = "jobs/scenes/peer-halfspace-ci.toml";
const LIMIT: Duration = Duration::from_secs(600);

/// The linear problem: 20 µm edges (16 × 11 × 6 vertices), Galerkin conduction, the (5.4)
/// surface flux, Δt = 2 µs, 10 steps, checkpoints every 5 steps.
const LINEAR: [&str; 7] = [
    "geometry.edge_length_m=2e-5",
    "physics.conduction=galerkin",
    "laser.source=surface-flux",
    "laser.profile=gaussian-untruncated",
    "time.end_s=2e-5",
    "output.checkpoint_every_steps=5",
    "output.keep_checkpoints=10",
];

/// `meltpoint run SCENE --out DIR --set ...` on `ranks` ranks; panics unless it exits 0.
fn run(ranks: usize, scene: &str, out: &Path, set: &[&str]) -> serde_json::Value {
    let mut c = meltpoint_on(ranks);
    c.current_dir(root()).arg("run").arg(scene).arg("--out").arg(out);
    for s in set {
        c.arg("--set").arg(s);
    }
    let o = run_limited(c, LIMIT);
    let (so, se) = text(&o);
    assert!(o.status.success(), "{scene} {set:?}:\n{so}\n{se}");
    summary_of(out)
}

fn count(s: &serde_json::Value, key: &str) -> u64 {
    s["counts"][key].as_u64().unwrap_or_else(|| panic!("counts.{key} missing: {}", s["counts"]))
}

/// Final nodal θ by global id, from the checkpoint of `step`.
fn theta(dir: &Path, step: u64) -> BTreeMap<u64, f64> {
    by_gid(&dir.join(format!("checkpoints/chk_{step:06}.h5")), "/nodes/gid", "/nodes/temperature")
}

/// max |a − b| over the nodes, and max (a − 300 K), the largest temperature rise.
fn difference(a: &BTreeMap<u64, f64>, b: &BTreeMap<u64, f64>) -> (f64, f64) {
    assert_eq!(a.len(), b.len());
    let d = a.iter().map(|(g, v)| (v - b[g]).abs()).fold(0.0, f64::max);
    let rise = a.values().map(|v| v - 300.0).fold(0.0, f64::max);
    (d, rise)
}

fn with(extra: &[&'static str]) -> Vec<&'static str> {
    LINEAR.iter().copied().chain(extra.iter().copied()).collect()
}

#[test]
fn linear_steps_assemble_one_tangent_and_equal_reassembly_bitwise() {
    let kept = scratch("implicit-cost-kept");
    let sk = run(1, PEER, &kept, &LINEAR);
    let every = scratch("implicit-cost-every");
    let se = run(1, PEER, &every, &with(&["solver.newton.linear_steps=reassemble"]));
    let newton = scratch("implicit-cost-newton");
    let sn = run(1, PEER, &newton, &with(&["solver.newton.linear_steps=newton"]));
    assert_eq!(sk["steps"], 10);
    // One update per step; one tangent and one preconditioner for the run.
    assert_eq!(count(&sk, "newton_iterations"), 10);
    assert_eq!((count(&sk, "tangent_assemblies"), count(&sk, "pc_setups")), (1, 1));
    assert_eq!(count(&sk, "dt_halvings"), 0);
    // The same update on a tangent and ILU(0) built every step: bitwise the same θ.
    assert_eq!(count(&se, "newton_iterations"), 10);
    assert_eq!((count(&se, "tangent_assemblies"), count(&se, "pc_setups")), (10, 10));
    let (tk, te) = (theta(&kept, 10), theta(&every, 10));
    assert!(tk == te, "kept and re-assembled tangents differ: {:?}", difference(&tk, &te));
    // Newton's own test (a tangent per update) stops at the same θ to within the KSP
    // tolerance's effect: 1e-12 of the temperature rise.
    let newton_updates = count(&sn, "newton_iterations");
    assert!(newton_updates >= 10);
    assert_eq!(count(&sn, "tangent_assemblies"), newton_updates);
    let (d, rise) = difference(&tk, &theta(&newton, 10));
    println!("kept against newton: max |Δθ| = {d:.3e} K of a {rise:.1} K rise, {newton_updates} updates");
    assert!(rise > 100.0, "the flux heats the box: rise {rise} K");
    assert!(d <= 1e-12 * rise, "max |Δθ| = {d:e} K");
    // Energy: the stored enthalpy rise equals the input (insulated box) to round-off.
    let err = sk["energy"]["relative_error"].as_f64().expect("energy.relative_error");
    println!("energy audit of the kept run: {err:.3e}");
    assert!(err.abs() <= 1e-11, "energy audit {err:e}");
}

#[test]
fn a_changed_dt_rebuilds_the_tangent() {
    // 2.1e-5 s in steps of 2e-6 s: ten full steps and a last one of 1e-6 s.
    let kept = scratch("implicit-cost-dt-kept");
    let sk = run(1, PEER, &kept, &with(&["time.end_s=2.1e-5"]));
    assert_eq!(sk["steps"], 11);
    assert_eq!((count(&sk, "tangent_assemblies"), count(&sk, "pc_setups")), (2, 2));
    let every = scratch("implicit-cost-dt-every");
    let se = run(1, PEER, &every, &with(&["time.end_s=2.1e-5", "solver.newton.linear_steps=reassemble"]));
    assert_eq!(count(&se, "tangent_assemblies"), 11);
    let (tk, te) = (theta(&kept, 11), theta(&every, 11));
    assert!(tk == te, "after a Δt change: {:?}", difference(&tk, &te));
}

#[test]
fn linear_restart_equals_the_straight_run_bitwise() {
    let straight = scratch("implicit-cost-straight");
    run(1, PEER, &straight, &LINEAR);
    let restarted = scratch("implicit-cost-restarted");
    let mut c = meltpoint_on(1);
    c.current_dir(root())
        .arg("run")
        .arg("--restart")
        .arg(straight.join("checkpoints/chk_000005.h5"))
        .arg("--out")
        .arg(&restarted);
    let o = run_limited(c, LIMIT);
    assert!(o.status.success(), "{:?}", text(&o));
    let sr = summary_of(&restarted);
    assert_eq!(count(&sr, "restarted_from_step"), 5);
    // The restarted process builds its own tangent once.
    assert_eq!((count(&sr, "tangent_assemblies"), count(&sr, "pc_setups")), (1, 1));
    let (ts, tr) = (theta(&straight, 10), theta(&restarted, 10));
    assert!(ts == tr, "restart differs: {:?}", difference(&ts, &tr));
}

#[test]
fn linear_steps_agree_on_1_and_2_ranks() {
    let one = scratch("implicit-cost-1rank");
    run(1, PEER, &one, &LINEAR);
    let two = scratch("implicit-cost-2ranks");
    let s2 = run(2, PEER, &two, &LINEAR);
    assert_eq!((count(&s2, "tangent_assemblies"), count(&s2, "pc_setups")), (1, 1));
    assert_eq!(count(&s2, "newton_iterations"), 10);
    // Block Jacobi + ILU(0) on two ranks is another preconditioner: the solves agree to
    // the KSP tolerance, not bitwise.
    let (d, rise) = difference(&theta(&one, 10), &theta(&two, 10));
    println!("1 against 2 ranks: max |Δθ| = {d:.3e} K of a {rise:.1} K rise");
    assert!(d <= 1e-11 * rise, "max |Δθ| = {d:e} K");
}

#[test]
fn nonlinear_run_reuse_builds_fewer_preconditioners_for_the_same_solution() {
    // Two-particles-ci (SS316L: k(θ), c(θ), latent heat), 10 steps: nonlinear, so every
    // Newton update assembles its tangent; by default each gets its own preconditioner.
    let set = ["time.end_s=1e-4", "output.checkpoint_every_steps=10"];
    let scene = "jobs/scenes/two-particles-ci.toml";
    let fresh = scratch("implicit-cost-tp-fresh");
    let sf = run(1, scene, &fresh, &set);
    let newton = count(&sf, "newton_iterations");
    assert_eq!(count(&sf, "tangent_assemblies"), newton);
    assert_eq!(count(&sf, "pc_setups"), newton);
    let kept = scratch("implicit-cost-tp-run");
    let sk = run(1, scene, &kept, &[set[0], set[1], "solver.newton.reuse_preconditioner=run"]);
    assert_eq!(count(&sk, "tangent_assemblies"), count(&sk, "newton_iterations"));
    println!(
        "two-particles-ci, 10 steps: default {} updates / {} PCs / {} KSP its; \"run\" {} / {} / {}",
        newton,
        count(&sf, "pc_setups"),
        count(&sf, "ksp_iterations"),
        count(&sk, "newton_iterations"),
        count(&sk, "pc_setups"),
        count(&sk, "ksp_iterations")
    );
    assert!(count(&sk, "pc_setups") < count(&sk, "newton_iterations"));
    // Both converge to Newton's tolerance: the same θ to 1e-9 of the rise.
    let (d, rise) = difference(&theta(&fresh, 10), &theta(&kept, 10));
    println!("fresh against run-long preconditioner: max |Δθ| = {d:.3e} K of a {rise:.1} K rise");
    assert!(rise > 100.0);
    assert!(d <= 1e-9 * rise, "max |Δθ| = {d:e} K");
}
