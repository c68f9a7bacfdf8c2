//! Partitioning of nodes, material points and rays over MPI ranks.
//!
//! Generic over the solver: entities are identified by stable global ids and positions only.
//! The distributed layout every solver array follows is [`Layout`]: the first `n_owned`
//! entries of a local array are owned by this rank, the rest are ghosts, and both parts are
//! sorted by global id so that every order-dependent loop is rank-independent.

pub mod layout;
pub use layout::Layout;
