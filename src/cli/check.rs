//! `meltpoint check SCENE`: validate and print the model.

use std::path::Path;

use mpi::traits::Communicator;

use super::CliError;
use crate::model::Model;

/// Validate `scene` with overrides and print the model it implies (rank 0).
pub fn run<C: Communicator>(world: &C, scene: &Path, set: &[String]) -> Result<(), CliError> {
    let loaded = crate::scene::load(scene, set)?;
    let model = Model::of(&loaded.scene);
    if world.rank() == 0 {
        println!("meltpoint check: {} — {}", loaded.source, loaded.scene.title);
        print!("{}", model.describe(&loaded.scene, world.size()));
        if loaded.scene.stack_test.is_some() {
            println!("  stack test    : distributed KSP solve + collective HDF5 round-trip");
        }
        println!("scene is valid");
    }
    Ok(())
}
