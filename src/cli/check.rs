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
            "  boundaries    : {} Robin nodes, {} fixed-temperature nodes",
            p.boundary.robin.len(),
            p.boundary.fixed.len()
        );
        if loaded.scene.laser.as_ref().is_some_and(|l| l.source == crate::scene::SourceModel::Rays) {
            let top_z = p.cloud.node_position.iter().map(|x| x[2]).fold(f64::NEG_INFINITY, f64::max);
            let sources = crate::solver::sources::Sources::new(&loaded.scene, &p, top_z)
                .map_err(|e| CliError::Scene(crate::scene::SceneError::new("laser", e)))?;
            if let Some(r) = &sources.rays {
                println!("  rays          : {}", r.describe(loaded.scene.time.dt_s));
            }
        }
    }
    println!("scene is valid");
    Ok(())
}
