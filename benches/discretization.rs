//! Discretization throughput: support search (6.36)–(6.37) and LME shape functions
//! (6.38)–(6.41) on ≥ 1e5 material points of a TetGen box mesh, plus memory per point.
//! `cargo bench --bench discretization` (plain main; median of a few repetitions).
//! Knobs: `MELTPOINT_BENCH_EDGE` (target edge, default 0.034 → ~1.06e5 points),
//! `MELTPOINT_BENCH_ALPHA` (initial α_ext).

use std::time::Instant;

use meltpoint::discretization::{evaluate_lme_on_supports, search_supports, Body, Cloud, ShapeParams};
use meltpoint::geometry::mesh_box;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let edge: f64 = std::env::var("MELTPOINT_BENCH_EDGE").ok().and_then(|s| s.parse().ok()).unwrap_or(0.034);
    let reps = 3;
    let t = Instant::now();
    let mesh = mesh_box([0.0; 3], [1.0; 3], edge).expect("mesh");
    let t_mesh = t.elapsed().as_secs_f64();
    let cloud = Cloud::from_bodies(&[Body { name: "box".into(), mesh, density: 7900.0 }]).expect("cloud");
    let np = cloud.n_points();
    println!(
        "box [0,1]³, target edge {edge}: {} nodes, {np} points (TetGen {t_mesh:.2} s), rayon threads {}",
        cloud.n_nodes(),
        rayon::current_num_threads()
    );
    let mut params = ShapeParams::default();
    if let Some(a) = std::env::var("MELTPOINT_BENCH_ALPHA").ok().and_then(|s| s.parse().ok()) {
        params.search.alpha_ext = a;
    }
    println!(
        "α_ext = {}, c_enla = {}, γ_LME = {}",
        params.search.alpha_ext, params.search.c_enla, params.lme.gamma
    );
    let prev = cloud.initial_supports().expect("supports");

    let mut ts = Vec::new();
    let mut supports = None;
    for _ in 0..reps {
        let t = Instant::now();
        let s = search_supports(
            &cloud.node_position,
            &cloud.node_gid,
            &cloud.point_position,
            &cloud.point_volume,
            &cloud.point_gid,
            &prev,
            &params.search,
        )
        .expect("search");
        ts.push(t.elapsed().as_secs_f64());
        supports = Some(s.0);
    }
    let supports = supports.unwrap();
    let t_search = median(ts);
    println!(
        "search:            {:>10.0} points/s  (median {t_search:.3} s of {reps})",
        np as f64 / t_search
    );

    let mut ts = Vec::new();
    let mut sf = None;
    for _ in 0..reps {
        let t = Instant::now();
        let s = evaluate_lme_on_supports(
            &cloud.node_position,
            &cloud.node_gid,
            &cloud.point_position,
            &cloud.point_gid,
            &prev,
            &supports,
            None,
            &params.lme,
        )
        .expect("lme");
        ts.push(t.elapsed().as_secs_f64());
        sf = Some(s);
    }
    let sf = sf.unwrap();
    let t_lme = median(ts);
    println!("LME (cold, λ = 0): {:>10.0} points/s  (median {t_lme:.3} s of {reps})", np as f64 / t_lme);

    let mut ts = Vec::new();
    for _ in 0..reps {
        let t = Instant::now();
        let s = evaluate_lme_on_supports(
            &cloud.node_position,
            &cloud.node_gid,
            &cloud.point_position,
            &cloud.point_gid,
            &prev,
            &supports,
            Some(&sf.lambda),
            &params.lme,
        )
        .expect("lme");
        ts.push(t.elapsed().as_secs_f64());
        std::hint::black_box(s);
    }
    let t_warm = median(ts);
    println!("LME (warm start):  {:>10.0} points/s  (median {t_warm:.3} s of {reps})", np as f64 / t_warm);

    let mut ts = Vec::new();
    let mut full = None;
    for _ in 0..reps {
        let t = Instant::now();
        let s = cloud.initial_shape_functions(&params).expect("shape functions");
        ts.push(t.elapsed().as_secs_f64());
        full = Some(s);
    }
    let full = full.unwrap();
    let t_full = median(ts);
    println!("search + LME:      {:>10.0} points/s  (median {t_full:.3} s of {reps})", np as f64 / t_full);
    println!("stats: {}", full.stats());
    println!(
        "memory: {:.0} B/point for supports + N + ∇N (local u32 + global u64 ids, offsets), {:.0} B/point with λ, r_p, β and counters; mean support {:.1}",
        full.support_bytes_per_point(),
        full.total_bytes_per_point(),
        full.stats().support_mean
    );
}
