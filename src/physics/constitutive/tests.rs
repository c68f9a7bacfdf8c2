use super::*;
use crate::material::Phase as ThermalPhase;
use crate::physics::mechanics::{kirchhoff_stress, ElasticSolid};

fn ss316l() -> ConstitutiveModel {
    ConstitutiveModel::from_data(&MaterialData::library("ss316l").unwrap()).unwrap()
}

fn ss316l_text() -> &'static str {
    crate::material::LIBRARY.iter().find(|(n, _)| *n == "ss316l").unwrap().1
}

fn von_mises(tau: &Matrix3<f64>) -> f64 {
    (1.5 * dev(tau).norm_squared()).sqrt()
}

fn rotation(axis: Vector3<f64>, angle: f64) -> Matrix3<f64> {
    nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle).into_inner()
}

/// A plastic state at θ: a virgin point sheared by 1.5 % and stretched, returned with its F.
fn plastic_state(m: &ConstitutiveModel, theta: f64) -> (PointHistory, Matrix3<f64>) {
    let h0 = PointHistory::virgin(m, theta);
    let f = Matrix3::new(1.004, 0.015, 0.002, 0.001, 0.998, -0.004, 0.0, 0.003, 1.001);
    let u = point_update(m, &h0, &Matrix3::identity(), &f, theta, 1e-6).unwrap();
    assert!(u.delta_gamma > 0.0, "the preparation step must yield");
    (u.history, f)
}

/// Max over rows of |FD − tangent| / max |tangent row|, central differences of
/// [`point_update`] (h = 1e-6 on ΔF, 1e-3 K on θ), for τ and P̃.
fn tangent_error(
    m: &ConstitutiveModel,
    h: &PointHistory,
    f_n: &Matrix3<f64>,
    df: &Matrix3<f64>,
    theta: f64,
    dt: f64,
) -> f64 {
    let t = point_tangent(m, h, f_n, df, theta, dt).unwrap();
    let u = point_update(m, h, f_n, df, theta, dt).unwrap();
    assert_eq!(t.update.history, u.history);
    assert!((t.update.tau - u.tau).amax() <= 1e-12 * u.tau.amax().max(1.0), "{} vs {}", t.update.tau, u.tau);
    let jn = f_n.determinant();
    let eval = |x: &SVector<f64, N_IN>| -> SVector<f64, 18> {
        let d = Matrix3::from_fn(|i, j| x[3 * i + j]);
        let tau = point_update(m, h, f_n, &d, x[9], dt).unwrap().tau;
        let p = tau * d.try_inverse().unwrap().transpose() / jn;
        SVector::from_fn(|k, _| if k < 9 { tau[(k / 3, k % 3)] } else { p[((k - 9) / 3, (k - 9) % 3)] })
    };
    let mut x = SVector::<f64, N_IN>::zeros();
    for k in 0..9 {
        x[k] = df[(k / 3, k % 3)];
    }
    x[9] = theta;
    let mut jac = SMatrix::<f64, 18, N_IN>::zeros();
    jac.fixed_rows_mut::<9>(0).copy_from(&t.dtau);
    jac.fixed_rows_mut::<9>(9).copy_from(&t.dp_tilde);
    let mut worst: f64 = 0.0;
    for col in 0..N_IN {
        let step = if col < 9 { 1e-6 } else { 1e-3 };
        let (mut a, mut b) = (x, x);
        a[col] += step;
        b[col] -= step;
        let fd = (eval(&a) - eval(&b)) / (2.0 * step);
        for row in 0..18 {
            let scale = jac.row(row).amax().max(1e-30);
            let err = (fd[row] - jac[(row, col)]).abs() / scale;
            worst = worst.max(err);
        }
    }
    worst
}

// ---------------------------------------------------------------------------------------------
// Data and the choices on the seed's inconsistent data.

#[test]
fn yield_limit_softens_from_273_k_to_zero_at_melting_and_stays_zero_in_the_mushy_zone() {
    let m = ss316l();
    // Table 8.1: σ_Y0(273 K) = 206.85 MPa, H_θ = 1/1427 1/K = 1/(T_m − 273 K).
    assert_eq!(m.yield_radius(273.0f64, 0.0), 206.85e6);
    assert!((m.thermal_softening() * 1427.0 - 1.0).abs() < 1e-15);
    // 300 K (the θ0 of (8.5)): σ_Y0 (1 − 27/1427).
    let y300 = m.yield_radius(300.0f64, 0.0);
    assert!((y300 - 206.85e6 * (1.0 - 27.0 / 1427.0)).abs() < 1e-6, "{y300}");
    assert!(m.yield_radius(1700.0f64, 0.0).abs() < 1e-6);
    // Clamped: (4.27) would give −7.2 MPa at 1750 K; the choice is 0 (also for hardening).
    assert_eq!(m.yield_radius(1750.0f64, 0.3), 0.0);
    assert!(m.yield_radius(1650.0f64, 0.0) > 7.0e6);
    // Hardening with plastic strain (the sign of (4.26)).
    assert!((m.yield_radius(273.0f64, 0.01) - (206.85e6 + 413.7e6 * 0.01)).abs() < 1e-6);
}

#[test]
fn thermal_jacobian_is_continuous_with_the_slopes_of_8_5() {
    let m = ss316l();
    assert_eq!(m.ln_thermal_jacobian(300.0f64), 0.0);
    // The value the literal reading would reset to 0 at T_m.
    let at_tm = 3.0 * 1.4604e-5 * 1400.0;
    for (t, jump_expected_literal) in [(1700.0f64, at_tm), (2000.0, 3.0 * 4.4235e-5 * 300.0)] {
        let below = m.ln_thermal_jacobian(t - 1e-9);
        let above = m.ln_thermal_jacobian(t);
        assert!((above - below).abs() < 1e-12, "jump at {t} K: {}", above - below);
        assert!(jump_expected_literal > 0.039);
    }
    assert!((m.ln_thermal_jacobian(1700.0f64) - at_tm).abs() < 1e-15);
    for (t, alpha) in [(1000.0f64, 1.4604e-5), (1850.0, 4.4235e-5), (2500.0, 1.9218e-5)] {
        let slope = (m.ln_thermal_jacobian(t + 1.0) - m.ln_thermal_jacobian(t - 1.0)) / 2.0;
        assert!((slope - 3.0 * alpha).abs() < 1e-15, "{t}: {slope}");
    }
    // A later piece whose θ0 is not its lower end is refused, naming the rule.
    let bad = ss316l_text()
        .replace("alpha_1_K = 4.4235e-5\ntheta0_K = 1700.0", "alpha_1_K = 4.4235e-5\ntheta0_K = 1650.0");
    let e = ConstitutiveModel::from_data(&MaterialData::parse("x", &bad).unwrap()).unwrap_err();
    assert!(e.to_string().contains("thermal_expansion") && e.to_string().contains("continuous"), "{e}");
}

#[test]
fn moduli_follow_8_3_and_8_4_continuously() {
    let m = ss316l();
    for t in [1600.0f64, 1800.0] {
        let (a, b) = (m.young_modulus(t - 1e-9), m.young_modulus(t));
        assert!((a - b).abs() < 1e-6 * b, "E jumps at {t} K: {a} vs {b}");
    }
    assert!((m.young_modulus(300.0f64) - 198.316e9).abs() < 1.0);
    // Liquid: E = 0.195 GPa, ν = 0.25 → K = 130 MPa (the seed's weak incompressibility).
    assert!((m.bulk_modulus(2000.0f64) - 130e6).abs() < 1e-3);
    assert!((m.shear_modulus(300.0f64) - 198.316e9 / 2.5).abs() < 1.0);
}

#[test]
fn phases_follow_fig_4_4_on_the_thermal_cores_intervals() {
    let m = ss316l();
    assert_eq!((m.solidus, m.liquidus, m.bubble), (1600.0, 1800.0, Some(3030.0)));
    assert_eq!(m.phase(849.999), Phase::Solid);
    assert_eq!(m.phase(850.0), Phase::ViscoPlastic);
    assert_eq!(m.phase(1600.0), Phase::Mushy);
    assert_eq!(m.phase(1799.999), Phase::Mushy);
    assert_eq!(m.phase(1800.0), Phase::Liquid);
    assert_eq!(m.phase(3030.0), Phase::Vapor);
    let th = Thermal::from_data(&MaterialData::library("ss316l").unwrap()).unwrap();
    let mut n = 0;
    for i in 0..=6600 {
        let t = 200.0 + 0.5 * i as f64;
        let expected = match th.phase(t) {
            ThermalPhase::Solid => [Phase::Solid, Phase::ViscoPlastic].contains(&m.phase(t)),
            ThermalPhase::Mushy => m.phase(t) == Phase::Mushy,
            ThermalPhase::Liquid => m.phase(t) == Phase::Liquid,
            ThermalPhase::Vapor => m.phase(t) == Phase::Vapor,
        };
        assert!(expected, "{t} K: {:?} vs {:?}", th.phase(t), m.phase(t));
        n += 1;
    }
    assert_eq!(n, 6601);
}

#[test]
fn missing_constitutive_keys_are_named() {
    let text = ss316l_text().replace("yield_reference_temperature_K = 273.0\n", "");
    let e = ConstitutiveModel::from_data(&MaterialData::parse("x", &text).unwrap()).unwrap_err();
    assert_eq!(
        e.to_string(),
        "material data ss316l: yield_reference_temperature_K: missing (needed by the constitutive model)"
    );
    let text = ss316l_text().replace("hardening_modulus_Pa = 413.7e6", "hardening_modulus_Pa = -1.0");
    let e = ConstitutiveModel::from_data(&MaterialData::parse("x", &text).unwrap()).unwrap_err();
    assert!(e.to_string().contains("hardening_modulus_Pa: must be >= 0"), "{e}");
}

// ---------------------------------------------------------------------------------------------
// Elastic and plastic response.

#[test]
fn elastic_points_equal_the_thermo_elastic_kernel() {
    // C_p⁻¹ = 1, no yield: τ is mechanics::kirchhoff_stress with K(θ), μ(θ), α of (8.5)'s first
    // piece and θ0 = 300 K.
    let m = ss316l();
    let f_n = Matrix3::new(1.0002, 0.0001, 0.0, 0.0, 0.9999, 0.0002, 0.0001, 0.0, 1.0);
    let df = Matrix3::new(1.0001, -0.0002, 0.0001, 0.0, 1.0003, 0.0, 0.0002, 0.0, 0.9998);
    for theta in [300.0, 600.0, 1200.0] {
        let s = ElasticSolid {
            bulk: m.bulk_modulus(theta),
            shear: m.shear_modulus(theta),
            expansion: 1.4604e-5,
            reference_temperature: 300.0,
        };
        let u = point_update(&m, &PointHistory::virgin(&m, theta), &f_n, &df, theta, 1e-6).unwrap();
        assert_eq!(u.delta_gamma, 0.0);
        let tau = kirchhoff_stress(&s, &(df * f_n), theta).unwrap();
        let err = (u.tau - tau).amax() / tau.amax();
        assert!(err < 1e-12, "{theta} K: {err:e}");
    }
}

/// Uniaxial stress: F = diag(λ, λ_t, λ_t) with λ_t solved by Newton so that τ_22 = 0, driven in
/// updated-Lagrangian steps (F_n the previous F). Returns (λ, λ_t, τ_11, J, α) per step.
fn uniaxial_path(m: &ConstitutiveModel, theta: f64, stretches: &[f64]) -> Vec<(f64, f64, f64, f64, f64)> {
    let mut h = PointHistory::virgin(m, theta);
    let (mut lam_n, mut lt_n) = (1.0, (m.ln_thermal_jacobian(theta) / 3.0).exp());
    // Start from the free thermal state at θ.
    lam_n *= lt_n;
    let mut out = Vec::new();
    for &lam in stretches {
        let f_n = Matrix3::from_diagonal(&Vector3::new(lam_n, lt_n, lt_n));
        let mut lt = lt_n * (lam / lam_n).powf(-0.5);
        let mut converged = false;
        for _ in 0..30 {
            let df = Matrix3::from_diagonal(&Vector3::new(lam / lam_n, lt / lt_n, lt / lt_n));
            let t = point_tangent(m, &h, &f_n, &df, theta, 1e-3).unwrap();
            let r = t.update.tau[(1, 1)];
            let slope = (t.dtau[(4, 4)] + t.dtau[(4, 8)]) / lt_n;
            let step = r / slope;
            lt -= step;
            // Converged when the correction is below a few ulps of λ_t (the stress resolution).
            if step.abs() <= 4.0 * f64::EPSILON * lt {
                converged = true;
                break;
            }
        }
        assert!(converged, "lateral Newton at λ = {lam}");
        let df = Matrix3::from_diagonal(&Vector3::new(lam / lam_n, lt / lt_n, lt / lt_n));
        let u = point_update(m, &h, &f_n, &df, theta, 1e-3).unwrap();
        let lateral = u.tau[(1, 1)].abs().max(u.tau[(2, 2)].abs());
        assert!(lateral <= 1e-11 * u.tau[(0, 0)].abs(), "{}", u.tau);
        h = u.history;
        out.push((lam, lt, u.tau[(0, 0)], lam * lt * lt, h.alpha));
        lam_n = lam;
        lt_n = lt;
    }
    out
}

/// Small strain, 300 K: σ = E ε up to σ_Y, then σ = σ_Y + E_t (ε − ε_Y), E_t = E H / (E + H)
/// (with ε_p = α for a uniaxial state: n_11 = 1 in (4.30)), E, σ_Y, H at 300 K.
#[test]
fn uniaxial_bar_at_small_strain_has_slope_e_yield_and_hardening_slope() {
    let m = ss316l();
    let theta = 300.0;
    let e = m.young_modulus(theta);
    let sy = m.yield_radius(theta, 0.0);
    let hh = m.softening_factor(theta) * m.hardening;
    let et = e * hh / (e + hh);
    let eps_y = sy / e;
    let strains: Vec<f64> = (1..=40).map(|k| 1e-4 * k as f64).collect();
    let path = uniaxial_path(&m, theta, &strains.iter().map(|e| 1.0 + e).collect::<Vec<_>>());
    let mut worst: f64 = 0.0;
    for (k, &(lam, _, tau, j, alpha)) in path.iter().enumerate() {
        let eps = lam.ln();
        let sigma = tau / j;
        let exact = if eps <= eps_y { e * eps } else { sy + et * (eps - eps_y) };
        worst = worst.max((sigma - exact).abs() / exact);
        // Plastic strain starts where the closed form yields (within one step).
        if strains[k] < eps_y - 1e-4 {
            assert_eq!(alpha, 0.0, "ε = {eps}");
        }
        if strains[k] > eps_y + 1e-4 {
            assert!(alpha > 0.0);
        }
    }
    // Finite-strain terms are O(ε) (ε ≤ 4e-3); measured 5.1e-4.
    assert!(worst < 1.5e-3, "small-strain closed form: worst relative error {worst:e}");
    // Slopes: elastic between 1e-4 and 5e-4, hardening between 3e-3 and 4e-3.
    let slope = |a: usize, b: usize| {
        (path[b].2 / path[b].3 - path[a].2 / path[a].3) / (path[b].0.ln() - path[a].0.ln())
    };
    let (se, sh) = (slope(0, 4), slope(29, 39));
    println!(
        "uniaxial small strain: worst {worst:e}, E slope {:.3e} rel, hardening slope {:.3e} rel",
        (se - e).abs() / e,
        (sh - et).abs() / et
    );
    assert!((se - e).abs() < 5e-4 * e, "{se} vs E {e}");
    assert!((sh - et).abs() < 3e-3 * et, "{sh} vs E_t {et}");
}

/// Finite strain, uniaxial stress, closed form of the exponential-map return (derivation):
/// F = diag(λ, λ_t, λ_t), C_p = diag(e^{2ε_p}, e^{−ε_p}, e^{−ε_p}). The elastic deviatoric log
/// strain is ē_1 = (2/3)(ln λ − ln λ_t) − ε_p, ē_2 = ē_3 = −ē_1/2, so Neo-Hooke (4.23) gives
/// s_1 = (2/3) μ (e^{2ē_1} − e^{−ē_1}), s_2 = s_3 = −s_1/2 and √(3/2)|s| = (3/2) s_1 =: q.
/// τ_22 = K ln J_e + s_2 = 0 gives ln J_e = q/(3K) and τ_11 = (3/2) s_1 = q. n_11 = 1, so the
/// exponential map (6.31) is exact for this proportional path and ε_p = α. On the yield surface
/// q = R(α) = s(θ)(σ_Y0 + H α). Given ē_1: q = μ(e^{2ē_1} − e^{−ē_1}), α = (q/s(θ) − σ_Y0)/H,
/// ln J = ln J_θ + q/(3K), ln λ = ln J/3 + ē_1 + α, ln λ_t = ln J/3 − (ē_1 + α)/2. The test
/// inverts ln λ ↦ ē_1 by scalar Newton and compares τ_11, α and λ_t.
fn uniaxial_finite_strain_error(m: &ConstitutiveModel, theta: f64, max_stretch: f64, steps: usize) -> f64 {
    let mu = m.shear_modulus(theta);
    let k = m.bulk_modulus(theta);
    let sf = m.softening_factor(theta);
    let (sy0, hh) = (m.yield_stress, m.hardening);
    let ln_jt = m.ln_thermal_jacobian(theta);
    let q_of = |e: f64| mu * ((2.0 * e).exp() - (-e).exp());
    let dq_of = |e: f64| mu * (2.0 * (2.0 * e).exp() + (-e).exp());
    let stretches: Vec<f64> = (1..=steps)
        .map(|i| (ln_jt / 3.0).exp() * (1.0 + (max_stretch - 1.0) * i as f64 / steps as f64))
        .collect();
    let path = uniaxial_path(m, theta, &stretches);
    let mut worst: f64 = 0.0;
    let mut plastic = 0;
    for &(lam, lt, tau, _, alpha) in &path {
        if alpha == 0.0 {
            continue;
        }
        plastic += 1;
        let a = lam.ln();
        // a(ē) = ln J_θ/3 + q/(9K) + ē + (q/s − σ_Y0)/H, increasing in ē.
        let mut e = q_of(0.0).max(sy0 * sf / (3.0 * mu));
        for _ in 0..60 {
            let q = q_of(e);
            let r = ln_jt / 3.0 + q / (9.0 * k) + e + (q / sf - sy0) / hh - a;
            let dr = dq_of(e) / (9.0 * k) + 1.0 + dq_of(e) / (sf * hh);
            e -= r / dr;
        }
        let q = q_of(e);
        let alpha_exact = (q / sf - sy0) / hh;
        let ln_j = ln_jt + q / (3.0 * k);
        let lt_exact = (ln_j / 3.0 - 0.5 * (e + alpha_exact)).exp();
        worst = worst
            .max((tau - q).abs() / q)
            .max((alpha - alpha_exact).abs() / alpha_exact)
            .max((lt - lt_exact).abs() / lt_exact);
    }
    assert!(plastic >= steps / 2, "only {plastic} plastic steps");
    worst
}

#[test]
fn uniaxial_bar_at_finite_strain_matches_the_exponential_map_closed_form() {
    // SS316L at 300 K to 30 % stretch: small elastic, large plastic strain.
    let m = ss316l();
    let e1 = uniaxial_finite_strain_error(&m, 300.0, 1.3, 30);
    // A soft solid (E = 1 GPa constant, σ_Y0 = 60 MPa) so that the elastic log strain is ~0.1
    // and Neo-Hooke's nonlinearity enters the return, at 600 K (thermal strain and softening).
    let mut soft = ss316l();
    soft.young = Piecewise::constant(1e9);
    soft.yield_stress = 60e6;
    soft.hardening = 50e6;
    let e2 = uniaxial_finite_strain_error(&soft, 600.0, 1.6, 25);
    println!("uniaxial finite strain: ss316l {e1:e}, soft {e2:e}");
    assert!(e1 < 1e-10 && e2 < 1e-10, "{e1:e} {e2:e}");
}

#[test]
fn plastic_flow_is_isochoric_over_a_non_proportional_path() {
    let m = ss316l();
    let mut h = PointHistory::virgin(&m, 500.0);
    let mut f = Matrix3::identity();
    let mut worst: f64 = 0.0;
    let mut plastic_steps = 0;
    for k in 0..40 {
        let s = k as f64;
        // Shear in a rotating plane, tension, compression: the flow direction keeps turning.
        let df = Matrix3::new(
            1.0 + 0.004 * (0.3 * s).cos(),
            0.006 * (0.2 * s).sin(),
            0.002,
            -0.001,
            1.0 - 0.003 * (0.5 * s).sin(),
            0.005 * (0.1 * s).cos(),
            0.003 * (0.7 * s).sin(),
            0.0,
            1.0 + 0.001,
        );
        let u = point_update(&m, &h, &f, &df, 500.0, 1e-6).unwrap();
        if u.delta_gamma > 0.0 {
            plastic_steps += 1;
        }
        worst = worst.max((u.history.c_p_inv.determinant() - 1.0).abs());
        h = u.history;
        f = df * f;
    }
    println!("plastic incompressibility: max |det C_p^-1 - 1| = {worst:e} over {plastic_steps} plastic steps, alpha = {}", h.alpha);
    assert!(plastic_steps > 20 && h.alpha > 0.05, "{plastic_steps} {}", h.alpha);
    assert!(worst < 1e-13, "{worst:e}");
}

#[test]
fn superposed_rotations_rotate_tau_and_leave_the_history_alone() {
    let m = ss316l();
    let q1 = rotation(Vector3::new(0.3, -1.0, 0.5), 0.9);
    let q0 = rotation(Vector3::new(1.0, 0.2, 0.1), -0.4);
    let mut worst_tau: f64 = 0.0;
    let mut worst_h: f64 = 0.0;
    // Rate-independent plastic, visco-plastic, liquid.
    for theta in [400.0, 1300.0, 2100.0] {
        let (h, f_n) = plastic_state(&m, 400.0);
        let h = PointHistory { phase: m.phase(theta), ..h };
        let df = Matrix3::new(1.006, 0.008, 0.0, -0.002, 0.997, 0.003, 0.001, 0.0, 1.002);
        let u = point_update(&m, &h, &f_n, &df, theta, 1e-4).unwrap();
        // Current configuration rotated (ΔF → Q1 ΔF), and both (F_n → Q0 F_n, ΔF → Q1 ΔF Q0ᵀ).
        for (fn_r, df_r) in [(f_n, q1 * df), (q0 * f_n, q1 * df * q0.transpose())] {
            let v = point_update(&m, &h, &fn_r, &df_r, theta, 1e-4).unwrap();
            worst_tau = worst_tau.max((v.tau - q1 * u.tau * q1.transpose()).amax() / u.tau.amax());
            worst_h = worst_h
                .max((v.history.c_p_inv - u.history.c_p_inv).amax())
                .max((v.history.alpha - u.history.alpha).abs());
            assert_eq!(v.history.phase, u.history.phase);
        }
        if theta < 1800.0 {
            assert!(u.delta_gamma > 0.0, "{theta} K: the objectivity check should be plastic");
        }
    }
    println!("objectivity: tau {worst_tau:e}, history {worst_h:e}");
    assert!(worst_tau < 1e-12 && worst_h < 1e-13, "{worst_tau:e} {worst_h:e}");
}

#[test]
fn a_point_that_melts_and_resolidifies_has_no_deviatoric_stress_and_no_plastic_strain() {
    let m = ss316l();
    let (h, mut f) = plastic_state(&m, 400.0);
    assert!(h.alpha > 1e-3 && h.phase == Phase::Solid);
    let before = point_update(&m, &h, &f, &Matrix3::identity(), 400.0, 1e-6).unwrap();
    assert!(von_mises(&before.tau) > 1e8);
    // Melt while deforming: liquid steps at 1900 K.
    let mut h = h;
    let df = Matrix3::new(1.01, 0.02, 0.0, 0.0, 0.995, 0.01, 0.0, -0.01, 1.0);
    for theta in [1900.0, 2100.0, 1950.0] {
        let u = point_update(&m, &h, &f, &df, theta, 1e-6).unwrap();
        h = u.history;
        f = df * f;
        assert_eq!(h.phase, Phase::Liquid);
        assert_eq!(h.alpha, 0.0);
    }
    assert_eq!(h.melt_count, 1);
    assert!(!h.resolidified);
    // Solidify (no further deformation) at 1500 K, then cool to 300 K.
    let mut worst: f64 = 0.0;
    for theta in [1500.0, 900.0, 300.0] {
        let u = point_update(&m, &h, &f, &Matrix3::identity(), theta, 1e-6).unwrap();
        h = u.history;
        assert!(h.phase.is_solid() && h.resolidified && h.alpha == 0.0 && u.delta_gamma == 0.0);
        let p = u.tau.trace() / 3.0;
        let p_exact = m.bulk_modulus(theta) * (f.determinant().ln() - m.ln_thermal_jacobian(theta));
        assert!((p - p_exact).abs() < 1e-12 * p_exact.abs(), "{theta} K: pressure {p} vs K ln J_e {p_exact}");
        worst = worst.max(von_mises(&u.tau) / p.abs());
    }
    println!("fading memory: von Mises / |tau_vol| after re-solidification = {worst:e}");
    assert!(worst < 1e-12, "{worst:e}");
    // Deformation after solidification builds stress again from the fresh state.
    let u =
        point_update(&m, &h, &f, &Matrix3::new(1.0, 1e-4, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), 300.0, 1e-6)
            .unwrap();
    let shear = u.tau[(0, 1)] / f.determinant();
    assert!((shear / (m.shear_modulus(300.0f64) * 1e-4) - 1.0).abs() < 0.05, "{shear}");
}

#[test]
fn points_at_the_phase_boundaries_have_finite_stress_and_tangent() {
    let m = ss316l();
    let (h, f_n) = plastic_state(&m, 400.0);
    let df = Matrix3::new(1.003, 0.004, 0.0, 0.0, 0.999, 0.001, 0.0, 0.0, 1.0);
    for theta in [850.0, 1600.0, 1700.0, 1800.0, 3030.0] {
        for hp in [h, PointHistory { phase: m.phase(theta), ..h }] {
            let t = point_tangent(&m, &hp, &f_n, &df, theta, 1e-6).unwrap();
            assert!(t.update.tau.iter().all(|v| v.is_finite()), "{theta} K: {}", t.update.tau);
            assert!(t.dtau.iter().chain(t.dp_tilde.iter()).all(|v| v.is_finite()), "{theta} K");
            assert!(t.update.tau.amax() < 1e10);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Tangents against central differences.

#[test]
fn tangent_of_an_elastic_point_matches_central_differences() {
    let m = ss316l();
    let f_n = Matrix3::new(1.0001, 0.00004, 0.0, -0.00002, 0.99994, 0.00006, 0.00004, 0.0, 1.00002);
    let df = Matrix3::new(1.00004, 0.00006, -0.00002, 0.00002, 0.99996, 0.00004, -0.00004, 0.00002, 1.00006);
    let h = PointHistory::virgin(&m, 500.0);
    assert_eq!(point_update(&m, &h, &f_n, &df, 500.0, 1e-6).unwrap().delta_gamma, 0.0);
    let err = tangent_error(&m, &h, &f_n, &df, 500.0, 1e-6);
    println!("tangent FD, elastic: {err:e}");
    assert!(err <= 1e-6, "{err:e}");
}

#[test]
fn tangent_of_a_plastically_loading_point_matches_central_differences() {
    let m = ss316l();
    let (h, f_n) = plastic_state(&m, 400.0);
    let df = Matrix3::new(1.002, 0.004, 0.0005, 0.001, 0.999, -0.001, 0.0, 0.0005, 1.0);
    let u = point_update(&m, &h, &f_n, &df, 450.0, 1e-6).unwrap();
    assert!(u.delta_gamma > 0.0 && u.local_iterations > 0);
    // On the yield surface after the return.
    let f = von_mises(&u.tau) - m.yield_radius(450.0f64, u.history.alpha);
    assert!(f.abs() < 1e-6 * m.yield_radius(450.0f64, u.history.alpha), "{f}");
    let err = tangent_error(&m, &h, &f_n, &df, 450.0, 1e-6);
    println!("tangent FD, plastic loading: {err:e} ({} local iterations)", u.local_iterations);
    assert!(err <= 1e-6, "{err:e}");
}

#[test]
fn tangent_of_a_plastic_point_at_finite_strain_matches_central_differences() {
    // 25 % shear in one step from a virgin point, then a further 5 % shear with stretch from
    // there: large Δγ (scaling and squaring in the exponential), large elastic rotation.
    let m = ss316l();
    let h0 = PointHistory::virgin(&m, 600.0);
    let f1 = Matrix3::new(1.05, 0.25, 0.0, 0.0, 0.97, 0.02, 0.01, 0.0, 1.0);
    let u1 = point_update(&m, &h0, &Matrix3::identity(), &f1, 600.0, 1e-6).unwrap();
    assert!(u1.history.alpha > 0.1, "{}", u1.history.alpha);
    let df = Matrix3::new(1.02, 0.05, 0.01, -0.01, 0.99, 0.03, 0.0, 0.02, 1.01);
    let u = point_update(&m, &u1.history, &f1, &df, 620.0, 1e-6).unwrap();
    assert!(u.delta_gamma > 0.02);
    let err = tangent_error(&m, &u1.history, &f1, &df, 620.0, 1e-6);
    println!(
        "tangent FD, plastic at finite strain: {err:e} (Δγ = {:.3}, {} + {} local iterations)",
        u.delta_gamma, u1.local_iterations, u.local_iterations
    );
    assert!(err <= 1e-6, "{err:e}");
}

#[test]
fn tangent_of_an_elastically_unloading_point_matches_central_differences() {
    let m = ss316l();
    let (h, f_n) = plastic_state(&m, 400.0);
    // Reverse the shear that made it yield: elastic unloading from the plastic state.
    let df = Matrix3::new(0.9998, -0.002, 0.0, 0.0, 1.0001, 0.0005, 0.0, 0.0, 1.0);
    let u = point_update(&m, &h, &f_n, &df, 400.0, 1e-6).unwrap();
    assert!(h.alpha > 0.0 && u.delta_gamma == 0.0);
    assert!(von_mises(&u.tau) < 0.9 * m.yield_radius(400.0f64, h.alpha));
    let err = tangent_error(&m, &h, &f_n, &df, 400.0, 1e-6);
    println!("tangent FD, elastic unloading: {err:e}");
    assert!(err <= 1e-6, "{err:e}");
}

#[test]
fn tangent_of_a_visco_plastic_point_matches_central_differences() {
    let m = ss316l();
    let (h, f_n) = plastic_state(&m, 400.0);
    let df = Matrix3::new(1.003, 0.006, 0.0, 0.0, 0.998, 0.002, 0.0, 0.0, 1.0);
    // η_p/Δt = 1e11 Pa against 3μ ≈ 1.4e11 Pa at 1200 K: a real overstress.
    for (theta, dt) in [(1200.0, 1e-5), (1750.0, 1e-5)] {
        let hp = PointHistory { phase: m.phase(theta), ..h };
        let u = point_update(&m, &hp, &f_n, &df, theta, dt).unwrap();
        assert!(u.delta_gamma > 0.0);
        let over = von_mises(&u.tau) - m.yield_radius(theta, u.history.alpha);
        // Bingham (4.33) with (6.32): f = η_p Δγ / Δt > 0.
        let bingham = m.plastic_viscosity * u.delta_gamma / dt;
        assert!((over - bingham).abs() < 1e-8 * bingham, "{theta} K: f = {over}, η_p Δγ/Δt = {bingham}");
        let err = tangent_error(&m, &hp, &f_n, &df, theta, dt);
        println!("tangent FD, visco-plastic {theta} K ({:?}): {err:e}", m.phase(theta));
        assert!(err <= 1e-6, "{theta} K: {err:e}");
    }
}

#[test]
fn tangent_of_a_liquid_point_matches_central_differences() {
    let m = ss316l();
    let h = PointHistory { phase: Phase::Liquid, ..PointHistory::virgin(&m, 1900.0) };
    let f_n = Matrix3::new(1.02, 0.01, 0.0, 0.0, 0.99, 0.02, 0.01, 0.0, 1.01);
    let df = Matrix3::new(1.001, 0.002, 0.0, -0.001, 0.999, 0.0005, 0.0, 0.001, 1.0002);
    let mut worst: f64 = 0.0;
    for theta in [1900.0, 2200.0] {
        worst = worst.max(tangent_error(&m, &h, &f_n, &df, theta, 1e-6));
    }
    println!("tangent FD, liquid: {worst:e}");
    assert!(worst <= 1e-6, "{worst:e}");
}

#[test]
fn tangent_across_a_phase_change_matches_central_differences() {
    // Melting (solid history, liquid θ) and solidification (liquid history, solid θ) steps: the
    // fading memory is a function of F_{n+1} and is differentiated through.
    let m = ss316l();
    let (h, f_n) = plastic_state(&m, 400.0);
    let df = Matrix3::new(1.002, 0.003, 0.0, 0.0, 0.999, 0.001, 0.0, 0.0, 1.0);
    let melt = tangent_error(&m, &PointHistory { phase: Phase::Mushy, ..h }, &f_n, &df, 1850.0, 1e-6);
    let solid = tangent_error(&m, &PointHistory { phase: Phase::Liquid, ..h }, &f_n, &df, 1500.0, 1e-6);
    println!("tangent FD, melting step {melt:e}, solidification step {solid:e}");
    assert!(melt <= 1e-6 && solid <= 1e-6, "{melt:e} {solid:e}");
}

// ---------------------------------------------------------------------------------------------
// Return mapping internals and limits.

#[test]
fn principal_return_solves_the_tensor_residual_of_fig_6_4() {
    let m = ss316l();
    let (h, f_n) = plastic_state(&m, 400.0);
    let df = Matrix3::new(1.002, 0.004, 0.0005, 0.001, 0.999, -0.001, 0.0, 0.0005, 1.0);
    let f = df * f_n;
    let j = f.determinant();
    let b_tr = f * h.c_p_inv * f.transpose();
    for (theta, visc) in [(450.0, None), (1200.0, Some(m.plastic_viscosity))] {
        let dt = 1e-5;
        let lp = LocalProblem {
            m: &m,
            alpha_n: h.alpha,
            visc_over_dt: visc.map_or(0.0, |e| e / dt),
            inv_mu: 1.0 / m.shear_modulus(theta),
        };
        let (b, dg, _) = principal_return(&lp, &b_tr, j, theta).unwrap();
        let hv =
            SVector::<f64, 7>::from([b[(0, 0)], b[(1, 1)], b[(2, 2)], b[(0, 1)], b[(0, 2)], b[(1, 2)], dg]);
        let q = local_residual(&lp, &hv, &b_tr, j, theta);
        assert!(q.amax() < 1e-14, "{theta} K: |Q| = {:e}", q.amax());
        assert!(dg > 0.0);
    }
}

#[test]
fn bingham_tends_to_rate_independent_plasticity_and_to_elasticity() {
    let m = ss316l();
    let (h, f_n) = plastic_state(&m, 400.0);
    let df = Matrix3::new(1.003, 0.006, 0.0, 0.0, 0.998, 0.002, 0.0, 0.0, 1.0);
    let theta = 1200.0;
    let hp = PointHistory { phase: Phase::ViscoPlastic, ..h };
    // η_p → 0: the Bingham return lands on the yield surface (rate-independent limit).
    let mut fast = m.clone();
    fast.plastic_viscosity = 1e-6;
    let r0 = point_update(&fast, &hp, &f_n, &df, theta, 1e-5).unwrap();
    let over0 = von_mises(&r0.tau) - m.yield_radius(theta, r0.history.alpha);
    assert!(
        over0.abs() < 1e-9 * m.yield_radius(theta, r0.history.alpha),
        "η_p → 0 returns onto the surface: {over0}"
    );
    let mut slow = m.clone();
    slow.plastic_viscosity = 1e20;
    let r1 = point_update(&slow, &hp, &f_n, &df, theta, 1e-5).unwrap();
    // η_p → ∞: Δγ = Δt f / η_p → 0 (elastic).
    assert!(r1.delta_gamma < 1e-8 * r0.delta_gamma, "{} vs {}", r1.delta_gamma, r0.delta_gamma);
    let mid = point_update(&m, &hp, &f_n, &df, theta, 1e-5).unwrap();
    assert!(mid.delta_gamma > r1.delta_gamma && mid.delta_gamma < r0.delta_gamma);
}

#[test]
fn errors_are_typed_and_named() {
    let m = ss316l();
    let h = PointHistory::virgin(&m, 300.0);
    let i = Matrix3::identity();
    let flip = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -0.5));
    let e = point_update(&m, &h, &i, &flip, 300.0, 1e-6).unwrap_err();
    assert!(matches!(e, ConstitutiveError::Inverted { .. }) && e.is_numerical());
    assert!(e.to_string().starts_with("constitutive update: inverted point (det dF = -5e-1"), "{e}");
    let e = point_update(&m, &h, &i, &i, f64::NAN, 1e-6).unwrap_err();
    assert_eq!(e.to_string(), "constitutive update: non-finite temperature");
    assert!(!e.is_numerical());
    let mut nan = i;
    nan[(0, 1)] = f64::INFINITY;
    assert_eq!(
        point_update(&m, &h, &i, &nan, 300.0, 1e-6).unwrap_err(),
        ConstitutiveError::NonFinite { what: "dF" }
    );
    let e = point_update(&m, &h, &i, &i, 300.0, 0.0).unwrap_err();
    assert_eq!(e.to_string(), "constitutive update: time step must be > 0 s, got 0e0");
    assert!(point_tangent(&m, &h, &i, &flip, 300.0, 1e-6).is_err());
    // A return mapping without a solution (softening faster than the elastic unloading: no
    // Δγ ≥ 0 with f = 0) fails with the typed error, not a panic.
    let mut soft = m.clone();
    soft.hardening = -1e13;
    let f = Matrix3::new(1.0, 0.02, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
    let e = point_update(&soft, &h, &i, &f, 300.0, 1e-6).unwrap_err();
    assert!(matches!(e, ConstitutiveError::ReturnMapping { .. }) && e.is_numerical(), "{e}");
    assert!(e.to_string().starts_with("constitutive update: return mapping failed after"), "{e}");
}

#[test]
fn history_round_trips_through_serde_bitwise_in_bincode() {
    let m = ss316l();
    let (h, _) = plastic_state(&m, 400.0);
    let h = PointHistory { melt_count: 2, resolidified: true, ..h };
    let bytes = bincode::serialize(&h).unwrap();
    let back: PointHistory = bincode::deserialize(&bytes).unwrap();
    assert_eq!(back, h);
    assert!(back.c_p_inv.iter().zip(h.c_p_inv.iter()).all(|(a, b)| a.to_bits() == b.to_bits()));
}

#[test]
fn return_mapping_converges_over_large_increments_and_all_solid_temperatures() {
    // Shear increments from 0.1 % to 50 % in one step, with stretch, at temperatures across
    // the solid, visco-plastic and mushy ranges, from a virgin and from a plastic state.
    let m = ss316l();
    let mut worst_iterations = 0;
    let mut worst_residual: f64 = 0.0;
    let mut n_plastic = 0;
    for theta in [300.0, 700.0, 849.0, 851.0, 1200.0, 1599.0, 1650.0, 1750.0, 1799.0] {
        for dt in [1e-7, 1e-4] {
            for g in [1e-3, 1e-2, 0.1, 0.3, 0.5] {
                let (h, f_n) = plastic_state(&m, 400.0);
                let h = PointHistory { phase: m.phase(theta), ..h };
                let df = Matrix3::new(1.0 + 0.2 * g, g, 0.1 * g, 0.0, 1.0 - 0.1 * g, 0.3 * g, 0.0, 0.0, 1.0);
                let u = point_update(&m, &h, &f_n, &df, theta, dt)
                    .unwrap_or_else(|e| panic!("θ = {theta}, Δt = {dt}, γ = {g}: {e}"));
                if u.delta_gamma > 0.0 {
                    n_plastic += 1;
                    worst_iterations = worst_iterations.max(u.local_iterations);
                    // The tensor residual of fig. 6.4 at the result.
                    let f = df * f_n;
                    let b_e = f * u.history.c_p_inv * f.transpose();
                    let mu = m.shear_modulus(theta);
                    let visc = m.bingham_viscosity(m.phase(theta)).map_or(0.0, |e| e / dt);
                    let lp = LocalProblem { m: &m, alpha_n: h.alpha, visc_over_dt: visc, inv_mu: 1.0 / mu };
                    let hv = SVector::<f64, 7>::from([
                        b_e[(0, 0)],
                        b_e[(1, 1)],
                        b_e[(2, 2)],
                        b_e[(0, 1)],
                        b_e[(0, 2)],
                        b_e[(1, 2)],
                        u.delta_gamma,
                    ]);
                    let b_tr = f * h.c_p_inv * f.transpose();
                    let q = local_residual(&lp, &hv, &b_tr, f.determinant(), theta);
                    worst_residual = worst_residual.max(q.amax() / b_tr.amax());
                }
            }
        }
    }
    println!(
        "return mapping sweep: {n_plastic} plastic returns, max {worst_iterations} local iterations, max |Q|/|b_trial| {worst_residual:e}"
    );
    assert!(n_plastic >= 70, "{n_plastic}");
    assert!(worst_iterations <= 6 && worst_residual < 1e-12, "{worst_iterations} {worst_residual:e}");
}

#[test]
fn a_state_on_the_yield_surface_reloaded_without_increment_stays_put() {
    // f_trial = 0 to round-off: Δγ is zero to round-off (a negative round-off Δγ is elastic,
    // not a failure), the stress is unchanged.
    let m = ss316l();
    let (h, f) = plastic_state(&m, 400.0);
    let again = point_update(&m, &h, &f, &Matrix3::identity(), 400.0, 1e-6).unwrap();
    let first =
        point_update(&m, &PointHistory::virgin(&m, 400.0), &Matrix3::identity(), &f, 400.0, 1e-6).unwrap();
    assert!(again.delta_gamma.abs() <= 1e-15, "{}", again.delta_gamma);
    assert!((again.history.alpha - h.alpha).abs() <= 1e-15);
    let err = (again.tau - first.tau).amax() / first.tau.amax();
    assert!(err < 1e-12, "{err:e}");
}
