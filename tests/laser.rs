//! Laser heat source: power in time (5.1)–(5.2), scan path, radial profiles (5.4), (5.5), (5.10),
//! sources (5.11)–(5.13), (C.1), the overlap correction of §7.4 and the sphere of table 7.1.
//!
//! `cargo test --test laser -- --nocapture` prints the convergence tables and §7.4 numbers.

use meltpoint::laser::quadrature::{integrate, integrate_to_infinity};
use meltpoint::laser::*;

const UM: f64 = 1e-6;

// ------------------------------------------------------------------------------------------------
// Helpers

/// ∫_0^{depth support} dz ∫_0^∞ 2πr I(r, z) dr by nested adaptive Gauss–Kronrod, with the radial
/// integral split at the radial support (where the truncated profiles jump).
fn continuum_integral(s: &dyn Source) -> f64 {
    let rs = s.radial_support();
    let zs = s.depth_support();
    let radial = |z: f64| -> f64 {
        let f = |r: f64| 2.0 * std::f64::consts::PI * r * s.intensity(r, z);
        if rs.is_finite() {
            integrate(f, 0.0, rs, 0.0, 1e-11, 2000).unwrap()
        } else {
            integrate_to_infinity(f, 0.0, 20.0 * UM, 0.0, 1e-11, 2000).unwrap()
        }
    };
    assert!(zs.is_finite());
    integrate(radial, 0.0, zs, 0.0, 1e-10, 2000).unwrap()
}

/// Regular grid of cubic cells of size `h` filling [−x, x]² × [−depth, 0], points at cell centers.
fn box_cloud(x: f64, depth: f64, h: f64) -> (Vec<[f64; 3]>, Vec<f64>) {
    let nx = (2.0 * x / h).round() as usize;
    let nz = (depth / h).round() as usize;
    let mut pos = Vec::with_capacity(nx * nx * nz);
    for i in 0..nx {
        for j in 0..nx {
            for k in 0..nz {
                pos.push([-x + (i as f64 + 0.5) * h, -x + (j as f64 + 0.5) * h, -(k as f64 + 0.5) * h]);
            }
        }
    }
    let vol = vec![h * h * h; pos.len()];
    (pos, vol)
}

/// Regular grid of cubic cells of size `h` whose centers lie inside the sphere |x| <= radius.
fn sphere_cloud(radius: f64, h: f64) -> (Vec<[f64; 3]>, Vec<f64>) {
    let n = (radius / h).ceil() as i64;
    let mut pos = Vec::new();
    for i in -n..n {
        for j in -n..n {
            for k in -n..n {
                let p = [(i as f64 + 0.5) * h, (j as f64 + 0.5) * h, (k as f64 + 0.5) * h];
                if p[0] * p[0] + p[1] * p[1] + p[2] * p[2] <= radius * radius {
                    pos.push(p);
                }
            }
        }
    }
    let vol = vec![h * h * h; pos.len()];
    (pos, vol)
}

fn cloud_sum(s: &dyn Source, pos: &[[f64; 3]], vol: &[f64], h: f64) -> f64 {
    let mut depth = vec![0.0; pos.len()];
    column_top_depths(pos, vol, h, &mut depth).unwrap();
    let mut out = vec![0.0; pos.len()];
    let sum = point_powers(s, 1.0, [0.0, 0.0], pos, &depth, vol, false, &mut out).unwrap();
    sum.deposited_w
}

/// Prints the table h, Σ I_p v_p, error, observed order; returns the (h, error) pairs and orders.
fn convergence(name: &str, s: &dyn Source, x: f64, depth: f64, ns: &[usize]) -> (Vec<(f64, f64)>, Vec<f64>) {
    use std::fmt::Write;
    let exact = s.absorptance();
    let mut t = String::new();
    writeln!(
        t,
        "\n{name}: absorptance {exact:.9}, box [-{:.1}, {:.1}]² µm × {:.1} µm",
        x / UM,
        x / UM,
        depth / UM
    )
    .unwrap();
    writeln!(
        t,
        "{:>10} {:>10} {:>10} {:>14} {:>12} {:>7}",
        "cells/2x", "points", "h [µm]", "sum I_p v_p", "sum - exact", "order"
    )
    .unwrap();
    let mut errs: Vec<(f64, f64)> = Vec::new();
    let mut orders = Vec::new();
    for &n in ns {
        let h = 2.0 * x / n as f64;
        let (pos, vol) = box_cloud(x, depth, h);
        let sum = cloud_sum(s, &pos, &vol, h);
        let signed = sum - exact;
        let err = signed.abs();
        let order = errs.last().map(|&(hp, ep)| (ep / err).ln() / (hp / h).ln());
        let o = order.map_or("-".to_string(), |o| format!("{o:.2}"));
        writeln!(t, "{n:>10} {:>10} {:>10.4} {sum:>14.9} {signed:>12.3e} {o:>7}", pos.len(), h / UM).unwrap();
        orders.extend(order);
        errs.push((h, err));
    }
    print!("{t}");
    (errs, orders)
}

/// Least-squares slope of log(err) against log(h).
fn fitted_order(errs: &[(f64, f64)]) -> f64 {
    let n = errs.len() as f64;
    let xs: Vec<f64> = errs.iter().map(|e| e.0.ln()).collect();
    let ys: Vec<f64> = errs.iter().map(|e| e.1.ln()).collect();
    let mx = xs.iter().sum::<f64>() / n;
    let my = ys.iter().sum::<f64>() / n;
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    sxy / sxx
}

fn table_8_2_gusarov(radius: f64) -> GusarovSource {
    GusarovSource::new(&GusarovParams::table_8_2(radius)).unwrap()
}

// ------------------------------------------------------------------------------------------------
// Gusarov (C.1)

#[test]
fn gusarov_c1_as_printed_is_plus_dq_dxi() {
    let g = GusarovProfile::new(2.0, 0.7).unwrap();
    // Value of (C.1) as printed at ξ = 0 (independently evaluated: −0.441990851491561).
    assert!((g.dq_dxi(0.0) - (-0.441_990_851_491_561)).abs() < 1e-12, "{}", g.dq_dxi(0.0));
    assert!((g.dq_dxi(0.0) + 0.442).abs() < 5e-4);
    // Negative on the whole bed [0, λ].
    for i in 0..=200 {
        let xi = 2.0 * i as f64 / 200.0;
        assert!(g.dq_dxi(xi) < 0.0, "dq/dξ({xi}) = {}", g.dq_dxi(xi));
    }
    // It is the derivative of q (central differences).
    for xi in [0.1, 0.7, 1.3, 1.9] {
        let d = 1e-5;
        let fd = (g.q(xi + d) - g.q(xi - d)) / (2.0 * d);
        assert!((fd - g.dq_dxi(xi)).abs() < 1e-8, "ξ = {xi}: {fd} vs {}", g.dq_dxi(xi));
    }
    // Bed absorptance: closed form and quadrature of |dq/dξ| agree, ≈ 0.670.
    let quad = integrate(|x| g.dq_dxi(x).abs(), 0.0, 2.0, 0.0, 1e-13, 200).unwrap();
    println!(
        "Gusarov λ=2 ρh=0.7: dq/dξ(0) = {:.6}, bed absorptance = {:.9} (quadrature {:.9}), reflectance {:.6}, to substrate {:.6}",
        g.dq_dxi(0.0),
        g.bed_absorptance(),
        quad,
        g.reflectance(),
        g.transmittance()
    );
    assert!((quad - g.bed_absorptance()).abs() < 1e-12);
    assert!((g.bed_absorptance() - 0.669_549_369_496).abs() < 1e-9);
    assert!((g.bed_absorptance() - 0.670).abs() < 1e-3);
    // Energy balance: absorbed + reflected + transmitted = 1.
    assert!((g.bed_absorptance() + g.reflectance() + g.transmittance() - 1.0).abs() < 1e-14);
}

#[test]
fn gusarov_without_reflection_is_beer_lambert() {
    // ρ_h = 0: a = 1, C = −4e^{2λ}, dq/dξ = −e^{−ξ}; absorptance 1 − e^{−λ}.
    let g = GusarovProfile::new(2.0, 0.0).unwrap();
    for xi in [0.0, 0.5, 1.0, 2.0] {
        assert!((g.dq_dxi(xi) + (-xi).exp()).abs() < 1e-14);
    }
    assert!((g.bed_absorptance() - (1.0 - (-2.0f64).exp())).abs() < 1e-14);
}

#[test]
fn gusarov_removable_singularity_at_three_quarters() {
    let at = |rho: f64| GusarovProfile::new(2.0, rho).unwrap();
    let mid = 0.5 * (at(0.749_99).dq_dxi(0.3) + at(0.750_01).dq_dxi(0.3));
    assert!((at(0.75).dq_dxi(0.3) - mid).abs() < 1e-7);
    let amid = 0.5 * (at(0.749).bed_absorptance() + at(0.751).bed_absorptance());
    assert!((at(0.75).bed_absorptance() - amid).abs() < 1e-5);
    assert!(at(0.75).bed_absorptance().is_finite());
}

#[test]
fn gusarov_rejects_bad_parameters() {
    assert!(matches!(GusarovProfile::new(2.0, 1.0), Err(LaserError::OutOfRange { .. })));
    assert!(matches!(GusarovProfile::new(2.0, -0.1), Err(LaserError::OutOfRange { .. })));
    assert!(matches!(GusarovProfile::new(0.0, 0.7), Err(LaserError::NotPositive { .. })));
    let mut p = GusarovParams::table_8_2(-1.0);
    assert!(matches!(GusarovSource::new(&p), Err(LaserError::NotPositive { name: "radius_m", .. })));
    p.radius_m = 60.0 * UM;
    p.bed_depth_m = f64::NAN;
    assert!(matches!(GusarovSource::new(&p), Err(LaserError::NotPositive { name: "bed_depth_m", .. })));
    let s = table_8_2_gusarov(60.0 * UM);
    assert!((s.extinction() - 2.0 / (40.0 * UM)).abs() < 1e-6);
}

// ------------------------------------------------------------------------------------------------
// Radial profiles and continuum normalization (5.3), (5.9)

#[test]
fn radial_profiles_are_normalized_on_the_plane() {
    for kind in
        [RadialKind::Gaussian, RadialKind::GaussianUntruncated, RadialKind::TopHat, RadialKind::GusarovBell]
    {
        let p = Radial::new(&RadialParams { kind, radius_m: 25.0 * UM }).unwrap();
        let f = |r: f64| 2.0 * std::f64::consts::PI * r * p.eval(r);
        let inner = integrate(f, 0.0, 25.0 * UM, 0.0, 1e-13, 500).unwrap();
        let outer = integrate_to_infinity(f, 25.0 * UM, 25.0 * UM, 0.0, 1e-13, 500).unwrap();
        println!("{kind:?}: ∫ I_rad da = {:.12} ({:.6} inside R)", inner + outer, inner);
        assert!((inner + outer - 1.0).abs() < 1e-10, "{kind:?}");
        if kind == RadialKind::GaussianUntruncated {
            assert!((inner - (1.0 - (-2.0f64).exp())).abs() < 1e-10); // 86.47 % inside R (5.4)
        } else {
            assert_eq!(outer, 0.0);
        }
    }
    // (5.5) at the peak and at R.
    let g = Radial::new(&RadialParams { kind: RadialKind::Gaussian, radius_m: 20.0 * UM }).unwrap();
    let peak = 2.0 / (std::f64::consts::PI * 400e-12 * (1.0 - (-2.0f64).exp()));
    assert!((g.eval(0.0) / peak - 1.0).abs() < 1e-14);
    assert!((g.eval(20.0 * UM) / (peak * (-2.0f64).exp()) - 1.0).abs() < 1e-12);
    assert_eq!(g.eval(20.0001 * UM), 0.0);
    assert!(Radial::new(&RadialParams { kind: RadialKind::TopHat, radius_m: -1.0 }).is_err());
}

fn all_sources() -> Vec<(&'static str, VolumetricSource)> {
    let sl = |radial, r| {
        VolumetricSource::SurfaceLayer(
            SurfaceLayerSource::new(&SurfaceLayerParams {
                radial,
                radius_m: r,
                layer_thickness_m: 10.0 * UM,
                absorptivity: 0.82,
            })
            .unwrap(),
        )
    };
    let bl = |radial, r, beta| {
        VolumetricSource::BeerLambert(
            BeerLambertSource::new(&BeerLambertParams {
                radial,
                radius_m: r,
                extinction_per_m: beta,
                depth_m: 40.0 * UM,
                absorptivity: 0.82,
            })
            .unwrap(),
        )
    };
    vec![
        ("surface layer, Gaussian (5.5)", sl(RadialKind::Gaussian, 40.0 * UM)),
        ("surface layer, top hat", sl(RadialKind::TopHat, 40.0 * UM)),
        ("Beer-Lambert (5.13) beta=5e4/m, Gaussian (5.5)", bl(RadialKind::Gaussian, 40.0 * UM, 5e4)),
        (
            "Beer-Lambert (5.13) beta=5e4/m, Gaussian (5.4)",
            bl(RadialKind::GaussianUntruncated, 40.0 * UM / 3.0, 5e4),
        ),
        ("Beer-Lambert (5.13) beta=0, top hat", bl(RadialKind::TopHat, 40.0 * UM, 0.0)),
        ("Gusarov (5.10)-(5.11), table 8.2", VolumetricSource::Gusarov(table_8_2_gusarov(40.0 * UM))),
    ]
}

#[test]
fn continuum_integral_equals_absorptance() {
    for (name, s) in all_sources() {
        let i = continuum_integral(&s);
        println!("{name}: continuum ∫∫ I = {i:.10}, absorptance {:.10}", s.absorptance());
        assert!((i - s.absorptance()).abs() < 1e-6, "{name}: {i} vs {}", s.absorptance());
    }
    let g = table_8_2_gusarov(60.0 * UM);
    assert!((continuum_integral(&g) - 0.669_549_369_5).abs() < 1e-6);
}

#[test]
fn source_values_and_cutoffs() {
    let b = BeerLambertSource::new(&BeerLambertParams {
        radial: RadialKind::Gaussian,
        radius_m: 20.0 * UM,
        extinction_per_m: 5e4,
        depth_m: 40.0 * UM,
        absorptivity: 0.82,
    })
    .unwrap();
    let irad0 = 2.0 / (std::f64::consts::PI * 400e-12 * (1.0 - (-2.0f64).exp()));
    let z = 10.0 * UM;
    let expect = 0.82 * irad0 * 5e4 / (1.0 - (-2.0f64).exp()) * (-0.5f64).exp();
    assert!((b.intensity(0.0, z) / expect - 1.0).abs() < 1e-13);
    assert_eq!(b.intensity(0.0, -1e-9), 0.0);
    assert_eq!(b.intensity(0.0, 40.1 * UM), 0.0);
    assert_eq!(b.intensity(20.1 * UM, z), 0.0);
    let bad = BeerLambertParams {
        absorptivity: 1.2,
        ..BeerLambertParams {
            radial: RadialKind::Gaussian,
            radius_m: 20.0 * UM,
            extinction_per_m: 5e4,
            depth_m: 40.0 * UM,
            absorptivity: 0.82,
        }
    };
    assert!(matches!(BeerLambertSource::new(&bad), Err(LaserError::OutOfRange { name: "absorptivity", .. })));
    let g = table_8_2_gusarov(60.0 * UM);
    // Radial part is the bell (5.10), not the Gaussian: I(R/2, z)/I(0, z) = (1 − 1/4)² = 0.5625.
    assert!((g.intensity(30.0 * UM, z) / g.intensity(0.0, z) - 0.5625).abs() < 1e-14);
    assert!((g.depth_profile(0.0) - 5e4 * 0.441_990_851_491_561).abs() < 1e-6);
    let sl = SurfaceLayerSource::new(&SurfaceLayerParams {
        radial: RadialKind::Gaussian,
        radius_m: 20.0 * UM,
        layer_thickness_m: 2.0 * UM,
        absorptivity: 0.5,
    })
    .unwrap();
    assert!((sl.intensity(0.0, 1.0 * UM) / (0.5 * irad0 / (2.0 * UM)) - 1.0).abs() < 1e-14);
    assert_eq!(sl.intensity(0.0, 2.0 * UM), 0.0);
    assert!(SurfaceLayerSource::new(&SurfaceLayerParams {
        layer_thickness_m: 0.0,
        ..SurfaceLayerParams {
            radial: RadialKind::Gaussian,
            radius_m: 20.0 * UM,
            layer_thickness_m: 2.0 * UM,
            absorptivity: 0.5,
        }
    })
    .is_err());
}

// ------------------------------------------------------------------------------------------------
// Point-cloud convergence: Σ_p I_p v_p → absorptance

#[test]
fn point_cloud_sum_converges_to_absorptance() {
    let ns = [8, 16, 32, 64];
    let x = 40.0 * UM;
    for (name, s) in all_sources() {
        let depth = s.depth_support().min(40.0 * UM);
        let (errs, orders) = convergence(name, &s, x, depth, &ns);
        let fit = fitted_order(&errs);
        let fit_fine = fitted_order(&errs[1..]);
        println!("  fitted order: all levels {fit:.2}, finest three {fit_fine:.2}");
        let r = s.radial_support();
        if r.is_infinite() || name.contains("Gusarov") {
            // Smooth (untruncated Gaussian; C¹ bell (5.10) vanishing at R; depth profiles smooth on
            // cells aligned with z = 0 and z = L): the midpoint rule converges with order 2.
            // Gusarov's sum is a product of a radial sum (bell: error of order > 3, negative) and
            // a depth sum (order 2, positive), which cancel near h = 5 µm; so the single-level
            // orders there are meaningless, and the finest pair is the asymptotic one (the two
            // factors are checked separately in `gusarov_midpoint_sums_by_factor`).
            let last = *orders.last().unwrap();
            assert!(last >= 1.5, "{name}: orders {orders:?}");
            if !name.contains("Gusarov") {
                assert!(orders.iter().all(|o| *o >= 1.8), "{name}: orders {orders:?}");
            }
            assert!(errs.last().unwrap().1 < 2e-4, "{name}");
        } else {
            // I_rad jumps at r = R by J (top hat: its value, (5.5): e⁻² of the peak). Only the cells
            // cut by the circle err, and they lie in the annulus R ± h/√2, so
            // |error| <= ζ·J·2√2·πR·h: first order, plus lattice noise (Gauss circle problem)
            // that makes single-level orders erratic (even negative) and the mean order ~1–1.5.
            let jump_per_area = {
                // ζ·I_rad(R⁻) = depth integral of I just inside R (I_dep integrates to 1 over the box depth).
                let zs = s.depth_support();
                integrate(|z| s.intensity(r * (1.0 - 1e-12), z), 0.0, zs, 0.0, 1e-12, 500).unwrap()
            };
            for &(h, e) in &errs {
                let bound = jump_per_area * 2.0 * 2f64.sqrt() * std::f64::consts::PI * r * h;
                assert!(e <= bound, "{name}: h = {h}: error {e} above the first-order bound {bound}");
            }
            assert!(fit_fine >= 1.0, "{name}: fitted order {fit_fine}");
            assert!(errs.last().unwrap().1 < 5e-3, "{name}");
        }
    }
}

#[test]
fn gusarov_midpoint_sums_by_factor() {
    use std::fmt::Write;
    let g = table_8_2_gusarov(40.0 * UM);
    let bell = Radial::new(&RadialParams { kind: RadialKind::GusarovBell, radius_m: 40.0 * UM }).unwrap();
    let l = 40.0 * UM;
    let mut t = String::from("\nGusarov factors: depth Σ I_dep h → 0.669549369, radial Σ I_rad h² → 1\n");
    writeln!(t, "{:>8} {:>14} {:>7} {:>14} {:>7}", "h [µm]", "depth err", "order", "radial err", "order")
        .unwrap();
    let mut prev: Option<(f64, f64)> = None;
    for n in [8usize, 16, 32, 64, 128, 256] {
        let h = l / n as f64;
        let dz: f64 =
            ordered_sum(&(0..n).map(|k| g.depth_profile((k as f64 + 0.5) * h) * h).collect::<Vec<_>>());
        let m = 2 * n;
        let cells: Vec<f64> = (0..m * m)
            .map(|ij| {
                let (i, j) = (ij / m, ij % m);
                let x = -l + (i as f64 + 0.5) * h;
                let y = -l + (j as f64 + 0.5) * h;
                bell.eval(x.hypot(y)) * h * h
            })
            .collect();
        let dr = ordered_sum(&cells);
        let (ez, er) = (dz - g.absorptance(), dr - 1.0);
        let (oz, or) =
            prev.map_or((f64::NAN, f64::NAN), |(pz, pr)| ((pz / ez.abs()).log2(), (pr / er.abs()).log2()));
        writeln!(t, "{:>8.4} {ez:>14.3e} {oz:>7.2} {er:>14.3e} {or:>7.2}", h / UM).unwrap();
        if prev.is_some() {
            assert!((oz - 2.0).abs() < 0.05, "depth order {oz}");
            assert!(or >= 2.0, "radial order {or}");
        }
        prev = Some((ez.abs(), er.abs()));
    }
    print!("{t}");
}

// ------------------------------------------------------------------------------------------------
// Orchestration: depths, determinism, renormalization, errors

#[test]
fn column_top_depths_on_box_and_sphere() {
    let h = 2.0 * UM;
    let (pos, vol) = box_cloud(10.0 * UM, 10.0 * UM, h);
    let mut d = vec![0.0; pos.len()];
    column_top_depths(&pos, &vol, h, &mut d).unwrap();
    for (p, dp) in pos.iter().zip(&d) {
        assert!((dp - (-p[2])).abs() < 1e-18, "{p:?}: {dp}");
    }
    // Sphere: the column top is the analytic surface √(R² − r'²) of the highest column within the
    // lateral search radius h, up to the grid resolution (the cell centers' tops sit within h of
    // the sphere): never below the own column's top, never above the top at r − √2·h.
    let rs = 20.0 * UM;
    let h = 1.0 * UM;
    let (pos, vol) = sphere_cloud(rs, h);
    let mut d = vec![0.0; pos.len()];
    column_top_depths(&pos, &vol, h, &mut d).unwrap();
    let top = |r: f64| (rs * rs - r * r).max(0.0).sqrt();
    let (mut below, mut above, mut mean_dev): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for (p, dp) in pos.iter().zip(&d) {
        let r = p[0].hypot(p[1]);
        let zt = p[2] + dp;
        below = below.max(top(r) - zt);
        above = above.max(zt - top((r - 2f64.sqrt() * h).max(0.0)));
        mean_dev += (zt - top(r)).abs() / pos.len() as f64;
        assert!(*dp > 0.0);
    }
    println!(
        "sphere column tops: max below own-column top {:.3} µm, max above the top at r−√2h {:.3} µm, mean |dev| {:.3} µm",
        below / UM,
        above / UM,
        mean_dev / UM
    );
    assert!(below < h && above < h && mean_dev < 0.5 * h);
    let mut short = vec![0.0; 3];
    assert!(matches!(
        column_top_depths(&pos, &vol, 1.0 * UM, &mut short),
        Err(LaserError::LengthMismatch { .. })
    ));
    assert!(column_top_depths(&pos, &vol, 0.0, &mut d).is_err());
}

#[test]
fn results_do_not_depend_on_thread_count() {
    let s = table_8_2_gusarov(40.0 * UM);
    let (pos, vol) = box_cloud(40.0 * UM, 40.0 * UM, 2.0 * UM);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut d = vec![0.0; pos.len()];
            column_top_depths(&pos, &vol, 2.0 * UM, &mut d).unwrap();
            let mut out = vec![0.0; pos.len()];
            let sum = point_powers(&s, 22.0, [3.0 * UM, -5.0 * UM], &pos, &d, &vol, true, &mut out).unwrap();
            (d, out, sum, ordered_sum(&vol))
        })
    };
    let a = run(1);
    let b = run(3);
    assert!(a.0.iter().zip(&b.0).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert!(a.1.iter().zip(&b.1).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert_eq!(a.2.deposited_w.to_bits(), b.2.deposited_w.to_bits());
    assert_eq!(a.3.to_bits(), b.3.to_bits());
    assert!(pos.len() > 10 * meltpoint::laser::deposit::SUM_CHUNK);
}

#[test]
fn ordered_sum_is_compensated() {
    let mut xs = vec![0.1; 10_000];
    xs[17] = 1e16;
    xs[5_000] = -1e16;
    let s = ordered_sum(&xs);
    // Exact sum of the 9998 values 0.1 (as doubles) is 999.8 up to the representation of 0.1.
    assert!((s - 9998.0 * 0.1).abs() < 1e-9, "{s}");
    assert_eq!(ordered_sum(&[]), 0.0);
}

#[test]
fn renormalization_deposits_absorptance_times_power() {
    let s = table_8_2_gusarov(40.0 * UM);
    // Half the bed is missing: the plain sum loses energy, the renormalized one does not.
    let (pos, vol) = box_cloud(40.0 * UM, 40.0 * UM, 2.0 * UM);
    let keep: Vec<usize> = (0..pos.len()).filter(|&i| pos[i][0] > 10.0 * UM).collect();
    let pos: Vec<_> = keep.iter().map(|&i| pos[i]).collect();
    let vol: Vec<_> = keep.iter().map(|&i| vol[i]).collect();
    let mut d = vec![0.0; pos.len()];
    column_top_depths(&pos, &vol, 2.0 * UM, &mut d).unwrap();
    let mut out = vec![0.0; pos.len()];
    let p = 22.0;
    let plain = point_powers(&s, p, [0.0, 0.0], &pos, &d, &vol, false, &mut out).unwrap();
    let corr = point_powers(&s, p, [0.0, 0.0], &pos, &d, &vol, true, &mut out).unwrap();
    assert!(plain.deposited_w < 0.5 * s.absorptance() * p);
    assert!((corr.deposited_w / (s.absorptance() * p) - 1.0).abs() < 1e-13);
    assert!((corr.scale * plain.raw_w / p - s.absorptance()).abs() < 1e-13);
    // Nothing lit: nothing deposited, no division by zero.
    let far = point_powers(&s, p, [1.0, 1.0], &pos, &d, &vol, true, &mut out).unwrap();
    assert_eq!(far.deposited_w, 0.0);
    assert!(out.iter().all(|o| *o == 0.0));
    // Bad input is an error, not a panic.
    let mut bad = vol.clone();
    bad[3] = -1.0;
    assert!(matches!(
        point_powers(&s, p, [0.0, 0.0], &pos, &d, &bad, true, &mut out),
        Err(LaserError::Negative { name: "volumes", .. })
    ));
    assert!(point_powers(&s, p, [0.0, 0.0], &pos, &d[1..], &vol, true, &mut out).is_err());
    assert!(point_powers(&s, -1.0, [0.0, 0.0], &pos, &d, &vol, true, &mut out).is_err());
}

// ------------------------------------------------------------------------------------------------
// Power in time (5.1)–(5.2)

fn pulsed(p: f64, period: f64, duty: f64) -> PowerSchedule {
    PowerSchedule::new(&PowerParams {
        power_w: p,
        pulse: Some(PulseParams { period_s: period, duty }),
        off_after_s: None,
    })
    .unwrap()
}

#[test]
fn pulse_energy_is_exact() {
    let (p, period, duty) = (10.0, 1e-5, 0.3);
    let s = pulsed(p, period, duty);
    assert!((s.effective_power() - 3.0).abs() < 1e-15); // (5.1)
                                                        // Whole periods from an arbitrary phase.
    for t0 in [0.0, 3.3 * period, 0.05, 1.234_567e-3] {
        let e = s.energy(t0, t0 + 7.0 * period);
        assert!((e / (7.0 * p * duty * period) - 1.0).abs() < 1e-9, "t0 = {t0}: {e}");
    }
    // Partial periods: [0, 2.5T] holds 2 full pulses (2 × 0.3T) + min(0.5, 0.3)T of on-time.
    assert!((s.energy(0.0, 2.5 * period) / (p * 0.9 * period) - 1.0).abs() < 1e-12);
    assert!((s.energy(0.1 * period, 0.2 * period) / (p * 0.1 * period) - 1.0).abs() < 1e-12);
    assert_eq!(s.energy(0.4 * period, 0.9 * period), 0.0);
    assert_eq!(s.energy(1.0, 0.5), 0.0);
    assert_eq!(s.energy(-1.0, 0.0), 0.0);
    // Pulses shorter than the step are not aliased: 1 % duty at 1 MHz, steps of 10 µs.
    let short = pulsed(100.0, 1e-6, 0.01);
    for k in 0..50 {
        let t0 = k as f64 * 1e-5;
        let e = short.energy(t0, t0 + 1e-5);
        assert!((e / (10.0 * 100.0 * 1e-8) - 1.0).abs() < 1e-8, "step {k}: {e}");
    }
    // Instantaneous power matches (5.2).
    assert_eq!(s.power(0.0), p);
    assert_eq!(s.power(0.29 * period), p);
    assert_eq!(s.power(0.31 * period), 0.0);
    assert_eq!(s.power(-1e-9), 0.0);
}

#[test]
fn pulse_energy_against_brute_force() {
    let s = pulsed(7.0, 3.7e-6, 0.42);
    let (t0, t1) = (1.1e-6, 2.93e-5);
    let n = 2_000_000;
    let dt = (t1 - t0) / n as f64;
    let brute: f64 = (0..n).map(|i| s.power(t0 + (i as f64 + 0.5) * dt) * dt).sum();
    assert!((s.energy(t0, t1) / brute - 1.0).abs() < 1e-5, "{} vs {brute}", s.energy(t0, t1));
}

#[test]
fn step_energies_add_up_to_the_total() {
    let mut s = PowerParams {
        power_w: 5.0,
        pulse: Some(PulseParams { period_s: 2e-6, duty: 0.25 }),
        off_after_s: None,
    };
    s.off_after_s = Some(7.3e-5);
    let s = PowerSchedule::new(&s).unwrap();
    let t_end = 1e-4;
    // Arbitrary steps from a fixed LCG.
    let mut state: u64 = 12345;
    let mut t = 0.0;
    let mut total = Vec::new();
    while t < t_end {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let dt = 1e-7 + 3e-6 * ((state >> 11) as f64 / (1u64 << 53) as f64);
        let t1 = (t + dt).min(t_end);
        total.push(s.energy(t, t1));
        t = t1;
    }
    let sum = ordered_sum(&total);
    let whole = s.energy(0.0, t_end);
    // 36 full periods before 7.2e-5, then 1e-6 of the 37th period, which holds its whole 0.5e-6 pulse.
    let exact = 5.0 * 37.0 * 0.5e-6;
    println!("pulsed: {} steps, Σ step energies = {sum:.15e}, whole = {whole:.15e}", total.len());
    assert!((sum / whole - 1.0).abs() < 1e-12);
    assert!((whole / exact - 1.0).abs() < 1e-12);
    assert_eq!(s.energy(7.3e-5, 1.0), 0.0);
}

#[test]
fn power_parameters_are_validated() {
    let base = PowerParams {
        power_w: 1.0,
        pulse: Some(PulseParams { period_s: 1e-6, duty: 0.5 }),
        off_after_s: None,
    };
    for duty in [0.0, -0.1, 1.5, f64::NAN] {
        let p = PowerParams { pulse: Some(PulseParams { period_s: 1e-6, duty }), ..base };
        assert!(matches!(PowerSchedule::new(&p), Err(LaserError::OutOfRange { name: "pulse.duty", .. })));
    }
    let p = PowerParams { pulse: Some(PulseParams { period_s: -1e-6, duty: 0.5 }), ..base };
    assert!(matches!(PowerSchedule::new(&p), Err(LaserError::NotPositive { name: "pulse.period_s", .. })));
    assert!(PowerSchedule::new(&PowerParams { power_w: -1.0, ..base }).is_err());
    assert!(PowerSchedule::new(&PowerParams { off_after_s: Some(-1.0), ..base }).is_err());
    // Duty 1 is continuous; from_effective inverts (5.1).
    let full = PowerParams { pulse: Some(PulseParams { period_s: 1e-6, duty: 1.0 }), ..base };
    assert!((PowerSchedule::new(&full).unwrap().energy(0.0, 3.3e-6) - 3.3e-6).abs() < 1e-20);
    let eff = PowerSchedule::new(&PowerParams::pulsed_from_effective(0.25, 100e3, 2e-6).unwrap()).unwrap();
    assert!((eff.effective_power() - 0.25).abs() < 1e-15);
    assert!((eff.power(1e-6) - 0.25 / 0.2).abs() < 1e-12);
}

// ------------------------------------------------------------------------------------------------
// Scan path

#[test]
fn scan_path_tracks_and_fixed_spot() {
    let params = ScanPathParams {
        fixed_spot_xy: None,
        tracks: vec![
            TrackParams { from_xy: [0.0, 0.0], to_xy: [100.0 * UM, 0.0], speed_m_s: 0.2, idle_before_s: 0.0 },
            TrackParams {
                from_xy: [100.0 * UM, 50.0 * UM],
                to_xy: [0.0, 50.0 * UM],
                speed_m_s: 0.5,
                idle_before_s: 1e-4,
            },
        ],
        start_s: 1e-5,
    };
    let path = ScanPath::new(&params).unwrap();
    // Track 1: [1e-5, 5.1e-4); idle until 6.1e-4; track 2: [6.1e-4, 8.1e-4).
    assert!((path.end_time() - 8.1e-4).abs() < 1e-15);
    assert!(!path.is_on(0.0));
    assert!(path.is_on(2e-5));
    assert!(!path.is_on(5.5e-4));
    assert!(path.is_on(7e-4));
    assert!(!path.is_on(9e-4));
    let p = path.position(2.6e-4); // halfway along track 1
    assert!((p[0] - 50.0 * UM).abs() < 1e-15 && p[1] == 0.0);
    assert_eq!(path.position(5.5e-4), [100.0 * UM, 50.0 * UM]); // waits at the next start
    assert_eq!(path.position(1.0), [0.0, 50.0 * UM]);
    // A step straddling the end of track 1 and the start of track 2 (large step).
    let lit = path.lit_intervals(5.0e-4, 6.2e-4);
    assert_eq!(lit.len(), 2);
    assert!((lit[0].t1 - lit[0].t0 - 1e-5).abs() < 1e-15 && (lit[1].t1 - lit[1].t0 - 1e-5).abs() < 1e-15);
    assert!((lit[0].spot_xy[0] - 99.0 * UM).abs() < 1e-12); // midpoint of the lit piece
    assert!((lit[1].spot_xy[0] - 97.5 * UM).abs() < 1e-12);

    // Laser: energies of the lit pieces follow P(t); midpoint spot for one step.
    let laser = Laser::new(&LaserParams {
        power: PowerParams::continuous(20.0),
        path: params.clone(),
        source: SourceParams::Gusarov(GusarovParams::table_8_2(60.0 * UM)),
        renormalize: false,
    })
    .unwrap();
    let dep = laser.deposits(5.0e-4, 6.2e-4);
    assert_eq!(dep.len(), 2);
    assert!((dep[0].energy_j - 20.0 * 1e-5).abs() < 1e-15);
    assert!((dep.iter().map(|d| d.step_power_w).sum::<f64>() - 20.0 * 2e-5 / 1.2e-4).abs() < 1e-12);
    let one = laser.deposits(1e-4, 1e-4 + 1e-6);
    assert_eq!(one.len(), 1);
    assert!((one[0].spot_xy[0] - 0.2 * (1e-4 + 0.5e-6 - 1e-5)).abs() < 1e-15);
    assert!(laser.deposits(5.2e-4, 6.0e-4).is_empty());
    assert!(laser.is_on(3e-4) && !laser.is_on(5.5e-4));

    let fixed = ScanPath::new(&ScanPathParams::fixed([1.0, 2.0])).unwrap();
    assert!(fixed.is_on(0.0) && fixed.is_on(1e3) && !fixed.is_on(-1.0));
    assert_eq!(fixed.lit_intervals(-1.0, 1.0)[0].t0, 0.0);
    assert_eq!(fixed.position(5.0), [1.0, 2.0]);

    assert!(matches!(
        ScanPath::new(&ScanPathParams { tracks: vec![], ..params.clone() }),
        Err(LaserError::Path(_))
    ));
    assert!(matches!(
        ScanPath::new(&ScanPathParams { fixed_spot_xy: Some([0.0, 0.0]), ..params.clone() }),
        Err(LaserError::Path(_))
    ));
    let mut bad = params.clone();
    bad.tracks[1].speed_m_s = 0.0;
    assert!(matches!(
        ScanPath::new(&bad),
        Err(LaserError::NotPositive { name: "path.tracks.speed_m_s", .. })
    ));
}

#[test]
fn laser_params_round_trip_through_serde() {
    let p = LaserParams {
        power: PowerParams {
            power_w: 22.0,
            pulse: Some(PulseParams { period_s: 1e-5, duty: 0.2 }),
            off_after_s: Some(1e-3),
        },
        path: ScanPathParams {
            fixed_spot_xy: None,
            tracks: vec![TrackParams {
                from_xy: [-1e-4, 0.0],
                to_xy: [1e-4, 0.0],
                speed_m_s: 0.2,
                idle_before_s: 0.0,
            }],
            start_s: 0.0,
        },
        source: SourceParams::BeerLambert(BeerLambertParams {
            radial: RadialKind::TopHat,
            radius_m: 2e-5,
            extinction_per_m: 5e4,
            depth_m: 4e-5,
            absorptivity: 0.82,
        }),
        renormalize: true,
    };
    let j = serde_json::to_string(&p).unwrap();
    assert!(j.contains("\"kind\":\"beer_lambert\"") && j.contains("\"top_hat\""), "{j}");
    let back: LaserParams = serde_json::from_str(&j).unwrap();
    assert_eq!(back, p);
    // Defaults of table 8.2 for Gusarov; unknown keys are rejected.
    let g: SourceParams = serde_json::from_str(r#"{"kind":"gusarov","radius_m":6e-5}"#).unwrap();
    assert_eq!(g, SourceParams::Gusarov(GusarovParams::table_8_2(6e-5)));
    assert!(serde_json::from_str::<PowerParams>(r#"{"power_w":1.0,"duty":0.5}"#).is_err());
}

// ------------------------------------------------------------------------------------------------
// §7.4: sphere, Beer–Lambert, table 7.1

#[test]
fn sphere_of_section_7_4_reproduces_table_7_1() {
    let rs = 20.0 * UM;
    let p_laser = 2.5;
    let t_irr: f64 = 1e-4;
    let dt: f64 = 1e-7;
    // §7.4: Gaussian (5.5), R = 20 µm, ζ = 0.82, L = 40 µm. β is not stated in §7.4; (5.13) takes
    // the constant β of (5.11)₂, β = λ/L with the seed's only λ (table 8.2: λ = 2) → 5·10⁴ /m.
    let source = BeerLambertSource::new(&BeerLambertParams {
        radial: RadialKind::Gaussian,
        radius_m: 20.0 * UM,
        extinction_per_m: 2.0 / (40.0 * UM),
        depth_m: 40.0 * UM,
        absorptivity: 0.82,
    })
    .unwrap();
    let laser = |renormalize| Laser {
        power: PowerSchedule::new(&PowerParams::continuous(p_laser)).unwrap(),
        path: ScanPath::new(&ScanPathParams::fixed([0.0, 0.0])).unwrap(),
        source: VolumetricSource::BeerLambert(source),
        renormalize,
    };
    let h = 1.0 * UM;
    let (pos, vol) = sphere_cloud(rs, h);
    // Depth as in (6.8): below the focal plane on the irradiated surface, the sphere's top.
    let mut d_plane = vec![0.0; pos.len()];
    depths_below_plane(&pos, rs, &mut d_plane).unwrap();
    let mut d_col = vec![0.0; pos.len()];
    column_top_depths(&pos, &vol, h, &mut d_col).unwrap();

    // Time loop of 1000 steps of 0.1 µs, as in §7.4.
    let absorbed = |laser: &Laser, depths: &[f64]| -> (f64, PointPowerSummary) {
        let mut out = vec![0.0; pos.len()];
        let mut e = Vec::new();
        let mut last = None;
        let n = (t_irr / dt).round() as usize;
        for k in 0..n {
            let (t0, t1) = (k as f64 * dt, (k + 1) as f64 * dt);
            for dep in laser.deposits(t0, t1) {
                let s = point_powers(
                    &laser.source,
                    dep.step_power_w,
                    dep.spot_xy,
                    &pos,
                    depths,
                    &vol,
                    laser.renormalize,
                    &mut out,
                )
                .unwrap();
                e.push(s.deposited_w * (t1 - t0));
                last = Some(s);
            }
        }
        (ordered_sum(&e), last.unwrap())
    };
    let (plain, s_plain) = absorbed(&laser(false), &d_plane);
    let (corr, _) = absorbed(&laser(true), &d_plane);
    let (plain_col, _) = absorbed(&laser(false), &d_col);
    // (7.13) read literally: I·πR²L/v_h^HAZ with v_h^HAZ the discrete heated volume.
    let cyl = std::f64::consts::PI * (20.0 * UM).powi(2) * 40.0 * UM;
    let literal = plain * cyl / s_plain.heated_volume_m3;
    let mj = 1e3;
    println!(
        "\n§7.4 sphere R=20 µm, {} points (h = 1 µm), P = 2.5 W, 0.1 ms, β = 5e4/m, ζ = 0.82",
        pos.len()
    );
    println!("  plain, depth below the top plane (6.8): {:.4} mJ   (table 7.1: 0.152)", plain * mj);
    println!(
        "  renormalized (§7.4 correction):         {:.4} mJ   (table 7.1: 0.206; ζPt = 0.205)",
        corr * mj
    );
    println!("  plain, depth below each column's top:   {:.4} mJ", plain_col * mj);
    println!(
        "  (7.13) literal, πR²L/v_HAZ = {:.3} (v_HAZ = {:.0} µm³): {:.4} mJ",
        cyl / s_plain.heated_volume_m3,
        s_plain.heated_volume_m3 / UM.powi(3),
        literal * mj
    );
    // Finer grid, one step (the spot does not move and P is constant).
    let (pf, vf) = sphere_cloud(rs, 0.5 * UM);
    let mut df = vec![0.0; pf.len()];
    depths_below_plane(&pf, rs, &mut df).unwrap();
    let mut out = vec![0.0; pf.len()];
    let fine = point_powers(&source, p_laser, [0.0, 0.0], &pf, &df, &vf, false, &mut out).unwrap();
    println!("  plain, h = 0.5 µm ({} points):         {:.4} mJ", pf.len(), fine.deposited_w * t_irr * mj);

    assert!((plain * mj / 0.152 - 1.0).abs() < 0.03, "plain {} mJ", plain * mj);
    assert!((corr * mj / 0.206 - 1.0).abs() < 0.03, "corrected {} mJ", corr * mj);
    assert!((corr / (0.82 * p_laser * t_irr) - 1.0).abs() < 1e-12);
    assert!((fine.deposited_w * t_irr * mj / 0.152 - 1.0).abs() < 0.03);
    // Column-top depth and the literal (7.13) do not give table 7.1.
    assert!(plain_col * mj > 0.17);
    assert!(literal > 1.1 * 0.82 * p_laser * t_irr);
}
