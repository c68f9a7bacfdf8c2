//! `meltpoint check SCENE`: validate, build the discretization, print the model.

use std::path::Path;

use mpi::traits::Communicator;

use super::CliError;
use crate::model::Model;

/// Validate `scene` with overrides, mesh it and compute its shape functions, and print the
/// model it implies with node/point counts and support/LME statistics (rank 0).
pub fn run<C: Communicator>(world: &C, scene: &Path, set: &[String]) -> Result<(), CliError> {
    let loaded = crate::scene::load(scene, set)?;
    let model = Model::of(&loaded.scene);
    if world.rank() != 0 {
        return Ok(());
    }
    println!("meltpoint check: {} — {}", loaded.source, loaded.scene.title);
    print!("{}", model.describe(&loaded.scene, world.size()));
    let beams = crate::solver::sources::beam_summaries(&loaded.scene)
        .map_err(|e| CliError::Scene(crate::scene::SceneError::new("laser", e)))?;
    for (i, b) in beams.iter().enumerate() {
        let who = if beams.len() > 1 { format!("beam {i}: ") } else { String::new() };
        let p = &b.path;
        let path = if p.tracks == 0 {
            "fixed spot".to_owned()
        } else {
            format!(
                "{} tracks, {:e} m scanned, laser on {:e} s, path ends at {:e} s",
                p.tracks, p.length_m, p.on_time_s, p.end_s
            )
        };
        println!(
            "  laser path    : {who}{path}; P = {} W emits {:e} J by time.end_s",
            b.power_w, b.emitted_j
        );
    }
    if loaded.scene.stack_test.is_some() {
        println!("  stack test    : distributed KSP solve + collective HDF5 round-trip");
    } else {
        let dir = scene.parent().map(Path::to_path_buf).unwrap_or_default();
        let t = std::time::Instant::now();
        let p =
            crate::setup::build(&loaded.scene, &dir).map_err(|e| CliError::Failed(format!("setup: {e}")))?;
        let st = p.shape.stats();
        println!(
            "  nodes/points  : {} / {} ({} bodies, built in {:.2} s)",
            p.cloud.n_nodes(),
            p.cloud.n_points(),
            p.bodies.len(),
            t.elapsed().as_secs_f64()
        );
        println!("  supports/LME  : {st}");
        println!(
            "  memory        : {:.0} bytes/point of supports, N and ∇N ({:.1} MiB)",
            p.shape.total_bytes_per_point(),
            p.shape.total_bytes_per_point() * p.cloud.n_points() as f64 / 1048576.0
        );
        println!(
            "  boundaries    : {} Robin nodes, {} radiating nodes, {} fixed-temperature nodes",
            p.boundary.robin.len(),
            p.boundary.radiation.len(),
            p.boundary.fixed.len()
        );
        print!("{}", conduction_rows_report(&p));
        let lit = loaded.scene.laser.as_ref().is_some_and(|l| {
            l.source == crate::scene::SourceModel::SurfaceFlux
                || l.layer_power == crate::scene::LayerPower::OnBody
        });
        if lit || loaded.scene.laser.as_ref().is_some_and(|l| l.source == crate::scene::SourceModel::Rays) {
            let top_z = p.cloud.node_position.iter().map(|x| x[2]).fold(f64::NEG_INFINITY, f64::max);
            let sources = crate::solver::sources::Sources::new(&loaded.scene, &p, top_z)
                .map_err(|e| CliError::Scene(crate::scene::SceneError::new("laser", e)))?;
            if let Some(r) = &sources.rays {
                println!("  rays          : {}", r.describe(loaded.scene.time.dt_s));
            }
            if let Some(line) = sources.describe_surface() {
                println!("  lit surface   : {line}");
            }
        }
    }
    println!("scene is valid");
    Ok(())
}

/// The conduction operator's distance from an M-matrix, row by row (geometry only, k = 1):
/// Σ_{J≠I}|K_IJ|/K_II (1 for an M-matrix row) and the positive off-diagonal mass
/// Σ_{J≠I} max(K_IJ, 0)/K_II, as median / 90th percentile / max per body (the first 8) and over
/// the rows at contacts between bodies. Rows far above 1 are where Galerkin OTM conduction
/// can undershoot (issue #14).
fn conduction_rows_report(p: &crate::setup::Problem) -> String {
    use rayon::prelude::*;
    let c = &p.cloud;
    let rows: Vec<crate::physics::thermal::ConductionRow> = (0..c.n_nodes())
        .into_par_iter()
        .map(|i| {
            crate::physics::thermal::conduction_row(
                &p.shape,
                &p.influence,
                &c.point_volume,
                |_| 1.0,
                &c.node_body,
                i,
            )
        })
        .collect();
    let stats = |sel: &dyn Fn(usize) -> bool| -> Option<String> {
        let mut r: Vec<f64> = (0..rows.len()).filter(|&i| sel(i)).map(|i| rows[i].row_ratio).collect();
        let mut q: Vec<f64> = (0..rows.len()).filter(|&i| sel(i)).map(|i| rows[i].positive_offdiag).collect();
        if r.is_empty() {
            return None;
        }
        r.sort_by(f64::total_cmp);
        q.sort_by(f64::total_cmp);
        let at = |v: &[f64], f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
        Some(format!(
            "{:>6} rows, row ratio {:.2} / {:.2} / {:.2}, positive off-diagonal {:.3} / {:.3} / {:.3}",
            r.len(),
            at(&r, 0.5),
            at(&r, 0.9),
            at(&r, 1.0),
            at(&q, 0.5),
            at(&q, 0.9),
            at(&q, 1.0)
        ))
    };
    let mut out = String::from("  conduction    : rows of K (6.15), median / p90 / max (an M-matrix row has ratio 1, no positive off-diagonal)\n");
    for (b, body) in p.bodies.iter().enumerate().take(8) {
        if let Some(l) = stats(&|i| c.node_body[i] as usize == b && !rows[i].contact) {
            out += &format!("    {:<12}: {l}\n", body.name);
        }
    }
    if p.bodies.len() > 8 {
        out += &format!("    ({} more bodies)\n", p.bodies.len() - 8);
    }
    if let Some(l) = stats(&|i| rows[i].contact) {
        out += &format!("    {:<12}: {l}\n", "at contacts");
    }
    out
}
