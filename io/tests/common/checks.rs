//! Multi-rank checks of meltpoint-io against the real parallel HDF5 and MPI.
//!
//! Shared by `examples/io_mpi_check.rs` (run under `mpirun -n N`) and
//! `tests/mpi_roundtrip.rs` (one MPI singleton rank under `cargo test`).
//! Every check runs on all ranks in the same order; its outcome is agreed with an
//! all-reduce, so every rank counts the same passes and failures.

use std::path::{Path, PathBuf};

use meltpoint_io::checkpoint::{list_checkpoints, LATEST_NAME};
use meltpoint_io::layout::even_partition;
use meltpoint_io::{
    exclusive_offsets, ArrayData, AttrValue, CheckpointMeta, CheckpointReader, CheckpointWriter, ElementKind,
    IoError, ParFile, PointArray, PointGrid, QoiTable, TransferMode, XdmfSeries, FORMAT_VERSION,
};
use mpi::collective::SystemOperation;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;

type Check = Result<(), String>;

fn ensure(cond: bool, msg: impl FnOnce() -> String) -> Check {
    if cond {
        Ok(())
    } else {
        Err(msg())
    }
}

fn io<T>(r: meltpoint_io::Result<T>, what: &str) -> Result<T, String> {
    r.map_err(|e| format!("{what}: {e}"))
}

/// Rows rank `r` writes in the distributed-dataset checks.
fn count_of(rank: i32) -> u64 {
    4 + 3 * rank as u64
}

fn pos_value(gid: u64, c: u64) -> f64 {
    gid as f64 * 10.0 + c as f64 + 0.25
}

fn id_value(gid: u64) -> u64 {
    gid * 7 + 1
}

fn signed_value(gid: u64) -> i64 {
    -(gid as i64) * 3
}

fn flag_value(gid: u64) -> u8 {
    (gid % 251) as u8
}

fn temp_value(gid: u64) -> f64 {
    300.0 + gid as f64 * 0.5
}

struct Layout {
    counts: Vec<u64>,
    offsets: Vec<u64>,
    total: u64,
}

fn layout(size: i32, count: impl Fn(i32) -> u64) -> Layout {
    let counts: Vec<u64> = (0..size).map(count).collect();
    let (offsets, total) = exclusive_offsets(&counts);
    Layout { counts, offsets, total }
}

fn positions(rows: std::ops::Range<u64>) -> Vec<f64> {
    rows.flat_map(|g| (0..3).map(move |c| pos_value(g, c))).collect()
}

fn check_positions(data: &[f64], rows: std::ops::Range<u64>) -> Check {
    let expect = positions(rows.clone());
    ensure(data.len() == expect.len(), || {
        format!("rows {rows:?}: got {} values, expected {}", data.len(), expect.len())
    })?;
    for (i, (a, b)) in data.iter().zip(&expect).enumerate() {
        ensure(a == b, || format!("rows {rows:?}: value {i} is {a}, expected {b}"))?;
    }
    Ok(())
}

struct Runner<'a> {
    world: &'a SimpleCommunicator,
    passed: u32,
    failed: u32,
}

impl Runner<'_> {
    fn run(&mut self, name: &str, f: impl FnOnce() -> Check) {
        let local = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f))
            .unwrap_or_else(|_| Err("panicked".into()));
        let ok = i32::from(local.is_ok());
        let mut all = 0i32;
        self.world.all_reduce_into(&ok, &mut all, SystemOperation::min());
        if let Err(msg) = &local {
            eprintln!("[rank {}] {name}: {msg}", self.world.rank());
        }
        if all == 1 {
            self.passed += 1;
            if self.world.rank() == 0 {
                println!("PASS {name}");
            }
        } else {
            self.failed += 1;
            if self.world.rank() == 0 {
                println!("FAIL {name}");
            }
        }
        self.world.barrier();
    }
}

fn copy_on_root(world: &SimpleCommunicator, from: &Path, to: &Path) -> Check {
    let r = if world.rank() == 0 {
        std::fs::copy(from, to).map(|_| ()).map_err(|e| format!("copy: {e}"))
    } else {
        Ok(())
    };
    world.barrier();
    r
}

fn meta(step: u64) -> CheckpointMeta {
    CheckpointMeta {
        step,
        time: step as f64 * 1.0e-8,
        dt: 1.0e-8,
        seed: 42,
        scene: format!("[scene]\nname = \"two-particles\"\nstep = {step}\n"),
        meltpoint_version: "0.1.0-test".into(),
    }
}

/// Writes a checkpoint with the four solver groups; rays have rank-dependent counts
/// (rank 1 owns none).
fn write_checkpoint(world: &SimpleCommunicator, w: &CheckpointWriter, step: u64) -> Result<PathBuf, String> {
    let rank = world.rank();
    let lay = layout(world.size(), count_of);
    let rows = lay.offsets[rank as usize]..lay.offsets[rank as usize] + lay.counts[rank as usize];
    let mut p = io(w.begin(world, &meta(step)), "begin")?;
    let f = p.file();
    for g in ["nodes", "points", "rays", "partition"] {
        io(f.create_group(g), "create_group")?;
    }
    let temps: Vec<f64> = rows.clone().map(|g| temp_value(g) + step as f64).collect();
    io(f.write_column("nodes/temperature", 1, &temps), "temperature")?;
    io(f.write_column("nodes/positions", 3, &positions(rows.clone())), "positions")?;
    let ids: Vec<u64> = rows.clone().map(id_value).collect();
    io(f.write_column("nodes/id", 1, &ids), "id")?;
    io(f.write_column("points/positions", 3, &positions(rows.clone())), "points")?;
    let rays: Vec<f64> = if rank == 1 { vec![] } else { vec![1.5; 2] };
    io(f.write_column("rays/energy", 1, &rays), "rays")?;
    let owner: Vec<i64> = rows.map(|_| i64::from(rank)).collect();
    io(f.write_column("partition/node_owner", 1, &owner), "owner")?;
    io(f.set_attr("partition", "method", &AttrValue::Str("rcb".into())), "attr")?;
    io(p.commit(), "commit")
}

/// Shows the error message a user would see (rank 0 only).
fn note(rank: i32, e: &IoError) -> Check {
    if rank == 0 {
        println!("  -> {e}");
    }
    Ok(())
}

fn required_names() -> [&'static str; 5] {
    ["nodes/temperature", "nodes/positions", "points/positions", "rays/energy", "partition"]
}

/// Runs every check; returns (passed, failed), identical on all ranks.
pub fn run_all(world: &SimpleCommunicator, dir: &Path) -> (u32, u32) {
    let rank = world.rank();
    let size = world.size();
    let mut r = Runner { world, passed: 0, failed: 0 };
    let lay = layout(size, count_of);
    let my_rows = lay.offsets[rank as usize]..lay.offsets[rank as usize] + lay.counts[rank as usize];
    let data_path = dir.join("columns.h5");
    // points/temperature: rank 1 writes no rows.
    let pt_count = |q: i32| if q == 1 { 0 } else { 5 };
    let pt_lay = layout(size, pt_count);

    r.run("collective write of distributed columns", || {
        let mut f = io(ParFile::create(world, &data_path), "create")?;
        io(f.write_column("nodes/positions", 3, &positions(my_rows.clone())), "positions")?;
        let mode = f.last_transfer_mode();
        ensure(mode == TransferMode::Collective, || format!("HDF5 reports transfer mode {mode:?}"))?;
        let ids: Vec<u64> = my_rows.clone().map(id_value).collect();
        io(f.write_column("nodes/id", 1, &ids), "id")?;
        let s: Vec<i64> = my_rows.clone().map(signed_value).collect();
        io(f.write_column("nodes/signed", 1, &s), "signed")?;
        let fl: Vec<u8> = my_rows.clone().map(flag_value).collect();
        io(f.write_column("nodes/flag", 1, &fl), "flag")?;
        let po = pt_lay.offsets[rank as usize];
        let pts: Vec<f64> = (po..po + pt_count(rank)).map(temp_value).collect();
        io(f.write_column("points/temperature", 1, &pts), "points")?;
        io(f.write_text("scene", "[laser]\npower = 200.0 # W\nα = \"ü\"\n"), "text")?;
        io(f.set_attr("/", "step", &AttrValue::U64(17)), "attr")?;
        io(f.set_attr("/", "time", &AttrValue::F64(1.25e-7)), "attr")?;
        io(f.set_attr("/", "offset", &AttrValue::I64(-5)), "attr")?;
        io(f.set_attr("/", "version", &AttrValue::U32(3)), "attr")?;
        io(f.set_attr("/", "name", &AttrValue::Str("melt pool".into())), "attr")?;
        io(f.set_attr("/", "empty", &AttrValue::Str(String::new())), "attr")?;
        io(f.set_attr("nodes", "units", &AttrValue::Str("m".into())), "attr")?;
        let big: String = (0..100_000).map(|i| char::from(b'a' + (i % 26) as u8)).collect();
        io(f.set_attr("/", "big", &AttrValue::Str(big)), "100 kB attribute")?;
        io(f.close(), "close")
    });

    r.run("a column with no rows on any rank (no ray in flight) writes and reads back", || {
        let path = dir.join("empty.h5");
        let mut f = io(ParFile::create(world, &path), "create")?;
        io(f.write_column("rays/positions", 3, &Vec::<f64>::new()), "empty positions")?;
        io(f.write_column("rays/level", 1, &Vec::<u64>::new()), "empty level")?;
        io(f.close(), "close")?;
        let mut f = io(ParFile::open(world, &path), "open")?;
        let info = io(f.column_info("rays/positions"), "info")?;
        ensure(info.rows == 0 && info.width == 3, || format!("info {info:?}"))?;
        let x = io(f.read_rows::<f64>("rays/positions", 0..0), "read")?;
        let l = io(f.read_all::<u64>("rays/level"), "read all")?;
        ensure(x.is_empty() && l.is_empty(), || format!("{x:?} {l:?}"))?;
        io(f.close(), "close")
    });

    r.run("each rank reads back its own rows", || {
        let mut f = io(ParFile::open(world, &data_path), "open")?;
        let p = io(f.read_rows::<f64>("nodes/positions", my_rows.clone()), "read")?;
        check_positions(&p, my_rows.clone())?;
        let ids = io(f.read_rows::<u64>("nodes/id", my_rows.clone()), "read id")?;
        ensure(ids == my_rows.clone().map(id_value).collect::<Vec<_>>(), || format!("ids {ids:?}"))?;
        let s = io(f.read_rows::<i64>("nodes/signed", my_rows.clone()), "read signed")?;
        ensure(s == my_rows.clone().map(signed_value).collect::<Vec<_>>(), || format!("signed {s:?}"))?;
        let fl = io(f.read_rows::<u8>("nodes/flag", my_rows.clone()), "read flag")?;
        ensure(fl == my_rows.clone().map(flag_value).collect::<Vec<_>>(), || format!("flag {fl:?}"))?;
        let mode = f.last_transfer_mode();
        ensure(mode == TransferMode::Collective, || format!("read transfer mode {mode:?}"))?;
        io(f.close(), "close")
    });

    r.run("writer offsets and counts are stored", || {
        let mut f = io(ParFile::open(world, &data_path), "open")?;
        let info = io(f.column_info("nodes/positions"), "info")?;
        ensure(info.kind == ElementKind::F64 && info.width == 3 && info.rows == lay.total, || {
            format!("info {info:?}")
        })?;
        ensure(info.writer_counts() == lay.counts, || format!("counts {:?}", info.writer_counts()))?;
        ensure(info.writer_offsets() == lay.offsets, || format!("offsets {:?}", info.writer_offsets()))?;
        let pi = io(f.column_info("points/temperature"), "info")?;
        ensure(pi.writer_counts() == pt_lay.counts && pi.rows == pt_lay.total, || {
            format!("points counts {:?}", pi.writer_counts())
        })?;
        let mut cols = f.columns().to_vec();
        cols.sort();
        ensure(
            cols == [
                "nodes/flag",
                "nodes/id",
                "nodes/positions",
                "nodes/signed",
                "points/temperature",
                "scene",
            ],
            || format!("index {cols:?}"),
        )?;
        io(f.close(), "close")
    });

    r.run("rank 0 reads everything, others nothing", || {
        let mut f = io(ParFile::open(world, &data_path), "open")?;
        let rows = if rank == 0 { 0..lay.total } else { 0..0 };
        let p = io(f.read_rows::<f64>("nodes/positions", rows.clone()), "read")?;
        check_positions(&p, rows)?;
        let all = io(f.read_all::<f64>("points/temperature"), "read_all")?;
        let expect: Vec<f64> = (0..size)
            .flat_map(|q| {
                let o = pt_lay.offsets[q as usize];
                (o..o + pt_count(q)).map(temp_value)
            })
            .collect();
        ensure(all == expect, || format!("points {all:?}"))?;
        io(f.close(), "close")
    });

    r.run("another partition (reversed even split) reads across writer chunks", || {
        let mut f = io(ParFile::open(world, &data_path), "open")?;
        let rows = even_partition(lay.total, size as u64, (size - 1 - rank) as u64);
        let p = io(f.read_rows::<f64>("nodes/positions", rows.clone()), "read")?;
        check_positions(&p, rows.clone())?;
        let ids = io(f.read_rows::<u64>("nodes/id", rows.clone()), "read id")?;
        ensure(ids == rows.clone().map(id_value).collect::<Vec<_>>(), || format!("ids {ids:?}"))?;
        io(f.close(), "close")
    });

    r.run("attributes, groups and text blobs round-trip", || {
        let mut f = io(ParFile::open(world, &data_path), "open")?;
        let text = io(f.read_text("scene"), "text")?;
        ensure(text == "[laser]\npower = 200.0 # W\nα = \"ü\"\n", || format!("text {text:?}"))?;
        let got = [
            io(f.attr("/", "step"), "step")?,
            io(f.attr("/", "time"), "time")?,
            io(f.attr("/", "offset"), "offset")?,
            io(f.attr("/", "version"), "version")?,
            io(f.attr("/", "name"), "name")?,
            io(f.attr("/", "empty"), "empty")?,
            io(f.attr("nodes", "units"), "units")?,
        ];
        let want = [
            AttrValue::U64(17),
            AttrValue::F64(1.25e-7),
            AttrValue::I64(-5),
            AttrValue::U32(3),
            AttrValue::Str("melt pool".into()),
            AttrValue::Str(String::new()),
            AttrValue::Str("m".into()),
        ];
        ensure(got == want, || format!("attributes {got:?}"))?;
        let big = io(f.attr_str("/", "big"), "big")?;
        ensure(big.len() == 100_000 && big.as_bytes()[99_999] == b'a' + (99_999 % 26) as u8, || {
            "100 kB attribute".into()
        })?;
        ensure(io(f.exists("nodes"), "exists")? && !io(f.exists("nodes/nope/x"), "exists")?, || {
            "exists() wrong".into()
        })?;
        match f.attr("/", "nope") {
            Err(IoError::Missing { dataset, .. }) if dataset == "@nope" => {}
            other => return Err(format!("missing attribute gave {other:?}")),
        }
        io(f.close(), "close")
    });

    r.run("wrong type, bad range and missing dataset are typed errors", || {
        let mut f = io(ParFile::open(world, &data_path), "open")?;
        match f.read_rows::<u64>("nodes/positions", 0..0) {
            Err(IoError::TypeMismatch { expected, found, .. }) if expected == "u64" && found == "f64" => {}
            other => return Err(format!("type mismatch gave {other:?}")),
        }
        match f.read_rows::<f64>("nodes/positions", 0..lay.total + 1) {
            Err(IoError::Invalid { .. }) => {}
            other => return Err(format!("bad range gave {other:?}")),
        }
        match f.read_all::<f64>("nodes/nothing") {
            Err(IoError::Missing { dataset, .. }) if dataset == "nodes/nothing" => {}
            other => return Err(format!("missing dataset gave {other:?}")),
        }
        io(f.close(), "close")
    });

    r.run("a bad slice length fails on every rank without hanging", || {
        let mut f = io(ParFile::create(world, dir.join("bad.h5")), "create")?;
        let data = if rank == 0 { vec![1.0; 4] } else { vec![1.0; 3] };
        match f.write_column("x", 3, &data) {
            Err(IoError::Invalid { .. }) if rank == 0 => {}
            Err(IoError::Mpi { .. }) if rank != 0 => {}
            other => return Err(format!("bad slice gave {other:?}")),
        }
        io(f.close(), "close")
    });

    let chk_dir = dir.join("checkpoints");
    r.run("three checkpoints with keep=2: files, latest link, no temporaries", || {
        let w = io(CheckpointWriter::new(&chk_dir, 2), "writer")?;
        for step in 1..=3 {
            let p = write_checkpoint(world, &w, step)?;
            ensure(p == chk_dir.join(format!("chk_{step:06}.h5")), || format!("path {p:?}"))?;
        }
        let steps = io(list_checkpoints(&chk_dir), "list")?;
        ensure(steps == [2, 3], || format!("kept {steps:?}"))?;
        let link = std::fs::read_link(chk_dir.join(LATEST_NAME)).map_err(|e| format!("read_link: {e}"))?;
        ensure(link == Path::new("chk_000003.h5"), || format!("latest -> {link:?}"))?;
        let names: Vec<String> = std::fs::read_dir(&chk_dir)
            .map_err(|e| e.to_string())?
            .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
            .collect();
        ensure(!names.iter().any(|n| n.contains("tmp")), || format!("left-overs {names:?}"))?;
        ensure(CheckpointWriter::new(&chk_dir, 0).is_err(), || "keep=0 accepted".into())
    });

    let latest = chk_dir.join(LATEST_NAME);
    let required = required_names();
    r.run("restart reads latest on this rank count and verifies all checksums", || {
        let mut c = io(CheckpointReader::open(world, &latest, &required), "open")?;
        ensure(*c.meta() == meta(3), || format!("meta {:?}", c.meta()))?;
        let f = c.file();
        let info = io(f.column_info("nodes/temperature"), "info")?;
        let rows = even_partition(info.rows, size as u64, rank as u64);
        let t = io(f.read_rows::<f64>("nodes/temperature", rows.clone()), "read")?;
        ensure(t == rows.clone().map(|g| temp_value(g) + 3.0).collect::<Vec<_>>(), || {
            format!("temps {t:?}")
        })?;
        let e = io(f.read_all::<f64>("rays/energy"), "rays")?;
        let n_rays = 2 * (size as usize - usize::from(size > 1));
        ensure(e == vec![1.5; n_rays], || format!("rays {e:?}"))?;
        let m = io(f.attr_str("partition", "method"), "method")?;
        ensure(m == "rcb", || m.clone())?;
        ensure(io(f.attr_u64("/", "writer_ranks"), "writer_ranks")? == size as u64, || {
            "writer_ranks".into()
        })?;
        io(f.verify_all(), "verify_all")?;
        io(c.close(), "close")
    });

    r.run("missing required dataset is IoError::Missing", || {
        match CheckpointReader::open(world, &latest, &["nodes/temperature", "rays/weights"]) {
            Err(IoError::Missing { dataset, .. }) if dataset == "rays/weights" => Ok(()),
            other => Err(format!("gave {other:?}")),
        }
    });

    r.run("checkpoint written by fewer ranks restarts on all ranks", || {
        // Writers: ranks 0..size-1 (one rank when running alone); readers: every rank.
        let writers = (size - 1).max(1);
        let color = if rank < writers {
            mpi::topology::Color::with_value(0)
        } else {
            mpi::topology::Color::undefined()
        };
        let sub_dir = dir.join("checkpoints_fewer");
        let written = match world.split_by_color(color) {
            Some(sub) => {
                let w = io(CheckpointWriter::new(&sub_dir, 1), "writer")?;
                write_checkpoint(&sub, &w, 7).map(|_| ())
            }
            None => Ok(()),
        };
        world.barrier();
        written?;
        let mut c = io(CheckpointReader::open(world, sub_dir.join(LATEST_NAME), &required_names()), "open")?;
        let f = c.file();
        let info = io(f.column_info("nodes/positions"), "info")?;
        let wl = layout(writers, count_of);
        ensure(info.writer_counts() == wl.counts, || format!("writer counts {:?}", info.writer_counts()))?;
        ensure(io(f.attr_u64("/", "writer_ranks"), "writer_ranks")? == writers as u64, || {
            "writer_ranks".into()
        })?;
        let rows = even_partition(info.rows, size as u64, rank as u64);
        let p = io(f.read_rows::<f64>("nodes/positions", rows.clone()), "read")?;
        check_positions(&p, rows.clone())?;
        let t = io(f.read_rows::<f64>("nodes/temperature", rows.clone()), "read")?;
        ensure(t == rows.map(|g| temp_value(g) + 7.0).collect::<Vec<_>>(), || format!("temps {t:?}"))?;
        io(f.verify_all(), "verify_all")?;
        io(c.close(), "close")
    });

    let good = chk_dir.join("chk_000003.h5");
    r.run("truncated file is IoError::Truncated", || {
        let p = dir.join("truncated.h5");
        copy_on_root(world, &good, &p)?;
        if rank == 0 {
            let len = std::fs::metadata(&p).map_err(|e| e.to_string())?.len();
            let f = std::fs::OpenOptions::new().write(true).open(&p).map_err(|e| e.to_string())?;
            f.set_len(len / 2).map_err(|e| e.to_string())?;
        }
        world.barrier();
        match CheckpointReader::open(world, &p, &required) {
            Err(e @ IoError::Truncated { .. }) => note(rank, &e),
            other => Err(format!("gave {other:?}")),
        }
    });

    r.run("wrong format_version is IoError::FormatVersion", || {
        let p = dir.join("wrong_version.h5");
        copy_on_root(world, &good, &p)?;
        let mut f = io(ParFile::open_rw(world, &p), "open_rw")?;
        io(f.set_attr("/", "format_version", &AttrValue::U32(999)), "set_attr")?;
        io(f.close(), "close")?;
        match CheckpointReader::open(world, &p, &required) {
            Err(e @ IoError::FormatVersion { found: 999, expected, .. }) if expected == FORMAT_VERSION => {
                note(rank, &e)
            }
            other => Err(format!("gave {other:?}")),
        }
    });

    r.run("flipped byte in dataset data is IoError::ChecksumMismatch", || {
        let p = dir.join("flipped.h5");
        copy_on_root(world, &good, &p)?;
        let mut f = io(ParFile::open(world, &p), "open")?;
        let off = io(f.data_offset("nodes/temperature"), "offset")?.ok_or("no storage")?;
        let info = io(f.column_info("nodes/temperature"), "info")?;
        io(f.close(), "close")?;
        // Damage one byte of the first row of the last writer chunk.
        let victim = info.chunks.len() - 1;
        let row = info.chunks[victim].offset;
        let at = off + row * 8 + 3;
        if rank == 0 {
            let mut bytes = std::fs::read(&p).map_err(|e| e.to_string())?;
            bytes[at as usize] ^= 0x5a;
            std::fs::write(&p, bytes).map_err(|e| e.to_string())?;
        }
        world.barrier();
        let mut c = io(CheckpointReader::open(world, &p, &required), "open after flip")?;
        let f = c.file();
        let rows = even_partition(info.rows, size as u64, rank as u64);
        match f.read_rows::<f64>("nodes/temperature", rows) {
            Err(ref e @ IoError::ChecksumMismatch { chunk, ref dataset, rows_start, .. })
                if chunk == victim as u64 && dataset == "nodes/temperature" && rows_start == row =>
            {
                note(rank, e)?
            }
            other => return Err(format!("read_rows gave {other:?}")),
        }
        match f.verify_all() {
            Err(IoError::ChecksumMismatch { chunk, .. }) if chunk == victim as u64 => {}
            other => return Err(format!("verify_all gave {other:?}")),
        }
        // Other datasets in the damaged file are still readable.
        let ids = io(f.read_all::<u64>("nodes/id"), "ids")?;
        ensure(ids == (0..info.rows).map(id_value).collect::<Vec<_>>(), || "ids".into())?;
        io(c.close(), "close")
    });

    r.run("garbage file is IoError::Corrupt", || {
        let p = dir.join("garbage.h5");
        if rank == 0 {
            std::fs::write(&p, vec![7u8; 4096]).map_err(|e| e.to_string())?;
        }
        world.barrier();
        match CheckpointReader::open(world, &p, &[]) {
            Err(e @ IoError::Corrupt { .. }) => note(rank, &e),
            other => Err(format!("gave {other:?}")),
        }
    });

    let out_dir = dir.join("fields");
    r.run("XDMF time series of two grids, two steps", || {
        let mut s = XdmfSeries::new(&out_dir, "field");
        for (step, time) in [(10u64, 1.0e-7), (20, 2.0e-7)] {
            let pos = positions(my_rows.clone());
            let temp: Vec<f64> = my_rows.clone().map(|g| temp_value(g) + step as f64).collect();
            let ids: Vec<u64> = my_rows.clone().map(id_value).collect();
            let vel: Vec<f64> = pos.iter().map(|x| -x).collect();
            let mp_n = if rank == 1 { 0 } else { 2 };
            let mp_pos: Vec<f64> = (0..mp_n * 3).map(|i| i as f64).collect();
            let mp_phase: Vec<u8> = vec![1; mp_n];
            let grids = [
                PointGrid {
                    name: "nodes",
                    positions: &pos,
                    arrays: vec![
                        PointArray { name: "temperature", width: 1, data: ArrayData::F64(&temp) },
                        PointArray { name: "velocity", width: 3, data: ArrayData::F64(&vel) },
                        PointArray { name: "id", width: 1, data: ArrayData::U64(&ids) },
                    ],
                },
                PointGrid {
                    name: "points",
                    positions: &mp_pos,
                    arrays: vec![PointArray { name: "phase", width: 1, data: ArrayData::U8(&mp_phase) }],
                },
            ];
            io(s.write_step(world, step, time, &grids), "write_step")?;
        }
        let xml = std::fs::read_to_string(s.xdmf_path()).map_err(|e| e.to_string())?;
        let n = lay.total;
        let n_mp = 2 * (size as u64 - u64::from(size > 1));
        for needle in [
            format!("<Topology TopologyType=\"Polyvertex\" NumberOfElements=\"{n}\" NodesPerElement=\"1\">"),
            format!("<DataItem Dimensions=\"{n}\" NumberType=\"Int\" Precision=\"8\" Format=\"HDF\">field_000010.h5:/nodes/connectivity</DataItem>"),
            format!("<DataItem Dimensions=\"{n} 3\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">field_000010.h5:/nodes/positions</DataItem>"),
            format!("<DataItem Dimensions=\"{n}\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">field_000020.h5:/nodes/temperature</DataItem>"),
            format!("<DataItem Dimensions=\"{n_mp}\" NumberType=\"UChar\" Precision=\"1\" Format=\"HDF\">field_000020.h5:/points/phase</DataItem>"),
            "<Time Value=\"2e-7\"/>".to_string(),
        ] {
            ensure(xml.contains(&needle), || format!("XDMF lacks {needle}"))?;
        }
        let mut f = io(ParFile::open(world, out_dir.join("field_000020.h5")), "open field")?;
        let t = io(f.read_all::<f64>("nodes/temperature"), "read")?;
        ensure(t == (0..n).map(|g| temp_value(g) + 20.0).collect::<Vec<_>>(), || "field temps".into())?;
        let v = io(f.column_info("nodes/velocity"), "info")?;
        ensure(v.width == 3 && v.rows == n, || format!("{v:?}"))?;
        // The Polyvertex connectivity numbers the rows of all ranks 0..n−1.
        let conn = io(f.read_all::<i64>("nodes/connectivity"), "read connectivity")?;
        ensure(conn == (0..n as i64).collect::<Vec<_>>(), || format!("connectivity {conn:?}"))?;
        io(f.close(), "close")?;
        let resumed = io(XdmfSeries::resume(&out_dir, "field", 15), "resume")?;
        ensure(resumed.steps().len() == 1 && resumed.steps()[0].step == 10, || {
            format!("resumed {:?}", resumed.steps())
        })
    });

    r.run("QoI CSV written by rank 0 only", || {
        let p = dir.join("qoi.csv");
        let mut t = io(QoiTable::create(rank == 0, &p, &["step", "max_temperature"]), "create")?;
        io(t.row(&[1.0, 1700.5]), "row")?;
        io(t.row(&[2.0, 1800.0]), "row")?;
        drop(t);
        world.barrier();
        let text = std::fs::read_to_string(&p).map_err(|e| e.to_string())?;
        ensure(text == "step,max_temperature\n1e0,1.7005e3\n2e0,1.8e3\n", || format!("csv {text:?}"))
    });

    (r.passed, r.failed)
}

/// A fresh directory shared by all ranks (named after rank 0's pid).
pub fn shared_tmp_dir(world: &SimpleCommunicator) -> PathBuf {
    let mut pid = std::process::id();
    world.process_at_rank(0).broadcast_into(&mut pid);
    let dir = std::env::temp_dir().join(format!("meltpoint-io-check-{pid}"));
    if world.rank() == 0 {
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::create_dir_all(&dir);
    }
    world.barrier();
    dir
}
