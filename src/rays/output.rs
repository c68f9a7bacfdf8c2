//! Ray data for field output: positions and per-ray arrays in the form the XDMF writer of
//! `meltpoint-io` takes (`PointGrid { positions: 3 × n, arrays }`).

use super::state::RayState;

/// A snapshot of the rays in flight.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RayOutput {
    /// Positions, ray-major.
    pub positions: Vec<[f64; 3]>,
    /// Energies [J].
    pub energy_j: Vec<f64>,
    /// Unit directions.
    pub direction: Vec<[f64; 3]>,
    /// Reflection counts.
    pub reflections: Vec<u64>,
    /// Level of each ray.
    pub level: Vec<u64>,
    /// Index within the level.
    pub index: Vec<u64>,
}

impl RayOutput {
    /// Snapshot of `rays`.
    pub fn from_state(rays: &RayState) -> RayOutput {
        RayOutput {
            positions: rays.position.clone(),
            energy_j: rays.energy.clone(),
            direction: rays.direction.clone(),
            reflections: rays.reflections.iter().map(|&r| r as u64).collect(),
            level: rays.level.clone(),
            index: rays.index.iter().map(|&i| i as u64).collect(),
        }
    }
    /// Positions flattened `x, y, z` per ray, as `PointGrid::positions` wants them.
    pub fn positions_flat(&self) -> Vec<f64> {
        self.positions.iter().flat_map(|p| p.iter().copied()).collect()
    }
    /// Directions flattened, a width-3 array.
    pub fn directions_flat(&self) -> Vec<f64> {
        self.direction.iter().flat_map(|p| p.iter().copied()).collect()
    }
}
