//! Thermo-elastic step cost (#13) on a structured box of n³·6 points (default n = 21: 55 566
//! points, 10 648 nodes, 42 592 unknowns), SS316L, the seed's perfectly elastic solid, uniform
//! heating, the bottom face held, Newmark: per Newton iteration the assembly seconds and the
//! KSP share, per step the rebuild (support search + LME) against the Newton solve, and the
//! assembly mallocs; then one row per preconditioner, each in a child process (PETSc options
//! live per process), with the same steps.
//!
//! KSP at most 2000 iterations per solve, 2 Δt cuts, 600 s per row.
//!
//! `cargo bench --bench mechanics` (MELTPOINT_BENCH_CELLS=n, MELTPOINT_BENCH_STEPS=k, default 2;
//! MELTPOINT_BENCH_PCS=a,b to pick rows by name).

use std::time::Instant;

use meltpoint::diagnostics::stages::Stages;
use meltpoint::scene::parse;
use meltpoint::setup::build;
use meltpoint::solver::mechanics::TmRun;

/// Preconditioner rows: name and `-tm_*` options.
const PCS: [(&str, &str); 8] = [
    ("gmres+ilu0 (default)", ""),
    ("gmres+gamg (aij)", "-tm_mat_type aij -tm_pc_type gamg"),
    ("gmres+hypre", "-tm_pc_type hypre"),
    ("gmres+hypre (aij)", "-tm_mat_type aij -tm_pc_type hypre"),
    ("lu (petsc)", "-tm_ksp_type preonly -tm_pc_type lu"),
    ("lu (mumps)", "-tm_ksp_type preonly -tm_pc_type lu -tm_pc_factor_mat_solver_type mumps"),
    (
        "lu (superlu_dist, aij)",
        "-tm_mat_type aij -tm_ksp_type preonly -tm_pc_type lu -tm_pc_factor_mat_solver_type superlu_dist",
    ),
    (
        "fieldsplit u|θ (gamg | hypre, aij)",
        "-tm_mat_type aij -tm_pc_type fieldsplit -tm_pc_fieldsplit_block_size 4 -tm_pc_fieldsplit_0_fields 0,1,2 \
         -tm_pc_fieldsplit_1_fields 3 -tm_fieldsplit_0_pc_type gamg -tm_fieldsplit_1_pc_type hypre",
    ),
];

fn scene(n: usize, steps: usize) -> String {
    let h = 2e-6;
    let l = n as f64 * h;
    format!(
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
power_W = 2.0
[physics]
mechanics = "thermo-elastic"
[mechanics]
bulk_modulus_Pa = 130e6
expansion_1_K = 1.5e-5
[[mechanics.fixed]]
body = "box"
face = "z-"
[solver.newton]
ksp_max_iterations = 2000
max_dt_cuts = 2
[time]
end_s = {end:e}
dt_s = 1e-6
scheme = "implicit"
"#,
        end = steps as f64 * 1e-6
    )
}

/// One measurement: runs `steps` steps with the PETSc options `opts`, prints a `RESULT` line.
fn child(opts: &str, n: usize, steps: usize) {
    meltpoint_io::select_mpi_io_component();
    let universe = mpi::initialize().expect("MPI");
    let world = universe.world();
    let args: Vec<String> = opts.split_whitespace().map(str::to_owned).collect();
    let petsc = meltpoint::petsc::Petsc::init(&world, &args).expect("PETSc");
    let sc = parse(&scene(n, steps), &[]).expect("scene").scene;
    let t = Instant::now();
    let p = build(&sc, std::path::Path::new(".")).expect("build");
    let setup = t.elapsed().as_secs_f64();
    let (nn, np) = (p.cloud.n_nodes(), p.cloud.n_points());
    let mut run = TmRun::new(&sc, p).expect("run");
    let mut st = Stages::new();
    let t = Instant::now();
    let mut ok = true;
    for _ in 0..steps {
        if let Err(e) = run.step(&petsc, &mut st) {
            eprintln!("{opts}: {e}");
            ok = false;
            break;
        }
    }
    let wall = t.elapsed().as_secs_f64();
    let newton = run.state.counters.newton_iterations.max(1) as f64;
    println!(
        "RESULT {{\"ok\": {ok}, \"nodes\": {nn}, \"points\": {np}, \"setup_s\": {setup}, \"wall_s\": {wall}, \
         \"assembly_s\": {}, \"ksp_s\": {}, \"rebuild_s\": {}, \"newton\": {newton}, \"ksp_iterations\": {}, \
         \"mallocs\": {}, \"halvings\": {}}}",
        st.seconds("assembly"),
        st.seconds("ksp"),
        st.seconds("shape_functions"),
        run.state.counters.ksp_iterations,
        run.assembly_mallocs,
        run.state.counters.dt_halvings
    );
}

fn main() {
    let n: usize = std::env::var("MELTPOINT_BENCH_CELLS").ok().and_then(|s| s.parse().ok()).unwrap_or(21);
    let steps: usize = std::env::var("MELTPOINT_BENCH_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(2);
    if let Ok(opts) = std::env::var("MELTPOINT_BENCH_CHILD") {
        return child(&opts, n, steps);
    }
    let pick: Option<Vec<String>> =
        std::env::var("MELTPOINT_BENCH_PCS").ok().map(|s| s.split(',').map(str::to_owned).collect());
    let exe = std::env::current_exe().expect("bench binary");
    println!("mechanics bench: structured box of {n}³·6 points, {steps} implicit steps of 1e-6 s per row");
    println!(
        "{:<32} {:>8} {:>9} {:>10} {:>9} {:>7} {:>10} {:>11} {:>8}",
        "preconditioner",
        "newton",
        "ksp its",
        "asm/it [s]",
        "ksp/it [s]",
        "ksp %",
        "rebuild [s]",
        "rebuild/nwt",
        "mallocs"
    );
    for (name, opts) in PCS {
        if pick.as_ref().is_some_and(|p| !p.iter().any(|q| name.starts_with(q.as_str()))) {
            continue;
        }
        let mut child = std::process::Command::new(&exe)
            .env("MELTPOINT_BENCH_CHILD", opts)
            .env("MELTPOINT_BENCH_CELLS", n.to_string())
            .env("MELTPOINT_BENCH_STEPS", steps.to_string())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("child");
        // A preconditioner that stalls gets 10 minutes, then its row says so.
        let start = Instant::now();
        while child.try_wait().expect("wait").is_none() && start.elapsed().as_secs() < 600 {
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        if child.try_wait().expect("wait").is_none() {
            let _ = child.kill();
            let _ = child.wait();
            println!("{name:<32} stopped after 600 s");
            continue;
        }
        let o = child.wait_with_output().expect("child output");
        let out = String::from_utf8_lossy(&o.stdout);
        let Some(line) = out.lines().find_map(|l| l.strip_prefix("RESULT ")) else {
            println!(
                "{name:<32} failed: {}",
                String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or("")
            );
            continue;
        };
        let v: serde_json::Value = serde_json::from_str(line).expect("result");
        let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
        let nw = f("newton");
        let newton_s = f("assembly_s") + f("ksp_s");
        println!(
            "{name:<32} {:>8} {:>9} {:>10.4} {:>9.4} {:>6.1}% {:>10.3} {:>11.3} {:>8}{}",
            nw,
            f("ksp_iterations"),
            f("assembly_s") / nw,
            f("ksp_s") / nw,
            100.0 * f("ksp_s") / newton_s,
            f("rebuild_s") / steps as f64,
            f("rebuild_s") / newton_s,
            f("mallocs"),
            if v["ok"].as_bool() == Some(true) { String::new() } else { "  (did not finish)".into() }
        );
        if name.starts_with("gmres+ilu0") {
            println!(
                "  ({} nodes, {} points, setup {:.2} s, wall {:.2} s for {steps} steps)",
                f("nodes"),
                f("points"),
                f("setup_s"),
                f("wall_s")
            );
        }
    }
}
