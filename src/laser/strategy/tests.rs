//! Scan strategies: clipping, closed-form hatch lengths, serpentine, rotation, islands, timing.

use super::*;
use crate::laser::{ScanPath, ScanPathParams};

const LO: [f64; 2] = [1e-4, -2e-4];
const HI: [f64; 2] = [1.1e-3, 3e-4]; // 1 mm × 0.5 mm

fn hatch(angle: f64, h: f64) -> HatchParams {
    HatchParams {
        region_min_m: LO,
        region_max_m: HI,
        hatch_distance_m: h,
        speed_m_s: 0.8,
        angle_deg: angle,
        rotation_deg: 0.0,
        layer: 0,
        pattern: HatchPattern::Serpentine,
        jump_speed_m_s: None,
        jump_idle_s: 0.0,
        contour: ContourOrder::None,
        contour_offset_m: 0.0,
        contour_speed_m_s: None,
        island_m: None,
        island_order: IslandOrder::Checkerboard,
        seed: None,
    }
}

fn len(l: &[[f64; 2]; 2]) -> f64 {
    (l[1][0] - l[0][0]).hypot(l[1][1] - l[0][1])
}

fn on_boundary(x: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> bool {
    let inside = (0..2).all(|a| x[a] >= lo[a] && x[a] <= hi[a]);
    inside && (x[0] == lo[0] || x[0] == hi[0] || x[1] == lo[1] || x[1] == hi[1])
}

#[test]
fn rotated_hatch_lines_end_exactly_on_the_rectangle_and_leave_it_beyond() {
    let h = 3.7e-5;
    for angle in [0.0, 10.0, 17.0, 45.0, 67.0, 90.0, 123.4, 180.0, 201.0, 270.0, 301.0, -33.0] {
        let lines = hatch_lines(LO, HI, angle, h);
        assert!(!lines.is_empty());
        let (c, s) = cos_sin_deg(angle);
        let center = [0.5 * (LO[0] + HI[0]), 0.5 * (LO[1] + HI[1])];
        let mut prev_s = f64::NEG_INFINITY;
        for l in &lines {
            for &x in l {
                assert!(on_boundary(x, LO, HI), "angle {angle}: {x:?} not on the boundary");
            }
            // Oriented along +d, on one line of the family n·(x − c) = s_k, spaced by h.
            let d = [(l[1][0] - l[0][0]) / len(l), (l[1][1] - l[0][1]) / len(l)];
            assert!((d[0] - c).abs() < 1e-9 && (d[1] - s).abs() < 1e-9, "angle {angle}: {d:?}");
            let sk: Vec<f64> = l.iter().map(|x| -s * (x[0] - center[0]) + c * (x[1] - center[1])).collect();
            assert!((sk[0] - sk[1]).abs() < 1e-12 * 1e-3, "angle {angle}: ends off the line");
            if prev_s.is_finite() {
                assert!(((sk[0] - prev_s) - h).abs() < 1e-9 * h, "angle {angle}: spacing {}", sk[0] - prev_s);
            }
            prev_s = sk[0];
            // A step beyond either end leaves the rectangle: the chord is the whole intersection.
            let eps = 1e-9;
            let out0 = [l[0][0] - eps * d[0], l[0][1] - eps * d[1]];
            let out1 = [l[1][0] + eps * d[0], l[1][1] + eps * d[1]];
            for x in [out0, out1] {
                assert!((0..2).any(|a| x[a] < LO[a] || x[a] > HI[a]), "angle {angle}: {x:?} still inside");
            }
        }
    }
}

#[test]
fn clip_line_cases() {
    let (lo, hi) = ([0.0, 0.0], [2.0, 1.0]);
    // Axis-parallel inside, outside, on an edge's extension.
    assert_eq!(clip_line([0.5, 0.25], [1.0, 0.0], lo, hi), Some([[0.0, 0.25], [2.0, 0.25]]));
    assert_eq!(clip_line([0.5, 1.5], [1.0, 0.0], lo, hi), None);
    assert_eq!(clip_line([0.5, 0.5], [0.0, -1.0], lo, hi), Some([[0.5, 1.0], [0.5, 0.0]]));
    // The diagonal, and a line through a corner only (a point: no chord).
    let l = clip_line([1.0, 0.5], [2.0 / 5f64.sqrt(), 1.0 / 5f64.sqrt()], lo, hi).unwrap();
    for (x, want) in l.iter().zip([[0.0, 0.0], [2.0, 1.0]]) {
        assert!(on_boundary(*x, lo, hi));
        assert!((x[0] - want[0]).abs() < 1e-15 && (x[1] - want[1]).abs() < 1e-15, "{l:?}");
    }
    assert_eq!(clip_line([3.0, 0.0], [1.0, -1.0], lo, hi), None);
    assert_eq!(clip_line([2.0, 1.0], [1.0, -1.0], lo, hi), None);
}

#[test]
fn total_hatch_length_matches_the_closed_forms() {
    let area = (HI[0] - LO[0]) * (HI[1] - LO[1]);
    // 0°: the 0.5 mm side holds exactly 5 lines of 1 mm at h = 0.1 mm: the length is area / h.
    let l0: f64 = hatch_lines(LO, HI, 0.0, 1e-4).iter().map(len).sum();
    assert!((l0 - area / 1e-4).abs() < 1e-12 * l0, "0°: {l0} against {}", area / 1e-4);
    assert_eq!(hatch_lines(LO, HI, 0.0, 1e-4).len(), 5);
    // 45° on a square of side a: the chord at normal offset s is D − 2|s|, D = a√2, lines
    // centered: Σ_k (D − 2|s_k|) exactly.
    let a = 1e-3;
    let (slo, shi) = ([0.0, 0.0], [a, a]);
    for h in [1e-4, 3.3e-5, 7e-6] {
        let lines = hatch_lines(slo, shi, 45.0, h);
        let dg = a * 2f64.sqrt();
        let n = ((dg / h) * (1.0 + 1e-9)).floor() as usize;
        assert_eq!(lines.len(), n);
        let closed: f64 = (0..n).map(|k| dg - 2.0 * ((k as f64 - 0.5 * (n - 1) as f64) * h).abs()).sum();
        let got: f64 = lines.iter().map(len).sum();
        assert!((got - closed).abs() < 1e-10 * closed, "45°, h = {h}: {got} against {closed}");
        // And against area / h, within one hatch line (the longest chord).
        let longest = lines.iter().map(len).fold(0.0, f64::max);
        assert!((got - a * a / h).abs() <= longest, "45°, h = {h}: {got} against {}", a * a / h);
    }
    // Any angle on the 1 × 0.5 mm rectangle: within one line of area / h.
    for angle in [0.0, 13.0, 45.0, 67.0, 90.0, 134.0, 201.0] {
        for h in [1e-4, 2.9e-5] {
            let lines = hatch_lines(LO, HI, angle, h);
            let got: f64 = lines.iter().map(len).sum();
            let longest = lines.iter().map(len).fold(0.0, f64::max);
            assert!((got - area / h).abs() <= longest, "{angle}°, h = {h}: {got} against {}", area / h);
        }
    }
}

#[test]
fn serpentine_alternates_and_unidirectional_does_not() {
    let p = hatch(0.0, 1e-4);
    let t = p.expand(0).unwrap();
    assert_eq!(t.len(), 5);
    for (k, w) in t.windows(2).enumerate() {
        let d0 = w[0].to_xy[0] - w[0].from_xy[0];
        let d1 = w[1].to_xy[0] - w[1].from_xy[0];
        assert!(d0 * d1 < 0.0, "tracks {k}, {}: same direction", k + 1);
        // The next line starts above the previous end, one hatch distance away.
        assert_eq!(w[1].from_xy[0], w[0].to_xy[0]);
        assert!((w[1].from_xy[1] - w[0].to_xy[1] - 1e-4).abs() < 1e-15);
    }
    assert!(t[0].to_xy[0] > t[0].from_xy[0], "the first line runs along +d");
    let u = HatchParams { pattern: HatchPattern::Unidirectional, ..p }.expand(0).unwrap();
    assert!(u.iter().all(|t| t.to_xy[0] - t.from_xy[0] == HI[0] - LO[0]));
}

#[test]
fn the_hatch_angle_rotates_by_layer() {
    let base = HatchParams { angle_deg: 10.0, rotation_deg: 67.0, ..hatch(0.0, 5e-5) };
    for layer in [0u32, 1, 2, 3, 7] {
        let p = HatchParams { layer, ..base.clone() };
        let want = 10.0 + 67.0 * layer as f64;
        assert_eq!(p.layer_angle_deg(), want);
        let t = p.expand(0).unwrap();
        let (c, s) = cos_sin_deg(want);
        let f = &t[0];
        let l = (f.to_xy[0] - f.from_xy[0]).hypot(f.to_xy[1] - f.from_xy[1]);
        let d = [(f.to_xy[0] - f.from_xy[0]) / l, (f.to_xy[1] - f.from_xy[1]) / l];
        assert!((d[0] - c).abs() < 1e-9 && (d[1] - s).abs() < 1e-9, "layer {layer}: {d:?} against {want}°");
        // Same tracks as layer 0 at the rotated angle.
        let same = HatchParams { layer: 0, angle_deg: want, ..base.clone() }.expand(0).unwrap();
        assert_eq!(t, same);
    }
}

#[test]
fn islands_tile_the_region_and_alternate_their_hatch() {
    let side = 3e-4; // 1 mm × 0.5 mm: 4 × 2 islands, the last column and row cut
    let isl = islands(LO, HI, side);
    assert_eq!(isl.len(), 8);
    let area = (HI[0] - LO[0]) * (HI[1] - LO[1]);
    let sum: f64 = isl.iter().map(Island::area).sum();
    assert!((sum - area).abs() < 1e-14 * area, "{sum} against {area}");
    for (a, x) in isl.iter().enumerate() {
        for y in &isl[a + 1..] {
            let ox = (x.hi[0].min(y.hi[0]) - x.lo[0].max(y.lo[0])).max(0.0);
            let oy = (x.hi[1].min(y.hi[1]) - x.lo[1].max(y.lo[1])).max(0.0);
            assert_eq!(ox * oy, 0.0, "islands overlap");
        }
    }
    // A side that divides the region (decimal round-off) gives no sliver.
    assert_eq!(islands([0.0, 0.0], [1e-3, 1e-3], 1e-4).len(), 100);
    // Hatch by island: island (0, 0) along x, island (1, 0) along y.
    let p = HatchParams { island_m: Some(side), island_order: IslandOrder::Rows, ..hatch(0.0, 5e-5) };
    let t = p.expand(0).unwrap();
    // Island (0, 0) is 0.3 mm tall: 6 lines along x, then island (1, 0) along y.
    assert!(t[..6]
        .iter()
        .all(|t| t.from_xy[1] == t.to_xy[1] && t.from_xy[0].max(t.to_xy[0]) <= LO[0] + side));
    let next = &t[6];
    assert_eq!(next.from_xy[0], next.to_xy[0]);
    assert!(next.from_xy[0] > LO[0] + side && next.from_xy[0] < LO[0] + 2.0 * side);
    // Every island's hatch length is its area / h within one line; the sum within one per island.
    let total: f64 = t.iter().map(|t| (t.to_xy[0] - t.from_xy[0]).hypot(t.to_xy[1] - t.from_xy[1])).sum();
    assert!((total - area / 5e-5).abs() <= 8.0 * side, "{total} against {}", area / 5e-5);
}

#[test]
fn island_order_is_a_deterministic_permutation() {
    let isl = islands([0.0, 0.0], [1e-3, 1e-3], 2e-4); // 5 × 5
    let sorted = |mut v: Vec<usize>| {
        v.sort();
        v
    };
    let all: Vec<usize> = (0..25).collect();
    let rows = island_order(&isl, IslandOrder::Rows, 0);
    assert_eq!(rows, all);
    let cb = island_order(&isl, IslandOrder::Checkerboard, 0);
    assert_eq!(sorted(cb.clone()), all);
    assert!(cb[..13].iter().all(|&k| (isl[k].i + isl[k].j) % 2 == 0));
    assert!(cb[13..].iter().all(|&k| (isl[k].i + isl[k].j) % 2 == 1));
    let a = island_order(&isl, IslandOrder::Shuffled, 7);
    assert_eq!(a, island_order(&isl, IslandOrder::Shuffled, 7), "same seed, same order");
    assert_eq!(sorted(a.clone()), all);
    assert_ne!(a, rows);
    assert_ne!(a, island_order(&isl, IslandOrder::Shuffled, 8), "another seed, another order");
    // The seed of the table wins over the scene's.
    let p = HatchParams {
        region_min_m: [0.0, 0.0],
        region_max_m: [1e-3, 1e-3],
        island_m: Some(2e-4),
        island_order: IslandOrder::Shuffled,
        seed: Some(7),
        ..hatch(0.0, 5e-5)
    };
    assert_eq!(p.strokes(1), p.strokes(2));
    assert_ne!(HatchParams { seed: None, ..p.clone() }.strokes(1), p.strokes(1));
}

#[test]
fn contour_is_offset_inward_first_or_last() {
    let o = 2e-5;
    let p = HatchParams { contour: ContourOrder::First, contour_offset_m: o, ..hatch(0.0, 1e-4) };
    let t = p.expand(0).unwrap();
    assert_eq!(t.len(), 4 + 5);
    let c: f64 = t[..4].iter().map(|t| (t.to_xy[0] - t.from_xy[0]).hypot(t.to_xy[1] - t.from_xy[1])).sum();
    let want = 2.0 * ((HI[0] - LO[0] - 2.0 * o) + (HI[1] - LO[1] - 2.0 * o));
    assert!((c - want).abs() < 1e-15, "{c} against {want}");
    assert_eq!(t[0].from_xy, [LO[0] + o, LO[1] + o]);
    assert_eq!(t[3].to_xy, t[0].from_xy);
    let last = HatchParams { contour: ContourOrder::Last, ..p.clone() }.expand(0).unwrap();
    assert_eq!(last[5].from_xy, [LO[0] + o, LO[1] + o]);
    let fast = HatchParams { contour_speed_m_s: Some(2.0), ..p }.expand(0).unwrap();
    assert!(fast[..4].iter().all(|t| t.speed_m_s == 2.0) && fast[4..].iter().all(|t| t.speed_m_s == 0.8));
}

#[test]
fn laser_on_time_is_length_over_speed_and_jumps_add_idle_time() {
    let p = HatchParams { jump_speed_m_s: Some(4.0), jump_idle_s: 1e-5, ..hatch(30.0, 4e-5) };
    let tracks = p.expand(0).unwrap();
    let jumps: f64 = tracks
        .windows(2)
        .map(|w| (w[1].from_xy[0] - w[0].to_xy[0]).hypot(w[1].from_xy[1] - w[0].to_xy[1]))
        .sum();
    let path =
        ScanPath::new(&ScanPathParams { fixed_spot_xy: None, tracks: tracks.clone(), start_s: 0.0 }).unwrap();
    let s = path.summary();
    assert_eq!(s.tracks, tracks.len());
    assert!((s.on_time_s - s.length_m / 0.8).abs() < 1e-12 * s.on_time_s, "{s:?}");
    let idle = (tracks.len() - 1) as f64 * 1e-5 + jumps / 4.0;
    assert!((s.end_s - (s.on_time_s + idle)).abs() < 1e-12 * s.end_s, "{s:?}, idle {idle}");
    // The lit intervals over the whole path add up to the on time.
    let lit: f64 = path.lit_intervals(0.0, s.end_s * 2.0).iter().map(|l| l.t1 - l.t0).sum();
    assert!((lit - s.on_time_s).abs() < 1e-12 * lit);
}

#[test]
fn invalid_values_name_their_key() {
    let ok = hatch(0.0, 1e-4);
    let cases: Vec<(HatchParams, &str)> = vec![
        (HatchParams { hatch_distance_m: 0.0, ..ok.clone() }, "hatch_distance_m"),
        (HatchParams { hatch_distance_m: 1e-9, ..ok.clone() }, "hatch_distance_m"),
        (HatchParams { speed_m_s: -1.0, ..ok.clone() }, "speed_m_s"),
        (HatchParams { angle_deg: f64::NAN, ..ok.clone() }, "angle_deg"),
        (HatchParams { rotation_deg: f64::INFINITY, ..ok.clone() }, "rotation_deg"),
        (HatchParams { region_max_m: [LO[0], HI[1]], ..ok.clone() }, "region_max_m.0"),
        (HatchParams { region_min_m: [0.0, f64::NAN], ..ok.clone() }, "region_min_m.1"),
        (HatchParams { jump_speed_m_s: Some(0.0), ..ok.clone() }, "jump_speed_m_s"),
        (HatchParams { jump_idle_s: -1e-6, ..ok.clone() }, "jump_idle_s"),
        (HatchParams { contour_offset_m: 2.5e-4, ..ok.clone() }, "contour_offset_m"),
        (HatchParams { contour_speed_m_s: Some(f64::NAN), ..ok.clone() }, "contour_speed_m_s"),
        (HatchParams { island_m: Some(0.0), ..ok.clone() }, "island_m"),
        (HatchParams { island_m: Some(1e-9), ..ok.clone() }, "island_m"),
    ];
    for (p, key) in cases {
        let e = p.expand(0).expect_err(key);
        assert_eq!(e.key(), key, "{e}");
    }
}
