//! Ray tracing throughput (ch. 7): ray-steps per second of `RayTracer::step` on regular
//! Kuhn-split boxes of ~1e4 and ~1e5 material points at a fixed r_abs / h (the cell lists keep
//! the cost per ray independent of the point count, so the rate should be about flat), and the
//! share of the ray tracer in the wall time of a full explicit thermal step (`sources` against
//! `explicit_update`). Prints medians of repeated runs.
//!
//! `cargo bench --bench rays` (MELTPOINT_BENCH_RAY_CELLS="12,26" sets the boxes: n³·6 points;
//! MELTPOINT_BENCH_NORMAL_THRESHOLD sets `laser.rays.normal_threshold`, else the default).

use std::time::Instant;

use meltpoint::diagnostics::stages::Stages;
use meltpoint::laser::{PowerSchedule, Radial, RadialKind, RadialParams, ScanPath};
use meltpoint::rays::{Beam, RayTargets, RayTracer};
use meltpoint::scene::parse;
use meltpoint::setup::build;
use meltpoint::solver::driver::ThermalRun;
use meltpoint::solver::sources::laser_params;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Grid spacing [m], r_abs / h, thermal step [s], rays per level (dt_r = dt).
const H: f64 = 2e-6;
const R_ABS_OVER_H: f64 = 2.0;
const DT: f64 = 1e-9;
const N_RPL: u32 = 200;

fn scene_text(n: usize) -> String {
    let l = n as f64 * H;
    let c = 0.5 * l;
    format!(
        r#"
[geometry]
edge_length_m = {H:e}
[[geometry.box]]
name = "box"
min_m = [0.0, 0.0, 0.0]
max_m = [{l:e}, {l:e}, {l:e}]
structured = true
[material]
library = "ss316l"
[laser]
power_W = 5.0
radius_m = {r:e}
profile = "top-hat"
source = "rays"
spot_m = [{c:e}, {c:e}]
[laser.rays]
r_abs_m = {ra:e}
dt_r_s = {DT:e}
rays_per_level = {N_RPL}
seed = 1
{extra}
[time]
end_s = 1e-5
dt_s = {DT:e}
"#,
        r = 0.4 * l,
        ra = R_ABS_OVER_H * H,
        extra = std::env::var("MELTPOINT_BENCH_NORMAL_THRESHOLD")
            .map(|t| format!("normal_threshold = {t}"))
            .unwrap_or_default(),
    )
}

fn main() {
    meltpoint_io::select_mpi_io_component();
    let universe = mpi::initialize().expect("MPI");
    let world = universe.world();
    let cells: Vec<usize> = std::env::var("MELTPOINT_BENCH_RAY_CELLS")
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![12, 26]);
    let (warm, steps, reps) = (60usize, 40usize, 5usize);
    println!(
        "ray bench: structured boxes, h = {H:e} m, r_abs/h = {R_ABS_OVER_H}, n_rpl = {N_RPL}, dt_r = dt = {DT:e} s, \
         top-hat beam of radius 0.4 L, rayon threads {}",
        rayon::current_num_threads()
    );
    for n in cells {
        let sc = parse(&scene_text(n), &[]).expect("scene").scene;
        let t = Instant::now();
        let p = std::sync::Arc::new(build(&sc, std::path::Path::new(".")).expect("build"));
        let setup_s = t.elapsed().as_secs_f64();
        let np = p.cloud.n_points();
        let l = sc.laser.as_ref().expect("laser");
        let rp = l.rays.as_ref().expect("rays");
        let lp = laser_params(&sc).expect("laser params");
        let t = Instant::now();
        let targets = RayTargets::from_cloud(&p.cloud, &p.shape, rp).expect("targets");
        let targets_s = t.elapsed().as_secs_f64();

        // Tracer alone: warm up to a steady population of rays in flight, then time `steps` steps.
        let mut rates = Vec::new();
        let mut in_flight = Vec::new();
        let mut reflections = 0u64;
        let mut out = vec![0.0; np];
        for _ in 0..reps {
            let beam = Beam {
                power: PowerSchedule::new(&lp.power).expect("power"),
                path: ScanPath::new(&lp.path).expect("path"),
                radial: Radial::new(&RadialParams { kind: RadialKind::TopHat, radius_m: l.radius_m })
                    .expect("radial"),
            };
            let mut tr = RayTracer::new(rp, beam, &targets, DT).expect("tracer");
            let mut k = 0u64;
            for _ in 0..warm {
                tr.step(k as f64 * DT, (k + 1) as f64 * DT, &targets, &mut out).expect("step");
                k += 1;
            }
            let mut ray_steps = 0u64;
            let mut prev = tr.rays().len() as u64;
            reflections = 0;
            let t = Instant::now();
            for _ in 0..steps {
                let r = tr.step(k as f64 * DT, (k + 1) as f64 * DT, &targets, &mut out).expect("step");
                k += 1;
                ray_steps += prev + r.rays_created;
                prev = r.rays_in_flight as u64;
                reflections += r.reflections;
            }
            let s = t.elapsed().as_secs_f64();
            rates.push(ray_steps as f64 / s);
            in_flight.push(ray_steps as f64 / steps as f64);
        }
        let rate = median(rates);
        let moved = median(in_flight);
        // Fixed cost of a step with no ray in flight (the first level is created after the window):
        // the O(points) part of `step` (zeroing the point powers, the bookkeeping).
        let mut idle = Vec::new();
        for _ in 0..reps {
            let mut rp_off = rp.clone();
            rp_off.start_s = 1.0;
            let beam = Beam {
                power: PowerSchedule::new(&lp.power).expect("power"),
                path: ScanPath::new(&lp.path).expect("path"),
                radial: Radial::new(&RadialParams { kind: RadialKind::TopHat, radius_m: l.radius_m })
                    .expect("radial"),
            };
            let mut tr = RayTracer::new(&rp_off, beam, &targets, DT).expect("tracer");
            let t = Instant::now();
            for k in 0..steps {
                tr.step(k as f64 * DT, (k + 1) as f64 * DT, &targets, &mut out).expect("step");
            }
            idle.push(t.elapsed().as_secs_f64() / steps as f64);
        }
        let idle = median(idle);
        println!(
            "  {n}^3 cells: {np} points (setup {setup_s:.2} s, ray targets {targets_s:.3} s), {:.0} rays moved per step, \
             {:.1} reflections per step",
            moved,
            reflections as f64 / steps as f64
        );
        let per_step = moved / rate;
        println!(
            "    ray-steps per second (median of {reps} x {steps} steps): {rate:.3e}  ({:.3} ms per step, of which \
             {:.3} ms with no ray in flight; net of that {:.3e} ray-steps/s)",
            per_step * 1e3,
            idle * 1e3,
            moved / (per_step - idle).max(1e-12)
        );

        // Full thermal step with rays: share of the `sources` stage (the ray tracer) in the step.
        let mut shares = Vec::new();
        let mut per_step = Vec::new();
        for _ in 0..3 {
            let mut run = ThermalRun::new(&sc, p.clone()).expect("run");
            let mut st = Stages::new();
            for _ in 0..warm {
                run.step(None, &mut st).expect("step");
            }
            let mut st = Stages::new();
            let t = Instant::now();
            for _ in 0..steps {
                run.step(None, &mut st).expect("step");
            }
            let wall = t.elapsed().as_secs_f64();
            let rows = st.reduce(&world);
            let src = rows.iter().find(|r| r.name == "sources").map_or(0.0, |r| r.seconds_max);
            shares.push(src / wall);
            per_step.push(wall / steps as f64);
        }
        println!(
            "    thermal step with rays (median of 3 x {steps}): {:.3} ms, ray share {:.1} %",
            median(per_step) * 1e3,
            100.0 * median(shares)
        );
    }
}
