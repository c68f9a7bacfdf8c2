//! Range checks of every scene value; each error names the key and the unit.

use super::schema::*;
use super::SceneError;

type R = Result<(), SceneError>;

fn finite(path: &str, v: f64, unit: &str) -> R {
    if v.is_finite() {
        Ok(())
    } else {
        Err(SceneError::new(path, format!("must be a finite number of {unit}, got {v}")))
    }
}

fn positive(path: &str, v: f64, unit: &str) -> R {
    finite(path, v, unit)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(SceneError::new(path, format!("must be > 0 {unit}, got {v} {unit}")))
    }
}

fn non_negative(path: &str, v: f64, unit: &str) -> R {
    finite(path, v, unit)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(SceneError::new(path, format!("must be >= 0 {unit}, got {v} {unit}")))
    }
}

fn in_range(path: &str, v: f64, lo: f64, hi: f64, unit: &str) -> R {
    finite(path, v, unit)?;
    if v >= lo && v <= hi {
        Ok(())
    } else {
        Err(SceneError::new(path, format!("must be in [{lo}, {hi}] {unit}, got {v}")))
    }
}

fn all_finite(path: &str, v: &[f64], unit: &str) -> R {
    for (i, x) in v.iter().enumerate() {
        finite(&format!("{path}.{i}"), *x, unit)?;
    }
    Ok(())
}

impl Scene {
    /// Check every value; the first problem is returned with its key path.
    pub fn validate(&self) -> R {
        self.geometry.validate()?;
        let d = &self.discretization;
        in_range("discretization.alpha_ext", d.alpha_ext, 1.0, 10.0, "(dimensionless)")?;
        in_range("discretization.c_enla", d.c_enla, 1.0 + 1e-6, 3.0, "(dimensionless)")?;
        in_range("discretization.gamma_lme", d.gamma_lme, 0.05, 20.0, "(dimensionless)")?;
        self.material.validate()?;
        if let Some(l) = &self.laser {
            l.validate()?;
        }
        if let Some(h) = &self.heating {
            non_negative("heating.power_W", h.power_W, "W")?;
            if let Some(t) = h.until_s {
                non_negative("heating.until_s", t, "s")?;
            }
            if let Some(c) = h.cooling_W {
                non_negative("heating.cooling_W", c, "W")?;
                if h.until_s.is_none() {
                    return Err(SceneError::new(
                        "heating.cooling_W",
                        "needs heating.until_s (when cooling starts)",
                    ));
                }
                if !self.physics.mechanics.is_mechanical() {
                    return Err(SceneError::new(
                        "heating.cooling_W",
                        "is read by thermo-mechanical runs only so far (it would be ignored)",
                    ));
                }
            }
        }
        self.boundary.validate(&self.body_names())?;
        self.physics.validate()?;
        self.validate_mechanics()?;
        self.validate_probes()?;
        let t = &self.time;
        positive("time.end_s", t.end_s, "s")?;
        positive("time.dt_s", t.dt_s, "s")?;
        if t.dt_s > t.end_s {
            return Err(SceneError::new(
                "time.dt_s",
                format!("{} s is longer than time.end_s = {} s", t.dt_s, t.end_s),
            ));
        }
        if t.integrator == Integrator::Bdf2 {
            if t.scheme != Scheme::Implicit {
                return Err(SceneError::new(
                    "time.integrator",
                    "\"bdf2\" is an implicit integrator: it needs time.scheme = \"implicit\" (explicit \
                     steps are forward Euler (6.9))",
                ));
            }
            if self.physics.mechanics.is_mechanical() {
                return Err(SceneError::new(
                    "time.integrator",
                    "\"bdf2\" is built for thermal runs only: thermo-mechanical runs step backward \
                     Euler (set physics.mechanics = \"off\" or time.integrator = \"backward-euler\")",
                ));
            }
        }
        if t.max_substeps == 0 {
            return Err(SceneError::new("time.max_substeps", "must allow at least 1 substep, got 0"));
        }
        self.solver.newton.validate()?;
        if self.output.keep_checkpoints == 0 {
            return Err(SceneError::new("output.keep_checkpoints", "must keep at least 1 checkpoint"));
        }
        positive("output.progress_every_s", self.output.progress_every_s, "s")?;
        if self.output.rays && !self.laser.as_ref().is_some_and(|l| l.source == SourceModel::Rays) {
            return Err(SceneError::new("output.rays", "needs a ray-traced laser (laser.source = \"rays\")"));
        }
        for (key, v) in [
            ("output.fields_every_s", self.output.fields_every_s),
            ("output.checkpoint_every_s", self.output.checkpoint_every_s),
            ("output.checkpoint_wall_s", self.output.checkpoint_wall_s),
        ] {
            if let Some(v) = v {
                positive(key, v, "s")?;
            }
        }
        if let Some(t) = self.diagnostics.cooled_within_K {
            positive("diagnostics.cooled_within_K", t, "K")?;
        }
        if self.time.stop_when_cooled && self.diagnostics.cooled_within_K.is_none() {
            return Err(SceneError::new(
                "time.stop_when_cooled",
                "needs diagnostics.cooled_within_K (the tolerance that defines cooled)",
            ));
        }
        if let (Some(lo), Some(hi)) = (self.diagnostics.gap_box_min_m, self.diagnostics.gap_box_max_m) {
            all_finite("diagnostics.gap_box_min_m", &lo, "m")?;
            all_finite("diagnostics.gap_box_max_m", &hi, "m")?;
            for i in 0..3 {
                if hi[i] <= lo[i] {
                    return Err(SceneError::new(
                        format!("diagnostics.gap_box_max_m.{i}"),
                        "must exceed gap_box_min_m in every axis (m)",
                    ));
                }
            }
        } else if self.diagnostics.gap_box_min_m.is_some() != self.diagnostics.gap_box_max_m.is_some() {
            return Err(SceneError::new("diagnostics", "gap_box_min_m and gap_box_max_m go together"));
        }
        if let Some(sp) = &self.diagnostics.surface {
            sp.validate().map_err(surface_error)?;
            if self.physics.mechanics.is_mechanical() {
                return Err(SceneError::new(
                    "diagnostics.surface",
                    "not written by thermo-mechanical runs yet (thermal runs only): remove it",
                ));
            }
        }
        if let Some(s) = &self.stack_test {
            if s.unknowns < 2 {
                return Err(SceneError::new(
                    "stack_test.unknowns",
                    format!("must be >= 2, got {}", s.unknowns),
                ));
            }
            if s.hdf5_rows == 0 {
                return Err(SceneError::new("stack_test.hdf5_rows", "must be >= 1, got 0"));
            }
        }
        Ok(())
    }

    /// Names of all declared bodies, in declaration order.
    pub fn body_names(&self) -> Vec<String> {
        let g = &self.geometry;
        let mut v: Vec<String> = g.boxes.iter().map(|b| b.name.clone()).collect();
        v.extend(g.spheres.iter().map(|s| s.name.clone()));
        v.extend(g.meshes.iter().map(|m| m.name.clone()));
        if g.powder.is_some() || g.spheres_file.is_some() {
            v.push("powder".into());
        }
        v
    }
}

impl Geometry {
    fn validate(&self) -> R {
        if self.boxes.is_empty()
            && self.spheres.is_empty()
            && self.meshes.is_empty()
            && self.powder.is_none()
            && self.spheres_file.is_none()
        {
            return Err(SceneError::new("geometry", "declares no body (box, sphere, mesh or powder)"));
        }
        if let Some(f) = &self.spheres_file {
            if self.powder.is_some() {
                return Err(SceneError::new(
                    "geometry.spheres_file",
                    "cannot be combined with geometry.powder (both name their particles powder.N)",
                ));
            }
            if f.file.trim().is_empty() {
                return Err(SceneError::new("geometry.spheres_file.file", "must not be empty"));
            }
            // the smallest diameter is known once the file is read (set-up checks it)
            self.edge("geometry.spheres_file", f.edge_length_m, f64::INFINITY, "the file's spheres")?;
        }
        if let Some(h) = self.edge_length_m {
            positive("geometry.edge_length_m", h, "m")?;
        }
        let mut names = std::collections::BTreeSet::new();
        let mut check_name = |path: String, n: &str| -> R {
            if n.is_empty() {
                return Err(SceneError::new(path, "must not be empty"));
            }
            if !names.insert(n.to_owned()) {
                return Err(SceneError::new(path, format!("body name `{n}` is used twice")));
            }
            Ok(())
        };
        for (i, b) in self.boxes.iter().enumerate() {
            let p = format!("geometry.box.{i}");
            check_name(format!("{p}.name"), &b.name)?;
            all_finite(&format!("{p}.min_m"), &b.min_m, "m")?;
            all_finite(&format!("{p}.max_m"), &b.max_m, "m")?;
            for a in 0..3 {
                if b.max_m[a] <= b.min_m[a] {
                    return Err(SceneError::new(format!("{p}.max_m.{a}"), "must exceed min_m (m)"));
                }
            }
            let side = (0..3).map(|a| b.max_m[a] - b.min_m[a]).fold(0.0, f64::max);
            self.edge(&p, b.edge_length_m, side, &format!("the largest side of box `{}`", b.name))?;
            in_range(&format!("{p}.jitter"), b.jitter, 0.0, 0.45, "(fraction of the edge length)")?;
        }
        for (i, s) in self.spheres.iter().enumerate() {
            let p = format!("geometry.sphere.{i}");
            check_name(format!("{p}.name"), &s.name)?;
            all_finite(&format!("{p}.center_m"), &s.center_m, "m")?;
            positive(&format!("{p}.radius_m"), s.radius_m, "m")?;
            self.edge(
                &p,
                s.edge_length_m,
                2.0 * s.radius_m,
                &format!("the diameter of sphere `{}`", s.name),
            )?;
        }
        for (i, m) in self.meshes.iter().enumerate() {
            let p = format!("geometry.mesh.{i}");
            check_name(format!("{p}.name"), &m.name)?;
            positive(&format!("{p}.scale_to_m"), m.scale_to_m, "m per file unit")?;
        }
        if let Some(pb) = &self.powder {
            if pb.count == 0 {
                return Err(SceneError::new("geometry.powder.count", "must be >= 1"));
            }
            positive("geometry.powder.diameter_min_m", pb.diameter_min_m, "m")?;
            positive("geometry.powder.diameter_max_m", pb.diameter_max_m, "m")?;
            if pb.diameter_max_m < pb.diameter_min_m {
                return Err(SceneError::new(
                    "geometry.powder.diameter_max_m",
                    "must be >= diameter_min_m (m)",
                ));
            }
            all_finite("geometry.powder.region_min_m", &pb.region_min_m, "m")?;
            all_finite("geometry.powder.region_max_m", &pb.region_max_m, "m")?;
            for a in 0..2 {
                let side = pb.region_max_m[a] - pb.region_min_m[a];
                if side <= pb.diameter_max_m {
                    // The rain deposition needs room for its largest particle on each side.
                    return Err(SceneError::new(
                        format!("geometry.powder.region_max_m.{a}"),
                        format!(
                            "must exceed region_min_m by more than diameter_max_m = {} m, got a side of {side} m",
                            pb.diameter_max_m
                        ),
                    ));
                }
            }
            use crate::geometry::DistributionKind;
            let q = [("d10_m", pb.d10_m), ("d50_m", pb.d50_m), ("d90_m", pb.d90_m)];
            match pb.distribution {
                DistributionKind::Uniform => {
                    if let Some((k, _)) = q.iter().find(|(_, v)| v.is_some()) {
                        return Err(SceneError::new(
                            format!("geometry.powder.{k}"),
                            "only for distribution = \"log-normal\"",
                        ));
                    }
                }
                DistributionKind::LogNormal => {
                    let mut d = [0.0; 3];
                    for (i, (k, v)) in q.iter().enumerate() {
                        let path = format!("geometry.powder.{k}");
                        d[i] = v.ok_or_else(|| {
                            SceneError::new(&path, "missing: a log-normal needs d10_m, d50_m and d90_m (m)")
                        })?;
                        positive(&path, d[i], "m")?;
                    }
                    if !(d[0] < d[1] && d[1] < d[2]) {
                        return Err(SceneError::new("geometry.powder.d50_m", "need d10_m < d50_m < d90_m"));
                    }
                    if !(pb.diameter_min_m < d[1] && d[1] < pb.diameter_max_m) {
                        return Err(SceneError::new(
                            "geometry.powder.d50_m",
                            "must lie inside [diameter_min_m, diameter_max_m]",
                        ));
                    }
                }
            }
            if self.boxes.is_empty() {
                return Err(SceneError::new("geometry.powder", "needs a substrate box to rain onto"));
            }
            // Every particle is meshed with the same edge, the smallest one too.
            self.edge(
                "geometry.powder",
                pb.edge_length_m,
                pb.diameter_min_m,
                "the smallest particle diameter geometry.powder.diameter_min_m",
            )?;
        }
        Ok(())
    }

    /// The edge length body `p` is meshed with (its own, else `geometry.edge_length_m`): > 0
    /// and at most `extent`, the body's largest extent (`what` names it). A coarser edge
    /// meshes the body with a handful of corner nodes and passes for a cloud; the error names
    /// the key the value came from.
    fn edge(&self, p: &str, own: Option<f64>, extent: f64, what: &str) -> R {
        let (key, h) = match (own, self.edge_length_m) {
            (Some(h), _) => (format!("{p}.edge_length_m"), h),
            (None, Some(h)) => ("geometry.edge_length_m".to_owned(), h),
            (None, None) => {
                return Err(SceneError::new(
                    format!("{p}.edge_length_m"),
                    "missing: give it here or as geometry.edge_length_m (m)",
                ))
            }
        };
        positive(&key, h, "m")?;
        if h > extent * (1.0 + 1e-12) {
            let fix = if own.is_some() { "" } else { " (or give the body its own edge_length_m)" };
            return Err(SceneError::new(
                key,
                format!(
                    "{h} m exceeds {what} ({extent} m): an edge length must not exceed the body it meshes{fix}"
                ),
            ));
        }
        Ok(())
    }
}

impl Material {
    fn validate(&self) -> R {
        let n = self.library.is_some() as u8 + self.file.is_some() as u8 + self.constant.is_some() as u8;
        if n != 1 {
            return Err(SceneError::new(
                "material",
                "give exactly one of `library`, `file` or `[material.constant]`",
            ));
        }
        if let Some(lib) = &self.library {
            if !crate::material::LIBRARY.iter().any(|(name, _)| name == lib) {
                let known: Vec<&str> = crate::material::LIBRARY.iter().map(|(n, _)| *n).collect();
                return Err(SceneError::new(
                    "material.library",
                    format!("unknown material `{lib}` (known: {})", known.join(", ")),
                ));
            }
        }
        if let Some(c) = &self.constant {
            positive("material.constant.density_kg_m3", c.density_kg_m3, "kg/m^3")?;
            positive("material.constant.conductivity_W_mK", c.conductivity_W_mK, "W/(m K)")?;
            positive("material.constant.heat_capacity_J_kgK", c.heat_capacity_J_kgK, "J/(kg K)")?;
            if let Some(tm) = c.melting_temperature_K {
                positive("material.constant.melting_temperature_K", tm, "K")?;
            }
        }
        positive("material.initial_temperature_K", self.initial_temperature_K, "K")
    }
}

impl Laser {
    fn validate(&self) -> R {
        non_negative("laser.power_W", self.power_W, "W")?;
        positive("laser.radius_m", self.radius_m, "m")?;
        match (self.source, self.absorptivity) {
            (SourceModel::BeerLambert | SourceModel::Gaussian | SourceModel::SurfaceFlux, None) => {
                return Err(SceneError::new(
                    "laser.absorptivity",
                    "missing: the gaussian, surface-flux and beer-lambert sources need a static absorptivity in [0, 1]",
                ))
            }
            (SourceModel::Gusarov | SourceModel::Rays, Some(_)) => {
                return Err(SceneError::new(
                    "laser.absorptivity",
                    "not used by this source (gusarov absorbs by its own depth profile, rays by Fresnel): remove it",
                ))
            }
            (_, Some(a)) => in_range("laser.absorptivity", a, 0.0, 1.0, "(fraction)")?,
            _ => {}
        }
        match (&self.rays, self.source) {
            (None, SourceModel::Rays) => {
                return Err(SceneError::new(
                    "laser.rays",
                    "missing: `source = \"rays\"` needs [laser.rays] with r_abs_m",
                ))
            }
            (Some(_), s) if s != SourceModel::Rays => {
                return Err(SceneError::new("laser.rays", "only used with source = \"rays\": remove it"))
            }
            (Some(r), _) => r.validate().map_err(ray_error)?,
            _ => {}
        }
        if let Some(p) = &self.pulse {
            validate_pulse("laser.pulse", p)?;
        }
        validate_tracks("laser.track", &self.tracks)?;
        if let Some(xy) = &self.spot_m {
            all_finite("laser.spot_m", xy, "m")?;
        }
        if let Some(h) = &self.hatch {
            validate_hatch("laser.hatch", h)?;
        }
        if self.beams.is_empty() {
            if self.tracks.is_empty() && self.spot_m.is_none() && self.hatch.is_none() {
                return Err(SceneError::new(
                    "laser.spot_m",
                    "missing: give a fixed spot [x, y], scan tracks or a [laser.hatch] (m)",
                ));
            }
            if self.hatch.is_some() {
                hatch_alone("laser", !self.tracks.is_empty(), self.spot_m.is_some())?;
            }
        } else {
            for (key, set) in [
                ("laser.track", !self.tracks.is_empty()),
                ("laser.hatch", self.hatch.is_some()),
                ("laser.spot_m", self.spot_m.is_some()),
            ] {
                if set {
                    return Err(SceneError::new(
                        key,
                        "with [[laser.beam]] every beam has its own path: move it into a beam",
                    ));
                }
            }
            if self.source == SourceModel::Rays && self.beams.len() > 1 {
                return Err(SceneError::new(
                    "laser.beam",
                    format!("ray tracing takes one beam so far, got {}", self.beams.len()),
                ));
            }
            for (i, b) in self.beams.iter().enumerate() {
                b.validate(&format!("laser.beam.{i}"))?;
            }
        }
        if let Some(t) = self.off_after_s {
            non_negative("laser.off_after_s", t, "s")?;
        }
        // Checked when present even if this source does not read them: a study may switch
        // `laser.source` with the tables left in place.
        if let Some(t) = self.layer_thickness_m {
            positive("laser.layer_thickness_m", t, "m")?;
        }
        if !(1..=64).contains(&self.surface_subdivisions) {
            return Err(SceneError::new(
                "laser.surface_subdivisions",
                format!("must be in [1, 64] (sub-triangles per side), got {}", self.surface_subdivisions),
            ));
        }
        if self.layer_power == LayerPower::OnBody {
            if self.source != SourceModel::Gaussian {
                return Err(SceneError::new(
                    "laser.layer_power",
                    "\"on-body\" renormalizes the layer form only (source = \"gaussian\"): remove it",
                ));
            }
            if self.overlap_correction {
                return Err(SceneError::new(
                    "laser.layer_power",
                    "\"on-body\" and overlap_correction = true both set the layer's power: choose one",
                ));
            }
        }
        if self.source == SourceModel::SurfaceFlux && self.overlap_correction {
            return Err(SceneError::new(
                "laser.overlap_correction",
                "not used by the surface flux (it delivers the beam's power on the body by itself): remove it",
            ));
        }
        if let Some(b) = &self.beer_lambert {
            non_negative("laser.beer_lambert.extinction_per_m", b.extinction_per_m, "1/m")?;
            positive("laser.beer_lambert.depth_m", b.depth_m, "m")?;
        }
        if let Some(g) = &self.gusarov {
            positive("laser.gusarov.optical_thickness", g.optical_thickness, "(dimensionless)")?;
            let rho = g.hemispherical_reflectivity;
            finite("laser.gusarov.hemispherical_reflectivity", rho, "(fraction)")?;
            if !(0.0..1.0).contains(&rho) {
                return Err(SceneError::new(
                    "laser.gusarov.hemispherical_reflectivity",
                    format!("must be in [0, 1) (fraction), got {rho}"),
                ));
            }
            positive("laser.gusarov.bed_depth_m", g.bed_depth_m, "m")?;
        }
        Ok(())
    }
}

fn validate_pulse(p: &str, pulse: &Pulse) -> R {
    positive(&format!("{p}.period_s"), pulse.period_s, "s")?;
    if !(pulse.duty > 0.0 && pulse.duty <= 1.0) {
        return Err(SceneError::new(format!("{p}.duty"), format!("must be in (0, 1], got {}", pulse.duty)));
    }
    Ok(())
}

fn validate_tracks(p: &str, tracks: &[Track]) -> R {
    for (i, t) in tracks.iter().enumerate() {
        positive(&format!("{p}.{i}.speed_m_s"), t.speed_m_s, "m/s")?;
        all_finite(&format!("{p}.{i}.from_m"), &t.from_m, "m")?;
        all_finite(&format!("{p}.{i}.to_m"), &t.to_m, "m")?;
        non_negative(&format!("{p}.{i}.idle_before_s"), t.idle_before_s, "s")?;
    }
    Ok(())
}

/// A strategy's values, the error at its key below `p` (e.g. `laser.hatch.hatch_distance_m`).
fn validate_hatch(p: &str, h: &crate::laser::HatchParams) -> R {
    h.validate().map_err(|e| SceneError::new(format!("{p}.{}", e.key()), e.to_string()))
}

/// A hatch is the whole path of its laser or beam `p`: no tracks or fixed spot beside it.
fn hatch_alone(p: &str, tracks: bool, spot: bool) -> R {
    if tracks {
        return Err(SceneError::new(
            format!("{p}.hatch"),
            format!("give either [[{p}.track]] or [{p}.hatch], not both"),
        ));
    }
    if spot {
        return Err(SceneError::new(
            format!("{p}.spot_m"),
            "a fixed spot is the path without tracks: not used with a hatch, remove it",
        ));
    }
    Ok(())
}

impl Beam {
    /// Checks one `[[laser.beam]]` at key path `p`: its own values and exactly one path.
    fn validate(&self, p: &str) -> R {
        if let Some(w) = self.power_W {
            non_negative(&format!("{p}.power_W"), w, "W")?;
        }
        if let Some(pulse) = &self.pulse {
            validate_pulse(&format!("{p}.pulse"), pulse)?;
        }
        validate_tracks(&format!("{p}.track"), &self.tracks)?;
        if let Some(xy) = &self.spot_m {
            all_finite(&format!("{p}.spot_m"), xy, "m")?;
        }
        if let Some(h) = &self.hatch {
            validate_hatch(&format!("{p}.hatch"), h)?;
            hatch_alone(p, !self.tracks.is_empty(), self.spot_m.is_some())?;
        } else if self.tracks.is_empty() && self.spot_m.is_none() {
            return Err(SceneError::new(
                format!("{p}.spot_m"),
                "missing: give the beam a fixed spot [x, y], scan tracks or a hatch (m)",
            ));
        } else if !self.tracks.is_empty() && self.spot_m.is_some() {
            return Err(SceneError::new(
                format!("{p}.spot_m"),
                "a fixed spot is the path without tracks: not used with tracks, remove it",
            ));
        }
        if let Some(t) = self.off_after_s {
            non_negative(&format!("{p}.off_after_s"), t, "s")?;
        }
        Ok(())
    }
}

/// A surface-parameter error at its key below `diagnostics.surface`.
fn surface_error(e: crate::physics::surface::SurfaceError) -> SceneError {
    surface_error_at("diagnostics.surface", e)
}

/// A surface-parameter error at its key below the table `at`.
fn surface_error_at(at: &str, e: crate::physics::surface::SurfaceError) -> SceneError {
    use crate::physics::surface::SurfaceError;
    match e {
        SurfaceError::OutOfRange { name, value, range } => {
            SceneError::new(format!("{at}.{name}"), format!("must be in {range}, got {value}"))
        }
        SurfaceError::Incompatible { name, reason } => {
            SceneError::new(format!("{at}.{name}"), reason.to_string())
        }
        e => SceneError::new(at, e.to_string()),
    }
}

/// A ray-parameter error at its key below `laser.rays` where the error names one.
fn ray_error(e: crate::rays::RayError) -> SceneError {
    use crate::rays::RayError;
    match e {
        RayError::OutOfRange { name, value, range } => {
            SceneError::new(format!("laser.rays.{name}"), format!("must be in {range}, got {value}"))
        }
        RayError::BadVector { name, reason } => SceneError::new(format!("laser.rays.{name}"), reason),
        e => SceneError::new("laser.rays", e.to_string()),
    }
}

impl Physics {
    /// Only what is built passes: heat transfer on, no surface tension.
    fn validate(&self) -> R {
        if !self.thermal {
            return Err(SceneError::new(
                "physics.thermal",
                "false leaves nothing to solve: meltpoint is thermal-only (mechanics is not built), \
                 so heat transfer stays on (remove the key or set it true)",
            ));
        }
        if let Some(g) = self.surface_tension_N_m {
            return Err(SceneError::new(
                "physics.surface_tension_N_m",
                format!(
                    "is not a key (got {g} N/m): surface tension (CSF, 6.16) is the table \
                     [physics.surface_tension] with gamma_N_m (thermo-mechanical runs)"
                ),
            ));
        }
        if let Some(st) = &self.surface_tension {
            if !self.mechanics.is_mechanical() {
                return Err(SceneError::new(
                    "physics.surface_tension",
                    "is a load of the mechanics: needs physics.mechanics = \"thermo-elastic\" or \"full\"",
                ));
            }
            if let Some(g) = st.gamma_N_m {
                if !(g.is_finite() && g > 0.0) {
                    return Err(SceneError::new(
                        "physics.surface_tension.gamma_N_m",
                        format!("must be in (0, ∞) N/m, got {g}"),
                    ));
                }
            }
            if !(st.ramp_s.is_finite() && st.ramp_s >= 0.0) {
                return Err(SceneError::new(
                    "physics.surface_tension.ramp_s",
                    format!("must be in [0, ∞) s, got {}", st.ramp_s),
                ));
            }
            if st.geometry.csf_gamma_N_m.is_some() {
                return Err(SceneError::new(
                    "physics.surface_tension.geometry.csf_gamma_N_m",
                    "is the diagnostic's γ: the load's is physics.surface_tension.gamma_N_m",
                ));
            }
            st.geometry.validate().map_err(|e| surface_error_at("physics.surface_tension.geometry", e))?;
        }
        Ok(())
    }
}

impl Boundary {
    fn validate(&self, bodies: &[String]) -> R {
        positive("boundary.ambient_K", self.ambient_K, "K")?;
        let known = |p: String, b: &str| -> R {
            if bodies.iter().any(|n| n == b || (b == "powder" && n.starts_with("powder"))) {
                Ok(())
            } else {
                Err(SceneError::new(p, format!("no body named `{b}` (bodies: {})", bodies.join(", "))))
            }
        };
        for (i, r) in self.robin.iter().enumerate() {
            non_negative(&format!("boundary.robin.{i}.alpha_W_m2K"), r.alpha_W_m2K, "W/(m^2 K)")?;
            check_face(&format!("boundary.robin.{i}.face"), r.face.as_deref())?;
            for (j, b) in r.bodies.iter().enumerate() {
                known(format!("boundary.robin.{i}.bodies.{j}"), b)?;
            }
        }
        for (i, r) in self.radiation.iter().enumerate() {
            in_range(&format!("boundary.radiation.{i}.emissivity"), r.emissivity, 0.0, 1.0, "(fraction)")?;
            check_face(&format!("boundary.radiation.{i}.face"), r.face.as_deref())?;
            if r.bodies.is_empty() {
                return Err(SceneError::new(format!("boundary.radiation.{i}.bodies"), "names no body"));
            }
            for (j, b) in r.bodies.iter().enumerate() {
                known(format!("boundary.radiation.{i}.bodies.{j}"), b)?;
            }
        }
        for (i, f) in self.fixed.iter().enumerate() {
            known(format!("boundary.fixed.{i}.body"), &f.body)?;
            positive(&format!("boundary.fixed.{i}.temperature_K"), f.temperature_K, "K")?;
            check_face(&format!("boundary.fixed.{i}.face"), f.face.as_deref())?;
        }
        Ok(())
    }
}

impl Scene {
    /// `[[diagnostics.probe]]`: names unique and usable in column names, positions finite
    /// (read by thermal and thermo-mechanical runs).
    fn validate_probes(&self) -> R {
        let probes = &self.diagnostics.probes;
        for (i, p) in probes.iter().enumerate() {
            let key = format!("diagnostics.probe.{i}.name");
            if p.name.is_empty() || !p.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
            {
                return Err(SceneError::new(key, format!("`{}`: use letters, digits, `_` and `-`", p.name)));
            }
            if probes[..i].iter().any(|q| q.name == p.name) {
                return Err(SceneError::new(key, format!("`{}` is used twice", p.name)));
            }
            all_finite(&format!("diagnostics.probe.{i}.position_m"), &p.position_m, "m")?;
        }
        Ok(())
    }

    /// The `[mechanics]` table: present exactly when `physics.mechanics` is `"thermo-elastic"`
    /// or `"full"`, every value finite and in range, and only what the run supports. The
    /// solid's keys (K, ν, α_θ, θ0) belong to the thermo-elastic solid; `"full"` takes its
    /// parameters from the material data file and refuses them.
    fn validate_mechanics(&self) -> R {
        let mode = self.physics.mechanics;
        let on = mode.is_mechanical();
        let Some(m) = &self.mechanics else {
            if on {
                return Err(SceneError::new(
                    "mechanics",
                    format!(
                        "physics.mechanics = \"{}\" needs a [mechanics] table ({})",
                        mode.name(),
                        if mode == Mechanics::Full {
                            "fixed, wall, inertia, ..."
                        } else {
                            "bulk_modulus_Pa, expansion_1_K, ..."
                        }
                    ),
                ));
            }
            return Ok(());
        };
        if !on {
            return Err(SceneError::new(
                "mechanics",
                "a [mechanics] table needs physics.mechanics = \"thermo-elastic\" or \"full\" (it would be ignored)",
            ));
        }
        if mode == Mechanics::Full {
            if let Some(k) = m.solid_keys_set().first() {
                return Err(SceneError::new(
                    format!("mechanics.{k}"),
                    "belongs to the thermo-elastic solid: physics.mechanics = \"full\" takes E(θ), ν, \
                     α_θ(θ) (8.3)-(8.5) and the plastic data of table 8.1 from the material data file \
                     (remove the key)",
                ));
            }
            if self.material.constant.is_some() {
                return Err(SceneError::new(
                    "material.constant",
                    "physics.mechanics = \"full\" needs a material data file (material.library or \
                     material.file) with E(θ), ν, α_θ(θ) and the plastic data of table 8.1",
                ));
            }
        } else {
            let need = |key: &str, v: Option<f64>| {
                v.ok_or_else(|| SceneError::new(format!("mechanics.{key}"), "missing required key"))
            };
            let bulk = need("bulk_modulus_Pa", m.bulk_modulus_Pa)?;
            let expansion = need("expansion_1_K", m.expansion_1_K)?;
            positive("mechanics.bulk_modulus_Pa", bulk, "Pa")?;
            let nu = m.poisson();
            finite("mechanics.poisson_ratio", nu, "(dimensionless)")?;
            if !(nu > -1.0 && nu < 0.5) {
                return Err(SceneError::new(
                    "mechanics.poisson_ratio",
                    format!("must be in (-1, 0.5), got {nu}"),
                ));
            }
            non_negative("mechanics.expansion_1_K", expansion, "1/K")?;
            if expansion > 1e-3 {
                return Err(SceneError::new(
                    "mechanics.expansion_1_K",
                    format!("must be at most 1e-3 1/K (metals: ~1e-5), got {expansion}"),
                ));
            }
            positive("mechanics.reference_temperature_K", m.reference_temperature(), "K")?;
        }
        non_negative("mechanics.stabilization_N", m.stabilization_N, "N")?;
        all_finite("mechanics.gravity_m_s2", &m.gravity_m_s2, "m/s^2")?;
        let bodies = self.body_names();
        for (i, f) in m.fixed.iter().enumerate() {
            if !bodies.iter().any(|n| n == &f.body || (f.body == "powder" && n.starts_with("powder"))) {
                return Err(SceneError::new(
                    format!("mechanics.fixed.{i}.body"),
                    format!("no body named `{}` (bodies: {})", f.body, bodies.join(", ")),
                ));
            }
            check_face(&format!("mechanics.fixed.{i}.face"), f.face.as_deref())?;
            let c = &f.components;
            if c.is_empty() || !c.chars().all(|ch| "xyz".contains(ch)) {
                return Err(SceneError::new(
                    format!("mechanics.fixed.{i}.components"),
                    format!("must be a non-empty combination of x, y, z, got `{c}`"),
                ));
            }
            all_finite(&format!("mechanics.fixed.{i}.displacement_m"), &f.displacement_m, "m")?;
            if let Some(r) = f.ramp_s {
                positive(&format!("mechanics.fixed.{i}.ramp_s"), r, "s")?;
            }
        }
        for (i, w) in m.walls.iter().enumerate() {
            if !bodies.iter().any(|n| n == &w.body || (w.body == "powder" && n.starts_with("powder"))) {
                return Err(SceneError::new(
                    format!("mechanics.wall.{i}.body"),
                    format!("no body named `{}` (bodies: {})", w.body, bodies.join(", ")),
                ));
            }
            check_face(&format!("mechanics.wall.{i}.face"), w.face.as_deref())?;
            all_finite(&format!("mechanics.wall.{i}.normal"), &w.normal, "(direction)")?;
            if w.normal.iter().map(|v| v * v).sum::<f64>() < 1e-24 {
                return Err(SceneError::new(format!("mechanics.wall.{i}.normal"), "must not be zero"));
            }
            positive(&format!("mechanics.wall.{i}.penalty_N_m"), w.penalty_N_m, "N/m")?;
        }
        if self.time.scheme != Scheme::Implicit {
            return Err(SceneError::new(
                "time.scheme",
                "thermo-mechanical runs are implicit (6.20): set time.scheme = \"implicit\"",
            ));
        }
        if !m.inertia && m.fixed.is_empty() && m.walls.is_empty() {
            return Err(SceneError::new(
                "mechanics.inertia",
                "a quasi-static body (inertia = false) needs [[mechanics.fixed]] components or \
                 [[mechanics.wall]]s to remove its rigid-body motions",
            ));
        }
        if self
            .laser
            .as_ref()
            .is_some_and(|l| matches!(l.source, SourceModel::Rays | SourceModel::SurfaceFlux))
        {
            return Err(SceneError::new(
                "laser.source",
                "ray tracing and the surface flux on a moving cloud are not built yet (thermo-elastic \
                 runs take the volumetric sources or [heating])",
            ));
        }
        if self.physics.conduction == Some(ConductionForm::Limited) {
            return Err(SceneError::new(
                "physics.conduction",
                "the flux-corrected conduction is not built for thermo-elastic runs yet (use \"galerkin\")",
            ));
        }
        Ok(())
    }
}

fn check_face(path: &str, face: Option<&str>) -> R {
    match face {
        None => Ok(()),
        Some(f) if ["x-", "x+", "y-", "y+", "z-", "z+"].contains(&f) => Ok(()),
        Some(f) => Err(SceneError::new(path, format!("`{f}` is not one of x- x+ y- y+ z- z+"))),
    }
}

impl Newton {
    fn validate(&self) -> R {
        let open_unit = |path: &str, v: f64| -> R {
            finite(path, v, "(relative)")?;
            if v > 0.0 && v < 1.0 {
                Ok(())
            } else {
                Err(SceneError::new(path, format!("must be in (0, 1) (relative), got {v}")))
            }
        };
        open_unit("solver.newton.rtol", self.rtol)?;
        open_unit("solver.newton.ksp_rtol", self.ksp_rtol)?;
        finite("solver.newton.energy_rtol", self.energy_rtol, "(relative)")?;
        if !(self.energy_rtol >= 0.0 && self.energy_rtol < 1.0) {
            return Err(SceneError::new(
                "solver.newton.energy_rtol",
                format!("must be in [0, 1) (relative; 0 = off), got {}", self.energy_rtol),
            ));
        }
        positive("solver.newton.limiter_tolerance_K", self.limiter_tolerance_K, "K")?;
        for (key, v) in [
            ("solver.newton.max_iterations", self.max_iterations),
            ("solver.newton.ksp_max_iterations", self.ksp_max_iterations),
        ] {
            if v == 0 {
                return Err(SceneError::new(key, "must allow at least 1 iteration, got 0"));
            }
        }
        Ok(())
    }
}
