//! One test per class of scene error: the message names the key path.

use super::*;

const GOOD: &str = r#"
title = "t"
[geometry]
edge_length_m = 5e-6
[[geometry.box]]
name = "plate"
min_m = [0.0, 0.0, 0.0]
max_m = [1e-4, 1e-4, 2e-5]
[[geometry.sphere]]
name = "p1"
center_m = [5e-5, 5e-5, 5e-5]
radius_m = 2.5e-5
[material]
library = "ss316l"
[laser]
power_W = 22.0
radius_m = 6e-5
source = "gusarov"
spot_m = [5e-5, 5e-5]
[[boundary.robin]]
bodies = ["plate", "p1"]
alpha_W_m2K = 1e3
[time]
end_s = 1e-5
dt_s = 1e-8
"#;

fn err(text: &str, set: &[&str]) -> SceneError {
    let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    parse(text, &set).expect_err("scene should be rejected")
}

#[test]
fn a_good_scene_parses_with_defaults_filled() {
    let s = parse(GOOD, &[]).expect("valid").scene;
    assert_eq!(s.geometry.boxes.len(), 1);
    assert_eq!(s.boundary.ambient_K, 300.0);
    assert_eq!(s.discretization.gamma_lme, 1.2);
    assert_eq!(s.laser.as_ref().map(|l| l.source), Some(SourceModel::Gusarov));
}

#[test]
fn misspelled_key_is_named_with_its_path() {
    let e = err(&GOOD.replace("power_W = 22.0", "powr_W = 22.0"), &[]);
    assert_eq!(e.path, "laser.powr_W");
    assert!(e.reason.starts_with("unknown key"), "{e}");
}

#[test]
fn misspelled_key_in_array_of_tables_is_named() {
    let e = err(&GOOD.replace("radius_m = 2.5e-5", "radius = 2.5e-5"), &[]);
    assert_eq!(e.path, "geometry.sphere.0.radius");
}

#[test]
fn negative_laser_power_is_rejected_with_unit() {
    let e = err(GOOD, &["laser.power_W=-5"]);
    assert_eq!(e.path, "laser.power_W");
    assert_eq!(e.reason, "must be >= 0 W, got -5 W");
}

#[test]
fn missing_required_section_is_named() {
    let text = GOOD.replace("[material]\nlibrary = \"ss316l\"\n", "");
    let e = err(&text, &[]);
    assert_eq!(e.path, "material");
    assert_eq!(e.reason, "missing required section");
}

#[test]
fn missing_required_key_is_named() {
    let e = err(&GOOD.replace("dt_s = 1e-8\n", ""), &[]);
    assert_eq!(e.path, "time.dt_s");
    assert_eq!(e.reason, "missing required key");
}

#[test]
fn wrong_type_is_reported_at_the_key() {
    let e = err(&GOOD.replace("end_s = 1e-5", "end_s = \"soon\""), &[]);
    assert_eq!(e.path, "time.end_s");
    assert!(e.reason.contains("invalid type"), "{e}");
}

#[test]
fn unknown_body_in_boundary_is_rejected() {
    let e = err(&GOOD.replace("bodies = [\"plate\", \"p1\"]", "bodies = [\"plate\", \"p9\"]"), &[]);
    assert_eq!(e.path, "boundary.robin.0.bodies.1");
    assert!(e.reason.contains("no body named `p9`"), "{e}");
}

#[test]
fn absorptivity_must_match_the_source_model() {
    let e = err(GOOD, &["laser.absorptivity=0.5"]);
    assert_eq!(e.path, "laser.absorptivity");
    let e = err(GOOD, &["laser.source=beer-lambert"]);
    assert_eq!(e.path, "laser.absorptivity");
    assert!(e.reason.starts_with("missing"));
    let e = err(GOOD, &["laser.source=beer-lambert", "laser.absorptivity=1.5"]);
    assert_eq!(e.reason, "must be in [0, 1] (fraction), got 1.5");
}

#[test]
fn unknown_enum_value_is_reported() {
    let e = err(GOOD, &["laser.source=lamp"]);
    assert_eq!(e.path, "laser.source");
    assert!(e.reason.contains("unknown variant `lamp`"), "{e}");
}

#[test]
fn overrides_reach_arrays_of_tables_and_are_validated() {
    let s = parse(GOOD, &["geometry.sphere.0.radius_m=3e-5".into()]).unwrap().scene;
    assert_eq!(s.geometry.spheres[0].radius_m, 3e-5);
    let e = err(GOOD, &["geometry.sphere.0.radius_m=0"]);
    assert_eq!(e.path, "geometry.sphere.0.radius_m");
    let e = err(GOOD, &["geometry.sphere.4.radius_m=1"]);
    assert_eq!(e.path, "geometry.sphere.4");
    let e = err(GOOD, &["novalue"]);
    assert_eq!(e.path, "--set");
}

#[test]
fn overrides_resolve_into_the_stored_scene_text() {
    let l = parse(GOOD, &["time.dt_s=2e-8".into()]).unwrap();
    let again = parse(&l.resolved_toml, &[]).unwrap().scene;
    assert_eq!(again.time.dt_s, 2e-8);
}

#[test]
fn invalid_toml_is_a_file_error() {
    let e = err("[geometry\n", &[]);
    assert_eq!(e.path, "<file>");
    assert!(e.reason.starts_with("invalid TOML"));
}

#[test]
fn dt_longer_than_end_time_is_rejected() {
    let e = err(GOOD, &["time.dt_s=1"]);
    assert_eq!(e.path, "time.dt_s");
}

#[test]
fn every_shipped_scene_is_valid() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("jobs/scenes");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "toml") {
            load(&p, &[]).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            n += 1;
        }
    }
    assert!(n >= 1);
}

#[test]
fn mechanics_is_a_choice_with_its_own_table() {
    let s = parse(GOOD, &["physics.mechanics=\"off\"".into()]).unwrap().scene;
    assert_eq!(s.physics.mechanics, Mechanics::Off);
    assert_eq!(crate::model::Model::of(&s).dofs_per_node, 1);
    assert_eq!(parse(GOOD, &[]).unwrap().scene.physics.mechanics, Mechanics::Off);
    let e = err(GOOD, &["physics.mechanics=thermo-elastic"]);
    assert_eq!(e.path, "mechanics");
    assert!(e.reason.contains("needs a [mechanics] table"), "{e}");
    // The former boolean, in the file and by --set.
    for text in
        [format!("{GOOD}[physics]\nmechanics = true\n"), format!("{GOOD}[physics]\nmechanics = false\n")]
    {
        let e = err(&text, &[]);
        assert_eq!(e.path, "physics.mechanics");
        assert!(
            e.reason.contains("expected \"off\" | \"thermo-elastic\" | \"full\", got the boolean"),
            "{e}"
        );
    }
    let e = err(GOOD, &["physics.mechanics=true"]);
    assert_eq!(e.path, "physics.mechanics");
    assert!(e.reason.contains("\"off\" | \"thermo-elastic\""), "{e}");
    let e = err(GOOD, &["physics.mechanics=elastic"]);
    assert_eq!(e.path, "physics.mechanics");
    assert!(
        e.reason.contains("unknown variant `elastic`, expected one of `off`, `thermo-elastic`, `full`"),
        "{e}"
    );
    let e = err(GOOD, &["physics.mechanics=melt-pool"]);
    assert_eq!(e.path, "physics.mechanics");
    assert!(e.reason.contains("\"melt-pool\"") && e.reason.contains("not built yet"), "{e}");
}

/// `"full"` keeps the boundary keys of `[mechanics]` and takes the solid from the data file:
/// the thermo-elastic solid's keys and a constant material are refused, naming the key.
#[test]
fn the_full_model_takes_its_solid_from_the_data_file() {
    let full = thermo_elastic()
        .replace("mechanics = \"thermo-elastic\"", "mechanics = \"full\"")
        .replace("bulk_modulus_Pa = 130e6\nexpansion_1_K = 1.5e-5\n", "");
    let s = parse(&full, &[]).expect("valid").scene;
    assert_eq!(s.physics.mechanics, Mechanics::Full);
    assert_eq!(crate::model::Model::of(&s).dofs_per_node, 4);
    for key in MechanicsParams::SOLID_KEYS {
        let e = err(&full, &[&format!("mechanics.{key}=0.3")]);
        assert_eq!(e.path, format!("mechanics.{key}"));
        assert!(e.reason.contains("from the material data file"), "{e}");
    }
    let e = err(&full, &["physics.mechanics=\"thermo-elastic\""]);
    assert_eq!((e.path.as_str(), e.reason.as_str()), ("mechanics.bulk_modulus_Pa", "missing required key"));
    let e = err(GOOD, &["physics.mechanics=full"]);
    assert_eq!(e.path, "mechanics");
    assert!(e.reason.contains("physics.mechanics = \"full\" needs a [mechanics] table"), "{e}");
    let e = err(&full, &["heating.power_W=1", "heating.cooling_W=1"]);
    assert_eq!(e.path, "heating.cooling_W");
    assert!(e.reason.contains("needs heating.until_s"), "{e}");
    let e = err(GOOD, &["heating.power_W=1", "heating.until_s=1e-6", "heating.cooling_W=1"]);
    assert_eq!(e.path, "heating.cooling_W");
    assert!(e.reason.contains("thermo-mechanical runs only"), "{e}");
}

/// A thermo-elastic variant of GOOD: implicit, volumetric laser, plate bottom fixed.
fn thermo_elastic() -> String {
    format!(
        "{GOOD}[physics]\nmechanics = \"thermo-elastic\"\n[mechanics]\nbulk_modulus_Pa = 130e6\n\
         expansion_1_K = 1.5e-5\n[[mechanics.fixed]]\nbody = \"plate\"\nface = \"z-\"\n\
         [[mechanics.wall]]\nbody = \"p1\"\nnormal = [0.0, 0.0, 1.0]\n\
         [[diagnostics.probe]]\nname = \"a\"\nposition_m = [1e-5, 1e-5, 1e-5]\n\
         [[diagnostics.probe]]\nname = \"b\"\nposition_m = [2e-5, 1e-5, 1e-5]\n"
    )
    .replace("dt_s = 1e-8", "dt_s = 1e-8\nscheme = \"implicit\"")
}

#[test]
fn the_mechanics_table_is_checked_key_by_key() {
    let s = parse(&thermo_elastic(), &[]).expect("valid").scene;
    let m = s.mechanics.as_ref().unwrap();
    assert_eq!((m.poisson(), m.reference_temperature(), m.stabilization_N), (0.25, 300.0, 1e-8));
    assert!(m.inertia);
    assert_eq!(m.fixed[0].components, "xyz");
    assert_eq!(crate::model::Model::of(&s).dofs_per_node, 4);
    assert_eq!(m.walls[0].penalty_N_m, 3e6);
    assert_eq!(s.diagnostics.probes.len(), 2);
    let text = thermo_elastic();
    for (set, path, why) in [
        ("mechanics.bulk_modulus_Pa=0", "mechanics.bulk_modulus_Pa", "must be > 0"),
        ("mechanics.bulk_modulus_Pa=nan", "mechanics.bulk_modulus_Pa", "finite"),
        ("mechanics.poisson_ratio=0.5", "mechanics.poisson_ratio", "(-1, 0.5)"),
        ("mechanics.expansion_1_K=-1e-5", "mechanics.expansion_1_K", ">= 0"),
        ("mechanics.expansion_1_K=0.1", "mechanics.expansion_1_K", "at most 1e-3"),
        ("mechanics.stabilization_N=inf", "mechanics.stabilization_N", "finite"),
        ("mechanics.gravity_m_s2=[0,0,nan]", "mechanics.gravity_m_s2.2", "finite"),
        ("mechanics.fixed.0.body=\"nope\"", "mechanics.fixed.0.body", "no body named `nope`"),
        ("mechanics.fixed.0.face=\"w+\"", "mechanics.fixed.0.face", "not one of"),
        ("mechanics.fixed.0.components=\"xw\"", "mechanics.fixed.0.components", "combination of x, y, z"),
        ("time.scheme=\"explicit\"", "time.scheme", "implicit"),
        ("time.integrator=\"bdf2\"", "time.integrator", "thermal runs only"),
        ("laser.source=\"rays\";laser.rays.r_abs_m=5e-6", "laser.source", "not built yet"),
        ("physics.conduction=\"limited\"", "physics.conduction", "not built for thermo-elastic"),
        ("physics.mechanics=\"off\"", "mechanics", "needs physics.mechanics"),
        ("mechanics.wall.0.normal=[0,0,0]", "mechanics.wall.0.normal", "must not be zero"),
        ("mechanics.wall.0.penalty_N_m=-1", "mechanics.wall.0.penalty_N_m", "must be > 0"),
        ("mechanics.wall.0.body=\"q\"", "mechanics.wall.0.body", "no body named `q`"),
        ("diagnostics.probe.1.name=\"a\"", "diagnostics.probe.1.name", "used twice"),
        ("diagnostics.probe.0.name=\"a b\"", "diagnostics.probe.0.name", "letters, digits"),
        ("diagnostics.probe.0.position_m=[0,nan,0]", "diagnostics.probe.0.position_m.1", "finite"),
    ] {
        let sets: Vec<&str> = set.split(';').collect();
        let e = err(&text, &sets);
        assert_eq!(e.path, path, "{set}: {e}");
        assert!(e.reason.contains(why), "{set}: {e}");
    }
    let quasi = text
        .replace("[[mechanics.fixed]]\nbody = \"plate\"\nface = \"z-\"\n", "inertia = false\n")
        .replace("[[mechanics.wall]]\nbody = \"p1\"\nnormal = [0.0, 0.0, 1.0]\n", "");
    let e = err(&quasi, &[]);
    assert_eq!(e.path, "mechanics.inertia");
}

#[test]
fn the_old_surface_tension_key_is_refused_whatever_its_value() {
    for v in ["0", "1.7", "-1", "nan"] {
        let e = err(GOOD, &[&format!("physics.surface_tension_N_m={v}")]);
        assert_eq!(e.path, "physics.surface_tension_N_m", "{v}");
        assert!(e.reason.contains("[physics.surface_tension]"), "{e}");
    }
}

#[test]
fn surface_tension_needs_mechanics_and_a_positive_gamma() {
    // GOOD is a thermal scene: the load of the mechanics is refused there.
    let e = err(GOOD, &["physics.surface_tension.gamma_N_m=1.7"]);
    assert_eq!(e.path, "physics.surface_tension");
    assert!(e.reason.contains("physics.mechanics"), "{e}");
    // On a thermo-elastic scene it parses, and is a term of the model.
    let te = thermo_elastic();
    let s = parse(&te, &["physics.surface_tension.gamma_N_m=1.7".to_string()]).expect("valid").scene;
    assert_eq!(s.physics.surface_tension.as_ref().unwrap().gamma_N_m, Some(1.7));
    assert!(crate::model::Model::of(&s).terms.contains(&crate::model::Term::SurfaceTension));
    for (set, key) in [
        ("physics.surface_tension.gamma_N_m=-1", "physics.surface_tension.gamma_N_m"),
        ("physics.surface_tension.ramp_s=-1e-6", "physics.surface_tension.ramp_s"),
        (
            "physics.surface_tension.geometry.csf_gamma_N_m=1.7",
            "physics.surface_tension.geometry.csf_gamma_N_m",
        ),
        (
            "physics.surface_tension.geometry.surface_level=2",
            "physics.surface_tension.geometry.surface_level",
        ),
        ("physics.surface_tension.geometry.gradient=\"seed\"", "physics.surface_tension.geometry.delta"),
    ] {
        let set = if key.ends_with(".delta") {
            vec![set, "physics.surface_tension.geometry.delta=\"band\""]
        } else {
            vec![set]
        };
        let e = err(&te, &set);
        assert_eq!(e.path, key, "{set:?}: {e}");
    }
}

#[test]
fn thermal_off_is_refused() {
    let e = err(GOOD, &["physics.thermal=false"]);
    assert_eq!(e.path, "physics.thermal");
    assert!(e.reason.contains("nothing to solve"), "{e}");
    assert!(parse(GOOD, &["physics.thermal=true".into()]).is_ok());
}

/// Every floating-point key of the schema, set to NaN, +∞ and −∞ by `--set`, is refused at
/// its own path. `{}` is replaced by the value; the other entries make the table complete.
#[test]
fn every_float_key_must_be_finite() {
    let powder = |k: &str, v: &str| {
        let mut s = vec![
            "geometry.powder.count=3".to_owned(),
            "geometry.powder.diameter_min_m=1e-5".into(),
            "geometry.powder.diameter_max_m=2e-5".into(),
            "geometry.powder.region_min_m=[0, 0]".into(),
            "geometry.powder.region_max_m=[1e-4, 1e-4]".into(),
        ];
        s.push(format!("geometry.powder.{k}={v}"));
        s
    };
    let cases: &[(&[&str], &str)] = &[
        (&["geometry.edge_length_m={}"], "geometry.edge_length_m"),
        (&["geometry.box.0.min_m=[{}, 0, 0]"], "geometry.box.0.min_m.0"),
        (&["geometry.box.0.max_m=[1e-4, {}, 2e-5]"], "geometry.box.0.max_m.1"),
        (&["geometry.box.0.edge_length_m={}"], "geometry.box.0.edge_length_m"),
        (&["geometry.box.0.jitter={}"], "geometry.box.0.jitter"),
        (&["geometry.sphere.0.center_m=[0, 0, {}]"], "geometry.sphere.0.center_m.2"),
        (&["geometry.sphere.0.radius_m={}"], "geometry.sphere.0.radius_m"),
        (&["geometry.sphere.0.edge_length_m={}"], "geometry.sphere.0.edge_length_m"),
        (
            &["geometry.mesh=[{name = \"m\", file = \"m.msh\", scale_to_m = {}}]"],
            "geometry.mesh.0.scale_to_m",
        ),
        (&["discretization.alpha_ext={}"], "discretization.alpha_ext"),
        (&["discretization.c_enla={}"], "discretization.c_enla"),
        (&["discretization.gamma_lme={}"], "discretization.gamma_lme"),
        (&["material.initial_temperature_K={}"], "material.initial_temperature_K"),
        (&["laser.power_W={}"], "laser.power_W"),
        (&["laser.radius_m={}"], "laser.radius_m"),
        (&["laser.source=beer-lambert", "laser.absorptivity={}"], "laser.absorptivity"),
        (&["laser.pulse.period_s={}", "laser.pulse.duty=0.5"], "laser.pulse.period_s"),
        (&["laser.pulse.period_s=1e-5", "laser.pulse.duty={}"], "laser.pulse.duty"),
        (&["laser.track=[{from_m = [0, {}], to_m = [1e-4, 0], speed_m_s = 1}]"], "laser.track.0.from_m.1"),
        (&["laser.track=[{from_m = [0, 0], to_m = [{}, 0], speed_m_s = 1}]"], "laser.track.0.to_m.0"),
        (&["laser.track=[{from_m = [0, 0], to_m = [1e-4, 0], speed_m_s = {}}]"], "laser.track.0.speed_m_s"),
        (&["laser.spot_m=[{}, 5e-5]"], "laser.spot_m.0"),
        (&["laser.off_after_s={}"], "laser.off_after_s"),
        (&["laser.layer_thickness_m={}"], "laser.layer_thickness_m"),
        (&["laser.beer_lambert.extinction_per_m={}"], "laser.beer_lambert.extinction_per_m"),
        (&["laser.beer_lambert.depth_m={}"], "laser.beer_lambert.depth_m"),
        (&["laser.gusarov.optical_thickness={}"], "laser.gusarov.optical_thickness"),
        (&["laser.gusarov.hemispherical_reflectivity={}"], "laser.gusarov.hemispherical_reflectivity"),
        (&["laser.gusarov.bed_depth_m={}"], "laser.gusarov.bed_depth_m"),
        (&["laser.source=rays", "laser.rays.r_abs_m={}"], "laser.rays.r_abs_m"),
        (&["laser.source=rays", "laser.rays.r_abs_m=8e-6", "laser.rays.cfl={}"], "laser.rays.cfl"),
        (
            &["laser.source=rays", "laser.rays.r_abs_m=8e-6", "laser.rays.direction=[0, {}, -1]"],
            "laser.rays.direction",
        ),
        (&["heating.power_W={}"], "heating.power_W"),
        (&["heating.power_W=1", "heating.until_s={}"], "heating.until_s"),
        (&["boundary.ambient_K={}"], "boundary.ambient_K"),
        (&["boundary.robin.0.alpha_W_m2K={}"], "boundary.robin.0.alpha_W_m2K"),
        (&["boundary.fixed=[{body = \"plate\", temperature_K = {}}]"], "boundary.fixed.0.temperature_K"),
        (&["time.end_s={}"], "time.end_s"),
        (&["solver.newton.rtol={}"], "solver.newton.rtol"),
        (&["solver.newton.energy_rtol={}"], "solver.newton.energy_rtol"),
        (&["solver.newton.ksp_rtol={}"], "solver.newton.ksp_rtol"),
        (&["time.dt_s={}"], "time.dt_s"),
        (&["output.fields_every_s={}"], "output.fields_every_s"),
        (&["output.checkpoint_every_s={}"], "output.checkpoint_every_s"),
        (&["output.checkpoint_wall_s={}"], "output.checkpoint_wall_s"),
        (&["output.progress_every_s={}"], "output.progress_every_s"),
        (
            &["diagnostics.gap_box_min_m=[0, {}, 0]", "diagnostics.gap_box_max_m=[1, 1, 1]"],
            "diagnostics.gap_box_min_m.1",
        ),
        (
            &["diagnostics.gap_box_min_m=[0, 0, 0]", "diagnostics.gap_box_max_m=[1, 1, {}]"],
            "diagnostics.gap_box_max_m.2",
        ),
    ];
    let powder_cases = [
        ("diameter_min_m", "geometry.powder.diameter_min_m"),
        ("diameter_max_m", "geometry.powder.diameter_max_m"),
        ("region_min_m", "geometry.powder.region_min_m.1"),
        ("region_max_m", "geometry.powder.region_max_m.1"),
        ("edge_length_m", "geometry.powder.edge_length_m"),
    ];
    for (v, shown) in [("nan", "NaN"), ("inf", "inf"), ("-inf", "-inf")] {
        let mut all: Vec<(Vec<String>, &str)> = cases
            .iter()
            .map(|(set, path)| (set.iter().map(|s| s.replace("{}", v)).collect(), *path))
            .collect();
        for (k, path) in powder_cases {
            let value = if k.starts_with("region") { format!("[1e-4, {v}]") } else { v.to_owned() };
            all.push((powder(k, &value), path));
        }
        for (set, path) in all {
            let e = parse(GOOD, &set).expect_err(&format!("{set:?} should be rejected"));
            assert_eq!(e.path, path, "{set:?}: {e}");
            assert!(e.reason.contains(shown), "{set:?}: the reason should show {shown}: {e}");
        }
    }
}

/// TOML spells the non-finite floats `nan` and `inf` literally; they are refused like `--set`.
#[test]
fn non_finite_literals_in_the_file_are_refused() {
    let laser =
        |extra: &str| GOOD.replace("spot_m = [5e-5, 5e-5]\n", &format!("spot_m = [5e-5, 5e-5]\n{extra}"));
    let e = err(&laser("layer_thickness_m = nan\n"), &[]);
    assert_eq!(e.path, "laser.layer_thickness_m");
    let e = err(&format!("{GOOD}[laser.beer_lambert]\ndepth_m = inf\n"), &[]);
    assert_eq!(e.path, "laser.beer_lambert.depth_m");
    let e = err(&format!("{GOOD}[laser.beer_lambert]\nextinction_per_m = -nan\n"), &[]);
    assert_eq!(e.path, "laser.beer_lambert.extinction_per_m");
    let e = err(&GOOD.replace("radius_m = 2.5e-5", "radius_m = +inf"), &[]);
    assert_eq!(e.path, "geometry.sphere.0.radius_m");
    assert_eq!(e.reason, "must be a finite number of m, got inf");
}

#[test]
fn gusarov_and_beer_lambert_ranges() {
    let e = err(GOOD, &["laser.gusarov.hemispherical_reflectivity=1"]);
    assert_eq!(e.path, "laser.gusarov.hemispherical_reflectivity");
    assert_eq!(e.reason, "must be in [0, 1) (fraction), got 1");
    let e = err(GOOD, &["laser.gusarov.optical_thickness=0"]);
    assert_eq!(e.path, "laser.gusarov.optical_thickness");
    let e = err(GOOD, &["laser.beer_lambert.extinction_per_m=-1"]);
    assert_eq!(e.path, "laser.beer_lambert.extinction_per_m");
    let e = err(GOOD, &["laser.beer_lambert.depth_m=0"]);
    assert_eq!(e.path, "laser.beer_lambert.depth_m");
    let e = err(GOOD, &["laser.layer_thickness_m=0"]);
    assert_eq!(e.path, "laser.layer_thickness_m");
    assert!(parse(GOOD, &["laser.beer_lambert.extinction_per_m=0".into()]).is_ok());
}

/// An edge longer than the body it meshes gives a few corner nodes, not a cloud: refused at
/// the key the value came from (plate: largest side 100 µm; p1: diameter 50 µm).
#[test]
fn edge_length_must_not_exceed_the_body() {
    let e = err(GOOD, &["geometry.edge_length_m=1.0"]);
    assert_eq!(e.path, "geometry.edge_length_m");
    assert!(e.reason.contains("exceeds the largest side of box `plate` (0.0001 m)"), "{e}");
    let e = err(GOOD, &["geometry.edge_length_m=6e-5"]);
    assert_eq!(e.path, "geometry.edge_length_m");
    assert!(e.reason.contains("the diameter of sphere `p1` (0.00005 m)"), "{e}");
    assert!(e.reason.contains("or give the body its own edge_length_m"), "{e}");
    let e = err(GOOD, &["geometry.sphere.0.edge_length_m=6e-5"]);
    assert_eq!(e.path, "geometry.sphere.0.edge_length_m");
    let e = err(GOOD, &["geometry.box.0.edge_length_m=2e-4"]);
    assert_eq!(e.path, "geometry.box.0.edge_length_m");
    // The body's own edge wins over the default; an edge equal to the extent is allowed.
    assert!(parse(
        GOOD,
        &[
            "geometry.edge_length_m=1".into(),
            "geometry.box.0.edge_length_m=1e-4".into(),
            "geometry.sphere.0.edge_length_m=5e-5".into()
        ]
    )
    .is_ok());
}

#[test]
fn powder_bed_cross_checks() {
    let bed = |extra: &[&str]| {
        let mut s: Vec<String> = [
            "geometry.powder.count=3",
            "geometry.powder.diameter_min_m=1e-5",
            "geometry.powder.diameter_max_m=2e-5",
            "geometry.powder.region_min_m=[0, 0]",
            "geometry.powder.region_max_m=[1e-4, 1e-4]",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        s.extend(extra.iter().map(|s| s.to_string()));
        s
    };
    assert!(parse(GOOD, &bed(&[])).is_ok());
    let e = parse(GOOD, &bed(&["geometry.powder.edge_length_m=1.5e-5"])).unwrap_err();
    assert_eq!(e.path, "geometry.powder.edge_length_m");
    assert!(e.reason.contains("smallest particle diameter"), "{e}");
    let e = parse(GOOD, &bed(&["geometry.edge_length_m=1.5e-5"])).unwrap_err();
    assert_eq!(e.path, "geometry.edge_length_m");
    let e = parse(GOOD, &bed(&["geometry.powder.region_max_m=[1e-4, 2e-5]"])).unwrap_err();
    assert_eq!(e.path, "geometry.powder.region_max_m.1");
    assert!(e.reason.contains("by more than diameter_max_m"), "{e}");
    let e = parse(GOOD, &bed(&["geometry.powder.diameter_max_m=5e-6"])).unwrap_err();
    assert_eq!(e.path, "geometry.powder.diameter_max_m");
}

#[test]
fn stack_test_needs_hdf5_rows() {
    let e = err(GOOD, &["stack_test.unknowns=100", "stack_test.hdf5_rows=0"]);
    assert_eq!(e.path, "stack_test.hdf5_rows");
}

/// Newton's tolerances and limits are range-checked; the defaults are those of the
/// full-step thermal Newton.
#[test]
fn newton_keys_are_range_checked() {
    let s = parse(GOOD, &[]).unwrap().scene;
    let n = &s.solver.newton;
    assert_eq!((n.rtol, n.energy_rtol, n.max_iterations, n.max_dt_cuts), (1e-13, 0.0, 30, 12));
    assert_eq!(n.line_search, LineSearch::None);
    assert_eq!(s.time.max_substeps, 10_000);
    let s = parse(GOOD, &["solver.newton.line_search=\"backtrack\"".into()]).unwrap().scene;
    assert_eq!(s.solver.newton.line_search, LineSearch::Backtrack);
    assert_eq!((n.reuse_preconditioner, n.linear_steps), (PcReuse::Never, LinearSteps::Reuse));
    for (v, want) in [
        ("false", PcReuse::Never),
        ("true", PcReuse::Step),
        ("\"step\"", PcReuse::Step),
        ("\"run\"", PcReuse::Run),
    ] {
        let s = parse(GOOD, &[format!("solver.newton.reuse_preconditioner={v}")]).unwrap().scene;
        assert_eq!(s.solver.newton.reuse_preconditioner, want, "{v}");
    }
    assert_eq!(s.time.integrator, Integrator::BackwardEuler);
    let implicit = ["time.scheme=\"implicit\"".to_owned(), "time.integrator=\"bdf2\"".to_owned()];
    assert_eq!(parse(GOOD, &implicit).unwrap().scene.time.integrator, Integrator::Bdf2);
    let e = parse(GOOD, &["time.integrator=\"bdf2\"".into()]).expect_err("bdf2 explicit");
    assert_eq!(e.path, "time.integrator", "{e}");
    assert!(e.to_string().contains("time.scheme = \"implicit\""), "{e}");
    let e = parse(GOOD, &["time.integrator=\"crank-nicolson\"".into()]).expect_err("unknown integrator");
    assert!(e.to_string().contains("time.integrator"), "{e}");
    let s = parse(GOOD, &["solver.newton.linear_steps=\"reassemble\"".into()]).unwrap().scene;
    assert_eq!(s.solver.newton.linear_steps, LinearSteps::Reassemble);
    for (set, path) in [
        ("solver.newton.rtol=0", "solver.newton.rtol"),
        ("solver.newton.rtol=1", "solver.newton.rtol"),
        ("solver.newton.ksp_rtol=-1e-8", "solver.newton.ksp_rtol"),
        ("solver.newton.energy_rtol=1.5", "solver.newton.energy_rtol"),
        ("solver.newton.max_iterations=0", "solver.newton.max_iterations"),
        ("solver.newton.ksp_max_iterations=0", "solver.newton.ksp_max_iterations"),
        ("time.max_substeps=0", "time.max_substeps"),
        ("solver.newton.line_search=\"armijo\"", "solver.newton.line_search"),
        ("solver.newton.reuse_preconditioner=\"always\"", "solver.newton.reuse_preconditioner"),
        ("solver.newton.reuse_preconditioner=1", "solver.newton.reuse_preconditioner"),
        ("solver.newton.linear_steps=\"once\"", "solver.newton.linear_steps"),
    ] {
        let e = parse(GOOD, &[set.to_owned()]).expect_err(set);
        assert_eq!(e.path, path, "{set}: {e}");
    }
}

#[test]
fn conduction_defaults_to_limited_in_implicit_thermal_runs() {
    let implicit = ["time.scheme=\"implicit\"".to_owned()];
    let s = parse(GOOD, &implicit).expect("valid").scene;
    assert_eq!(s.physics.conduction, None);
    assert_eq!(s.physics.conduction_form(s.time.scheme), ConductionForm::Limited);
    let e = parse(GOOD, &[]).expect("valid").scene;
    assert_eq!(e.time.scheme, Scheme::Explicit);
    assert_eq!(e.physics.conduction_form(e.time.scheme), ConductionForm::Galerkin);
    let el = parse(GOOD, &["physics.conduction=\"limited\"".into()]).expect("valid").scene;
    assert_eq!(el.physics.conduction_form(el.time.scheme), ConductionForm::Limited);
    let g =
        parse(GOOD, &[implicit[0].clone(), "physics.conduction=\"galerkin\"".into()]).expect("valid").scene;
    assert_eq!(g.physics.conduction_form(g.time.scheme), ConductionForm::Galerkin);
    let tm = parse(&thermo_elastic(), &[]).expect("valid").scene;
    assert_eq!(tm.physics.conduction_form(tm.time.scheme), ConductionForm::Galerkin);
    // The stored scene (checkpoints, summary.json) keeps an absent key absent, so a restart
    // resolves the same default; an explicit choice is kept.
    assert!(!toml::to_string(&s).unwrap().contains("conduction"));
    assert!(toml::to_string(&g).unwrap().contains("conduction = \"galerkin\""));
}

/// GOOD without its fixed spot and with a hatch over the plate given by `--set`.
fn hatched(extra: &[&str]) -> Result<LoadedScene, SceneError> {
    let text = GOOD.replace("spot_m = [5e-5, 5e-5]\n", "");
    let mut set: Vec<String> = [
        "laser.hatch.region_min_m=[1e-5, 1e-5]",
        "laser.hatch.region_max_m=[9e-5, 9e-5]",
        "laser.hatch.hatch_distance_m=2e-5",
        "laser.hatch.speed_m_s=1.0",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    set.extend(extra.iter().map(|s| s.to_string()));
    parse(&text, &set)
}

#[test]
fn a_hatch_parses_with_its_defaults() {
    let s = hatched(&[]).expect("valid").scene;
    let h = s.laser.as_ref().and_then(|l| l.hatch.as_ref()).expect("hatch");
    assert_eq!((h.angle_deg, h.rotation_deg, h.layer), (0.0, 0.0, 0));
    assert_eq!(h.pattern, crate::laser::HatchPattern::Serpentine);
    assert_eq!(h.contour, crate::laser::ContourOrder::None);
    assert_eq!(h.island_order, crate::laser::IslandOrder::Checkerboard);
    assert_eq!((h.jump_speed_m_s, h.jump_idle_s, h.island_m, h.seed), (None, 0.0, None, None));
    let s = hatched(&[
        "laser.hatch.pattern=unidirectional",
        "laser.hatch.contour=last",
        "laser.hatch.island_order=shuffled",
    ])
    .expect("valid")
    .scene;
    let h = s.laser.as_ref().and_then(|l| l.hatch.as_ref()).unwrap();
    assert_eq!(h.pattern, crate::laser::HatchPattern::Unidirectional);
}

#[test]
fn hatch_keys_are_range_checked_at_their_path() {
    let cases: &[(&[&str], &str)] = &[
        (&["laser.hatch.hatch_distance_m=0"], "laser.hatch.hatch_distance_m"),
        (&["laser.hatch.hatch_distance_m=nan"], "laser.hatch.hatch_distance_m"),
        (&["laser.hatch.hatch_distance_m=1e-12"], "laser.hatch.hatch_distance_m"),
        (&["laser.hatch.speed_m_s=-1"], "laser.hatch.speed_m_s"),
        (&["laser.hatch.angle_deg=inf"], "laser.hatch.angle_deg"),
        (&["laser.hatch.rotation_deg=nan"], "laser.hatch.rotation_deg"),
        (&["laser.hatch.region_max_m=[9e-5, 1e-5]"], "laser.hatch.region_max_m.1"),
        (&["laser.hatch.region_min_m=[-inf, 0]"], "laser.hatch.region_min_m.0"),
        (&["laser.hatch.jump_speed_m_s=0"], "laser.hatch.jump_speed_m_s"),
        (&["laser.hatch.jump_idle_s=-1e-6"], "laser.hatch.jump_idle_s"),
        (&["laser.hatch.contour_offset_m=4e-5"], "laser.hatch.contour_offset_m"),
        (&["laser.hatch.contour_speed_m_s=0"], "laser.hatch.contour_speed_m_s"),
        (&["laser.hatch.island_m=-1e-5"], "laser.hatch.island_m"),
        (&["laser.hatch.layer=-1"], "laser.hatch.layer"),
        (&["laser.hatch.pattern=zigzag"], "laser.hatch.pattern"),
        (&["laser.hatch.hatch_angle=3"], "laser.hatch.hatch_angle"),
        (&["laser.track=[{from_m = [0, 0], to_m = [1e-4, 0], speed_m_s = 1}]"], "laser.hatch"),
        (&["laser.spot_m=[0, 0]"], "laser.spot_m"),
        (
            &["laser.track=[{from_m = [0, 0], to_m = [1e-4, 0], speed_m_s = 1, idle_before_s = -1}]"],
            "laser.track.0.idle_before_s",
        ),
    ];
    for (set, path) in cases {
        let e = hatched(set).expect_err(&format!("{set:?} should be rejected"));
        assert_eq!(e.path, *path, "{set:?}: {e}");
    }
    let e = hatched(&["laser.hatch.speed_m_s=-1"]).unwrap_err();
    assert_eq!(e.reason, "must be > 0 m/s, got -1 m/s");
    let e = hatched(&["laser.hatch.angle_deg=inf"]).unwrap_err();
    assert_eq!(e.reason, "must be a finite number of deg, got inf");
}

/// GOOD with two beams instead of the laser table's own spot.
fn two_beams(extra: &[&str]) -> Result<LoadedScene, SceneError> {
    let text = GOOD.replace("spot_m = [5e-5, 5e-5]\n", "")
        + r#"
[[laser.beam]]
spot_m = [2e-5, 2e-5]
[[laser.beam]]
power_W = 40.0
[laser.beam.pulse]
period_s = 1e-5
duty = 0.5
[[laser.beam.track]]
from_m = [1e-5, 8e-5]
to_m = [9e-5, 8e-5]
speed_m_s = 1.0
"#;
    parse(&text, &extra.iter().map(|s| s.to_string()).collect::<Vec<_>>())
}

#[test]
fn beams_inherit_power_pulse_and_switch_off_from_the_laser_table() {
    let s = two_beams(&["laser.off_after_s=1e-5"]).expect("valid").scene;
    let l = s.laser.as_ref().unwrap();
    let v = l.beam_views();
    assert_eq!(v.len(), 2);
    assert_eq!((v[0].power_W, v[1].power_W), (22.0, 40.0));
    assert!(v[0].pulse.is_none() && v[1].pulse.is_some_and(|p| p.duty == 0.5));
    assert_eq!((v[0].spot_m, v[1].tracks.len()), (Some([2e-5, 2e-5]), 1));
    assert_eq!((v[0].off_after_s, v[1].off_after_s), (Some(1e-5), Some(1e-5)));
    assert!(!l.is_dark());
    // Without beams, the one view is the table.
    let s = parse(GOOD, &[]).unwrap().scene;
    let v = s.laser.as_ref().unwrap().beam_views();
    assert_eq!((v.len(), v[0].power_W, v[0].spot_m), (1, 22.0, Some([5e-5, 5e-5])));
}

#[test]
fn beam_keys_are_checked_at_their_path() {
    let cases: &[(&[&str], &str)] = &[
        (&["laser.beam.1.power_W=-1"], "laser.beam.1.power_W"),
        (&["laser.beam.1.pulse.duty=0"], "laser.beam.1.pulse.duty"),
        (&["laser.beam.1.pulse.period_s=nan"], "laser.beam.1.pulse.period_s"),
        (&["laser.beam.1.track.0.speed_m_s=0"], "laser.beam.1.track.0.speed_m_s"),
        (&["laser.beam.0.spot_m=[nan, 0]"], "laser.beam.0.spot_m.0"),
        (&["laser.beam.0.off_after_s=-1"], "laser.beam.0.off_after_s"),
        (&["laser.beam.1.spot_m=[0, 0]"], "laser.beam.1.spot_m"),
        (&["laser.beam.0.spotm=[0, 0]"], "laser.beam.0.spotm"),
        (
            &[
                "laser.beam.0.hatch.region_min_m=[0, 0]",
                "laser.beam.0.hatch.region_max_m=[1e-4, 1e-4]",
                "laser.beam.0.hatch.hatch_distance_m=0",
                "laser.beam.0.hatch.speed_m_s=1",
            ],
            "laser.beam.0.hatch.hatch_distance_m",
        ),
        (
            &[
                "laser.beam.0.hatch.region_min_m=[0, 0]",
                "laser.beam.0.hatch.region_max_m=[1e-4, 1e-4]",
                "laser.beam.0.hatch.hatch_distance_m=1e-5",
                "laser.beam.0.hatch.speed_m_s=1",
            ],
            "laser.beam.0.spot_m",
        ),
        (&["laser.spot_m=[0, 0]"], "laser.spot_m"),
        (&["laser.track=[{from_m = [0, 0], to_m = [1e-4, 0], speed_m_s = 1}]"], "laser.track"),
        (&["laser.source=rays", "laser.rays.r_abs_m=8e-6"], "laser.beam"),
    ];
    for (set, path) in cases {
        let e = two_beams(set).expect_err(&format!("{set:?} should be rejected"));
        assert_eq!(e.path, *path, "{set:?}: {e}");
    }
    let e = parse(&(GOOD.replace("spot_m = [5e-5, 5e-5]\n", "") + "[[laser.beam]]\npower_W = 1.0\n"), &[])
        .unwrap_err();
    assert_eq!(e.path, "laser.beam.0.spot_m");
}

#[test]
fn surface_diagnostics_parse_with_defaults_and_bad_values_name_their_key() {
    let text = format!("{GOOD}[diagnostics.surface]\ncurvature = \"divergence\"\n");
    let s = parse(&text, &[]).expect("valid").scene;
    let p = s.diagnostics.surface.expect("the table turns the diagnostics on");
    assert_eq!(p.curvature, crate::physics::surface::CurvatureMethod::Divergence);
    assert_eq!(p.smoothing_passes, crate::physics::surface::SurfaceParams::default().smoothing_passes);
    assert!(parse(GOOD, &[]).unwrap().scene.diagnostics.surface.is_none());
    for (set, path, reason) in [
        ("diagnostics.surface.surface_level=1.5", "diagnostics.surface.surface_level", "(0, 1)"),
        ("diagnostics.surface.cutoff_c_m=-1e-7", "diagnostics.surface.cutoff_c_m", "[0, ∞)"),
        ("diagnostics.surface.radius_factor=0.0", "diagnostics.surface.radius_factor", "(0, ∞)"),
        ("diagnostics.surface.csf_gamma_N_m=-1.7", "diagnostics.surface.csf_gamma_N_m", "(0, ∞)"),
    ] {
        let e = err(&text, &[set]);
        assert_eq!(e.path, path, "{e}");
        assert!(e.reason.contains(reason), "{e}");
    }
    let e = err(&text.replace("curvature = \"divergence\"", "curvature = \"gauss\""), &[]);
    assert!(e.path.starts_with("diagnostics.surface"), "{e}");
    let e = err(&text.replace("curvature = \"divergence\"", "cut_off = 1.0"), &[]);
    assert_eq!(e.path, "diagnostics.surface.cut_off", "{e}");
}

#[test]
fn surface_diagnostics_are_refused_on_thermo_mechanical_runs() {
    let e = err(&format!("{}[diagnostics.surface]\n", thermo_elastic()), &[]);
    assert_eq!(e.path, "diagnostics.surface", "{e}");
    assert!(e.reason.contains("thermal runs only"), "{e}");
}
