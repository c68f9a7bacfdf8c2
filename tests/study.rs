//! `meltpoint study`: the CI time-step study end to end (CSV rows, statuses, PNGs, the observed
//! Euler order), failed cases recorded without failing the study, bad study files rejected
//! with exit 2, and Richardson on a synthetic set of summaries through the library API.

mod common;
use common::*;
use std::path::Path;
use std::time::Duration;

fn study_cmd(study: &Path, out: &Path) -> std::process::Command {
    let mut c = std::process::Command::new(bin());
    c.arg("study").arg(study).arg("--out").arg(out).current_dir(root());
    c.env("OMPI_ALLOW_RUN_AS_ROOT", "1").env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1");
    c
}

/// Runs `jobs/studies/NAME.toml` into `out` and requires exit 0; returns its stdout.
fn run_study(name: &str, out: &Path, limit: Duration) -> String {
    let o = run_limited(study_cmd(&root().join(format!("jobs/studies/{name}.toml")), out), limit);
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "study {name}:\n{so}\n{se}");
    so
}

fn csv_rows(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(str::to_owned).collect();
    // The fields tested here hold no commas; the message column (last) may, so split only up
    // to the header's width.
    let rows = lines.map(|l| l.splitn(header.len(), ',').map(str::to_owned).collect()).collect();
    (header, rows)
}

fn col(header: &[String], name: &str) -> usize {
    header.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name} in {header:?}"))
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{} is not a PNG", path.display());
    assert!(bytes.len() > 10_000, "{} is only {} bytes", path.display(), bytes.len());
}

#[test]
fn cube_dt_ci_study_recovers_euler_order() {
    let out = scratch("study-cube-dt");
    let so = run_study("cube-dt-ci", &out, Duration::from_secs(120));
    assert!(so.contains("case 4/4: time.dt_s=2.5e-8 ... ok"), "{so}");

    let (h, rows) = csv_rows(&out.join("study.csv"));
    assert_eq!(rows.len(), 4, "one row per case");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[col(&h, "case")], (i + 1).to_string());
        assert_eq!(r[col(&h, "status")], "ok", "{r:?}");
        let t: f64 = r[col(&h, "max_temperature_K")].parse().unwrap();
        assert!(t > 400.0 && t < 420.0, "{t}");
        assert!(r[col(&h, "wall_s")].parse::<f64>().unwrap() > 0.0);
        assert!(r[col(&h, "peak_rss_bytes")].parse::<u64>().unwrap() > 0);
    }
    let steps: Vec<u64> = rows.iter().map(|r| r[col(&h, "steps")].parse().unwrap()).collect();
    assert_eq!(steps, vec![500, 1000, 2000, 4000]);

    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap();
    let row = json["richardson"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["qoi"] == "max_temperature_K")
        .expect("a Richardson row for max_temperature_K");
    let p = row["finest"]["order"].as_f64().unwrap();
    assert!((p - 1.0).abs() < 0.3, "forward Euler should show order 1, got {p}");
    assert_eq!(row["finest"]["convergence"], "monotone");
    assert_eq!(json["cases"][0]["qoi"]["max_temperature_K"]["reference_kind"], "richardson");

    for f in [
        "max_temperature_K-vs-time-dt_s.png",
        "max_temperature_K-error-vs-time-dt_s.png",
        "max_temperature_K-error-vs-wall.png",
        "energy-boundary_loss_J-error-vs-wall.png",
    ] {
        assert_png(&out.join("plots").join(f));
    }
    for i in 1..=4 {
        assert!(out.join(format!("cases/0{i}/summary.json")).is_file());
    }
}

#[test]
fn failed_cases_are_recorded_not_fatal() {
    let dir = scratch("study-failures");
    let base = root().join("jobs/scenes/cube-uniform-ci.toml");
    // Case 1 runs; case 2 validates but the run refuses an unstable step (exit 2); case 3 has
    // a negative time step, which the scene rejects (recorded as invalid, never run).
    let study = format!(
        "base = {:?}\nqoi = [\"max_temperature_K\"]\nset = [\"time.end_s=2e-6\", \"time.over_limit=refuse\"]\n\
         [[knob]]\nkey = \"time.dt_s\"\nvalues = [1e-8, 1e-6, -1e-8]\n",
        base.display().to_string()
    );
    let p = dir.join("study.toml");
    std::fs::write(&p, study).unwrap();
    let out = dir.join("out");
    let o = run_limited(study_cmd(&p, &out), Duration::from_secs(120));
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{so}\n{se}");
    let (h, rows) = csv_rows(&out.join("study.csv"));
    assert_eq!(rows.len(), 3);
    let status: Vec<&str> = rows.iter().map(|r| r[col(&h, "status")].as_str()).collect();
    assert_eq!(status, vec!["ok", "failed", "invalid"]);
    assert!(rows[1][col(&h, "message")].contains("stability"), "{:?}", rows[1]);
    assert!(rows[2][col(&h, "message")].contains("time.dt_s"), "{:?}", rows[2]);
    assert!(rows[1][col(&h, "max_temperature_K")].is_empty());
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap();
    let tail = json["cases"][1]["stderr_tail"].as_str().unwrap();
    assert!(tail.contains("error: "), "{tail}");
    // The scene refuses an unstable explicit step as bad input.
    assert_eq!(json["cases"][1]["exit_code"], 2);
    assert!(rows[1][col(&h, "message")].contains("bad input (exit 2)"), "{:?}", rows[1]);
}

#[test]
fn bad_study_files_exit_2_with_the_key() {
    let dir = scratch("study-bad");
    let base = root().join("jobs/scenes/cube-uniform-ci.toml").display().to_string();
    let cases = [
        (format!("base = {base:?}\nqoi = [\"max_temperature_K\"]\n[[knob]]\nkey = \"time.dt_s\"\nvalus = [1e-8]\n"), "error: knob.0.valus: unknown key"),
        (format!("base = {base:?}\nqoi = [\"max_temperature_K\"]\nranks = 0\n[[knob]]\nkey = \"time.dt_s\"\nvalues = [1e-8]\n"), "error: ranks: "),
        (format!("base = {base:?}\nqoi = [\"max_temperature_K\"]\n[[knob]]\nkey = \"time.dt_s\"\nvalues = [-1e-8, -2e-8]\n"), "error: <scene>: no case loads: time.dt_s"),
        (
            format!("base = {base:?}\nqoi = [\"max_temprature_K\"]\nset = [\"time.end_s=1e-7\"]\n[[knob]]\nkey = \"time.dt_s\"\nvalues = [1e-8]\n"),
            "error: qoi.0: `max_temprature_K` is neither",
        ),
    ];
    for (i, (text_, want)) in cases.iter().enumerate() {
        let p = dir.join(format!("s{i}.toml"));
        std::fs::write(&p, text_).unwrap();
        let o = run_limited(study_cmd(&p, &dir.join(format!("out{i}"))), Duration::from_secs(60));
        let (so, se) = text(&o);
        assert_eq!(o.status.code(), Some(2), "{want}\n{so}\n{se}");
        let lines: Vec<&str> = se.lines().filter(|l| l.starts_with("error: ")).collect();
        assert_eq!(lines.len(), 1, "{se}");
        assert!(lines[0].starts_with(want), "expected `{want}`, got {se}");
        assert!(!se.contains("panicked"), "{se}");
    }
}

#[test]
fn two_rank_cases_run_under_mpirun() {
    let dir = scratch("study-mpi");
    let base = root().join("jobs/scenes/cube-uniform-ci.toml").display().to_string();
    let study = format!(
        "base = {base:?}\nranks = 2\nqoi = [\"max_temperature_K\", \"ranks\"]\nset = [\"time.end_s=2e-7\"]\n\
         [[knob]]\nkey = \"time.dt_s\"\nvalues = [2e-8]\n"
    );
    let p = dir.join("study.toml");
    std::fs::write(&p, study).unwrap();
    let out = dir.join("out");
    let o = run_limited(study_cmd(&p, &out), Duration::from_secs(120));
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{so}\n{se}");
    let (h, rows) = csv_rows(&out.join("study.csv"));
    assert_eq!(rows[0][col(&h, "status")], "ok", "{so}");
    assert_eq!(rows[0][col(&h, "ranks")], "2.0");
}

/// Richardson through the library on summaries made up to follow q = q* + b·dt^p exactly.
#[test]
fn richardson_on_synthetic_summaries() {
    use meltpoint::study::{analysis, runner, spec};
    let dir = scratch("study-synthetic");
    let base = root().join("jobs/scenes/cube-uniform-ci.toml").display().to_string();
    let text_ = format!(
        "base = {base:?}\nqoi = [\"max_temperature_K\", \"melt_depth_m\"]\n\
         [[knob]]\nkey = \"time.dt_s\"\nvalues = [8e-8, 4e-8, 2e-8, 1e-8]\nrefinement = true\nsize = \"dt\"\nexpected_order = 1\n"
    );
    let study = spec::parse(&text_, &dir.join("s.toml")).unwrap();
    let cases = spec::cases(&study);
    let results: Vec<runner::CaseResult> = cases
        .iter()
        .map(|c| {
            let dt = spec::as_f64(&c.values[0]).unwrap();
            let summary = serde_json::json!({
                "wall_s": 1e-8 / dt,
                "qoi": {"max_temperature_K": 1700.0 - 2.0e9 * dt, "melt_depth_m": 3e-5 + 4e10 * dt * dt},
            });
            runner::CaseResult {
                status: runner::Status::Ok,
                message: String::new(),
                exit_code: Some(0),
                elapsed_s: 0.0,
                summary: Some(summary),
                stderr_tail: String::new(),
                dir: dir.clone(),
            }
        })
        .collect();
    let an = analysis::analyse(&study, &cases, &results);
    let t = an.richardson.iter().find(|r| r.qoi == "max_temperature_K").unwrap();
    assert!((t.order().unwrap() - 1.0).abs() < 1e-6);
    assert!((t.extrapolated().unwrap() - 1700.0).abs() < 1e-6);
    assert_eq!(t.sequence.triples.len(), 2);
    let d = an.richardson.iter().find(|r| r.qoi == "melt_depth_m").unwrap();
    assert!((d.order().unwrap() - 2.0).abs() < 1e-6);
    assert!((d.extrapolated().unwrap() - 3e-5).abs() < 1e-15);
    // The coarsest case is off by b·dt = 160 K from the extrapolation.
    assert!((an.error[0][0].unwrap() - 160.0).abs() < 1e-6);
}

#[test]
fn analytic_conduction_study_recovers_the_euler_time_order() {
    let out = scratch("study-erf-dt");
    run_study("conduction-erf-dt-ci", &out, Duration::from_secs(120));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap();
    let row = &json["richardson"][0];
    assert_eq!(row["qoi"], "energy.stored_J");
    let p = row["finest"]["order"].as_f64().unwrap();
    println!("conduction-erf dt study: observed order {p:.4}");
    assert!((p - 1.0).abs() < 0.3, "Richardson order {p} not within 0.3 of 1");
}

/// Reads study.json of a finished study.
fn study_json(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap()
}

/// A QoI of one CSV row as a finite number.
fn num(header: &[String], row: &[String], name: &str) -> f64 {
    let v: f64 = row[col(header, name)]
        .parse()
        .unwrap_or_else(|e| panic!("{name} = {:?}: {e}", row[col(header, name)]));
    assert!(v.is_finite(), "{name} = {v}");
    v
}

/// Fig. D.1 at CI size: coarse (14 µm) against fine (10 µm) at 15 W and 22 W. Every case must
/// melt and consolidate; study.json must report the coarse cases' difference from the fine
/// ones (the reference of a two-value refinement knob is its finest case).
#[test]
fn fig_d1_ci_study_compares_coarse_and_fine_discretizations() {
    let out = scratch("study-fig-d1");
    run_study("fig-d1-ci", &out, Duration::from_secs(600));
    let (h, rows) = csv_rows(&out.join("study.csv"));
    assert_eq!(rows.len(), 4, "2 discretizations x 2 powers");
    let edges: Vec<&str> = rows.iter().map(|r| r[col(&h, "geometry.edge_length_m")].as_str()).collect();
    assert_eq!(edges, ["1.4e-5", "1.4e-5", "1e-5", "1e-5"], "the first knob varies slowest");
    let powers: Vec<f64> = rows.iter().map(|r| num(&h, r, "laser.power_W")).collect();
    assert_eq!(powers, [15.0, 22.0, 15.0, 22.0]);
    for r in &rows {
        assert_eq!(r[col(&h, "status")], "ok", "{r:?}");
        assert_eq!(num(&h, r, "steps"), 175.0);
        let tc = num(&h, r, "consolidation_time_s");
        assert!(tc > 6e-4 && tc < 3.5e-3, "consolidation after the laser is off, before the end: {tc}");
        let tmax = num(&h, r, "max_temperature_K");
        assert!(tmax > 1700.0 && tmax < 5000.0, "{tmax}");
        let gap = num(&h, r, "gap_indicator");
        assert!(gap > 0.0 && gap < 1.0, "{gap}");
    }
    let (coarse, fine) = (
        (num(&h, &rows[0], "nodes"), num(&h, &rows[0], "points")),
        (num(&h, &rows[2], "nodes"), num(&h, &rows[2], "points")),
    );
    // The power does not change the discretization.
    assert_eq!(coarse, (num(&h, &rows[1], "nodes"), num(&h, &rows[1], "points")));
    assert_eq!(fine, (num(&h, &rows[3], "nodes"), num(&h, &rows[3], "points")));
    assert!(fine.0 > 1.5 * coarse.0 && fine.1 > 1.5 * coarse.1, "coarse {coarse:?}, fine {fine:?}");
    // More power: hotter and later consolidation, on both discretizations.
    for (lo, hi) in [(0, 1), (2, 3)] {
        assert!(num(&h, &rows[hi], "max_temperature_K") > num(&h, &rows[lo], "max_temperature_K"));
        assert!(num(&h, &rows[hi], "consolidation_time_s") > num(&h, &rows[lo], "consolidation_time_s"));
    }
    // Nothing moves in a thermal-only run: the gap indicator is the mesh's, the same at every
    // power, and closer to the exact 1 − π/6 of two spheres on the finer mesh.
    let gap = |i: usize| num(&h, &rows[i], "gap_indicator");
    assert_eq!(gap(0), gap(1));
    assert_eq!(gap(2), gap(3));
    let exact = 1.0 - std::f64::consts::PI / 6.0;
    assert!(
        (gap(2) - exact).abs() < (gap(0) - exact).abs(),
        "gap coarse {} fine {} exact {exact}",
        gap(0),
        gap(2)
    );

    // The coarse-vs-fine difference, as study.json reports it.
    let json = study_json(&out);
    println!("fig. D.1 (CI): coarse {coarse:?} vs fine {fine:?} nodes/points");
    for q in ["consolidation_time_s", "max_temperature_K", "gap_indicator"] {
        for (c, f) in [(0, 2), (1, 3)] {
            let (vc, vf) = (num(&h, &rows[c], q), num(&h, &rows[f], q));
            let qc = &json["cases"][c]["qoi"][q];
            let qf = &json["cases"][f]["qoi"][q];
            assert_eq!(qc["reference_kind"], "finest_case", "{q}: {qc}");
            assert_eq!(
                qc["reference"].as_f64(),
                Some(vf),
                "{q}: the coarse case's reference is the fine case"
            );
            let err = qc["error"].as_f64().unwrap();
            assert!((err - (vc - vf).abs()).abs() <= 1e-12 * vf.abs(), "{q}: error {err}, |{vc} - {vf}|");
            assert_eq!(qf["error"].as_f64(), Some(0.0));
            println!(
                "  {:>4} W  {q:<22} coarse {vc:<12.6e} fine {vf:<12.6e} diff {:+.2} %",
                powers[c],
                100.0 * (vc - vf) / vf
            );
        }
    }
    for f in [
        "consolidation_time_s-error-vs-geometry-edge_length_m.png",
        "max_temperature_K-vs-geometry-edge_length_m.png",
    ] {
        assert_png(&out.join("plots").join(f));
    }
}

/// Table D.1 at CI size: implicit Euler at two time steps a factor 10 apart (19 W). The
/// consolidation time and the peak temperature change by about 1 % between them (the seed:
/// 1.11 % and 0.05 %); the mesh, and so the gap indicator, does not change at all.
#[test]
fn table_d1_ci_study_compares_two_time_steps() {
    let out = scratch("study-table-d1");
    run_study("table-d1-ci", &out, Duration::from_secs(600));
    let (h, rows) = csv_rows(&out.join("study.csv"));
    assert_eq!(rows.len(), 2);
    for r in &rows {
        assert_eq!(r[col(&h, "status")], "ok", "{r:?}");
    }
    let dts: Vec<&str> = rows.iter().map(|r| r[col(&h, "time.dt_s")].as_str()).collect();
    assert_eq!(dts, ["2e-6", "2e-5"]);
    assert_eq!((num(&h, &rows[0], "steps"), num(&h, &rows[1], "steps")), (800.0, 80.0));
    let json = study_json(&out);
    let dev = |q: &str| {
        let (small, large) = (num(&h, &rows[0], q), num(&h, &rows[1], q));
        let e = json["cases"][1]["qoi"][q]["error"].as_f64().unwrap();
        assert!((e - (large - small).abs()).abs() <= 1e-12 * small.abs().max(1e-300), "{q}: error {e}");
        assert_eq!(json["cases"][1]["qoi"][q]["reference_kind"], "finest_case");
        println!(
            "table D.1 (CI): {q:<22} dt 2e-6: {small:<12.6e} dt 2e-5: {large:<12.6e} deviation {:.3} %",
            100.0 * e / small.abs()
        );
        e / small.abs()
    };
    let tc = dev("consolidation_time_s");
    let tmax = dev("max_temperature_K");
    assert!(tc < 0.05, "consolidation time changes by {:.2} %", 100.0 * tc);
    assert!(tmax < 0.03, "max temperature changes by {:.2} %", 100.0 * tmax);
    assert_eq!(dev("gap_indicator"), 0.0, "the time step does not move the mesh");
    let c = num(&h, &rows[0], "consolidation_time_s");
    assert!(c > 6e-4 && c < 1.6e-3, "{c}");
}

/// Fig. 7.2 at CI size, with a 1 µs pulse on a regular cloud (where conduction cannot hide the
/// deposit depth, √(αt) ≈ 2 µm): with r_abs = r_det (local absorption) the peak keeps rising
/// with the node count, like P_p / v_p ~ 1 / h_p of (7.3); with r_abs = 8 µm > r_det
/// (non-local) the change from one mesh to the next shrinks to about 1 %: the non-local
/// absorption converges. Both absorb the Fresnel fraction at normal incidence, 1 − (1.4/3.4)².
#[test]
fn fig7_2_ci_local_absorption_diverges_non_local_converges() {
    let peaks = |name: &str| {
        let out = scratch(&format!("study-{name}"));
        run_study(name, &out, Duration::from_secs(600));
        let (h, rows) = csv_rows(&out.join("study.csv"));
        assert_eq!(rows.len(), 5, "{name}");
        let fresnel = 1.0 - (1.4f64 / 3.4).powi(2);
        let mut nodes = Vec::new();
        let mut peak = Vec::new();
        for r in &rows {
            assert_eq!(r[col(&h, "status")], "ok", "{name}: {r:?}");
            let a = num(&h, r, "absorbed_fraction");
            assert!((a - fresnel).abs() < 5e-3, "{name}: absorbed {a}, Fresnel {fresnel}");
            nodes.push(num(&h, r, "nodes"));
            peak.push(num(&h, r, "max_temperature_K"));
        }
        (nodes, peak)
    };
    let (n_loc, t_loc) = peaks("fig7-2-pulse-rdet-ci");
    let (n_abs, t_abs) = peaks("fig7-2-pulse-rabs-ci");
    // Regular Kuhn clouds of 4 … 10 cells per edge: (n + 1)³ nodes, the same in both studies.
    assert_eq!(n_loc, [125.0, 216.0, 343.0, 729.0, 1331.0]);
    assert_eq!(n_loc, n_abs);
    let steps = |t: &[f64]| t.windows(2).map(|w| (w[1] - w[0]) / w[0]).collect::<Vec<_>>();
    let (d_loc, d_abs) = (steps(&t_loc), steps(&t_abs));
    println!("fig. 7.2 (CI, 1 us pulse, regular cloud): nodes {n_loc:?}");
    println!(
        "  r_abs = r_det: peaks {t_loc:.1?}, steps {:.1?} %",
        d_loc.iter().map(|d| 100.0 * d).collect::<Vec<_>>()
    );
    println!(
        "  r_abs = 8 um:  peaks {t_abs:.1?}, steps {:.1?} %",
        d_abs.iter().map(|d| 100.0 * d).collect::<Vec<_>>()
    );
    // Both rise with refinement (the coarse clouds smear the deposit over deep nodes) …
    assert!(d_loc.iter().chain(&d_abs).all(|&d| d > 0.0), "{d_loc:?} {d_abs:?}");
    // … local absorption by more than 40 % over the range and still by more than 8 % in the
    // last refinement, …
    assert!(t_loc[4] / t_loc[0] > 1.4, "{t_loc:?}");
    assert!(d_loc[3] > 0.08, "{d_loc:?}");
    // … non-local absorption by a last step under 2 %, a fifth of its first one.
    assert!(d_abs[3] < 0.02 && d_abs[3] < 0.2 * d_abs[0], "{d_abs:?}");
    // The deeper deposit of r_abs = 8 µm gives the lower peak wherever r_abs > r_det clearly.
    for i in 1..5 {
        assert!(t_abs[i] < t_loc[i], "mesh {i}: {} vs {}", t_abs[i], t_loc[i]);
    }
}

/// The speed–accuracy map of the peer problem at CI size (jobs/studies/peer-map-ci.toml,
/// written by jobs/peer/map.py from the exact solution): every probe's error is against its
/// exact value, the pooled figure is sqrt(mean error²) / the exact peak rise, the surface flux
/// beats the layer form and refining the edge helps at every setting, and the cheapest case
/// per target is the least wall time among the cases that meet it.
#[test]
fn peer_map_ci_study_finds_the_cheapest_settings() {
    let out = scratch("study-peer-map");
    let so = run_study("peer-map-ci", &out, Duration::from_secs(600));
    assert!(so.contains("Cheapest case per accuracy target"), "{so}");
    let j = study_json(&out);
    let scale = j["accuracy"]["scale"].as_f64().unwrap();
    let exact = j["exact"].as_object().unwrap().clone();
    assert_eq!(exact.len(), 9, "nine probes with exact values");
    let (h, rows) = csv_rows(&out.join("study.csv"));
    let mut by_setting = std::collections::BTreeMap::new();
    for r in &rows {
        assert_eq!(r[col(&h, "status")], "ok", "{r:?}");
        // The pooled figure from the probe errors, and each error from the exact value.
        let mut sq = 0.0;
        for (q, e) in &exact {
            let v = num(&h, r, q);
            let err = num(&h, r, &format!("{q}.error"));
            assert!((err - (v - e.as_f64().unwrap()).abs()).abs() <= 1e-9 * v, "{q}");
            sq += err * err;
        }
        let pooled = num(&h, r, "accuracy.error");
        assert!((pooled - (sq / 9.0).sqrt() / scale).abs() <= 1e-12, "pooled {pooled}");
        let key = (r[col(&h, "time.dt_s")].clone(), r[col(&h, "laser.source")].clone());
        let edge = num(&h, r, "geometry.edge_length_m");
        by_setting.entry(key).or_insert_with(Vec::new).push((edge, pooled, num(&h, r, "wall_s")));
    }
    for ((dt, source), v) in &by_setting {
        let (coarse, fine) = (v.iter().find(|x| x.0 > 9e-6).unwrap(), v.iter().find(|x| x.0 < 9e-6).unwrap());
        assert!(fine.1 < coarse.1, "dt {dt} {source}: {} at the finer edge against {}", fine.1, coarse.1);
    }
    for (dt, _) in by_setting.keys() {
        let e = |s: &str| by_setting[&(dt.clone(), s.to_owned())].iter().map(|x| x.1).fold(0.0, f64::max);
        assert!(e("surface-flux") < e("gaussian"), "dt {dt}: the surface flux should beat the layer");
    }
    // The cheapest case per target, recomputed from the rows.
    for c in j["cheapest"].as_array().unwrap() {
        let target = c["target"].as_f64().unwrap();
        let best = rows
            .iter()
            .filter(|r| num(&h, r, "accuracy.error") <= target)
            .min_by(|a, b| num(&h, a, "wall_s").total_cmp(&num(&h, b, "wall_s")));
        match best {
            Some(r) => {
                assert_eq!(c["case"].as_u64().unwrap().to_string(), r[col(&h, "case")], "target {target}")
            }
            None => assert!(c["case"].is_null(), "target {target}"),
        }
    }
    assert!(!j["cheapest"][0]["case"].is_null(), "5 % is reached at CI size: {}", j["cheapest"]);
    assert_png(&out.join("plots/accuracy-vs-wall.png"));
}
