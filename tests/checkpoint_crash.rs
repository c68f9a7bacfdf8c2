//! SIGKILL while checkpoints are being written (issue #7).
//!
//! A cube conducting to a cold bottom face (732 nodes, 1200 explicit steps) writes a checkpoint
//! after **every** step, so that most of its wall time is spent inside checkpoint writes (about
//! 1 ms each). Six rounds start it — four on one rank, two under `mpirun -n 2` — and SIGKILL
//! it, mpirun and every rank at once (mpirun puts each rank in a process group of its own, so
//! the ranks are found through /proc and killed by pid together with mpirun's group), at
//! varied moments: during the very first checkpoint write, at a given step, or at a given step
//! as soon as a `chk_*.h5.tmp` is on disk (mid-write). After each kill:
//!
//! - the checkpoint directory holds only `chk_NNNNNN.h5`, `latest.h5`, and possibly one
//!   `chk_NNNNNN.h5.tmp` and `.latest.h5.tmp`; `latest.h5` is a symlink to an existing
//!   `chk_NNNNNN.h5`, never to a temporary file;
//! - the file `latest.h5` points to (or, when it is missing, the newest `chk_*.h5`) restarts:
//!   `meltpoint run --restart ... --out DIR2` exits 0, reaches time.end_s after all 1200
//!   steps, and ends with the QoIs, energy totals and final nodal θ of an uninterrupted run
//!   (bitwise on one rank; to 1e-9 relative when two ranks took part); a newer complete
//!   `chk_*.h5` that `latest.h5` does not point to yet restarts too;
//! - every leftover `.tmp` checkpoint that is incomplete is refused with exit status 2 and an
//!   `error:` line, never a panic or a crash (a complete one, killed between close and rename,
//!   may restart, and then must finish like the others);
//! - one round resumes into the killed directory itself, which must end with no `.tmp` left.

mod common;
use common::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const SCENE: &str = "jobs/scenes/cube-uniform-ci.toml";
const END_S: f64 = 1.2e-5;
const STEPS: u64 = 1200;
const KEEP: usize = 3;
const LIMIT: Duration = Duration::from_secs(120);

fn scene_args() -> Vec<String> {
    [
        "geometry.edge_length_m=5e-6",
        "boundary.fixed=[{ body = \"cube\", face = \"z-\", temperature_K = 300.0 }]",
        "heating.power_W=3.0",
        "heating.until_s=1e-4",
        "time.end_s=1.2e-5",
        "output.checkpoint_every_steps=1",
        "output.keep_checkpoints=3",
    ]
    .iter()
    .flat_map(|s| ["--set".to_owned(), s.to_string()])
    .collect()
}

extern "C" {
    fn kill(pid: i32, sig: i32) -> i32;
}
const SIGKILL: i32 = 9;

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// Parent pid of every process (from /proc/PID/stat).
fn parents() -> BTreeMap<i32, i32> {
    let mut m = BTreeMap::new();
    let Ok(rd) = std::fs::read_dir("/proc") else { return m };
    for e in rd.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|n| n.parse::<i32>().ok()) else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { continue };
        // `pid (comm) state ppid ...`; comm may hold spaces, so split after the last ')'.
        if let Some(ppid) = stat.rsplit_once(')').and_then(|(_, r)| r.split_whitespace().nth(1)?.parse().ok())
        {
            m.insert(pid, ppid);
        }
    }
    m
}

/// `root` and all its descendants.
fn tree(root: i32) -> Vec<i32> {
    let p = parents();
    let mut out = vec![root];
    let mut i = 0;
    while i < out.len() {
        let cur = out[i];
        out.extend(p.iter().filter(|(_, &pp)| pp == cur).map(|(&c, _)| c));
        i += 1;
    }
    out
}

fn alive(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|st| st.rsplit_once(')').and_then(|(_, r)| r.split_whitespace().next().map(str::to_owned)))
        .is_some_and(|state| state != "Z" && state != "X")
}

/// The processes of a run: `child` and its descendants, once all `ranks` meltpoint processes
/// are up (`None` before).
fn run_procs(child: &Child, ranks: usize) -> Option<Vec<i32>> {
    let procs = tree(child.id() as i32);
    let meltpoints = procs
        .iter()
        .filter(|p| std::fs::read_to_string(format!("/proc/{p}/comm")).is_ok_and(|c| c.trim() == "meltpoint"))
        .count();
    (meltpoints >= ranks).then_some(procs)
}

/// SIGKILL `procs` (the run's processes, found beforehand so that the kill itself is a few
/// syscalls) and the process group of `child` (its own, see `spawn`), all at once, then reap
/// and wait until none is left.
fn kill_all(child: &mut Child, procs: &[i32]) {
    let pid = child.id() as i32;
    unsafe {
        for &p in procs.iter().rev() {
            kill(p, SIGKILL);
        }
        kill(-pid, SIGKILL);
    }
    let _ = child.wait();
    let t = Instant::now();
    while procs.iter().any(|&p| alive(p)) {
        assert!(t.elapsed() < Duration::from_secs(10), "processes {procs:?} survived SIGKILL");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// `meltpoint run ARGS` on `ranks` ranks, in a process group of its own.
fn command(ranks: usize, args: &[String]) -> Command {
    let mut c = meltpoint_on(ranks);
    c.current_dir(root()).arg("run").args(args);
    c
}

fn spawn(ranks: usize, args: &[String]) -> Child {
    use std::os::unix::process::CommandExt;
    let mut c = command(ranks, args);
    c.process_group(0).stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::null());
    c.spawn().expect("spawn meltpoint")
}

fn run_to_end(ranks: usize, args: &[String]) -> (Option<i32>, String, String) {
    let o = run_limited(command(ranks, args), LIMIT);
    let (so, se) = text(&o);
    (o.status.code(), so, se)
}

/// Step of `chk_NNNNNN.h5`.
fn chk_step(name: &str) -> Option<u64> {
    let d = name.strip_prefix("chk_")?.strip_suffix(".h5")?;
    (d.len() >= 6 && d.bytes().all(|b| b.is_ascii_digit())).then(|| d.parse().ok())?
}

/// Step that `latest.h5` points at, if it exists.
fn latest_step(chk: &Path) -> Option<u64> {
    std::fs::read_link(chk.join("latest.h5")).ok().and_then(|t| t.to_str().and_then(chk_step))
}

fn tmp_present(chk: &Path) -> bool {
    std::fs::read_dir(chk)
        .map(|rd| {
            rd.flatten().any(|e| {
                e.file_name().to_str().is_some_and(|n| n.starts_with("chk_") && n.ends_with(".h5.tmp"))
            })
        })
        .unwrap_or(false)
}

#[derive(Debug, Clone, Copy)]
enum When {
    /// As soon as the first checkpoint's `.tmp` exists (before any checkpoint is published).
    FirstWrite,
    /// As soon as `latest.h5` reaches this step.
    AtStep(u64),
    /// After `latest.h5` reaches this step, as soon as a `.tmp` exists.
    WritingAfter(u64),
}

struct Round {
    ranks: usize,
    when: When,
    restart_ranks: usize,
    /// Resume into the killed directory itself.
    same_dir: bool,
}

/// What the kill left.
#[derive(Debug)]
struct Left {
    latest: Option<u64>,
    chks: Vec<u64>,
    tmps: Vec<PathBuf>,
    /// Files MPI-IO keeps beside a file while opening it (`chk_*.h5.tmp.locktest.N`), left
    /// when the kill lands in between; the next checkpoint's `begin` removes them.
    sidecars: Vec<PathBuf>,
}

fn inspect(chk: &Path, round: usize) -> Left {
    let mut left = Left { latest: None, chks: Vec::new(), tmps: Vec::new(), sidecars: Vec::new() };
    let Ok(rd) = std::fs::read_dir(chk) else { return left };
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name == "latest.h5" {
            let target = std::fs::read_link(e.path())
                .unwrap_or_else(|err| panic!("round {round}: latest.h5 is not a symlink: {err}"));
            let t = target.to_string_lossy().into_owned();
            let step = chk_step(&t)
                .unwrap_or_else(|| panic!("round {round}: latest.h5 -> {t}, not a chk_NNNNNN.h5"));
            assert!(chk.join(&t).is_file(), "round {round}: latest.h5 -> {t}, which does not exist");
            left.latest = Some(step);
        } else if let Some(step) = chk_step(&name) {
            left.chks.push(step);
        } else if name.starts_with("chk_") && name.ends_with(".h5.tmp") {
            left.tmps.push(e.path());
        } else if name.starts_with("chk_") && name.contains(".h5.tmp.") {
            left.sidecars.push(e.path());
        } else {
            assert_eq!(name, ".latest.h5.tmp", "round {round}: unexpected file {name} in checkpoints/");
            let t = std::fs::read_link(e.path()).expect(".latest.h5.tmp is a symlink");
            assert!(
                chk_step(&t.to_string_lossy()).is_some(),
                "round {round}: .latest.h5.tmp -> {}",
                t.display()
            );
        }
    }
    left.chks.sort_unstable();
    assert!(left.tmps.len() <= 1, "round {round}: several temporary checkpoints {:?}", left.tmps);
    // Retention deletes old files only after `latest.h5` moved: at most one more than kept.
    assert!(
        left.chks.len() <= KEEP + 1,
        "round {round}: {} checkpoints kept (keep = {KEEP})",
        left.chks.len()
    );
    if let Some(l) = left.latest {
        assert!(left.chks.contains(&l));
        // latest.h5 is switched right after the rename: at most one newer published file.
        assert!(
            left.chks.iter().all(|&c| c <= l + 1),
            "round {round}: {:?} newer than latest {l}",
            left.chks
        );
    }
    left
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).expect("summary.json")).unwrap()
}

fn f64_or_u64s(file: &Path, dataset: &str, tmp: &Path) -> Option<Vec<u64>> {
    let o = Command::new("h5dump").args(["-d", dataset, "-b", "LE", "-o", s(tmp), s(file)]).output().ok()?;
    if !o.status.success() {
        return None;
    }
    let b = std::fs::read(tmp).ok()?;
    let _ = std::fs::remove_file(tmp);
    Some(b.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().unwrap())).collect())
}

/// Final nodal θ by node (ordered by `nodes/gid` when the file has it), or `None` without h5dump.
fn final_theta(dir: &Path) -> Option<Vec<f64>> {
    let f = dir.join(format!("checkpoints/chk_{STEPS:06}.h5"));
    assert!(f.is_file(), "no final checkpoint {}", f.display());
    let tmp = dir.join("theta.bin");
    let theta: Vec<f64> =
        f64_or_u64s(&f, "/nodes/temperature", &tmp)?.into_iter().map(f64::from_bits).collect();
    match f64_or_u64s(&f, "/nodes/gid", &tmp) {
        Some(gid) => {
            let mut v: Vec<(u64, f64)> = gid.into_iter().zip(theta).collect();
            v.sort_by_key(|p| p.0);
            Some(v.into_iter().map(|p| p.1).collect())
        }
        None => Some(theta),
    }
}

fn close(a: f64, b: f64, exact: bool) -> bool {
    if exact {
        a.to_bits() == b.to_bits()
    } else {
        (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-300)
    }
}

/// The restarted run in `out` reached the end and matches the reference.
fn assert_finished_like(reference: &Path, out: &Path, from: u64, exact: bool, what: &str) {
    let (a, b) = (summary(reference), summary(out));
    assert_eq!(b["steps"], STEPS, "{what}: steps");
    let t = b["simulated_time_s"].as_f64().unwrap();
    assert!((t - END_S).abs() <= 1e-9 * END_S, "{what}: ended at {t} s, not {END_S} s");
    assert_eq!(b["counts"]["restarted_from_step"], from, "{what}");
    for part in ["qoi", "energy"] {
        let (qa, qb) = (a[part].as_object().unwrap(), b[part].as_object().unwrap());
        assert_eq!(qa.keys().collect::<Vec<_>>(), qb.keys().collect::<Vec<_>>(), "{what}: {part} keys");
        for (k, va) in qa {
            let (x, y) = (va.as_f64().unwrap(), qb[k].as_f64().unwrap());
            if k == "relative_error" {
                assert!(y.abs() < 1e-10, "{what}: energy.relative_error {y}");
                continue;
            }
            assert!(close(x, y, exact), "{what}: {part}.{k} = {y}, uninterrupted {x}");
        }
    }
    if let (Some(ta), Some(tb)) = (final_theta(reference), final_theta(out)) {
        assert_eq!(ta.len(), tb.len(), "{what}: node count");
        let bad = ta.iter().zip(&tb).filter(|(x, y)| !close(**x, **y, exact)).count();
        assert_eq!(bad, 0, "{what}: {bad} final nodal temperatures differ from the uninterrupted run");
    }
}

/// Starts round `i`, kills it at its moment, returns the run directory. Panics if the run ended
/// by itself before the kill.
fn start_and_kill(i: usize, r: &Round, dir: &Path) -> PathBuf {
    let out = dir.join(format!("round{i}"));
    let chk = out.join("checkpoints");
    let mut args = vec![SCENE.to_owned(), "--out".into(), s(&out).to_owned()];
    args.extend(scene_args());
    let mut child = spawn(r.ranks, &args);
    let start = Instant::now();
    let mut procs: Option<Vec<i32>> = None;
    loop {
        if procs.is_none() {
            procs = run_procs(&child, r.ranks);
        }
        if let Some(st) = child.try_wait().expect("try_wait") {
            panic!("round {i}: the run ended ({st}) before the kill moment {:?}", r.when);
        }
        assert!(start.elapsed() < LIMIT, "round {i}: kill moment {:?} never came", r.when);
        let go = match r.when {
            When::FirstWrite => tmp_present(&chk),
            When::AtStep(k) => latest_step(&chk).is_some_and(|s| s >= k),
            When::WritingAfter(k) => latest_step(&chk).is_some_and(|s| s >= k) && tmp_present(&chk),
        };
        if go {
            let procs = procs
                .take()
                .or_else(|| run_procs(&child, r.ranks))
                .unwrap_or_else(|| tree(child.id() as i32));
            kill_all(&mut child, &procs);
            break;
        }
        std::thread::sleep(Duration::from_micros(100));
    }
    assert!(!out.join("summary.json").exists(), "round {i}: a killed run wrote its summary");
    out
}

#[test]
fn sigkill_during_checkpoint_writes_leaves_a_restartable_checkpoint() {
    let t0 = Instant::now();
    let dir = scratch("checkpoint-crash");
    let reference = dir.join("uninterrupted");
    let mut args = vec![SCENE.to_owned(), "--out".into(), s(&reference).to_owned()];
    args.extend(scene_args());
    args.extend(["--set".into(), "output.checkpoint_every_steps=0".into()]);
    let (code, so, se) = run_to_end(1, &args);
    assert_eq!(code, Some(0), "{so}\n{se}");

    let rounds = [
        Round { ranks: 1, when: When::FirstWrite, restart_ranks: 1, same_dir: false },
        Round { ranks: 1, when: When::WritingAfter(80), restart_ranks: 1, same_dir: false },
        Round { ranks: 1, when: When::AtStep(350), restart_ranks: 1, same_dir: false },
        Round { ranks: 2, when: When::WritingAfter(200), restart_ranks: 2, same_dir: false },
        Round { ranks: 2, when: When::AtStep(550), restart_ranks: 1, same_dir: false },
        Round { ranks: 1, when: When::WritingAfter(900), restart_ranks: 1, same_dir: true },
    ];
    let mut log = Vec::new();
    let (mut tmps_left, mut tmps_refused) = (0, 0);
    for (i, r) in rounds.iter().enumerate() {
        let out = start_and_kill(i, r, &dir);
        let chk = out.join("checkpoints");
        let left = inspect(&chk, i);
        let exact = r.ranks == 1 && r.restart_ranks == 1;

        // Leftover temporary files: never published; incomplete ones are refused with exit 2.
        for (j, tmp) in left.tmps.iter().enumerate() {
            tmps_left += 1;
            let o2 = dir.join(format!("round{i}-tmp{j}"));
            let (code, so, se) =
                run_to_end(1, &["--restart".into(), s(tmp).to_owned(), "--out".into(), s(&o2).to_owned()]);
            assert!(!se.contains("panicked"), "round {i}: restart from {} panicked:\n{se}", tmp.display());
            match code {
                Some(2) => {
                    tmps_refused += 1;
                    let line = se.lines().find(|l| l.starts_with("error: "));
                    let line = line.unwrap_or_else(|| panic!("round {i}: no error line:\n{se}"));
                    assert!(!o2.join("summary.json").exists());
                    log.push(format!(
                        "round {i}: {} refused: {line}",
                        tmp.file_name().unwrap().to_string_lossy()
                    ));
                }
                Some(0) => {
                    // Killed between close and rename: a complete file. It must then be right.
                    let name = tmp.file_name().unwrap().to_string_lossy().into_owned();
                    let from = chk_step(&name.replace(".tmp", "")).unwrap();
                    assert_finished_like(&reference, &o2, from, exact, &format!("round {i}: complete .tmp"));
                    log.push(format!(
                        "round {i}: {name} was complete (killed before the rename) and restarts"
                    ));
                }
                other => panic!("round {i}: restart from {} exited {other:?}:\n{so}\n{se}", tmp.display()),
            }
        }

        let from = left.latest.or_else(|| left.chks.last().copied());
        let Some(from) = from else {
            // Killed during the very first write: nothing was published, and saying so is an
            // input error, not a crash.
            assert!(matches!(r.when, When::FirstWrite), "round {i}: no checkpoint left: {left:?}");
            let (code, _, se) = run_to_end(
                1,
                &[
                    "--restart".into(),
                    s(&chk.join("latest.h5")).to_owned(),
                    "--out".into(),
                    s(&dir.join("none")).to_owned(),
                ],
            );
            assert_eq!(code, Some(2), "round {i}: restart without a checkpoint:\n{se}");
            log.push(format!(
                "round {i} ({:?}, {} rank): no checkpoint published, {} .tmp left",
                r.when,
                r.ranks,
                left.tmps.len()
            ));
            continue;
        };
        let file = match left.latest {
            Some(_) => chk.join("latest.h5"),
            None => chk.join(format!("chk_{from:06}.h5")),
        };
        let out2 = if r.same_dir { out.clone() } else { dir.join(format!("round{i}-restart")) };
        let mut args = vec!["--restart".into(), s(&file).to_owned(), "--out".into(), s(&out2).to_owned()];
        if r.same_dir {
            // Resuming in place: checkpoints go on being written every step over the leftovers.
        } else {
            args.extend(["--set".into(), "output.checkpoint_every_steps=0".into()]);
        }
        let (code, so, se) = run_to_end(r.restart_ranks, &args);
        assert_eq!(code, Some(0), "round {i}: restart from {} (step {from}):\n{so}\n{se}", file.display());
        assert_finished_like(&reference, &out2, from, exact, &format!("round {i}"));
        if r.same_dir {
            let after = inspect(&chk, i);
            assert!(after.tmps.is_empty(), "round {i}: .tmp left after resuming: {:?}", after.tmps);
            assert!(
                after.sidecars.is_empty(),
                "round {i}: sidecars left after resuming: {:?}",
                after.sidecars
            );
            assert_eq!(after.latest, Some(STEPS), "round {i}: latest after resuming");
        }
        // A newer published checkpoint that latest.h5 does not point to yet is complete too.
        if let Some(&newest) = left.chks.last().filter(|&&n| Some(n) != left.latest && left.latest.is_some())
        {
            if !r.same_dir {
                let o3 = dir.join(format!("round{i}-newest"));
                let (code, _, se) = run_to_end(
                    1,
                    &[
                        "--restart".into(),
                        s(&chk.join(format!("chk_{newest:06}.h5"))).to_owned(),
                        "--out".into(),
                        s(&o3).to_owned(),
                        "--set".into(),
                        "output.checkpoint_every_steps=0".into(),
                    ],
                );
                assert_eq!(code, Some(0), "round {i}: newest chk_{newest:06}.h5:\n{se}");
                assert_finished_like(&reference, &o3, newest, r.ranks == 1, &format!("round {i} newest"));
            }
        }
        log.push(format!(
            "round {i} ({:?}, {} rank(s)): latest -> step {:?}, files {:?}, {} .tmp left; restarted on {} from step {from}",
            r.when,
            r.ranks,
            left.latest,
            left.chks,
            left.tmps.len(),
            r.restart_ranks
        ));
    }
    println!("{}", log.join("\n"));
    println!(
        "{tmps_left} temporary checkpoint(s) left behind, {tmps_refused} refused with exit 2; {:.1} s in all",
        t0.elapsed().as_secs_f64()
    );
}

extern "C" {
    fn sem_open(name: *const std::ffi::c_char, oflag: i32, ...) -> *mut std::ffi::c_void;
    fn sem_close(sem: *mut std::ffi::c_void) -> i32;
    fn sem_unlink(name: *const std::ffi::c_char) -> i32;
}
const O_CREAT: i32 = 0o100;

/// What a writer SIGKILLed inside `MPI_File_open` under Open MPI's OMPIO leaves behind: the
/// shared-file-pointer semaphore `/dev/shm/sem.OMPIO_<file>`, taken (value 0). Under OMPIO every
/// later open of a file of that name waits on it forever (a two-rank run with this semaphore
/// for `chk_000001.h5.tmp` hung past 60 s before meltpoint selected ROMIO, see
/// `meltpoint_io::select_mpi_io_component`). A two-rank run (20 steps, a checkpoint after each)
/// and its restart from the last checkpoint, each beside such semaphores for the files they
/// open first, must finish as if the semaphores were not there.
#[test]
fn a_stale_ompio_semaphore_from_a_killed_writer_does_not_hang_later_runs() {
    let dir = scratch("checkpoint-stale-semaphore");
    let names: Vec<std::ffi::CString> =
        ["/OMPIO_chk_000001.h5.tmp", "/OMPIO_chk_000020.h5", "/OMPIO_chk_000021.h5.tmp"]
            .iter()
            .map(|n| std::ffi::CString::new(*n).unwrap())
            .collect();
    for n in &names {
        // SAFETY: a valid NUL-terminated name; mode and initial value as sem_open(3) expects.
        let sem = unsafe { sem_open(n.as_ptr(), O_CREAT, 0o644 as std::ffi::c_uint, 0 as std::ffi::c_uint) };
        assert!(!sem.is_null() && sem as isize != -1, "sem_open {n:?}");
        unsafe { sem_close(sem) };
    }
    let out = dir.join("run");
    let mut args: Vec<String> = vec![SCENE.into(), "--out".into(), s(&out).to_owned()];
    args.extend(scene_args());
    args.extend(["--set".into(), "time.end_s=2e-7".into()]);
    let (code, _, se) = run_to_end(2, &args);
    let (rcode, _, rse) = run_to_end(
        2,
        &[
            "--restart".into(),
            s(&out.join("checkpoints/chk_000020.h5")).to_owned(),
            "--out".into(),
            s(&dir.join("restart")).to_owned(),
            "--set".into(),
            "time.end_s=3e-7".into(),
        ],
    );
    for n in &names {
        unsafe { sem_unlink(n.as_ptr()) };
    }
    assert_eq!(code, Some(0), "run beside a stale OMPIO semaphore:\n{se}");
    assert!(out.join("checkpoints/chk_000020.h5").is_file(), "the run's last checkpoint");
    assert_eq!(rcode, Some(0), "restart from chk_000020.h5 beside a stale OMPIO semaphore:\n{rse}");
}
