//! Running cases: one `meltpoint run` subprocess per case (under `mpirun` for several ranks),
//! output into `OUT/cases/NN/`, stdout and stderr into `run.log` and `stderr.log` there, a
//! wall-clock timeout, and a progress line per case.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use serde::Serialize;

use super::spec::{format_value, Case, Knob, Study};
use super::StudyError;

/// Lines of stderr kept for a failed case.
const TAIL_LINES: usize = 20;
/// How long a timed-out case gets between SIGTERM and SIGKILL.
const GRACE: Duration = Duration::from_secs(5);
/// Poll interval while a case runs.
const POLL: Duration = Duration::from_millis(20);

/// How a case ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Exit 0 and a readable summary.json.
    Ok,
    /// Its scene did not validate; it was not run.
    Invalid,
    /// Non-zero exit or killed by a signal.
    Failed,
    /// Killed after the study's `timeout_s`.
    Timeout,
    /// Exit 0 but summary.json is missing or unreadable.
    NoSummary,
}

impl Status {
    /// As written in study.csv.
    pub fn name(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Invalid => "invalid",
            Status::Failed => "failed",
            Status::Timeout => "timeout",
            Status::NoSummary => "no_summary",
        }
    }
}

/// What one case produced.
#[derive(Debug, Clone)]
pub struct CaseResult {
    /// How it ended.
    pub status: Status,
    /// One line on why it failed (empty when ok).
    pub message: String,
    /// Exit code of the subprocess, if it exited.
    pub exit_code: Option<i32>,
    /// Wall time of the subprocess as seen by the study (includes start-up), seconds.
    pub elapsed_s: f64,
    /// The parsed summary.json.
    pub summary: Option<serde_json::Value>,
    /// The last lines of stderr (failed cases).
    pub stderr_tail: String,
    /// The case's output directory.
    pub dir: PathBuf,
}

impl CaseResult {
    /// Exit 0 with a summary.
    pub fn is_ok(&self) -> bool {
        self.status == Status::Ok
    }
}

/// How every case of a study is launched.
#[derive(Debug, Clone)]
pub struct Plan {
    exe: PathBuf,
    base: PathBuf,
    out: PathBuf,
    ranks: u32,
    timeout: Duration,
    set: Vec<String>,
    knobs: Vec<Knob>,
    petsc: Vec<String>,
    digits: usize,
}

impl Plan {
    /// The plan of `study`, run with binary `exe` into `out`, passing `petsc` options through.
    pub fn new(study: &Study, exe: &Path, out: &Path, petsc: &[String]) -> Self {
        let n = super::spec::cases(study).len();
        Plan {
            exe: exe.to_path_buf(),
            base: std::fs::canonicalize(&study.base).unwrap_or_else(|_| study.base.clone()),
            out: out.to_path_buf(),
            ranks: study.ranks,
            timeout: Duration::from_secs_f64(study.timeout_s),
            set: study.set.clone(),
            knobs: study.knobs.clone(),
            petsc: petsc.to_vec(),
            digits: n.to_string().len().max(2),
        }
    }

    /// Every override of a case: the study's fixed ones, then the knob values.
    pub fn overrides(&self, case: &Case) -> Vec<String> {
        let mut o = self.set.clone();
        o.extend(case.overrides(&self.knobs));
        o
    }

    /// `OUT/cases/NN`.
    pub fn case_dir(&self, case: &Case) -> PathBuf {
        self.out.join("cases").join(format!("{:0w$}", case.index, w = self.digits))
    }

    /// The program and arguments that run a case.
    pub fn argv(&self, case: &Case) -> Vec<String> {
        let mut v = Vec::new();
        if self.ranks > 1 {
            v.extend(["mpirun", "-n"].map(String::from));
            v.push(self.ranks.to_string());
            v.extend(["--bind-to", "none"].map(String::from));
            let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
            if self.ranks as usize > cores {
                v.push("--oversubscribe".into());
            }
        }
        v.push(self.exe.display().to_string());
        v.push("run".into());
        v.push(self.base.display().to_string());
        v.push("--out".into());
        v.push(self.case_dir(case).display().to_string());
        for o in self.overrides(case) {
            v.push("--set".into());
            v.push(o);
        }
        v.extend(self.petsc.iter().cloned());
        v
    }

    /// The command as a shell would take it (for logs and `--dry-run`).
    pub fn command_line(&self, case: &Case) -> String {
        self.argv(case).iter().map(|a| shell_quote(a)).collect::<Vec<_>>().join(" ")
    }

    /// Run one case and print its progress line. `invalid` is the scene error found before
    /// running; such a case is recorded without a run. Only failures to create the case's
    /// folder are errors; everything the case does is recorded in the result.
    pub fn run_case(
        &self,
        case: &Case,
        total: usize,
        invalid: Option<String>,
    ) -> Result<CaseResult, StudyError> {
        let label = self
            .knobs
            .iter()
            .zip(&case.values)
            .map(|(k, v)| format!("{}={}", k.key, format_value(v)))
            .collect::<Vec<_>>()
            .join(" ");
        print!("case {}/{total}: {label} ... ", case.index);
        let _ = std::io::stdout().flush();
        let dir = self.case_dir(case);
        if let Some(msg) = invalid {
            println!("invalid: {msg}");
            return Ok(CaseResult {
                status: Status::Invalid,
                message: msg.clone(),
                exit_code: None,
                elapsed_s: 0.0,
                summary: None,
                stderr_tail: format!("error: {msg}"),
                dir,
            });
        }
        std::fs::create_dir_all(&dir).map_err(|e| StudyError::io(&dir, e))?;
        let summary_path = dir.join("summary.json");
        if summary_path.exists() {
            std::fs::remove_file(&summary_path).map_err(|e| StudyError::io(&summary_path, e))?;
        }
        let stdout_path = dir.join("run.log");
        let stderr_path = dir.join("stderr.log");
        let stdout = std::fs::File::create(&stdout_path).map_err(|e| StudyError::io(&stdout_path, e))?;
        let stderr = std::fs::File::create(&stderr_path).map_err(|e| StudyError::io(&stderr_path, e))?;
        let argv = self.argv(case);
        let mut cmd = Command::new(&argv[0]);
        cmd.args(&argv[1..]).stdin(Stdio::null()).stdout(stdout).stderr(stderr);
        strip_mpi_job_env(&mut cmd);
        let t0 = Instant::now();
        let outcome = match cmd.spawn() {
            Ok(child) => wait_with_timeout(child, self.timeout),
            Err(e) => Err(format!("cannot start {}: {e}", argv[0])),
        };
        let elapsed_s = t0.elapsed().as_secs_f64();
        let tail = tail_of(&stderr_path, TAIL_LINES);
        let mut result = CaseResult {
            status: Status::Failed,
            message: String::new(),
            exit_code: None,
            elapsed_s,
            summary: None,
            stderr_tail: tail.clone(),
            dir,
        };
        match outcome {
            Err(msg) => result.message = msg,
            Ok(Waited::TimedOut) => {
                result.status = Status::Timeout;
                result.message = format!("killed after the timeout of {} s", self.timeout.as_secs_f64());
            }
            Ok(Waited::Exited(st)) if st.success() => {
                result.exit_code = Some(0);
                match read_summary(&summary_path) {
                    Ok(s) => result.summary = Some(s),
                    Err(msg) => {
                        result.status = Status::NoSummary;
                        result.message = msg;
                    }
                }
                if result.summary.is_some() {
                    result.status = Status::Ok;
                }
            }
            Ok(Waited::Exited(st)) => {
                result.exit_code = st.code();
                let why = last_error_line(&tail);
                result.message = match st.code() {
                    Some(2) => format!("bad input (exit 2): {why}"),
                    Some(c) => format!("exit {c}: {why}"),
                    None => format!("killed by a signal: {why}"),
                };
            }
        }
        if result.is_ok() {
            let wall = result.summary.as_ref().and_then(|s| s.get("wall_s")).and_then(|w| w.as_f64());
            match wall {
                Some(w) => println!("ok {w:.3} s (process {elapsed_s:.2} s)"),
                None => println!("ok (process {elapsed_s:.2} s)"),
            }
        } else {
            println!("{} after {elapsed_s:.2} s: {}", result.status.name().to_uppercase(), result.message);
            for l in result.stderr_tail.lines() {
                println!("    | {l}");
            }
        }
        Ok(result)
    }
}

enum Waited {
    Exited(ExitStatus),
    TimedOut,
}

/// Wait for `child`; past `timeout` send SIGTERM (mpirun forwards it to its ranks), then
/// SIGKILL after a grace period.
fn wait_with_timeout(mut child: Child, timeout: Duration) -> Result<Waited, String> {
    let t0 = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(st)) => return Ok(Waited::Exited(st)),
            Ok(None) => {}
            Err(e) => return Err(format!("waiting for the case: {e}")),
        }
        if t0.elapsed() >= timeout {
            break;
        }
        std::thread::sleep(POLL);
    }
    let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    let t1 = Instant::now();
    while t1.elapsed() < GRACE {
        if let Ok(Some(_)) = child.try_wait() {
            return Ok(Waited::TimedOut);
        }
        std::thread::sleep(POLL);
    }
    let _ = child.kill();
    let _ = child.wait();
    Ok(Waited::TimedOut)
}

/// When the study itself was started by mpirun, its children must not inherit that job's
/// identity (they would try to join it): drop the variables mpirun sets for its ranks.
fn strip_mpi_job_env(cmd: &mut Command) {
    const PREFIXES: [&str; 8] = [
        "PMIX_",
        "OMPI_COMM_WORLD_",
        "OMPI_MCA_orte_",
        "OMPI_MCA_ess",
        "OMPI_MCA_pmix",
        "OMPI_UNIVERSE_SIZE",
        "OMPI_FIRST_RANKS",
        "OMPI_APP_CTX_NUM_PROCS",
    ];
    for (k, _) in std::env::vars_os() {
        let k = k.to_string_lossy().into_owned();
        if PREFIXES.iter().any(|p| k.starts_with(p)) || k == "OMPI_NUM_APP_CTX" {
            cmd.env_remove(&k);
        }
    }
}

fn read_summary(path: &Path) -> Result<serde_json::Value, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("exit 0 but no summary.json ({e})"))?;
    serde_json::from_str(&text).map_err(|e| format!("summary.json is not JSON: {e}"))
}

/// The last `n` lines of a text file (lossy UTF-8).
pub fn tail_of(path: &Path, n: usize) -> String {
    let bytes = std::fs::read(path).unwrap_or_default();
    let text = String::from_utf8_lossy(&bytes);
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// The most telling line of a stderr tail: the last `error:` line, else the last line.
fn last_error_line(tail: &str) -> String {
    tail.lines()
        .rev()
        .find(|l| l.trim_start().starts_with("error"))
        .or_else(|| tail.lines().rev().find(|l| !l.trim().is_empty()))
        .unwrap_or("(no stderr)")
        .trim()
        .to_owned()
}

fn shell_quote(s: &str) -> String {
    if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=+:,@".contains(c)) {
        s.to_owned()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_line_and_quoting() {
        assert_eq!(last_error_line("a\nerror: x: bad\nnote"), "error: x: bad");
        assert_eq!(last_error_line("a\nb\n"), "b");
        assert_eq!(last_error_line(""), "(no stderr)");
        assert_eq!(shell_quote("time.dt_s=1e-8"), "time.dt_s=1e-8");
        assert_eq!(shell_quote("a b"), "'a b'");
    }
}
