//! The chapter-4 constitutive update (#16) per material point, by phase: `point_update`
//! (the stress and history of a step, as in the accepted point update) and `point_tangent`
//! (the same with the dual-number tangent dτ/d(ΔF, θ) through the return mapping and its
//! implicit-function correction, as in every Newton iteration's assembly). Inputs are those
//! of the point tests in `src/physics/constitutive/tests.rs`: an elastic point, a plastically
//! loading J2 point (on the yield surface after the return), a J2 point at finite strain,
//! a visco-plastic (Bingham) point at 1200 K, a mushy point at 1750 K and a Newtonian liquid
//! at 2000 K. Each row prints ns per call over `MELTPOINT_BENCH_CALLS` calls (default 200 000)
//! and the ratio to the elastic point; one thread.
//!
//! `cargo bench --bench constitutive`

use std::hint::black_box;
use std::time::Instant;

use meltpoint::material::MaterialData;
use meltpoint::physics::constitutive::{point_tangent, point_update, ConstitutiveModel, Phase, PointHistory};
use nalgebra::Matrix3;

struct Case {
    name: &'static str,
    h: PointHistory,
    f_n: Matrix3<f64>,
    df: Matrix3<f64>,
    theta: f64,
    dt: f64,
}

fn cases(m: &ConstitutiveModel) -> Vec<Case> {
    let virgin = |t: f64| PointHistory::virgin(m, t);
    // A plastic state at 400 K: a virgin point sheared by 1.5 % and stretched.
    let f_p = Matrix3::new(1.004, 0.015, 0.002, 0.001, 0.998, -0.004, 0.0, 0.003, 1.001);
    let h_p = point_update(m, &virgin(400.0), &Matrix3::identity(), &f_p, 400.0, 1e-6)
        .expect("plastic state")
        .history;
    let f1 = Matrix3::new(1.05, 0.25, 0.0, 0.0, 0.97, 0.02, 0.01, 0.0, 1.0);
    let h1 = point_update(m, &virgin(600.0), &Matrix3::identity(), &f1, 600.0, 1e-6)
        .expect("finite state")
        .history;
    let visco = Matrix3::new(1.003, 0.006, 0.0, 0.0, 0.998, 0.002, 0.0, 0.0, 1.0);
    vec![
        Case {
            name: "solid, elastic (500 K)",
            h: virgin(500.0),
            f_n: Matrix3::new(1.0001, 0.00004, 0.0, -0.00002, 0.99994, 0.00006, 0.00004, 0.0, 1.00002),
            df: Matrix3::new(
                1.00004, 0.00006, -0.00002, 0.00002, 0.99996, 0.00004, -0.00004, 0.00002, 1.00006,
            ),
            theta: 500.0,
            dt: 1e-6,
        },
        Case {
            name: "solid, J2 plastic loading (450 K)",
            h: h_p,
            f_n: f_p,
            df: Matrix3::new(1.002, 0.004, 0.0005, 0.001, 0.999, -0.001, 0.0, 0.0005, 1.0),
            theta: 450.0,
            dt: 1e-6,
        },
        Case {
            name: "solid, J2 at finite strain (620 K)",
            h: h1,
            f_n: f1,
            df: Matrix3::new(1.02, 0.05, 0.01, -0.01, 0.99, 0.03, 0.0, 0.02, 1.01),
            theta: 620.0,
            dt: 1e-6,
        },
        Case {
            name: "visco-plastic, Bingham (1200 K)",
            h: PointHistory { phase: m.phase(1200.0), ..h_p },
            f_n: f_p,
            df: visco,
            theta: 1200.0,
            dt: 1e-5,
        },
        Case {
            name: "mushy, Bingham (1750 K)",
            h: PointHistory { phase: m.phase(1750.0), ..h_p },
            f_n: f_p,
            df: visco,
            theta: 1750.0,
            dt: 1e-5,
        },
        Case {
            name: "liquid, Newtonian (2000 K)",
            h: PointHistory { phase: Phase::Liquid, ..virgin(1900.0) },
            f_n: Matrix3::new(1.02, 0.01, 0.0, 0.0, 0.99, 0.02, 0.01, 0.0, 1.01),
            df: Matrix3::new(1.001, 0.002, 0.0, -0.001, 0.999, 0.0005, 0.0, 0.001, 1.0002),
            theta: 2000.0,
            dt: 1e-6,
        },
    ]
}

/// ns per call of `f` over `n` calls.
fn time(n: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..n / 20 {
        f();
    }
    let t = Instant::now();
    for _ in 0..n {
        f();
    }
    t.elapsed().as_secs_f64() / n as f64 * 1e9
}

fn main() {
    let n: usize =
        std::env::var("MELTPOINT_BENCH_CALLS").ok().and_then(|v| v.parse().ok()).unwrap_or(200_000);
    let data = MaterialData::library("ss316l").expect("ss316l data");
    let m = ConstitutiveModel::from_data(&data).expect("ss316l model");
    println!("constitutive update per point, SS316L, {n} calls per row, one thread");
    println!(
        "{:<36} {:>8} {:>14} {:>14} {:>10} {:>10}",
        "case", "phase", "update [ns]", "tangent [ns]", "upd/elast", "tan/elast"
    );
    let mut base: Option<(f64, f64)> = None;
    for c in cases(&m) {
        let u = point_update(&m, &c.h, &c.f_n, &c.df, c.theta, c.dt).expect("update");
        let tu = time(n, || {
            black_box(point_update(&m, black_box(&c.h), &c.f_n, black_box(&c.df), c.theta, c.dt).ok());
        });
        let tt = time(n, || {
            black_box(point_tangent(&m, black_box(&c.h), &c.f_n, black_box(&c.df), c.theta, c.dt).ok());
        });
        let (bu, bt) = *base.get_or_insert((tu, tt));
        println!(
            "{:<36} {:>8} {:>14.1} {:>14.1} {:>10.2} {:>10.2}   (Δγ = {:.2e}, {} local iterations)",
            c.name,
            format!("{:?}", u.history.phase),
            tu,
            tt,
            tu / bu,
            tt / bt,
            u.delta_gamma,
            u.local_iterations
        );
    }
}
