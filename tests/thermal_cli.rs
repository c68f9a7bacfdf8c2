//! Thermal scenes through the real binary: energy audits, stability refusal and substepping,
//! the §7.4 sphere against table 7.1. Figures print with `--nocapture`.

mod common;
use common::*;
use std::time::Duration;

fn run_scene(name: &str, scene: &str, args: &[&str]) -> (i32, serde_json::Value, String, String) {
    let out = scratch(name);
    let mut c = std::process::Command::new(bin());
    c.arg("run").arg(root().join(scene)).arg("--out").arg(&out).args(args);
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

#[test]
fn cube_uniform_explicit_enthalpy_form_conserves_energy_through_vaporization() {
    let (code, s, _, se) = run_scene("cu-explicit", "jobs/scenes/cube-uniform-ci.toml", &[]);
    assert_eq!(code, 0, "{se}");
    let e = f(&s["energy"]["relative_error"]);
    println!("cube-uniform explicit enthalpy: relative energy error {e:.3e}");
    assert!(e <= 1e-10, "{e}");
    assert!(f(&s["qoi"]["max_temperature_K"]) > 3230.0, "did not pass T_dew: {}", s["qoi"]);
    assert!((f(&s["energy"]["input_J"]) - 4.5e-3).abs() < 1e-15);
}

#[test]
fn cube_uniform_implicit_enthalpy_form_conserves_energy_with_a_direct_solve() {
    let (code, s, _, se) = run_scene(
        "cu-implicit",
        "jobs/scenes/cube-uniform-ci.toml",
        &[
            "--set",
            "time.scheme=implicit",
            "--set",
            "time.dt_s=1e-7",
            "-thermal_ksp_type",
            "preonly",
            "-thermal_pc_type",
            "lu",
        ],
    );
    assert_eq!(code, 0, "{se}");
    let e = f(&s["energy"]["relative_error"]);
    println!(
        "cube-uniform implicit enthalpy (LU): relative energy error {e:.3e}, Newton {}",
        s["counts"]["newton_iterations"]
    );
    assert!(e <= 1e-10, "{e}");
    assert!(f(&s["qoi"]["max_temperature_K"]) > 3230.0);
}

#[test]
fn seed_capacity_form_loses_latent_heat_and_the_enthalpy_form_does_not() {
    println!("cube-uniform, seed's apparent-capacity form (6.4): energy error vs dt");
    println!("{:>10} {:>14} {:>14}", "dt [s]", "seed form", "enthalpy form");
    let mut worst_seed: f64 = 0.0;
    for dt in ["1e-8", "2e-8", "5e-8"] {
        let set = format!("time.dt_s={dt}");
        let (c1, s1, _, e1) = run_scene(
            &format!("seed-{dt}"),
            "jobs/scenes/cube-uniform-ci.toml",
            &["--set", "physics.capacity=seed", "--set", &set],
        );
        let (c2, s2, _, e2) =
            run_scene(&format!("enth-{dt}"), "jobs/scenes/cube-uniform-ci.toml", &["--set", &set]);
        assert_eq!((c1, c2), (0, 0), "{e1}{e2}");
        let (a, b) = (f(&s1["energy"]["relative_error"]), f(&s2["energy"]["relative_error"]));
        println!("{dt:>10} {a:>14.4e} {b:>14.4e}");
        worst_seed = worst_seed.max(a);
        assert!(b <= 1e-10, "{b}");
    }
    assert!(worst_seed > 1e-3, "the seed's form should show its latent-heat error: {worst_seed}");
}

#[test]
fn explicit_dt_above_the_bound_is_refused_or_substepped_never_silent() {
    let big = ["--set", "time.dt_s=1e-6", "--set", "time.end_s=1e-5"];
    let (code, _, _, se) = run_scene(
        "refuse",
        "jobs/scenes/cube-uniform-ci.toml",
        &[&big[..], &["--set", "time.over_limit=refuse"]].concat(),
    );
    assert_eq!(code, 2, "{se}");
    assert!(se.contains("error: time.dt_s: 1e-6 s exceeds the explicit stability bound"), "{se}");
    let (code, s, so, se) = run_scene("substep", "jobs/scenes/cube-uniform-ci.toml", &big);
    assert_eq!(code, 0, "{se}");
    assert!(so.contains("stable substeps per step"), "{so}");
    assert!(s["counts"]["explicit_substeps"].as_u64().unwrap() > 1);
    assert!(f(&s["qoi"]["max_temperature_K"]).is_finite());
    assert!(f(&s["energy"]["relative_error"]) <= 1e-10);
}

/// `time.stable_step = "power"` on the Galerkin erf bar (a hot face, conduction only): the power
/// step (0.9 of 2/λ after the power iterations) is longer than the Gershgorin step, the same
/// on 1 and 2 ranks, and a Δt between the two runs in one step where Gershgorin takes two
/// substeps; both stay within forward Euler's O(Δt) of a run at a tenth of the step (the heat
/// taken in through the hot face and the probe temperatures: 1.4 % and 3.5 % of the rise for
/// the power step, 0.6 % and 1.5 % for Gershgorin's two substeps of half the size, first
/// order); an unstable step would not.
#[test]
fn the_power_stable_step_takes_fewer_substeps_and_stays_accurate() {
    let g = ["--set", "physics.conduction=\"galerkin\"", "--set", "time.over_limit=\"substep\""];
    let power = ["--set", "time.stable_step=\"power\""];
    let dt = |d: &'static str| ["--set", d];
    let run = |name: &str, extra: &[&str], ranks: usize| {
        let out = scratch(name);
        let mut c = meltpoint_on(ranks);
        c.arg("run")
            .arg(root().join("jobs/scenes/conduction-erf-ci.toml"))
            .arg("--out")
            .arg(&out)
            .args(g)
            .args(extra);
        let o = run_limited(c, Duration::from_secs(600));
        let (so, se) = text(&o);
        assert!(o.status.success(), "{name}: {so}{se}");
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
        let csv = std::fs::read_to_string(out.join("qoi.csv")).unwrap();
        let (head, last) = (csv.lines().next().unwrap(), csv.lines().last().unwrap());
        let col = |k: &str| {
            let i = head.split(',').position(|h| h == k).unwrap_or_else(|| panic!("{k} in {head}"));
            last.split(',').nth(i).unwrap().parse::<f64>().unwrap()
        };
        let values = [
            col("stored_J"),
            col("probe_d7_5_temperature_K"),
            col("probe_d15_temperature_K"),
            col("probe_d22_5_temperature_K"),
        ];
        (s, so, values)
    };
    let (sg, _, vg) = run("ss-gershgorin", &dt("time.dt_s=2e-6"), 1);
    let (sp, so, vp) = run("ss-power", &[&power[..], &dt("time.dt_s=2e-6")].concat(), 1);
    let (sp2, _, vp2) = run("ss-power-2", &[&power[..], &dt("time.dt_s=2e-6")].concat(), 2);
    let (_, _, vr) = run("ss-reference", &dt("time.dt_s=2e-7"), 1);
    let (bound, step) = (f(&sg["qoi"]["explicit_dt_limit_s"]), f(&sp["qoi"]["explicit_dt_power_s"]));
    println!("Gershgorin step {bound:e} s, power step {step:e} s ({:.2}×)", step / bound);
    assert!(so.contains("power iteration (300 its, 0.9 of 2/λ)"), "{so}");
    assert!(step > 1.2 * bound && 0.95 * bound < 2e-6 && 2e-6 < 0.95 * step, "{bound:e} {step:e}");
    assert_eq!(f(&sp["qoi"]["explicit_dt_limit_s"]), step);
    assert_eq!(f(&sp2["qoi"]["explicit_dt_power_s"]).to_bits(), step.to_bits(), "1 and 2 ranks");
    assert_eq!(sg["counts"]["explicit_substeps"].as_u64(), Some(2));
    assert_eq!(sp["counts"]["explicit_substeps"].as_u64(), Some(1));
    for (name, v) in [("gershgorin (2 substeps)", vg), ("power", vp), ("power, 2 ranks", vp2)] {
        let e_stored = (v[0] - vr[0]).abs() / vr[0];
        let e_probe = (1..4).map(|k| (v[k] - vr[k]).abs() / (vr[k] - 300.0)).fold(0.0, f64::max);
        println!("{name}: stored {:e} J ({e_stored:.2e} off Δt/10), probes {:.1} {:.1} {:.1} K (largest {e_probe:.2e} of the rise)", v[0], v[1], v[2], v[3]);
        assert!(e_stored < 5e-2 && e_probe < 5e-2, "{name}: {e_stored:e} {e_probe:e}");
    }
    // Temperatures bitwise; the stored energy is a sum over ranks (another order).
    assert_eq!(
        vp2[1..].iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        vp[1..].iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
    assert!((vp2[0] - vp[0]).abs() <= 1e-12 * vp[0]);
    // Forward Euler is first order: the power run at twice the substep of the Gershgorin run errs about twice as much.
    let e = |v: &[f64; 4]| (v[1] - vr[1]).abs();
    assert!(e(&vp) > 1.5 * e(&vg) && e(&vp) < 3.0 * e(&vg), "{} {}", e(&vp), e(&vg));
}

#[test]
fn nearly_coincident_nodes_stay_stable_above_the_bound() {
    let (code, s, so, se) = run_scene(
        "near-coincident",
        "tests/scenes/near-coincident.toml",
        &["--set", "time.dt_s=1e-5", "--set", "time.end_s=1e-4"],
    );
    assert_eq!(code, 0, "{se}");
    assert!(so.contains("stable substeps per step"), "{so}");
    assert!(
        f(&s["qoi"]["max_temperature_K"]).is_finite() && f(&s["energy"]["relative_error"]) <= 1e-10,
        "{}",
        s
    );
}

#[test]
fn a_collapsed_stability_bound_is_refused_with_the_cause() {
    // 30% interior jitter of a regular 2.5 µm bar: badly shaped supports, bound ~1e-8 s.
    let (code, _, _, se) = run_scene(
        "collapsed",
        "jobs/scenes/cube-uniform-ci.toml",
        &[
            "--set",
            "geometry.box.0.structured=true",
            "--set",
            "geometry.box.0.jitter=0.3",
            "--set",
            "geometry.edge_length_m=2.5e-6",
            "--set",
            "time.dt_s=1e-3",
            "--set",
            "time.end_s=1e-3",
        ],
    );
    assert_eq!(code, 2, "{se}");
    assert!(se.contains("error: time.dt_s:") && se.contains("substeps"), "{se}");
}

#[test]
fn sphere_beer_lambert_matches_table_7_1() {
    let (c1, plain, _, e1) = run_scene("sbl-plain", "jobs/scenes/sphere-beer-lambert-ci.toml", &[]);
    let (c2, corr, _, e2) = run_scene(
        "sbl-corr",
        "jobs/scenes/sphere-beer-lambert-ci.toml",
        &["--set", "laser.overlap_correction=true"],
    );
    assert_eq!((c1, c2), (0, 0), "{e1}{e2}");
    let (ep, ec) = (f(&plain["qoi"]["absorbed_energy_J"]), f(&corr["qoi"]["absorbed_energy_J"]));
    let (tp, tc) = (f(&plain["qoi"]["max_temperature_K"]), f(&corr["qoi"]["max_temperature_K"]));
    println!(
        "sphere-beer-lambert (CI size): plain {:.4} mJ (table 7.1: 0.152), corrected {:.4} mJ (0.206)",
        ep * 1e3,
        ec * 1e3
    );
    println!("  max temperature: plain {tp:.1} K, corrected {tc:.1} K");
    assert!((ep / 0.152e-3 - 1.0).abs() < 0.03, "{ep}");
    assert!((ec / 0.206e-3 - 1.0).abs() < 0.03, "{ec}");
    assert!(tc > tp, "corrected source must heat more");
    for s in [&plain, &corr] {
        assert!(f(&s["energy"]["relative_error"]) <= 1e-10);
    }
}

#[test]
fn sphere_rays_absorbs_the_fresnel_fraction_and_audits_every_joule() {
    let (code, s, _, se) = run_scene("sphere-rays", "jobs/scenes/sphere-rays-ci.toml", &[]);
    assert_eq!(code, 0, "{se}");
    let frac = f(&s["qoi"]["absorbed_fraction"]);
    let e = &s["energy"];
    println!(
        "sphere-rays (CI size): absorbed fraction {frac:.4} (appendix C.2: 0.813), ray residual {:e} J",
        f(&e["rays_residual_J"])
    );
    assert!((frac - 0.813).abs() < 0.015, "{frac}");
    let sum = f(&e["rays_absorbed_J"])
        + f(&e["rays_escaped_J"])
        + f(&e["rays_terminated_J"])
        + f(&e["rays_in_flight_J"]);
    assert!((sum - f(&e["rays_emitted_J"])).abs() <= 1e-12 * f(&e["rays_emitted_J"]));
    assert!((f(&e["rays_emitted_J"]) - 2.5e-4).abs() < 1e-15, "emitted must be ∫P dt = 0.25 mJ");
    assert!(f(&e["relative_error"]) <= 1e-10);
}

/// Issue #14's diagnostics on the README's scene: the coldest and hottest nodes are named
/// with their body, support count, conduction row ratio and relative mass; the point
/// temperatures are convex combinations of nodal ones (LME: N ≥ 0, Σ N = 1), so they lie
/// within the nodal extremes; the count of nodes below θ0 − 1 K agrees with the minimum;
/// `check` prints the row-ratio distribution per body and at contacts.
#[test]
fn extreme_nodes_and_conduction_rows_are_reported() {
    let (code, s, _, se) = run_scene("tp-extremes", "jobs/scenes/two-particles-ci.toml", &[]);
    assert_eq!(code, 0, "{se}");
    let q = &s["qoi"];
    let (lo, hi) = (f(&q["min_temperature_K"]), f(&q["max_temperature_K"]));
    let (plo, phi) = (f(&q["point_min_temperature_K"]), f(&q["point_max_temperature_K"]));
    assert!(plo >= lo && phi <= hi, "point extremes {plo}..{phi} outside nodal {lo}..{hi}");
    let t0 = f(&s["scene"]["material"]["initial_temperature_K"]);
    let below = f(&q["max_nodes_below_initial"]);
    assert_eq!(below >= 1.0, lo < t0 - 1.0, "{below} nodes below, min {lo}");
    let ex = &s["counts"]["extreme_nodes"];
    for which in ["coldest", "hottest"] {
        let n = &ex[which];
        assert!(n["gid"].as_u64().is_some(), "{which}: {n}");
        assert!(["plate", "p1", "p2"].contains(&n["body"].as_str().unwrap_or("")), "{which}: {n}");
        assert!(f(&n["row_ratio"]) >= 1.0 - 1e-9, "{which}: a zero-sum row has ratio >= 1: {n}");
        assert!(f(&n["mass_relative"]) > 0.0 && n["supports"].as_u64().unwrap_or(0) > 0, "{which}: {n}");
    }
    println!(
        "two-particles-ci: nodal {lo:.1}..{hi:.1} K, points {plo:.4}..{phi:.1} K, {below} nodes below θ0 − 1 K; coldest {}",
        ex["coldest"]
    );
    let csv = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("tp-extremes/qoi.csv"),
    )
    .unwrap();
    let header = csv.lines().next().unwrap();
    for col in
        ["nodes_below_initial", "coldest_row_ratio", "hottest_mass_relative", "point_min_temperature_K"]
    {
        assert!(header.split(',').any(|c| c == col), "qoi.csv lacks {col}: {header}");
    }
    let o = std::process::Command::new(bin())
        .current_dir(root())
        .args(["check", "jobs/scenes/two-particles-ci.toml"])
        .output()
        .unwrap();
    let (so, se) = text(&o);
    assert!(o.status.success(), "{se}");
    let contacts = so.lines().find(|l| l.contains("at contacts")).unwrap_or_else(|| panic!("{so}"));
    assert!(contacts.contains("row ratio"), "{contacts}");
}

/// The melt-pool QoIs on the bare plate scanned along +x at 0.5 m/s: while the spot runs, every
/// qoi.csv row with a pool has its depth within the deepest melt seen, its length and width
/// within the longest and widest seen, G > 0 at the trailing point, 0 < R ≤ v (the front's
/// normal speed cannot exceed the spot's) and G·R = cooling rate; after the track the pool
/// that is left has no R (the spot does not move).
#[test]
fn melt_pool_qois_on_a_scanned_plate() {
    let out = scratch("melt-pool-plate");
    let mut c = std::process::Command::new(bin());
    c.arg("run").arg(root().join("jobs/scenes/plate-track-ci.toml")).arg("--out").arg(&out);
    c.args(["--set", "output.qoi_every_steps=1"]);
    let o = run_limited(c, Duration::from_secs(600));
    let (_, se) = text(&o);
    assert!(o.status.success(), "{se}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let q = |k: &str| f(&s["qoi"][k]);
    let csv = std::fs::read_to_string(out.join("qoi.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
    let (it, il, iw, id, ig, ir, ic) = (
        col("time_s"),
        col("pool_length_m"),
        col("pool_width_m"),
        col("pool_depth_m"),
        col("pool_gradient_K_m"),
        col("pool_solidification_rate_m_s"),
        col("pool_cooling_rate_K_s"),
    );
    let (v, track_end) = (0.5, 140e-6 / 0.5);
    let (mut with_pool, mut rows) = (0, 0);
    let mut last = Vec::new();
    for line in lines {
        let r: Vec<f64> = line.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect();
        rows += 1;
        last = r.clone();
        if r[il].is_nan() {
            continue;
        }
        with_pool += 1;
        // melt_depth_m is the deepest molten point; the pool's depth locates the isotherm
        // below it, by at most one point spacing ((6 v_p)^{1/3} ≤ the 16 µm edge).
        assert!(
            r[id] > 0.0 && r[id] <= q("melt_depth_m") + 16e-6,
            "depth {} at t = {} against the deepest molten point {}",
            r[id],
            r[it],
            q("melt_depth_m")
        );
        assert!(r[il] <= q("max_pool_length_m") && r[iw] <= q("max_pool_width_m"));
        assert!(r[ig] > 0.0, "G {} at t = {}", r[ig], r[it]);
        if r[it] < track_end {
            assert!(r[ir] > 0.0 && r[ir] <= v * (1.0 + 1e-12), "R {} at t = {}", r[ir], r[it]);
            assert!((r[ic] - r[ig] * r[ir]).abs() <= 1e-9 * r[ic].abs(), "G·R at t = {}", r[it]);
        } else if r[it] > track_end + 1e-5 {
            assert!(r[ir].is_nan() && r[ic].is_nan(), "R after the track at t = {}", r[it]);
        }
    }
    println!(
        "plate-track-ci: {with_pool} of {rows} rows with a pool; longest {:.1} µm, widest {:.1} µm, deepest {:.1} µm",
        q("max_pool_length_m") * 1e6,
        q("max_pool_width_m") * 1e6,
        q("melt_depth_m") * 1e6
    );
    assert!(with_pool >= 5, "a pool in only {with_pool} rows");
    assert!(q("max_pool_length_m") > 0.0 && q("max_pool_width_m") > 0.0);
    // The scene ends 120 µs after the track: the pool left then has no solidification rate.
    assert!(s["qoi"].get("pool_solidification_rate_m_s").is_none(), "{}", s["qoi"]);
    assert_eq!(last[il].is_nan(), s["qoi"].get("pool_length_m").is_none());
}

/// `[[diagnostics.probe]]` in a thermal run (issue #13): conduction-erf-ci (a 5 µm Kuhn bar,
/// the top held at 1300 K from t = 0, κ = 5e-6 m²/s) with three probes on the axis, 7.5, 15
/// and 22.5 µm below the held face (between nodes, on a node, between nodes). Against the
/// semi-infinite solution θ = θ0 + (θ_s − θ0) erfc(d / 2√(κt)) at every qoi.csv row after
/// the first diffusion length has reached the probe, and the end values in summary.json
/// equal the last row's. A restart at a checkpoint continues the probe columns.
#[test]
fn probes_follow_the_erf_solution_in_a_thermal_run() {
    let out = scratch("probe-erf");
    let mut c = std::process::Command::new(bin());
    c.arg("run").arg(root().join("jobs/scenes/conduction-erf-ci.toml")).arg("--out").arg(&out);
    let o = run_limited(c, Duration::from_secs(600));
    assert!(o.status.success(), "{}", text(&o).1);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let text = std::fs::read_to_string(out.join("qoi.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap_or_else(|| panic!("no column {n}"));
    let kappa = 20.0 / (8000.0 * 500.0);
    let probes = [("d7_5", 7.5e-6), ("d15", 15e-6), ("d22_5", 22.5e-6)];
    let mut errors: Vec<Vec<f64>> = vec![Vec::new(); 3];
    let mut last = Vec::new();
    println!("  t [s]       probe   depth [um]   θ [K]      exact [K]   error [K]");
    for line in lines {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let t = v[col("time_s")];
        last.clear();
        for (k, (name, depth)) in probes.iter().enumerate() {
            let th = v[col(&format!("probe_{name}_temperature_K"))];
            last.push(th);
            let exact = 300.0 + 1000.0 * (1.0 - erf(depth / (2.0 * (kappa * t).sqrt())));
            // Once the diffusion length 2√(κt) has passed the probe.
            if 2.0 * (kappa * t).sqrt() >= *depth {
                errors[k].push(th - exact);
                println!(
                    "  {t:.3e}  {name:>6}   {:>10.1}   {th:9.3}   {exact:9.3}   {:+8.3}",
                    depth * 1e6,
                    th - exact
                );
            }
        }
        assert!(last.iter().all(|t| t.is_finite()), "a probe is NaN at t = {t}: {last:?}");
        assert!(last[0] >= last[1] && last[1] >= last[2], "probes not ordered by depth at t = {t}: {last:?}");
    }
    // Measured: +44 K at 7.5 µm when the step first reaches it (t = 4 µs; the bar's own
    // discretization error of a step on 5 µm edges), falling every row to +5.1 K at 20 µs;
    // +1.0 K at 15 µm (a node). The error falls monotonically as the profile widens.
    let e0 = &errors[0];
    assert!(e0.windows(2).all(|w| w[1].abs() < w[0].abs()), "7.5 µm probe error does not fall: {e0:?}");
    assert!(e0.last().unwrap().abs() < 10.0 && errors[1].last().unwrap().abs() < 5.0, "{errors:?}");
    for (name, th) in ["d7_5", "d15", "d22_5"].iter().zip(&last) {
        let q = f(&s["qoi"][format!("probe_{name}_temperature_K")]);
        assert_eq!(q.to_bits(), th.to_bits(), "summary probe_{name} {q} against the last row {th}");
    }
}

/// The run header says when an implicit run is nonlinear only because of the limited
/// conduction (peer-halfspace-ci: constant properties, a surface flux) and how to make it
/// linear; with Galerkin conduction it reports the linear path and no hint.
#[test]
fn the_header_hints_at_the_linear_path() {
    let short = ["--set", "time.end_s=4e-6"];
    let (code, _, so, se) = run_scene("hint-limited", "jobs/scenes/peer-halfspace-ci.toml", &short);
    assert_eq!(code, 0, "{se}");
    assert!(so.contains("implicit      : nonlinear in θ"), "{so}");
    assert!(
        so.contains("hint          : constant properties")
            && so.contains("physics.conduction = \"galerkin\""),
        "{so}"
    );
    let g = ["--set", "time.end_s=4e-6", "--set", "physics.conduction=\"galerkin\""];
    let (code, s, so, se) = run_scene("hint-galerkin", "jobs/scenes/peer-halfspace-ci.toml", &g);
    assert_eq!(code, 0, "{se}");
    assert!(so.contains("implicit      : linear in θ") && !so.contains("hint          :"), "{so}");
    // Two steps, one tangent: the linear path was taken.
    assert_eq!(s["counts"]["tangent_assemblies"].as_u64(), Some(1), "{}", s["counts"]);
}

/// QoIs at their cadence (issue #15 item 3): a run that observes every N steps (stored
/// energy, the current pool) writes at each of its qoi.csv rows the row that a run observing
/// every step writes at the same step — the same text, so every value bitwise — and the same
/// summary QoIs and energy totals: the running extremes and integrals (max/min temperature
/// and their nodes, molten volume, melt depth, longest pool, the energy input and losses,
/// consolidation and cooling times) are taken every step either way. Explicit
/// (cube-uniform-ci, through melting), implicit nonlinear (plate-track-ci, a moving pool) and
/// implicit linear (peer-halfspace-ci with Galerkin conduction: residuals from the matrix).
#[test]
fn qoi_rows_at_a_cadence_are_the_every_step_rows() {
    let peer: &[&str] = &[
        "--set",
        "laser.source=\"surface-flux\"",
        "--set",
        "laser.profile=\"gaussian-untruncated\"",
        "--set",
        "physics.conduction=\"galerkin\"",
    ];
    let cases: [(&str, &str, u64, &[&str]); 3] = [
        ("cadence-explicit", "jobs/scenes/cube-uniform-ci.toml", 7, &[]),
        ("cadence-implicit", "jobs/scenes/plate-track-ci.toml", 4, &[]),
        ("cadence-linear", "jobs/scenes/peer-halfspace-ci.toml", 3, peer),
    ];
    for (name, scene, n, extra) in cases {
        let rows_of = |tag: &str, every: u64| {
            let mut args = extra.to_vec();
            let set = format!("output.qoi_every_steps={every}");
            args.extend(["--set", set.as_str()]);
            let (code, s, _, se) = run_scene(&format!("{name}-{tag}"), scene, &args);
            assert_eq!(code, 0, "{name} every {every}: {se}");
            let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}-{tag}"));
            let csv = std::fs::read_to_string(dir.join("qoi.csv")).unwrap();
            let rows: Vec<String> = csv.lines().skip(1).map(str::to_owned).collect();
            (s, rows)
        };
        let (s1, all) = rows_of("1", 1);
        let (sn, some) = rows_of("n", n);
        let steps = s1["steps"].as_u64().unwrap();
        assert_eq!(all.len() as u64, steps, "{name}");
        // Rows at multiples of n, and the last step's.
        let expect = steps / n + (steps % n != 0) as u64;
        assert_eq!(
            some.len() as u64,
            expect,
            "{name}: {} rows at a cadence of {n} over {steps} steps",
            some.len()
        );
        let step_of = |r: &str| r.split(',').next().unwrap().parse::<f64>().unwrap() as usize;
        for r in &some {
            let k = step_of(r);
            assert_eq!(r, &all[k - 1], "{name}: row of step {k} at a cadence of {n} against every step");
        }
        for key in ["qoi", "energy"] {
            assert_eq!(s1[key], sn[key], "{name}: summary {key}");
        }
        println!("{name}: {} rows at a cadence of {n} equal to the every-step rows of {steps} steps; summary qoi and energy equal", some.len());
    }
}
