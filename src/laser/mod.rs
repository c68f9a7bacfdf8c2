//! Laser heat input (chapter 5, §6.1, §7.4–7.5): power in time, scan path (straight tracks,
//! or a scan strategy of [`strategy`] expanded into them), radial profiles, volumetric sources
//! and the absorbed power per material point.
//!
//! This module depends on nothing else in meltpoint but the counter-based generator of
//! [`crate::geometry::random`] (island order of [`strategy`]): it has its own parameter structs (serde),
//! which the scene fills. Units are SI. The beam points along −x3; `r` is the lateral distance
//! to the focal midpoint and `z` the depth below the top of the irradiated part (6.8).
//!
//! A step `[t0, t1)` of the thermal solver:
//! 1. [`Laser::deposits`] cuts the step into lit pieces (one per track it overlaps), each with the
//!    exact emitted energy ∫P dt of (5.2) over the piece and the spot at the piece's midpoint
//!    (midpoint rule in time for the motion; the energy itself is exact).
//! 2. Depths per point: [`column_top_depths`] (or [`depths_below_plane`]).
//! 3. [`point_powers`] with `power_w = deposit.step_power_w` fills `P_p` (6.7) such that
//!    `Σ_p P_p (t1 − t0)` is the energy the part absorbs in the step; the solver adds `N_I P_p`
//!    to node I (6.6). Several deposits of one step add up.
//!
//! A surface flux (5.3) ([`surface`], source kind [`SourceParams::SurfaceFlux`]) has no
//! volumetric part: step 3 is [`SurfaceFlux::nodal_powers`] on the laser-facing surface
//! triangulation instead.

pub mod deposit;
pub mod error;
pub mod gusarov;
pub mod path;
pub mod power;
pub mod quadrature;
pub mod radial;
pub mod source;
pub mod strategy;
pub mod surface;

use serde::{Deserialize, Serialize};

pub use deposit::{column_top_depths, depths_below_plane, ordered_sum, point_powers, PointPowerSummary};
pub use error::{LaserError, Result};
pub use gusarov::GusarovProfile;
pub use path::{LitInterval, PathSummary, ScanPath, ScanPathParams, TrackParams};
pub use power::{PowerParams, PowerSchedule, PulseParams};
pub use radial::{Radial, RadialKind, RadialParams};
pub use source::{
    BeerLambertParams, BeerLambertSource, GusarovParams, GusarovSource, Source, SourceParams,
    SurfaceFluxProfile, SurfaceLayerParams, SurfaceLayerSource, VolumetricSource,
};
pub use strategy::{ContourOrder, HatchParams, HatchPattern, IslandOrder, StrategyError};
pub use surface::{SurfaceFlux, SurfaceFluxParams, SurfacePowerSummary, SurfaceTriangle, TriangleRule};

/// Everything a scene says about the laser.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaserParams {
    /// Power in time (5.1)–(5.2).
    pub power: PowerParams,
    /// Scan path.
    pub path: ScanPathParams,
    /// Volumetric source (5.9)–(5.13).
    pub source: SourceParams,
    /// Overlap correction of §7.4 as discrete renormalization (see [`point_powers`]).
    #[serde(default)]
    pub renormalize: bool,
}

/// Energy emitted on one lit piece of a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Deposit {
    /// Exact emitted energy ∫P dt over the lit piece [J] (5.2).
    pub energy_j: f64,
    /// `energy_j / (t1 − t0)` of the whole step [W]: the power to hand to [`point_powers`] so
    /// that point powers times the step length give the step's energy.
    pub step_power_w: f64,
    /// Spot center at the midpoint of the lit piece (x1, x2) [m].
    pub spot_xy: [f64; 2],
    /// Spot center at the end of the lit piece [m].
    pub spot_end_xy: [f64; 2],
    /// The lit piece `[from, to)` [s].
    pub lit_s: [f64; 2],
}

/// A validated laser: power schedule, scan path and source.
#[derive(Debug, Clone, PartialEq)]
pub struct Laser {
    /// P(t).
    pub power: PowerSchedule,
    /// x_laser(t).
    pub path: ScanPath,
    /// I(r, z).
    pub source: VolumetricSource,
    /// Overlap correction on/off.
    pub renormalize: bool,
}

impl Laser {
    /// Validates all parameters.
    pub fn new(p: &LaserParams) -> Result<Self> {
        Ok(Self {
            power: PowerSchedule::new(&p.power)?,
            path: ScanPath::new(&p.path)?,
            source: VolumetricSource::new(&p.source)?,
            renormalize: p.renormalize,
        })
    }

    /// Whether the laser emits at `t`: on the path and P(t) > 0.
    pub fn is_on(&self, t: f64) -> bool {
        self.path.is_on(t) && self.power.power(t) > 0.0
    }

    /// The lit pieces of the step `[t0, t1)` with their exact energies (zero-energy pieces, e.g.
    /// between pulses or after `off_after_s`, are dropped).
    pub fn deposits(&self, t0: f64, t1: f64) -> Vec<Deposit> {
        let dt = t1 - t0;
        self.path
            .lit_intervals(t0, t1)
            .into_iter()
            .filter_map(|l| {
                let e = self.power.energy(l.t0, l.t1);
                (e > 0.0).then(|| Deposit {
                    energy_j: e,
                    step_power_w: e / dt,
                    spot_xy: l.spot_xy,
                    spot_end_xy: l.end_xy,
                    lit_s: [l.t0, l.t1],
                })
            })
            .collect()
    }
}
