//! Owned-then-ghost local layout of a distributed entity set.

use serde::{Deserialize, Serialize};

/// Local layout of one entity kind (nodes, material points) on one rank.
///
/// Local index `i < n_owned` is owned; `i >= n_owned` is a ghost copy. `global_ids` is
/// strictly increasing within each of the two parts (DESIGN, "Parallel model").
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Layout {
    /// Global id of every local entry, owned first, then ghosts.
    pub global_ids: Vec<u64>,
    /// Number of owned entries at the front of `global_ids`.
    pub n_owned: usize,
}

impl Layout {
    /// A layout that owns every entry `0..n` (the one-rank case).
    pub fn serial(n: usize) -> Self {
        Self { global_ids: (0..n as u64).collect(), n_owned: n }
    }

    /// Number of local entries (owned + ghost).
    pub fn len(&self) -> usize {
        self.global_ids.len()
    }

    /// True when the rank holds no entries at all.
    pub fn is_empty(&self) -> bool {
        self.global_ids.is_empty()
    }

    /// Global ids of the owned entries.
    pub fn owned(&self) -> &[u64] {
        &self.global_ids[..self.n_owned]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serial_layout_owns_everything_in_id_order() {
        let l = Layout::serial(5);
        assert_eq!(l.len(), 5);
        assert_eq!(l.owned(), &[0, 1, 2, 3, 4]);
    }
}
