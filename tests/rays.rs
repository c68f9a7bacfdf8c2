//! Ray tracing (chapter 7): the absorbed fraction of a 20 µm sphere against the analytic value
//! of appendix C.2, guards on a mirror, the energy audit, thread-count and restart
//! independence, pulses, and input validation.
//!
//! `cargo test --test rays -- --nocapture` prints the tables.

use meltpoint::discretization::{Body, Cloud, ShapeParams};
use meltpoint::geometry::{mesh_box, mesh_sphere, TetMesh};
use meltpoint::laser::quadrature::integrate;
use meltpoint::laser::{
    PowerParams, PowerSchedule, PulseParams, Radial, RadialKind, RadialParams, ScanPath, ScanPathParams,
    TrackParams,
};
use meltpoint::rays::*;

const UM: f64 = 1e-6;
const SPHERE_R: f64 = 20.0 * UM;
const BEAM_R: f64 = 20.0 * UM;
const R_ABS: f64 = 8.0 * UM;
const DT: f64 = 1e-7;
const ANALYTIC: f64 = 0.813;

// ------------------------------------------------------------------------------------------------
// Helpers

/// Material points of the bodies (positions, volumes, gids) and their color-gradient normals.
struct Scene {
    cloud: Cloud,
    normals: Vec<[f64; 3]>,
}

fn scene(meshes: Vec<TetMesh>, threshold: f64) -> Scene {
    let bodies: Vec<Body> = meshes
        .into_iter()
        .enumerate()
        .map(|(i, m)| Body { name: format!("b{i}"), mesh: m, density: 7900.0 })
        .collect();
    let cloud = Cloud::from_bodies(&bodies).unwrap();
    let shape = cloud.initial_shape_functions(&ShapeParams::default()).unwrap();
    let normals = point_normals(&shape, &cloud.point_mass, cloud.n_nodes(), threshold).unwrap();
    Scene { cloud, normals }
}

fn targets(s: &Scene, r_abs: f64) -> RayTargets {
    RayTargets::new(&s.cloud.point_position, &s.cloud.point_volume, &s.cloud.point_gid, &s.normals, r_abs)
        .unwrap()
}

fn beam(power: PowerParams, xy: [f64; 2], kind: RadialKind, radius: f64) -> Beam {
    Beam {
        power: PowerSchedule::new(&power).unwrap(),
        path: ScanPath::new(&ScanPathParams::fixed(xy)).unwrap(),
        radial: Radial::new(&RadialParams { kind, radius_m: radius }).unwrap(),
    }
}

/// Runs steps of `dt` from t = 0 until `t_end` and then until no ray is in flight (bounded);
/// returns the reports and the per-step point powers.
fn run(
    tracer: &mut RayTracer,
    t: &RayTargets,
    dt: f64,
    t_end: f64,
    keep_powers: bool,
) -> (Vec<RayStepReport>, Vec<Vec<f64>>) {
    let mut reports = Vec::new();
    let mut powers = Vec::new();
    let mut out = vec![0.0; t.len()];
    let mut k = 0u64;
    loop {
        let (t0, t1) = (k as f64 * dt, (k + 1) as f64 * dt);
        let r = tracer.step(t0, t1, t, &mut out).unwrap();
        reports.push(r);
        if keep_powers {
            powers.push(out.clone());
        }
        k += 1;
        if t1 >= t_end && r.rays_in_flight == 0 {
            break;
        }
        assert!(k < 100_000, "run does not end");
    }
    (reports, powers)
}

/// Fresnel absorptance `1 − R` of (7.12) at incidence angle θ.
fn absorptance(theta: f64, n_hat: f64, mu_hat: f64) -> f64 {
    1.0 - fresnel(theta.cos(), n_hat, mu_hat)
}

// ------------------------------------------------------------------------------------------------
// Appendix C.2: the analytic absorbed fraction

/// ζ = ∫₀^{π/2} (1 − R(θ)) · 4 sin θ cos θ e^{−2 sin²θ} / (1 − e^{−2}) dθ: (C.3) with the
/// Gaussian (5.5) and r = R sin θ (beam radius = sphere radius). The printed (C.4) lacks the
/// factor e^{−2 sin²θ} that (5.5) brings in; without it the "fraction" exceeds 1.
fn analytic_fraction(n_hat: f64, mu_hat: f64, with_gaussian: bool) -> f64 {
    let f = |th: f64| {
        let g = if with_gaussian { (-2.0 * th.sin().powi(2)).exp() } else { 1.0 };
        absorptance(th, n_hat, mu_hat) * 4.0 * th.sin() * th.cos() * g / (1.0 - (-2.0f64).exp())
    };
    integrate(f, 0.0, std::f64::consts::FRAC_PI_2, 0.0, 1e-12, 2000).unwrap()
}

/// The same integral over the beam in (r, φ) with weight I_rad(r) 2πr dr (5.5) and the incidence
/// angle sin θ = r / R_s on a sphere of radius R_s >= R.
fn analytic_fraction_beam(n_hat: f64, r_sphere: f64) -> f64 {
    let i0 = 2.0 / (std::f64::consts::PI * BEAM_R * BEAM_R * (1.0 - (-2.0f64).exp()));
    let f = |r: f64| {
        let th = (r / r_sphere).min(1.0).asin();
        absorptance(th, n_hat, 1.0)
            * i0
            * (-2.0 * r * r / (BEAM_R * BEAM_R)).exp()
            * 2.0
            * std::f64::consts::PI
            * r
    };
    integrate(f, 0.0, BEAM_R, 0.0, 1e-12, 2000).unwrap()
}

#[test]
fn analytic_absorbed_fraction_of_c2() {
    let z = analytic_fraction(2.4, 1.0, true);
    let z_beam = analytic_fraction_beam(2.4, SPHERE_R);
    let z_printed = analytic_fraction(2.4, 1.0, false);
    println!("\nC.2: ζ = ∫(1 − R_Fresnel) I_rad da, n̂ = 2.4, μ̂ = 1, R = R_sphere = 20 µm");
    println!("  in θ (C.4 with the Gaussian factor)   ζ = {:.5}", z);
    println!("  in r over the beam (C.3)              ζ = {:.5}", z_beam);
    println!("  (C.4) as printed, no e^(−2 sin²θ)     ζ = {:.5}  (> 1: misprint)", z_printed);
    println!("  normal incidence 1 − R(0)             = {:.5}", absorptance(0.0, 2.4, 1.0));
    for f in [1.05, 1.1, 1.2] {
        println!(
            "  effective sphere radius {f:.2} R       ζ = {:.5}",
            analytic_fraction_beam(2.4, f * SPHERE_R)
        );
    }
    assert!((z - ANALYTIC).abs() < 5e-4, "{z}");
    assert!((z - z_beam).abs() < 1e-9);
    assert!(z_printed > 1.0);
}

// ------------------------------------------------------------------------------------------------
// The sphere of §7.4

struct SphereRun {
    fraction: f64,
    reports: Vec<RayStepReport>,
    n_rpl: u32,
    dt_r: f64,
    rays: u64,
    steps: usize,
}

fn sphere_run(t: &RayTargets, n_rpl: Option<u32>, seed: u64, t_irr: f64) -> SphereRun {
    let mut p = RayParams::seed_defaults(R_ABS);
    p.rays_per_level = n_rpl;
    p.seed = seed;
    let power = PowerParams { power_w: 2.5, pulse: None, off_after_s: Some(t_irr) };
    let mut tr = RayTracer::new(&p, beam(power, [0.0, 0.0], RadialKind::Gaussian, BEAM_R), t, DT).unwrap();
    let (reports, _) = run(&mut tr, t, DT, t_irr, false);
    let a = tr.audit();
    SphereRun {
        fraction: a.absorbed_j / a.emitted_j,
        steps: reports.len(),
        reports,
        n_rpl: tr.rays_per_level(),
        dt_r: tr.dt_r(),
        rays: tr.totals().rays_created,
    }
}

#[test]
fn sphere_absorbed_fraction_matches_c2() {
    let t_start = std::time::Instant::now();
    let mesh = mesh_sphere([0.0; 3], SPHERE_R, 3.0 * UM).unwrap();
    let s = scene(vec![mesh], 0.0);
    let t = targets(&s, R_ABS);
    let vbar = t.mean_volume();
    println!(
        "\nsphere R = 20 µm: {} nodes, {} points, v̄^(1/3) = {:.3} µm, r_det max = {:.3} µm, setup {:.2} s",
        s.cloud.n_nodes(),
        s.cloud.n_points(),
        vbar.cbrt() / UM,
        t.r_det_max() / UM,
        t_start.elapsed().as_secs_f64()
    );
    let analytic = analytic_fraction(2.4, 1.0, true);
    let base = sphere_run(&t, None, 1, 20e-6);
    println!(
        "(7.5)–(7.6): Δt = {:.0e} s, Δt_r = {:.1e} s, n_rpl = {} (seed: 94); {} rays, {} steps",
        DT, base.dt_r, base.n_rpl, base.rays, base.steps
    );
    assert_eq!(base.n_rpl, 94);
    assert!((base.dt_r - 10.0 * DT).abs() < 1e-20);
    println!("\n  n_rpl  seeds  rays/seed  absorbed fraction (mean ± sd over seeds)   |Δ| to 81.3 %");
    for n in [25u32, 50, 94, 200, 400] {
        let runs: Vec<SphereRun> = (1..=3).map(|seed| sphere_run(&t, Some(n), seed, 20e-6)).collect();
        let f: Vec<f64> = runs.iter().map(|r| r.fraction).collect();
        let mean = f.iter().sum::<f64>() / f.len() as f64;
        let sd = (f.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (f.len() - 1) as f64).sqrt();
        println!(
            "  {:5}  {:5}  {:9}  {:.4} ± {:.4}                           {:.2} pp",
            n,
            runs.len(),
            runs[0].rays,
            mean,
            sd,
            100.0 * (mean - analytic).abs()
        );
    }
    // The seed's fine laser discretization of fig. 7.6(c): Δt_r = Δt, n_rpl = 250.
    let fine = {
        let mut p = RayParams::seed_defaults(R_ABS);
        p.rays_per_level = Some(250);
        p.dt_r_s = Some(DT);
        let power = PowerParams { power_w: 2.5, pulse: None, off_after_s: Some(20e-6) };
        let mut tr =
            RayTracer::new(&p, beam(power, [0.0, 0.0], RadialKind::Gaussian, BEAM_R), &t, DT).unwrap();
        let _ = run(&mut tr, &t, DT, 20e-6, false);
        let a = tr.audit();
        (a.absorbed_j / a.emitted_j, tr.totals().rays_created)
    };
    println!(
        "  Δt_r = Δt, n_rpl = 250 (fig. 7.6(c)), {} rays:          {:.4}                    {:.2} pp",
        fine.1,
        fine.0,
        100.0 * (fine.0 - analytic).abs()
    );
    println!("  default (n_rpl = 94, seed 1): {:.4}, analytic {:.4}", base.fraction, analytic);
    assert!((fine.0 - ANALYTIC).abs() < 0.015);
    let last = base.reports.last().unwrap();
    println!(
        "  audit: emitted {:.6e} J absorbed {:.6e} escaped {:.6e} terminated {:.3e} in flight {:.1e} residual {:.2e}",
        last.audit.emitted_j,
        last.audit.absorbed_j,
        last.audit.escaped_j,
        last.audit.terminated_j,
        last.audit.in_flight_j,
        last.audit.residual_j
    );
    assert!((base.fraction - ANALYTIC).abs() < 0.015, "absorbed fraction {}", base.fraction);
    println!("  wall time {:.2} s", t_start.elapsed().as_secs_f64());
}

#[test]
fn sphere_fraction_vs_mesh_and_normals() {
    // Point normals against the exact outward normal x/|x| near the surface, and the absorbed
    // fraction for coarser meshes (the seed's sphere has 1465 points).
    let analytic = analytic_fraction(2.4, 1.0, true);
    println!("\n  edge   points  v̄^(1/3)  n_refl error on the surface (mean / max deg)   absorbed (n_rpl 94, 3 seeds)");
    for edge in [3.0 * UM, 4.0 * UM, 6.0 * UM] {
        let s = scene(vec![mesh_sphere([0.0; 3], SPHERE_R, edge).unwrap()], 0.0);
        let t = targets(&s, R_ABS);
        // n_refl (7.8)–(7.9) at points of the sphere surface, against the exact normal.
        let (mut sum, mut max, mut cnt) = (0.0f64, 0.0f64, 0usize);
        for i in 0..400u64 {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / 400.0;
            let phi = i as f64 * 2.399_963_229_728_653;
            let u = [(1.0 - z * z).sqrt() * phi.cos(), (1.0 - z * z).sqrt() * phi.sin(), z];
            let x = [SPHERE_R * u[0], SPHERE_R * u[1], SPHERE_R * u[2]];
            let n = t.surface_normal(&x).unwrap();
            let a = (n[0] * u[0] + n[1] * u[1] + n[2] * u[2]).clamp(-1.0, 1.0).acos().to_degrees();
            sum += a;
            max = max.max(a);
            cnt += 1;
        }
        let f: Vec<f64> = (1..=3).map(|seed| sphere_run(&t, None, seed, 20e-6).fraction).collect();
        let mean = f.iter().sum::<f64>() / 3.0;
        println!(
            "  {:.0} µm  {:6}  {:.2} µm   {:6.2} / {:6.2}                          {:.4}  (Δ {:+.2} pp)",
            edge / UM,
            s.cloud.n_points(),
            t.mean_volume().cbrt() / UM,
            sum / cnt as f64,
            max,
            mean,
            100.0 * (mean - analytic)
        );
        assert!((mean - ANALYTIC).abs() < 0.03);
    }
}

#[test]
fn constant_reflectivity_books_exactly() {
    // R = 0.3 everywhere: a convex sphere reflects each ray about once, so ~70 % is absorbed;
    // exactly (1 − R^k) per ray with k its reflection count.
    let s = scene(vec![mesh_sphere([0.0; 3], SPHERE_R, 4.0 * UM).unwrap()], 0.0);
    let t = targets(&s, R_ABS);
    let mut p = RayParams::seed_defaults(R_ABS);
    p.reflectivity = Reflectivity::Constant { r: 0.3 };
    let power = PowerParams { power_w: 1.0, pulse: None, off_after_s: Some(5e-6) };
    let mut tr = RayTracer::new(&p, beam(power, [0.0, 0.0], RadialKind::TopHat, BEAM_R), &t, DT).unwrap();
    let _ = run(&mut tr, &t, DT, 5e-6, false);
    let a = tr.audit();
    let tot = tr.totals();
    println!(
        "\nR = 0.3: absorbed fraction {:.5}, {} rays, {} reflections",
        a.absorbed_j / a.emitted_j,
        tot.rays_created,
        tot.reflections
    );
    assert!((a.absorbed_j / a.emitted_j - 0.7).abs() < 0.01);
    assert!(tot.reflections >= tot.rays_created);
}

// ------------------------------------------------------------------------------------------------
// Guards: a mirror slot

/// Two parallel walls 10 µm apart (x ∈ ±[5, 15] µm, y ∈ [−30, 30] µm, z ∈ [−45, 0] µm) and
/// a narrow beam tilted by 45° into the slot: a mirror ray zig-zags down the slot.
fn slot_scene() -> Scene {
    let a = mesh_box([-15.0 * UM, -30.0 * UM, -45.0 * UM], [-5.0 * UM, 30.0 * UM, 0.0], 3.0 * UM).unwrap();
    let b = mesh_box([5.0 * UM, -30.0 * UM, -45.0 * UM], [15.0 * UM, 30.0 * UM, 0.0], 3.0 * UM).unwrap();
    scene(vec![a, b], 0.0)
}

fn slot_run(s: &Scene, refl: Reflectivity, max_refl: u32, min_frac: f64) -> (RayTracer, Vec<RayStepReport>) {
    let t = targets(s, 4.0 * UM);
    let mut p = RayParams::seed_defaults(4.0 * UM);
    p.reflectivity = refl;
    p.max_reflections = max_refl;
    p.min_energy_fraction = min_frac;
    p.direction = [1.0, 0.0, -1.0];
    p.rays_per_level = Some(20);
    let power = PowerParams { power_w: 1.0, pulse: None, off_after_s: Some(2e-6) };
    let mut tr =
        RayTracer::new(&p, beam(power, [-2.0 * UM, 0.0], RadialKind::TopHat, 1.5 * UM), &t, DT).unwrap();
    let (rep, _) = run(&mut tr, &t, DT, 2e-6, false);
    (tr, rep)
}

#[test]
fn mirror_rays_end_by_a_guard() {
    let s = slot_scene();
    println!("\nmirror slot (walls 10 µm apart, 45 µm deep), 45° beam, {} points", s.cloud.n_points());
    println!("  guard                       steps  rays  reflections  terminated J  escaped J   absorbed J  residual J");
    let cases: [(&str, Reflectivity, u32, f64); 4] = [
        ("max_reflections = 2", Reflectivity::Constant { r: 1.0 }, 2, 0.0),
        ("max_reflections = 1000", Reflectivity::Constant { r: 1.0 }, 1000, 0.0),
        ("R = 0.5, min fraction 0.3", Reflectivity::Constant { r: 0.5 }, 1000, 0.3),
        ("max_reflections = 0", Reflectivity::Constant { r: 1.0 }, 0, 0.0),
    ];
    for (name, refl, max_refl, min_frac) in cases {
        let (tr, rep) = slot_run(&s, refl, max_refl, min_frac);
        let a = tr.audit();
        let tot = tr.totals();
        println!(
            "  {:26}  {:5}  {:4}  {:11}  {:.6e}  {:.3e}  {:.3e}  {:.1e}",
            name,
            rep.len(),
            tot.rays_created,
            tot.reflections,
            a.terminated_j,
            a.escaped_j,
            a.absorbed_j,
            a.residual_j
        );
        assert!(a.residual_j.abs() <= 1e-14 * a.emitted_j);
        assert_eq!(a.in_flight_j, 0.0);
        match (max_refl, min_frac) {
            (2, _) => {
                assert!((a.terminated_j - a.emitted_j).abs() <= 1e-12 * a.emitted_j, "all rays trapped");
                assert_eq!(tot.reflections, 2 * tot.rays_created);
                assert_eq!(a.absorbed_j, 0.0);
            }
            (0, _) => {
                assert_eq!(tot.reflections, 0);
                assert!((a.terminated_j - a.emitted_j).abs() <= 1e-12 * a.emitted_j);
            }
            (_, 0.0) => {
                // the mirror slot lets the rays out at the bottom after more than 2 reflections
                assert!(tot.reflections > 2 * tot.rays_created, "{}", tot.reflections);
                assert_eq!(a.absorbed_j, 0.0);
                assert!((a.escaped_j - a.emitted_j).abs() <= 1e-12 * a.emitted_j);
            }
            _ => {
                // 0.5² < 0.3: terminated after the 2nd reflection with 1/4 of its energy
                assert!(
                    (a.terminated_j - a.emitted_j / 4.0).abs() <= 1e-12 * a.emitted_j,
                    "{}",
                    a.terminated_j
                );
                assert!((a.absorbed_j - 0.75 * a.emitted_j).abs() <= 1e-12 * a.emitted_j);
                assert_eq!(tot.reflections, 2 * tot.rays_created);
            }
        }
    }
}

// ------------------------------------------------------------------------------------------------
// Audit, pulses, threads, restart

fn pulsed_track_beam() -> Beam {
    // P_pulse = 5 W, 0.4 µs pulses every 3 µs (shorter than Δt_r = 1 µs), moving across the sphere.
    let power = PowerParams {
        power_w: 5.0,
        pulse: Some(PulseParams { period_s: 3e-6, duty: 0.4 / 3.0 }),
        off_after_s: None,
    };
    let path = ScanPathParams {
        fixed_spot_xy: None,
        tracks: vec![TrackParams {
            from_xy: [-20.0 * UM, -5.0 * UM],
            to_xy: [20.0 * UM, 5.0 * UM],
            speed_m_s: 2.0,
            idle_before_s: 0.0,
        }],
        start_s: 0.0,
    };
    Beam {
        power: PowerSchedule::new(&power).unwrap(),
        path: ScanPath::new(&path).unwrap(),
        radial: Radial::new(&RadialParams { kind: RadialKind::Gaussian, radius_m: 10.0 * UM }).unwrap(),
    }
}

#[test]
fn energy_audit_to_round_off() {
    let s = scene(vec![mesh_sphere([0.0; 3], SPHERE_R, 4.0 * UM).unwrap()], 0.0);
    let t = targets(&s, R_ABS);
    let b = pulsed_track_beam();
    let t_end = 20e-6;
    let laser_j: f64 = b.path.lit_intervals(0.0, t_end).iter().map(|l| b.power.energy(l.t0, l.t1)).sum();
    let mut p = RayParams::seed_defaults(R_ABS);
    p.direction = [0.3, -0.2, -1.0];
    let mut tr = RayTracer::new(&p, b, &t, DT).unwrap();
    let (rep, powers) = run(&mut tr, &t, DT, t_end, true);
    let (mut worst_res, mut worst_dep) = (0.0f64, 0.0f64);
    for (r, pw) in rep.iter().zip(&powers) {
        let e = r.audit.emitted_j.max(f64::MIN_POSITIVE);
        worst_res = worst_res.max(r.audit.residual_j.abs() / e);
        worst_dep = worst_dep.max((r.deposited_j - r.absorbed_j).abs() / e);
        assert!(pw.iter().all(|&x| x >= 0.0 && x.is_finite()));
    }
    let a = tr.audit();
    println!("\naudit, pulsed moving tilted beam ({} steps, {} rays):", rep.len(), tr.totals().rays_created);
    println!("  laser ∫P dt over [0, {t_end:.0e}) s = {laser_j:.15e} J");
    println!("  emitted                       = {:.15e} J", a.emitted_j);
    println!(
        "  absorbed + escaped + terminated + in flight = {:.15e} J",
        a.absorbed_j + a.escaped_j + a.terminated_j + a.in_flight_j
    );
    println!(
        "  absorbed {:.6e}  escaped {:.6e}  terminated {:.3e}  in flight {:.3e}",
        a.absorbed_j, a.escaped_j, a.terminated_j, a.in_flight_j
    );
    println!("  worst |residual| / emitted over all steps         = {worst_res:.2e}");
    println!("  worst |Σ P_p Δt − absorbed| / emitted over steps  = {worst_dep:.2e}");
    assert!(worst_res < 1e-14, "{worst_res}");
    assert!(worst_dep < 1e-13, "{worst_dep}");
    // Pulses shorter than Δt_r keep their energy: the levels carry exactly ∫P dt. The last level
    // created extends past t_end; compare with the energy up to the end of the last level.
    let levels = tr.checkpoint().next_level;
    let b = pulsed_track_beam();
    let laser_levels: f64 =
        b.path.lit_intervals(0.0, levels as f64 * tr.dt_r()).iter().map(|l| b.power.energy(l.t0, l.t1)).sum();
    assert!((a.emitted_j - laser_levels).abs() < 1e-13 * laser_levels, "{} {}", a.emitted_j, laser_levels);
    assert!(a.absorbed_j > 0.0 && a.escaped_j > 0.0);
}

fn short_run(
    t: &RayTargets,
    steps: usize,
    from: Option<RayCheckpoint>,
    k0: usize,
) -> (Vec<Vec<f64>>, RayTracer) {
    let p = RayParams::seed_defaults(R_ABS);
    let mut tr = match from {
        None => RayTracer::new(&p, pulsed_track_beam(), t, DT).unwrap(),
        Some(c) => RayTracer::restore(&p, pulsed_track_beam(), t, DT, c).unwrap(),
    };
    let mut out = vec![0.0; t.len()];
    let mut powers = Vec::new();
    for k in k0..k0 + steps {
        tr.step(k as f64 * DT, (k + 1) as f64 * DT, t, &mut out).unwrap();
        powers.push(out.clone());
    }
    (powers, tr)
}

fn bits(v: &[Vec<f64>]) -> Vec<u64> {
    v.iter().flat_map(|x| x.iter().map(|y| y.to_bits())).collect()
}

#[test]
fn bitwise_independent_of_threads_and_restart() {
    let s = scene(vec![mesh_sphere([0.0; 3], SPHERE_R, 4.0 * UM).unwrap()], 0.0);
    let t = targets(&s, R_ABS);
    let pool = |n| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
    let shape = s.cloud.initial_shape_functions(&ShapeParams::default()).unwrap();
    let t_cloud = RayTargets::from_cloud(&s.cloud, &shape, &RayParams::seed_defaults(R_ABS)).unwrap();
    let p0 = RayParams::seed_defaults(R_ABS);
    let weighted = weighted_point_normals(
        &shape,
        &s.cloud.point_mass,
        s.cloud.n_nodes(),
        p0.normal_threshold,
        p0.normal_weighting,
    )
    .unwrap();
    assert_eq!(t_cloud.normals(), &weighted[..]);
    let (p1, t1) = pool(1).install(|| short_run(&t, 120, None, 0));
    let (p2, t2) = pool(2).install(|| short_run(&t, 120, None, 0));
    assert_eq!(bits(&p1), bits(&p2));
    assert_eq!(t1.checkpoint(), t2.checkpoint());
    assert_eq!(t1.audit().absorbed_j.to_bits(), t2.audit().absorbed_j.to_bits());
    // Restart after 50 steps from the checkpoint struct (what the HDF5 checkpoint stores
    // bit-exactly); the struct also goes through serde (JSON here, whose default float parser
    // is not guaranteed to round-trip the last bit, so only compared approximately).
    let (a, first) = pool(2).install(|| short_run(&t, 50, None, 0));
    let ckpt = first.checkpoint();
    let text = serde_json::to_string(&ckpt).unwrap();
    let back: RayCheckpoint = serde_json::from_str(&text).unwrap();
    assert_eq!(back.rays.level, ckpt.rays.level);
    assert!(
        (back.totals.absorbed.value() - ckpt.totals.absorbed.value()).abs()
            <= 1e-15 * ckpt.totals.absorbed.value()
    );
    let (b, resumed) = pool(1).install(|| short_run(&t, 70, Some(ckpt), 50));
    let joined: Vec<Vec<f64>> = a.into_iter().chain(b).collect();
    assert_eq!(bits(&joined), bits(&p1));
    assert_eq!(resumed.checkpoint(), t1.checkpoint());
    let au = t1.audit();
    println!(
        "\n1 vs 2 threads and restart at step 50: identical bits over 120 steps; {} rays in flight, absorbed {:.6e} J",
        t1.rays().len(),
        au.absorbed_j
    );
    let out = RayOutput::from_state(t1.rays());
    assert_eq!(out.positions_flat().len(), 3 * t1.rays().len());
}

// ------------------------------------------------------------------------------------------------
// Discretization rules and bad input

#[test]
fn discretization_rules_and_errors() {
    let d = default_discretization(1e-7, 10.0, 20.0 * UM, 8.0 * UM, 15.0, 50).unwrap();
    assert_eq!(d.rays_per_level, 94);
    assert!((d.dt_r_s - 1e-6).abs() < 1e-21);
    assert_eq!(default_discretization(1e-7, 10.0, 5.0 * UM, 8.0 * UM, 15.0, 50).unwrap().rays_per_level, 50);
    let v = admissible_speed(2.0 / 3.0, 8.0 * UM * UM * UM, 1e-8).unwrap();
    assert!((v - 2.0 / 3.0 * 2.0 * UM / 1e-8).abs() < 1e-9 * v);
    assert!(default_discretization(0.0, 10.0, 1.0, 1.0, 15.0, 50).is_err());

    let s = scene(vec![mesh_sphere([0.0; 3], SPHERE_R, 6.0 * UM).unwrap()], 0.0);
    let t = targets(&s, R_ABS);
    let b = || beam(PowerParams::continuous(1.0), [0.0, 0.0], RadialKind::Gaussian, BEAM_R);
    let bad: Vec<(&str, RayParams)> = vec![
        ("r_abs", RayParams { r_abs_m: -1.0, ..RayParams::seed_defaults(R_ABS) }),
        ("upwards", RayParams { direction: [0.0, 0.0, 1.0], ..RayParams::seed_defaults(R_ABS) }),
        ("nan dir", RayParams { direction: [f64::NAN, 0.0, -1.0], ..RayParams::seed_defaults(R_ABS) }),
        ("cfl", RayParams { cfl: 1.5, ..RayParams::seed_defaults(R_ABS) }),
        (
            "n_hat",
            RayParams {
                reflectivity: Reflectivity::Fresnel { n_hat: 0.0, mu_hat: 1.0 },
                ..RayParams::seed_defaults(R_ABS)
            },
        ),
        (
            "r > 1",
            RayParams { reflectivity: Reflectivity::Constant { r: 1.5 }, ..RayParams::seed_defaults(R_ABS) },
        ),
        ("min frac", RayParams { min_energy_fraction: 1.0, ..RayParams::seed_defaults(R_ABS) }),
        ("dt_r", RayParams { dt_r_s: Some(0.0), ..RayParams::seed_defaults(R_ABS) }),
        ("n_rpl", RayParams { rays_per_level: Some(0), ..RayParams::seed_defaults(R_ABS) }),
        ("other r_abs", RayParams::seed_defaults(2.0 * R_ABS)),
    ];
    for (name, p) in bad {
        let e = RayTracer::new(&p, b(), &t, DT);
        assert!(e.is_err(), "{name} accepted");
        println!("  rejected {name:12}: {}", e.unwrap_err());
    }
    assert!(RayTracer::new(&RayParams::seed_defaults(R_ABS), b(), &t, -1.0).is_err());
    let mut tr = RayTracer::new(&RayParams::seed_defaults(R_ABS), b(), &t, DT).unwrap();
    let mut short = vec![0.0; 3];
    assert!(tr.step(0.0, DT, &t, &mut short).is_err());
    let mut out = vec![0.0; t.len()];
    assert!(tr.step(DT, 0.0, &t, &mut out).is_err());
    assert!(tr.step(0.0, f64::NAN, &t, &mut out).is_err());
    assert!(tr.step(0.0, 1.0, &t, &mut out).is_err(), "absurd step: too many sub-steps / rays");
    // Bad targets.
    let n = s.cloud.n_points();
    let mut vol = s.cloud.point_volume.clone();
    vol[3] = 0.0;
    assert!(RayTargets::new(&s.cloud.point_position, &vol, &s.cloud.point_gid, &s.normals, R_ABS).is_err());
    assert!(RayTargets::new(
        &s.cloud.point_position[..n - 1],
        &s.cloud.point_volume,
        &s.cloud.point_gid,
        &s.normals,
        R_ABS
    )
    .is_err());
    assert!(RayTargets::new(&[], &[], &[], &[], R_ABS).is_err());
    let mut nn = s.normals.clone();
    nn[0] = [2.0, 0.0, 0.0];
    assert!(RayTargets::new(&s.cloud.point_position, &s.cloud.point_volume, &s.cloud.point_gid, &nn, R_ABS)
        .is_err());
    // A checkpoint with inconsistent arrays is rejected.
    let mut c = tr.checkpoint();
    c.rays.energy.push(1.0);
    assert!(RayTracer::restore(&RayParams::seed_defaults(R_ABS), b(), &t, DT, c).is_err());
    // Unknown keys are rejected by serde.
    let bad_toml = r#"{"r_abs_m": 8e-6, "rays_per_levle": 3}"#;
    assert!(serde_json::from_str::<RayParams>(bad_toml).is_err());
    let ok: RayParams =
        serde_json::from_str(r#"{"r_abs_m": 8e-6, "reflectivity": {"kind": "constant", "r": 1.0}}"#).unwrap();
    assert_eq!(ok.reflectivity, Reflectivity::Constant { r: 1.0 });
}

/// n_refl (7.9) at the top face of a 40 µm box (edge 2 µm, r_abs = 8 µm = 4 h) with point
/// normals cut at `threshold`: mean and max tilt [deg] from +z over the square within `inset`
/// of the centre; and the smallest and largest |c_p| / max |c_q| of the points more than two
/// edges inside (the interior color gradient, which (7.8) would normalize to unit length).
fn top_face_tilt(structured: bool, threshold: f64, inset: f64) -> (f64, f64, f64, f64) {
    let (lo, hi) = ([-20.0 * UM, -20.0 * UM, 0.0], [20.0 * UM, 20.0 * UM, 40.0 * UM]);
    let m = if structured {
        meltpoint::geometry::mesh_box_structured(lo, hi, 2.0 * UM).unwrap()
    } else {
        mesh_box(lo, hi, 4.0 * UM).unwrap()
    };
    let s = scene(vec![m], threshold);
    let t = targets(&s, R_ABS);
    let (mut sum, mut max, mut cnt) = (0.0f64, 0.0f64, 0usize);
    for i in 0..21 {
        for j in 0..21 {
            let (u, v) = (i as f64 / 20.0, j as f64 / 20.0);
            let x = [inset * (2.0 * u - 1.0), inset * (2.0 * v - 1.0), hi[2] - 0.5 * UM];
            let n = t.surface_normal(&x).unwrap();
            let a = n[2].clamp(-1.0, 1.0).acos().to_degrees();
            sum += a;
            max = max.max(a);
            cnt += 1;
        }
    }
    let shape = s.cloud.initial_shape_functions(&ShapeParams::default()).unwrap();
    let nodal = normals::nodal_color_gradient(&shape, &s.cloud.point_mass, s.cloud.n_nodes()).unwrap();
    let cp = normals::point_color_gradient(&shape, &nodal).unwrap();
    let len = |g: &[f64; 3]| (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
    let gmax = cp.iter().map(len).fold(0.0, f64::max);
    let inside = |x: &[f64; 3]| (0..3).all(|k| x[k] > lo[k] + 8.0 * UM && x[k] < hi[k] - 8.0 * UM);
    let r: Vec<f64> = s
        .cloud
        .point_position
        .iter()
        .zip(&cp)
        .filter(|(x, _)| inside(x))
        .map(|(_, g)| len(g) / gmax)
        .collect();
    (
        sum / cnt as f64,
        max,
        r.iter().copied().fold(f64::INFINITY, f64::min),
        r.iter().copied().fold(0.0, f64::max),
    )
}

/// On a regular Kuhn cloud the interior color gradient is round-off (|c_p| ~ 1e-15 max |c|),
/// yet (7.8) makes it a unit normal, and the interior points within r_abs outnumber the
/// surface ones: n_refl on a flat top face tilts by tens of degrees and the Fresnel
/// reflectivity rises (the 1 µs fig. 7.2 study lost 3 pp of absorption at 2 µm edges). The
/// default relative cut-off (1e-8) zeroes exactly those normals and leaves n_refl vertical; on
/// TetGen meshes the interior gradient is discretization error of order 1e-2 (ch. 9), far above
/// the cut-off, so the default changes nothing there.
#[test]
fn regular_cloud_top_face_normals() {
    let default = RayParams::seed_defaults(R_ABS).normal_threshold;
    println!("\n  cloud        threshold  tilt of n_refl, centre 20 um (mean / max)  to 16 um (mean / max)  interior |c_p|/max (min / max)");
    for (structured, th) in [(true, 0.0), (true, default), (false, 0.0), (false, default)] {
        let (m10, x10, lo, hi) = top_face_tilt(structured, th, 10.0 * UM);
        let (m16, x16, _, _) = top_face_tilt(structured, th, 16.0 * UM);
        println!(
            "  {:<11}  {th:<9.0e}  {m10:6.2} / {x10:6.2} deg                      {m16:6.2} / {x16:6.2} deg       {lo:.1e} / {hi:.1e}",
            if structured { "Kuhn 2 um" } else { "TetGen 4 um" }
        );
        if structured {
            assert!(hi < 1e-12, "the regular cloud's interior gradient is round-off: {hi:e}");
            if th == 0.0 {
                assert!(m10 > 10.0, "round-off normals tilt n_refl: {m10}");
            } else {
                assert!(x10 < 1e-6, "cut round-off normals: n_refl vertical, max tilt {x10}");
            }
        } else {
            assert!(lo > 1e3 * default, "TetGen interior gradient {lo:e} is far above the cut-off");
        }
    }
}

/// Oblique incidence: a top-hat beam at θ = 0°, 30°, 60°, 75° onto the flat top of a regular
/// plate (100 × 40 × 8 µm, h = 2 µm, r_abs = 4 µm, beam radius 5 µm, centred) reflects once
/// and absorbs the Fresnel fraction 1 − R(θ) of (7.12) to round-off (n̂ = 2.4, μ̂ = 1). The default
/// normal cut-off keeps n_refl vertical on the top face. The direction is (sin θ, 0, −cos θ);
/// the beam's cross-section is a disc across it, so its footprint stretches by 1/cos θ along x
/// (±19 µm at 75°): on a plate as narrow as the footprint, rays land within r_abs of the side
/// faces, where n_refl tilts (a 60 µm plate with an 8 µm beam absorbed 0.6777 at 75°).
#[test]
fn oblique_incidence_absorbs_the_fresnel_fraction() {
    let m = meltpoint::geometry::mesh_box_structured(
        [-50.0 * UM, -20.0 * UM, 0.0],
        [50.0 * UM, 20.0 * UM, 8.0 * UM],
        2.0 * UM,
    )
    .unwrap();
    let ra = 4.0 * UM;
    let s = scene(vec![m], RayParams::seed_defaults(ra).normal_threshold);
    let t = targets(&s, ra);
    println!("\n  θ [deg]   absorbed   1 − R(θ)   difference [pp]   rays   reflections");
    for deg in [0.0f64, 30.0, 60.0, 75.0] {
        let th = deg.to_radians();
        let mut p = RayParams::seed_defaults(ra);
        p.direction = [th.sin(), 0.0, -th.cos()];
        p.rays_per_level = Some(200);
        let power = PowerParams { power_w: 1.0, pulse: None, off_after_s: Some(2e-6) };
        let mut tr =
            RayTracer::new(&p, beam(power, [0.0, 0.0], RadialKind::TopHat, 5.0 * UM), &t, DT).unwrap();
        let _ = run(&mut tr, &t, DT, 2e-6, false);
        let a = tr.audit();
        let tot = tr.totals();
        let f = a.absorbed_j / a.emitted_j;
        let exact = absorptance(th, 2.4, 1.0);
        println!(
            "  {deg:7.0}   {f:.5}    {exact:.5}    {:+.3}             {}   {}",
            100.0 * (f - exact),
            tot.rays_created,
            tot.reflections
        );
        assert!(a.residual_j.abs() <= 1e-12 * a.emitted_j, "audit {a:?}");
        assert_eq!(tot.reflections, tot.rays_created, "θ = {deg}°: one reflection per ray on a flat top");
        assert!((f - exact).abs() < 1e-9, "θ = {deg}°: absorbed {f}, Fresnel {exact}");
    }
}

/// Grazing incidence on TetGen plates (issue #14, item 4): a top-hat beam (radius 3 µm) at
/// θ = 0°…85° onto the top of a 200 × 40 × 8 µm TetGen plate at h = 4 and 2 µm, r_abs = 2 h,
/// absorbs 1 − R(θ) of (7.12) only as well as n_refl (7.9) is vertical: 1 − R falls 2.7 points
/// per degree at 80°. With the unit point normals of (7.8), the interior points' normals —
/// the direction of color-gradient noise, |c_p| / max 8e-3…0.46 — count as much as the
/// surface's and tilt n_refl (mean 5°, up to 14° on a 4 µm box); a reflected ray leaving at
/// 90° − θ then meets a normal tilted towards it and reflects again (reflections > rays). The
/// default weighting by |c_p| (`rays.normal_weighting = "gradient"`) lets them count in
/// proportion to their gradient. Asserted: at 80° the weighted normals are within 2 points of
/// 1 − R on the 2 µm plate and closer than the unit ones on both; the audit closes.
#[test]
fn grazing_incidence_on_tetgen_plates() {
    println!("\n  h [um]  normals    θ [deg]   absorbed   1 − R(θ)   difference [pp]   rays   reflections");
    for h in [4.0 * UM, 2.0 * UM] {
        let m = mesh_box([-100.0 * UM, -20.0 * UM, 0.0], [100.0 * UM, 20.0 * UM, 8.0 * UM], h).unwrap();
        let ra = 2.0 * h;
        let mut s = scene(vec![m], RayParams::seed_defaults(ra).normal_threshold);
        let shape = s.cloud.initial_shape_functions(&ShapeParams::default()).unwrap();
        let mut at80 = Vec::new();
        for w in [NormalWeighting::Unit, NormalWeighting::Gradient] {
            let cut = RayParams::seed_defaults(ra).normal_threshold;
            s.normals =
                weighted_point_normals(&shape, &s.cloud.point_mass, s.cloud.n_nodes(), cut, w).unwrap();
            let t = targets(&s, ra);
            for deg in [0.0f64, 30.0, 60.0, 70.0, 75.0, 80.0, 85.0] {
                let th = deg.to_radians();
                let mut p = RayParams::seed_defaults(ra);
                p.direction = [th.sin(), 0.0, -th.cos()];
                p.rays_per_level = Some(200);
                let power = PowerParams { power_w: 1.0, pulse: None, off_after_s: Some(2e-6) };
                let b = beam(power, [0.0, 0.0], RadialKind::TopHat, 3.0 * UM);
                let mut tr = RayTracer::new(&p, b, &t, DT).unwrap();
                let _ = run(&mut tr, &t, DT, 2e-6, false);
                let a = tr.audit();
                let tot = tr.totals();
                let f = a.absorbed_j / a.emitted_j;
                let exact = absorptance(th, 2.4, 1.0);
                println!(
                    "  {:5.1}  {:<9}  {deg:7.0}   {f:.5}    {exact:.5}    {:+7.3}           {}   {}",
                    h / UM,
                    format!("{w:?}"),
                    100.0 * (f - exact),
                    tot.rays_created,
                    tot.reflections
                );
                assert!(a.residual_j.abs() <= 1e-12 * a.emitted_j, "audit {a:?}");
                if deg == 80.0 {
                    at80.push(100.0 * (f - exact));
                }
            }
        }
        let (unit, weighted) = (at80[0], at80[1]);
        assert!(
            weighted.abs() < unit.abs(),
            "h = {h:e}: weighted {weighted:+.3} pp, unit {unit:+.3} pp at 80°"
        );
        if h == 2.0 * UM {
            assert!(weighted.abs() <= 2.0, "2 µm plate at 80°: {weighted:+.3} pp from 1 − R");
        }
    }
}
