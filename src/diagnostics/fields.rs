//! Field output for ParaView: XDMF 3 + HDF5 through `meltpoint_io::XdmfSeries`.
//!
//! Each output step writes `fields/field_<step:06>.h5` with two point clouds:
//!
//! - `nodes`: `positions [n, 3]`, `temperature [n]` (K);
//! - `points` (material points): `positions [p, 3]`, `temperature [p]` (K, interpolated
//!   from the nodes), `phase [p]` (u8: 0 solid, 1 mushy, 2 liquid, 3 vapor),
//!
//! and rewrites `fields/field.xdmf` (open it with ParaView's "Xdmf3 Reader").

use std::path::{Path, PathBuf};

use meltpoint_io::{ArrayData, IoError, PointArray, PointGrid, XdmfSeries};

use crate::material::Phase;
use crate::setup::Problem;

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

/// Writes one step (collective over `comm`; here rank 0's self communicator).
pub fn write_step<C: mpi::traits::Communicator>(
    series: &mut XdmfSeries,
    comm: &C,
    step: u64,
    time: f64,
    problem: &Problem,
    theta_nodes: &[f64],
    theta_points: &[f64],
) -> Result<PathBuf, IoError> {
    let c = &problem.cloud;
    let node_x: Vec<f64> = c.node_position.iter().flatten().copied().collect();
    let point_x: Vec<f64> = c.point_position.iter().flatten().copied().collect();
    let phase: Vec<u8> = theta_points.iter().map(|&t| phase_code(problem.material.phase(t))).collect();
    let grids = [
        PointGrid {
            name: "nodes",
            positions: &node_x,
            arrays: vec![PointArray { name: "temperature", width: 1, data: ArrayData::F64(theta_nodes) }],
        },
        PointGrid {
            name: "points",
            positions: &point_x,
            arrays: vec![
                PointArray { name: "temperature", width: 1, data: ArrayData::F64(theta_points) },
                PointArray { name: "phase", width: 1, data: ArrayData::U8(&phase) },
            ],
        },
    ];
    series.write_step(comm, step, time, &grids)
}
