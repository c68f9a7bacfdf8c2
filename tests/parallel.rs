//! One answer on any rank count (issue #6): every thermal and ray scene of `jobs/scenes/` (the
//! CI-sized variants) run on 1, 2 and 3 ranks gives the same nodal temperatures (by global id)
//! and the same QoIs to ≤ 1e-10 relative; a rank that owns nothing neither hangs nor crashes;
//! restarts move between rank counts within the same bound.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The cross-rank bound every later issue uses.
const CROSS_RANK: f64 = 1e-10;
const LIMIT: Duration = Duration::from_secs(900);

/// Runs `scene` on `n` ranks (1: without mpirun) into a fresh directory.
fn run_on(n: usize, scene: &str, tag: &str, extra: &[&str]) -> PathBuf {
    let out = scratch(&format!("parallel-{tag}-n{n}"));
    let mut c = meltpoint_on(n);
    c.current_dir(root()).arg("run").arg(scene).arg("--out").arg(&out).args(extra);
    let o = run_limited(c, LIMIT);
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{scene} on {n} ranks failed:\n{so}\n{se}");
    out
}

fn final_checkpoint(dir: &Path) -> PathBuf {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir.join("checkpoints"))
        .expect("checkpoints")
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("chk_"))
        .collect();
    v.sort();
    v.pop().expect("a checkpoint")
}

fn final_fields(dir: &Path) -> PathBuf {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir.join("fields"))
        .expect("fields")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "h5"))
        .collect();
    v.sort();
    v.pop().expect("a field file")
}

/// Compares two runs: final nodal θ (checkpoint), final point θ (field file), QoIs, energy.
fn assert_same_answer(a: &Path, b: &Path, what: &str) -> (f64, f64, f64) {
    let (ca, cb) = (final_checkpoint(a), final_checkpoint(b));
    let nodes = field_difference(
        &by_gid(&ca, "/nodes/gid", "/nodes/temperature"),
        &by_gid(&cb, "/nodes/gid", "/nodes/temperature"),
    );
    let (fa, fb) = (final_fields(a), final_fields(b));
    let points = field_difference(
        &by_gid(&fa, "/points/gid", "/points/temperature"),
        &by_gid(&fb, "/points/gid", "/points/temperature"),
    );
    let (q, which) = summary_difference(a, b);
    eprintln!("{what}: nodal θ {nodes:.2e}, point θ {points:.2e}, QoIs/energy {q:.2e} ({which})");
    assert!(nodes <= CROSS_RANK, "{what}: nodal temperatures differ by {nodes:e}");
    assert!(points <= CROSS_RANK, "{what}: point temperatures differ by {points:e}");
    assert!(q <= CROSS_RANK, "{what}: {which} (relative {q:e})");
    (nodes, points, q)
}

/// Runs a scene on 1, 2 and 3 ranks and compares; also checks that the parts really split the
/// work (per-rank counts in summary.json).
fn one_two_three(scene: &str, tag: &str) {
    one_two_three_with(scene, tag, &[]);
}

/// [`one_two_three`] with extra arguments (`--set` overrides); returns the differences of
/// 1 vs 2 and 1 vs 3 ranks (nodal θ, point θ, QoIs).
fn one_two_three_with(scene: &str, tag: &str, extra: &[&str]) -> [(f64, f64, f64); 2] {
    let r1 = run_on(1, scene, tag, extra);
    let r2 = run_on(2, scene, tag, extra);
    let r3 = run_on(3, scene, tag, extra);
    let d2 = assert_same_answer(&r1, &r2, &format!("{tag} 1 vs 2 ranks"));
    let d3 = assert_same_answer(&r1, &r3, &format!("{tag} 1 vs 3 ranks"));
    for (dir, n) in [(&r2, 2usize), (&r3, 3)] {
        let s = summary_of(dir);
        let ranks = s["counts"]["decomposition"]["ranks"].as_array().expect("per-rank counts").clone();
        assert_eq!(ranks.len(), n);
        let owned: u64 = ranks.iter().map(|r| r["owned_points"].as_u64().unwrap()).sum();
        let owned_nodes: u64 = ranks.iter().map(|r| r["owned_nodes"].as_u64().unwrap()).sum();
        assert_eq!(owned, s["counts"]["points"].as_u64().unwrap(), "every point owned once");
        assert_eq!(owned_nodes, s["counts"]["nodes"].as_u64().unwrap(), "every node owned once");
        assert!(ranks.iter().all(|r| r["owned_points"].as_u64().unwrap() > 0), "{tag}: an empty part");
        // Peak memory per rank, and the largest as the run's.
        let rss: Vec<u64> = s["peak_rss_bytes_per_rank"]
            .as_array()
            .expect("per-rank memory")
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert_eq!(rss.len(), n, "{tag}: one peak per rank");
        assert!(rss.iter().all(|&b| b > 0), "{tag}: {rss:?}");
        assert_eq!(rss.iter().copied().max(), s["peak_rss_bytes"].as_u64(), "{tag}");
        let imb = s["counts"]["decomposition"]["point_imbalance"].as_f64().unwrap();
        assert!(imb < 0.25, "{tag} on {n} ranks: point imbalance {imb}");
        check_ray_work(&r1, dir, tag);
        // Exact preallocation: no mallocs while assembling the implicit tangent.
        assert_eq!(s["counts"]["assembly_mallocs"].as_u64(), Some(0), "{tag} on {n} ranks");
    }
    [d2, d3]
}

/// With rays on, each ray step is done by exactly one rank (the per-rank ray steps add up to
/// the one-rank count), by more than one rank, and about evenly on 2 ranks.
fn check_ray_work(r1: &Path, rn: &Path, tag: &str) {
    let one = summary_of(r1);
    let steps1 = one["counts"]["decomposition"]["ranks"][0]["ray_steps"].as_u64().unwrap();
    if steps1 == 0 {
        return;
    }
    let s = summary_of(rn);
    let ranks = s["counts"]["decomposition"]["ranks"].as_array().unwrap().clone();
    let steps: Vec<u64> = ranks.iter().map(|r| r["ray_steps"].as_u64().unwrap()).collect();
    let targets: Vec<u64> = ranks.iter().map(|r| r["ray_targets"].as_u64().unwrap()).collect();
    let points = s["counts"]["points"].as_u64().unwrap();
    eprintln!("{tag} on {} ranks: ray steps per rank {steps:?} (one rank: {steps1}), ray targets {targets:?} of {points} points", ranks.len());
    assert_eq!(steps.iter().sum::<u64>(), steps1, "{tag}: ray steps not conserved");
    let owned: u64 = ranks.iter().map(|r| r["rays_in_flight_owned"].as_u64().unwrap()).sum();
    let in_flight1 = one["counts"]["decomposition"]["ranks"][0]["rays_in_flight_owned"].as_u64().unwrap();
    assert_eq!(owned, in_flight1, "{tag}: rays in flight at the end, owned once each");
    assert!(targets.iter().all(|&t| t <= points && t > 0), "{tag}: ray targets {targets:?}");
    // The RCB never cuts across the beam axis of a ray scene, so every part reaches the
    // irradiated top and shares the ray work (cube-rays-ci was cut horizontally before, and
    // the top rank traced every ray: [0, 180240] on 2 ranks). The beam is centred on both
    // scenes, so on 2 ranks each side traces at least 40 % of the ray steps.
    assert!(steps.iter().filter(|&&k| k > 0).count() >= 2, "{tag}: rays traced by one rank only: {steps:?}");
    if ranks.len() == 2 {
        let lo = *steps.iter().min().unwrap() as f64;
        assert!(lo >= 0.4 * steps1 as f64, "{tag}: ray work not shared: {steps:?} of {steps1}");
    }
}

#[test]
fn cube_uniform_same_on_1_2_3_ranks() {
    one_two_three("jobs/scenes/cube-uniform-ci.toml", "cube-uniform");
}

#[test]
fn conduction_erf_same_on_1_2_3_ranks() {
    one_two_three("jobs/scenes/conduction-erf-ci.toml", "conduction-erf");
}

#[test]
fn sphere_beer_lambert_same_on_1_2_3_ranks() {
    one_two_three("jobs/scenes/sphere-beer-lambert-ci.toml", "sphere-beer-lambert");
}

#[test]
fn plate_track_same_on_1_2_3_ranks() {
    one_two_three("jobs/scenes/plate-track-ci.toml", "plate-track");
}

/// Scan strategies: a contour and islands of hatches (`[laser.hatch]`), and two beams with
/// their own paths and powers (`[[laser.beam]]`).
#[test]
fn plate_hatch_and_two_beams_same_on_1_2_3_ranks() {
    one_two_three("jobs/scenes/plate-hatch-ci.toml", "plate-hatch");
    one_two_three("jobs/scenes/plate-two-beams-ci.toml", "plate-two-beams");
}

/// `plate-track-tm-ci` (the chapter-4 model on a scanned plate, melting and re-solidifying)
/// for its first 20 steps on 1 and 2 ranks: the QoIs (peak θ, von Mises, plastic strain,
/// phase fractions) and the energy agree. The displacement of the quasi-static liquid is not
/// compared (no shear stiffness but 2η/Δt: see `full_mechanics_same_on_1_2_ranks`).
#[test]
fn plate_track_tm_same_qois_on_1_2_ranks() {
    let scene = "jobs/scenes/plate-track-tm-ci.toml";
    let extra = ["--set", "time.end_s=2e-4"];
    let dirs: Vec<PathBuf> = [1, 2].into_iter().map(|n| run_on(n, scene, "plate-track-tm", &extra)).collect();
    let (q, which) = summary_difference(&dirs[0], &dirs[1]);
    eprintln!("plate-track-tm-ci, 20 steps, 1 vs 2 ranks: QoIs/energy {q:.2e} ({which})");
    assert!(q <= CROSS_RANK, "{which} (relative {q:e})");
    assert!(summary_of(&dirs[0])["qoi"]["resolidified_fraction"].as_f64().unwrap() > 0.0);
}

#[test]
fn two_particles_implicit_same_on_1_2_3_ranks() {
    one_two_three("jobs/scenes/two-particles-ci.toml", "two-particles");
}

#[test]
fn peer_halfspace_same_on_1_2_3_ranks() {
    one_two_three("jobs/scenes/peer-halfspace-ci.toml", "peer-halfspace");
}

/// The laser surface flux (5.3): every rank evaluates the flux on the whole lit surface and
/// hands its owned nodes' Q_I to the system, so each node counts once.
#[test]
fn peer_halfspace_surface_flux_same_on_1_2_3_ranks() {
    let sf = ["--set", "laser.source=surface-flux", "--set", "laser.profile=gaussian-untruncated"];
    one_two_three_with("jobs/scenes/peer-halfspace-ci.toml", "peer-surface", &sf);
    // Explicit: bitwise the same on every rank count.
    let explicit = [&sf[..], &["--set", "time.scheme=explicit"]].concat();
    let d = one_two_three_with("jobs/scenes/peer-halfspace-ci.toml", "peer-surface-explicit", &explicit);
    for (nodes, points, _) in d {
        assert_eq!((nodes, points), (0.0, 0.0), "explicit surface flux not bitwise across ranks");
    }
}

#[test]
fn plate_track_surface_flux_same_on_1_2_3_ranks() {
    one_two_three_with(
        "jobs/scenes/plate-track-ci.toml",
        "plate-surface",
        &["--set", "laser.source=surface-flux"],
    );
}

#[test]
fn cube_rays_same_on_1_2_3_ranks() {
    one_two_three("jobs/scenes/cube-rays-ci.toml", "cube-rays");
}

#[test]
fn sphere_rays_same_on_1_2_3_ranks() {
    one_two_three("jobs/scenes/sphere-rays-ci.toml", "sphere-rays");
}

/// Thermo-elastic runs share the assembly and the solves over the ranks; the moved cloud is
/// partitioned afresh every step (the state is replicated), so points and nodes change owner
/// as they move. After several steps of motion (supports searched again after each) the
/// answer is the one-rank answer to the Newton and KSP tolerances, ≤ 1e-10. (Before the
/// search's volume test (6.37) got its tie margin on moved clouds, 5 steps of cube-free-laser
/// differed by 3e-5: ties of a support's hull volume with the point volume were decided by
/// round-off.)
#[test]
fn thermo_elastic_same_on_1_2_3_ranks() {
    for (scene, tag, end, last) in [
        ("tests/scenes/cube-free-laser.toml", "cube-free-laser", "5e-6", 5),
        ("jobs/scenes/two-particles-tm-ci.toml", "two-particles-tm", "5e-5", 5),
        ("jobs/scenes/cube-constrained-ci.toml", "cube-constrained", "5e-5", 10),
    ] {
        let end = format!("time.end_s={end}");
        let dirs: Vec<PathBuf> =
            [1, 2, 3].into_iter().map(|n| run_on(n, scene, &format!("tm-{tag}"), &["--set", &end])).collect();
        let file = |d: &Path| d.join(format!("fields/field_{last:06}.h5"));
        for (k, d) in dirs.iter().enumerate().skip(1) {
            let s = summary_of(d);
            assert_eq!(s["mode"], "thermo-elastic");
            assert_eq!(s["ranks"].as_u64(), Some(k as u64 + 1));
            assert_eq!(s["counts"]["assembly_mallocs"].as_u64(), Some(0), "{tag}");
            assert_eq!(
                s["counts"]["rebuild_support_enlargements"],
                summary_of(&dirs[0])["counts"]["rebuild_support_enlargements"],
                "{tag}: the support searches took other decisions on {} ranks",
                k + 1
            );
            for (set, offset) in
                [("/nodes/displacement", 0.0), ("/nodes/temperature", 0.0), ("/points/det_F", 1.0)]
            {
                let (a, b) = (h5_f64(&file(&dirs[0]), set), h5_f64(&file(d), set));
                assert_eq!(a.len(), b.len());
                let scale = a.iter().fold(0.0f64, |m, v| m.max((v - offset).abs())).max(1e-300);
                let diff = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max) / scale;
                eprintln!(
                    "{tag}, {last} steps, 1 vs {} ranks: {set} differs by {diff:.2e} (relative)",
                    k + 1
                );
                assert!(diff <= 1e-10, "{tag} {set} on {} ranks: {diff:e}", k + 1);
            }
        }
    }
}

/// `physics.mechanics = "full"` on 1 and 2 ranks: the bar of `bar-heat-cool-ci` heated past
/// yield and cooled past reverse yield (every point plastic, then re-yielding); the points'
/// history is updated from the gathered increments on every rank alike.
#[test]
fn full_mechanics_same_on_1_2_ranks() {
    // Newton to 1e-15: the bar's u is small (the ends are held), so the default 1e-13 leaves
    // 2e-10 of max |u| between rank counts (where Newton stops). Not compared here: the free
    // bar melted quasi-statically (the CLI restart test's), whose liquid has no shear stiffness
    // but 2η/Δt, so its displacement is ill-determined and differs between rank counts at O(1).
    {
        let (tag, extra) = ("bar", ["--set", "solver.newton.rtol=1e-15"]);
        let scene = "jobs/scenes/bar-heat-cool-ci.toml";
        let dirs: Vec<PathBuf> =
            [1, 2].into_iter().map(|n| run_on(n, scene, &format!("full-{tag}"), &extra)).collect();
        let file = |d: &Path| d.join("fields/field_000020.h5");
        let s = summary_of(&dirs[1]);
        assert_eq!(s["mode"], "full");
        assert_eq!(s["ranks"].as_u64(), Some(2));
        assert_eq!(s["counts"]["assembly_mallocs"].as_u64(), Some(0), "{tag}");
        for (set, offset) in [
            ("/nodes/displacement", 0.0),
            ("/nodes/temperature", 0.0),
            ("/points/det_F", 1.0),
            ("/points/stress", 0.0),
            ("/points/plastic_strain", 0.0),
        ] {
            let (a, b) = (h5_f64(&file(&dirs[0]), set), h5_f64(&file(&dirs[1]), set));
            assert_eq!(a.len(), b.len());
            let scale = a.iter().fold(0.0f64, |m, v| m.max((v - offset).abs())).max(1e-300);
            let diff = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max) / scale;
            eprintln!("full {tag}, 20 steps, 1 vs 2 ranks: {set} differs by {diff:.2e} (relative)");
            assert!(diff <= 1e-10, "{tag} {set}: {diff:e}");
        }
        let q = |d: &Path| summary_of(d)["qoi"]["max_plastic_strain"].as_f64().unwrap();
        assert!(q(&dirs[0]) > 1e-3 && (q(&dirs[0]) - q(&dirs[1])).abs() <= 1e-10 * q(&dirs[0]));
    }
}

/// A thermo-elastic checkpoint written on one rank after motion (step 3 of 5) continues on 2
/// ranks (the replicated state is read whole) to the one-rank answer within 1e-10.
#[test]
fn thermo_elastic_restart_on_another_rank_count() {
    let scene = "tests/scenes/cube-free-laser.toml";
    let one = run_on(1, scene, "tm-restart-1", &["--set", "output.checkpoint_every_steps=3"]);
    let out = scratch("parallel-tm-restart-n2");
    let mut c = meltpoint_on(2);
    c.current_dir(root())
        .arg("run")
        .arg("--restart")
        .arg(one.join("checkpoints/chk_000003.h5"))
        .arg("--out")
        .arg(&out);
    let o = run_limited(c, LIMIT);
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{so}\n{se}");
    assert!(so.contains("restarted     : step 3"), "{so}");
    for (set, offset) in [("/nodes/displacement", 0.0), ("/nodes/temperature", 0.0), ("/points/det_F", 1.0)] {
        let (a, b) = (
            h5_f64(&one.join("fields/field_000005.h5"), set),
            h5_f64(&out.join("fields/field_000005.h5"), set),
        );
        assert_eq!(a.len(), b.len());
        let scale = a.iter().fold(0.0f64, |m, v| m.max((v - offset).abs())).max(1e-300);
        let diff = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max) / scale;
        eprintln!(
            "cube-free-laser restarted at step 3 on 2 ranks: {set} differs by {diff:.2e} from one rank"
        );
        assert!(diff <= 1e-10, "{set}: {diff:e}");
    }
}

/// A per-gid field of `width` values (rows in file order, keyed by `gid_set`).
fn rows_by_gid(
    file: &Path,
    gid_set: &str,
    values: &str,
    width: usize,
) -> std::collections::BTreeMap<u64, Vec<f64>> {
    let g = h5_u64(file, gid_set);
    let v = h5_f64(file, values);
    assert_eq!(v.len(), width * g.len(), "{values} in {}", file.display());
    g.into_iter().zip(v.chunks_exact(width).map(|c| c.to_vec())).collect()
}

/// The free-surface diagnostics (#17) of the sphere on 1 and 2 ranks: the nodal color
/// gradient and nodal sums are reverse-added, the smoothing passes forwarded, the level set and
/// the curvature smoothing gathered (src/physics/surface.rs, "On a partitioned cloud"); every
/// surface field by gid and every QoI agree to 1e-10, the surface flags exactly. With the
/// level-set gradient (default) and with the seed's (9.9), whose c_I is the ray tracer's.
#[test]
fn sphere_curvature_surface_same_on_1_2_ranks() {
    for (tag, extra) in [
        ("sphere-ls", vec![]),
        (
            "sphere-seed",
            vec![
                "--set",
                "diagnostics.surface.gradient=\"seed\"",
                "--set",
                "diagnostics.surface.cutoff_c_m=5e-7",
            ],
        ),
    ] {
        let scene = "jobs/scenes/sphere-curvature-ci.toml";
        let r1 = run_on(1, scene, tag, &extra);
        let r2 = run_on(2, scene, tag, &extra);
        // Not assert_same_answer: with no heating the stored energy is 0 on one rank and
        // round-off (−7e-21 J) on two, which a relative bound cannot compare.
        let (f1, f2) = (final_fields(&r1), final_fields(&r2));
        let mut worst = 0.0f64;
        for (set, name, width) in [
            ("points", "kappa", 1),
            ("points", "kappa_div", 1),
            ("points", "mean_curvature", 1),
            ("points", "normal", 3),
            ("nodes", "normal", 3),
            ("nodes", "color_gradient", 3),
            ("nodes", "phi", 1),
        ] {
            let gids = format!("/{set}/gid");
            let path = format!("/{set}/{name}");
            let (a, b) = (rows_by_gid(&f1, &gids, &path, width), rows_by_gid(&f2, &gids, &path, width));
            assert!(a.keys().eq(b.keys()), "{tag}: {path}: different ids");
            let scale = a.values().flatten().fold(0.0f64, |m, v| m.max(v.abs())).max(f64::MIN_POSITIVE);
            let d = a
                .iter()
                .flat_map(|(k, v)| v.iter().zip(&b[k]).map(|(x, y)| (x - y).abs()))
                .fold(0.0, f64::max)
                / scale;
            eprintln!("{tag} 1 vs 2 ranks: {path} differs by {d:.2e} (relative to its largest value)");
            assert!(d <= CROSS_RANK, "{tag}: {path}: {d:e}");
            worst = worst.max(d);
        }
        for set in ["points", "nodes"] {
            let flags = |f: &Path| -> std::collections::BTreeMap<u64, u8> {
                h5_u64(f, &format!("/{set}/gid"))
                    .into_iter()
                    .zip(h5_bytes(f, &format!("/{set}/surface")))
                    .collect()
            };
            assert_eq!(flags(&f1), flags(&f2), "{tag}: /{set}/surface");
        }
        let (s1, s2) = (summary_of(&r1), summary_of(&r2));
        assert_eq!(s1["counts"]["surface"], s2["counts"]["surface"], "{tag}: surface counts");
        let q1 = s1["qoi"].as_object().unwrap();
        let names: Vec<&String> = q1.keys().filter(|k| k.starts_with("surface_")).collect();
        assert_eq!(names.len(), 7, "{tag}: surface QoIs {names:?}");
        for k in names {
            let (x, y) = (q1[k].as_f64().unwrap(), s2["qoi"][k].as_f64().unwrap());
            let d = (x - y).abs() / x.abs();
            eprintln!("{tag} 1 vs 2 ranks: qoi.{k} = {x:.6e}, differs by {d:.2e}");
            assert!(d <= CROSS_RANK, "{tag}: qoi.{k}: {x:e} vs {y:e}");
        }
        // The two parts really split the sphere and hold ghosts (the exchanges ran).
        let ranks = s2["counts"]["decomposition"]["ranks"].as_array().unwrap().clone();
        assert_eq!(ranks.len(), 2);
        for r in &ranks {
            assert!(r["owned_points"].as_u64().unwrap() > 0 && r["ghost_nodes"].as_u64().unwrap() > 0, "{r}");
        }
        let t1 = by_gid(&f1, "/points/gid", "/points/temperature");
        assert_eq!(field_difference(&t1, &by_gid(&f2, "/points/gid", "/points/temperature")), 0.0);
        eprintln!("{tag}: worst surface field difference {worst:.2e}");
    }
}

/// `droplet-ci` (a liquid sphere under the CSF load of `[physics.surface_tension]`, #17) for
/// its first 3 steps on 1 and 2 ranks: the load is computed on the replicated cloud on every
/// rank, the QoIs (mean pressure, kinetic energy, displacement) and the energy agree.
#[test]
fn droplet_same_qois_on_1_2_ranks() {
    let scene = "jobs/scenes/droplet-ci.toml";
    let extra = ["--set", "time.end_s=3e-7"];
    let dirs: Vec<PathBuf> = [1, 2].into_iter().map(|n| run_on(n, scene, "droplet", &extra)).collect();
    let (q, which) = summary_difference(&dirs[0], &dirs[1]);
    eprintln!("droplet-ci, 3 steps, 1 vs 2 ranks: QoIs/energy {q:.2e} ({which})");
    assert!(q <= CROSS_RANK, "{which} (relative {q:e})");
    let p = summary_of(&dirs[0])["qoi"]["mean_pressure_Pa"].as_f64().unwrap();
    assert!(p > 1e3, "the load must compress the droplet: mean pressure {p} Pa");
}

#[test]
fn every_ci_scene_is_covered() {
    // A new CI scene must get a cross-rank test above.
    let covered = [
        "conduction-erf-ci",
        "cube-rays-ci",
        "cube-uniform-ci",
        "peer-halfspace-ci",
        "plate-track-ci",
        "sphere-beer-lambert-ci",
        "sphere-rays-ci",
        "two-particles-ci",
        "stack-test", // not a thermal scene: its own MPI tests are in tests/mpi.rs
        // Thermo-elastic: thermo_elastic_same_on_1_2_3_ranks (cube-expansion-ci is
        // cube-constrained-ci with rollers).
        "cube-constrained-ci",
        "cube-expansion-ci",
        "two-particles-tm-ci",
        // Full mechanics: full_mechanics_same_on_1_2_ranks, plate_track_tm_same_qois_on_1_2_ranks.
        "bar-heat-cool-ci",
        "plate-track-tm-ci",
        // Scan strategies: plate_hatch_and_two_beams_same_on_1_2_3_ranks.
        "plate-hatch-ci",
        "plate-two-beams-ci",
        // Surface diagnostics: sphere_curvature_surface_same_on_1_2_ranks.
        "sphere-curvature-ci",
        // Surface tension in the mechanics: droplet_same_qois_on_1_2_ranks.
        "droplet-ci",
    ];
    for e in std::fs::read_dir(root().join("jobs/scenes")).unwrap() {
        let name = e.unwrap().path().file_stem().unwrap().to_string_lossy().into_owned();
        if name.ends_with("-ci") || name == "stack-test" {
            assert!(covered.contains(&name.as_str()), "jobs/scenes/{name}.toml has no cross-rank test");
        }
    }
}

#[test]
fn ranks_that_own_nothing_neither_hang_nor_crash() {
    // One Kuhn cube cell: six points, eight nodes. On 8 ranks some rank owns nothing at all and
    // others own a point but no node (their point's nodes are all ghosts).
    let scene = "tests/scenes/tiny-box.toml";
    let r1 = run_on(1, scene, "tiny", &[]);
    for n in [3, 8] {
        let rn = run_on(n, scene, "tiny", &[]);
        assert_same_answer(&r1, &rn, &format!("tiny box 1 vs {n} ranks"));
        if n == 8 {
            let s = summary_of(&rn);
            let ranks = s["counts"]["decomposition"]["ranks"].as_array().unwrap().clone();
            let none = |r: &serde_json::Value, k: &str| r[k].as_u64() == Some(0);
            assert!(
                ranks.iter().any(|r| none(r, "owned_points") && none(r, "owned_nodes")),
                "expected a rank owning nothing: {ranks:?}"
            );
        }
    }
    let i1 = run_on(1, scene, "tiny-implicit", &["--set", "time.scheme=\"implicit\""]);
    let i8 = run_on(8, scene, "tiny-implicit", &["--set", "time.scheme=\"implicit\""]);
    assert_same_answer(&i1, &i8, "tiny box implicit 1 vs 8 ranks");
}

/// Restart from a middle checkpoint written on `from` ranks, continued on `to` ranks, against
/// the straight run on `from` ranks.
fn restart_across(scene: &str, tag: &str, from: usize, to: usize, every: &str) {
    let straight = run_on(from, scene, &format!("{tag}-straight-{from}"), &["--set", every]);
    let mid = {
        let mut v: Vec<PathBuf> = std::fs::read_dir(straight.join("checkpoints"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with("chk_"))
            .collect();
        v.sort();
        assert!(v.len() >= 2, "need a middle checkpoint: {v:?}");
        v[v.len() / 2 - 1].clone()
    };
    let out = scratch(&format!("parallel-{tag}-restart-{from}-to-{to}"));
    let mut c = meltpoint_on(to);
    c.current_dir(root()).arg("run").arg("--restart").arg(&mid).arg("--out").arg(&out);
    let o = run_limited(c, LIMIT);
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "restart {from} → {to} ranks:\n{so}\n{se}");
    assert_same_answer(&straight, &out, &format!("{tag}: restart {from} → {to} ranks vs straight"));
}

#[test]
fn restart_moves_between_one_and_two_ranks() {
    let every = "output.checkpoint_every_steps=250";
    restart_across("jobs/scenes/cube-uniform-ci.toml", "uniform", 1, 2, every);
    restart_across("jobs/scenes/cube-uniform-ci.toml", "uniform", 2, 1, every);
}

#[test]
fn ray_restart_moves_between_one_and_two_ranks() {
    let every = "output.checkpoint_every_steps=1000";
    restart_across("jobs/scenes/cube-rays-ci.toml", "rays", 2, 1, every);
    restart_across("jobs/scenes/cube-rays-ci.toml", "rays", 1, 2, every);
}

#[test]
fn implicit_restart_moves_between_two_and_three_ranks() {
    let every = "output.checkpoint_every_steps=20";
    restart_across("jobs/scenes/two-particles-ci.toml", "implicit", 2, 3, every);
}

/// The traffic counters of `counts.decomposition.ranks` (issue #18, item 6) against what the
/// layout implies: on 2 ranks each rank has one neighbour, and an explicit step of
/// cube-uniform-ci forwards θ once, so one more step adds exactly one message per rank and
/// 8 bytes for every ghost node of the *other* rank (what this rank owns and sends); the
/// scalar all-reduces per step are the same on both ranks. From the difference of a 40- and
/// a 20-step run (set-up and summary cancel).
#[test]
fn traffic_counts_match_the_halo_layout() {
    let s = "jobs/scenes/cube-uniform-ci.toml";
    let short = run_on(2, s, "traffic-20", &["--set", "time.end_s=2e-7"]);
    let long = run_on(2, s, "traffic-40", &["--set", "time.end_s=4e-7"]);
    let (a, b) = (summary_of(&short), summary_of(&long));
    let steps = b["steps"].as_u64().unwrap() - a["steps"].as_u64().unwrap();
    assert_eq!(steps, 20, "{} {}", a["steps"], b["steps"]);
    let ranks = |s: &serde_json::Value| s["counts"]["decomposition"]["ranks"].as_array().unwrap().clone();
    let (ra, rb) = (ranks(&a), ranks(&b));
    let per_step =
        |k: &str, r: usize| (rb[r][k].as_u64().unwrap() - ra[r][k].as_u64().unwrap()) as f64 / steps as f64;
    let mut reductions = Vec::new();
    for r in 0..2 {
        let other = ra[1 - r]["ghost_nodes"].as_u64().unwrap() as f64;
        println!(
            "rank {r}: {} messages, {} bytes, {} all-reduces per step (other rank's ghost nodes {other})",
            per_step("halo_messages", r),
            per_step("halo_bytes", r),
            per_step("reductions", r)
        );
        assert_eq!(per_step("halo_messages", r), 1.0, "rank {r}");
        assert_eq!(per_step("halo_bytes", r), 8.0 * other, "rank {r}");
        reductions.push(per_step("reductions", r));
    }
    // The all-reduces of a step (issue #18 item 6), derived: cube-uniform-ci writes its QoIs
    // every 50 steps, so steps 20..39 of the long run are not observed, and the two runs
    // differ by those 20 steps and by the observation of their last step (40 against 20).
    // A step that is not observed packs its scalars into 2 all-reduces (sums; maxima and
    // minima), plus 1 when the nodal max rose or the min fell (the holder of the new extreme);
    // an observed step has that third one always (stored energy, the trailing point's G) and,
    // when a pool is molten, two more (∇θ·d and the trailing point; the trailing-gradient
    // sums). Which steps set an extreme and hold a pool comes from a run that writes every
    // step.
    let every =
        run_on(2, s, "traffic-every", &["--set", "time.end_s=4e-7", "--set", "output.qoi_every_steps=1"]);
    let csv = std::fs::read_to_string(every.join("qoi.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (imax, imin, ipool) = (col("max_temperature_K"), col("min_temperature_K"), col("pool_length_m"));
    let rows: Vec<Vec<f64>> =
        lines.map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap_or(f64::NAN)).collect()).collect();
    assert_eq!(rows.len(), 40);
    // rows[k - 1] is step k.
    let moved = |k: usize| {
        let (a, b) = (&rows[k - 2], &rows[k - 1]);
        (b[imax] > a[imax] || b[imin] < a[imin]) as u64
    };
    let pool = |k: usize| rows[k - 1][ipool].is_finite() as i64;
    let expected = (20..40).map(|k| 2 + moved(k) as i64).sum::<i64>() + 2 * (pool(40) - pool(20));
    let extremes: u64 = (20..40).map(moved).sum();
    println!(
        "expected {expected} all-reduces over steps 20..39 ({extremes} of them set a new extreme; pool at step 20: {}, at 40: {}), measured {:?} (was 22 per step before packing)",
        pool(20),
        pool(40),
        reductions.iter().map(|r| r * steps as f64).collect::<Vec<_>>()
    );
    for r in &reductions {
        assert_eq!(r * steps as f64, expected as f64, "{reductions:?}");
    }
}
