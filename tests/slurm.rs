//! A chain of Slurm jobs (`jobs/slurm/chain.sh`) under a real one-node Slurm that this test
//! configures and starts on this machine: munge with a generated key, `slurmctld` and `slurmd`
//! as root, conf, spool, state and logs in a temp folder, free ports. The daemons are stopped by
//! their pid files when the test ends, also when it fails (a `Drop` guard).
//!
//! One ray-traced run that takes longer than a job's one-minute limit is run twice on 2 ranks:
//! straight under `mpirun`, and as a chain of jobs that each stop on Slurm's warning signal
//! (`--signal=B:USR1@25`, forwarded by the batch shell to mpirun and on to meltpoint), write a
//! checkpoint, exit with status 3 and resubmit themselves with `--restart`. The chain must take
//! at least two jobs, at least one of them stopped by the signal, and end with the straight
//! run's final temperatures (bitwise) and QoIs (exactly). Slurm sends the signal from a check
//! every 30 s or more (up to ~45 s on a loaded machine), so the signal may come late: a job that
//! reaches its limit first continues from its newest wall-time checkpoint (`--checkpoint-wall`),
//! which the test accepts as long as some job stopped on the signal.
//!
//! Skipped, with a note, only when the Slurm or munge binaries are not installed (and then
//! failed under `CI=true`: jobs/setup-debian.sh installs them). Every wait has a deadline; on a
//! failure the jobs are cancelled and the chain's and daemons' logs printed.

mod common;
use common::*;
use std::collections::BTreeMap;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// sphere-rays-ci with the beam on for 0.9 ms of 1 ms: 10 000 steps with rays in flight, about
/// 80 s on 2 ranks here, longer than one job (a one-minute limit, the signal 25 s before).
const SCENE: &str = "jobs/scenes/sphere-rays-ci.toml";
const SETS: [&str; 6] =
    ["--set", "time.end_s=1e-3", "--set", "laser.off_after_s=9e-4", "--set", "laser.power_W=1.5"];
const STEPS: u64 = 10_000;
const RANKS: usize = 2;
/// Slurm's time limit of each job, in minutes (its smallest), and the signal's lead.
const WALL_MIN: u32 = 1;
const LEAD_S: u32 = 25;
/// Hang guards: the straight run, the cluster's start, the whole chain.
const REFERENCE_LIMIT: Duration = Duration::from_secs(300);
const START_LIMIT: Duration = Duration::from_secs(60);
const CHAIN_LIMIT: Duration = Duration::from_secs(420);

extern "C" {
    fn kill(pid: i32, sig: i32) -> i32;
}
const SIGTERM: i32 = 15;
const SIGKILL: i32 = 9;

/// `program` on PATH or in the sbin folders (the daemons live in /usr/sbin).
fn find_program(program: &str) -> Option<PathBuf> {
    let path = std::env::var("PATH").unwrap_or_default();
    let found = path
        .split(':')
        .chain(["/usr/sbin", "/sbin", "/usr/local/sbin"])
        .map(|d| Path::new(d).join(program))
        .find(|p| p.is_file());
    found
}

/// Runs `cmd` to completion with a deadline; `Err` (with what it printed so far unknown) on a
/// timeout or a spawn failure. Never panics, so that a failing step can still print the logs.
fn run_for(cmd: &mut Command, limit: Duration) -> Result<Output, String> {
    cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).stdin(Stdio::null());
    let desc = format!("{cmd:?}");
    let child = cmd.spawn().map_err(|e| format!("cannot start {desc}: {e}"))?;
    let pid = child.id() as i32;
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(limit) {
        Ok(out) => out.map_err(|e| format!("{desc}: {e}")),
        Err(_) => {
            // SAFETY: a plain kill(2) of the child this function started.
            unsafe {
                kill(pid, SIGKILL);
            }
            Err(format!("{desc} did not finish within {limit:?}"))
        }
    }
}

/// The output of a command that must succeed.
fn checked(cmd: &mut Command, limit: Duration) -> Result<String, String> {
    let desc = format!("{cmd:?}");
    let o = run_for(cmd, limit)?;
    let (so, se) = text(&o);
    if o.status.success() {
        Ok(so)
    } else {
        Err(format!("{desc} failed ({}):\n{so}\n{se}", o.status))
    }
}

/// A free TCP port (bound once, then released for the daemon).
fn free_port() -> u16 {
    std::net::TcpListener::bind("0.0.0.0:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port")
}

fn alive(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|st| st.rsplit_once(')').and_then(|(_, r)| r.split_whitespace().next().map(str::to_owned)))
        .is_some_and(|state| state != "Z" && state != "X")
}

/// A one-node Slurm cluster on this machine, stopped (jobs cancelled, daemons ended by their
/// pid files) when dropped.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    /// Pid files in stopping order: slurmd, slurmctld, munged.
    pid_files: Vec<PathBuf>,
}

impl Cluster {
    fn start(programs: &BTreeMap<&str, PathBuf>) -> Result<Cluster, (Cluster, String)> {
        let dir = std::env::temp_dir().join(format!("meltpoint-slurm-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let munge = dir.join("munge");
        let cluster = Cluster {
            conf: dir.join("slurm.conf"),
            pid_files: vec![dir.join("slurmd.pid"), dir.join("slurmctld.pid"), munge.join("munged.pid")],
            dir: dir.clone(),
        };
        match cluster.configure_and_launch(programs) {
            Ok(()) => Ok(cluster),
            Err(e) => Err((cluster, e)),
        }
    }

    fn configure_and_launch(&self, programs: &BTreeMap<&str, PathBuf>) -> Result<(), String> {
        let d = &self.dir;
        let munge = d.join("munge");
        for sub in ["munge", "state", "spool", "log"] {
            std::fs::create_dir_all(d.join(sub)).map_err(|e| format!("mkdir {}: {e}", d.display()))?;
        }
        std::fs::set_permissions(&munge, std::fs::Permissions::from_mode(0o755))
            .map_err(|e| e.to_string())?;
        let mut key = vec![0u8; 1024];
        {
            use std::io::Read;
            std::fs::File::open("/dev/urandom")
                .and_then(|mut f| f.read_exact(&mut key))
                .map_err(|e| format!("/dev/urandom: {e}"))?;
        }
        let key_file = munge.join("munge.key");
        std::fs::write(&key_file, &key).map_err(|e| format!("{}: {e}", key_file.display()))?;
        std::fs::set_permissions(&key_file, std::fs::Permissions::from_mode(0o400))
            .map_err(|e| e.to_string())?;
        let socket = munge.join("munge.socket");

        let host = checked(Command::new("hostname").arg("-s"), Duration::from_secs(10))?.trim().to_owned();
        let cpus = checked(&mut Command::new("nproc"), Duration::from_secs(10))?.trim().to_owned();
        let (ctld_port, slurmd_port) = (free_port(), free_port());
        let p = |s: &str| d.join(s).display().to_string();
        let conf = format!(
            "# One-node cluster of tests/slurm.rs\n\
             ClusterName=meltpoint-test\n\
             SlurmctldHost={host}\n\
             SlurmctldPort={ctld_port}\n\
             SlurmdPort={slurmd_port}\n\
             AuthType=auth/munge\n\
             CredType=cred/munge\n\
             AuthInfo=socket={socket}\n\
             SlurmUser=root\n\
             SlurmdUser=root\n\
             StateSaveLocation={state}\n\
             SlurmdSpoolDir={spool}\n\
             SlurmctldPidFile={ctld_pid}\n\
             SlurmdPidFile={slurmd_pid}\n\
             SlurmctldLogFile={ctld_log}\n\
             SlurmdLogFile={slurmd_log}\n\
             ProctrackType=proctrack/linuxproc\n\
             TaskPlugin=task/none\n\
             SelectType=select/cons_tres\n\
             SelectTypeParameters=CR_Core\n\
             SchedulerType=sched/backfill\n\
             MpiDefault=none\n\
             ReturnToService=2\n\
             JobAcctGatherType=jobacct_gather/none\n\
             JobCompType=jobcomp/filetxt\n\
             JobCompLoc={jobcomp}\n\
             MinJobAge=3600\n\
             KillWait=10\n\
             SlurmctldDebug=info\n\
             SlurmdDebug=info\n\
             MailProg=/bin/true\n\
             NodeName={host} CPUs={cpus} State=UNKNOWN\n\
             PartitionName=test Nodes={host} Default=YES MaxTime=INFINITE State=UP\n",
            socket = socket.display(),
            state = p("state"),
            spool = p("spool"),
            ctld_pid = p("slurmctld.pid"),
            slurmd_pid = p("slurmd.pid"),
            ctld_log = p("log/slurmctld.log"),
            slurmd_log = p("log/slurmd.log"),
            jobcomp = p("log/jobcomp.txt"),
        );
        std::fs::write(&self.conf, conf).map_err(|e| format!("{}: {e}", self.conf.display()))?;

        let mut c = Command::new(&programs["munged"]);
        c.arg("--force")
            .arg(format!("--key-file={}", key_file.display()))
            .arg(format!("--socket={}", socket.display()))
            .arg(format!("--pid-file={}", munge.join("munged.pid").display()))
            .arg(format!("--log-file={}", d.join("log/munged.log").display()))
            .arg(format!("--seed-file={}", munge.join("munged.seed").display()));
        checked(&mut c, Duration::from_secs(20))?;
        // slurmctld and slurmd fork into the background once they are set up.
        let mut c = Command::new(&programs["slurmctld"]);
        c.arg("-c").env("SLURM_CONF", &self.conf);
        checked(&mut c, Duration::from_secs(30))?;
        let mut c = Command::new(&programs["slurmd"]);
        c.env("SLURM_CONF", &self.conf);
        checked(&mut c, Duration::from_secs(30))?;

        let t = Instant::now();
        loop {
            let state = run_for(self.cmd("sinfo").args(["-h", "-N", "-o", "%T"]), Duration::from_secs(20))
                .map(|o| text(&o).0)
                .unwrap_or_default();
            if state.trim() == "idle" {
                return Ok(());
            }
            if t.elapsed() > START_LIMIT {
                return Err(format!("the node is not idle after {START_LIMIT:?} (sinfo: {state:?})"));
            }
            std::thread::sleep(Duration::from_millis(500));
        }
    }

    /// A Slurm client command of this cluster.
    fn cmd(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    /// Job ids in the queue (pending or running), or `Err` if squeue fails.
    /// The queued job ids. squeue is an RPC client of slurmctld: on a loaded machine one call
    /// can fail transiently (seen once: killed by SIGPIPE when its connection dropped), so a
    /// failure is retried 4 times, 1 s apart, before it counts.
    fn queue(&self) -> Result<Vec<String>, String> {
        let mut last = String::new();
        for attempt in 0..5 {
            if attempt > 0 {
                std::thread::sleep(Duration::from_secs(1));
            }
            match checked(self.cmd("squeue").args(["-h", "-o", "%i"]), Duration::from_secs(30)) {
                Ok(s) => return Ok(s.split_whitespace().map(str::to_owned).collect()),
                Err(e) => last = e,
            }
        }
        Err(last)
    }

    /// The job completion records: job id → JobState.
    fn completed(&self) -> BTreeMap<String, String> {
        let t = std::fs::read_to_string(self.dir.join("log/jobcomp.txt")).unwrap_or_default();
        let field = |l: &str, k: &str| {
            l.split_whitespace().find_map(|f| f.strip_prefix(k).map(str::to_owned)).unwrap_or_default()
        };
        t.lines().map(|l| (field(l, "JobId="), field(l, "JobState="))).collect()
    }

    /// Cancels every job and waits (bounded) until the queue is empty.
    fn cancel_all(&self) {
        let Ok(jobs) = self.queue() else { return };
        if jobs.is_empty() {
            return;
        }
        let _ = run_for(self.cmd("scancel").args(&jobs), Duration::from_secs(30));
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(40) {
            if self.queue().is_ok_and(|q| q.is_empty()) {
                return;
            }
            std::thread::sleep(Duration::from_millis(500));
        }
        eprintln!("warning: jobs {jobs:?} still in the queue 40 s after scancel");
    }

    /// The daemons' logs and the job records, for a failure message.
    fn logs(&self) -> String {
        let mut s = String::new();
        for f in ["log/slurmctld.log", "log/slurmd.log", "log/munged.log", "log/jobcomp.txt"] {
            s += &format!("----- {f} (last 40 lines)\n{}\n", tail(&self.dir.join(f), 40));
        }
        s
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        self.cancel_all();
        for pid_file in &self.pid_files {
            let Some(pid) = std::fs::read_to_string(pid_file).ok().and_then(|s| s.trim().parse::<i32>().ok())
            else {
                continue;
            };
            // SAFETY: plain kill(2) of a daemon this test started (its pid file is ours).
            unsafe {
                kill(pid, SIGTERM);
            }
            let t = Instant::now();
            while alive(pid) && t.elapsed() < Duration::from_secs(15) {
                std::thread::sleep(Duration::from_millis(100));
            }
            if alive(pid) {
                eprintln!("warning: {} (pid {pid}) ignored SIGTERM: SIGKILL", pid_file.display());
                // SAFETY: as above.
                unsafe {
                    kill(pid, SIGKILL);
                }
            }
        }
        if std::thread::panicking() {
            eprintln!("the cluster's conf, state and logs are kept in {}", self.dir.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// The last `n` lines of a text file (or a note that it is missing).
fn tail(path: &Path, n: usize) -> String {
    match std::fs::read(path) {
        Ok(b) => {
            let t = String::from_utf8_lossy(&b);
            let lines: Vec<&str> = t.lines().collect();
            lines[lines.len().saturating_sub(n)..].join("\n")
        }
        Err(e) => format!("({}: {e})", path.display()),
    }
}

/// One line of OUT/chain/chain.log: `<date> link=N job=ID event=E key=value ...`.
#[derive(Debug)]
struct Event {
    date: String,
    fields: BTreeMap<String, String>,
}

impl Event {
    fn get(&self, k: &str) -> &str {
        self.fields.get(k).map_or("", String::as_str)
    }
}

fn chain_events(out: &Path) -> Vec<Event> {
    let t = std::fs::read_to_string(out.join("chain/chain.log")).unwrap_or_default();
    t.lines()
        .map(|l| {
            let mut it = l.split_whitespace();
            let date = it.next().unwrap_or_default().to_owned();
            let fields = it
                .filter_map(|f| {
                    f.split_once('=').map(|(k, v)| (k.to_owned(), v.trim_matches('"').to_owned()))
                })
                .collect();
            Event { date, fields }
        })
        .collect()
}

/// Seconds since the epoch of an ISO-8601 date as `date -Is` prints it (`2026-12-15T02:01:04+00:00`).
fn epoch_s(date: &str) -> Option<i64> {
    let o = Command::new("date").args(["-d", date, "+%s"]).output().ok()?;
    String::from_utf8_lossy(&o.stdout).trim().parse().ok()
}

/// Everything a failed chain leaves to read: the chain log, each job's output, the daemons.
fn chain_logs(cluster: &Cluster, out: &Path) -> String {
    let mut s =
        format!("----- {}/chain/chain.log\n{}\n", out.display(), tail(&out.join("chain/chain.log"), 100));
    if let Ok(rd) = std::fs::read_dir(out.join("chain")) {
        let mut files: Vec<PathBuf> = rd.flatten().map(|e| e.path()).collect();
        files.sort();
        for f in files.iter().filter(|f| f.extension().is_some_and(|e| e == "out")) {
            s += &format!("----- {} (last 40 lines)\n{}\n", f.display(), tail(f, 40));
        }
    }
    s + &cluster.logs()
}

#[test]
fn chain_script_refuses_bad_arguments_with_exit_2() {
    let chain = root().join("jobs/slurm/chain.sh");
    let scene = root().join(SCENE);
    let cases: [(&[&str], &str); 6] = [
        (&[], "usage"),
        (&["missing.toml", "2", "1", "out"], "no such file"),
        (&[scene.to_str().unwrap(), "0", "1", "out"], "RANKS 0"),
        (&[scene.to_str().unwrap(), "2", "1h", "out"], "WALL 1h"),
        (&[scene.to_str().unwrap(), "2", "0:30", "out"], "smallest time limit"),
        (&[scene.to_str().unwrap(), "2", "1", "out", "--out", "x"], "--out"),
    ];
    for (args, needle) in cases {
        let mut c = Command::new("bash");
        c.arg(&chain).args(args).current_dir(root());
        let o = run_limited(c, Duration::from_secs(30));
        let (so, se) = text(&o);
        assert_eq!(o.status.code(), Some(2), "chain.sh {args:?}: {so}\n{se}");
        assert!(se.contains(needle), "chain.sh {args:?}: expected `{needle}` in:\n{se}");
    }
    let mut c = Command::new("bash");
    c.arg(&chain).args(["--lead", "60", scene.to_str().unwrap(), "2", "1", "out"]).current_dir(root());
    let o = run_limited(c, Duration::from_secs(30));
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).1.contains("must be shorter than WALL"), "{}", text(&o).1);
}

#[test]
fn a_chain_of_slurm_jobs_stops_on_the_signal_resubmits_and_ends_bitwise_as_one_run() {
    let t0 = Instant::now();
    let mut programs = BTreeMap::new();
    let mut missing = Vec::new();
    for p in ["munged", "slurmctld", "slurmd", "sbatch", "squeue", "scancel", "sinfo"] {
        match find_program(p) {
            Some(path) => {
                programs.insert(p, path);
            }
            None => missing.push(p),
        }
    }
    if !missing.is_empty() {
        assert!(
            std::env::var("CI").map_or(true, |v| v != "true"),
            "CI=true but {missing:?} are not installed: jobs/setup-debian.sh installs slurm-wlm and munge"
        );
        eprintln!("skipped: {missing:?} not installed (Debian: slurm-wlm munge, see jobs/setup-debian.sh)");
        return;
    }

    // The straight run, on the same rank count and threads per rank as the jobs.
    let reference = scratch("slurm-reference");
    let mut c = meltpoint_on(RANKS);
    c.current_dir(root())
        .env("RAYON_NUM_THREADS", "1")
        .args(["run", SCENE])
        .args(SETS)
        .arg("--out")
        .arg(&reference);
    let o = run_limited(c, REFERENCE_LIMIT);
    let (so, se) = text(&o);
    assert!(o.status.success(), "the straight run failed:\n{so}\n{se}");
    let t_reference = t0.elapsed();

    let cluster = match Cluster::start(&programs) {
        Ok(c) => c,
        Err((c, e)) => panic!("cannot start the one-node Slurm: {e}\n{}", c.logs()),
    };
    let t_started = t0.elapsed() - t_reference;

    let out = scratch("slurm-chain");
    let chain_start = Instant::now();
    let mut c = cluster.cmd("bash");
    c.current_dir(root())
        .arg(root().join("jobs/slurm/chain.sh"))
        .arg("--bin")
        .arg(bin())
        .args(["--lead", &LEAD_S.to_string(), "--checkpoint-wall", "10", "--max-jobs", "20"])
        .arg(root().join(SCENE))
        .args([RANKS.to_string(), WALL_MIN.to_string()])
        .arg(&out)
        .args(SETS)
        .env("RAYON_NUM_THREADS", "1")
        .env("OMPI_MCA_mpi_yield_when_idle", "1");
    let first = match checked(&mut c, Duration::from_secs(60)) {
        Ok(id) => id.trim().to_owned(),
        Err(e) => panic!("chain.sh failed: {e}\n{}", cluster.logs()),
    };
    let fail = |why: String| -> ! {
        let logs = chain_logs(&cluster, &out);
        cluster.cancel_all();
        panic!("{why}\n{logs}");
    };

    // Wait for the chain's end: a done, error or halted event, with the queue empty.
    let mut idle_polls = 0;
    let events = loop {
        if chain_start.elapsed() > CHAIN_LIMIT {
            fail(format!("the chain did not end within {CHAIN_LIMIT:?}"));
        }
        let queue = cluster.queue().unwrap_or_else(|e| fail(e));
        let events = chain_events(&out);
        let ended = events.iter().any(|e| matches!(e.get("event"), "done" | "error" | "halted"));
        if ended && queue.is_empty() {
            break events;
        }
        // A chain whose last job vanished without a final event (killed at its time limit?).
        idle_polls = if queue.is_empty() { idle_polls + 1 } else { 0 };
        if idle_polls >= 5 {
            fail("no job of the chain is queued or running, and chain.log has no final event".into());
        }
        std::thread::sleep(Duration::from_secs(2));
    };
    let t_chain = chain_start.elapsed();

    // One start and one end event per job; every end but the last is `stopped` (by the
    // signal) or `timeout` (the fallback: the limit came first, the job continued from its
    // newest wall-time checkpoint); the last is `done`.
    let starts: Vec<&Event> = events.iter().filter(|e| e.get("event") == "start").collect();
    let ends: Vec<&Event> = events.iter().filter(|e| e.get("event") != "start").collect();
    let kinds: Vec<&str> = ends.iter().map(|e| e.get("event")).collect();
    let stopped = kinds.iter().filter(|k| **k == "stopped").count();
    let timeouts = kinds.iter().filter(|k| **k == "timeout").count();
    if starts.len() < 2 || stopped == 0 {
        fail(format!(
            "expected ≥ 2 jobs with ≥ 1 stopped by the signal, got {} jobs: {kinds:?}",
            starts.len()
        ));
    }
    if ends.len() != starts.len()
        || kinds.last() != Some(&"done")
        || stopped + timeouts != starts.len() - 1
        || starts.iter().zip(&ends).any(|(a, b)| a.get("job") != b.get("job"))
    {
        fail(format!(
            "every job but the last must stop on the signal (or time out), the last be done: {kinds:?}"
        ));
    }
    if starts[0].get("job") != first {
        fail(format!("chain.sh printed job {first}, the first link ran as {}", starts[0].get("job")));
    }
    // Each stopped job: meltpoint was stopped through the forwarded signal, its checkpoint is
    // the next job's start, and Slurm saw the job complete (a timed-out one: time out).
    let records = cluster.completed();
    let mut signal_after = Vec::new();
    for (i, (start, end)) in starts.iter().zip(&ends).enumerate() {
        let job = start.get("job");
        let state = records.get(job).map_or("(no record)", String::as_str);
        let expected = if end.get("event") == "timeout" { "TIMEOUT" } else { "COMPLETED" };
        if state != expected {
            fail(format!("job {job} ({}) ended as {state}, expected {expected}", end.get("event")));
        }
        if end.get("event") == "done" {
            continue;
        }
        if end.get("next") != starts[i + 1].get("job") {
            fail(format!(
                "job {job} submitted {}, but link {} ran as {}",
                end.get("next"),
                i + 2,
                starts[i + 1].get("job")
            ));
        }
        if end.get("event") != "stopped" {
            continue;
        }
        let log = std::fs::read_to_string(out.join(format!("chain/slurm-{job}.out"))).unwrap_or_default();
        let checkpoint = end.get("checkpoint");
        let step = checkpoint.trim_start_matches("chk_").trim_end_matches(".h5").parse::<u64>().unwrap_or(0);
        if !log.contains("forwarding SIGUSR1") || !log.contains(&format!("stopped by signal at step {step} "))
        {
            fail(format!("job {job}: no forwarded signal and stop at step {step} in its output"));
        }
        let fwd =
            log.lines().find(|l| l.contains("forwarding SIGUSR1")).and_then(|l| l.split_whitespace().nth(1));
        if let (Some(a), Some(b)) = (epoch_s(&start.date), fwd.and_then(epoch_s)) {
            signal_after.push(b - a);
        }
    }

    // The chain's end is the straight run's, bitwise.
    let chk = format!("checkpoints/chk_{STEPS:06}.h5");
    for d in ["/nodes/temperature", "/nodes/gid"] {
        let a = h5_bytes(&reference.join(&chk), d);
        let b = h5_bytes(&out.join(&chk), d);
        if a.is_empty() || a != b {
            fail(format!("final checkpoint {d} differs bitwise ({} vs {} bytes)", a.len(), b.len()));
        }
    }
    let (sa, sb) = (summary_of(&reference), summary_of(&out));
    for k in ["qoi", "energy", "steps", "simulated_time_s", "ranks"] {
        if sa[k] != sb[k] {
            fail(format!("summary `{k}` differs:\n{}\n{}", sa[k], sb[k]));
        }
    }
    let last_stop = ends[ends.len() - 2].get("checkpoint");
    let from = sb["counts"]["restarted_from_step"].as_u64().unwrap_or(0);
    if format!("chk_{from:06}.h5") != last_stop {
        fail(format!("the last job restarted from step {from}, the last stop wrote {last_stop}"));
    }
    eprintln!(
        "slurm chain: {} jobs ({stopped} stopped by the signal, {:?} s after their start; {timeouts} timed out), \
         straight run {:.0} s, cluster start {:.1} s, chain {:.0} s, test {:.0} s",
        starts.len(),
        signal_after,
        t_reference.as_secs_f64(),
        t_started.as_secs_f64(),
        t_chain.as_secs_f64(),
        t0.elapsed().as_secs_f64()
    );
}
