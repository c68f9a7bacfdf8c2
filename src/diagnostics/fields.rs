//! Field output for ParaView: XDMF 3 + HDF5 through `meltpoint_io::XdmfSeries`.
//!
//! Each output step writes `fields/field_<step:06>.h5` with two point clouds:
//!
//! - `nodes`: `positions [n, 3]`, `temperature [n]` (K), `gid [n]` (global ids);
//! - `points` (material points): `positions [p, 3]`, `temperature [p]` (K, interpolated
//!   from the nodes), `phase [p]` (u8: 0 solid, 1 mushy, 2 liquid, 3 vapor), `gid [p]`,
//!
//! with `[diagnostics.surface]` also the surface fields of [`super::surface`] (nodes `surface`,
//! `normal`, `color_gradient`, `phi`; points `surface`, `normal`, `kappa`, `kappa_div`,
//! `mean_curvature`),
//!
//! each rank writing its owned rows after those of the lower ranks,
//!
//! and rewrites `fields/field.xdmf` (open it with ParaView's "XDMF Reader").

use std::path::{Path, PathBuf};

use meltpoint_io::{ArrayData, IoError, PointArray, PointGrid, XdmfSeries};

use crate::material::{Phase, Thermal};

/// Base name of the series (`field.xdmf`, `field_NNNNNN.h5`).
pub const SERIES: &str = "field";

/// Phase as the stored code 0..3.
pub fn phase_code(p: Phase) -> u8 {
    match p {
        Phase::Solid => 0,
        Phase::Mushy => 1,
        Phase::Liquid => 2,
        Phase::Vapor => 3,
    }
}

/// Base name of the ray series (`rays.xdmf`, `rays_NNNNNN.h5`), with `output.rays`.
pub const RAY_SERIES: &str = "rays";

/// The field series in `dir`: resumed after a restart from `restart_step` (later steps are
/// dropped) when a series is already there, else a new one.
pub fn series(dir: &Path, restart_step: Option<u64>) -> Result<XdmfSeries, IoError> {
    named_series(dir, SERIES, restart_step)
}

/// [`series`] for the series `name` (the fields or the rays).
pub fn named_series(dir: &Path, name: &str, restart_step: Option<u64>) -> Result<XdmfSeries, IoError> {
    match restart_step {
        Some(s) if dir.join(format!("{name}.xdmf.json")).exists() => XdmfSeries::resume(dir, name, s),
        _ => Ok(XdmfSeries::new(dir, name)),
    }
}

/// Writes the rays in flight as one step of the ray series (collective; the ray state is the
/// same on every rank, so rank 0 writes the rows and the others pass `None`). The cloud `rays`
/// holds `positions [r, 3]`, `energy_J [r]`, `direction [r, 3]`, `reflections [r]`,
/// `level [r]`, `index [r]` — zero rows when no ray is in flight.
pub fn write_rays<C: mpi::traits::Communicator>(
    series: &mut XdmfSeries,
    comm: &C,
    step: u64,
    time: f64,
    rays: Option<&crate::rays::RayOutput>,
) -> Result<PathBuf, IoError> {
    let empty = crate::rays::RayOutput::default();
    let r = rays.unwrap_or(&empty);
    let x = r.positions_flat();
    let d = r.directions_flat();
    let grids = [PointGrid {
        name: "rays",
        positions: &x,
        arrays: vec![
            PointArray { name: "energy_J", width: 1, data: ArrayData::F64(&r.energy_j) },
            PointArray { name: "direction", width: 3, data: ArrayData::F64(&d) },
            PointArray { name: "reflections", width: 1, data: ArrayData::U64(&r.reflections) },
            PointArray { name: "level", width: 1, data: ArrayData::U64(&r.level) },
            PointArray { name: "index", width: 1, data: ArrayData::U64(&r.index) },
        ],
    }];
    series.write_step(comm, step, time, &grids)
}

/// One rank's owned entities of a point cloud.
#[derive(Debug, Clone, Copy)]
pub struct Owned<'a> {
    /// Global ids.
    pub gid: &'a [u64],
    /// Positions.
    pub position: &'a [[f64; 3]],
    /// Temperatures [K].
    pub temperature: &'a [f64],
}

/// Writes one step (collective over `comm`: every rank passes its owned nodes and points, which
/// follow those of the lower ranks in the file; `gid` arrays map the rows to the entities),
/// with the surface fields when `surface` is given (on every rank or none).
#[allow(clippy::too_many_arguments)]
pub fn write_step<C: mpi::traits::Communicator>(
    series: &mut XdmfSeries,
    comm: &C,
    step: u64,
    time: f64,
    material: &Thermal,
    nodes: Owned<'_>,
    points: Owned<'_>,
    surface: Option<&super::surface::SurfaceReport>,
) -> Result<PathBuf, IoError> {
    let node_x: Vec<f64> = nodes.position.iter().flatten().copied().collect();
    let point_x: Vec<f64> = points.position.iter().flatten().copied().collect();
    let phase: Vec<u8> = points.temperature.iter().map(|&t| phase_code(material.phase(t))).collect();
    let grids = [
        PointGrid {
            name: "nodes",
            positions: &node_x,
            arrays: vec![
                PointArray { name: "temperature", width: 1, data: ArrayData::F64(nodes.temperature) },
                PointArray { name: "gid", width: 1, data: ArrayData::U64(nodes.gid) },
            ],
        },
        PointGrid {
            name: "points",
            positions: &point_x,
            arrays: vec![
                PointArray { name: "temperature", width: 1, data: ArrayData::F64(points.temperature) },
                PointArray { name: "phase", width: 1, data: ArrayData::U8(&phase) },
                PointArray { name: "gid", width: 1, data: ArrayData::U64(points.gid) },
            ],
        },
    ];
    let mut grids = grids;
    if let Some(s) = surface {
        grids[0].arrays.extend([
            PointArray { name: "surface", width: 1, data: ArrayData::U8(&s.node_surface) },
            PointArray { name: "normal", width: 3, data: ArrayData::F64(&s.node_normal) },
            PointArray { name: "color_gradient", width: 3, data: ArrayData::F64(&s.node_color_gradient) },
            PointArray { name: "phi", width: 1, data: ArrayData::F64(&s.node_phi) },
        ]);
        grids[1].arrays.extend([
            PointArray { name: "surface", width: 1, data: ArrayData::U8(&s.point_surface) },
            PointArray { name: "normal", width: 3, data: ArrayData::F64(&s.point_normal) },
            PointArray { name: "kappa", width: 1, data: ArrayData::F64(&s.point_kappa) },
            PointArray { name: "kappa_div", width: 1, data: ArrayData::F64(&s.point_kappa_div) },
            PointArray { name: "mean_curvature", width: 1, data: ArrayData::F64(&s.point_mean_curvature) },
        ]);
    }
    series.write_step(comm, step, time, &grids)
}

/// Thermo-elastic fields of one step (one rank holds everything for now).
#[derive(Debug, Clone, Copy)]
pub struct MechanicalFields<'a> {
    /// Nodal displacement u [m].
    pub displacement: &'a [[f64; 3]],
    /// Nodal velocity v [m/s].
    pub velocity: &'a [[f64; 3]],
    /// det F of each point.
    pub det_f: &'a [f64],
    /// Pressure −tr σ / 3 of each point [Pa].
    pub pressure: &'a [f64],
    /// von Mises stress of each point [Pa].
    pub von_mises: &'a [f64],
    /// The chapter-4 history (`physics.mechanics = "full"`).
    pub constitutive: Option<ConstitutiveFields<'a>>,
}

/// Per-point arrays of `physics.mechanics = "full"`.
#[derive(Debug, Clone, Copy)]
pub struct ConstitutiveFields<'a> {
    /// Accumulated plastic strain α (4.31).
    pub plastic_strain: &'a [f64],
    /// Mechanical phase code (0 solid, 1 visco-plastic, 2 mushy, 3 liquid, 4 vapor).
    pub mechanical_phase: &'a [u8],
    /// 1 where the point has re-solidified.
    pub resolidified: &'a [u8],
    /// Cauchy stress σ, row-major [Pa].
    pub stress: &'a [f64],
}

/// Writes one thermo-elastic step: the arrays of [`write_step`] plus `displacement [n, 3]`,
/// `velocity [n, 3]` on the nodes (at their current positions) and `det_F [p]`,
/// `pressure [p]`, `von_mises [p]` on the points (ParaView: "Warp By Vector" needs none —
/// the positions are the current ones); under `physics.mechanics = "full"` also
/// `plastic_strain [p]`, `mechanical_phase [p]` (u8), `resolidified [p]` (u8) and
/// `stress [p, 9]` (Cauchy, row-major).
#[allow(clippy::too_many_arguments)]
pub fn write_mechanical_step<C: mpi::traits::Communicator>(
    series: &mut XdmfSeries,
    comm: &C,
    step: u64,
    time: f64,
    material: &Thermal,
    nodes: Owned<'_>,
    points: Owned<'_>,
    m: MechanicalFields<'_>,
) -> Result<PathBuf, IoError> {
    let node_x: Vec<f64> = nodes.position.iter().flatten().copied().collect();
    let point_x: Vec<f64> = points.position.iter().flatten().copied().collect();
    let u: Vec<f64> = m.displacement.iter().flatten().copied().collect();
    let v: Vec<f64> = m.velocity.iter().flatten().copied().collect();
    let phase: Vec<u8> = points.temperature.iter().map(|&t| phase_code(material.phase(t))).collect();
    let grids = [
        PointGrid {
            name: "nodes",
            positions: &node_x,
            arrays: vec![
                PointArray { name: "temperature", width: 1, data: ArrayData::F64(nodes.temperature) },
                PointArray { name: "displacement", width: 3, data: ArrayData::F64(&u) },
                PointArray { name: "velocity", width: 3, data: ArrayData::F64(&v) },
                PointArray { name: "gid", width: 1, data: ArrayData::U64(nodes.gid) },
            ],
        },
        PointGrid {
            name: "points",
            positions: &point_x,
            arrays: vec![
                PointArray { name: "temperature", width: 1, data: ArrayData::F64(points.temperature) },
                PointArray { name: "phase", width: 1, data: ArrayData::U8(&phase) },
                PointArray { name: "det_F", width: 1, data: ArrayData::F64(m.det_f) },
                PointArray { name: "pressure", width: 1, data: ArrayData::F64(m.pressure) },
                PointArray { name: "von_mises", width: 1, data: ArrayData::F64(m.von_mises) },
                PointArray { name: "gid", width: 1, data: ArrayData::U64(points.gid) },
            ],
        },
    ];
    let mut grids = grids;
    if let Some(c) = m.constitutive {
        grids[1].arrays.extend([
            PointArray { name: "plastic_strain", width: 1, data: ArrayData::F64(c.plastic_strain) },
            PointArray { name: "mechanical_phase", width: 1, data: ArrayData::U8(c.mechanical_phase) },
            PointArray { name: "resolidified", width: 1, data: ArrayData::U8(c.resolidified) },
            PointArray { name: "stress", width: 9, data: ArrayData::F64(c.stress) },
        ]);
    }
    series.write_step(comm, step, time, &grids)
}
