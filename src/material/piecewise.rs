//! Piecewise-linear functions of temperature with exact integrals.

use serde::Deserialize;

/// value = a + b θ on [from_K, to_K).
#[allow(non_snake_case)]
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// Lower end.
    pub from_K: f64,
    /// Upper end.
    pub to_K: f64,
    /// Intercept.
    pub a: f64,
    /// Slope.
    pub b: f64,
}

impl Segment {
    /// Value at θ.
    pub fn eval(&self, theta: f64) -> f64 {
        self.a + self.b * theta
    }

    /// ∫_{t0}^{t1} (a + bθ) dθ, written to avoid cancellation of θ².
    pub fn integral(&self, t0: f64, t1: f64) -> f64 {
        (t1 - t0) * (self.a + self.b * 0.5 * (t0 + t1))
    }
}

/// Contiguous segments covering the real line: below the first breakpoint the function holds
/// its value there (a material law fitted on [0 K, …) must not turn negative at the
/// unphysical temperatures an undershooting discretization can reach); the last segment
/// extends linearly above its end.
#[derive(Debug, Clone, PartialEq)]
pub struct Piecewise {
    segs: Vec<Segment>,
}

impl Piecewise {
    /// Segments must be contiguous (`to_K` of one = `from_K` of the next) and non-empty.
    pub fn new(segs: Vec<Segment>) -> Result<Self, String> {
        if segs.is_empty() {
            return Err("needs at least one segment".into());
        }
        for (i, s) in segs.iter().enumerate() {
            if !(s.to_K > s.from_K) || !s.a.is_finite() || !s.b.is_finite() {
                return Err(format!("segment {i}: needs from_K < to_K and finite a, b"));
            }
            if i > 0 && segs[i - 1].to_K != s.from_K {
                return Err(format!(
                    "segment {i} starts at {} K, the previous ends at {} K",
                    s.from_K,
                    segs[i - 1].to_K
                ));
            }
        }
        Ok(Self { segs })
    }

    /// A constant.
    pub fn constant(v: f64) -> Self {
        Self { segs: vec![Segment { from_K: 0.0, to_K: 1e9, a: v, b: 0.0 }] }
    }

    /// Whether the function is one constant on the whole real line.
    pub fn is_constant(&self) -> bool {
        self.segs.iter().all(|s| s.b == 0.0 && s.a == self.segs[0].a)
    }

    /// The segments.
    pub fn segments(&self) -> &[Segment] {
        &self.segs
    }

    /// Index of the segment holding θ (end segments extend outward).
    pub fn segment_index(&self, theta: f64) -> usize {
        let n = self.segs.len();
        self.segs[..n - 1].partition_point(|s| s.to_K <= theta)
    }

    /// Value at θ (constant below the first breakpoint).
    pub fn eval(&self, theta: f64) -> f64 {
        let s = &self.segs[0];
        if theta < s.from_K {
            return s.eval(s.from_K);
        }
        self.segs[self.segment_index(theta)].eval(theta)
    }

    /// Slope at θ (0 below the first breakpoint).
    pub fn slope(&self, theta: f64) -> f64 {
        if theta < self.segs[0].from_K {
            return 0.0;
        }
        self.segs[self.segment_index(theta)].b
    }

    /// Fails unless the function is > 0 at every breakpoint in [lo, hi] (so, being linear in
    /// between, everywhere there).
    pub fn check_positive(&self, lo: f64, hi: f64) -> Result<(), String> {
        for s in &self.segs {
            for t in [s.from_K.max(lo), s.to_K.min(hi)] {
                if t >= lo && t <= hi && !(s.eval(t) > 0.0) {
                    return Err(format!("must be > 0, is {} at {t} K", s.eval(t)));
                }
            }
        }
        Ok(())
    }

    /// This function plus boxes `(from, to, height)`: split at every box edge.
    pub fn plus_boxes(&self, boxes: &[(f64, f64, f64)]) -> Self {
        let mut cuts: Vec<f64> = self.segs.iter().map(|s| s.from_K).collect();
        cuts.push(self.segs.last().map(|s| s.to_K).unwrap_or(1e9));
        for &(a, b, _) in boxes {
            cuts.push(a);
            cuts.push(b);
        }
        cuts.sort_by(f64::total_cmp);
        cuts.dedup();
        let mut segs = Vec::new();
        for w in cuts.windows(2) {
            let mid = 0.5 * (w[0] + w[1]);
            let base = self.segs[self.segment_index(mid)];
            let extra: f64 = boxes.iter().filter(|(a, b, _)| *a <= mid && mid < *b).map(|(_, _, h)| h).sum();
            segs.push(Segment { from_K: w[0], to_K: w[1], a: base.a + extra, b: base.b });
        }
        Self { segs }
    }
}
