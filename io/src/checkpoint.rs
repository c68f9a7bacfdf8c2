//! Checkpoint files: written to a temporary name, renamed, `latest.h5` updated, last K kept.

use std::path::{Path, PathBuf};

use mpi::topology::SimpleCommunicator;
use mpi::traits::*;

use crate::error::{IoError, Result};
use crate::file::{AttrValue, ParFile};

/// Version of the checkpoint layout this crate writes and accepts.
pub const FORMAT_VERSION: u32 = 1;

/// Name of the symlink pointing at the newest checkpoint.
pub const LATEST_NAME: &str = "latest.h5";

/// Root attributes of a checkpoint.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckpointMeta {
    /// Time step index.
    pub step: u64,
    /// Simulated time in seconds.
    pub time: f64,
    /// Current time step size in seconds.
    pub dt: f64,
    /// Seed of the counter-based random generator.
    pub seed: u64,
    /// Full scene text (TOML) the run was started with.
    pub scene: String,
    /// Version string of the solver that wrote it.
    pub meltpoint_version: String,
}

/// `chk_<step zero-padded to 6>.h5`.
pub fn checkpoint_file_name(step: u64) -> String {
    format!("chk_{step:06}.h5")
}

/// The step of a final checkpoint file name (`chk_NNNNNN.h5`, at least 6 digits), else `None`.
pub fn parse_checkpoint_name(name: &str) -> Option<u64> {
    let digits = name.strip_prefix("chk_")?.strip_suffix(".h5")?;
    if digits.len() < 6 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

/// Steps to delete so that `current` plus the `keep - 1` newest other checkpoints remain.
///
/// The checkpoint just written is never deleted, even when older-numbered than others (a run
/// restarted from an earlier checkpoint); `keep == 0` is treated as 1.
pub fn retention_victims(existing: &[u64], current: u64, keep: usize) -> Vec<u64> {
    let mut others: Vec<u64> = existing.iter().copied().filter(|&s| s != current).collect();
    others.sort_unstable();
    others.dedup();
    let keep_others = keep.max(1) - 1;
    let n_delete = others.len().saturating_sub(keep_others);
    others.truncate(n_delete);
    others
}

/// Writes checkpoints into one directory.
#[derive(Clone, Debug)]
pub struct CheckpointWriter {
    dir: PathBuf,
    keep: usize,
}

/// A checkpoint being written: add groups and columns through [`PendingCheckpoint::file`],
/// then [`PendingCheckpoint::commit`].
pub struct PendingCheckpoint {
    file: ParFile,
    comm: SimpleCommunicator,
    tmp: PathBuf,
    dir: PathBuf,
    step: u64,
    keep: usize,
}

impl CheckpointWriter {
    /// A writer into `dir` keeping the last `keep` (≥ 1) checkpoints.
    pub fn new(dir: impl Into<PathBuf>, keep: usize) -> Result<Self> {
        if keep == 0 {
            return Err(IoError::invalid("CheckpointWriter", "keep must be at least 1"));
        }
        Ok(Self { dir: dir.into(), keep })
    }

    /// The checkpoint directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Starts checkpoint `meta.step` (collective): creates the directory (rank 0), removes the
    /// sidecar files a killed writer can leave next to a temporary checkpoint
    /// (`chk_NNNNNN.h5.tmp.*`, e.g. MPI-IO's `.locktest.N` lock probe), creates
    /// `chk_NNNNNN.h5.tmp` and writes the root attributes.
    pub fn begin<C: Communicator>(&self, comm: &C, meta: &CheckpointMeta) -> Result<PendingCheckpoint> {
        let comm = comm.duplicate();
        let made = if comm.rank() == 0 {
            std::fs::create_dir_all(&self.dir)
                .map_err(|e| IoError::fs("create_dir_all", &self.dir, e))
                .map(|()| remove_sidecars(&self.dir))
        } else {
            Ok(())
        };
        root_status(&comm, "create checkpoint directory", made)?;
        let tmp = self.dir.join(format!("{}.tmp", checkpoint_file_name(meta.step)));
        let mut file = ParFile::create(&comm, &tmp)?;
        let attrs = [
            ("format_version", AttrValue::U32(FORMAT_VERSION)),
            ("meltpoint_version", AttrValue::Str(meta.meltpoint_version.clone())),
            ("step", AttrValue::U64(meta.step)),
            ("time", AttrValue::F64(meta.time)),
            ("dt", AttrValue::F64(meta.dt)),
            ("seed", AttrValue::U64(meta.seed)),
            ("scene", AttrValue::Str(meta.scene.clone())),
            ("writer_ranks", AttrValue::U64(comm.size() as u64)),
        ];
        for (name, value) in &attrs {
            file.set_attr("/", name, value)?;
        }
        Ok(PendingCheckpoint { file, comm, tmp, dir: self.dir.clone(), step: meta.step, keep: self.keep })
    }
}

/// Removes `chk_*.h5.tmp.*` in `dir`: files MPI-IO creates beside a file it opens (the lock
/// probe `<file>.locktest.<n>`) and deletes again, left behind when a writer is killed in
/// between. Best effort: a file that cannot be removed stays.
fn remove_sidecars(dir: &Path) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with("chk_") && name.contains(".h5.tmp.") {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

impl std::fmt::Debug for PendingCheckpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PendingCheckpoint")
            .field("tmp", &self.tmp)
            .field("step", &self.step)
            .field("keep", &self.keep)
            .finish()
    }
}

impl PendingCheckpoint {
    /// The file, to add groups (`nodes/`, `points/`, ...), columns and attributes.
    pub fn file(&mut self) -> &mut ParFile {
        &mut self.file
    }

    /// Closes the file, then (after a barrier) rank 0 flushes it to disk (fsync), renames it to
    /// `chk_NNNNNN.h5`, points
    /// `latest.h5` at it (temporary symlink renamed over the old one) and deletes old
    /// checkpoints. Collective; every rank gets rank 0's outcome. Returns the final path.
    pub fn commit(self) -> Result<PathBuf> {
        let PendingCheckpoint { file, comm, tmp, dir, step, keep } = self;
        file.close()?;
        comm.barrier();
        let name = checkpoint_file_name(step);
        let fin = dir.join(&name);
        let done = if comm.rank() == 0 { publish(&dir, &tmp, &fin, &name, step, keep) } else { Ok(()) };
        root_status(&comm, "publish checkpoint", done)?;
        Ok(fin)
    }
}

/// Rank 0's file-system work of [`PendingCheckpoint::commit`].
fn publish(dir: &Path, tmp: &Path, fin: &Path, name: &str, step: u64, keep: usize) -> Result<()> {
    // The data must be on disk before the name says the checkpoint is complete (a rename is
    // atomic against a killed process, but not against an OS crash or a power loss).
    std::fs::File::open(tmp).and_then(|f| f.sync_all()).map_err(|e| IoError::fs("fsync", tmp, e))?;
    std::fs::rename(tmp, fin).map_err(|e| IoError::fs("rename", tmp, e))?;
    let link_tmp = dir.join(format!(".{LATEST_NAME}.tmp"));
    match std::fs::remove_file(&link_tmp) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(IoError::fs("remove", &link_tmp, e)),
    }
    std::os::unix::fs::symlink(name, &link_tmp).map_err(|e| IoError::fs("symlink", &link_tmp, e))?;
    let latest = dir.join(LATEST_NAME);
    std::fs::rename(&link_tmp, &latest).map_err(|e| IoError::fs("rename", &link_tmp, e))?;
    // Persist the directory entries (the renames) too.
    std::fs::File::open(dir).and_then(|d| d.sync_all()).map_err(|e| IoError::fs("fsync", dir, e))?;
    let existing = list_checkpoints(dir)?;
    for victim in retention_victims(&existing, step, keep) {
        let p = dir.join(checkpoint_file_name(victim));
        std::fs::remove_file(&p).map_err(|e| IoError::fs("remove", &p, e))?;
    }
    Ok(())
}

/// Steps of the final checkpoints (`chk_NNNNNN.h5`) in `dir`, ascending.
pub fn list_checkpoints(dir: &Path) -> Result<Vec<u64>> {
    let rd = std::fs::read_dir(dir).map_err(|e| IoError::fs("read_dir", dir, e))?;
    let mut steps = Vec::new();
    for entry in rd {
        let entry = entry.map_err(|e| IoError::fs("read_dir", dir, e))?;
        if let Some(s) = entry.file_name().to_str().and_then(parse_checkpoint_name) {
            steps.push(s);
        }
    }
    steps.sort_unstable();
    Ok(steps)
}

/// Broadcasts rank 0's success or failure so that all ranks return the same outcome.
fn root_status(comm: &SimpleCommunicator, op: &str, local: Result<()>) -> Result<()> {
    let mut flag: u8 = u8::from(local.is_err());
    comm.process_at_rank(0).broadcast_into(&mut flag);
    match local {
        Err(e) => Err(e),
        Ok(()) if flag != 0 => Err(IoError::Mpi { op: op.into(), detail: "failed on rank 0".into() }),
        Ok(()) => Ok(()),
    }
}

/// An opened, validated checkpoint.
#[derive(Debug)]
pub struct CheckpointReader {
    file: ParFile,
    meta: CheckpointMeta,
}

impl CheckpointReader {
    /// Opens `path` (a `chk_*.h5` or `latest.h5`) collectively, checks `format_version`
    /// against [`FORMAT_VERSION`], reads the root attributes and checks that every dataset or
    /// group in `required` exists.
    pub fn open<C: Communicator>(comm: &C, path: impl AsRef<Path>, required: &[&str]) -> Result<Self> {
        let file = ParFile::open(comm, path.as_ref())?;
        let found = file.attr_u64("/", "format_version")?;
        if found != u64::from(FORMAT_VERSION) {
            return Err(IoError::FormatVersion {
                path: file.path().to_path_buf(),
                found: u32::try_from(found).unwrap_or(u32::MAX),
                expected: FORMAT_VERSION,
            });
        }
        let meta = CheckpointMeta {
            step: file.attr_u64("/", "step")?,
            time: file.attr_f64("/", "time")?,
            dt: file.attr_f64("/", "dt")?,
            seed: file.attr_u64("/", "seed")?,
            scene: file.attr_str("/", "scene")?,
            meltpoint_version: file.attr_str("/", "meltpoint_version")?,
        };
        if file.columns().is_empty() && !file.exists(crate::file::META_GROUP)? {
            return Err(IoError::Corrupt {
                path: file.path().to_path_buf(),
                dataset: crate::file::META_GROUP.into(),
                detail: "no column index: the writer did not finish".into(),
            });
        }
        for r in required {
            if !file.exists(r)? {
                return Err(IoError::Missing {
                    path: file.path().to_path_buf(),
                    dataset: r.trim_matches('/').to_string(),
                });
            }
        }
        Ok(Self { file, meta })
    }

    /// The root attributes.
    pub fn meta(&self) -> &CheckpointMeta {
        &self.meta
    }

    /// The file, to read columns (`read_rows` with any partition) and attributes.
    pub fn file(&mut self) -> &mut ParFile {
        &mut self.file
    }

    /// Closes the file.
    pub fn close(self) -> Result<()> {
        self.file.close()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_zero_padded_and_parse_back() {
        assert_eq!(checkpoint_file_name(10), "chk_000010.h5");
        assert_eq!(checkpoint_file_name(1_234_567), "chk_1234567.h5");
        assert_eq!(parse_checkpoint_name("chk_000010.h5"), Some(10));
        assert_eq!(parse_checkpoint_name("chk_1234567.h5"), Some(1_234_567));
        assert_eq!(parse_checkpoint_name("chk_000010.h5.tmp"), None);
        assert_eq!(parse_checkpoint_name("chk_10.h5"), None);
        assert_eq!(parse_checkpoint_name("latest.h5"), None);
        assert_eq!(parse_checkpoint_name("chk_00001a.h5"), None);
    }

    #[test]
    fn retention_keeps_current_and_newest() {
        assert_eq!(retention_victims(&[1, 2, 3], 3, 2), vec![1]);
        assert_eq!(retention_victims(&[1, 2, 3, 4, 5], 5, 2), vec![1, 2, 3]);
        assert_eq!(retention_victims(&[1, 2], 2, 2), Vec::<u64>::new());
        assert_eq!(retention_victims(&[3], 3, 1), Vec::<u64>::new());
        assert_eq!(retention_victims(&[1, 2, 3], 3, 1), vec![1, 2]);
        // Restarted from an earlier step: the new one survives, the oldest others go.
        assert_eq!(retention_victims(&[10, 20, 30, 15], 15, 2), vec![10, 20]);
        assert_eq!(retention_victims(&[1, 2], 2, 0), vec![1]);
    }
}
