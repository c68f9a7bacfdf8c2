//! Heat sources of a step: the scene's laser (chapter 5) and uniform heating, as point powers
//! P_p (6.7) averaged over the step, so that Σ_p P_p Δt is the step's exact absorbed energy —
//! or, for a surface flux (5.3), as nodal powers Q_I on the laser-facing surface
//! ([`Sources::surface_powers`]), Σ_I Q_I Δt the step's absorbed energy.

use crate::laser::Source as _;
use crate::laser::StrategyError;
use crate::laser::{
    column_top_depths, depths_below_plane, point_powers, BeerLambertParams, GusarovParams, Laser,
    LaserParams, PathSummary, PowerParams, PulseParams, RadialKind, ScanPathParams, SourceParams,
    SurfaceFlux, SurfaceFluxParams, SurfaceLayerParams, TrackParams, VolumetricSource,
};
use crate::scene::{BeamView, DepthFrom, LayerPower, RadialProfile, Scene, SourceModel};

/// The laser module's radial profile of a scene's `laser.profile`.
pub fn radial_kind(p: RadialProfile) -> RadialKind {
    match p {
        RadialProfile::Gaussian => RadialKind::Gaussian,
        RadialProfile::GaussianUntruncated => RadialKind::GaussianUntruncated,
        RadialProfile::TopHat => RadialKind::TopHat,
    }
}

/// The power on the laser-facing surface against the continuum, summed over a run's deposits
/// (a surface flux (5.3), or the layer form renormalized on the body).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SurfaceAudit {
    /// Energy the rule (surface flux) or the points (layer, before renormalization) deliver [J].
    pub discrete_j: f64,
    /// ζ ∫P dt ∫ I_rad over the part of the beam that hits the lit surface [J].
    pub continuum_j: f64,
    /// Largest |discrete − continuum| / continuum of one deposit.
    pub max_relative_error: f64,
    /// Deposits evaluated.
    pub deposits: u64,
}

impl SurfaceAudit {
    fn merge(&mut self, o: &SurfaceAudit) {
        self.discrete_j += o.discrete_j;
        self.continuum_j += o.continuum_j;
        self.deposits += o.deposits;
        self.max_relative_error = self.max_relative_error.max(o.max_relative_error);
    }

    fn add(&mut self, dt: f64, discrete_w: f64, continuum_w: f64) {
        self.discrete_j += dt * discrete_w;
        self.continuum_j += dt * continuum_w;
        self.deposits += 1;
        if continuum_w > 0.0 {
            self.max_relative_error =
                self.max_relative_error.max(((discrete_w - continuum_w) / continuum_w).abs());
        }
    }
}

/// Ray tracing state of a scene with `source = "rays"`.
pub struct Rays {
    /// The tracer.
    pub tracer: crate::rays::RayTracer,
    targets: crate::rays::RayTargets,
    /// This rank's targets (its part plus the ray ghost layer), once [`Sources::localize_rays`]
    /// ran.
    local: Option<crate::rays::RayTargets>,
}

impl Rays {
    /// One line for `check` and the run header: the laser discretization with where each value
    /// comes from ((7.5)–(7.6) defaults or the scene), the reduced speed (7.2), the absorption
    /// and detection radii, the reflectivity and the guards.
    pub fn describe(&self, dt: f64) -> String {
        let tr = &self.tracer;
        let p = tr.params();
        let dt_r_from =
            if p.dt_r_s.is_some() { "scene".to_owned() } else { format!("(7.5): {} × Δt", p.ratio_dt_r) };
        let n_from = if p.rays_per_level.is_some() {
            "scene".to_owned()
        } else {
            format!("(7.6): C = {}, min {}", p.n_rpl_safety, p.n_rpl_min)
        };
        let rdet = self.targets.r_det();
        let rdet_mean = rdet.iter().sum::<f64>() / rdet.len().max(1) as f64;
        let refl = match p.reflectivity {
            crate::rays::Reflectivity::Fresnel { n_hat, mu_hat } => {
                format!("Fresnel (7.12) n̂ = {n_hat}, μ̂ = {mu_hat}")
            }
            crate::rays::Reflectivity::Constant { r } => format!("constant R = {r}"),
        };
        format!(
            "Δt_r = {:e} s ({dt_r_from}, Δt_r/Δt = {:.3}), n_rpl = {} ({n_from}), {:.3e} rays/s | speed (7.2) {:.4e} m/s | r_abs = {:e} m, mean r_det = {:.3e} m, {} targets | {refl} | guards: {} reflections, residual {:e}",
            tr.dt_r(),
            tr.dt_r() / dt,
            tr.rays_per_level(),
            tr.rays_per_level() as f64 / tr.dt_r(),
            tr.speed(),
            p.r_abs_m,
            rdet_mean,
            self.targets.len(),
            p.max_reflections,
            p.min_energy_fraction
        )
    }
}

/// The sources of a scene over a fixed cloud.
pub struct Sources {
    /// One laser per beam (sharing the source model), empty without a volumetric or surface
    /// laser (ray tracing keeps its beam in `rays`).
    lasers: Vec<Laser>,
    /// The laser-facing surface: the surface flux itself (`source = "surface-flux"`), or the
    /// geometry that renormalizes the layer form (`layer_power = "on-body"`).
    lit: Option<SurfaceFlux>,
    /// Discrete against continuum power on the lit surface, when `lit` is built (committed
    /// steps only).
    pub surface_audit: Option<SurfaceAudit>,
    /// Emitted energy and surface audit of the last evaluation, until [`Self::commit`]: an
    /// implicit step that diverges is evaluated again with a shorter Δt.
    pending_emitted: f64,
    pending_audit: SurfaceAudit,
    /// Ray tracing, when the scene uses it.
    pub rays: Option<Rays>,
    depths: Vec<f64>,
    uniform: Option<(f64, f64)>,
    /// Power removed from `until` on by `heating.cooling_W` (thermo-mechanical runs) [W].
    cooling: f64,
    /// Emitted laser energy so far [J] (before absorptance).
    pub emitted: f64,
    /// Ray steps (one ray advanced over one thermal step) done by this rank.
    pub ray_steps_here: u64,
    /// Put the spot of a laser deposit at the end of its lit piece instead of its midpoint:
    /// BDF2 (`time.integrator = "bdf2"`) takes the rate at t_{n+1}, and a source at the step's
    /// midpoint lags by Δt/2, an O(Δt) error that would undo its second order. Backward Euler
    /// keeps the midpoint (the energy-exact average, the seed's choice). The step's energy is the
    /// same either way (∫P dt over the step).
    spot_at_step_end: bool,
}

impl Sources {
    /// Where a deposit's spot is: its lit piece's end (BDF2) or midpoint.
    fn spot(&self, d: &crate::laser::Deposit) -> [f64; 2] {
        if self.spot_at_step_end {
            d.spot_end_xy
        } else {
            d.spot_xy
        }
    }
}

/// Uniform heating `(power, until)` averaged over [t0, t1], with the volume to share it by
/// (`(0, 1)` without uniform heating).
fn uniform_average(uniform: Option<(f64, f64)>, t0: f64, t1: f64, total_volume: f64) -> (f64, f64) {
    match uniform {
        Some((power, until)) => (power * (t1.min(until) - t0).max(0.0) / (t1 - t0), total_volume),
        None => (0.0, 1.0),
    }
}

/// The laser module's source of the scene's laser table (shared by all its beams).
fn source_params(scene: &Scene, l: &crate::scene::Laser) -> SourceParams {
    let radial = radial_kind(l.profile);
    match l.source {
        SourceModel::SurfaceFlux => SourceParams::SurfaceFlux(SurfaceFluxParams {
            radial,
            radius_m: l.radius_m,
            absorptivity: l.absorptivity.unwrap_or(1.0),
            subdivisions: l.surface_subdivisions,
        }),
        SourceModel::Gaussian => SourceParams::SurfaceLayer(SurfaceLayerParams {
            radial,
            radius_m: l.radius_m,
            layer_thickness_m: l
                .layer_thickness_m
                .or(scene.geometry.edge_length_m)
                .unwrap_or(l.radius_m * 0.1),
            absorptivity: l.absorptivity.unwrap_or(1.0),
        }),
        SourceModel::BeerLambert => {
            let b = l
                .beer_lambert
                .clone()
                .unwrap_or(crate::scene::BeerLambertScene { extinction_per_m: 2.0 / 40e-6, depth_m: 40e-6 });
            SourceParams::BeerLambert(BeerLambertParams {
                radial,
                radius_m: l.radius_m,
                extinction_per_m: b.extinction_per_m,
                depth_m: b.depth_m,
                absorptivity: l.absorptivity.unwrap_or(1.0),
            })
        }
        SourceModel::Gusarov | SourceModel::Rays => {
            let mut g = GusarovParams::table_8_2(l.radius_m);
            if let Some(s) = &l.gusarov {
                g.optical_thickness = s.optical_thickness;
                g.hemispherical_reflectivity = s.hemispherical_reflectivity;
                g.bed_depth_m = s.bed_depth_m;
            }
            SourceParams::Gusarov(g)
        }
    }
}

/// The scan path of one beam: its tracks, its hatch expanded into tracks (shuffled islands
/// seeded by the hatch's `seed`, else `seed`), or its fixed spot; the path starts at t = 0.
pub fn beam_path(b: &BeamView<'_>, seed: u64) -> Result<ScanPathParams, StrategyError> {
    let tracks = match b.hatch {
        Some(h) => h.expand(seed)?,
        None => b
            .tracks
            .iter()
            .map(|t| TrackParams {
                from_xy: t.from_m,
                to_xy: t.to_m,
                speed_m_s: t.speed_m_s,
                idle_before_s: t.idle_before_s,
            })
            .collect(),
    };
    Ok(ScanPathParams {
        fixed_spot_xy: if tracks.is_empty() { b.spot_m } else { None },
        tracks,
        start_s: 0.0,
    })
}

/// The scene's laser in the laser module's terms, one per beam (one for a laser table
/// without `[[laser.beam]]`); empty without a laser.
pub fn laser_beams(scene: &Scene) -> Result<Vec<LaserParams>, StrategyError> {
    let Some(l) = scene.laser.as_ref() else { return Ok(Vec::new()) };
    l.beam_views()
        .iter()
        .map(|b| {
            Ok(LaserParams {
                power: PowerParams {
                    power_w: b.power_W,
                    pulse: b.pulse.map(|p| PulseParams { period_s: p.period_s, duty: p.duty }),
                    off_after_s: b.off_after_s,
                },
                path: beam_path(b, scene.solver.seed)?,
                source: source_params(scene, l),
                renormalize: l.overlap_correction,
            })
        })
        .collect()
}

/// What one beam's path amounts to, and the energy the beam emits during a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamSummary {
    /// Tracks, scanned length, lit time, end time of the path.
    pub path: PathSummary,
    /// Nominal power [W].
    pub power_w: f64,
    /// ∫P dt over the lit pieces of `[0, time.end_s)` [J] (5.2): what the run's
    /// `emitted_energy_J` must come to.
    pub emitted_j: f64,
}

/// The path summary and emitted energy of each beam of the scene's laser (empty without one).
pub fn beam_summaries(scene: &Scene) -> Result<Vec<BeamSummary>, String> {
    let beams = laser_beams(scene).map_err(|e| format!("{}: {e}", e.key()))?;
    beams
        .iter()
        .map(|p| {
            let path = crate::laser::ScanPath::new(&p.path).map_err(|e| e.to_string())?;
            let power = crate::laser::PowerSchedule::new(&p.power).map_err(|e| e.to_string())?;
            let emitted_j =
                path.lit_intervals(0.0, scene.time.end_s).iter().map(|l| power.energy(l.t0, l.t1)).sum();
            Ok(BeamSummary { path: path.summary(), power_w: p.power.power_w, emitted_j })
        })
        .collect()
}

/// The laser of the scene in the laser module's terms: its first beam (ray tracing takes one).
pub fn laser_params(scene: &Scene) -> Option<LaserParams> {
    laser_beams(scene).ok()?.into_iter().next()
}

impl Sources {
    /// The laser spot's velocity at `t` while it runs along a track (`None` otherwise, or
    /// without a laser): the direction and speed the melt-pool QoIs are measured along. With
    /// several beams, that of the first beam running at `t`.
    pub fn scan_velocity(&self, t: f64) -> Option<[f64; 2]> {
        if !self.lasers.is_empty() {
            return self.lasers.iter().find_map(|l| l.path.velocity(t));
        }
        self.rays.as_ref().and_then(|r| r.tracer.beam().path.velocity(t))
    }

    /// Build for points at `positions` with `volumes` (depths are computed once: the cloud does
    /// not move in a thermal-only run).
    pub fn new(scene: &Scene, problem: &crate::setup::Problem, top_z: f64) -> Result<Self, String> {
        let positions = &problem.cloud.point_position;
        let volumes = &problem.cloud.point_volume;
        let mut rays = None;
        if let (Some(l), Some(p)) = (scene.laser.as_ref(), laser_params(scene)) {
            if let (SourceModel::Rays, Some(rp)) = (l.source, l.rays.as_ref()) {
                let radial = crate::laser::Radial::new(&crate::laser::RadialParams {
                    kind: radial_kind(l.profile),
                    radius_m: l.radius_m,
                })
                .map_err(|e| e.to_string())?;
                let beam = crate::rays::Beam {
                    power: crate::laser::PowerSchedule::new(&p.power).map_err(|e| e.to_string())?,
                    path: crate::laser::ScanPath::new(&p.path).map_err(|e| e.to_string())?,
                    radial,
                };
                let targets = crate::rays::RayTargets::from_cloud(&problem.cloud, &problem.shape, rp)
                    .map_err(|e| e.to_string())?;
                let tracer = crate::rays::RayTracer::new(rp, beam, &targets, scene.time.dt_s)
                    .map_err(|e| e.to_string())?;
                rays = Some(Rays { tracer, targets, local: None });
            }
        }
        let mut s = Self::volumetric(scene, positions, volumes, top_z)?;
        s.rays = rays;
        let lit_params = match (scene.laser.as_ref(), s.lasers.first().map(|l| &l.source)) {
            (_, Some(VolumetricSource::SurfaceFlux(p))) => Some(p.params),
            (Some(l), Some(_)) if l.layer_power == LayerPower::OnBody => Some(SurfaceFluxParams {
                radial: radial_kind(l.profile),
                radius_m: l.radius_m,
                absorptivity: l.absorptivity.unwrap_or(1.0),
                subdivisions: 1,
            }),
            _ => None,
        };
        if let Some(p) = lit_params {
            let bodies: Vec<(u64, &crate::geometry::TetMesh)> =
                problem.bodies.iter().map(|b| (b.first_node, &b.mesh)).collect();
            let tris = crate::physics::boundary::laser_facing_triangles(&bodies);
            s.lit = Some(SurfaceFlux::new(&p, tris).map_err(|e| e.to_string())?);
            s.surface_audit = Some(SurfaceAudit::default());
        }
        Ok(s)
    }

    fn volumetric(
        scene: &Scene,
        positions: &[[f64; 3]],
        volumes: &[f64],
        top_z: f64,
    ) -> Result<Self, String> {
        let lasers = if scene.laser.as_ref().is_some_and(|l| l.source != SourceModel::Rays) {
            let beams = laser_beams(scene).map_err(|e| format!("laser path: {}: {e}", e.key()))?;
            beams.iter().map(Laser::new).collect::<Result<Vec<_>, _>>().map_err(|e| e.to_string())?
        } else {
            Vec::new()
        };
        let mut depths = vec![0.0; positions.len()];
        if !lasers.is_empty() {
            let depth = match scene.laser.as_ref().map(|l| l.depth_from).unwrap_or_default() {
                DepthFrom::Plane => depths_below_plane(positions, top_z, &mut depths),
                DepthFrom::Column => {
                    let h = volumes.iter().map(|v| v.cbrt()).sum::<f64>() / volumes.len().max(1) as f64;
                    column_top_depths(positions, volumes, h, &mut depths)
                }
            };
            depth.map_err(|e| e.to_string())?;
        }
        let uniform = scene.heating.as_ref().map(|h| (h.power_W, h.until_s.unwrap_or(f64::INFINITY)));
        Ok(Self {
            lasers,
            lit: None,
            surface_audit: None,
            pending_emitted: 0.0,
            pending_audit: SurfaceAudit::default(),
            rays: None,
            depths,
            uniform,
            cooling: scene.heating.as_ref().and_then(|h| h.cooling_W).unwrap_or(0.0),
            emitted: 0.0,
            ray_steps_here: 0,
            spot_at_step_end: scene.time.integrator == crate::scene::Integrator::Bdf2,
        })
    }

    /// Distributed ray tracing: keep the targets within the ray ghost width of this rank's
    /// part — `r_abs + 2 r_det + 2 × (the longest ray move per thermal step)` from its box, so
    /// that every detection, absorption and anchor query of a ray the rank owns at the start
    /// of a step sees every point it would see on one rank. Returns the number kept.
    pub fn localize_rays(&mut self, dist: &crate::parallel::Decomposition, dt: f64) -> usize {
        let Some(r) = &mut self.rays else { return 0 };
        let t = &r.targets;
        let reach = (r.tracer.speed() * dt).max(r.tracer.max_move());
        let w = t.r_abs() + 2.0 * t.r_det_max() + 2.0 * reach;
        let keep: Vec<usize> = match dist.partition.part_box(dist.rank) {
            Some(b) if dist.size > 1 => {
                (0..t.len()).filter(|&i| b.distance(&t.positions()[i]) <= w).collect()
            }
            _ => (0..t.len()).collect(),
        };
        let n = keep.len();
        r.local = Some(t.subset(&keep));
        n
    }

    /// Ray targets this rank holds (0 without rays).
    pub fn local_ray_targets(&self) -> usize {
        self.rays.as_ref().map_or(0, |r| r.local.as_ref().unwrap_or(&r.targets).len())
    }

    /// With rays on: the powers of a rank's local points (laid out by `dist`, volumes
    /// `volumes`) from uniform heating and the rays of the step, traced by their owners
    /// ([`crate::rays::RayTracer::step_owned`]); returns the total power of the whole part.
    /// `None` when the scene traces no rays.
    #[allow(clippy::too_many_arguments)]
    pub fn ray_powers(
        &mut self,
        t0: f64,
        t1: f64,
        total_volume: f64,
        dist: &crate::parallel::Decomposition,
        volumes: &[f64],
        out: &mut [f64],
        scratch: &mut Vec<f64>,
    ) -> Option<Result<f64, String>> {
        let uniform = self.uniform;
        let r = self.rays.as_mut()?;
        let targets = r.local.as_ref().unwrap_or(&r.targets);
        let owns = |x: &[f64; 3]| dist.owns_position(x);
        let mut gather = |b: Vec<u8>| dist.all_gather_bytes(b);
        // One rank: the targets are the problem's points in order, so the deposits can come
        // keyed by point index, without the exchange (same outcomes, same order).
        let serial = !dist.is_distributed() && targets.len() == out.len();
        let step = if serial {
            r.tracer.step_local(t0, t1, targets)
        } else {
            r.tracer.step_owned(t0, t1, targets, &owns, &mut gather)
        };
        let deposits = match step {
            Ok((d, rep)) => {
                self.ray_steps_here += rep.rays_advanced_here as u64;
                d
            }
            Err(e) => return Some(Err(e.to_string())),
        };
        self.emitted = r.tracer.audit().emitted_j;
        scratch.clear();
        scratch.resize(out.len(), 0.0);
        for &(g, p) in &deposits {
            let i = if serial { Some(g as usize) } else { dist.points.local_index(g) };
            if let Some(i) = i {
                scratch[i] += p;
            }
        }
        let (p_avg, vtot) = uniform_average(uniform, t0, t1, total_volume);
        for ((o, &v), &s) in out.iter_mut().zip(volumes).zip(scratch.iter()) {
            *o = p_avg * v / vtot + s;
        }
        let ray_total: f64 = deposits.iter().map(|d| d.1).sum();
        Some(Ok(p_avg + ray_total))
    }

    /// When uniform heating is the only source: the powers of the points with `volumes`
    /// (a rank's local points) given the total volume of the part, written into `out`, and
    /// the total power of the part. `None` when a laser or rays are on (those are evaluated
    /// on the whole cloud by [`Self::point_powers`]).
    pub fn local_uniform_powers(
        &self,
        t0: f64,
        t1: f64,
        total_volume: f64,
        volumes: &[f64],
        out: &mut [f64],
    ) -> Option<f64> {
        if self.volumetric_laser().is_some() || self.rays.is_some() {
            return None;
        }
        let (p_avg, vtot) = uniform_average(self.uniform, t0, t1, total_volume);
        for (p, &v) in out.iter_mut().zip(volumes) {
            *p = p_avg * v / vtot;
        }
        Some(p_avg)
    }

    /// The laser when it deposits into the volume (not a surface flux).
    fn volumetric_laser(&self) -> Option<&Laser> {
        self.lasers.first().filter(|l| !matches!(l.source, VolumetricSource::SurfaceFlux(_)))
    }

    /// Whether the laser is a surface flux (5.3) ([`Self::surface_powers`]).
    pub fn is_surface_flux(&self) -> bool {
        self.lasers.first().is_some_and(|l| matches!(l.source, VolumetricSource::SurfaceFlux(_)))
    }

    /// One line for `check` and the run header, when a lit surface is built: triangles, rule,
    /// profile.
    pub fn describe_surface(&self) -> Option<String> {
        let lit = self.lit.as_ref()?;
        let area: f64 = lit.triangles().iter().map(|t| t.projected_area()).sum();
        Some(format!(
            "{} laser-facing triangles (projected area {:.4e} m²), {:?} R = {:e} m, {} rule points per triangle (degree 5)",
            lit.triangles().len(),
            area,
            lit.radial().kind(),
            lit.radial().radius(),
            lit.rule_points()
        ))
    }

    /// With a surface flux (5.3): the nodal powers Q_I averaged over [t0, t1] into `out`
    /// (every node of the problem `Self::new` was given, overwritten), and their total [W].
    /// `None` when the laser is not a surface flux. Identical on every rank.
    pub fn surface_powers(&mut self, t0: f64, t1: f64, out: &mut [f64]) -> Option<Result<f64, String>> {
        if !self.is_surface_flux() {
            return None;
        }
        let lit = self.lit.as_ref()?;
        out.iter_mut().for_each(|q| *q = 0.0);
        let dt = t1 - t0;
        (self.pending_emitted, self.pending_audit) = (0.0, SurfaceAudit::default());
        for d in self.lasers.iter().flat_map(|l| l.deposits(t0, t1)) {
            self.pending_emitted += d.energy_j;
            match lit.nodal_powers(d.step_power_w, self.spot(&d), out) {
                Ok(s) => self.pending_audit.add(dt, s.delivered_w, s.continuum_w),
                Err(e) => return Some(Err(e.to_string())),
            }
        }
        Some(Ok(out.iter().sum()))
    }

    /// Books the emitted energy and the surface audit of the last evaluation ([`Self::surface_powers`]
    /// or [`Self::point_powers`]): call it once the step that used them is accepted.
    pub fn commit(&mut self) {
        self.emitted += std::mem::take(&mut self.pending_emitted);
        let p = std::mem::take(&mut self.pending_audit);
        if let Some(a) = &mut self.surface_audit {
            a.merge(&p);
        }
    }

    /// Point powers averaged over [t0, t1] into `out` (overwritten).
    pub fn point_powers(
        &mut self,
        t0: f64,
        t1: f64,
        positions: &[[f64; 3]],
        volumes: &[f64],
        out: &mut [f64],
        scratch: &mut Vec<f64>,
    ) -> Result<(), String> {
        out.iter_mut().for_each(|p| *p = 0.0);
        if let Some((power, until)) = self.uniform {
            let on = (t1.min(until) - t0).max(0.0);
            let vtot: f64 = volumes.iter().sum();
            let mut p_avg = power * on / (t1 - t0);
            if self.cooling != 0.0 {
                p_avg -= self.cooling * (t1 - t0 - on) / (t1 - t0);
            }
            for (p, &v) in out.iter_mut().zip(volumes) {
                *p += p_avg * v / vtot;
            }
        }
        if self.volumetric_laser().is_some() {
            scratch.resize(out.len(), 0.0);
            (self.pending_emitted, self.pending_audit) = (0.0, SurfaceAudit::default());
            for (laser, d) in
                self.lasers.iter().flat_map(|l| l.deposits(t0, t1).into_iter().map(move |d| (l, d)))
            {
                self.pending_emitted += d.energy_j;
                let sum = point_powers(
                    &laser.source,
                    d.step_power_w,
                    self.spot(&d),
                    positions,
                    &self.depths,
                    volumes,
                    laser.renormalize,
                    scratch,
                )
                .map_err(|e| e.to_string())?;
                if let Some(lit) = &self.lit {
                    // `layer_power = "on-body"`: ζ P ∫ I_rad over the beam on the body.
                    let target = laser.source.absorptance()
                        * d.step_power_w
                        * lit.lit_fraction(self.spot(&d)).map_err(|e| e.to_string())?;
                    self.pending_audit.add(t1 - t0, sum.deposited_w, target);
                    let f = if sum.deposited_w > 0.0 { target / sum.deposited_w } else { 0.0 };
                    scratch.iter_mut().for_each(|s| *s *= f);
                }
                for (o, s) in out.iter_mut().zip(scratch.iter()) {
                    *o += s;
                }
            }
        }
        if let Some(r) = &mut self.rays {
            scratch.resize(out.len(), 0.0);
            r.tracer.step(t0, t1, &r.targets, scratch).map_err(|e| e.to_string())?;
            for (o, s) in out.iter_mut().zip(scratch.iter()) {
                *o += s;
            }
            self.emitted = r.tracer.audit().emitted_j;
        }
        Ok(())
    }
}
