//! Typed errors of the decomposition crate.

use thiserror::Error;

/// Everything that can go wrong while partitioning, building ghosts, exchanging or migrating.
///
/// Collective operations agree on failure: when one rank detects bad input, every rank returns
/// an error (the others [`DecompError::RemoteFailure`]), so no rank is left waiting in a
/// collective call.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DecompError {
    /// Two arrays that must have one entry per entity differ in length.
    #[error("{what}: expected {expected} entries, got {got}")]
    LengthMismatch {
        /// Which argument.
        what: &'static str,
        /// Length implied by the other arguments.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A position component is NaN or infinite.
    #[error("entity {gid}: position {position:?} is not finite")]
    NonFinitePosition {
        /// Global id of the entity.
        gid: u64,
        /// The offending position.
        position: [f64; 3],
    },
    /// A cost weight is negative, NaN or infinite.
    #[error("entity {gid}: cost weight {weight} must be finite and non-negative")]
    BadWeight {
        /// Global id of the entity.
        gid: u64,
        /// The offending weight.
        weight: f64,
    },
    /// The same global id appears twice where ids must be unique.
    #[error("global id {gid} appears more than once ({what})")]
    DuplicateId {
        /// Which entity kind or argument.
        what: &'static str,
        /// The repeated id.
        gid: u64,
    },
    /// Owned global ids must be given strictly increasing.
    #[error("{what}: global ids must be strictly increasing (entry {index} is {gid} after {previous})")]
    Unsorted {
        /// Which argument.
        what: &'static str,
        /// Position of the first out-of-order entry.
        index: usize,
        /// Its id.
        gid: u64,
        /// The id before it.
        previous: u64,
    },
    /// A support refers to a node that no rank owns.
    #[error("support node {gid} is owned by no rank")]
    UnknownNode {
        /// The missing node id.
        gid: u64,
    },
    /// A support node is neither owned nor a ghost in the given node layout.
    #[error("support node {gid} is neither owned nor a ghost node on this rank")]
    NotLocal {
        /// The missing node id.
        gid: u64,
    },
    /// A numeric parameter is out of its range.
    #[error("{what} = {value} is invalid: {why}")]
    BadParameter {
        /// Parameter name.
        what: &'static str,
        /// Value given.
        value: f64,
        /// What is allowed.
        why: &'static str,
    },
    /// A local array's length does not match `layout.len() * width`.
    #[error("halo data has {got} values, plan needs {expected} ({n_local} entries x width {width})")]
    DataLength {
        /// Values given.
        got: usize,
        /// Values expected.
        expected: usize,
        /// Local entries (owned + ghost) of the plan.
        n_local: usize,
        /// Values per entry.
        width: usize,
    },
    /// A message would exceed MPI's 32-bit element count.
    #[error("message of {len} elements exceeds the MPI count limit")]
    MessageTooLarge {
        /// Number of elements.
        len: usize,
    },
    /// A payload failed to serialize or deserialize.
    #[error("payload (de)serialization failed: {0}")]
    Serialization(String),
    /// Another rank failed in the same collective operation.
    #[error("another rank failed in the same collective operation")]
    RemoteFailure,
}

/// Result type of this crate.
pub type Result<T> = std::result::Result<T, DecompError>;

/// Checks that `gids` is strictly increasing.
pub(crate) fn check_sorted(what: &'static str, gids: &[u64]) -> Result<()> {
    for (i, w) in gids.windows(2).enumerate() {
        if w[1] <= w[0] {
            if w[1] == w[0] {
                return Err(DecompError::DuplicateId { what, gid: w[0] });
            }
            return Err(DecompError::Unsorted { what, index: i + 1, gid: w[1], previous: w[0] });
        }
    }
    Ok(())
}

/// Checks that two lengths agree.
pub(crate) fn check_len(what: &'static str, expected: usize, got: usize) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(DecompError::LengthMismatch { what, expected, got })
    }
}

/// Checks that every position is finite.
pub(crate) fn check_positions(gids: &[u64], positions: &[[f64; 3]]) -> Result<()> {
    for (&gid, p) in gids.iter().zip(positions) {
        if !p.iter().all(|c| c.is_finite()) {
            return Err(DecompError::NonFinitePosition { gid, position: *p });
        }
    }
    Ok(())
}
