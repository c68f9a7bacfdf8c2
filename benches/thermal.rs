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
}
