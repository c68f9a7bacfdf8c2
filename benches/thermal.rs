//! Explicit thermal throughput: point-updates per second and bytes per point on a ≥ 1e5-point
//! cloud (a regular Kuhn-split box, SS316L, uniform heating). Prints medians of repeated runs.
//!
//! Then the implicit step on `jobs/scenes/two-particles-ci.toml` (powder on a plate, Gusarov
//! source, GMRES + PETSc's default preconditioner): milliseconds per step and per Newton
//! iteration (the tangent assembly plus one KSP solve).
//!
//! Both for the Galerkin conduction and the flux-corrected one (`physics.conduction`, the
//! default "limited"): the limiter's cost per explicit step and per Newton iteration, as ratios.
//!
//! `cargo bench --bench thermal` (MELTPOINT_BENCH_CELLS=n sets n³·6 points; default 26 → 105 456;
//! MELTPOINT_BENCH_IMPLICIT_STEPS sets the implicit steps per repetition, default 20; 0 skips them).
//!
//! Last, the implicit step of the linear peer problem (`peer-halfspace-ci.toml`, constant
//! properties) against one KSP solve of its tangent, per KSP/PC pair ([`implicit_linear`]).
//!
//! `MELTPOINT_BENCH_PART=explicit` runs the explicit rows only (every step and observed at a
//! QoI cadence), `=kernels` the Galerkin passes one by one, `=implicit-linear` the last table only; there `MELTPOINT_BENCH_QOI_EVERY`
//! (default 10) sets `output.qoi_every_steps`, `MELTPOINT_BENCH_LINEAR_CASES=n` keeps the
//! first n rows and `MELTPOINT_BENCH_INLINE=1` runs on one thread with the loops inline.

use std::time::Instant;

use meltpoint::diagnostics::stages::Stages;
use meltpoint::scene::parse;
use meltpoint::setup::build;
use meltpoint::solver::driver::ThermalRun;

/// The two conduction operators, Galerkin first.
const FORMS: [&str; 2] = ["galerkin", "limited"];

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    // MELTPOINT_BENCH_PART = "explicit" (the explicit rows only) or "implicit-linear" (the last
    // table only); unset: everything.
    let part = std::env::var("MELTPOINT_BENCH_PART").unwrap_or_default();
    if part == "implicit-linear" {
        meltpoint_io::select_mpi_io_component();
        let universe = mpi::initialize().expect("MPI");
        let petsc = meltpoint::petsc::Petsc::init(&universe.world(), &[]).expect("PETSc");
        if std::env::var("MELTPOINT_BENCH_INLINE").is_ok_and(|v| v == "1") {
            // One thread, and the run on it (its parallel loops inline, no wake-ups of
            // another thread, which on a loaded machine cost more than the loops).
            let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
            println!("  (MELTPOINT_BENCH_INLINE=1: one thread, the loops run inline on it)");
            pool.install(|| implicit_linear(&petsc));
        } else {
            implicit_linear(&petsc);
        }
        return;
    }
    let n: usize = std::env::var("MELTPOINT_BENCH_CELLS").ok().and_then(|s| s.parse().ok()).unwrap_or(26);
    let h = 2e-6;
    let l = n as f64 * h;
    let steps = 20;
    let text = format!(
        r#"
[geometry]
edge_length_m = {h:e}
[[geometry.box]]
name = "box"
min_m = [0.0, 0.0, 0.0]
max_m = [{l:e}, {l:e}, {l:e}]
structured = true
[material]
library = "ss316l"
[heating]
power_W = 10.0
[time]
end_s = 1e-6
dt_s = 1e-9
"#
    );
    let sc = parse(&text, &[]).expect("scene").scene;
    let t = Instant::now();
    let p = std::sync::Arc::new(build(&sc, std::path::Path::new(".")).expect("build"));
    let setup_s = t.elapsed().as_secs_f64();
    let np = p.cloud.n_points();
    let nn = p.cloud.n_nodes();
    let entries = p.shape.n.len();
    println!("thermal bench: {nn} nodes, {np} points, {:.2} support entries/point, setup {setup_s:.2} s, rayon threads {}",
        entries as f64 / np as f64, rayon::current_num_threads());
    let triad = stream_triad();
    println!(
        "  STREAM triad a = b + s c (3 × {} MB, {} threads, best of {TRIAD_REPS}): {:.2} GB/s",
        TRIAD_LEN * 8 / 1_000_000,
        rayon::current_num_threads(),
        triad / 1e9
    );
    if part == "kernels" {
        kernels(&p);
        return;
    }
    let mut per_form = Vec::new();
    for form in FORMS {
        let sc = parse(&text, &[format!("physics.conduction=\"{form}\"")]).expect("scene").scene;
        let (mut rates, mut updates_only, mut every_parts) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..5 {
            let mut run = ThermalRun::new(&sc, p.clone()).expect("run");
            let mut st = Stages::new();
            let t = Instant::now();
            for _ in 0..steps {
                run.step(None, &mut st).expect("step");
            }
            rates.push(t.elapsed().as_secs_f64() / steps as f64);
            updates_only.push(st.seconds("explicit_update") / steps as f64);
            every_parts.push(st);
        }
        let fastest = rates.iter().copied().fold(f64::INFINITY, f64::min);
        let per_step = median(rates);
        per_form.push(per_step);
        let updates = np as f64 / per_step;
        println!("  {form}: explicit step (median of 5 × {steps}): {:.3} ms, point-updates per second {updates:.3e}", per_step * 1e3);
        println!("  {form}: fastest repetition {:.3} ms per step", fastest * 1e3);
        println!(
            "  {form}: of which the update (rates and nodal update, stage explicit_update) {:.3} ms; sources, audit and QoIs {:.3} ms",
            median(updates_only.clone()) * 1e3,
            (per_step - median(updates_only)) * 1e3
        );
        print_parts(&every_parts, steps);
        if form == "galerkin" {
            galerkin_figures(&p, per_step, triad);
            // The same steps observed at a QoI cadence (`ThermalRun::step_at_cadence`): running
            // extremes and integrals every step, stored energy and the current pool every
            // `output.qoi_every_steps` (here once per repetition of 20 steps).
            let every = format!("output.qoi_every_steps={steps}");
            let sc = parse(&text, &[format!("physics.conduction=\"{form}\""), every]).expect("scene").scene;
            let mut rates = Vec::new();
            let mut parts = Vec::new();
            for _ in 0..5 {
                let mut run = ThermalRun::new(&sc, p.clone()).expect("run");
                let mut st = Stages::new();
                let t = Instant::now();
                for _ in 0..steps {
                    run.step_at_cadence(None, &mut st).expect("step");
                }
                rates.push(t.elapsed().as_secs_f64() / steps as f64);
                parts.push(st);
            }
            let at_cadence = median(rates);
            print_parts(&parts, steps);
            println!(
                "  {form}: explicit step observed every {steps} steps (median of 5 × {steps}): {:.3} ms ({:.2} of the every-step figure), point-updates per second {:.3e}",
                at_cadence * 1e3,
                at_cadence / per_step,
                np as f64 / at_cadence
            );
            galerkin_figures(&p, at_cadence, triad);
        }
    }
    println!("  limiter cost per explicit step: limited / galerkin = {:.2}", per_form[1] / per_form[0]);
    if part == "explicit" {
        return;
    }
    kernels(&p);
    stable_step(&p);
    implicit();
}

/// The explicit step's stages (sources, the update, the halo exchanges, the diagnostics),
/// milliseconds per step, medians over the repetitions.
fn print_parts(parts: &[Stages], steps: usize) {
    let row: Vec<String> = ["sources", "explicit_update", "halo_exchange", "diagnostics"]
        .iter()
        .map(|s| {
            format!("{s} {:.3}", median(parts.iter().map(|p| p.seconds(s) / steps as f64 * 1e3).collect()))
        })
        .collect();
    println!("    stages, ms per step: {}", row.join(", "));
}

/// Elements per triad array: 3 × 512 MB, three times this machine's 480 MB last-level cache.
const TRIAD_LEN: usize = 1 << 26;
/// Triad repetitions; the best is kept (STREAM's convention).
const TRIAD_REPS: usize = 10;

/// STREAM's triad a[i] = b[i] + s c[i] on the rayon pool (the bench's threads): bytes moved
/// (24 per element, STREAM's count without write-allocate) per second, best of [`TRIAD_REPS`].
fn stream_triad() -> f64 {
    use rayon::prelude::*;
    let (mut a, b, c) = (vec![0.0f64; TRIAD_LEN], vec![1.0f64; TRIAD_LEN], vec![2.0f64; TRIAD_LEN]);
    let s = 3.0;
    let mut best = f64::INFINITY;
    for _ in 0..TRIAD_REPS {
        let t = Instant::now();
        a.par_chunks_mut(1 << 16).zip(b.par_chunks(1 << 16)).zip(c.par_chunks(1 << 16)).for_each(
            |((a, b), c)| {
                for ((a, b), c) in a.iter_mut().zip(b).zip(c) {
                    *a = b + s * c;
                }
            },
        );
        best = best.min(t.elapsed().as_secs_f64());
    }
    assert!(a.iter().all(|&v| v == 7.0), "triad result");
    24.0 * TRIAD_LEN as f64 / best
}

/// Bytes the Galerkin explicit step streams, counted from its arrays (each array read or
/// written once per pass that walks it; the nodal θ gather and the per-chunk entry scratch
/// are counted as memory traffic although they mostly hit cache): per support entry, per
/// point and per node. The conduction entries are taken in the pass that gathers θ_p and ∇θ_p
/// for the QoIs (`ThermalSystem::gather_conduction_ahead`), so ∇N is read once per step.
fn step_bytes(entries: f64, np: f64, nn: f64) -> (f64, [f64; 3]) {
    // Per entry, fields and conduction pass: N (8) + ∇N (24) + node index (4) + θ gather (8)
    // + entry write (8); rates pass: the source N (8), entry read and write (16); nodal
    // gather: influence index (4) + value (8).
    let per_entry = 8.0 + 24.0 + 4.0 + 8.0 + 8.0 + 8.0 + 16.0 + 4.0 + 8.0;
    // Per point: support offset (8); θ_p, ∇θ_p written (32); v_p for conduction (8); the
    // source power (8); QoIs: θ_p, z_p, v_p (24), θ_p again for the point extremes (8), pool:
    // position and θ_p (32).
    let per_point = 8.0 + 32.0 + 8.0 + 8.0 + 24.0 + 8.0 + 32.0;
    // Per node: the point-field key compared and copied (24); gather offset and rate (16);
    // update: m, fixed flag, rate, θ read and written (33); stored energy: m, θ, scratch
    // written and summed (32); QoIs: θ for the extremes and the count below θ0 (16).
    let per_node = 24.0 + 16.0 + 33.0 + 32.0 + 16.0;
    let total = entries * per_entry + np * per_point + nn * per_node;
    (total, [per_entry, per_point, per_node])
}

/// The Galerkin step's figures against the triad: the issue's 412 B per update, and the bytes
/// counted by [`step_bytes`].
fn galerkin_figures(p: &meltpoint::setup::Problem, per_step: f64, triad: f64) {
    let (np, nn, entries) = (p.cloud.n_points() as f64, p.cloud.n_nodes() as f64, p.shape.n.len() as f64);
    let updates = np / per_step;
    // The issue's count (session 4): per entry N, ∇N, index, θ, entry write + gather read (60);
    // per point v, k, θ_p, ∇θ_p (48); per node θ, m, rate (24): 412 B on this cloud.
    let issue_bytes = (entries * 60.0 + np * 48.0 + nn * 24.0) / np;
    let (total, parts) = step_bytes(entries, np, nn);
    println!(
        "  galerkin: issue's count {issue_bytes:.0} B per point-update × updates/s = {:.2} GB/s = {:.0} % of the triad (goal ≥ 55 %)",
        issue_bytes * updates / 1e9,
        100.0 * issue_bytes * updates / triad
    );
    println!(
        "  galerkin: bytes the step moves, counted from its arrays: {:.0} B per point-update ({:.0} B/entry, {:.0} B/point, {:.0} B/node) -> {:.2} GB/s = {:.0} % of the triad",
        total / np,
        parts[0],
        parts[1],
        parts[2],
        total / per_step / 1e9,
        100.0 * total / per_step / triad
    );
    let resident = p.shape.total_bytes_per_point() + 48.0 + 24.0 * nn / np;
    println!("  resident bytes per point (shape functions + thermal state): {resident:.0}");
}

/// The passes of the Galerkin rates one by one (fastest of 30 repetitions each) on the bench
/// cloud at θ = 300 K, with the pure kernels the step calls: where the step's time goes.
fn kernels(p: &std::sync::Arc<meltpoint::setup::Problem>) {
    use meltpoint::physics::terms::{Conduction, PointFields, PointSource, ThermalTerm};
    use meltpoint::physics::thermal::{for_each_chunk_entries, point_fields};
    let (sf, infl) = (&p.shape, &p.influence);
    let (np, nn) = (p.cloud.n_points(), p.cloud.n_nodes());
    let theta: Vec<f64> = (0..nn).map(|i| 300.0 + (i % 17) as f64).collect();
    let (mut tp, mut gp) = (vec![0.0; np], vec![[0.0; 3]; np]);
    let power = vec![1e-6; np];
    let mut entries = vec![0.0; sf.n.len()];
    let mut rate = vec![0.0; nn];
    let mut cond = Conduction::new(p.material.clone(), np);
    // The fastest of 30: on a shared machine the others are the neighbours' time.
    let time = |f: &mut dyn FnMut()| -> f64 {
        (0..30)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
            * 1e3
    };
    let t_fields = time(&mut || point_fields(sf, &theta, &mut tp, &mut gp));
    let f = PointFields { sf, volume: &p.cloud.point_volume, theta_p: &tp, grad_p: &gp, power_p: &power };
    let t_prepare = time(&mut || cond.prepare(&f));
    let t_chunks = time(&mut || {
        for_each_chunk_entries(sf, &mut entries, |points, o| {
            o.iter_mut().for_each(|v| *v = 0.0);
            cond.add_point_rates(points.clone(), &f, o);
            PointSource.add_point_rates(points, &f, o);
        })
    });
    let t_gather = time(&mut || infl.gather(&entries, &mut rate));
    let z: Vec<f64> = p.cloud.point_position.iter().map(|x| x[2]).collect();
    let tm = p.material.melting_temperature();
    let t_partial = time(&mut || {
        std::hint::black_box(meltpoint::diagnostics::qoi::PointPartial::of(
            &p.cloud.point_position,
            &z,
            &tp,
            &gp,
            &p.cloud.point_volume,
            tm,
            [1.0, 0.0],
        ));
    });
    let dist = meltpoint::parallel::Decomposition::serial(p);
    let mut sys = meltpoint::solver::thermal::ThermalSystem::new(p.clone(), nn, true, false, false);
    let mut th = theta.clone();
    let form = meltpoint::scene::CapacityForm::Enthalpy;
    let t_step = time(&mut || {
        sys.explicit_step(&mut th, 1e-12, &power, 0.1, form, &dist).expect("step");
    });
    let t_stored = time(&mut || {
        sys.stored_energy(&th, &dist);
    });
    let t_qoi_fields = time(&mut || {
        th[0] += 1e-9;
        sys.point_fields_at(&th);
    });
    println!(
        "  galerkin ThermalSystem::explicit_step {t_step:.3} ms (rates with the point fields gathered, update), stored energy {t_stored:.3} ms, point fields at a new θ {t_qoi_fields:.3} ms"
    );
    println!(
        "  galerkin rates pass by pass (ms): point fields {t_fields:.3}, k(θ_p) {t_prepare:.3}, conduction + source entries {t_chunks:.3}, nodal gather {t_gather:.3}"
    );
    println!("  the step's QoI partials over the points (extremes, molten volume, pool) {t_partial:.3} ms");
}

/// Steps of a stability probe; an unstable mode with amplification g shows after
/// g^PROBE_STEPS > [`PROBE_GROWTH`], so the bisection resolves Δt λ to 2 (1 + 0.4 %).
const PROBE_STEPS: usize = 300;
/// Growth of the perturbation that counts as unstable.
const PROBE_GROWTH: f64 = 10.0;

/// The stable-step estimates against the largest step that stays stable, found by bisection:
/// forward Euler (Galerkin, no source) from θ0 = 300 K plus a 1 mK perturbation with every
/// mode in it, `PROBE_STEPS` steps; unstable when the perturbation grows `PROBE_GROWTH`-fold.
/// The estimates use k and c + c_L at θ0 (the solver's use k_max and c_min over 0–5000 K,
/// printed too).
fn stable_step(p: &std::sync::Arc<meltpoint::setup::Problem>) {
    use meltpoint::physics::thermal::{gershgorin_lambda_max, ConductionRows};
    use meltpoint::scene::CapacityForm;
    use meltpoint::solver::thermal::ThermalSystem;
    let (theta0, eps) = (300.0, 1e-3);
    let m = &p.material;
    let nn = p.cloud.n_nodes();
    let dist = meltpoint::parallel::Decomposition::serial(p);
    let sys = ThermalSystem::new(p.clone(), nn, false, false, false);
    let cap: Vec<f64> = sys
        .mass
        .iter()
        .map(|&mi| if mi > 0.0 { mi * m.apparent_capacity(theta0) } else { f64::INFINITY })
        .collect();
    let mut diag = vec![0.0; nn];
    for &(i, a) in &p.boundary.robin {
        diag[i as usize] += a;
    }
    for &(i, a) in &p.boundary.radiation {
        diag[i as usize] += 4.0 * a * theta0.powi(3);
    }
    let k = m.conductivity(theta0);
    let t = Instant::now();
    let rows =
        ConductionRows::assemble(&p.shape, &p.influence, &p.cloud.point_volume, k, &p.cloud.node_gid, nn);
    let assembled = 2.0 / rows.gershgorin_lambda_max(&cap, &diag);
    let assemble_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let power = 2.0 / rows.power_lambda_max(&cap, &diag, 200);
    let power_s = t.elapsed().as_secs_f64();
    let per_point = 2.0 / gershgorin_lambda_max(&p.shape, &p.cloud.point_volume, k, &cap, &diag);
    let grows = |dt: f64| -> bool {
        let mut sys = ThermalSystem::new(p.clone(), nn, false, false, false);
        let mut theta: Vec<f64> =
            (0..nn).map(|i| theta0 + eps * ((i as f64 * 0.618_033_988_749_895).fract() - 0.5)).collect();
        sys.apply_fixed(&mut theta);
        for _ in 0..PROBE_STEPS {
            sys.explicit_step(&mut theta, dt, &[], 0.0, CapacityForm::Enthalpy, &dist).expect("step");
            let dev = theta.iter().map(|t| (t - theta0).abs()).fold(0.0, f64::max);
            // A NaN deviation (overflow) counts as growth.
            if dev.is_nan() || dev > PROBE_GROWTH * eps {
                return true;
            }
        }
        false
    };
    // Bracket [stable, unstable] from the assembled bound, then bisect to 0.2 %.
    let (mut lo, mut hi) = (0.5 * assembled, assembled);
    while !grows(hi) {
        lo = hi;
        hi *= 2.0;
    }
    while grows(lo) {
        hi = lo;
        lo *= 0.5;
    }
    while hi / lo > 1.002 {
        let mid = (lo * hi).sqrt();
        if grows(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    println!("stable step (Galerkin forward Euler, SS316L at {theta0} K, {PROBE_STEPS} steps from a {eps:e} K perturbation):");
    println!("  largest stable dt by bisection: {lo:.4e} s (unstable at {hi:.4e} s)");
    println!(
        "  Gershgorin on the assembled rows of C⁻¹K: {assembled:.4e} s = {:.3} of it (assembled in {:.2} s)",
        assembled / lo,
        assemble_s
    );
    println!(
        "  Gershgorin on the sum of |per-point terms| (before session 8): {per_point:.4e} s = {:.3} of it",
        per_point / lo
    );
    println!(
        "  2/λ by 200 power iterations on C⁻¹K: {power:.4e} s = {:.3} of it ({:.2} s)",
        power / lo,
        power_s
    );
}

/// Implicit steps of the two-particles CI scene: median over 3 repetitions of `steps` steps.
fn implicit() {
    let steps: usize =
        std::env::var("MELTPOINT_BENCH_IMPLICIT_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(20);
    if steps == 0 {
        return;
    }
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("jobs/scenes/two-particles-ci.toml");
    let text = std::fs::read_to_string(&path).expect("two-particles-ci.toml");
    let sc = parse(&text, &[]).expect("scene").scene;
    let p = std::sync::Arc::new(build(&sc, path.parent().expect("scene dir")).expect("build"));
    meltpoint_io::select_mpi_io_component();
    let universe = mpi::initialize().expect("MPI");
    let world = universe.world();
    let petsc = meltpoint::petsc::Petsc::init(&world, &[]).expect("PETSc");
    let mut newton_ms = Vec::new();
    for form in FORMS {
        let sc = parse(&text, &[format!("physics.conduction=\"{form}\"")]).expect("scene").scene;
        let (mut per_step, mut per_newton, mut newton, mut ksp) = (Vec::new(), Vec::new(), 0, 0);
        let (mut assembly_it, mut ksp_it, mut ksp_share) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..3 {
            let mut run = ThermalRun::new(&sc, p.clone()).expect("run");
            let mut st = Stages::new();
            let t = Instant::now();
            for _ in 0..steps {
                run.step(Some(&petsc), &mut st).expect("implicit step");
            }
            let s = t.elapsed().as_secs_f64();
            newton = run.state.counters.newton_iterations;
            ksp = run.state.counters.ksp_iterations;
            per_step.push(s / steps as f64);
            per_newton.push(s / newton.max(1) as f64);
            let (a, k) = (st.seconds("assembly"), st.seconds("ksp"));
            assembly_it.push(a / newton.max(1) as f64);
            ksp_it.push(k / newton.max(1) as f64);
            ksp_share.push(k / s);
        }
        println!(
            "implicit bench ({form}): two-particles-ci, {} nodes, {} points, {steps} steps, {newton} Newton / {ksp} KSP iterations",
            p.cloud.n_nodes(),
            p.cloud.n_points()
        );
        println!(
            "  implicit step (median of 3 × {steps}): {:.3} ms, {:.3} ms per Newton iteration",
            median(per_step.clone()) * 1e3,
            median(per_newton.clone()) * 1e3
        );
        println!(
            "  per Newton iteration: assembly (residual + tangent + Mat) {:.3} ms, KSP {:.3} ms; KSP share of the step {:.0} %",
            median(assembly_it) * 1e3,
            median(ksp_it) * 1e3,
            median(ksp_share) * 100.0
        );
        newton_ms.push((median(per_step), median(per_newton)));
    }
    println!(
        "  limiter cost: limited / galerkin = {:.2} per implicit step, {:.2} per Newton iteration",
        newton_ms[1].0 / newton_ms[0].0,
        newton_ms[1].1 / newton_ms[0].1
    );
    implicit_linear(&petsc);
}

/// One configuration of [`implicit_linear`]: the row's name, scene overrides and PETSc options.
struct LinearCase {
    name: &'static str,
    set: &'static [&'static str],
    options: &'static [(&'static str, &'static str)],
}

/// PETSc options of the KSP/PC pairs compared (prefix `thermal_`).
const GMRES_ILU: &[(&str, &str)] = &[("-thermal_ksp_type", "gmres"), ("-thermal_pc_type", "ilu")];
const CG_HYPRE: &[(&str, &str)] = &[("-thermal_ksp_type", "cg"), ("-thermal_pc_type", "hypre")];
const CG_GAMG: &[(&str, &str)] = &[("-thermal_ksp_type", "cg"), ("-thermal_pc_type", "gamg")];
const CG_ICC: &[(&str, &str)] =
    &[("-thermal_ksp_type", "cg"), ("-thermal_pc_type", "bjacobi"), ("-thermal_sub_pc_type", "icc")];
const GALERKIN: &[&str] = &["physics.conduction=\"galerkin\""];
const GALERKIN_NEWTON: &[&str] =
    &["physics.conduction=\"galerkin\"", "solver.newton.linear_steps=\"newton\""];
const LIMITED: &[&str] = &["physics.conduction=\"limited\""];
const LIMITED_RUN: &[&str] =
    &["physics.conduction=\"limited\"", "solver.newton.reuse_preconditioner=\"run\""];

/// The implicit step of a linear problem against one KSP solve of its tangent (issue #15,
/// item 2: goal ≤ 1.5). `jobs/scenes/peer-halfspace-ci.toml` (constant properties, 10 µm
/// edges, 7161 nodes) with the (5.4) surface flux: per KSP/PC pair, the step (sources, one
/// Newton update on the kept tangent, the residual at the solution, QoIs) over steps 2..N
/// (the first builds the tangent and preconditioner) against the KSP stage of the same steps,
/// which is one solve each. Then the same problem as today's Newton treated it, and with the
/// scene's default limited conduction (nonlinear in θ: α follows the iterate).
/// `MELTPOINT_BENCH_PEER_EDGE` sets the edge length (m).
fn implicit_linear(petsc: &meltpoint::petsc::Petsc) {
    const REPEATS: usize = 5;
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("jobs/scenes/peer-halfspace-ci.toml");
    let text = std::fs::read_to_string(&path).expect("peer-halfspace-ci.toml");
    let edge = std::env::var("MELTPOINT_BENCH_PEER_EDGE").unwrap_or_else(|_| "1e-5".into());
    let qoi_every = std::env::var("MELTPOINT_BENCH_QOI_EVERY").unwrap_or_else(|_| "10".into());
    let base = [
        "laser.source=\"surface-flux\"".to_owned(),
        "laser.profile=\"gaussian-untruncated\"".to_owned(),
        format!("geometry.edge_length_m={edge}"),
        format!("output.qoi_every_steps={qoi_every}"),
    ];
    let cases = [
        LinearCase { name: "galerkin, GMRES + ILU(0)", set: GALERKIN, options: GMRES_ILU },
        LinearCase { name: "galerkin, CG + BoomerAMG", set: GALERKIN, options: CG_HYPRE },
        LinearCase { name: "galerkin, CG + GAMG", set: GALERKIN, options: CG_GAMG },
        LinearCase { name: "galerkin, CG + bjacobi/ICC(0)", set: GALERKIN, options: CG_ICC },
        LinearCase {
            name: "galerkin as nonlinear, GMRES + ILU(0)",
            set: GALERKIN_NEWTON,
            options: GMRES_ILU,
        },
        LinearCase { name: "galerkin as nonlinear, CG + BoomerAMG", set: GALERKIN_NEWTON, options: CG_HYPRE },
        LinearCase { name: "limited, GMRES + ILU(0)", set: LIMITED, options: GMRES_ILU },
        LinearCase {
            name: "limited, CG + BoomerAMG, PC kept (\"run\")",
            set: LIMITED_RUN,
            options: CG_HYPRE,
        },
        LinearCase {
            name: "limited, GMRES + ILU(0), PC kept (\"run\")",
            set: LIMITED_RUN,
            options: GMRES_ILU,
        },
    ];
    let sc0 = parse(&text, &base).expect("scene").scene;
    let p = std::sync::Arc::new(build(&sc0, path.parent().expect("scene dir")).expect("build"));
    let steps = (sc0.time.end_s / sc0.time.dt_s).round() as usize;
    {
        let th: Vec<f64> = (0..p.cloud.n_nodes()).map(|i| 300.0 + i as f64 * 1e-3).collect();
        let np = p.cloud.n_points();
        let (mut tp, mut gp) = (vec![0.0; np], vec![[0.0; 3]; np]);
        let (mut a, mut b) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..50 {
            let t = Instant::now();
            meltpoint::physics::thermal::point_values(&p.shape, &th, &mut tp);
            a = a.min(t.elapsed().as_secs_f64());
            let t = Instant::now();
            meltpoint::physics::thermal::point_fields(&p.shape, &th, &mut tp, &mut gp);
            b = b.min(t.elapsed().as_secs_f64());
        }
        println!("  θ_p alone {:.3} ms, θ_p and ∇θ_p {:.3} ms (fastest of 50)", a * 1e3, b * 1e3);
    }
    let pre = meltpoint::parallel::Decomposition::serial(&p).prealloc;
    println!(
        "  {} support entries (point pass), {} tangent entries (sparse product)",
        p.shape.n.len(),
        pre.d_nnz.iter().sum::<usize>()
    );
    println!(
        "implicit linear bench: peer-halfspace-ci, surface flux (5.4), {} nodes, edge {edge} m, {steps} steps of {:e} s (first step apart), QoIs every {qoi_every} steps (MELTPOINT_BENCH_QOI_EVERY), {REPEATS} runs each",
        p.cloud.n_nodes(),
        sc0.time.dt_s
    );
    println!("  | case | step [ms] | KSP solve [ms] | step / solve | fastest run: step / solve [ms] | KSP its/step | Newton/step | tangents | PC set-ups | first step [ms] |");
    let mut best: Option<(f64, &str)> = None;
    let mut steps_of = Vec::new();
    let mut best_fastest: Option<(f64, &str)> = None;
    // MELTPOINT_BENCH_LINEAR_CASES=n: the first n rows only.
    let n_cases = std::env::var("MELTPOINT_BENCH_LINEAR_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(cases.len());
    for case in cases.iter().take(n_cases) {
        for (k, v) in case.options {
            petsc.set_option(k, Some(v)).expect("PETSc option");
        }
        let mut set = base.to_vec();
        set.extend(case.set.iter().map(|s| s.to_string()));
        let sc = parse(&text, &set).expect("scene").scene;
        let (mut step_ms, mut solve_ms, mut first_ms) = (Vec::new(), Vec::new(), Vec::new());
        let (mut sources_ms, mut assembly_ms, mut diag_ms) = (Vec::new(), Vec::new(), Vec::new());
        let (mut its, mut newton, mut work) = (0.0, 0.0, Default::default());
        for _ in 0..REPEATS {
            let mut run = ThermalRun::new(&sc, p.clone()).expect("run");
            let mut st = Stages::new();
            let t = Instant::now();
            run.step_at_cadence(Some(petsc), &mut st).expect("implicit step");
            first_ms.push(t.elapsed().as_secs_f64() * 1e3);
            let (k0, c0) = (st.seconds("ksp"), run.state.counters);
            let (s0, a0, d0) = (st.seconds("sources"), st.seconds("assembly"), st.seconds("diagnostics"));
            let t = Instant::now();
            for _ in 1..steps {
                run.step_at_cadence(Some(petsc), &mut st).expect("implicit step");
            }
            let n = (steps - 1) as f64;
            step_ms.push(t.elapsed().as_secs_f64() * 1e3 / n);
            solve_ms.push((st.seconds("ksp") - k0) * 1e3 / n);
            sources_ms.push((st.seconds("sources") - s0) * 1e3 / n);
            assembly_ms.push((st.seconds("assembly") - a0) * 1e3 / n);
            diag_ms.push((st.seconds("diagnostics") - d0) * 1e3 / n);
            its = (run.state.counters.ksp_iterations - c0.ksp_iterations) as f64 / n;
            newton = (run.state.counters.newton_iterations - c0.newton_iterations) as f64 / n;
            work = run.linear_work;
        }
        let fastest = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
        let (step_best, solve_best) = (fastest(&step_ms), fastest(&solve_ms));
        let (step, solve) = (median(step_ms), median(solve_ms));
        println!(
            "  | {} | {step:.2} | {solve:.2} | {:.2} | {step_best:.2} / {solve_best:.2} = {:.2} | {its:.1} | {newton:.2} | {} | {} | {:.1} |",
            case.name,
            step / solve,
            step_best / solve_best,
            work.tangent_assemblies,
            work.pc_setups,
            median(first_ms)
        );
        println!(
            "    besides the solve, per step: sources {:.3} ms, assembly (residuals, tangent, Newton's vectors) {:.3} ms, diagnostics (stored energy, QoIs) {:.3} ms",
            median(sources_ms),
            median(assembly_ms),
            median(diag_ms)
        );
        if case.set == GALERKIN && best.is_none_or(|(b, _)| solve < b) {
            best = Some((solve, case.name));
        }
        if case.set == GALERKIN && best_fastest.is_none_or(|(b, _)| solve_best < b) {
            best_fastest = Some((solve_best, case.name));
        }
        steps_of.push((case.name, step, step_best));
    }
    let (solve, name) = best.expect("cases");
    let linear = || steps_of.iter().filter(|c| c.0.starts_with("galerkin,"));
    let step = linear().map(|c| c.1).fold(f64::INFINITY, f64::min);
    println!(
        "  fastest linear step {step:.2} ms against one KSP solve with the best preconditioner ({name}) {solve:.2} ms: ratio {:.2} (goal <= 1.5; medians of {REPEATS} runs)",
        step / solve
    );
    let (solve, name) = best_fastest.expect("cases");
    let step = linear().map(|c| c.2).fold(f64::INFINITY, f64::min);
    println!(
        "  the same from the fastest of the {REPEATS} runs of each case (the least disturbed on a shared machine): {step:.2} ms against ({name}) {solve:.2} ms: ratio {:.2}",
        step / solve
    );
}
