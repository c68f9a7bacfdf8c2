//! Field output for ParaView: XDMF 3 + HDF5 through `meltpoint_io::XdmfSeries`.
//!
//! Each output step writes `fields/field_<step:06>.h5` with two point clouds:
//!
//! - `nodes`: `positions [n, 3]`, `temperature [n]` (K), `gid [n]` (global ids);
//! - `points` (material points): `positions [p, 3]`, `temperature [p]` (K, interpolated
//!   from the nodes), `phase [p]` (u8: 0 solid, 1 mushy, 2 liquid, 3 vapor), `gid [p]`,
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

/// The field series in `dir`: resumed after a restart from `restart_step` (later steps are
/// dropped) when a series is already there, else a new one.
pub fn series(dir: &Path, restart_step: Option<u64>) -> Result<XdmfSeries, IoError> {
    match restart_step {
        Some(s) if dir.join(format!("{SERIES}.xdmf.json")).exists() => XdmfSeries::resume(dir, SERIES, s),
        _ => Ok(XdmfSeries::new(dir, SERIES)),
    }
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
/// follow those of the lower ranks in the file; `gid` arrays map the rows to the entities).
pub fn write_step<C: mpi::traits::Communicator>(
    series: &mut XdmfSeries,
    comm: &C,
    step: u64,
    time: f64,
    material: &Thermal,
    nodes: Owned<'_>,
    points: Owned<'_>,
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
    series.write_step(comm, step, time, &grids)
}
