//! Heat conduction on meshfree clouds against analytic solutions (library level, explicit).
//! Tables print with `--nocapture`; the figures are quoted in the issue notes.

mod common;
use common::erf;
use meltpoint::diagnostics::stages::Stages;
use meltpoint::scene::parse;
use meltpoint::setup::build;
use meltpoint::solver::driver::ThermalRun;

#[allow(clippy::too_many_arguments)]
fn bar_scene(
    lx: f64,
    lz: f64,
    h: f64,
    structured: bool,
    jitter: f64,
    fixed: &str,
    dt: f64,
    end: f64,
) -> String {
    format!(
        r#"
[geometry]
edge_length_m = {h:e}
[[geometry.box]]
name = "bar"
min_m = [0.0, 0.0, 0.0]
max_m = [{lx:e}, {lx:e}, {lz:e}]
structured = {structured}
jitter = {jitter}
[material]
initial_temperature_K = 300.0
[material.constant]
density_kg_m3 = 8000.0
conductivity_W_mK = 20.0
heat_capacity_J_kgK = 500.0
{fixed}
[time]
end_s = {end:e}
dt_s = {dt:e}
[solver]
seed = 7
"#
    )
}

const KAPPA: f64 = 20.0 / (8000.0 * 500.0);

/// Run a scene to its end explicitly; returns node positions, node temperatures, point
/// positions, point temperatures, point volumes, the explicit step bound (half the Gershgorin
/// bound with the default, flux-corrected conduction) and the energy error.
#[allow(clippy::type_complexity)]
fn run(
    text: &str,
    init: Option<&dyn Fn([f64; 3]) -> f64>,
) -> (Vec<[f64; 3]>, Vec<f64>, Vec<[f64; 3]>, Vec<f64>, Vec<f64>, f64, f64) {
    run_with(text, &[], init)
}

/// [`run`] with `--set`-style overrides (`physics.conduction="galerkin"`).
#[allow(clippy::type_complexity)]
fn run_with(
    text: &str,
    set: &[&str],
    init: Option<&dyn Fn([f64; 3]) -> f64>,
) -> (Vec<[f64; 3]>, Vec<f64>, Vec<[f64; 3]>, Vec<f64>, Vec<f64>, f64, f64) {
    let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    let sc = parse(text, &set).expect("scene").scene;
    let p = std::sync::Arc::new(build(&sc, std::path::Path::new(".")).expect("build"));
    let mut r = ThermalRun::new(&sc, p.clone()).expect("run");
    if let Some(f) = init {
        r.set_temperature(f);
    }
    let mut st = Stages::new();
    while r.state.step < r.total_steps() {
        r.step(None, &mut st).expect("step");
    }
    (
        p.cloud.node_position.clone(),
        r.state.theta.clone(),
        p.cloud.point_position.clone(),
        r.point_temperatures().to_vec(),
        p.cloud.point_volume.clone(),
        r.stability.step_dt,
        r.state.energy.relative_error(),
    )
}

#[test]
fn erf_is_accurate() {
    assert!((erf(0.5) - 0.520_499_877_813_046_5).abs() < 1e-15);
    assert!((erf(1.5) - 0.966_105_146_475_310_7).abs() < 1e-15);
    assert!((erf(3.0) - 0.999_977_909_503_001_4).abs() < 1e-15);
}

/// Semi-infinite body with a fixed surface temperature: θ = θs + (θ0 − θs) erf(d / 2√(κt)).
/// `form` is `physics.conduction`; both forms step at half the Gershgorin bound (0.95 of the
/// limited form's step bound), so their time errors match.
fn erf_error(h: f64, form: &str, end: f64) -> (f64, f64, f64) {
    let lz = 100e-6;
    let fixed = "[[boundary.fixed]]\nbody = \"bar\"\nface = \"z+\"\ntemperature_K = 1300.0\n";
    let set = format!("physics.conduction=\"{form}\"");
    // Probe the explicit bound first (with a tiny end time), then run at half the Gershgorin bound.
    let probe = bar_scene(4.0 * h, lz, h, true, 0.0, fixed, 1e-12, 1e-12);
    let bound = run_with(&probe, &[&set], None).5;
    let dt = if form == "limited" { 0.95 * bound } else { 0.5 * bound };
    let steps = (end / dt).ceil();
    let dt = end / steps;
    let text = bar_scene(4.0 * h, lz, h, true, 0.0, fixed, dt, end);
    let (x, th, _, _, _, _, eerr) = run_with(&text, &[&set], None);
    let s = 2.0 * (KAPPA * end).sqrt();
    let (mut num, mut den) = (0.0, 0.0);
    for (xi, t) in x.iter().zip(&th) {
        let exact = 1300.0 + (300.0 - 1300.0) * erf((lz - xi[2]) / s);
        num += (t - exact).powi(2);
        den += (300.0f64 - 1300.0).powi(2);
    }
    ((num / den).sqrt(), dt, eerr)
}

#[test]
fn transient_conduction_converges_to_the_erf_solution_in_h() {
    let end = 2e-5;
    println!("erf bar (regular Kuhn cloud, explicit at half the Gershgorin bound), t = {end:e} s");
    println!(
        "{:>10} {:>12} {:>12} {:>8} {:>12} {:>8}",
        "h [m]", "dt [s]", "Galerkin", "order", "limited", "order"
    );
    let mut prev: Option<(f64, f64, f64)> = None;
    let (mut orders, mut limited_orders, mut finest) = (Vec::new(), Vec::new(), (0.0, 0.0));
    for h in [5e-6, 2.5e-6, 1.25e-6] {
        let (e, dt, _) = erf_error(h, "galerkin", end);
        let (el, _, _) = erf_error(h, "limited", end);
        let order = prev.map(|(h0, e0, _)| (e0 / e).ln() / (h0 / h).ln());
        let lorder = prev.map(|(h0, _, l0)| (l0 / el).ln() / (h0 / h).ln());
        let f = |o: Option<f64>| o.map(|o| format!("{o:.2}")).unwrap_or_default();
        println!("{h:>10.3e} {dt:>12.3e} {e:>12.4e} {:>8} {el:>12.4e} {:>8}", f(order), f(lorder));
        orders.extend(order);
        limited_orders.extend(lorder);
        prev = Some((h, e, el));
        finest = (e, el);
    }
    assert!(finest.0 < 0.02, "finest error too large");
    assert!(orders.iter().all(|&o| o > 0.8), "spatial order below 0.8: {orders:?}");
    // The solution is smooth away from t = 0: the limiter must not lower the order.
    for (g, l) in orders.iter().zip(&limited_orders) {
        assert!(
            *l > g - 0.1,
            "limited order {l:.3} below Galerkin's {g:.3}: {limited_orders:?} vs {orders:?}"
        );
    }
    assert!(finest.1 < 1.1 * finest.0, "limited error {:.3e} vs Galerkin {:.3e}", finest.1, finest.0);
}

#[test]
fn transient_conduction_is_first_order_in_dt() {
    // Fixed h; the time error is measured against a run with a 16 times shorter step.
    let h = 2.5e-6;
    let end = 1e-5;
    let lz = 100e-6;
    let fixed = "[[boundary.fixed]]\nbody = \"bar\"\nface = \"z+\"\ntemperature_K = 1300.0\n";
    let bound = run(&bar_scene(4.0 * h, lz, h, true, 0.0, fixed, 1e-12, 1e-12), None).5;
    let base = end / (end / (0.8 * bound)).ceil();
    let sol = |dt: f64| run(&bar_scene(4.0 * h, lz, h, true, 0.0, fixed, dt, end), None).1;
    let reference = sol(base / 16.0);
    // Richardson-style: differences of successive halvings, e_k = ‖θ(dt/2^k) − θ(dt/2^(k+1))‖,
    // shrink by 2^p; the dt/16 run is also reported as the reference error.
    let sols: Vec<Vec<f64>> = [1.0, 2.0, 4.0, 8.0].iter().map(|k| sol(base / k)).collect();
    println!("erf bar, h = {h:e} m, forward Euler: successive-halving differences");
    println!("{:>12} {:>14} {:>14} {:>8}", "dt [s]", "max|θ-θ_ref|", "max|θ_k-θ_k+1|", "order");
    let diff = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    let mut orders = Vec::new();
    for k in 0..3 {
        let d = diff(&sols[k], &sols[k + 1]);
        let o = (k < 2).then(|| (d / diff(&sols[k + 1], &sols[k + 2])).ln() / 2f64.ln());
        let dt = base / 2f64.powi(k as i32);
        println!(
            "{dt:>12.3e} {:>14.4e} {d:>14.4e} {:>8}",
            diff(&sols[k], &reference),
            o.map(|o| format!("{o:.3}")).unwrap_or_default()
        );
        if let Some(o) = o {
            orders.push(o);
        }
    }
    assert!(orders.iter().all(|&o| (o - 1.0).abs() < 0.3), "forward Euler order not 1 ± 0.3: {orders:?}");
}

/// §9.3: a linear profile between two fixed faces is the exact steady state; the relative
/// error (9.14) after one diffusion time shows OTM's violation of the integration constraint.
/// `form` is `physics.conduction`; each form steps at 0.9 of its explicit step bound.
fn constant_gradient_error(h: f64, jitter: f64, form: &str) -> f64 {
    let lz = 50e-6;
    let fixed = "[[boundary.fixed]]\nbody = \"bar\"\nface = \"z-\"\ntemperature_K = 2000.0\n\
                 [[boundary.fixed]]\nbody = \"bar\"\nface = \"z+\"\ntemperature_K = 300.0\n";
    let set = format!("physics.conduction=\"{form}\"");
    let bound = run_with(&bar_scene(4.0 * h, lz, h, true, jitter, fixed, 1e-13, 1e-13), &[&set], None).5;
    let end = 0.2 * lz * lz / KAPPA;
    let dt = end / (end / (0.9 * bound)).ceil();
    let lin = move |x: [f64; 3]| 2000.0 + (300.0 - 2000.0) * x[2] / lz;
    let (_, _, xp, thp, vp, _, _) =
        run_with(&bar_scene(4.0 * h, lz, h, true, jitter, fixed, dt, end), &[&set], Some(&lin));
    let (mut num, mut den) = (0.0, 0.0);
    for ((x, t), v) in xp.iter().zip(&thp).zip(&vp) {
        num += (t - lin(*x)).powi(2) * v;
        den += lin(*x).powi(2) * v;
    }
    (num / den).sqrt()
}

#[test]
fn constant_gradient_error_9_14_on_regular_and_irregular_bars() {
    println!("constant gradient (§9.3, fig. 9.6): relative error (9.14) after 0.2 L²/κ");
    println!(
        "{:>10} {:>14} {:>14} {:>14} {:>14}",
        "h [m]", "regular", "irregular 30%", "reg. limited", "irr. limited"
    );
    let (mut reg, mut irr, mut lreg, mut lirr) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for h in [10e-6, 5e-6, 2.5e-6] {
        let r = constant_gradient_error(h, 0.0, "galerkin");
        let i = constant_gradient_error(h, 0.3, "galerkin");
        let lr = constant_gradient_error(h, 0.0, "limited");
        let li = constant_gradient_error(h, 0.3, "limited");
        println!("{h:>10.3e} {r:>14.4e} {i:>14.4e} {lr:>14.4e} {li:>14.4e}");
        reg.push(r);
        irr.push(i);
        lreg.push(lr);
        lirr.push(li);
    }
    // Both stay small; the irregular error is larger and falls with refinement (fig. 9.6).
    assert!(reg.iter().all(|&e| e < 5e-3), "{reg:?}");
    assert!(irr.iter().all(|&e| e < 5e-2), "{irr:?}");
    assert!(irr[2] < irr[0], "irregular error does not fall with refinement: {irr:?}");
    // The limiter keeps the same bounds and the same trend.
    assert!(lreg.iter().all(|&e| e < 5e-3), "{lreg:?}");
    assert!(lirr.iter().all(|&e| e < 5e-2), "{lirr:?}");
    assert!(lirr[2] < lirr[0], "limited irregular error does not fall with refinement: {lirr:?}");
}

/// Runs a held bar scene `text` (with placeholders `end_s = 1e-13`, `dt_s = 1e-13`) for 3
/// diffusion times of its length at 0.9 of its explicit step bound (steady to < 1e-4);
/// returns the problem and the final nodal temperatures.
fn steady_bar(
    text: &str,
    set: &[String],
    length: f64,
) -> (std::sync::Arc<meltpoint::setup::Problem>, Vec<f64>) {
    let sc = parse(text, set).unwrap().scene;
    let p = std::sync::Arc::new(build(&sc, std::path::Path::new(".")).unwrap());
    let bound = ThermalRun::new(&sc, p.clone()).unwrap().stability.step_dt;
    let end = 3.0 * length.powi(2) / KAPPA;
    let dt = end / (end / (0.9 * bound)).ceil();
    let timed = text
        .replace("end_s = 1e-13", &format!("end_s = {end:e}"))
        .replace("dt_s = 1e-13", &format!("dt_s = {dt:e}"));
    let sc = parse(&timed, set).unwrap().scene;
    let mut r = ThermalRun::new(&sc, p.clone()).unwrap();
    let mut st = Stages::new();
    while r.state.step < r.total_steps() {
        r.step(None, &mut st).unwrap();
    }
    (p, r.state.theta.clone())
}

/// Least-squares line θ = a + g z through `(z, θ)` pairs: `(a, g)`.
fn line_fit(zt: impl Iterator<Item = (f64, f64)>) -> (f64, f64) {
    let (mut n, mut sz, mut st, mut szz, mut szt) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (z, t) in zt {
        n += 1.0;
        sz += z;
        st += t;
        szz += z * z;
        szt += z * t;
    }
    let g = (n * szt - sz * st) / (n * szz - sz * sz);
    ((st - g * sz) / n, g)
}

/// Steady conduction through two separately meshed cubes stacked in z (the meshfree search
/// couples them): the temperature jump at the interface and the bulk gradient give the
/// effective contact conductance h_c = k·g / Δθ_c the discretization creates. `form` is
/// `physics.conduction`; the run steps at 0.9 of that form's explicit step bound.
fn contact_conductance(h: f64, alpha_ext: f64, form: &str) -> (f64, f64, f64, f64, usize) {
    let l: f64 = 40e-6;
    let text = format!(
        r#"
[geometry]
edge_length_m = {h:e}
[[geometry.box]]
name = "a"
min_m = [0.0, 0.0, 0.0]
max_m = [{l:e}, {l:e}, {l:e}]
[[geometry.box]]
name = "b"
min_m = [0.0, 0.0, {l:e}]
max_m = [{l:e}, {l:e}, {l2:e}]
[discretization]
alpha_ext = {alpha_ext}
[material]
initial_temperature_K = 300.0
[material.constant]
density_kg_m3 = 8000.0
conductivity_W_mK = 20.0
heat_capacity_J_kgK = 500.0
[[boundary.fixed]]
body = "a"
face = "z-"
temperature_K = 300.0
[[boundary.fixed]]
body = "b"
face = "z+"
temperature_K = 1300.0
[time]
end_s = 1e-13
dt_s = 1e-13
"#,
        l2 = 2.0 * l
    );
    let set = [format!("physics.conduction=\"{form}\"")];
    let (p, theta) = steady_bar(&text, &set, 2.0 * l);
    // Least-squares line θ = a + g z over each body's nodes away from the interface and faces.
    let fit = |body: u32| {
        line_fit(p.cloud.node_position.iter().zip(&theta).zip(&p.cloud.node_body).filter_map(
            |((x, &t), b)| {
                let z = x[2] - body as f64 * l;
                (*b == body && z > 0.15 * l && z < 0.85 * l).then_some((x[2], t))
            },
        ))
    };
    let (aa, ga) = fit(0);
    let (ab, gb) = fit(1);
    let jump = (ab + gb * l) - (aa + ga * l);
    let g = 0.5 * (ga + gb);
    let coupled = (0..p.shape.n_points())
        .filter(|&q| {
            let body = p.cloud.point_body[q];
            p.shape.supports.of(q).iter().any(|&i| p.cloud.node_body[i as usize] != body)
        })
        .count();
    (20.0 * g / jump, jump, ga, gb, coupled)
}

/// Steady conduction through one conforming 40 × 40 × 80 µm box (the union of the two cubes
/// of [`contact_conductance`], one TetGen mesh, the same faces held): the mean gradient over
/// the middle 70 % of its height, against the exact 1000 K / 80 µm = 1.25e7 K/m.
fn conforming_gradient(h: f64) -> f64 {
    let l: f64 = 40e-6;
    let text = format!(
        r#"
[geometry]
edge_length_m = {h:e}
[[geometry.box]]
name = "a"
min_m = [0.0, 0.0, 0.0]
max_m = [{l:e}, {l:e}, {l2:e}]
[material]
initial_temperature_K = 300.0
[material.constant]
density_kg_m3 = 8000.0
conductivity_W_mK = 20.0
heat_capacity_J_kgK = 500.0
[[boundary.fixed]]
body = "a"
face = "z-"
temperature_K = 300.0
[[boundary.fixed]]
body = "a"
face = "z+"
temperature_K = 1300.0
[time]
end_s = 1e-13
dt_s = 1e-13
"#,
        l2 = 2.0 * l
    );
    let set = ["physics.conduction=\"galerkin\"".to_string()];
    let (p, theta) = steady_bar(&text, &set, 2.0 * l);
    let middle = |z: f64| z > 0.15 * 2.0 * l && z < 0.85 * 2.0 * l;
    line_fit(p.cloud.node_position.iter().zip(&theta).filter(|(x, _)| middle(x[2])).map(|(x, &t)| (x[2], t)))
        .1
}

/// Issue #14, item 3: what a user gets where separately meshed bodies touch. No contact
/// term: heat crosses through the supports that reach across, which acts as a contact
/// conductance h_c (measured above). Against one conforming mesh of the union, the heat flow
/// through the stacked cubes is lower by the resistance 1/h_c in series with 2L/k.
#[test]
fn stacked_cubes_against_one_conforming_box() {
    println!("steady heat flux k·g, stacked cubes (Galerkin, alpha_ext = 2) against one conforming box");
    println!("{:>9} {:>14} {:>14} {:>14} {:>8}", "h [m]", "g exact", "g conforming", "g stacked", "ratio");
    let exact = 1000.0 / 80e-6;
    let mut ratios = Vec::new();
    for h in [10e-6, 8e-6, 5e-6] {
        let gc = conforming_gradient(h);
        let (_, _, ga, gb, _) = contact_conductance(h, 2.0, "galerkin");
        let gs = 0.5 * (ga + gb);
        println!("{h:>9.1e} {exact:>14.4e} {gc:>14.4e} {gs:>14.4e} {:>8.4}", gs / gc);
        ratios.push((gc / exact, gs / gc));
    }
    // Measured: conforming/exact 1.0117, 0.9989, 1.0006; stacked/conforming 1.0048, 1.0048,
    // 0.9894 at 10, 8, 5 µm. OTM's steady linear field is not exact on TetGen clouds (the
    // integration constraint, ch. 9) but converges; the stacked contact conducts like the
    // conforming mesh to about 1 % — a perfect contact, not a resistance.
    for (i, &(c, r)) in ratios.iter().enumerate() {
        assert!((c - 1.0).abs() < 0.02, "conforming box: g / exact = {c} ({ratios:?})");
        assert!((r - 1.0).abs() < 0.02, "stacked / conforming = {r} ({ratios:?})");
        if i > 0 {
            assert!((c - 1.0).abs() < 0.005, "conforming box converges: {ratios:?}");
        }
    }
}

#[test]
fn contact_conductance_of_separately_meshed_bodies_versus_alpha_ext_and_h() {
    println!("two separately meshed 40 µm cubes stacked in z, 1000 K across, k = 20 W/(m K): steady state");
    println!(
        "{:>9} {:>9} {:>12} {:>12} {:>10} {:>14} {:>8}",
        "h [m]", "alpha_ext", "g_a [K/m]", "g_b [K/m]", "jump [K]", "h_c [W/m²K]", "coupled"
    );
    let mut all = Vec::new();
    let mut galerkin_flux = std::collections::BTreeMap::new();
    for h in [8e-6, 5e-6] {
        for a in [1.5, 2.0, 3.0] {
            let (hc, jump, ga, gb, coupled) = contact_conductance(h, a, "galerkin");
            println!("{h:>9.1e} {a:>9.2} {ga:>12.4e} {gb:>12.4e} {jump:>10.2} {hc:>14.3e} {coupled:>8}");
            all.push((ga, gb, coupled));
            galerkin_flux.insert((h.to_bits(), a.to_bits()), 0.5 * (ga + gb));
        }
    }
    // The flux-corrected conduction (the default) at the default alpha_ext: the heat flow
    // through the contact, k·(g_a + g_b)/2, against Galerkin's.
    println!("limited conduction, alpha_ext = 2: heat flux through the contact against Galerkin's");
    // (At 5e-6 m the ratio is 1.0000 as well, measured once; left out for the suite's time.)
    let mut ratios = Vec::new();
    {
        let h = 8e-6;
        let (hc, jump, ga, gb, coupled) = contact_conductance(h, 2.0, "limited");
        let ratio = 0.5 * (ga + gb) / galerkin_flux[&(h.to_bits(), 2f64.to_bits())];
        println!(
            "{h:>9.1e} {:>9.2} {ga:>12.4e} {gb:>12.4e} {jump:>10.2} {hc:>14.3e} {coupled:>8}  flux / Galerkin's {ratio:.4}",
            2.0
        );
        all.push((ga, gb, coupled));
        ratios.push(ratio);
    }
    // Heat crosses the contact: both bodies carry a gradient of the same sign and similar size
    // (flux continuity), and points of one body have nodes of the other in their supports.
    for &(ga, gb, c) in &all {
        assert!(ga > 0.0 && gb > 0.0 && c > 0, "{all:?}");
        assert!((ga / gb - 1.0).abs() < 0.25, "flux not continuous across the contact: {all:?}");
    }
    // At the steady state the limiter leaves the contact's heat flow where Galerkin puts it
    // (measured 0.9999 at 8 µm and 1.0000 at 5 µm).
    assert!(ratios.iter().all(|r| (r - 1.0).abs() < 0.02), "limited / Galerkin contact flux: {ratios:?}");
}

/// The explicit step reuses the point fields gathered at the same θ (the run's QoIs after a
/// step): with fields gathered at another θ beforehand, or at the step's own θ, the step gives
/// bit for bit the θ of a system that gathers afresh, and a stale gather would show.
#[test]
fn explicit_step_with_reused_point_fields_is_bitwise_a_fresh_one() {
    use meltpoint::scene::CapacityForm;
    use meltpoint::solver::thermal::ThermalSystem;
    let text = bar_scene(20e-6, 40e-6, 5e-6, true, 0.0, "", 1e-9, 1e-9);
    let sc = parse(&text, &[]).unwrap().scene;
    let p = std::sync::Arc::new(build(&sc, std::path::Path::new(".")).unwrap());
    let dist = meltpoint::parallel::Decomposition::serial(&p);
    let nn = p.cloud.n_nodes();
    let theta0: Vec<f64> =
        p.cloud.node_position.iter().map(|x| 300.0 + 1e7 * x[2] + 1e11 * x[0] * x[0]).collect();
    let step = |sys: &mut ThermalSystem, theta: &mut Vec<f64>| {
        for _ in 0..3 {
            sys.explicit_step(theta, 1e-9, &[], 0.0, CapacityForm::Enthalpy, &dist).unwrap();
        }
    };
    let mut fresh = theta0.clone();
    step(&mut ThermalSystem::new(p.clone(), nn, false, false, false), &mut fresh);
    // Fields gathered at another θ first: the step must not take them.
    let mut sys = ThermalSystem::new(p.clone(), nn, false, false, false);
    // Scaled, so that its gradients (not only its level) differ.
    let other: Vec<f64> = theta0.iter().map(|t| 1.5 * t).collect();
    let (tp, _) = sys.point_fields_at(&other);
    assert!(tp.iter().all(|&t| t > 340.0), "fields at the other θ");
    let mut stale = theta0.clone();
    step(&mut sys, &mut stale);
    // Fields gathered at the step's θ: taken as they are.
    let mut sys = ThermalSystem::new(p.clone(), nn, false, false, false);
    sys.point_fields_at(&theta0);
    let mut reused = theta0.clone();
    step(&mut sys, &mut reused);
    let moved = fresh.iter().zip(&theta0).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(moved > 1e-3, "the steps change θ ({moved:e} K)");
    for (what, th) in [("other θ first", &stale), ("same θ first", &reused)] {
        let same = th.iter().zip(&fresh).all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "{what}: θ differs from the fresh system's");
    }
}

/// The explicit Galerkin step takes its conduction entries in the pass that gathers θ_p and
/// ∇θ_p for the QoIs (`point_fields_conduction_then`): on a jittered SS316L cloud
/// (temperature-dependent k) at a non-uniform θ, its fields and entries are bitwise those of
/// the separate passes (`point_fields`, then `Conduction` on zeroed entries), and the chunk
/// visitor sees every point once, in order.
#[test]
fn conduction_taken_with_the_fields_is_bitwise_the_separate_passes() {
    use meltpoint::physics::terms::{Conduction, PointFields, ThermalTerm};
    use meltpoint::physics::thermal::{for_each_chunk_entries, point_fields, point_fields_conduction_then};
    let text = bar_scene(40e-6, 40e-6, 4e-6, false, 0.2, "", 1e-9, 1e-9).replace(
        "[material.constant]\ndensity_kg_m3 = 8000.0\nconductivity_W_mK = 20.0\nheat_capacity_J_kgK = 500.0\n",
        "library = \"ss316l\"\n",
    );
    let sc = parse(&text, &[]).expect("scene").scene;
    let p = build(&sc, std::path::Path::new(".")).expect("build");
    assert!(!p.material.is_constant(), "the test needs k(θ)");
    let (sf, np, nn) = (&p.shape, p.cloud.n_points(), p.cloud.n_nodes());
    assert!(np > 2 * meltpoint::physics::thermal::CHUNK, "{np} points: several chunks");
    let theta: Vec<f64> = p
        .cloud
        .node_position
        .iter()
        .map(|x| 300.0 + 2e8 * x[0] + 1e13 * x[1] * x[2] + 50.0 * (x[2] * 1e5).sin())
        .collect();
    assert_eq!(theta.len(), nn);
    let (mut tp, mut gp) = (vec![0.0; np], vec![[0.0; 3]; np]);
    point_fields(sf, &theta, &mut tp, &mut gp);
    let mut cond = Conduction::new(p.material.clone(), np);
    let power = vec![0.0; np];
    let f = PointFields { sf, volume: &p.cloud.point_volume, theta_p: &tp, grad_p: &gp, power_p: &power };
    cond.prepare(&f);
    let mut want = vec![f64::NAN; sf.n.len()];
    for_each_chunk_entries(sf, &mut want, |points, o| {
        o.iter_mut().for_each(|v| *v = 0.0);
        cond.add_point_rates(points, &f, o);
    });
    let (mut tp2, mut gp2) = (vec![f64::NAN; np], vec![[f64::NAN; 3]; np]);
    let mut got = vec![f64::NAN; sf.n.len()];
    let m = &p.material;
    let seen = point_fields_conduction_then(
        sf,
        &theta,
        &p.cloud.point_volume,
        |t| m.conductivity(t),
        &mut tp2,
        &mut gp2,
        &mut got,
        |r, t, g| (r.clone(), t.iter().sum::<f64>(), g.len()),
    );
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&tp2), bits(&tp));
    assert_eq!(
        gp2.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>(),
        gp.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>()
    );
    assert_eq!(bits(&got), bits(&want));
    assert!(want.iter().any(|&v| v != 0.0), "a field with conduction");
    let mut next = 0;
    for (r, sum, n) in seen {
        assert_eq!((r.start, n), (next, r.len()));
        assert_eq!(sum.to_bits(), tp[r.clone()].iter().sum::<f64>().to_bits());
        next = r.end;
    }
    assert_eq!(next, np);
}
