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
fn mechanics_is_a_choice_and_only_off_is_built() {
    let s = parse(GOOD, &["physics.mechanics=\"off\"".into()]).unwrap().scene;
    assert_eq!(s.physics.mechanics, Mechanics::Off);
    assert_eq!(crate::model::Model::of(&s).dofs_per_node, 1);
    assert_eq!(parse(GOOD, &[]).unwrap().scene.physics.mechanics, Mechanics::Off);
    let e = err(GOOD, &["physics.mechanics=thermo-elastic"]);
    assert_eq!(e.path, "physics.mechanics");
    assert!(e.reason.contains("\"thermo-elastic\" is not built yet"), "{e}");
    // The former boolean, in the file and by --set.
    for text in
        [format!("{GOOD}[physics]\nmechanics = true\n"), format!("{GOOD}[physics]\nmechanics = false\n")]
    {
        let e = err(&text, &[]);
        assert_eq!(e.path, "physics.mechanics");
        assert!(e.reason.contains("expected \"off\" | \"thermo-elastic\", got the boolean"), "{e}");
    }
    let e = err(GOOD, &["physics.mechanics=true"]);
    assert_eq!(e.path, "physics.mechanics");
    assert!(e.reason.contains("\"off\" | \"thermo-elastic\""), "{e}");
    let e = err(GOOD, &["physics.mechanics=elastic"]);
    assert_eq!(e.path, "physics.mechanics");
    assert!(e.reason.contains("unknown variant `elastic`, expected `off` or `thermo-elastic`"), "{e}");
}

#[test]
fn surface_tension_is_refused_whatever_its_value() {
    for v in ["0", "1.7", "-1", "nan"] {
        let e = err(GOOD, &[&format!("physics.surface_tension_N_m={v}")]);
        assert_eq!(e.path, "physics.surface_tension_N_m", "{v}");
        assert!(e.reason.contains("not built yet"), "{e}");
    }
}

#[test]
fn thermal_off_is_refused() {
    let e = err(GOOD, &["physics.thermal=false"]);
    assert_eq!(e.path, "physics.thermal");
    assert!(e.reason.contains("nothing to solve"), "{e}");
    assert!(parse(GOOD, &["physics.thermal=true".into()]).is_ok());
}
