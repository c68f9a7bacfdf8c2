//! How a rank shares its machine (issue #18, item 5): MPI that yields the core while it waits,
//! and a thread pool per rank sized to the cores its node gives it, so that `mpirun -n 2` on a
//! 2-core machine runs 2 threads in all, not 4, and a competing process does not meet MPI
//! busy-polling at full priority.
//!
//! Both are defaults a user can override: `OMPI_MCA_mpi_yield_when_idle` and
//! `RAYON_NUM_THREADS` set in the environment win.

use mpi::traits::Communicator;

/// The Open MPI parameter that makes a waiting rank call `sched_yield` in its progress loop.
pub const YIELD_VAR: &str = "OMPI_MCA_mpi_yield_when_idle";

/// The environment variable that fixes the threads of every rank (rayon's own).
pub const THREADS_VAR: &str = "RAYON_NUM_THREADS";

/// Before MPI_Init: Open MPI yields when idle unless the environment says otherwise. Returns
/// the value in effect.
pub fn prefer_yield_when_idle() -> String {
    match std::env::var(YIELD_VAR) {
        Ok(v) if !v.is_empty() => v,
        _ => {
            std::env::set_var(YIELD_VAR, "1");
            "1".to_owned()
        }
    }
}

/// Threads per rank when the user has not chosen: the cores this process may use
/// (`available_parallelism`: affinity and cgroup quota), divided among the ranks that share
/// its node, at least one. A rank bound to its own cores gets at most those.
pub fn default_threads(visible_cores: usize, ranks_on_node: usize) -> usize {
    (visible_cores / ranks_on_node.max(1)).max(1)
}

/// After MPI_Init, before any parallel work: sizes rayon's global pool by [`default_threads`]
/// unless [`THREADS_VAR`] is set. Collective over `world` (it splits off the node's ranks).
pub fn size_thread_pool<C: Communicator>(world: &C) -> usize {
    let ranks_on_node = world.split_shared(world.rank()).size() as usize;
    if std::env::var(THREADS_VAR).map(|v| !v.is_empty()).unwrap_or(false) {
        return rayon::current_num_threads();
    }
    let visible = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let n = default_threads(visible, ranks_on_node);
    // The pool may exist already when a caller used rayon before; then it stays as it is.
    let _ = rayon::ThreadPoolBuilder::new().num_threads(n).build_global();
    rayon::current_num_threads()
}

#[cfg(test)]
mod tests {
    use super::default_threads;

    #[test]
    fn ranks_on_a_node_share_its_cores() {
        // The README's main job on this 2-core machine: one thread per rank, 2 in all.
        assert_eq!(default_threads(2, 2), 1);
        assert_eq!(default_threads(2, 1), 2);
        // Oversubscribed (3 ranks on 2 cores) and bound to one core: never zero.
        assert_eq!(default_threads(2, 3), 1);
        assert_eq!(default_threads(1, 2), 1);
        // A 64-core node with 4 ranks: 16 each; a remainder is left idle, not oversubscribed.
        assert_eq!(default_threads(64, 4), 16);
        assert_eq!(default_threads(10, 4), 2);
    }
}
