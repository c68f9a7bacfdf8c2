//! Volumetric heat sources (5.9): `P(t,r,z)/dv = P(t)·I(r, z)` with `I = I_rad(r)·I_dep(z)`
//! (times a static absorptivity ζ where the model has one).
//!
//! `r` is the lateral distance from the focal midpoint (6.8) and `z` the depth below the top of
//! the irradiated part along the beam (−x3). `I` is per watt of *emitted* power, so its integral
//! over the half-space `z >= 0` is the source's absorptance: ζ for the surface-layer and
//! Beer–Lambert sources, the bed absorptance q(0) − q(λ) for Gusarov.

use serde::{Deserialize, Serialize};

use super::error::{fraction, non_negative, positive, Result};
use super::gusarov::GusarovProfile;
use super::radial::{Radial, RadialKind, RadialParams};

/// A volumetric heat source I(r, z).
pub trait Source: Send + Sync {
    /// Volumetric intensity I(r, z) [1/m³] per watt emitted; 0 for `depth < 0` (above the part)
    /// and beyond the source's depth. `r` is the lateral distance to the focal midpoint (6.8).
    fn intensity(&self, r: f64, depth: f64) -> f64;
    /// ∫_{z>=0} ∫_plane I da dz: the fraction of the emitted power a part that fills the whole
    /// source volume absorbs.
    fn absorptance(&self) -> f64;
    /// Lateral radius beyond which I = 0 (`+∞` if none).
    fn radial_support(&self) -> f64;
    /// Depth beyond which I = 0 (`+∞` if none).
    fn depth_support(&self) -> f64;
}

// ---------------------------------------------------------------------------------------------
// Surface layer

/// Parameters of the surface-layer source: the seed's Gaussian (5.5) is a surface flux
/// `P(t)·I_rad(r)` per area (5.3); in a point cloud it is deposited uniformly in a layer of
/// thickness `d` below the top, `I_dep(z) = 1/d` on `[0, d)`, with a static absorptivity ζ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceLayerParams {
    /// Radial profile (default: Gaussian (5.5)).
    #[serde(default)]
    pub radial: RadialKind,
    /// Beam radius R [m].
    pub radius_m: f64,
    /// Layer thickness d [m], > 0; about one point spacing.
    pub layer_thickness_m: f64,
    /// Static absorptivity ζ ∈ [0, 1].
    pub absorptivity: f64,
}

/// Gaussian (5.5) surface flux deposited in a thin layer, with static absorptivity ζ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceLayerSource {
    radial: Radial,
    thickness: f64,
    zeta: f64,
}

impl SurfaceLayerSource {
    /// Validates `R > 0`, `d > 0`, `ζ ∈ [0, 1]`.
    pub fn new(p: &SurfaceLayerParams) -> Result<Self> {
        Ok(Self {
            radial: Radial::new(&RadialParams { kind: p.radial, radius_m: p.radius_m })?,
            thickness: positive("layer_thickness_m", p.layer_thickness_m)?,
            zeta: fraction("absorptivity", p.absorptivity)?,
        })
    }
}

impl Source for SurfaceLayerSource {
    /// `ζ·I_rad(r)/d` for `0 <= z < d`, (5.3)–(5.5).
    fn intensity(&self, r: f64, depth: f64) -> f64 {
        if !(depth >= 0.0 && depth < self.thickness) {
            return 0.0;
        }
        self.zeta * self.radial.eval(r) / self.thickness
    }
    fn absorptance(&self) -> f64 {
        self.zeta
    }
    fn radial_support(&self) -> f64 {
        self.radial.support()
    }
    fn depth_support(&self) -> f64 {
        self.thickness
    }
}

// ---------------------------------------------------------------------------------------------
// Beer–Lambert

/// Parameters of the Beer–Lambert source (5.13).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeerLambertParams {
    /// Radial profile (default: Gaussian (5.5), as in §7.4).
    #[serde(default)]
    pub radial: RadialKind,
    /// Beam radius R [m].
    pub radius_m: f64,
    /// Extinction coefficient β [1/m], >= 0 (e.g. λ/L of (5.11)₂; 0 gives a uniform profile).
    pub extinction_per_m: f64,
    /// Penetration (powder bed) depth L [m] over which (5.13) is normalized, > 0.
    pub depth_m: f64,
    /// Static absorptivity ζ ∈ [0, 1].
    pub absorptivity: f64,
}

/// Beer–Lambert source (5.13) with static absorptivity ζ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeerLambertSource {
    radial: Radial,
    beta: f64,
    depth: f64,
    zeta: f64,
    /// ζ β / (1 − e^{−βL}), or ζ/L for β = 0.
    coef: f64,
}

impl BeerLambertSource {
    /// Validates `R > 0`, `β >= 0`, `L > 0`, `ζ ∈ [0, 1]`.
    pub fn new(p: &BeerLambertParams) -> Result<Self> {
        let radial = Radial::new(&RadialParams { kind: p.radial, radius_m: p.radius_m })?;
        let beta = non_negative("extinction_per_m", p.extinction_per_m)?;
        let depth = positive("depth_m", p.depth_m)?;
        let zeta = fraction("absorptivity", p.absorptivity)?;
        let bl = beta * depth;
        // β/(1 − e^{−βL}) = (1/L)·βL/(−expm1(−βL)), → 1/L for β → 0.
        let norm = if bl > 0.0 { bl / -(-bl).exp_m1() / depth } else { 1.0 / depth };
        Ok(Self { radial, beta, depth, zeta, coef: zeta * norm })
    }
}

impl Source for BeerLambertSource {
    /// `ζ·I_rad(r)·β(1 − e^{−βL})⁻¹e^{−βz}` for `0 <= z <= L`, (5.13).
    fn intensity(&self, r: f64, depth: f64) -> f64 {
        if !(depth >= 0.0 && depth <= self.depth) {
            return 0.0;
        }
        self.coef * self.radial.eval(r) * (-self.beta * depth).exp()
    }
    fn absorptance(&self) -> f64 {
        self.zeta
    }
    fn radial_support(&self) -> f64 {
        self.radial.support()
    }
    fn depth_support(&self) -> f64 {
        self.depth
    }
}

// ---------------------------------------------------------------------------------------------
// Gusarov

/// Parameters of the Gusarov source (5.10)–(5.11), (C.1); defaults from table 8.2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GusarovParams {
    /// Beam radius R [m] of the bell (5.10).
    pub radius_m: f64,
    /// Optical thickness λ (default 2).
    #[serde(default = "default_lambda")]
    pub optical_thickness: f64,
    /// Hemispherical reflectivity ρ_h ∈ [0, 1) (default 0.7).
    #[serde(default = "default_rho_h")]
    pub hemispherical_reflectivity: f64,
    /// Powder bed depth L [m] (default 40 µm); β = λ/L (5.11)₂.
    #[serde(default = "default_bed_depth")]
    pub bed_depth_m: f64,
}

fn default_lambda() -> f64 {
    2.0
}
fn default_rho_h() -> f64 {
    0.7
}
fn default_bed_depth() -> f64 {
    40e-6
}

impl GusarovParams {
    /// Table 8.2 values (λ = 2, ρ_h = 0.7, L = 40 µm) with beam radius `radius_m`.
    pub fn table_8_2(radius_m: f64) -> Self {
        Self {
            radius_m,
            optical_thickness: default_lambda(),
            hemispherical_reflectivity: default_rho_h(),
            bed_depth_m: default_bed_depth(),
        }
    }
}

/// Gusarov source: bell (5.10) times `β·|dq/dξ(βz)|` (5.11), (C.1) on `0 <= z <= L`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GusarovSource {
    radial: Radial,
    profile: GusarovProfile,
    beta: f64,
    depth: f64,
    absorptance: f64,
}

impl GusarovSource {
    /// Validates `R > 0`, `λ > 0`, `ρ_h ∈ [0, 1)`, `L > 0`.
    pub fn new(p: &GusarovParams) -> Result<Self> {
        let radial = Radial::new(&RadialParams { kind: RadialKind::GusarovBell, radius_m: p.radius_m })?;
        let profile = GusarovProfile::new(p.optical_thickness, p.hemispherical_reflectivity)?;
        let depth = positive("bed_depth_m", p.bed_depth_m)?;
        let beta = profile.lambda() / depth;
        Ok(Self { radial, profile, beta, depth, absorptance: profile.bed_absorptance() })
    }

    /// Extinction coefficient β = λ/L [1/m] (5.11)₂.
    pub fn extinction(&self) -> f64 {
        self.beta
    }

    /// The depth profile's q(ξ), (C.1).
    pub fn profile(&self) -> &GusarovProfile {
        &self.profile
    }

    /// I_dep(z) = β |dq/dξ(βz)| [1/m] for `0 <= z <= L`, (5.11), (C.1).
    pub fn depth_profile(&self, depth: f64) -> f64 {
        if !(depth >= 0.0 && depth <= self.depth) {
            return 0.0;
        }
        self.beta * self.profile.dq_dxi(self.beta * depth).abs()
    }
}

impl Source for GusarovSource {
    /// `I_rad(r)·β|dq/dξ(βz)|`, (5.10)–(5.11), (C.1).
    fn intensity(&self, r: f64, depth: f64) -> f64 {
        let d = self.depth_profile(depth);
        if d == 0.0 {
            return 0.0;
        }
        self.radial.eval(r) * d
    }
    fn absorptance(&self) -> f64 {
        self.absorptance
    }
    fn radial_support(&self) -> f64 {
        self.radial.support()
    }
    fn depth_support(&self) -> f64 {
        self.depth
    }
}

// ---------------------------------------------------------------------------------------------
// Surface flux

/// The surface flux (5.3) seen as a source: `ζ P I_rad(r)` per projected area on the laser-facing
/// surface, applied on the surface triangulation by [`super::surface::SurfaceFlux`]. It has no
/// volumetric part: `intensity` is 0 everywhere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceFluxProfile {
    /// The validated parameters.
    pub params: super::surface::SurfaceFluxParams,
    radial: Radial,
}

impl SurfaceFluxProfile {
    /// Validates `R > 0`, `ζ ∈ [0, 1]`, `subdivisions >= 1`.
    pub fn new(p: &super::surface::SurfaceFluxParams) -> Result<Self> {
        fraction("absorptivity", p.absorptivity)?;
        positive("subdivisions", p.subdivisions as f64)?;
        Ok(Self { params: *p, radial: Radial::new(&RadialParams { kind: p.radial, radius_m: p.radius_m })? })
    }
}

impl Source for SurfaceFluxProfile {
    /// 0: the flux enters through the surface, not the volume.
    fn intensity(&self, _r: f64, _depth: f64) -> f64 {
        0.0
    }
    fn absorptance(&self) -> f64 {
        self.params.absorptivity
    }
    fn radial_support(&self) -> f64 {
        self.radial.support()
    }
    fn depth_support(&self) -> f64 {
        0.0
    }
}

// ---------------------------------------------------------------------------------------------
// Choice

/// Which volumetric source a scene asks for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SourceParams {
    /// Gaussian (5.5) surface flux in a thin layer.
    SurfaceLayer(SurfaceLayerParams),
    /// Beer–Lambert (5.13).
    BeerLambert(BeerLambertParams),
    /// Gusarov (5.10)–(5.11), (C.1).
    Gusarov(GusarovParams),
    /// Surface flux (5.3) on the laser-facing surface triangulation.
    SurfaceFlux(super::surface::SurfaceFluxParams),
}

/// A validated source of any kind (static dispatch).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VolumetricSource {
    /// See [`SurfaceLayerSource`].
    SurfaceLayer(SurfaceLayerSource),
    /// See [`BeerLambertSource`].
    BeerLambert(BeerLambertSource),
    /// See [`GusarovSource`].
    Gusarov(GusarovSource),
    /// See [`SurfaceFluxProfile`].
    SurfaceFlux(SurfaceFluxProfile),
}

impl VolumetricSource {
    /// Validates `p` and builds the source.
    pub fn new(p: &SourceParams) -> Result<Self> {
        Ok(match p {
            SourceParams::SurfaceLayer(q) => Self::SurfaceLayer(SurfaceLayerSource::new(q)?),
            SourceParams::BeerLambert(q) => Self::BeerLambert(BeerLambertSource::new(q)?),
            SourceParams::Gusarov(q) => Self::Gusarov(GusarovSource::new(q)?),
            SourceParams::SurfaceFlux(q) => Self::SurfaceFlux(SurfaceFluxProfile::new(q)?),
        })
    }

    fn inner(&self) -> &dyn Source {
        match self {
            Self::SurfaceLayer(s) => s,
            Self::BeerLambert(s) => s,
            Self::Gusarov(s) => s,
            Self::SurfaceFlux(s) => s,
        }
    }
}

impl Source for VolumetricSource {
    fn intensity(&self, r: f64, depth: f64) -> f64 {
        match self {
            Self::SurfaceLayer(s) => s.intensity(r, depth),
            Self::BeerLambert(s) => s.intensity(r, depth),
            Self::Gusarov(s) => s.intensity(r, depth),
            Self::SurfaceFlux(s) => s.intensity(r, depth),
        }
    }
    fn absorptance(&self) -> f64 {
        self.inner().absorptance()
    }
    fn radial_support(&self) -> f64 {
        self.inner().radial_support()
    }
    fn depth_support(&self) -> f64 {
        self.inner().depth_support()
    }
}
