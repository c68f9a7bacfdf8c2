//! `time.integrator = "bdf2"` through the CLI (the integrator itself is tested in
//! tests/bdf2.rs, in-process; spawning processes from a binary that has MPI initialized fails
//! with EFAULT under OpenMPI, so the two live apart):
//!
//! - `bdf2_restart_is_bitwise`: a run restarted from a checkpoint in its middle ends with the
//!   same θ^n and θ^{n−1}, bit for bit, as the uninterrupted one.
//! - `bdf2_same_on_1_2_ranks`: the peer half-space with the surface flux, Galerkin conduction
//!   and BDF2 on 1 and 2 ranks, ≤ 1e-10.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::time::Duration;

const LIMIT: Duration = Duration::from_secs(900);
const PEER: &str = "jobs/scenes/peer-halfspace-ci.toml";
const BDF2_PEER: [&str; 8] = [
    "--set",
    "laser.source=surface-flux",
    "--set",
    "laser.profile=gaussian-untruncated",
    "--set",
    "physics.conduction=galerkin",
    "--set",
    "time.integrator=bdf2",
];

fn run_on(n: usize, tag: &str, args: &[&str]) -> PathBuf {
    let out = scratch(&format!("bdf2-{tag}-n{n}"));
    let mut c = meltpoint_on(n);
    c.current_dir(root()).args(args).arg("--out").arg(&out);
    let o = run_limited(c, LIMIT);
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{args:?} on {n} ranks failed:\n{so}\n{se}");
    out
}

fn checkpoint(dir: &Path, step: u64) -> PathBuf {
    dir.join("checkpoints").join(format!("chk_{step:06}.h5"))
}

#[test]
fn bdf2_restart_is_bitwise() {
    let mut args = vec!["run", PEER];
    args.extend(BDF2_PEER);
    args.extend(["--set", "output.checkpoint_every_steps=10"]);
    let straight = run_on(1, "straight", &args);
    let mid = checkpoint(&straight, 10);
    let dt_prev = h5_f64(&mid, "/state/previous_dt_s");
    assert_eq!(dt_prev, vec![2e-6], "the checkpoint holds Δt_(n−1)");
    let restarted = run_on(1, "restarted", &["run", "--restart", mid.to_str().unwrap()]);
    let (a, b) = (checkpoint(&straight, 25), checkpoint(&restarted, 25));
    for col in ["/nodes/temperature", "/nodes/previous_temperature"] {
        let (x, y) = (by_gid(&a, "/nodes/gid", col), by_gid(&b, "/nodes/gid", col));
        assert_eq!(x.len(), y.len());
        let same = x.iter().zip(&y).all(|((g, u), (h, v))| g == h && u.to_bits() == v.to_bits());
        assert!(same, "{col}: the restarted run differs from the straight one");
    }
    // θ^{n−1} is not θ^n: the column carries the previous step.
    let (t, tp) = (h5_f64(&a, "/nodes/temperature"), h5_f64(&a, "/nodes/previous_temperature"));
    assert!(t.iter().zip(&tp).any(|(x, y)| x != y));
    let (sa, sb) = (summary_of(&straight), summary_of(&restarted));
    for k in ["input_J", "stored_J", "relative_error", "scheme_memory_J"] {
        assert_eq!(sa["energy"][k], sb["energy"][k], "energy.{k}");
    }
    assert_eq!(sa["qoi"]["max_temperature_K"], sb["qoi"]["max_temperature_K"]);
}

#[test]
fn bdf2_same_on_1_2_ranks() {
    let mut args = vec!["run", PEER];
    args.extend(BDF2_PEER);
    let (r1, r2) = (run_on(1, "ranks", &args), run_on(2, "ranks", &args));
    let (a, b) = (checkpoint(&r1, 25), checkpoint(&r2, 25));
    let nodes = field_difference(
        &by_gid(&a, "/nodes/gid", "/nodes/temperature"),
        &by_gid(&b, "/nodes/gid", "/nodes/temperature"),
    );
    let (q, which) = summary_difference(&r1, &r2);
    eprintln!("peer half-space, BDF2, 1 vs 2 ranks: nodal θ {nodes:.2e}, QoIs/energy {q:.2e} ({which})");
    assert!(nodes <= 1e-10, "nodal θ differs by {nodes:e}");
    assert!(q <= 1e-10, "{which}: {q:e}");
    let s = summary_of(&r1);
    assert!(s["energy"]["relative_error"].as_f64().unwrap() < 1e-10);
}
