//! `physics.mechanics = "full"` (#16) at library level: the chapter-4 model wired into the
//! thermo-mechanical run. Each check against a number derived here. One `#[test]` because MPI
//! and PETSc start once per process; figures print with `--nocapture`.

#![allow(clippy::needless_range_loop)]

use meltpoint::diagnostics::stages::Stages;
use meltpoint::petsc::Petsc;
use meltpoint::physics::constitutive::ConstitutiveModel;
use meltpoint::scene::load;
use meltpoint::setup::build;
use meltpoint::solver::mechanics::TmRun;

fn setup(scene: &str, set: &[&str]) -> TmRun {
    let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    let sc = load(std::path::Path::new(scene), &set).expect("scene").scene;
    let p = build(&sc, std::path::Path::new("jobs/scenes")).expect("build");
    TmRun::new(&sc, p).expect("run")
}

/// The assembled tangent against central differences of the residual at `x`: worst error
/// relative to each column's largest entry, and the number of columns checked.
fn fd_check(petsc: &Petsc, r: &TmRun, dt: f64, x: &[f64], h_u: f64) -> (f64, usize) {
    let n = x.len();
    let jac = r.tangent_for_test(petsc, dt, x).expect("tangent");
    let mut worst = 0.0f64;
    let mut checked = 0;
    for j in 0..n {
        let h = if j % 4 == 3 { 1e-3 } else { h_u };
        let (mut a, mut b) = (x.to_vec(), x.to_vec());
        a[j] += h;
        b[j] -= h;
        let fa = r.residual_for_test(dt, &a).expect("residual");
        let fb = r.residual_for_test(dt, &b).expect("residual");
        let col_max = (0..n).map(|i| jac[i * n + j].abs()).fold(0.0, f64::max);
        if col_max == 0.0 {
            continue;
        }
        for i in 0..n {
            let fd = (fa[i] - fb[i]) / (2.0 * h);
            worst = worst.max((fd - jac[i * n + j]).abs() / col_max);
        }
        checked += 1;
    }
    (worst, checked)
}

/// Increments that heat every node by `dth` from the current θ and stretch the bar by `e`
/// along x (Δu_x = e x) and shear it a little.
fn increments(r: &TmRun, e: f64, dth: f64) -> Vec<f64> {
    let nn = r.problem().cloud.n_nodes();
    let xs = &r.problem().cloud.node_position;
    let mut x = vec![0.0; 4 * nn];
    for i in 0..nn {
        let p = xs[i];
        x[4 * i] = e * p[0];
        x[4 * i + 1] = 0.3 * e * p[2];
        x[4 * i + 2] = -0.2 * e * p[1];
        x[4 * i + 3] = r.state.theta[i] + dth;
    }
    x
}

/// The global tangent against central differences of the residual: on the bar after 8
/// steps (every point plastic, C_p⁻¹ ≠ 1, α > 0) for further plastic loading, deep plastic
/// loading and elastic unloading; and on each side of a phase change with the phase frozen —
/// a solid history whose step ends mushy (T_liq − 20 K, Bingham) or liquid (T_liq + 20 K,
/// melting: fading memory), and a liquid history whose step ends mushy (re-solidification)
/// or liquid.
fn tangent(petsc: &Petsc) {
    let mut r = setup("jobs/scenes/bar-heat-cool-ci.toml", &[]);
    let virgin = setup("jobs/scenes/bar-heat-cool-ci.toml", &[]);
    let mut st = Stages::new();
    while r.state.step < 8 {
        r.step(petsc, &mut st).expect("step");
    }
    let alpha: f64 = r.mech.history.iter().map(|h| h.alpha).fold(f64::INFINITY, f64::min);
    println!("tangent: plastic state at step {}, min alpha {alpha:.3e}", r.state.step);
    assert!(alpha > 0.0, "every point plastic");
    let dt = 5e-6;
    let report = |label: &str, r: &TmRun, x: &[f64], bound: f64| {
        // Plastic residuals carry the local solves' round-off (about 1e-12 relative), so the
        // difference step is the largest that keeps the points on their branch (1e-9 m
        // already moves some across the yield surface in the first case: 7e-4).
        let (worst, checked) = fd_check(petsc, r, dt, x, 1e-10);
        println!(
            "tangent vs central differences, {label}: {checked} columns, worst relative error {worst:.3e}"
        );
        assert!(checked > x.len() / 2);
        assert!(worst <= bound, "{label}: tangent error {worst:e}");
    };
    report("plastic loading (e = -1e-4, +20 K)", &r, &increments(&r, -1e-4, 20.0), 2e-5);
    report("deep plastic loading (e = -3e-3, +40 K)", &r, &increments(&r, -3e-3, 40.0), 1e-6);
    report("elastic unloading (e = 2e-3, -30 K)", &r, &increments(&r, 2e-3, -30.0), 1e-8);
    let m = virgin.model().unwrap().clone();
    let mut liquid = setup("jobs/scenes/bar-heat-cool-ci.toml", &[]);
    for h in &mut liquid.mech.history {
        h.phase = meltpoint::physics::constitutive::Phase::Liquid;
    }
    for (label, run, to) in [
        ("solid history -> mushy (T_liq - 20 K)", &virgin, m.liquidus - 20.0),
        ("solid history -> liquid (T_liq + 20 K, melting)", &virgin, m.liquidus + 20.0),
        ("liquid history -> mushy (re-solidification)", &liquid, m.liquidus - 20.0),
        ("liquid history -> liquid", &liquid, m.liquidus + 20.0),
    ] {
        let mut x = increments(run, 1e-3, 0.0);
        for i in 0..x.len() / 4 {
            x[4 * i + 3] = to;
        }
        report(label, run, &x, 1e-6);
    }
}

/// The elastic-plastic fixed bar in small strain, uniaxial stress σ = E(θ) (−ε_θ(θ) − ε_p),
/// ε_θ = ln J_θ / 3 (4.2), J2 with the yield radius s(θ) (σ_Y0 + H α) of (4.25)–(4.27) (α = |ε_p|
/// accumulated): heated from θ0 to `theta_max`, cooled to `theta_end`. E(θ), s(θ) and ε_θ(θ)
/// are the model's own (8.3), (4.27), (8.5), so the reference is exact for the small-strain
/// bar. Returns (first-yield θ, σ at the peak, α at the peak, σ at the end, reverse-yield θ_max).
struct BarClosedForm {
    first_yield_k: f64,
    peak_stress: f64,
    peak_alpha: f64,
    residual: f64,
    reverse_threshold_k: f64,
}

fn bar_closed_form(m: &ConstitutiveModel, theta_max: f64, theta_end: f64) -> BarClosedForm {
    let e = |t: f64| m.young_modulus(t);
    let s = |t: f64| m.softening_factor(t);
    let eth = |t: f64| m.ln_thermal_jacobian(t) / 3.0;
    let (sy, hh) = (m.yield_stress, m.hardening);
    // The J2 range ends at 0.5 T_m (visco-plastic above); a root beyond it is "never" (+∞).
    let top = 0.5 * m.melting_temperature - 1.0;
    let bisect = |f: &dyn Fn(f64) -> f64, mut lo: f64, mut hi: f64| {
        assert!(f(lo) < 0.0, "bracket");
        if f(hi) <= 0.0 {
            return f64::INFINITY;
        }
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if f(mid) > 0.0 {
                hi = mid
            } else {
                lo = mid
            }
        }
        0.5 * (lo + hi)
    };
    // First yield: E(θ) ε_θ(θ) = s(θ) σ_Y0.
    let first = bisect(&|t| e(t) * eth(t) - s(t) * sy, 300.0, top);
    // Plastic heating: E (ε_θ − α) = s (σ_Y0 + H α), α increasing along the path.
    let alpha_heat = |t: f64| ((e(t) * eth(t) - s(t) * sy) / (e(t) + s(t) * hh)).max(0.0);
    let mut last = 0.0;
    for k in 0..=1000 * usize::from(first.is_finite()) {
        let t = first + (theta_max.max(first) - first) * k as f64 / 1000.0;
        let a = alpha_heat(t);
        assert!(a >= last - 1e-18, "alpha must grow along the heating path");
        last = a;
    }
    let a_max = if theta_max > first { alpha_heat(theta_max) } else { 0.0 };
    let peak = -e(theta_max) * (eth(theta_max) - a_max);
    // Cooling: elastic σ = E (α_max − ε_θ) until σ = s (σ_Y0 + H α_max); the excess is
    // decreasing in θ, so reverse yield is decided at the end temperature.
    let excess = |t: f64| e(t) * (a_max - eth(t)) - s(t) * (sy + hh * a_max);
    for k in 0..=1000 {
        let t = theta_end + (theta_max - theta_end) * k as f64 / 1000.0;
        let t2 = t + 1e-3 * (theta_max - theta_end);
        assert!(t2 > theta_max || excess(t2) <= excess(t), "the excess decreases with θ");
    }
    let residual = if excess(theta_end) <= 0.0 {
        e(theta_end) * (a_max - eth(theta_end))
    } else {
        // Reverse flow: σ = E (2α_max − α − ε_θ) = s (σ_Y0 + H α).
        let t = theta_end;
        let a = (e(t) * (2.0 * a_max - eth(t)) - s(t) * sy) / (e(t) + s(t) * hh);
        s(t) * (sy + hh * a)
    };
    // Reverse yield at θ0 after heating to θ: E(θ0) α_max(θ) = s(θ0) (σ_Y0 + H α_max(θ)).
    let rev = if first.is_finite() {
        bisect(
            &|t| {
                let a = alpha_heat(t);
                e(theta_end) * (a - eth(theta_end)) - s(theta_end) * (sy + hh * a)
            },
            first + 1e-9,
            top,
        )
    } else {
        f64::INFINITY
    };
    BarClosedForm {
        first_yield_k: first,
        peak_stress: peak,
        peak_alpha: a_max,
        residual,
        reverse_threshold_k: rev,
    }
}

/// Volume means over the points: θ_p, σ_xx, α; and max von Mises.
fn bar_means(r: &TmRun) -> (f64, f64, f64, f64) {
    let c = &r.problem().cloud;
    let th = r.point_temperatures();
    let vol: f64 = c.point_volume.iter().sum();
    let (mut t, mut sxx, mut a, mut vm) = (0.0, 0.0, 0.0, 0.0f64);
    for p in 0..c.n_points() {
        let v = c.point_volume[p];
        let sig = r.point_stress(p).expect("stress");
        t += th[p] * v;
        sxx += sig[(0, 0)] * v;
        a += r.mech.history[p].alpha * v;
        let (_, m) = meltpoint::physics::mechanics::pressure_and_von_mises(&sig);
        vm = vm.max(m);
    }
    (t / vol, sxx / vol, a / vol, vm)
}

/// `bar-heat-cool`: the fixed bar heated and cooled uniformly against [`bar_closed_form`] in
/// three regimes — below the first-yield ΔT (no residual stress), between it and the reverse
/// -yield ΔT (residual E α_max), beyond (residual on the reverse yield surface).
fn bar_heat_cool(petsc: &Petsc) {
    let (mut pairs, mut quadratic) = (0, 0);
    let mut iterations = Vec::new();
    // SS316L in all three regimes; Ti-6Al-4V (the second data file) heated by about 525 K:
    // its yield stress (880 MPa) against E α ≈ 1.1 MPa/K puts the first yield of the held bar
    // beyond 0.5 T_m, so it stays elastic and comes back stress-free.
    for (library, power, regime) in
        [("ss316l", 0.12, 0), ("ss316l", 0.27, 1), ("ss316l", 0.5, 2), ("ti6al4v", 0.9, 0)]
    {
        let d = meltpoint::material::MaterialData::library(library).unwrap();
        let m = ConstitutiveModel::from_data(&d).unwrap();
        let mut r = setup(
            "jobs/scenes/bar-heat-cool-ci.toml",
            &[
                &format!("heating.power_W={power}"),
                &format!("heating.cooling_W={power}"),
                &format!("material.library={library}"),
            ],
        );
        let mut st = Stages::new();
        let half = r.total_steps() / 2;
        let mut peak = None;
        while r.state.step < r.total_steps() {
            r.step(petsc, &mut st).expect("step");
            iterations.extend(r.last.newton.iter().copied());
            let h = &r.last.history;
            for w in h.windows(2) {
                // Well above the local solves' round-off (about 1e-11 of the scaled residual).
                let (a, b) = (w[0] / h[0], w[1] / h[0]);
                if a < 1e-2 && b > 1e-7 {
                    assert!(b <= 10.0 * a.powf(1.5), "slower than order 1.5: {h:?}");
                    pairs += 1;
                    if b <= 10.0 * a * a {
                        quadratic += 1;
                    }
                }
            }
            if r.state.step == half {
                peak = Some(bar_means(&r));
            }
        }
        let (t_peak, s_peak, a_peak, vm_peak) = peak.unwrap();
        println!("peak von Mises max {vm_peak:.4e} Pa");
        let (t_end, s_end, a_end, vm_end) = bar_means(&r);
        let cf = bar_closed_form(&m, t_peak, t_end);
        let sy = m.yield_stress;
        let q = r.qoi();
        println!(
            "bar-heat-cool {library} P = {power} W: θ {t_peak:.2} K -> {t_end:.4} K (θ spread {:.2e} K); first yield at {:.2} K \
             (ΔT {:.2} K), reverse yield beyond {:.2} K; peak σ_xx {s_peak:.5e} Pa vs {:.5e} Pa ({:.2e} of σ_Y0), \
             α {a_peak:.4e} vs {:.4e}; residual σ_xx {s_end:.5e} Pa vs {:.5e} Pa ({:.2e} of σ_Y0), von Mises max {vm_end:.3e} Pa, \
             mean α {a_end:.4e}",
            q.theta_max_K - q.theta_min_K,
            cf.first_yield_k,
            cf.first_yield_k - 300.0,
            cf.reverse_threshold_k,
            cf.peak_stress,
            (s_peak - cf.peak_stress).abs() / sy,
            cf.peak_alpha,
            cf.residual,
            (s_end - cf.residual).abs() / sy,
        );
        // The intended regime, from the closed form.
        match regime {
            0 => assert!(t_peak < cf.first_yield_k),
            1 => assert!(t_peak > cf.first_yield_k && t_peak < cf.reverse_threshold_k),
            _ => assert!(t_peak > cf.reverse_threshold_k),
        }
        assert!((t_end - 300.0).abs() < 0.05, "cooled back to θ0: {t_end}");
        // The run is finite-strain (log strains, Neo-Hooke, J_θ), the reference small-strain:
        // they differ at the order of the strain (1e-3 here), more so the hotter the peak.
        assert!((s_peak - cf.peak_stress).abs() <= 1e-2 * sy, "peak stress");
        assert!((s_end - cf.residual).abs() <= 2e-3 * sy, "residual stress");
        if regime == 0 {
            assert_eq!(a_end, 0.0, "no plastic strain below the first-yield ΔT");
            assert!(vm_end <= 1e-6 * sy, "no residual stress below the first-yield ΔT: {vm_end:e} Pa");
        } else {
            assert!((a_peak / cf.peak_alpha - 1.0).abs() <= 2e-3, "α at the peak");
            assert!(vm_end >= 0.5 * sy, "a residual stress of the order of the yield stress");
        }
    }
    iterations.sort_unstable();
    println!(
        "bar-heat-cool Newton iterations per (sub)step: median {}, max {} over {} solves",
        iterations[iterations.len() / 2],
        iterations.last().unwrap(),
        iterations.len()
    );
    println!(
        "bar-heat-cool Newton contraction: {pairs} pairs of order >= 1.5, {quadratic} of them quadratic \
         (r_k+1 <= 10 r_k^2, relative to the first residual)"
    );
    assert!(iterations[iterations.len() / 2] <= 5);
    assert!(pairs >= 20 && quadratic >= 10);
}

#[test]
fn full_mechanics_checks() {
    std::env::set_current_dir(env!("CARGO_MANIFEST_DIR")).unwrap();
    meltpoint_io::select_mpi_io_component();
    let universe = mpi::initialize().expect("MPI");
    let world = universe.world();
    let petsc =
        Petsc::init(&world, &["-tm_ksp_type".into(), "preonly".into(), "-tm_pc_type".into(), "lu".into()])
            .expect("PETSc");
    tangent(&petsc);
    bar_heat_cool(&petsc);
}

/// A uniaxial state has two equal principal stretches; the return mapping's result there must
/// still be smooth in ΔF (it was not when b_e came from eigenvectors alone): the point tangent
/// against central differences of the point update, for the exactly coaxial state and a
/// slightly sheared one, on a plastic history.
#[test]
fn return_mapping_is_smooth_at_repeated_eigenvalues() {
    use meltpoint::physics::constitutive::{point_tangent, point_update, PointHistory};
    use nalgebra::Matrix3;
    let d = meltpoint::material::MaterialData::library("ss316l").unwrap();
    let m = ConstitutiveModel::from_data(&d).unwrap();
    let h0 = PointHistory::virgin(&m, 300.0);
    for shear in [0.0, 3e-5] {
        let mut df1 = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.005, 0.0, 0.0, 0.0, 1.005);
        df1[(1, 2)] = shear;
        df1[(0, 1)] = -0.7 * shear;
        let u1 = point_update(&m, &h0, &Matrix3::identity(), &df1, 450.0, 5e-6).unwrap();
        assert!(u1.delta_gamma > 0.0);
        let mut df = Matrix3::identity();
        df[(1, 1)] += 3e-4;
        df[(2, 2)] += 3e-4;
        let t = point_tangent(&m, &u1.history, &df1, &df, 470.0, 5e-6).unwrap();
        assert!(t.update.delta_gamma > 0.0, "plastic");
        let eps = 1e-8;
        let mut worst = 0.0f64;
        for k in 0..9 {
            let (a, b) = (k / 3, k % 3);
            let (mut dp, mut dm) = (df, df);
            dp[(a, b)] += eps;
            dm[(a, b)] -= eps;
            let up = point_update(&m, &u1.history, &df1, &dp, 470.0, 5e-6).unwrap();
            let um = point_update(&m, &u1.history, &df1, &dm, 470.0, 5e-6).unwrap();
            let fd = (up.tau - um.tau) / (2.0 * eps);
            let col = t.dtau.column(k);
            for r in 0..9 {
                worst = worst.max((fd[(r / 3, r % 3)] - col[r]).abs() / col.amax());
            }
        }
        println!("coaxial return (shear {shear:e}): point tangent vs central differences {worst:.3e}");
        assert!(worst <= 1e-6, "{worst:e}");
    }
}
