//! The material points as seen by the rays: positions, detection radii `r_det = v_p^{1/3}`
//! (§7, DESIGN "Reading the seed"), global ids, normals, the bounding box, and two uniform
//! cell lists (one with cells of the largest detection radius, one with cells of `r_abs`), so
//! a detection or absorption query visits a fixed number of cells and costs O(1) in the number
//! of points at fixed `r_abs / h`.

use crate::discretization::{CellList, Cloud, ShapeFunctions};

use super::error::{positive, RayError, Result};
use super::kernels::{dist, smoothed_normal};
use super::normals::weighted_point_normals;
use super::params::RayParams;

/// Material points prepared for ray tracing. Rebuild (with [`RayTargets::new`]) whenever the
/// points move or their normals change; a motionless scene builds it once.
#[derive(Debug, Clone)]
pub struct RayTargets {
    positions: Vec<[f64; 3]>,
    r_det: Vec<f64>,
    gid: Vec<u64>,
    normals: Vec<[f64; 3]>,
    r_abs: f64,
    r_det_max: f64,
    mean_volume: f64,
    lo: [f64; 3],
    hi: [f64; 3],
    top_z: f64,
    emit_z: f64,
    det_cells: CellList,
    abs_cells: CellList,
}

/// Reusable buffers of the neighbour queries.
#[derive(Debug, Default, Clone)]
pub struct QueryScratch {
    pub(crate) idx: Vec<u32>,
}

impl RayTargets {
    /// Validates the per-point data (same lengths, finite positions, volumes > 0, normals of
    /// length at most 1: unit, zero, or weighted by [`super::weighted_point_normals`]) and builds the spatial index for absorption radius `r_abs`.
    pub fn new(
        positions: &[[f64; 3]],
        volumes: &[f64],
        gids: &[u64],
        normals: &[[f64; 3]],
        r_abs: f64,
    ) -> Result<RayTargets> {
        let n = positions.len();
        if n == 0 {
            return Err(RayError::NoPoints);
        }
        for (what, got) in
            [("point_volumes", volumes.len()), ("point_gids", gids.len()), ("normals", normals.len())]
        {
            if got != n {
                return Err(RayError::LengthMismatch { what, expected: n, got });
            }
        }
        let r_abs = positive("r_abs_m", r_abs)?;
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        let mut r_det = Vec::with_capacity(n);
        let mut emit_z = f64::NEG_INFINITY;
        for p in 0..n {
            let x = positions[p];
            if x.iter().any(|c| !c.is_finite()) {
                return Err(RayError::BadPoint { what: "position", index: p, reason: format!("{x:?}") });
            }
            let v = volumes[p];
            if !(v.is_finite() && v > 0.0) {
                return Err(RayError::BadPoint {
                    what: "volume",
                    index: p,
                    reason: format!("{v} is not > 0"),
                });
            }
            let m = normals[p];
            let l = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
            if !(l.is_finite() && l <= 1.0 + 1e-6) {
                return Err(RayError::BadPoint {
                    what: "normal",
                    index: p,
                    reason: format!("|n| = {l}, not in [0, 1]"),
                });
            }
            let rd = v.cbrt();
            r_det.push(rd);
            emit_z = emit_z.max(x[2] + rd);
            for k in 0..3 {
                lo[k] = lo[k].min(x[k]);
                hi[k] = hi[k].max(x[k]);
            }
        }
        let r_det_max = r_det.iter().cloned().fold(0.0, f64::max);
        let mean_volume = volumes.iter().sum::<f64>() / n as f64;
        Ok(RayTargets {
            det_cells: CellList::new(positions, r_det_max),
            abs_cells: CellList::new(positions, r_abs),
            positions: positions.to_vec(),
            r_det,
            gid: gids.to_vec(),
            normals: normals.to_vec(),
            r_abs,
            r_det_max,
            mean_volume,
            lo,
            hi,
            top_z: hi[2],
            emit_z,
        })
    }

    /// Targets of all material points of `cloud` (current positions and volumes of the cloud),
    /// with normals from the color gradient of the point masses (6.17)–(6.18) on `shape`, the
    /// cut-off `params.normal_threshold`, the weighting `params.normal_weighting` and the
    /// absorption radius `params.r_abs_m`.
    pub fn from_cloud(cloud: &Cloud, shape: &ShapeFunctions, params: &RayParams) -> Result<RayTargets> {
        let normals = weighted_point_normals(
            shape,
            &cloud.point_mass,
            cloud.n_nodes(),
            params.normal_threshold,
            params.normal_weighting,
        )?;
        RayTargets::new(
            &cloud.point_position,
            &cloud.point_volume,
            &cloud.point_gid,
            &normals,
            params.r_abs_m,
        )
    }

    /// The targets `keep` (indices, any order) of these, for one rank of a distributed run:
    /// their own cell lists, but the whole part's bounding box, top, emission plane, mean
    /// volume and largest detection radius, so that escape tests, ray creation and (7.2) are
    /// those of the whole part. Queries near the subset's edge see only the kept points: keep a
    /// layer wide enough for every query the rank makes.
    pub fn subset(&self, keep: &[usize]) -> RayTargets {
        let positions: Vec<[f64; 3]> = keep.iter().map(|&i| self.positions[i]).collect();
        let gid: Vec<u64> = keep.iter().map(|&i| self.gid[i]).collect();
        RayTargets {
            det_cells: CellList::new(&positions, self.r_det_max),
            abs_cells: CellList::new(&positions, self.r_abs),
            r_det: keep.iter().map(|&i| self.r_det[i]).collect(),
            normals: keep.iter().map(|&i| self.normals[i]).collect(),
            positions,
            gid,
            ..self.clone_meta()
        }
    }

    fn clone_meta(&self) -> RayTargets {
        RayTargets {
            positions: Vec::new(),
            r_det: Vec::new(),
            gid: Vec::new(),
            normals: Vec::new(),
            r_abs: self.r_abs,
            r_det_max: self.r_det_max,
            mean_volume: self.mean_volume,
            lo: self.lo,
            hi: self.hi,
            top_z: self.top_z,
            emit_z: self.emit_z,
            det_cells: CellList::new(&[], self.r_det_max),
            abs_cells: CellList::new(&[], self.r_abs),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions.len()
    }
    /// True when there are no points (never, after [`RayTargets::new`]).
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
    /// Absorption radius `r_abs`.
    pub fn r_abs(&self) -> f64 {
        self.r_abs
    }
    /// Largest detection radius.
    pub fn r_det_max(&self) -> f64 {
        self.r_det_max
    }
    /// Detection radii `r_det = v_p^{1/3}`.
    pub fn r_det(&self) -> &[f64] {
        &self.r_det
    }
    /// Mean point volume `v̄_p` of (7.2).
    pub fn mean_volume(&self) -> f64 {
        self.mean_volume
    }
    /// Bounding box of the point positions.
    pub fn bounding_box(&self) -> ([f64; 3], [f64; 3]) {
        (self.lo, self.hi)
    }
    /// Height of the highest point (the focal plane of the beam).
    pub fn top_z(&self) -> f64 {
        self.top_z
    }
    /// Height of the emission plane: one detection radius above the highest point, precisely
    /// `max_p (z_p + r_det_p)`, so that no detection sphere reaches above it.
    pub fn emission_z(&self) -> f64 {
        self.emit_z
    }
    /// Point positions.
    pub fn positions(&self) -> &[[f64; 3]] {
        &self.positions
    }
    /// Point normals.
    pub fn normals(&self) -> &[[f64; 3]] {
        &self.normals
    }
    /// Point global ids.
    pub fn gids(&self) -> &[u64] {
        &self.gid
    }

    /// The point that detects a ray at `x` (7.1): among the points whose detection sphere
    /// contains `x` (`|x − x_p| < r_det_p`), the one with the smallest global id.
    pub fn detect(&self, x: &[f64; 3], s: &mut QueryScratch) -> Option<usize> {
        let r = self.r_det_max;
        if (0..3).any(|k| x[k] < self.lo[k] - r || x[k] > self.hi[k] + r) {
            return None;
        }
        s.idx.clear();
        self.det_cells.within(&self.positions, x, r, &mut s.idx);
        let mut best: Option<usize> = None;
        for &i in &s.idx {
            let i = i as usize;
            if dist(x, &self.positions[i]) < self.r_det[i] && best.is_none_or(|b| self.gid[i] < self.gid[b]) {
                best = Some(i);
            }
        }
        best
    }

    /// Indices of the points with `|x − x_p| < r_abs`, sorted by global id, written to `out`.
    pub fn within_abs(&self, x: &[f64; 3], s: &mut QueryScratch, out: &mut Vec<usize>) {
        out.clear();
        s.idx.clear();
        self.abs_cells.within(&self.positions, x, self.r_abs, &mut s.idx);
        out.extend(s.idx.iter().map(|&i| i as usize).filter(|&i| dist(x, &self.positions[i]) < self.r_abs));
        out.sort_unstable_by_key(|&i| self.gid[i]);
    }

    /// The smoothed surface normal (7.8)–(7.9) at `x`: the `Z`-weighted mean of the point
    /// normals within `r_abs`, normalized; `None` without surface information there. This is
    /// the `n_refl` a ray at `x` is reflected about.
    pub fn surface_normal(&self, x: &[f64; 3]) -> Option<[f64; 3]> {
        let mut s = QueryScratch::default();
        let mut idx = Vec::new();
        self.within_abs(x, &mut s, &mut idx);
        let d: Vec<f64> = idx.iter().map(|&i| dist(x, &self.positions[i])).collect();
        let n: Vec<[f64; 3]> = idx.iter().map(|&i| self.normals[i]).collect();
        smoothed_normal(&n, &d, self.r_abs)
    }
}
