//! Ray tracing of the laser and its coupling to the material points (chapter 7, §5.1).
//!
//! The beam is cut into levels of `n_rpl` rays created every `Δt_r` (5.6)–(5.7) at random
//! positions of the spot (counter-based generator keyed by `(seed, level, index)`), on a plane
//! one detection radius above the highest point, moving along the laser axis at the reduced
//! speed of (7.2) and advanced once per thermal step (5.8). The first material point whose
//! detection sphere `r_det = v_p^{1/3}` contains a ray detects it (smallest global id on ties);
//! an incident ray (`n_r · n_refl < 0`, fig. 7.4(b)) is reflected specularly at the anchor
//! point (7.7), (7.10)–(7.11) about the smoothed color-gradient normal (6.17)–(6.18),
//! (7.8)–(7.9), keeps the Fresnel fraction (7.12) of its energy, and the rest is spread over
//! the points within `r_abs` with Beer–Lambert weights (7.4). Fig. 7.5 is
//! [`RayTracer::step`].
//!
//! Layout: pure kernels in [`fresnel`], [`kernels`], [`normals`]; the spatial index in
//! [`targets`]; state and tallies in [`state`]; orchestration in [`tracer`]; output in
//! [`output`]. Discretization rules (7.2), (7.5), (7.6) in [`params`].
//!
//! Energy audit: `emitted = absorbed + escaped + terminated + in flight` to round-off
//! (compensated sums in ray-id order), see [`RayAudit`].

pub mod error;
pub mod fresnel;
pub mod kernels;
pub mod normals;
pub mod output;
pub mod params;
pub mod state;
pub mod targets;
pub mod tracer;

pub use error::{RayError, Result};
pub use fresnel::{fresnel, Reflectivity};
pub use normals::{point_normals, point_normals_on, weighted_point_normals};
pub use output::RayOutput;
pub use params::{admissible_speed, default_discretization, NormalWeighting, RayDiscretization, RayParams};
pub use state::{CompensatedSum, RayState, RayTotals};
pub use targets::RayTargets;
pub use tracer::{Beam, RayAudit, RayCheckpoint, RayStepReport, RayTracer};
