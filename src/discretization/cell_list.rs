//! Uniform-grid cell list over node positions for fixed-radius neighbour queries.

/// A uniform grid of cubic cells; nodes are stored sorted by cell (counting sort), so a query
/// visits only the cells overlapping the query sphere's bounding box. Deterministic: the nodes
/// of a cell keep ascending index order.
#[derive(Debug, Clone)]
pub struct CellList {
    origin: [f64; 3],
    cell: f64,
    dims: [usize; 3],
    cell_start: Vec<u32>,
    sorted: Vec<u32>,
}

impl CellList {
    /// Builds the cell list of `positions` with cells of edge about `cell_size`; the size is
    /// increased when the grid would have more than `8·n + 64` cells.
    pub fn new(positions: &[[f64; 3]], cell_size: f64) -> CellList {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in positions {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if positions.is_empty() {
            lo = [0.0; 3];
            hi = [0.0; 3];
        }
        let ext: [f64; 3] = std::array::from_fn(|k| (hi[k] - lo[k]).max(0.0));
        let max_cells = (8 * positions.len() + 64) as f64;
        let mut cell = if cell_size.is_finite() && cell_size > 0.0 {
            cell_size
        } else {
            ext.iter().cloned().fold(1.0, f64::max)
        };
        let count = |c: f64| ext.iter().map(|e| (e / c).floor() + 1.0).product::<f64>();
        while count(cell) > max_cells {
            cell *= 1.25;
        }
        let dims: [usize; 3] = std::array::from_fn(|k| (ext[k] / cell).floor() as usize + 1);
        let ncell = dims[0] * dims[1] * dims[2];
        let mut list =
            CellList { origin: lo, cell, dims, cell_start: vec![0; ncell + 1], sorted: Vec::new() };
        let ids: Vec<usize> = positions.iter().map(|p| list.cell_index(list.coords(p))).collect();
        for &c in &ids {
            list.cell_start[c + 1] += 1;
        }
        for c in 0..ncell {
            list.cell_start[c + 1] += list.cell_start[c];
        }
        let mut fill = list.cell_start.clone();
        list.sorted = vec![0; positions.len()];
        for (i, &c) in ids.iter().enumerate() {
            list.sorted[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        list
    }

    /// Cell edge length actually used.
    pub fn cell_size(&self) -> f64 {
        self.cell
    }

    #[inline]
    fn coords(&self, p: &[f64; 3]) -> [usize; 3] {
        std::array::from_fn(|k| {
            let c = ((p[k] - self.origin[k]) / self.cell).floor();
            if c <= 0.0 {
                0
            } else {
                (c as usize).min(self.dims[k] - 1)
            }
        })
    }

    #[inline]
    fn cell_index(&self, c: [usize; 3]) -> usize {
        (c[0] * self.dims[1] + c[1]) * self.dims[2] + c[2]
    }

    /// Appends to `out` the indices of all `positions` within distance `radius` of `x`
    /// (inclusive), in cell order. `positions` must be the array the list was built from.
    pub fn within(&self, positions: &[[f64; 3]], x: &[f64; 3], radius: f64, out: &mut Vec<u32>) {
        let r2 = radius * radius;
        let lo = self.coords(&[x[0] - radius, x[1] - radius, x[2] - radius]);
        let hi = self.coords(&[x[0] + radius, x[1] + radius, x[2] + radius]);
        for i in lo[0]..=hi[0] {
            for j in lo[1]..=hi[1] {
                let base = self.cell_index([i, j, lo[2]]);
                let (s, e) =
                    (self.cell_start[base] as usize, self.cell_start[base + hi[2] - lo[2] + 1] as usize);
                for &n in &self.sorted[s..e] {
                    let p = &positions[n as usize];
                    let d2 = (p[0] - x[0]).powi(2) + (p[1] - x[1]).powi(2) + (p[2] - x[2]).powi(2);
                    if d2 <= r2 {
                        out.push(n);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::random::uniform;

    #[test]
    fn matches_brute_force() {
        let pts: Vec<[f64; 3]> = (0..2000u64)
            .map(|i| [uniform(1, 0, 3 * i), 2.0 * uniform(1, 0, 3 * i + 1), uniform(1, 0, 3 * i + 2)])
            .collect();
        let cl = CellList::new(&pts, 0.1);
        for q in 0..50u64 {
            let x = [uniform(2, 0, q), 2.0 * uniform(2, 1, q), uniform(2, 2, q)];
            let r = 0.05 + 0.3 * uniform(2, 3, q);
            let mut got = Vec::new();
            cl.within(&pts, &x, r, &mut got);
            got.sort_unstable();
            let want: Vec<u32> = (0..pts.len() as u32)
                .filter(|&i| {
                    let p = pts[i as usize];
                    (p[0] - x[0]).powi(2) + (p[1] - x[1]).powi(2) + (p[2] - x[2]).powi(2) <= r * r
                })
                .collect();
            assert_eq!(got, want);
        }
    }
}
