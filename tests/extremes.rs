//! The extremes suite: the real binary driven to the edges of its validity. Every case asserts
//! finite quantities of interest, the energy audit within its tolerance, and one of: normal
//! completion, a clear logged recovery (a summary counter), or a clear refusal (exit 2, one
//! `error: <key>: ...` line, no panic). One result line per case prints with `--nocapture`.

mod common;
use common::*;
use std::time::{Duration, Instant};

/// Relative energy error allowed for explicit runs and for implicit runs with a direct solve.
const AUDIT: f64 = 1e-10;
/// PETSc options of a direct (LU) linear solve, so that the implicit audit is at round-off.
const LU: [&str; 4] = ["-thermal_ksp_type", "preonly", "-thermal_pc_type", "lu"];
/// T_dew of SS316L [K].
const T_DEW: f64 = 3230.0;

struct Run {
    code: i32,
    s: serde_json::Value,
    so: String,
    se: String,
    secs: f64,
}

impl Run {
    fn qoi(&self, k: &str) -> f64 {
        f(&self.s["qoi"][k])
    }
    fn energy(&self, k: &str) -> f64 {
        f(&self.s["energy"][k])
    }
    fn count(&self, k: &str) -> u64 {
        self.s["counts"][k].as_u64().unwrap_or(u64::MAX)
    }
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// `meltpoint run SCENE --out DIR ARGS...` with a 600 s deadline, a hang guard only: the
/// heaviest case (200 W, implicit with the limited conduction and LU) takes about 90 s on a
/// loaded 2-core machine.
fn run(name: &str, scene: &str, args: &[&str]) -> Run {
    let out = scratch(&format!("extremes-{name}"));
    let mut c = std::process::Command::new(bin());
    c.arg("run").arg(root().join(scene)).arg("--out").arg(&out).args(args);
    let t = Instant::now();
    let o = run_limited(c, Duration::from_secs(600));
    let secs = t.elapsed().as_secs_f64();
    let (so, se) = text(&o);
    let s = std::fs::read_to_string(out.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    Run { code: o.status.code().unwrap_or(-1), s, so, se, secs }
}

/// `--set k=v` for each pair.
fn sets(kv: &[&str]) -> Vec<String> {
    kv.iter().flat_map(|s| ["--set".to_owned(), (*s).to_owned()]).collect()
}

fn args<'a>(v: &'a [String], extra: &[&'a str]) -> Vec<&'a str> {
    v.iter().map(String::as_str).chain(extra.iter().copied()).collect()
}

/// No panic or backtrace in any case.
fn no_panic(r: &Run) {
    for t in [&r.so, &r.se] {
        assert!(!t.contains("panicked") && !t.contains("stack backtrace"), "panic:\n{t}");
    }
}

/// A completed run: exit 0, every QoI a finite number (serde_json writes NaN/Inf as null), the
/// energy audit within `tol`.
fn completed(case: &str, r: &Run, tol: f64) {
    no_panic(r);
    assert_eq!(r.code, 0, "{case}: exit {}\n{}", r.code, r.se);
    let q = r.s["qoi"].as_object().unwrap_or_else(|| panic!("{case}: no qoi in {}", r.s));
    for (k, v) in q {
        assert!(v.as_f64().is_some_and(f64::is_finite), "{case}: qoi.{k} = {v} is not finite");
    }
    for (k, v) in r.s["energy"].as_object().unwrap() {
        assert!(v.as_f64().is_some_and(f64::is_finite), "{case}: energy.{k} = {v} is not finite");
    }
    let e = r.energy("relative_error");
    assert!(e <= tol, "{case}: energy.relative_error {e:e} > {tol:e}");
}

/// A clear refusal: exit 2, exactly one `error: <key>: ...` line (key a dotted scene path),
/// no panic.
fn refused(case: &str, r: &Run) -> String {
    no_panic(r);
    assert_eq!(r.code, 2, "{case}: exit {}\n{}", r.code, r.se);
    let errs: Vec<&str> = r.se.lines().filter(|l| l.starts_with("error: ")).collect();
    assert_eq!(errs.len(), 1, "{case}: want one error line:\n{}", r.se);
    let rest = &errs[0]["error: ".len()..];
    let key = rest.split(": ").next().unwrap_or("");
    assert!(
        !key.is_empty() && !key.contains(' ') && rest.len() > key.len() + 2,
        "{case}: error line does not name its key: {}",
        errs[0]
    );
    errs[0].to_owned()
}

fn line(case: &str, r: &Run, what: &str) {
    println!("[extremes] {case:<34} {:>6.1} s  exit {}  {what}", r.secs, r.code);
}

#[test]
fn e1_laser_power_far_above_vaporization() {
    // Implicit (the scene's scheme) with a direct solve. At 200 W the nodal field undershoots
    // far below 300 K next to the heated surface (see the explicit case below); the
    // run must then end with a clear error (no panic, no hang) rather than a silent wrong answer.
    let v = sets(&["laser.power_W=200"]);
    let r = run("power200", "jobs/scenes/two-particles-ci.toml", &args(&v, &LU));
    no_panic(&r);
    let what = if r.code == 0 {
        completed("1 power 200 W", &r, AUDIT);
        let t = r.qoi("max_temperature_K");
        assert!(t > T_DEW, "max temperature {t} K did not pass T_dew");
        format!("completed, T_max {t:.0} K, audit {:.2e}", r.energy("relative_error"))
    } else {
        assert_eq!(r.code, 1, "{}", r.se);
        let errs: Vec<&str> = r.se.lines().filter(|l| l.starts_with("error: ")).collect();
        assert_eq!(errs.len(), 1, "{}", r.se);
        assert!(errs[0].contains("failed after") && errs[0].contains("halvings"), "{}", errs[0]);
        assert!(r.se.contains("retrying with dt"), "halvings not logged");
        format!("failed clearly: {}", errs[0])
    };
    line("1 power 200 W (two-particles, impl.)", &r, &what);
}

#[test]
fn e1_explicit_power_200w_keeps_the_audit() {
    // At 200 W nodes next to the heated surface undershoot far below 0 K (the OTM conduction
    // operator is not an M-matrix: docs/accuracy.md). With c(θ) extended linearly below 0 K the
    // enthalpy had a minimum at −1459 K, h⁻¹ clamped there and the audit broke (8e-3); the
    // material laws now hold their 0 K values below 0 K, so the audit stays at round-off.
    let v = sets(&["laser.power_W=200", "time.scheme=explicit"]);
    let r = run("power200-explicit", "jobs/scenes/two-particles-ci.toml", &args(&v, &[]));
    line(
        "1 power 200 W (two-particles, expl.)",
        &r,
        &format!("T_max {:.0} K, audit {:.2e}", r.qoi("max_temperature_K"), r.energy("relative_error")),
    );
    completed("1 power 200 W explicit", &r, AUDIT);
    assert!(r.qoi("max_temperature_K") > T_DEW);
}

#[test]
fn e2_zero_power() {
    let v = sets(&["laser.power_W=0"]);
    let r = run("power0", "jobs/scenes/two-particles-ci.toml", &args(&v, &LU));
    // Nothing flows in or out: energy.relative_error measures the miss against the stored
    // enthalpy (~1e-4 J) then, instead of round-off over round-off (it reported ~1 before);
    // the audit is also checked in absolute terms.
    completed("2 zero power", &r, 1e-12);
    let t = r.qoi("max_temperature_K");
    assert!((t - 300.0).abs() < 1e-9, "T_max {t} K");
    assert_eq!(r.energy("input_J"), 0.0);
    let miss = r.energy("stored_J") - r.energy("input_J") + r.energy("boundary_loss_J");
    assert!(miss.abs() < 1e-16, "energy miss {miss:e} J");
    line(
        "2 zero power (two-particles)",
        &r,
        &format!(
            "T_max - 300 K = {:.1e} K, input 0 J, miss {miss:.1e} J (relative_error {:.1e})",
            t - 300.0,
            r.energy("relative_error")
        ),
    );
}

#[test]
fn e3_explicit_dt_at_and_above_the_bound() {
    let scene = "jobs/scenes/cube-uniform-ci.toml";
    let r0 = run("bound", scene, &args(&sets(&["time.end_s=1e-7"]), &[]));
    completed("3 bound probe", &r0, AUDIT);
    // The step bound explicit runs keep: the Gershgorin bound with the Galerkin conduction (the
    // explicit default), half of it with the flux-corrected one (see e3 with "limited" below).
    let bound = r0.qoi("explicit_dt_limit_s");
    assert!(bound.is_finite() && bound > 0.0, "{bound}");
    assert_eq!(bound, r0.qoi("explicit_dt_bound_s"), "explicit Galerkin keeps the Gershgorin bound");
    let rl = run(
        "bound-limited",
        scene,
        &args(&sets(&["time.end_s=1e-7", "physics.conduction=\"limited\""]), &[]),
    );
    completed("3 bound probe, limited", &rl, AUDIT);
    // Half exactly in summary.json; serde_json's default float parser (no `float_roundtrip`)
    // may read the two decimal strings back 1 ulp apart, so compare to 2 ulp.
    let limit = rl.qoi("explicit_dt_limit_s");
    assert!(
        (limit - 0.5 * bound).abs() <= 2.0 * f64::EPSILON * limit,
        "limited conduction keeps half the Gershgorin bound: {limit:e} vs {:e}",
        0.5 * bound
    );
    // Substepping starts above 0.95 × bound; stay a hair below it against decimal round-off.
    let at = 0.95 * bound * (1.0 - 1e-9);
    let over = 3.0 * bound;
    let kv = |dt: f64| vec![format!("time.dt_s={dt:e}"), format!("time.end_s={:e}", 20.0 * dt)];
    let a = kv(at);
    let r1 = run("dt-095", scene, &args(&sets(&[&a[0], &a[1]]), &[]));
    completed("3 dt 0.95 bound", &r1, AUDIT);
    assert_eq!(r1.count("explicit_substeps"), 1);
    let b = kv(over);
    let r3 = run("dt-3", scene, &args(&sets(&[&b[0], &b[1]]), &[]));
    completed("3 dt 3 bound", &r3, AUDIT);
    assert!(r3.count("explicit_substeps") > 1, "{}", r3.s["counts"]);
    assert!(r3.so.contains("stable substeps per step"), "substepping not logged:\n{}", r3.so);
    let rr = run("dt-3-refuse", scene, &args(&sets(&[&b[0], &b[1], "time.over_limit=refuse"]), &[]));
    let msg = refused("3 dt 3 bound refuse", &rr);
    assert!(msg.starts_with("error: time.dt_s: "), "{msg}");
    println!("[extremes] 3 explicit bound = {bound:.3e} s (probe {:.1} s)", r0.secs);
    line("3 dt = 0.95 bound", &r1, &format!("substeps {}", r1.count("explicit_substeps")));
    line(
        "3 dt = 3 bound (substep)",
        &r3,
        &format!("substeps {}, audit {:.2e}", r3.count("explicit_substeps"), r3.energy("relative_error")),
    );
    line("3 dt = 3 bound (refuse)", &rr, &msg);
}

#[test]
fn e4_implicit_dt_1e_4() {
    // 5 W until 0.9 ms puts in the scene's 4.5 mJ (through melting and vaporization) over
    // nine steps of 0.1 ms.
    let v = sets(&[
        "time.scheme=implicit",
        "time.dt_s=1e-4",
        "time.end_s=1e-3",
        "heating.power_W=5",
        "heating.until_s=9e-4",
    ]);
    let r = run("implicit-1e-4", "jobs/scenes/cube-uniform-ci.toml", &args(&v, &LU));
    completed("4 implicit dt 1e-4", &r, AUDIT);
    let t = r.qoi("max_temperature_K");
    assert!(t > T_DEW, "T_max {t}");
    assert!((r.energy("input_J") - 4.5e-3).abs() < 1e-12, "{}", r.s["energy"]);
    let h = r.count("dt_halvings");
    if h > 0 {
        assert!(r.se.contains("retrying with dt"), "halvings not logged:\n{}", r.se);
    }
    line(
        "4 implicit dt 1e-4 (cube-uniform)",
        &r,
        &format!(
            "T_max {t:.0} K, Newton {}, halvings {h}, audit {:.2e}",
            r.count("newton_iterations"),
            r.energy("relative_error")
        ),
    );
}

#[test]
fn e5_very_coarse_and_very_fine_clouds() {
    let scene = "jobs/scenes/cube-uniform-ci.toml";
    let c = run("coarse", scene, &args(&sets(&["geometry.edge_length_m=40e-6"]), &[]));
    completed("5 coarse", &c, AUDIT);
    line(
        "5 coarse edge 40 um (cube-uniform)",
        &c,
        &format!(
            "nodes {}, points {}, T_max {:.0} K, audit {:.2e}",
            c.count("nodes"),
            c.count("points"),
            c.qoi("max_temperature_K"),
            c.energy("relative_error")
        ),
    );
    // The fine cloud runs a shortened heating (0.5 mJ in 1 µs) to stay within the time budget.
    let v = sets(&["geometry.edge_length_m=3e-6", "time.end_s=1e-6", "heating.until_s=1e-6"]);
    let fi = run("fine", scene, &args(&v, &[]));
    completed("5 fine", &fi, AUDIT);
    line(
        "5 fine edge 3 um (cube-uniform)",
        &fi,
        &format!(
            "nodes {}, points {}, substeps {}, audit {:.2e}",
            fi.count("nodes"),
            fi.count("points"),
            fi.count("explicit_substeps"),
            fi.energy("relative_error")
        ),
    );
}

#[test]
fn e6_nearly_coincident_nodes() {
    let scene = "tests/scenes/near-coincident.toml";
    let r = run("near-coincident", scene, &[]);
    no_panic(&r);
    let what = if r.code == 0 {
        completed("6 near-coincident", &r, AUDIT);
        format!(
            "completed, substeps {}, audit {:.2e}",
            r.count("explicit_substeps"),
            r.energy("relative_error")
        )
    } else {
        let m = refused("6 near-coincident", &r);
        assert!(m.contains("time.dt_s") && m.contains("substeps"), "{m}");
        format!("refused: {m}")
    };
    line("6 near-coincident (explicit)", &r, &what);
    let v = sets(&["time.scheme=implicit"]);
    let ri = run("near-coincident-implicit", scene, &args(&v, &LU));
    completed("6 near-coincident implicit", &ri, AUDIT);
    line(
        "6 near-coincident (implicit, LU)",
        &ri,
        &format!("halvings {}, audit {:.2e}", ri.count("dt_halvings"), ri.energy("relative_error")),
    );
}

#[test]
fn e7_point_on_the_hull_of_its_support() {
    let scene = "jobs/scenes/cube-uniform-ci.toml";
    let base = ["geometry.box.0.structured=true", "geometry.box.0.jitter=0.45", "time.end_s=1e-7"];
    let r = run("jitter", scene, &args(&sets(&base), &[]));
    no_panic(&r);
    let recov = |r: &Run| (r.count("support_enlarged_points"), r.count("lme_retry_points"));
    let what = if r.code == 0 {
        completed("7 jitter 0.45", &r, AUDIT);
        let (e, l) = recov(&r);
        assert!(e > 0 || l > 0, "no recovery logged: {}", r.s["counts"]);
        format!("completed, enlarged {e}, lme retries {l}, substeps {}", r.count("explicit_substeps"))
    } else {
        format!("refused: {}", refused("7 jitter 0.45", &r))
    };
    line("7 jitter 0.45 (explicit)", &r, &what);
    // The implicit scheme has no stability bound: the distorted cloud must run to the end.
    let v = sets(&[base[0], base[1], "time.scheme=implicit", "time.end_s=1e-6", "time.dt_s=1e-7"]);
    let ri = run("jitter-implicit", scene, &args(&v, &LU));
    completed("7 jitter 0.45 implicit", &ri, AUDIT);
    let (e, l) = recov(&ri);
    assert!(e > 0 || l > 0, "no recovery logged: {}", ri.s["counts"]);
    line(
        "7 jitter 0.45 (implicit, LU)",
        &ri,
        &format!("enlarged {e}, lme retries {l}, audit {:.2e}", ri.energy("relative_error")),
    );
}

#[test]
fn e8_total_reflection_rays() {
    let v = sets(&[
        "laser.rays.reflectivity={ kind = \"constant\", r = 1.0 }",
        "time.end_s=4e-6",
        "laser.off_after_s=2e-6",
    ]);
    let r = run("mirror", "jobs/scenes/cube-rays-ci.toml", &args(&v, &[]));
    completed("8 mirror", &r, AUDIT);
    let em = r.energy("rays_emitted_J");
    let ab = r.energy("rays_absorbed_J");
    let gone = r.energy("rays_escaped_J") + r.energy("rays_terminated_J");
    let res = r.energy("rays_residual_J");
    assert!(em > 0.0, "{}", r.s["energy"]);
    assert!(ab.abs() <= 1e-9 * em, "absorbed {ab:e} J of {em:e} J");
    assert!((gone + r.energy("rays_in_flight_J") - em).abs() <= 1e-12 * em, "{}", r.s["energy"]);
    assert!(res.abs() <= 1e-12 * em, "residual {res:e}");
    assert!(r.qoi("max_temperature_K") < 300.0 + 1e-6, "{}", r.s["qoi"]);
    line(
        "8 mirror rays (cube-rays)",
        &r,
        &format!(
            "emitted {em:.3e} J, absorbed {ab:.1e}, escaped {:.3e}, terminated {:.3e}, residual {res:.1e}",
            r.energy("rays_escaped_J"),
            r.energy("rays_terminated_J")
        ),
    );
}

#[test]
fn e9_particle_much_smaller_than_a_support() {
    // The plate top is at z = 40 µm: a 3 µm sphere touching it has its center at 43 µm.
    let v = sets(&["geometry.sphere.1.radius_m=3e-6", "geometry.sphere.1.center_m=[80e-6, 40e-6, 43e-6]"]);
    let r = run("tiny-particle", "jobs/scenes/two-particles-ci.toml", &args(&v, &LU));
    no_panic(&r);
    let what = if r.code == 0 {
        completed("9 tiny particle", &r, AUDIT);
        format!(
            "completed, nodes {}, T_max {:.0} K, orphans {}, audit {:.2e}",
            r.count("nodes"),
            r.qoi("max_temperature_K"),
            r.count("orphan_nodes"),
            r.energy("relative_error")
        )
    } else {
        format!("refused: {}", refused("9 tiny particle", &r))
    };
    line("9 3 um particle (two-particles)", &r, &what);
}
