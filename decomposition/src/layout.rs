//! Owned-then-ghost local layout of a distributed entity set.

use serde::{Deserialize, Serialize};

/// Local layout of one entity kind (nodes, material points) on one rank.
///
/// Local index `i < n_owned` is owned; `i >= n_owned` is a ghost copy. `global_ids` is
/// strictly increasing within each of the two parts (DESIGN, "Parallel model"), so every
/// order-dependent loop over a local array is rank-layout independent.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Layout {
    /// Global id of every local entry, owned first, then ghosts.
    pub global_ids: Vec<u64>,
    /// Number of owned entries at the front of `global_ids`.
    pub n_owned: usize,
    /// Owner rank of every ghost, aligned with `global_ids[n_owned..]`.
    pub ghost_owners: Vec<usize>,
}

impl Layout {
    /// A layout that owns every entry `0..n` (the one-rank case).
    pub fn serial(n: usize) -> Self {
        Self { global_ids: (0..n as u64).collect(), n_owned: n, ghost_owners: Vec::new() }
    }

    /// Number of local entries (owned + ghost).
    pub fn len(&self) -> usize {
        self.global_ids.len()
    }

    /// True when the rank holds no entries at all.
    pub fn is_empty(&self) -> bool {
        self.global_ids.is_empty()
    }

    /// Number of ghost entries.
    pub fn n_ghost(&self) -> usize {
        self.global_ids.len().saturating_sub(self.n_owned)
    }

    /// Global ids of the owned entries.
    pub fn owned(&self) -> &[u64] {
        &self.global_ids[..self.n_owned.min(self.global_ids.len())]
    }

    /// Global ids of the ghost entries.
    pub fn ghosts(&self) -> &[u64] {
        &self.global_ids[self.n_owned.min(self.global_ids.len())..]
    }

    /// Local index of `gid` (owned or ghost), by binary search in each part.
    pub fn local_index(&self, gid: u64) -> Option<usize> {
        if let Ok(i) = self.owned().binary_search(&gid) {
            return Some(i);
        }
        self.ghosts().binary_search(&gid).ok().map(|i| i + self.n_owned)
    }

    /// Owner rank of local entry `i`, given this rank's id (`None` when out of range).
    pub fn owner_of_local(&self, i: usize, my_rank: usize) -> Option<usize> {
        if i < self.n_owned {
            Some(my_rank)
        } else {
            self.ghost_owners.get(i - self.n_owned).copied()
        }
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
        assert_eq!(l.n_ghost(), 0);
    }

    #[test]
    fn local_index_searches_owned_then_ghosts() {
        let l = Layout { global_ids: vec![2, 5, 9, 1, 7], n_owned: 3, ghost_owners: vec![0, 2] };
        assert_eq!(l.local_index(5), Some(1));
        assert_eq!(l.local_index(1), Some(3));
        assert_eq!(l.local_index(7), Some(4));
        assert_eq!(l.local_index(3), None);
        assert_eq!(l.owner_of_local(4, 1), Some(2));
        assert_eq!(l.owner_of_local(0, 1), Some(1));
        assert_eq!(l.owner_of_local(9, 1), None);
    }
}
