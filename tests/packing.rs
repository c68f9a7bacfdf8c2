//! Packing diagnostics against closed forms, the log-normal sampler against its quantiles, and
//! the built-in packing (rain deposition, then settling) on a D50 = 30 µm bed.

use meltpoint::geometry::packing_stats::{contact_counts, max_relative_overlap, window_density};
use meltpoint::geometry::{
    packing_report, rain_deposition, settle_bed, DiameterDistribution, PackingWindow, Particle, RainParams,
    SettleParams,
};

/// Spheres of radius `r` at `basis` offsets (fractions of `a`) in the cubic cells `-1..=n`.
fn lattice(a: f64, r: f64, basis: &[[f64; 3]], n: i32) -> Vec<Particle> {
    let mut v = Vec::new();
    for i in -1..=n {
        for j in -1..=n {
            for k in -1..=n {
                for b in basis {
                    let c = [(i as f64 + b[0]) * a, (j as f64 + b[1]) * a, (k as f64 + b[2]) * a];
                    v.push(Particle { center: c, radius: r });
                }
            }
        }
    }
    v
}

/// A box of whole lattice periods holds exactly the lattice's solid fraction at any offset:
/// it checks the partial sphere–box volumes, not only whole spheres.
#[test]
fn window_density_of_lattices_is_exact() {
    let a = 30e-6;
    let sc = lattice(a, 0.5 * a, &[[0.0; 3]], 4);
    let fcc_basis = [[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]];
    let fcc = lattice(a, a / (2.0 * 2f64.sqrt()), &fcc_basis, 4);
    let pi = std::f64::consts::PI;
    for (name, ps, exact) in [("SC", &sc, pi / 6.0), ("FCC", &fcc, pi / (3.0 * 2f64.sqrt()))] {
        for off in [[0.0, 0.0, 0.0], [0.13, 0.71, 0.37], [0.5, 0.25, 0.9]] {
            let lo = [off[0] * a, off[1] * a, off[2] * a];
            let hi = [lo[0] + 3.0 * a, lo[1] + 2.0 * a, lo[2] + 3.0 * a];
            let rho = window_density(ps, &lo, &hi);
            println!("{name} offset {off:?}: density {rho:.12} (exact {exact:.12})");
            assert!((rho - exact).abs() < 1e-10, "{name} {off:?}: {rho} vs {exact}");
        }
    }
    // coordination: 6 in SC, 12 in FCC (interior particles, touching exactly)
    let interior = |ps: &[Particle], z: &[usize]| {
        let mut v: Vec<usize> = (0..ps.len())
            .filter(|&i| ps[i].center.iter().all(|&x| x > 0.5 * a && x < 2.5 * a))
            .map(|i| z[i])
            .collect();
        v.dedup();
        v
    };
    assert_eq!(interior(&sc, &contact_counts(&sc, 1e-9)), vec![6]);
    assert_eq!(interior(&fcc, &contact_counts(&fcc, 1e-9)), vec![12]);
}

#[test]
fn log_normal_sampler_matches_d10_d50_d90() {
    let (d10, d50, d90) = (20e-6, 30e-6, 45e-6);
    let dist = DiameterDistribution::log_normal_from_quantiles(d10, d50, d90, 1e-6, 1e-3).unwrap();
    let n = 20_000u64;
    let mut d: Vec<f64> = (0..n).map(|i| dist.sample(7, i)).collect();
    d.sort_by(f64::total_cmp);
    let q = |p: f64| d[(p * n as f64) as usize];
    println!(
        "log-normal: D10 {:.2} µm, D50 {:.2} µm, D90 {:.2} µm",
        q(0.1) * 1e6,
        q(0.5) * 1e6,
        q(0.9) * 1e6
    );
    for (p, want) in [(0.1, d10), (0.5, d50), (0.9, d90)] {
        assert!((q(p) / want - 1.0).abs() < 0.015, "quantile {p}: {} vs {want}", q(p));
    }
    // seeded: same seed, same draws; another seed, others
    assert_eq!(dist.sample(7, 3).to_bits(), dist.sample(7, 3).to_bits());
    assert_ne!(dist.sample(7, 3), dist.sample(8, 3));
    // truncation holds
    let tight = DiameterDistribution::log_normal_from_quantiles(d10, d50, d90, 25e-6, 40e-6).unwrap();
    assert!((0..2000).all(|i| (25e-6..=40e-6).contains(&tight.sample(1, i))));
    // inconsistent quantiles are rejected, naming them
    let e = DiameterDistribution::log_normal_from_quantiles(30e-6, 20e-6, 45e-6, 1e-6, 1e-3).unwrap_err();
    assert!(e.to_string().contains("D10 < D50 < D90"), "{e}");
}

/// The bed of the issue's window test: D50 = 30 µm (D10 20 µm, D90 45 µm), 7 × 7 D50 plate.
pub fn bed_30um(count: usize, seed: u64) -> RainParams {
    RainParams {
        count,
        diameters: DiameterDistribution::log_normal_from_quantiles(20e-6, 30e-6, 45e-6, 15e-6, 60e-6)
            .unwrap(),
        region_min: [0.0, 0.0],
        region_max: [210e-6, 210e-6],
        substrate_top: 0.0,
        seed,
    }
}

#[test]
fn builtin_settled_packing_is_dense_and_admissible() {
    let p = bed_30um(200, 3);
    let rain = rain_deposition(&p).unwrap();
    let t = std::time::Instant::now();
    let bed = settle_bed(&rain, &SettleParams::default(), p.seed);
    let secs = t.elapsed().as_secs_f64();
    let w = PackingWindow::standard(p.region_min, p.region_max, 0.0, 30e-6);
    let before = packing_report(&rain.particles, &w, 0.0, 1e-3);
    let after = packing_report(&bed.particles, &w, 0.0, 1e-3);
    println!(
        "built-in, 200 particles D50 30 µm: rain density {:.3} Z {:.2}; settled ({secs:.1} s) density {:.3} Z {:.2} \
         (window {} particles, whole bed Z {:.2}), max overlap {:.1e} d, bed height {:.1} µm",
        before.density,
        before.coordination_window,
        after.density,
        after.coordination_window,
        after.particles_in_window,
        after.coordination_all,
        after.max_relative_overlap,
        after.bed_height_m * 1e6
    );
    assert!(max_relative_overlap(&bed.particles) <= 4e-6, "{}", max_relative_overlap(&bed.particles));
    for q in &bed.particles {
        assert!(q.center[2] - q.radius >= -1e-18);
        for k in 0..2 {
            assert!(q.center[k] - q.radius >= -1e-18 && q.center[k] + q.radius <= 210e-6 + 1e-18);
        }
    }
    assert!(after.density > before.density + 0.02, "{} vs {}", after.density, before.density);
    assert!(after.density >= 0.58, "settled density {}", after.density);
    // deterministic for a seed
    let again = settle_bed(&rain, &SettleParams::default(), p.seed);
    assert!(bed
        .particles
        .iter()
        .zip(&again.particles)
        .all(|(a, b)| (0..3).all(|k| a.center[k].to_bits() == b.center[k].to_bits())));
}

fn layer(extra: &[&str]) -> meltpoint::pack::Pack {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/jobs/packs/layer-30um.toml")).unwrap();
    let set: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
    meltpoint::pack::spec::parse(&text, &set).unwrap()
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("meltpoint-pack-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The issue's check: the real LIGGGHTS binary packs the D50 = 30 µm layer to a density of
/// at least 0.55 between 1 and 3 D50 above the plate, one D50 from the walls; the built-in
/// packing of the same particles beside it; the DEM is deterministic for a seed (1 process).
#[test]
fn liggghts_layer_is_dense_and_deterministic() {
    use meltpoint::pack::{describe, pack, Engine};
    let p = layer(&[]);
    let dir = tmp("dem");
    let dem = pack(&p, Engine::Liggghts, &dir).unwrap();
    print!("DEM:\n{}", describe(&dem));
    let builtin = pack(&p, Engine::Builtin, &dir).unwrap();
    print!("built-in:\n{}", describe(&builtin));
    let o = dem.liggghts.as_ref().unwrap();
    assert!(o.settled, "the bed did not settle: {o:?}");
    assert!(dem.report.density >= 0.55, "DEM density {}", dem.report.density);
    assert!(dem.report.max_relative_overlap < 0.02, "DEM overlap {}", dem.report.max_relative_overlap);
    assert!(dem.report.coordination_window > 3.0, "{}", dem.report.coordination_window);
    // the same particles, in the same order
    assert_eq!(dem.particles.len(), 200);
    assert!(dem.particles.iter().zip(&builtin.particles).all(|(a, b)| a.radius == b.radius));
    for q in &dem.particles {
        assert!(q.center[2] > 0.0 && q.center[0] > 0.0 && q.center[0] < 210e-6);
    }
    // determinism: the same seed again, bitwise
    let again = pack(&p, Engine::Liggghts, &tmp("dem-again")).unwrap();
    assert!(dem
        .particles
        .iter()
        .zip(&again.particles)
        .all(|(a, b)| (0..3).all(|k| a.center[k].to_bits() == b.center[k].to_bits())));
    // and the outputs a scene reads
    meltpoint::pack::write_outputs(&p, &dem, &dir).unwrap();
    let back = meltpoint::geometry::read_spheres_csv(&dir.join("spheres.csv")).unwrap();
    assert_eq!(back, dem.particles);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("packing.json")).unwrap()).unwrap();
    assert_eq!(json["result"]["report"]["density"].as_f64(), Some(dem.report.density));
}

#[test]
fn missing_liggghts_is_a_typed_error() {
    use meltpoint::pack::{pack, Engine, PackError};
    let p = layer(&["count=5", "liggghts.binary=/nonexistent/liggghts"]);
    let e = pack(&p, Engine::Liggghts, &tmp("missing")).unwrap_err();
    assert!(matches!(e, PackError::LiggghtsMissing { .. }), "{e}");
    assert!(e.to_string().contains("liggghts.binary"), "{e}");
    assert_eq!(e.exit_code(), 1);
}

#[test]
fn pack_file_errors_name_the_key() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/jobs/packs/layer-30um.toml")).unwrap();
    let cases = [
        ("diameters.d50_m=50e-6", "diameters.d50_m"),
        ("diameters.max_m=1e-6", "diameters.max_m"),
        ("layer_thickness_m=1e-4", "layer_thickness_m"),
        ("liggghts.friction=-1", "liggghts.friction"),
        ("liggghts.stiffness=1", "liggghts.stiffness"),
        ("region_max_m=[40e-6, 210e-6]", "region_max_m.0"),
        ("window.to_d50=0.5", "window.to_d50"),
    ];
    for (set, key) in cases {
        let e = meltpoint::pack::spec::parse(&text, &[set.to_string()]).unwrap_err();
        assert_eq!(e.path, key, "{set}: {e}");
        let pe = meltpoint::pack::PackError::from(e);
        assert_eq!(pe.exit_code(), 2);
    }
}

/// A packed layer goes into a scene through `geometry.spheres_file` and is meshed as
/// `powder.N` bodies.
#[test]
fn spheres_file_feeds_a_scene() {
    use meltpoint::pack::{pack, write_outputs, Engine};
    let p = layer(&["count=3"]);
    let dir = tmp("scene");
    let r = pack(&p, Engine::Builtin, &dir).unwrap();
    write_outputs(&p, &r, &dir).unwrap();
    let scene = r#"
[geometry]
edge_length_m = 8e-6
[[geometry.box]]
name = "plate"
min_m = [0.0, 0.0, -30e-6]
max_m = [210e-6, 210e-6, 0.0]
edge_length_m = 30e-6
[geometry.spheres_file]
file = "spheres.csv"
[material]
library = "ss316l"
initial_temperature_K = 300.0
[time]
end_s = 1e-6
dt_s = 1e-7
"#;
    let loaded = meltpoint::scene::parse(scene, &[]).unwrap();
    assert!(loaded.scene.body_names().contains(&"powder".to_string()));
    let bodies = meltpoint::setup::mesh_bodies(&loaded.scene, &dir).unwrap();
    let names: Vec<&str> = bodies.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["plate", "powder.0", "powder.1", "powder.2"]);
    // an edge longer than the smallest diameter is refused, naming the key
    let coarse =
        meltpoint::scene::parse(scene, &["geometry.spheres_file.edge_length_m=1e-4".into()]).unwrap();
    let e = meltpoint::setup::mesh_bodies(&coarse.scene, &dir).unwrap_err();
    assert!(e.to_string().contains("geometry.spheres_file.edge_length_m"), "{e}");
    // and it cannot be combined with a generated bed
    let both = meltpoint::scene::parse(
        scene,
        &[
            "geometry.powder.count=3".into(),
            "geometry.powder.diameter_min_m=1e-5".into(),
            "geometry.powder.diameter_max_m=2e-5".into(),
            "geometry.powder.region_min_m=[0, 0]".into(),
            "geometry.powder.region_max_m=[1e-4, 1e-4]".into(),
        ],
    )
    .unwrap_err();
    assert_eq!(both.path, "geometry.spheres_file");
}

/// `meltpoint pack` prints the figures, writes its files, and exits 2 naming the key on bad
/// input.
#[test]
fn pack_command_runs_and_rejects_bad_input() {
    let bin = env!("CARGO_BIN_EXE_meltpoint");
    let spec = concat!(env!("CARGO_MANIFEST_DIR"), "/jobs/packs/layer-30um.toml");
    let out = tmp("cli");
    let o = std::process::Command::new(bin)
        .args(["pack", spec, "--engine", "builtin", "--set", "count=60", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("density") && stdout.contains("coordination"), "{stdout}");
    assert!(out.join("spheres.csv").exists() && out.join("packing.json").exists());
    let o = std::process::Command::new(bin).args(["pack", spec, "--set", "count=0"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("count: must be >= 1"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
