//! The scene schema. Units are part of every key name (`_m`, `_s`, `_W`, `_K`).
#![allow(non_snake_case)] // units are part of key names: power_W, radius_m

use serde::{Deserialize, Serialize};

/// A whole scene.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Free text shown in headers and summaries.
    #[serde(default)]
    pub title: String,
    /// Bodies: substrate boxes, powder spheres, imported meshes, a generated powder bed.
    pub geometry: Geometry,
    /// Support search and shape-function parameters (chapter 6).
    #[serde(default)]
    pub discretization: Discretization,
    /// Material data.
    pub material: Material,
    /// The heat source; absent means no laser (no source term is built).
    #[serde(default)]
    pub laser: Option<Laser>,
    /// Uniform volumetric heating of all bodies (verification, energy audits).
    #[serde(default)]
    pub heating: Option<UniformHeating>,
    /// Thermal boundary conditions; bodies not named are insulated.
    #[serde(default)]
    pub boundary: Boundary,
    /// Which terms are active.
    #[serde(default)]
    pub physics: Physics,
    /// The thermo-elastic solid and its mechanical boundary conditions; required by, and
    /// only allowed with, `physics.mechanics = "thermo-elastic"`.
    #[serde(default)]
    pub mechanics: Option<MechanicsParams>,
    /// Time integration.
    pub time: Time,
    /// Output cadence.
    #[serde(default)]
    pub output: Output,
    /// Linear/nonlinear solver options and the random seed.
    #[serde(default)]
    pub solver: Solver,
    /// Diagnostics (quantities of interest) that need extra input.
    #[serde(default)]
    pub diagnostics: Diagnostics,
    /// The stack test: a distributed PETSc solve and a collective HDF5 round-trip.
    #[serde(default)]
    pub stack_test: Option<StackTest>,
}

/// Bodies, meshed separately; the meshfree search connects them.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Default target tetrahedron edge length, used by bodies that give none.
    pub edge_length_m: Option<f64>,
    /// Boxes (substrate plates, cubes).
    #[serde(default, rename = "box")]
    pub boxes: Vec<BoxBody>,
    /// Spheres (powder particles).
    #[serde(default, rename = "sphere")]
    pub spheres: Vec<SphereBody>,
    /// Imported gmsh `.msh` v4 tetrahedral meshes.
    #[serde(default, rename = "mesh")]
    pub meshes: Vec<MeshBody>,
    /// A seeded powder bed packed on the substrate by the built-in engine.
    pub powder: Option<PowderBed>,
    /// Powder particles read from a sphere CSV file (`meltpoint pack`'s `spheres.csv`).
    pub spheres_file: Option<SpheresFile>,
}

/// Spheres from a file, named `powder.0`, `powder.1`, … like a generated bed's.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpheresFile {
    /// Path of a CSV with the header `x_m,y_m,z_m,radius_m`, relative to the scene.
    pub file: String,
    /// Target edge length of particle meshes (else `geometry.edge_length_m`); at most the
    /// smallest diameter in the file (checked when the file is read).
    pub edge_length_m: Option<f64>,
}

/// An axis-aligned box.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxBody {
    /// Name used by boundary conditions.
    pub name: String,
    /// Lower corner.
    pub min_m: [f64; 3],
    /// Upper corner.
    pub max_m: [f64; 3],
    /// Target edge length (else `geometry.edge_length_m`).
    pub edge_length_m: Option<f64>,
    /// A regular Kuhn-split grid instead of a TetGen mesh (verification on regular clouds).
    #[serde(default)]
    pub structured: bool,
    /// Random node jitter as a fraction of the edge length (irregular clouds), 0 = none.
    #[serde(default)]
    pub jitter: f64,
}

/// A sphere.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphereBody {
    /// Name used by boundary conditions.
    pub name: String,
    /// Center.
    pub center_m: [f64; 3],
    /// Radius.
    pub radius_m: f64,
    /// Target edge length (else `geometry.edge_length_m`).
    pub edge_length_m: Option<f64>,
}

/// A user mesh.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshBody {
    /// Name used by boundary conditions.
    pub name: String,
    /// Path of a gmsh `.msh` v4 ASCII file with 4-node tetrahedra, relative to the scene.
    pub file: String,
    /// Multiplies the file's coordinates into metres.
    #[serde(default = "one")]
    pub scale_to_m: f64,
}

/// A generated powder bed: rain deposition with a diameter distribution, then (by default)
/// settling under gravity with overlap removal. Larger beds and DEM packings: `meltpoint
/// pack`, then `geometry.spheres_file`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PowderBed {
    /// Number of particles.
    pub count: usize,
    /// Smallest particle diameter (the truncation of a log-normal).
    pub diameter_min_m: f64,
    /// Largest particle diameter (the truncation of a log-normal).
    pub diameter_max_m: f64,
    /// `"uniform"` in `[diameter_min_m, diameter_max_m]`, or `"log-normal"` through
    /// `d10_m`, `d50_m`, `d90_m`.
    #[serde(default = "default_powder_distribution")]
    pub distribution: crate::geometry::DistributionKind,
    /// Number quantiles of a log-normal.
    pub d10_m: Option<f64>,
    pub d50_m: Option<f64>,
    pub d90_m: Option<f64>,
    /// `"settled"` (rain deposition, then settling) or `"rain"` (rain deposition alone).
    #[serde(default)]
    pub packing: crate::geometry::BuiltinPacking,
    /// Lower (x, y) corner of the deposition region.
    pub region_min_m: [f64; 2],
    /// Upper (x, y) corner of the deposition region.
    pub region_max_m: [f64; 2],
    /// Seed of the packing (else `solver.seed`).
    pub seed: Option<u64>,
    /// Target edge length of particle meshes (else `geometry.edge_length_m`).
    pub edge_length_m: Option<f64>,
}

fn default_powder_distribution() -> crate::geometry::DistributionKind {
    crate::geometry::DistributionKind::Uniform
}

/// Support search (6.36) and LME (6.38) parameters.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Discretization {
    /// Initial search radius factor α_ext of (6.36).
    #[serde(default = "default_alpha_ext")]
    pub alpha_ext: f64,
    /// Enlarge factor c_enla of fig. 6.5.
    #[serde(default = "default_c_enla")]
    pub c_enla: f64,
    /// LME locality γ_LME: β = γ/h², h = 2 r_p (§6.4, table 8.2).
    #[serde(default = "default_gamma_lme")]
    pub gamma_lme: f64,
    /// Enlargements allowed per point before the search gives up.
    #[serde(default = "default_max_enlarge")]
    pub max_enlarge: u32,
}

impl Default for Discretization {
    fn default() -> Self {
        Self {
            alpha_ext: default_alpha_ext(),
            c_enla: default_c_enla(),
            gamma_lme: default_gamma_lme(),
            max_enlarge: default_max_enlarge(),
        }
    }
}

/// Material data: a library entry, a data file, or constant properties.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// A built-in material data file, e.g. `"ss316l"` (table 8.1).
    pub library: Option<String>,
    /// A material data file (TOML), relative to the scene.
    pub file: Option<String>,
    /// Constant properties (verification scenes).
    pub constant: Option<ConstantMaterial>,
    /// Initial temperature of every body.
    #[serde(default = "default_ambient")]
    pub initial_temperature_K: f64,
}

/// Temperature-independent properties.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstantMaterial {
    /// Density ρ0.
    pub density_kg_m3: f64,
    /// Conductivity k.
    pub conductivity_W_mK: f64,
    /// Specific heat capacity c.
    pub heat_capacity_J_kgK: f64,
    /// A melting temperature without latent heat: the threshold of the melt-pool QoIs and of
    /// the phase field only (the properties stay constant, so the system stays linear). For
    /// verification against closed-form fields, e.g. the peer benchmark's exact pool
    /// (jobs/peer/pool.py).
    #[serde(default)]
    pub melting_temperature_K: Option<f64>,
}

/// Laser heat source (chapter 5).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Laser {
    /// Nominal power P (5.1).
    pub power_W: f64,
    /// Beam radius R (5.5).
    pub radius_m: f64,
    /// Heat source model.
    pub source: SourceModel,
    /// Radial profile.
    #[serde(default)]
    pub profile: RadialProfile,
    /// Static absorptivity ζ (Beer–Lambert, Gaussian surface source).
    pub absorptivity: Option<f64>,
    /// Pulsing (5.2); absent means continuous.
    pub pulse: Option<Pulse>,
    /// Scan path: straight tracks; absent means a fixed spot at `spot_m`.
    #[serde(default, rename = "track")]
    pub tracks: Vec<Track>,
    /// Fixed spot center (x, y) when there are no tracks.
    pub spot_m: Option<[f64; 2]>,
    /// Laser switched off after this time (e.g. 0.1 ms irradiation in §7.4).
    pub off_after_s: Option<f64>,
    /// A scan strategy expanded into tracks (hatch over a rectangle, contour, islands,
    /// rotation per layer: [`crate::laser::strategy`]); excludes `track` and `spot_m`.
    pub hatch: Option<crate::laser::HatchParams>,
    /// Several beams `[[laser.beam]]`, each with its own path and, if it gives them, its own
    /// power, pulsing and switch-off time; the sources of all beams add up. With beams the
    /// laser table holds no path (`track`, `hatch`, `spot_m`) of its own.
    #[serde(default, rename = "beam")]
    pub beams: Vec<Beam>,
    /// Overlap correction of §7.4 as the discrete renormalization Σ_p P_p = ζP.
    #[serde(default)]
    pub overlap_correction: bool,
    /// Where depth is measured from: the plane through the part's top (6.8), or the top of
    /// each material column.
    #[serde(default)]
    pub depth_from: DepthFrom,
    /// Thickness of the layer the Gaussian surface source heats (default: the edge length).
    pub layer_thickness_m: Option<f64>,
    /// The power the layer form (`source = "gaussian"`) deposits: `"quadrature"` (default:
    /// Σ_p P I_p v_p, as the points happen to sum) or `"on-body"` (renormalized to the
    /// continuum ζ P ∫ I_rad over the part of the beam that hits the body's laser-facing
    /// surface).
    #[serde(default)]
    pub layer_power: LayerPower,
    /// `source = "surface-flux"`: each laser-facing boundary triangle is integrated with the
    /// 7-point degree-5 rule on `surface_subdivisions²` sub-triangles (default 1).
    #[serde(default = "one_u32")]
    pub surface_subdivisions: u32,
    /// Beer–Lambert parameters (5.13).
    pub beer_lambert: Option<BeerLambertScene>,
    /// Gusarov parameters (5.10)–(5.11); defaults from table 8.2.
    pub gusarov: Option<GusarovScene>,
    /// Ray tracing parameters (chapter 7); required with `source = "rays"`.
    pub rays: Option<crate::rays::RayParams>,
}

/// Where the depth of a volumetric source is measured from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DepthFrom {
    /// z = x3_top − x3 with x3_top the highest node of all bodies (6.8).
    #[default]
    Plane,
    /// z below the top of the material column at the point's (x1, x2).
    Column,
}

/// Beer–Lambert (5.13) parameters.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeerLambertScene {
    /// Extinction coefficient β [1/m] (default λ/L = 2/40 µm).
    #[serde(default = "default_extinction")]
    pub extinction_per_m: f64,
    /// Penetration depth L [m] (default 40 µm).
    #[serde(default = "default_bed_depth")]
    pub depth_m: f64,
}

/// Gusarov (5.10)–(5.11) parameters (table 8.2).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GusarovScene {
    /// Optical thickness λ.
    #[serde(default = "default_lambda")]
    pub optical_thickness: f64,
    /// Hemispherical reflectivity ρ_h.
    #[serde(default = "default_rho_h")]
    pub hemispherical_reflectivity: f64,
    /// Bed depth L [m].
    #[serde(default = "default_bed_depth")]
    pub bed_depth_m: f64,
}

fn one_u32() -> u32 {
    1
}

/// What the layer form of the Gaussian source delivers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LayerPower {
    /// Σ_p P I(r_p, z_p) v_p (6.7): what the points in the layer add up to.
    #[default]
    Quadrature,
    /// Renormalized every step to ζ P ∫ I_rad over the part of the beam that hits the body.
    OnBody,
}

fn default_extinction() -> f64 {
    2.0 / 40e-6
}
fn default_bed_depth() -> f64 {
    40e-6
}
fn default_lambda() -> f64 {
    2.0
}
fn default_rho_h() -> f64 {
    0.7
}

/// Heat source models of chapter 5 and 7.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SourceModel {
    /// Gaussian surface-layer source (5.5): the flux deposited in a layer of points.
    Gaussian,
    /// Surface flux (5.3) on the laser-facing surface triangulation, profile `laser.profile`.
    SurfaceFlux,
    /// Gusarov volumetric source (5.10)–(5.11), (C.1).
    Gusarov,
    /// Beer–Lambert volumetric source (5.13).
    BeerLambert,
    /// Ray tracing (chapter 7).
    Rays,
}

/// Radial intensity profile.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RadialProfile {
    /// Gaussian (5.5), truncated at R and renormalized.
    #[default]
    Gaussian,
    /// Untruncated Gaussian (5.4).
    GaussianUntruncated,
    /// Uniform within R.
    TopHat,
}

/// Power spread uniformly by volume over every material point.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UniformHeating {
    /// Total power.
    pub power_W: f64,
    /// Heating stops at this time (else it lasts the whole run).
    pub until_s: Option<f64>,
    /// From `until_s` on, this power is removed, spread like the heating (a uniform heat
    /// sink: uniform cooling of an insulated body); needs `until_s`.
    pub cooling_W: Option<f64>,
}

/// Rectangular pulsing (5.2).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pulse {
    /// Pulse period.
    pub period_s: f64,
    /// Fraction of the period the laser is on, in (0, 1].
    pub duty: f64,
}

/// One straight scan track.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Track {
    /// Start (x, y).
    pub from_m: [f64; 2],
    /// End (x, y).
    pub to_m: [f64; 2],
    /// Scan speed.
    pub speed_m_s: f64,
    /// Laser-off time before this track starts (the jump from the previous one; default 0).
    #[serde(default)]
    pub idle_before_s: f64,
}

/// One beam of a laser with several `[[laser.beam]]`: its path (exactly one of `track`,
/// `hatch`, `spot_m`) and, where it gives them, its own power, pulsing and switch-off time
/// (else those of the laser table). The source model and optics are the laser table's.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Beam {
    /// Nominal power P (5.1) of this beam (else `laser.power_W`).
    pub power_W: Option<f64>,
    /// Pulsing (5.2) of this beam (else `laser.pulse`; `duty = 1` is continuous).
    pub pulse: Option<Pulse>,
    /// Straight tracks.
    #[serde(default, rename = "track")]
    pub tracks: Vec<Track>,
    /// A scan strategy expanded into tracks.
    pub hatch: Option<crate::laser::HatchParams>,
    /// A fixed spot center (x, y).
    pub spot_m: Option<[f64; 2]>,
    /// This beam switched off after this time (else `laser.off_after_s`).
    pub off_after_s: Option<f64>,
}

/// One beam as the sources build it: the beam's keys, else the laser table's.
#[derive(Debug, Clone, Copy)]
pub struct BeamView<'a> {
    /// Power [W].
    pub power_W: f64,
    /// Pulsing.
    pub pulse: Option<&'a Pulse>,
    /// Tracks (empty with a hatch or a fixed spot).
    pub tracks: &'a [Track],
    /// Scan strategy.
    pub hatch: Option<&'a crate::laser::HatchParams>,
    /// Fixed spot, used when there are no tracks and no hatch.
    pub spot_m: Option<[f64; 2]>,
    /// Switch-off time [s].
    pub off_after_s: Option<f64>,
}

impl Laser {
    /// The beams: the laser table itself without `[[laser.beam]]`, else each beam with what it
    /// inherits from the table.
    pub fn beam_views(&self) -> Vec<BeamView<'_>> {
        if self.beams.is_empty() {
            return vec![BeamView {
                power_W: self.power_W,
                pulse: self.pulse.as_ref(),
                tracks: &self.tracks,
                hatch: self.hatch.as_ref(),
                spot_m: self.spot_m,
                off_after_s: self.off_after_s,
            }];
        }
        self.beams
            .iter()
            .map(|b| BeamView {
                power_W: b.power_W.unwrap_or(self.power_W),
                pulse: b.pulse.as_ref().or(self.pulse.as_ref()),
                tracks: &b.tracks,
                hatch: b.hatch.as_ref(),
                spot_m: b.spot_m,
                off_after_s: b.off_after_s.or(self.off_after_s),
            })
            .collect()
    }

    /// Whether every beam has zero power.
    pub fn is_dark(&self) -> bool {
        self.beam_views().iter().all(|b| b.power_W == 0.0)
    }
}

/// Thermal boundary conditions (6.49)–(6.53).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Boundary {
    /// Ambient temperature θ0 of Robin conditions.
    #[serde(default = "default_ambient")]
    pub ambient_K: f64,
    /// Convective (Robin penalty) surfaces.
    #[serde(default)]
    pub robin: Vec<Robin>,
    /// Fixed-temperature surfaces.
    #[serde(default)]
    pub fixed: Vec<FixedTemperature>,
    /// Radiating surfaces (4.38)₂, to the ambient θ0 = `ambient_K`.
    #[serde(default)]
    pub radiation: Vec<Radiation>,
}

impl Default for Boundary {
    fn default() -> Self {
        Self { ambient_K: default_ambient(), robin: Vec::new(), fixed: Vec::new(), radiation: Vec::new() }
    }
}

/// α(θ − θ0) on the surfaces of the named bodies.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robin {
    /// Bodies whose free surface loses heat (`powder` names every powder particle).
    pub bodies: Vec<String>,
    /// Face of a box: `"x-" "x+" "y-" "y+" "z-" "z+"`; absent = the whole surface.
    pub face: Option<String>,
    /// Heat transfer coefficient α.
    pub alpha_W_m2K: f64,
}

/// Stefan–Boltzmann radiation (4.38)₂: q̄ = −σ ε (θ⁴ − θ0⁴) on a body's face or surface.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Radiation {
    /// Bodies whose free surface radiates (`powder` names every powder particle).
    pub bodies: Vec<String>,
    /// Face of a box: `"x-" "x+" "y-" "y+" "z-" "z+"`; absent = the whole surface.
    pub face: Option<String>,
    /// Emissivity ε ∈ [0, 1].
    pub emissivity: f64,
}

/// θ = θ_fixed on nodes of a body's face or whole surface.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixedTemperature {
    /// Body.
    pub body: String,
    /// Face of a box: `"x-" "x+" "y-" "y+" "z-" "z+"`; absent = the whole surface.
    pub face: Option<String>,
    /// Prescribed temperature.
    pub temperature_K: f64,
}

/// Active physics.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Physics {
    /// Heat transfer (6.1)–(6.9). Must stay `true`: meltpoint is thermal-only for now.
    #[serde(default = "yes")]
    pub thermal: bool,
    /// Thermo-mechanics (6.13)–(6.21): `"off"` (default), `"thermo-elastic"` or `"full"`
    /// (chapter 4); `"melt-pool"` is refused (not built yet).
    #[serde(default)]
    pub mechanics: Mechanics,
    /// The old scalar key of surface tension: refused, the table
    /// [`Physics::surface_tension`] replaced it.
    pub surface_tension_N_m: Option<f64>,
    /// `[physics.surface_tension]`: the CSF load (6.16) in the momentum balance of a
    /// thermo-mechanical run; absent = none.
    pub surface_tension: Option<SurfaceTension>,
    /// Energy form of the capacity term.
    #[serde(default)]
    pub capacity: CapacityForm,
    /// Form of the conduction operator; absent = [`Physics::conduction_form`]'s default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conduction: Option<ConductionForm>,
}

/// Surface tension as a load of the mechanics: the CSF force (6.16) `P_I = Σ_p N_I(x_p)
/// (−γ κ_p n_p) δ_p v_p` of the surface geometry of fig. 6.2 on the current (moved) cloud,
/// evaluated once per step at the step's start and frozen within it (Picard: its tangent is
/// dropped, as (6.16) evaluates it at x_{p n}).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct SurfaceTension {
    /// γ [N/m]; absent = the material data file's `surface_tension_N_m` (SS316L: 1.7 N/m,
    /// the seed's constant of §8.1).
    pub gamma_N_m: Option<f64>,
    /// The load is ramped on as γ ½ (1 − cos(π t / ramp_s)) over [0, ramp_s] (a body at rest
    /// put under a sudden load rings in its undamped breathing mode: the trapezoidal Newmark
    /// rule does not damp it and the liquid's viscosity is deviatoric); default 0: on at once.
    #[serde(default)]
    pub ramp_s: f64,
    /// The surface geometry of the load: the keys of `[diagnostics.surface]` and their
    /// defaults ([`crate::physics::surface::SurfaceParams`]) except `csf_gamma_N_m`.
    #[serde(default)]
    pub geometry: crate::physics::surface::SurfaceParams,
}

/// The conduction operator (6.15).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ConductionForm {
    /// K_IJ = Σ_p v_p k ∇N_I·∇N_J as it is (not an M-matrix: nodes can under- and overshoot).
    Galerkin,
    /// Algebraic flux correction: the low-order M-matrix operator plus the antidiffusive
    /// fluxes its bounds allow (a discrete maximum principle), explicit and implicit.
    Limited,
}

impl Default for Physics {
    fn default() -> Self {
        Self {
            thermal: true,
            mechanics: Mechanics::default(),
            surface_tension_N_m: None,
            surface_tension: None,
            capacity: CapacityForm::default(),
            conduction: None,
        }
    }
}

impl Physics {
    /// The conduction operator of the run: the scene's choice, else `"limited"` (a discrete
    /// maximum principle: no node below the coldest or above the hottest of its neighbours,
    /// where Galerkin gave −996 K on the README's main job) for implicit thermal runs, and
    /// `"galerkin"` for explicit ones (there the limiter assembles K every step and halves the
    /// stable step: 5–13× the cost of a Galerkin run on the shipped scenes, docs/accuracy.md)
    /// and for thermo-mechanical runs (their conduction is not flux-corrected yet).
    pub fn conduction_form(&self, scheme: Scheme) -> ConductionForm {
        self.conduction.unwrap_or(match (self.mechanics, scheme) {
            (Mechanics::Off, Scheme::Implicit) => ConductionForm::Limited,
            (Mechanics::Off, Scheme::Explicit) | (Mechanics::ThermoElastic | Mechanics::Full, _) => {
                ConductionForm::Galerkin
            }
        })
    }
}

/// The Neo-Hooke thermo-elastic solid (4.21)–(4.23) and the mechanical terms of (6.13).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct MechanicsParams {
    /// Compression modulus K (the seed's perfectly elastic solid: 130 MPa). Thermo-elastic
    /// runs only (required there); `"full"` takes K(θ) from E(θ) and ν of the data file.
    pub bulk_modulus_Pa: Option<f64>,
    /// Poisson's ratio ν, μ = 3K(1 − 2ν)/(2(1 + ν)) (8.4); thermo-elastic runs only.
    pub poisson_ratio: Option<f64>,
    /// Thermal expansion coefficient α_θ of J_θ = exp(3 α_θ (θ − θ0)) (4.2); thermo-elastic
    /// runs only (required there), `"full"` takes (8.5) from the data file.
    pub expansion_1_K: Option<f64>,
    /// Stress-free reference temperature θ0 (4.2); thermo-elastic runs only.
    pub reference_temperature_K: Option<f64>,
    /// Inertia M a with Newmark γ = 0.5, β = 0.25 (6.20); `false` solves each step
    /// quasi-statically (no M a term: a body needs enough fixed components then).
    #[serde(default = "yes")]
    pub inertia: bool,
    /// Penalty ε_s of the stabilization (6.35) (table 8.2: 1e-8 N); 0 turns it off.
    #[serde(default = "default_stabilization")]
    pub stabilization_N: f64,
    /// Body force per unit mass b̂ (gravity) (6.16).
    #[serde(default)]
    pub gravity_m_s2: [f64; 3],
    /// Prescribed displacement components on faces or whole surfaces.
    #[serde(default)]
    pub fixed: Vec<FixedDisplacement>,
    /// Rigid walls (6.47)–(6.48): `[[mechanics.wall]]`.
    #[serde(default, rename = "wall")]
    pub walls: Vec<RigidWall>,
}

impl MechanicsParams {
    /// The keys of the thermo-elastic solid, which `"full"` takes from the data file.
    pub const SOLID_KEYS: [&'static str; 4] =
        ["bulk_modulus_Pa", "poisson_ratio", "expansion_1_K", "reference_temperature_K"];

    /// ν of the thermo-elastic solid (default 0.25).
    pub fn poisson(&self) -> f64 {
        self.poisson_ratio.unwrap_or_else(default_poisson)
    }

    /// θ0 of the thermo-elastic solid (default 300 K).
    pub fn reference_temperature(&self) -> f64 {
        self.reference_temperature_K.unwrap_or_else(default_ambient)
    }

    /// Which of [`Self::SOLID_KEYS`] the scene sets.
    pub fn solid_keys_set(&self) -> Vec<&'static str> {
        let set = [
            self.bulk_modulus_Pa.is_some(),
            self.poisson_ratio.is_some(),
            self.expansion_1_K.is_some(),
            self.reference_temperature_K.is_some(),
        ];
        Self::SOLID_KEYS.iter().zip(set).filter(|(_, s)| *s).map(|(k, _)| *k).collect()
    }
}

/// A rigid wall held against the nodes of a face by the penalty force ε_c g_I n (6.47), with
/// the gap g_I = (x_I − X_I)·n from each node's initial position X_I (6.48).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct RigidWall {
    /// Body.
    pub body: String,
    /// Face of a box: `"x-" "x+" "y-" "y+" "z-" "z+"`; absent = the whole surface.
    pub face: Option<String>,
    /// The wall normal n (normalized; not zero).
    pub normal: [f64; 3],
    /// Penalty ε_c (table 8.2: 3e6 N/m).
    #[serde(default = "default_wall_penalty")]
    pub penalty_N_m: f64,
}

/// u_i = ū_i for the components `components` of the nodes of a body's face or surface.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixedDisplacement {
    /// Body.
    pub body: String,
    /// Face of a box: `"x-" "x+" "y-" "y+" "z-" "z+"`; absent = the whole surface.
    pub face: Option<String>,
    /// Which components are fixed: any of `x`, `y`, `z` (default all three).
    #[serde(default = "default_components")]
    pub components: String,
    /// The prescribed displacement ū (only the fixed components are read).
    #[serde(default)]
    pub displacement_m: [f64; 3],
    /// Reach ū linearly over this time from t = 0 (absent: held from the first step), so that
    /// a halved step also halves the imposed increment.
    pub ramp_s: Option<f64>,
}

/// The mechanical model, `physics.mechanics` (kebab-case in scenes).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mechanics {
    /// Thermal only: one dof (θ) per node.
    #[default]
    Off,
    /// Thermo-elasticity (6.13)–(6.21): four dofs (ux uy uz θ) per node, implicit.
    ThermoElastic,
    /// The phase-change model of chapter 4 on the thermo-elastic run: J2 plasticity with
    /// thermal softening, Bingham visco-plasticity, the Newtonian liquid and fading memory
    /// ([`crate::physics::constitutive`]), parameters from the material data file.
    Full,
}

impl Mechanics {
    /// The scene spellings, in declaration order.
    pub const NAMES: [&'static str; 3] = ["off", "thermo-elastic", "full"];

    /// Whether the run solves momentum (four dofs per node).
    pub fn is_mechanical(self) -> bool {
        self != Mechanics::Off
    }

    /// The scene spelling of this choice.
    pub fn name(self) -> &'static str {
        match self {
            Mechanics::Off => Self::NAMES[0],
            Mechanics::ThermoElastic => Self::NAMES[1],
            Mechanics::Full => Self::NAMES[2],
        }
    }
}

/// By hand rather than derived, so that the former boolean (`mechanics = true`) gets a message
/// that names the accepted strings instead of serde's "expected enum Mechanics".
impl<'de> Deserialize<'de> for Mechanics {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Mechanics;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "\"off\" | \"thermo-elastic\" | \"full\"")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Mechanics, E> {
                match v {
                    "off" => Ok(Mechanics::Off),
                    "thermo-elastic" => Ok(Mechanics::ThermoElastic),
                    "full" => Ok(Mechanics::Full),
                    "melt-pool" => Err(E::custom(
                        "\"melt-pool\" (momentum in the melt pool and a band of solid only) is not built yet: \
                         use \"full\"",
                    )),
                    _ => Err(E::unknown_variant(v, &Mechanics::NAMES)),
                }
            }
            fn visit_bool<E: serde::de::Error>(self, v: bool) -> Result<Mechanics, E> {
                Err(E::custom(format!(
                    "is a choice, not a switch: expected \"off\" | \"thermo-elastic\" | \"full\", got the boolean {v}{}",
                    if v { "" } else { " (write \"off\")" }
                )))
            }
        }
        d.deserialize_any(V)
    }
}

/// How latent heat enters the lumped capacity.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CapacityForm {
    /// Nodal enthalpy advanced and inverted: energy-exact across the melting interval.
    #[default]
    Enthalpy,
    /// The seed's (6.4) with c at the previous step's temperatures.
    Seed,
}

/// Time integration.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Time {
    /// Simulated end time.
    pub end_s: f64,
    /// Time step.
    pub dt_s: f64,
    /// Scheme.
    #[serde(default)]
    pub scheme: Scheme,
    /// Implicit time integrator: the seed's backward Euler, or variable-step BDF2
    /// ([`crate::solver::thermal::Bdf2`]); implicit thermal runs only.
    #[serde(default)]
    pub integrator: Integrator,
    /// Explicit steps above the stability bound: substep or refuse.
    #[serde(default)]
    pub over_limit: OverLimit,
    /// The explicit stability bound: Gershgorin on the assembled rows of C⁻¹(K + D), a bound
    /// that always holds, or a power iteration on them at setup (closer to the largest stable
    /// step, with a safety margin since it approaches λ_max from below); Galerkin conduction only.
    #[serde(default)]
    pub stable_step: StableStep,
    /// End the run at the cooling time (`diagnostics.cooled_within_K`) instead of at `end_s`
    /// if it comes first.
    #[serde(default)]
    pub stop_when_cooled: bool,
    /// Most explicit substeps per step before a run is refused (a tiny stable step means
    /// nearly coincident nodes).
    #[serde(default = "default_max_substeps")]
    pub max_substeps: u64,
}

/// Time scheme.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scheme {
    /// Forward Euler (6.9).
    #[default]
    Explicit,
    /// Backward Euler / Newton on PETSc.
    Implicit,
}

/// Time integrator of the implicit thermal step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Integrator {
    /// Backward Euler (the seed's implicit step), first order.
    #[default]
    BackwardEuler,
    /// Variable-step BDF2 in enthalpy form, second order; its first step is backward Euler.
    Bdf2,
}

/// How the explicit stability bound 2/λ_max(C⁻¹(K + D)) is estimated.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StableStep {
    /// Gershgorin on the assembled rows: an upper bound of λ_max, so a step that is always
    /// stable (0.66 of the largest stable step on the bench box).
    #[default]
    Gershgorin,
    /// [`POWER_ITERATIONS`] power iterations on the whole cloud's rows at
    /// setup, the step taken [`POWER_STEP_MARGIN`] of 2/λ (0.99 of the largest
    /// stable step before the margin on the bench box), never below the Gershgorin step.
    Power,
}

/// What an explicit step above the stability bound does.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OverLimit {
    /// Split the step into stable substeps (logged).
    #[default]
    Substep,
    /// Refuse to run.
    Refuse,
}

/// Output cadence.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Output {
    /// XDMF field output every N steps (0 = only the last step).
    #[serde(default)]
    pub fields_every_steps: u64,
    /// Quantities of interest to the CSV every N steps.
    #[serde(default = "default_qoi_every")]
    pub qoi_every_steps: u64,
    /// XDMF field output every this much simulated time as well (at the first step at or
    /// past each multiple).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fields_every_s: Option<f64>,
    /// Checkpoint every N steps (0 = only the final one).
    #[serde(default)]
    pub checkpoint_every_steps: u64,
    /// Checkpoint every this much simulated time as well (at the first step at or past each
    /// multiple).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint_every_s: Option<f64>,
    /// Checkpoint when this much wall-clock time has passed since the start or the last
    /// checkpoint (so a cluster job checkpoints before its limit); the ranks agree on the step
    /// by an all-reduce.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint_wall_s: Option<f64>,
    /// Checkpoints kept.
    #[serde(default = "default_keep")]
    pub keep_checkpoints: u32,
    /// Progress line period on non-terminals.
    #[serde(default = "default_progress")]
    pub progress_every_s: f64,
    /// With `laser.source = "rays"`: at every field step also write the rays in flight as a
    /// second ParaView series, `fields/rays.xdmf` (positions, energy, direction, reflections,
    /// level and index of each ray).
    #[serde(default)]
    pub rays: bool,
}

impl Default for Output {
    fn default() -> Self {
        Self {
            fields_every_steps: 0,
            fields_every_s: None,
            qoi_every_steps: default_qoi_every(),
            checkpoint_every_steps: 0,
            checkpoint_every_s: None,
            checkpoint_wall_s: None,
            keep_checkpoints: default_keep(),
            progress_every_s: default_progress(),
            rays: false,
        }
    }
}

/// Solver settings.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Solver {
    /// PETSc options, e.g. `"-ksp_type cg -pc_type gamg"`; the command line overrides them.
    #[serde(default)]
    pub petsc_options: String,
    /// Seed of every random choice (ray placement, packing).
    #[serde(default)]
    pub seed: u64,
    /// Newton's tolerances and limits (implicit steps).
    #[serde(default)]
    pub newton: Newton,
}

/// Newton's method of an implicit step: convergence tests, line search and the limits after
/// which a step is cut or the run gives up. KSP options go by prefix (`-thermal_ksp_type`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Newton {
    /// Converged when ‖F‖∞ ≤ rtol · max(max_I |H_I^n|, |Δt P|), the residual against the
    /// stored energy and the step's input (after at least one update).
    #[serde(default = "default_newton_rtol")]
    pub rtol: f64,
    /// Also converged when the energy norm |δx·F| falls below this fraction of the first
    /// iteration's; 0 = this test is off.
    #[serde(default)]
    pub energy_rtol: f64,
    /// Iterations before a step counts as diverged.
    #[serde(default = "default_newton_max_iterations")]
    pub max_iterations: u32,
    /// Relative tolerance of each linear solve (KSP rtol).
    #[serde(default = "default_ksp_rtol")]
    pub ksp_rtol: f64,
    /// Krylov iterations per linear solve at most.
    #[serde(default = "default_ksp_max_iterations")]
    pub ksp_max_iterations: u32,
    /// Line search on each Newton update.
    #[serde(default)]
    pub line_search: LineSearch,
    /// With `physics.conduction = "limited"`: residual evaluations of a step during which the
    /// flux limiter follows the iterate; it is frozen after them, so Newton converges on a
    /// smooth residual.
    #[serde(default = "default_limiter_iterations")]
    pub limiter_iterations: u32,
    /// With `physics.conduction = "limited"`, implicit: a converged step whose frozen α lets
    /// a node overshoot its neighbours by more than this (the bound excess of
    /// [`crate::physics::limiter::bound_excess`], K) tightens α to the limiter at the
    /// solution and solves again, so the discrete maximum principle holds at θ^{n+1}.
    #[serde(default = "default_limiter_tolerance_K")]
    pub limiter_tolerance_K: f64,
    /// Such tightening passes per step at most (then the step is taken with what it has, and
    /// counted in summary.json); 0 (the default) = never tighten (α stays frozen after
    /// `limiter_iterations`). 20 holds the maximum principle at large Δt; see
    /// docs/accuracy.md for what it costs.
    #[serde(default = "default_limiter_passes")]
    pub limiter_passes: u32,
    /// How long a preconditioner is kept (`KSPSetReusePreconditioner`; rebuilt when a solve
    /// fails with it): `false` (every tangent gets its own), `true` or `"step"` (a step's
    /// first tangent serves its later Newton iterations), `"run"` (kept across steps until
    /// Δt changes or a solve fails).
    #[serde(default)]
    pub reuse_preconditioner: PcReuse,
    /// Steps whose system is linear in θ (constant properties, Galerkin conduction, no
    /// radiation; decided once from the terms): `"reuse"` solves them with one Newton update
    /// and keeps their tangent and preconditioner while Δt is unchanged, `"reassemble"` takes
    /// one update on a tangent assembled every step, `"newton"` treats them as nonlinear.
    #[serde(default)]
    pub linear_steps: LinearSteps,
    /// Halvings of a line-search step at most.
    #[serde(default = "default_line_search_max_halvings")]
    pub line_search_max_halvings: u32,
    /// Cuts of Δt (by half) after a diverged step before the run fails.
    #[serde(default = "default_max_dt_cuts")]
    pub max_dt_cuts: u32,
}

impl Default for Newton {
    fn default() -> Self {
        Self {
            rtol: default_newton_rtol(),
            energy_rtol: 0.0,
            max_iterations: default_newton_max_iterations(),
            ksp_rtol: default_ksp_rtol(),
            ksp_max_iterations: default_ksp_max_iterations(),
            line_search: LineSearch::default(),
            reuse_preconditioner: PcReuse::default(),
            linear_steps: LinearSteps::default(),
            limiter_iterations: default_limiter_iterations(),
            limiter_tolerance_K: default_limiter_tolerance_K(),
            limiter_passes: default_limiter_passes(),
            line_search_max_halvings: default_line_search_max_halvings(),
            max_dt_cuts: default_max_dt_cuts(),
        }
    }
}

/// How long the preconditioner of a Newton tangent is kept (`solver.newton.reuse_preconditioner`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum PcReuse {
    /// Every tangent gets its own preconditioner (`false`).
    #[default]
    Never,
    /// A step's first tangent's preconditioner serves its later iterations (`true`, `"step"`).
    Step,
    /// Kept across iterations and steps until Δt changes or a solve fails with it (`"run"`).
    Run,
}

impl Serialize for PcReuse {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Never => s.serialize_bool(false),
            Self::Step => s.serialize_str("step"),
            Self::Run => s.serialize_str("run"),
        }
    }
}

impl<'de> Deserialize<'de> for PcReuse {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = PcReuse;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("false, true, \"step\" or \"run\"")
            }
            fn visit_bool<E: serde::de::Error>(self, v: bool) -> Result<PcReuse, E> {
                Ok(if v { PcReuse::Step } else { PcReuse::Never })
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<PcReuse, E> {
                match v {
                    "step" => Ok(PcReuse::Step),
                    "run" => Ok(PcReuse::Run),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// What Newton does with a step whose system is linear in θ (`solver.newton.linear_steps`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LinearSteps {
    /// One update, on the tangent and preconditioner of the previous step while Δt is the same.
    #[default]
    Reuse,
    /// One update, on a tangent and preconditioner built every step (for comparisons).
    Reassemble,
    /// Newton's convergence test as for a nonlinear system, a tangent per iteration.
    Newton,
}

/// Line search of a Newton update δx.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LineSearch {
    /// Backtracking: halve the step while ‖F(x + αδx)‖₂ > (1 − 10⁻⁴ α) ‖F(x)‖₂ (Armijo on
    /// ‖F‖₂²); a full step that decreases the residual is taken as it is. On plate-track-ci
    /// it halves 22 updates and saves the 3 dt cuts of the full-step method.
    Backtrack,
    /// Always the full step: the thermal default, so that thermal results stay those of
    /// the full-step method bitwise.
    #[default]
    None,
}

/// Diagnostics needing geometry input.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Diagnostics {
    /// Box of the gap indicator (8.12): lower corner.
    pub gap_box_min_m: Option<[f64; 3]>,
    /// Track the cooling time `cooling_time_s`: the first step end after irradiation with
    /// every node within this many kelvin of `boundary.ambient_K` (§8.5: 10 K).
    pub cooled_within_K: Option<f64>,
    /// Box of the gap indicator (8.12): upper corner.
    pub gap_box_max_m: Option<[f64; 3]>,
    /// Named probes `[[diagnostics.probe]]` (thermo-elastic runs): u and θ interpolated at a
    /// fixed point in space, Σ N_I(x) u_I with LME shape functions at x, in qoi.csv.
    #[serde(default, rename = "probe")]
    pub probes: Vec<Probe>,
    /// `[diagnostics.surface]`: the free-surface geometry of fig. 6.2 (#17) as fields and
    /// QoIs of a thermal run; the table's presence turns it on, its keys and defaults are those
    /// of [`crate::physics::surface::SurfaceParams`] (color "volume" | "mass", gradient
    /// "level-set" | "seed", curvature "principal" | "divergence", smoothing_passes,
    /// curvature_passes, cutoff_c_m, radius_factor, surface_level, delta "level-set-area" |
    /// "band" | "band-area" | "color", depth_correction, parallel_area, delta_passes,
    /// csf_gamma_N_m).
    pub surface: Option<crate::physics::surface::SurfaceParams>,
}

/// A probe: a name (letters, digits, `_`, `-`) and a point in space.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Probe {
    /// Name, used in the CSV column names `probe_<name>_...`.
    pub name: String,
    /// Where [m].
    pub position_m: [f64; 3],
}

/// Stack test parameters.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StackTest {
    /// Unknowns of the distributed 1D Poisson problem solved with KSP.
    pub unknowns: usize,
    /// Rows of the dataset written and read back collectively with HDF5.
    #[serde(default = "default_h5_rows")]
    pub hdf5_rows: usize,
}

fn one() -> f64 {
    1.0
}
fn yes() -> bool {
    true
}
fn default_alpha_ext() -> f64 {
    1.8
}
fn default_c_enla() -> f64 {
    1.1
}
fn default_gamma_lme() -> f64 {
    1.2
}
fn default_max_enlarge() -> u32 {
    40
}
fn default_ambient() -> f64 {
    300.0
}
fn default_poisson() -> f64 {
    0.25
}
fn default_stabilization() -> f64 {
    1e-8
}
fn default_wall_penalty() -> f64 {
    3e6
}
fn default_components() -> String {
    "xyz".to_owned()
}
fn default_qoi_every() -> u64 {
    10
}
fn default_keep() -> u32 {
    3
}
fn default_progress() -> f64 {
    10.0
}
fn default_h5_rows() -> usize {
    1000
}
fn default_max_substeps() -> u64 {
    10_000
}
/// Power iterations of `time.stable_step = "power"` (the Rayleigh quotient reached 0.99997
/// λ_max after 500 on a 125-node cube, 0.991 of the bisected step after 200 on the bench box).
pub const POWER_ITERATIONS: usize = 300;
/// The fraction of 2/λ that `time.stable_step = "power"` takes: the power iteration approaches
/// λ_max from below.
pub const POWER_STEP_MARGIN: f64 = 0.9;
fn default_newton_rtol() -> f64 {
    1e-13
}
fn default_newton_max_iterations() -> u32 {
    30
}
fn default_ksp_rtol() -> f64 {
    1e-13
}
fn default_ksp_max_iterations() -> u32 {
    10_000
}
fn default_line_search_max_halvings() -> u32 {
    8
}
fn default_limiter_iterations() -> u32 {
    3
}
fn default_limiter_tolerance_K() -> f64 {
    1e-2
}
fn default_limiter_passes() -> u32 {
    // Off by default: the passes hold the discrete maximum principle at large Δt but make the
    // step sensitive to round-off (docs/accuracy.md: 1 vs 2 ranks drift to 3e-5 in nodal θ
    // over the main job's 80 steps, against 5e-13 without them).
    0
}
fn default_max_dt_cuts() -> u32 {
    12
}
