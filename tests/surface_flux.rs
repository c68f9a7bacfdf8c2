//! The laser surface flux (5.3) on the laser-facing surface triangulation (issue #15, item 1):
//! delivered power on a flat plate against the closed-form integral of the profile and its
//! convergence with refinement, the continuum reference against closed forms, the energy audit
//! of an implicit run, the layer form renormalized on the body, and bad keys. Figures print
//! with `--nocapture`. Cross-rank equality is in `tests/parallel.rs`.

mod common;
use common::*;
use std::time::Duration;

use meltpoint::geometry::{mesh_box, mesh_box_structured, TetMesh};
use meltpoint::laser::quadrature::integrate;
use meltpoint::laser::{RadialKind, SurfaceFlux, SurfaceFluxParams};
use meltpoint::physics::boundary::laser_facing_triangles;

const UM: f64 = 1e-6;
/// Plate [0, 200] × [0, 100] × [0, 20] µm, beam radius 25 µm (the peer bench's).
const PLATE: ([f64; 3], [f64; 3]) = ([0.0, 0.0, 0.0], [200.0 * UM, 100.0 * UM, 20.0 * UM]);
const R: f64 = 25.0 * UM;

/// ∫ (5.4) over the plate's top: ¼ Π_k (erf(√2 (b_k − s_k)/R) − erf(√2 (a_k − s_k)/R)).
fn gaussian54_on_plate(spot: [f64; 2]) -> f64 {
    let s2 = 2f64.sqrt() / R;
    let f = |a: f64, b: f64, s: f64| erf(s2 * (b - s)) - erf(s2 * (a - s));
    0.25 * f(PLATE.0[0], PLATE.1[0], spot[0]) * f(PLATE.0[1], PLATE.1[1], spot[1])
}

/// The top hat's fraction on the plate when one straight edge, at distance d < R from the
/// spot, cuts the disc: 1 − (R² acos(d/R) − d √(R² − d²)) / (π R²).
fn top_hat_cut(d: f64) -> f64 {
    1.0 - (R * R * (d / R).acos() - d * (R * R - d * d).sqrt()) / (std::f64::consts::PI * R * R)
}

/// ∫ (5.5) over the half-plane y >= 0 with the spot at height d < R: 1D, by quadrature in y of
/// the chord at height y (closed form in x).
fn gaussian55_cut(d: f64) -> f64 {
    let peak = 2.0 / (std::f64::consts::PI * R * R * (1.0 - (-2.0f64).exp()));
    // ∫_{−c}^{c} e^{−2(x²+y²)/R²} dx = e^{−2y²/R²} R √(π/2) erf(√2 c/R), c = √(R² − y²).
    let chord = |y: f64| {
        let c = (R * R - y * y).max(0.0).sqrt();
        (-2.0 * y * y / (R * R)).exp() * R * (std::f64::consts::PI / 2.0).sqrt() * erf(2f64.sqrt() * c / R)
    };
    peak * integrate(chord, -d, R, 1e-30, 1e-14, 4096).unwrap()
}

fn summary(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// `meltpoint run` of the CI peer scene with `set` overrides and extra arguments.
fn run_peer(name: &str, args: &[&str]) -> serde_json::Value {
    let out = scratch(name);
    let mut c = std::process::Command::new(bin());
    c.current_dir(root())
        .arg("run")
        .arg("jobs/scenes/peer-halfspace-ci.toml")
        .arg("--out")
        .arg(&out)
        .args(args);
    let o = run_limited(c, Duration::from_secs(600));
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{so}\n{se}");
    summary(&out)
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn flux(kind: RadialKind, mesh: &TetMesh, subdivisions: u32) -> SurfaceFlux {
    let p = SurfaceFluxParams { radial: kind, radius_m: R, absorptivity: 1.0, subdivisions };
    SurfaceFlux::new(&p, laser_facing_triangles(&[(0, mesh)])).unwrap()
}

/// Σ_I Q_I per watt and the continuum fraction for a spot.
fn delivered(f: &SurfaceFlux, n_nodes: usize, spot: [f64; 2]) -> (f64, f64) {
    let mut q = vec![0.0; n_nodes];
    let s = f.nodal_powers(1.0, spot, &mut q).unwrap();
    let sum: f64 = q.iter().sum();
    assert!((sum - s.delivered_w).abs() <= 1e-12 * sum.abs().max(1e-300), "{sum} vs {}", s.delivered_w);
    (s.delivered_w, s.continuum_w)
}

#[test]
fn the_continuum_reference_matches_closed_forms_on_the_plate() {
    let mesh = mesh_box(PLATE.0, PLATE.1, 10.0 * UM).unwrap();
    // (5.4): centre, 10 µm from the y = 0 edge, near a corner.
    let f = flux(RadialKind::GaussianUntruncated, &mesh, 1);
    for spot in [[100.0 * UM, 50.0 * UM], [100.0 * UM, 10.0 * UM], [5.0 * UM, 5.0 * UM]] {
        let (c, e) = (f.lit_fraction(spot).unwrap(), gaussian54_on_plate(spot));
        println!(
            "(5.4) at ({:.0}, {:.0}) µm: continuum {c:.15} closed form {e:.15}",
            spot[0] / UM,
            spot[1] / UM
        );
        assert!((c - e).abs() <= 1e-12 * e, "{c} vs {e}");
    }
    // (5.5) and the top hat cut by the edge y = 0 at 10 µm from the spot.
    let spot = [100.0 * UM, 10.0 * UM];
    for (kind, exact) in
        [(RadialKind::Gaussian, gaussian55_cut(10.0 * UM)), (RadialKind::TopHat, top_hat_cut(10.0 * UM))]
    {
        let c = flux(kind, &mesh, 1).lit_fraction(spot).unwrap();
        println!("{kind:?} cut at 10 µm: continuum {c:.15} closed form {exact:.15}");
        assert!((c - exact).abs() <= 1e-12 * exact, "{kind:?}: {c} vs {exact}");
    }
}

#[test]
fn delivered_power_on_a_plate_converges_to_the_closed_form() {
    // Closed forms of the power on the plate per watt (ζ = 1): (5.4) by erfs, (5.5) and the top
    // hat with the spot inside (1) or cut by the edge y = 0 at 10 µm.
    let centre = [100.0 * UM, 50.0 * UM];
    let edge = [100.0 * UM, 10.0 * UM];
    let cases: Vec<(&str, RadialKind, [f64; 2], f64)> = vec![
        ("(5.4) centre", RadialKind::GaussianUntruncated, centre, gaussian54_on_plate(centre)),
        ("(5.4) edge", RadialKind::GaussianUntruncated, edge, gaussian54_on_plate(edge)),
        ("(5.5) centre", RadialKind::Gaussian, centre, 1.0),
        ("(5.5) edge", RadialKind::Gaussian, edge, gaussian55_cut(10.0 * UM)),
        ("top-hat centre", RadialKind::TopHat, centre, 1.0),
        ("top-hat edge", RadialKind::TopHat, edge, top_hat_cut(10.0 * UM)),
    ];
    let edges = [20.0 * UM, 10.0 * UM, 5.0 * UM, 2.5 * UM];
    for (mesher, structured) in [("TetGen", false), ("structured", true)] {
        println!("\n{mesher} plate 200 x 100 µm, R = 25 µm, 7-point degree-5 rule: (Σ Q_I − closed form) / closed form");
        print!("{:>16}", "edge [µm]");
        for h in edges {
            print!("{:>13.2}", h / UM);
        }
        println!("{:>22}", "orders");
        let meshes: Vec<TetMesh> = edges
            .iter()
            .map(|&h| {
                if structured {
                    mesh_box_structured(PLATE.0, PLATE.1, h)
                } else {
                    mesh_box(PLATE.0, PLATE.1, h)
                }
                .unwrap()
            })
            .collect();
        for (name, kind, spot, exact) in &cases {
            let errs: Vec<f64> = meshes
                .iter()
                .map(|m| {
                    let f = flux(*kind, m, 1);
                    let (d, c) = delivered(&f, m.vertices.len(), *spot);
                    // The reference of the run's audit is the closed form too.
                    assert!((c - exact).abs() <= 1e-11 * exact, "{name}: continuum {c} vs {exact}");
                    (d - exact) / exact
                })
                .collect();
            let orders: Vec<f64> = errs.windows(2).map(|w| (w[0].abs() / w[1].abs()).log2()).collect();
            print!("{name:>16}");
            for e in &errs {
                print!("{e:>13.3e}");
            }
            println!("   {}", orders.iter().map(|p| format!("{p:.2}")).collect::<Vec<_>>().join(" "));
            // ≤ 0.5 % at 10 µm edges (issue #15), for every profile.
            assert!(errs[1].abs() <= 5e-3, "{mesher} {name}: {:.3e} at 10 µm", errs[1]);
            if *kind == RadialKind::GaussianUntruncated {
                // The smooth (5.4): ≤ 1e-6 at 10 µm, and the degree-5 rule's order 6 (measured
                // 5.9–7.3 over the two finest pairs).
                assert!(errs[1].abs() <= 1e-6, "{mesher} {name}: {:.3e}", errs[1]);
                assert!(orders[1].min(orders[2]) >= 5.0, "{mesher} {name}: orders {orders:?}");
            } else {
                // Truncated profiles: the triangles the cut-off circle crosses are refined down to
                // R/64, which sets an error floor (measured ≤ 6.1e-5) independent of the edge.
                assert!(errs.iter().all(|e| e.abs() <= 1e-4), "{mesher} {name}: {errs:?}");
            }
        }
    }
}

/// `meltpoint run SCENE` with arguments; the summary.
fn run_scene(name: &str, scene: &str, args: &[&str]) -> serde_json::Value {
    let out = scratch(name);
    let mut c = std::process::Command::new(bin());
    c.current_dir(root()).arg("run").arg(scene).arg("--out").arg(&out).args(args);
    let o = run_limited(c, Duration::from_secs(600));
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{so}\n{se}");
    summary(&out)
}

#[test]
fn an_implicit_surface_flux_run_closes_the_energy_audit_at_round_off() {
    // plate-track-ci: TetGen plate, SS316L with k(θ), c(θ) and latent heats, Robin cooling on
    // the bottom, 50 W × 0.35 along one track, implicit with dt cuts (the flux melts and
    // vaporizes the surface).
    let s = run_scene(
        "sf-plate-implicit",
        "jobs/scenes/plate-track-ci.toml",
        &["--set", "laser.source=surface-flux"],
    );
    let e = &s["energy"];
    let (audit, input) = (f(&e["relative_error"]), f(&e["input_J"]));
    let (cont, disc) = (f(&e["laser_on_body_continuum_J"]), f(&e["laser_on_body_discrete_J"]));
    let q = &s["qoi"];
    println!(
        "plate-track-ci, surface flux (5.5), implicit: audit {audit:.3e}, input {input:.9e} J, rule {disc:.9e} J, \
         continuum on body {cont:.9e} J (rule error {:.3e}, per step up to {:.3e}), emitted {:.9e} J, dt cuts {}, θmax {:.1} K",
        f(&q["surface_power_relative_error"]),
        f(&q["surface_power_max_relative_error"]),
        f(&q["emitted_energy_J"]),
        s["counts"]["dt_halvings"],
        f(&q["max_temperature_K"])
    );
    assert!(audit <= 1e-13, "energy audit {audit:e}");
    // The input is what the rule delivered on accepted steps only (a step cut in half is
    // evaluated again).
    assert!((input - disc).abs() <= 1e-12 * input, "{input} vs {disc}");
    // The track stays R from the plate's edges: ζ P × 280 µs on the body, all emitted.
    assert!((cont - 0.35 * 50.0 * 2.8e-4).abs() <= 1e-12, "{cont}");
    assert!((f(&q["emitted_energy_J"]) - 50.0 * 2.8e-4).abs() <= 1e-12);
    assert!(f(&q["surface_power_max_relative_error"]) <= 1e-4);
}

#[test]
fn the_surface_flux_delivers_the_untruncated_beam_on_the_peer_block() {
    // peer-halfspace-ci: 5 W, ζ = 0.4, (5.4) moving 0.8 m/s over a structured 10 µm block, 25
    // implicit steps of 2 µs.
    let s = run_peer(
        "sf-peer",
        &["--set", "laser.source=surface-flux", "--set", "laser.profile=gaussian-untruncated"],
    );
    let layer = run_peer("sf-peer-layer", &[]);
    let e = &s["energy"];
    let (audit, input) = (f(&e["relative_error"]), f(&e["input_J"]));
    let cont = f(&e["laser_on_body_continuum_J"]);
    let audit_layer = f(&layer["energy"]["relative_error"]);
    println!(
        "peer-halfspace-ci, surface flux (5.4): input {input:.12e} J, continuum {cont:.12e} J, per step up to {:.3e}; \
         audit {audit:.3e} (layer form on the same scene: {audit_layer:.3e})",
        f(&s["qoi"]["surface_power_max_relative_error"])
    );
    // ζ P t = 0.4 × 5 W × 5e-5 s; the beam stays 4R from every edge (e^{-32} is lost).
    assert!((cont - 1e-4).abs() <= 1e-12 && (input - 1e-4).abs() <= 1e-12, "{cont} {input}");
    assert!(f(&s["qoi"]["surface_power_max_relative_error"]) <= 1e-6);
    // This block's audit is limited by its stored enthalpy (72× the turnover), for both forms.
    assert!(audit <= 1e-11 && audit <= 2.0 * audit_layer, "{audit} vs layer {audit_layer}");
}

#[test]
fn the_layer_form_renormalized_on_the_body_delivers_the_continuum_power() {
    let plain = run_peer("layer-plain", &[]);
    let on_body = run_peer("layer-on-body", &["--set", "laser.layer_power=on-body"]);
    let (a, b) = (f(&plain["energy"]["input_J"]), f(&on_body["energy"]["input_J"]));
    let cont = f(&on_body["energy"]["laser_on_body_continuum_J"]);
    println!(
        "layer form (5.5), d = h: input {a:.9e} J as the points sum, {b:.9e} J on-body (continuum {cont:.9e} J); \
         the points' error per step up to {:.3e}",
        f(&on_body["qoi"]["surface_power_max_relative_error"])
    );
    // (5.5) lies within R of the spot, all on the block: ζ P t.
    assert!((b - 1e-4).abs() <= 1e-13 && (cont - 1e-4).abs() <= 1e-13, "{b} {cont}");
    assert!((a - b).abs() > 1e-3 * b, "the plain layer's quadrature differs (0.991 at 10 µm)");
    assert!(f(&on_body["energy"]["relative_error"]) <= 1e-10);
}

#[test]
fn bad_surface_flux_keys_exit_2_naming_the_key() {
    let cases: [(&[&str], &str); 5] = [
        (
            &["laser.source=surface-flux", "laser.surface_subdivisions=0"],
            "error: laser.surface_subdivisions: must be in [1, 64]",
        ),
        (
            &["laser.source=beer-lambert", "laser.layer_power=on-body"],
            "error: laser.layer_power: \"on-body\" renormalizes the layer form only",
        ),
        (
            &["laser.layer_power=on-body", "laser.overlap_correction=true"],
            "error: laser.layer_power: \"on-body\" and overlap_correction",
        ),
        (
            &["laser.source=surface-flux", "laser.overlap_correction=true"],
            "error: laser.overlap_correction: not used by the surface flux",
        ),
        (&["laser.profile=gaussian-truncated"], "error: laser.profile:"),
    ];
    for (sets, prefix) in cases {
        let mut c = std::process::Command::new(bin());
        c.current_dir(root()).arg("check").arg("jobs/scenes/peer-halfspace-ci.toml");
        for s in sets {
            c.arg("--set").arg(s);
        }
        let o = run_limited(c, Duration::from_secs(60));
        let (_, err) = text(&o);
        let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error: ")).collect();
        println!("{sets:?}: exit {:?}, {lines:?}", o.status.code());
        assert_eq!(o.status.code(), Some(2), "{sets:?}: {err}");
        assert_eq!(lines.len(), 1, "{err}");
        assert!(lines[0].starts_with(prefix), "{sets:?}: expected `{prefix}...`, got {}", lines[0]);
    }
    // Absorptivity is required by the surface flux.
    let scene = std::fs::read_to_string(root().join("jobs/scenes/peer-halfspace-ci.toml"))
        .unwrap()
        .replace("absorptivity = 0.4\n", "")
        .replace("source = \"gaussian\"", "source = \"surface-flux\"");
    let dir = scratch("sf-no-absorptivity");
    std::fs::write(dir.join("scene.toml"), scene).unwrap();
    let mut c = std::process::Command::new(bin());
    c.arg("check").arg(dir.join("scene.toml"));
    let o = run_limited(c, Duration::from_secs(60));
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).1.contains("error: laser.absorptivity: missing"), "{}", text(&o).1);
}

#[test]
fn check_prints_the_lit_surface() {
    let mut c = std::process::Command::new(bin());
    c.current_dir(root()).args([
        "check",
        "jobs/scenes/peer-halfspace-ci.toml",
        "--set",
        "laser.source=surface-flux",
    ]);
    let o = run_limited(c, Duration::from_secs(120));
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{se}");
    // The 300 × 200 µm top face of 10 µm Kuhn cells: 2 × 30 × 20 triangles.
    let line = so.lines().find(|l| l.contains("lit surface")).unwrap_or_else(|| panic!("{so}"));
    println!("{line}");
    assert!(line.contains("1200 laser-facing triangles (projected area 6.0000e-8 m²)"), "{line}");
}

#[test]
fn a_surface_flux_restart_from_a_middle_checkpoint_is_bitwise_identical() {
    let sf = ["--set", "laser.source=surface-flux", "--set", "laser.profile=gaussian-untruncated"];
    let straight = scratch("sf-restart-straight");
    let mut c = std::process::Command::new(bin());
    c.current_dir(root())
        .args(["run", "jobs/scenes/peer-halfspace-ci.toml", "--out"])
        .arg(&straight)
        .args(sf)
        .args(["--set", "output.checkpoint_every_steps=10", "--set", "output.keep_checkpoints=10"]);
    let o = run_limited(c, Duration::from_secs(600));
    assert_eq!(o.status.code(), Some(0), "{}", text(&o).1);
    let restarted = scratch("sf-restart-restarted");
    let mut c = std::process::Command::new(bin());
    c.current_dir(root())
        .arg("run")
        .arg("--restart")
        .arg(straight.join("checkpoints/chk_000010.h5"))
        .arg("--out")
        .arg(&restarted);
    let o = run_limited(c, Duration::from_secs(600));
    assert_eq!(o.status.code(), Some(0), "{}", text(&o).1);
    let (a, b) = (summary(&straight), summary(&restarted));
    println!("straight {} / restarted {}", a["energy"], b["energy"]);
    // The surface audit is part of the checkpoint: the restarted run reports the whole run's.
    assert_eq!(a["qoi"], b["qoi"]);
    assert_eq!(a["energy"], b["energy"]);
    let chk = "checkpoints/chk_000025.h5";
    assert!(
        h5_bytes(&straight.join(chk), "/nodes/temperature")
            == h5_bytes(&restarted.join(chk), "/nodes/temperature")
    );
}

/// An insulated 40 µm cube at 2000 K radiating from its whole surface (4.38)₂ to 300 K.
const RADIATING_CUBE: &str = r#"
title = "radiating cube"
[geometry]
edge_length_m = 1e-5
[[geometry.box]]
name = "cube"
min_m = [0.0, 0.0, 0.0]
max_m = [40e-6, 40e-6, 40e-6]
structured = true
[material]
initial_temperature_K = 2000.0
[material.constant]
density_kg_m3 = 8000.0
conductivity_W_mK = 20.0
heat_capacity_J_kgK = 500.0
[boundary]
ambient_K = 300.0
[[boundary.radiation]]
bodies = ["cube"]
emissivity = 0.8
[time]
end_s = 1e-2
dt_s = 2e-5
scheme = "implicit"
[output]
qoi_every_steps = 100
fields_every_steps = 0
"#;

#[test]
fn a_radiating_cube_follows_the_lumped_stefan_boltzmann_law() {
    // Biot number 4σεθ³ L / k ≈ 4e-3: the cube stays nearly uniform, so its temperature follows
    // ρ c V dθ/dt = −σ ε A (θ⁴ − θ0⁴) (RK4 below); backward Euler with Δt = 2e-5 s against the
    // time scale ρ c V / (4σεθ³A) ≈ 15 ms.
    let dir = scratch("radiating-cube");
    std::fs::write(dir.join("scene.toml"), RADIATING_CUBE).unwrap();
    let run = |n: usize, tag: &str| {
        let out = dir.join(tag);
        let mut c = meltpoint_on(n);
        c.arg("run").arg(dir.join("scene.toml")).arg("--out").arg(&out);
        let o = run_limited(c, Duration::from_secs(600));
        assert_eq!(o.status.code(), Some(0), "{}", text(&o).1);
        (summary(&out), text(&o).0)
    };
    let (s, so) = run(1, "n1");
    assert!(so.contains("radiation (4.38)"), "the model lists the term:\n{so}");
    let (l, sigma, eps, t0, ti) = (40e-6f64, 5.670_374_419e-8, 0.8, 300.0f64, 2000.0f64);
    let mc = 8000.0 * 500.0 * l.powi(3);
    let a = 6.0 * l * l;
    let rate = |th: f64| -sigma * eps * a * (th.powi(4) - t0.powi(4)) / mc;
    let (mut th, h) = (ti, 1e-6);
    for _ in 0..10_000 {
        let k1 = rate(th);
        let k2 = rate(th + 0.5 * h * k1);
        let k3 = rate(th + 0.5 * h * k2);
        let k4 = rate(th + h * k3);
        th += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    }
    let (tmax, tmin) = (f(&s["qoi"]["max_temperature_K"]), f(&s["qoi"]["min_temperature_K"]));
    // max is the initial 2000 K; the final field is in the checkpoint: use the energy instead.
    let e = &s["energy"];
    let lost = f(&e["boundary_loss_J"]);
    let lost_lumped = mc * (ti - th);
    let audit = f(&e["relative_error"]);
    println!(
        "radiating cube: lumped θ(10 ms) = {th:.3} K, energy radiated {lost:.6e} J vs lumped {lost_lumped:.6e} J \
         ({:.3e} relative), audit {audit:.2e}, θ range seen {tmin:.1}..{tmax:.1} K",
        (lost - lost_lumped) / lost_lumped
    );
    assert!(audit <= 1e-12, "{audit}");
    assert!(((lost - lost_lumped) / lost_lumped).abs() <= 1e-2, "{lost} vs {lost_lumped}");
    let (s2, _) = run(2, "n2");
    let (l1, l2) = (lost, f(&s2["energy"]["boundary_loss_J"]));
    println!("1 vs 2 ranks: radiated {l1:.15e} / {l2:.15e} J");
    assert!(((l1 - l2) / l1).abs() <= 1e-12);
}

#[test]
fn bad_radiation_keys_exit_2() {
    for (line, prefix) in [
        ("emissivity = 1.5", "error: boundary.radiation.0.emissivity: must be in [0, 1]"),
        ("emissivity = 0.5\nface = \"top\"", "error: boundary.radiation.0.face: `top` is not one of"),
    ] {
        let scene = RADIATING_CUBE.replace("emissivity = 0.8", line);
        let dir = scratch("bad-radiation");
        std::fs::write(dir.join("scene.toml"), scene).unwrap();
        let mut c = std::process::Command::new(bin());
        c.arg("check").arg(dir.join("scene.toml"));
        let o = run_limited(c, Duration::from_secs(60));
        let err = text(&o).1;
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.lines().any(|l| l.starts_with(prefix)), "expected `{prefix}`, got {err}");
    }
}

#[test]
fn a_sphere_on_the_plate_shadows_what_lies_below_it() {
    // A 20 µm sphere resting on the plate under the beam's centre: the union's projection is
    // the plate's rectangle, so the power on the body is (5.4) over the plate. Shadowing is
    // decided per triangle at its centroid, so the band of plate triangles along the sphere's
    // outline is counted whole or not at all: an O(h) error that falls with refinement.
    let spot = [100.0 * UM, 50.0 * UM];
    let exact = gaussian54_on_plate(spot);
    println!(
        "sphere r = 20 µm on the plate, (5.4) R = 25 µm at its centre: (power − closed form) / closed form"
    );
    let mut errs = Vec::new();
    for h in [10.0 * UM, 5.0 * UM, 2.5 * UM] {
        let plate = mesh_box(PLATE.0, PLATE.1, h).unwrap();
        let sphere =
            meltpoint::geometry::mesh_sphere([spot[0], spot[1], PLATE.1[2] + 20.0 * UM], 20.0 * UM, h)
                .unwrap();
        let n0 = plate.vertices.len() as u64;
        let tris = laser_facing_triangles(&[(0, &plate), (n0, &sphere)]);
        let on_sphere = tris.iter().filter(|t| t.nodes[0] as u64 >= n0).count();
        let p = SurfaceFluxParams {
            radial: RadialKind::GaussianUntruncated,
            radius_m: R,
            absorptivity: 1.0,
            subdivisions: 1,
        };
        let f = SurfaceFlux::new(&p, tris).unwrap();
        let (d, c) = delivered(&f, plate.vertices.len() + sphere.vertices.len(), spot);
        let (ec, ed) = ((c - exact) / exact, (d - exact) / exact);
        println!("  h = {:4.1} µm: {on_sphere} lit sphere triangles, continuum on the lit set {ec:+.3e}, rule {ed:+.3e}", h / UM);
        errs.push(ec.abs());
    }
    assert!(errs[2] < errs[0], "the shadow band error falls with h: {errs:?}");
    assert!(errs[1] <= 0.05, "{errs:?}");
}
