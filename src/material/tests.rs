use super::*;

fn ss316l() -> Thermal {
    Thermal::from_data(&MaterialData::library("ss316l").unwrap()).unwrap()
}

#[test]
fn ss316l_properties_follow_8_1_and_8_2() {
    let m = ss316l();
    assert_eq!(m.density, 7900.0);
    assert!((m.conductivity(1000.0) - (0.0135 * 1000.0 + 9.345)).abs() < 1e-12);
    assert_eq!(m.conductivity(2000.0), 32.4);
    assert!((m.heat_capacity(300.0) - (0.258 * 300.0 + 376.406)).abs() < 1e-12);
    assert_eq!(m.heat_capacity(2500.0), 815.0);
    // c_L = L_m / ΔT inside [T_sol, T_liq] = [1600, 1800] K.
    let cl = m.apparent_capacity(1650.0) - m.heat_capacity(1650.0);
    assert!((cl - 270.33e3 / 200.0).abs() < 1e-9, "{cl}");
    let cv = m.apparent_capacity(3100.0) - m.heat_capacity(3100.0);
    assert!((cv - 6.09e6 / 200.0).abs() < 1e-6, "{cv}");
    assert_eq!(m.apparent_capacity(2500.0), 815.0);
}

#[test]
fn enthalpy_absorbs_the_latent_heats_exactly() {
    let m = ss316l();
    // ∫_{1600}^{1800} c dθ + L_m: c is linear to 1700 K, 815 above.
    let sensible = 100.0 * (376.406 + 0.258 * 1650.0) + 100.0 * 815.0;
    let dh = m.enthalpy(1800.0) - m.enthalpy(1600.0);
    assert!((dh - (sensible + 270.33e3)).abs() < 1e-6 * dh, "{dh}");
    let dv = m.enthalpy(3230.0) - m.enthalpy(3030.0);
    assert!((dv - (200.0 * 815.0 + 6.09e6)).abs() < 1e-6 * dv, "{dv}");
}

#[test]
fn enthalpy_is_increasing_and_inverts_to_round_off() {
    let m = ss316l();
    let mut prev = f64::NEG_INFINITY;
    let mut worst: f64 = 0.0;
    for i in 0..=40000 {
        let t = 200.0 + 0.1 * i as f64;
        let h = m.enthalpy(t);
        assert!(h > prev, "h not increasing at {t}");
        prev = h;
        worst = worst.max((m.temperature(h) - t).abs() / t);
    }
    assert!(worst < 1e-13, "worst relative inversion error {worst:e}");
}

#[test]
fn enthalpy_derivative_is_the_apparent_capacity() {
    let m = ss316l();
    for t in [400.0, 1000.0, 1650.0, 1750.0, 2500.0, 3100.0, 3500.0] {
        let d = 1e-3;
        let fd = (m.enthalpy(t + d) - m.enthalpy(t - d)) / (2.0 * d);
        let c = m.apparent_capacity(t);
        assert!((fd - c).abs() < 1e-6 * c, "at {t}: {fd} vs {c}");
    }
}

#[test]
fn phases_follow_the_transition_intervals() {
    let m = ss316l();
    assert_eq!(m.phase(1500.0), Phase::Solid);
    assert_eq!(m.phase(1700.0), Phase::Mushy);
    assert_eq!(m.phase(1900.0), Phase::Liquid);
    assert_eq!(m.phase(3100.0), Phase::Vapor);
    assert_eq!(m.melting_temperature(), Some(1700.0));
}

#[test]
fn constant_material_has_linear_enthalpy() {
    let m = Thermal::constant(8000.0, 20.0, 500.0);
    assert_eq!(m.enthalpy(300.0), 150000.0);
    assert!((m.temperature(150000.0) - 300.0).abs() < 1e-12);
    assert_eq!(m.phase(5000.0), Phase::Solid);
}

#[test]
fn bad_material_files_are_rejected_with_the_key() {
    let good = LIBRARY[0].1;
    let e = MaterialData::parse("x", &good.replace("density_kg_m3 = 7900.0", "density_kg_m3 = -1.0"))
        .unwrap_err();
    assert!(matches!(e, MaterialError::Invalid { ref key, .. } if key == "density_kg_m3"), "{e}");
    let e = MaterialData::parse("x", &good.replace("to_K = 1700.0\na = 9.345", "to_K = 1600.0\na = 9.345"))
        .unwrap_err();
    assert!(matches!(e, MaterialError::Invalid { ref key, .. } if key == "conductivity"), "{e}");
    let e = MaterialData::parse("x", &good.replace("transition_interval_K = 200.0", "")).unwrap_err();
    assert!(matches!(e, MaterialError::Invalid { ref key, .. } if key == "transition_interval_K"), "{e}");
    let e = MaterialData::parse("x", "name = 3").unwrap_err();
    assert!(matches!(e, MaterialError::Parse { .. }), "{e}");
}

#[test]
fn properties_hold_their_value_below_the_first_breakpoint() {
    // An undershooting discretization can reach unphysical temperatures far below 0 K: SS316L's
    // c(θ) = 376.4 + 0.258 θ extended linearly would turn negative below −1459 K and k(θ)
    // below −692 K, h would lose its inverse and the energy audit would break.
    let m = Thermal::from_data(&MaterialData::library("ss316l").unwrap()).unwrap();
    let (c0, k0) = (m.apparent_capacity(0.0), m.conductivity(0.0));
    for t in [-1.0, -700.0, -1500.0, -1e4] {
        assert_eq!(m.apparent_capacity(t), c0);
        assert_eq!(m.conductivity(t), k0);
        assert_eq!(m.conductivity_slope(t), 0.0);
        let h = m.enthalpy(t);
        assert!((h - c0 * t).abs() <= 1e-12 * h.abs(), "h({t}) = {h}");
        let back = m.temperature(h);
        assert!((back - t).abs() <= 1e-9 * t.abs(), "θ(h({t})) = {back}");
    }
    // Continuous and increasing across 0 K.
    assert!(m.enthalpy(-1e-9) < m.enthalpy(0.0) && m.enthalpy(0.0) < m.enthalpy(1e-9));
}

/// The second data file (Ti-6Al-4V): loads, melts over [1878, 1928] K, and its piecewise
/// properties are continuous where the file says they are (E through the mushy interval,
/// ln J_θ everywhere); the chapter-4 model builds from it.
#[test]
fn ti6al4v_data_file_loads_and_is_consistent() {
    let d = MaterialData::library("ti6al4v").unwrap();
    let m = Thermal::from_data(&d).unwrap();
    assert_eq!(m.melting_temperature(), Some(1903.0));
    assert_eq!(m.phase(1870.0), Phase::Solid);
    assert_eq!(m.phase(1900.0), Phase::Mushy);
    assert_eq!(m.phase(1930.0), Phase::Liquid);
    let c = crate::physics::constitutive::ConstitutiveModel::from_data(&d).unwrap();
    for t in [1878.0f64, 1928.0] {
        let (a, b): (f64, f64) = (c.young_modulus(t - 1e-9), c.young_modulus(t + 1e-9));
        assert!((a - b).abs() < 1e-6 * a.max(b), "E jumps at {t} K: {a} vs {b}");
    }
    for t in [1903.0f64, 2200.0] {
        let (a, b): (f64, f64) = (c.ln_thermal_jacobian(t - 1e-9), c.ln_thermal_jacobian(t + 1e-9));
        assert!((a - b).abs() < 1e-12, "ln J_θ jumps at {t} K");
    }
    // E(300 K) = 113.8 GPa (MMPDS); the solid's density change to the liquidus.
    assert!((c.young_modulus(300.0f64) - 113.8e9).abs() < 1e6);
    let growth = c.ln_thermal_jacobian(2200.0f64).exp();
    assert!((growth - 4420.0 / 3920.0).abs() < 2e-3, "volume growth to the melt: {growth}");
    // Enthalpy increasing with the latent heat of melting across the interval.
    let dh = m.enthalpy(1940.0) - m.enthalpy(1860.0);
    assert!(dh > 286.0e3 && dh < 286.0e3 + 80.0 * 1000.0, "{dh}");
}
