//! Pure row-layout arithmetic: offsets from counts, even partitions, and which writer chunks a
//! read range touches.

use std::ops::Range;

/// Exclusive prefix sum: `offsets[r] = counts[0] + … + counts[r-1]`, plus the total.
///
/// This is what the MPI exclusive scan computes in parallel; it is used to check a stored
/// chunk table and in tests.
pub fn exclusive_offsets(counts: &[u64]) -> (Vec<u64>, u64) {
    let mut total = 0u64;
    let offsets = counts
        .iter()
        .map(|&c| {
            let o = total;
            total += c;
            o
        })
        .collect();
    (offsets, total)
}

/// The contiguous block of `total` rows that `rank` of `ranks` owns when rows are spread as
/// evenly as possible (the first `total % ranks` ranks get one more). Used by readers whose
/// rank count differs from the writer's.
pub fn even_partition(total: u64, ranks: u64, rank: u64) -> Range<u64> {
    if ranks == 0 || rank >= ranks {
        return 0..0;
    }
    let base = total / ranks;
    let extra = total % ranks;
    let start = rank * base + rank.min(extra);
    let len = base + u64::from(rank < extra);
    start..start + len
}

/// One writer rank's share of a dataset, as stored in the chunk table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChunkEntry {
    /// First global row.
    pub offset: u64,
    /// Number of rows.
    pub count: u64,
    /// XXH64 of the chunk's data as little-endian bytes, row-major.
    pub hash: u64,
}

/// Checks that `table` tiles `0..rows` in order without gaps or overlaps.
///
/// Returns a description of the first inconsistency.
pub fn check_table(table: &[ChunkEntry], rows: u64) -> Result<(), String> {
    let mut next = 0u64;
    for (i, e) in table.iter().enumerate() {
        if e.offset != next {
            return Err(format!("chunk {i} starts at row {} but the previous one ends at {next}", e.offset));
        }
        next = e.offset.checked_add(e.count).ok_or_else(|| format!("chunk {i} overflows"))?;
    }
    if next != rows {
        return Err(format!("chunks cover {next} rows but the dataset has {rows}"));
    }
    Ok(())
}

/// Indices of the chunks of a valid table (see [`check_table`]) that intersect `rows`.
/// Empty chunks and an empty range touch nothing.
pub fn chunks_touching(table: &[ChunkEntry], rows: Range<u64>) -> Range<usize> {
    if rows.start >= rows.end {
        return 0..0;
    }
    let first = table.partition_point(|e| e.offset + e.count <= rows.start);
    let last = table.partition_point(|e| e.offset < rows.end);
    if first >= last {
        0..0
    } else {
        first..last
    }
}

/// The union of the rows of `chunks` (contiguous, since a valid table tiles the rows).
pub fn chunk_span(table: &[ChunkEntry], chunks: Range<usize>) -> Range<u64> {
    if chunks.is_empty() {
        return 0..0;
    }
    let start = table[chunks.start].offset;
    let last = &table[chunks.end - 1];
    start..last.offset + last.count
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(counts: &[u64]) -> Vec<ChunkEntry> {
        let (offs, _) = exclusive_offsets(counts);
        offs.iter().zip(counts).map(|(&offset, &count)| ChunkEntry { offset, count, hash: 0 }).collect()
    }

    #[test]
    fn exclusive_offsets_are_prefix_sums() {
        assert_eq!(exclusive_offsets(&[5, 0, 3, 7]), (vec![0, 5, 5, 8], 15));
        assert_eq!(exclusive_offsets(&[]), (vec![], 0));
    }

    #[test]
    fn even_partition_tiles_and_balances() {
        for total in [0u64, 1, 7, 10, 11] {
            for ranks in 1u64..5 {
                let parts: Vec<_> = (0..ranks).map(|r| even_partition(total, ranks, r)).collect();
                assert_eq!(parts[0].start, 0);
                assert_eq!(parts.last().map(|p| p.end), Some(total));
                for w in parts.windows(2) {
                    assert_eq!(w[0].end, w[1].start);
                }
                let lens: Vec<u64> = parts.iter().map(|p| p.end - p.start).collect();
                let (mn, mx) = (lens.iter().min().copied(), lens.iter().max().copied());
                assert!(mx.unwrap_or(0) - mn.unwrap_or(0) <= 1);
            }
        }
        assert_eq!(even_partition(10, 3, 0), 0..4);
        assert_eq!(even_partition(10, 3, 1), 4..7);
        assert_eq!(even_partition(10, 3, 2), 7..10);
        assert_eq!(even_partition(10, 3, 3), 0..0);
    }

    #[test]
    fn check_table_finds_gaps_and_wrong_totals() {
        assert!(check_table(&table(&[3, 0, 4]), 7).is_ok());
        assert!(check_table(&table(&[3, 4]), 8).is_err());
        let mut t = table(&[3, 4]);
        t[1].offset = 2;
        assert!(check_table(&t, 7).is_err());
        assert!(check_table(&[], 0).is_ok());
    }

    #[test]
    fn chunks_touching_selects_overlaps_only() {
        let t = table(&[5, 0, 3, 7]); // rows 0..5, 5..5, 5..8, 8..15
        assert_eq!(chunks_touching(&t, 0..5), 0..1);
        assert_eq!(chunks_touching(&t, 4..6), 0..3);
        assert_eq!(chunks_touching(&t, 5..6), 2..3);
        assert_eq!(chunks_touching(&t, 7..9), 2..4);
        assert_eq!(chunks_touching(&t, 0..15), 0..4);
        assert_eq!(chunks_touching(&t, 3..3), 0..0);
        assert_eq!(chunk_span(&t, 2..4), 5..15);
        assert_eq!(chunk_span(&t, 0..3), 0..8);
        assert_eq!(chunk_span(&t, 1..1), 0..0);
    }
}
