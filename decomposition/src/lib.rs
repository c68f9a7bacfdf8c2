//! Partitioning of nodes, material points and rays over MPI ranks.
//!
//! Generic over the solver: entities are identified by stable global ids, positions, cost
//! weights and opaque serializable payloads only. The distributed layout every solver array
//! follows is [`Layout`]: the first `n_owned` entries of a local array are owned by this rank,
//! the rest are ghosts, and both parts are sorted by global id so that every order-dependent
//! loop is rank-independent.
//!
//! A step of the solver uses the pieces in this order:
//!
//! 1. [`Partition::compute`] — weighted RCB over the points (once, and on [`rebalance`]);
//! 2. [`migrate()`] points ([`Placement::ByGid`]) and nodes ([`Placement::ByPosition`]) to their
//!    owners after motion;
//! 3. [`build_ghosts`] — layouts and [`HaloPlan`]s of both kinds;
//! 4. [`forward`] / [`reverse_add`] / [`forward_serialized`] during the step;
//! 5. [`DofNumbering`] and [`preallocation`] for PETSc matrices;
//! 6. [`gather_stats`] for the run summary.
//!
//! Every function taking a communicator is collective over it; when one rank detects bad
//! input, all ranks return an error ([`DecompError::RemoteFailure`] on the others), except
//! for the halo exchanges, which check their (SPMD-identical) array lengths locally before
//! sending anything.

mod comm;
pub mod error;
pub mod ghosts;
pub mod halo;
pub mod layout;
pub mod migrate;
pub mod numbering;
pub mod partition;
pub mod stats;

pub use error::{DecompError, Result};
pub use ghosts::{build_ghosts, plan_for_layout, Ghosts, Owned};
pub use halo::{forward, forward_serialized, reverse_add, GhostsAfter, HaloPlan, Neighbour};
pub use layout::Layout;
pub use migrate::{
    imbalance, migrate, rank_costs, rebalance, Entity, MigrationCounts, RebalanceReport,
    DEFAULT_IMBALANCE_THRESHOLD,
};
pub use numbering::{preallocation, row_offsets, DofNumbering, Preallocation};
pub use partition::{Aabb, Partition, Placement, Weighted};
pub use stats::{gather_stats, DecompositionStats, RankStats};
