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
//! MELTPOINT_BENCH_IMPLICIT_STEPS sets the implicit steps per repetition, default 20).
//!
//! Last, the implicit step of the linear peer problem (`peer-halfspace-ci.toml`, constant
//! properties) against one KSP solve of its tangent, per KSP/PC pair ([`implicit_linear`]).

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
    let mut per_form = Vec::new();
    for form in FORMS {
        let sc = parse(&text, &[format!("physics.conduction=\"{form}\"")]).expect("scene").scene;
        let mut rates = Vec::new();
        for _ in 0..5 {
            let mut run = ThermalRun::new(&sc, p.clone()).expect("run");
            let mut st = Stages::new();
            let t = Instant::now();
            for _ in 0..steps {
                run.step(None, &mut st).expect("step");
            }
            rates.push(t.elapsed().as_secs_f64() / steps as f64);
        }
        let per_step = median(rates);
        per_form.push(per_step);
        let updates = np as f64 / per_step;
        println!("  {form}: explicit step (median of 5 × {steps}): {:.3} ms, point-updates per second {updates:.3e}", per_step * 1e3);
        if form == "galerkin" {
            // Bytes touched per step, per point: for each support entry N (8), ∇N (24), the node
            // index (4), the θ gather (8) and the entry write + nodal gather read (16); per
            // point volume, k, θ_p and ∇θ_p (48); per node θ, H/m and the rate (24).
            let bytes_step =
                entries as f64 * (8.0 + 24.0 + 4.0 + 8.0 + 16.0) + np as f64 * 48.0 + nn as f64 * 24.0;
            let bytes_per_point_resident =
                p.shape.total_bytes_per_point() + 48.0 + 24.0 * nn as f64 / np as f64;
            println!(
                "  galerkin: bytes touched per point-update: {:.0} -> effective bandwidth {:.2} GB/s",
                bytes_step / np as f64,
                bytes_step / per_step / 1e9
            );
            println!(
                "  resident bytes per point (shape functions + thermal state): {bytes_per_point_resident:.0}"
            );
            println!("  (this machine's STREAM triad: 21-23 GB/s)");
        }
    }
    println!("  limiter cost per explicit step: limited / galerkin = {:.2}", per_form[1] / per_form[0]);
    implicit();
}

/// Implicit steps of the two-particles CI scene: median over 3 repetitions of `steps` steps.
fn implicit() {
    let steps: usize =
        std::env::var("MELTPOINT_BENCH_IMPLICIT_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(20);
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
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("jobs/scenes/peer-halfspace-ci.toml");
    let text = std::fs::read_to_string(&path).expect("peer-halfspace-ci.toml");
    let edge = std::env::var("MELTPOINT_BENCH_PEER_EDGE").unwrap_or_else(|_| "1e-5".into());
    let base = [
        "laser.source=\"surface-flux\"".to_owned(),
        "laser.profile=\"gaussian-untruncated\"".to_owned(),
        format!("geometry.edge_length_m={edge}"),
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
    println!(
        "implicit linear bench: peer-halfspace-ci, surface flux (5.4), {} nodes, edge {edge} m, {steps} steps of {:e} s (first step apart), median of 3",
        p.cloud.n_nodes(),
        sc0.time.dt_s
    );
    println!("  | case | step [ms] | KSP solve [ms] | step / solve | KSP its/step | Newton/step | tangents | PC set-ups | first step [ms] |");
    let mut best: Option<(f64, &str)> = None;
    let mut steps_of = Vec::new();
    for case in &cases {
        for (k, v) in case.options {
            petsc.set_option(k, Some(v)).expect("PETSc option");
        }
        let mut set = base.to_vec();
        set.extend(case.set.iter().map(|s| s.to_string()));
        let sc = parse(&text, &set).expect("scene").scene;
        let (mut step_ms, mut solve_ms, mut first_ms) = (Vec::new(), Vec::new(), Vec::new());
        let (mut its, mut newton, mut work) = (0.0, 0.0, Default::default());
        for _ in 0..3 {
            let mut run = ThermalRun::new(&sc, p.clone()).expect("run");
            let mut st = Stages::new();
            let t = Instant::now();
            run.step(Some(petsc), &mut st).expect("implicit step");
            first_ms.push(t.elapsed().as_secs_f64() * 1e3);
            let (k0, c0) = (st.seconds("ksp"), run.state.counters);
            let t = Instant::now();
            for _ in 1..steps {
                run.step(Some(petsc), &mut st).expect("implicit step");
            }
            let n = (steps - 1) as f64;
            step_ms.push(t.elapsed().as_secs_f64() * 1e3 / n);
            solve_ms.push((st.seconds("ksp") - k0) * 1e3 / n);
            its = (run.state.counters.ksp_iterations - c0.ksp_iterations) as f64 / n;
            newton = (run.state.counters.newton_iterations - c0.newton_iterations) as f64 / n;
            work = run.linear_work;
        }
        let (step, solve) = (median(step_ms), median(solve_ms));
        println!(
            "  | {} | {step:.2} | {solve:.2} | {:.2} | {its:.1} | {newton:.2} | {} | {} | {:.1} |",
            case.name,
            step / solve,
            work.tangent_assemblies,
            work.pc_setups,
            median(first_ms)
        );
        if case.set == GALERKIN && best.is_none_or(|(b, _)| solve < b) {
            best = Some((solve, case.name));
        }
        steps_of.push((case.name, step));
    }
    let (solve, name) = best.expect("cases");
    let step = steps_of
        .iter()
        .filter(|(n, _)| n.starts_with("galerkin,"))
        .map(|c| c.1)
        .fold(f64::INFINITY, f64::min);
    println!(
        "  fastest linear step {step:.2} ms against one KSP solve with the best preconditioner ({name}) {solve:.2} ms: ratio {:.2} (goal <= 1.5)",
        step / solve
    );
}
