//! Shared helpers of the integration tests: run the binary (optionally under mpirun) with a
//! deadline, so that no test can hang.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The meltpoint binary built for these tests.
pub fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_meltpoint"))
}

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A fresh scratch directory under the target dir.
pub fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `mpirun -n N` with the flags this machine needs (root, oversubscription, no binding so
/// that rayon sees the cores).
pub fn mpirun(n: usize) -> Command {
    let mut c = Command::new("mpirun");
    c.env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .env("OMPI_MCA_rmaps_base_oversubscribe", "1")
        .env("OMPI_MCA_mpi_yield_when_idle", "1")
        .args(["-n", &n.to_string(), "--bind-to", "none"]);
    c
}

/// `meltpoint` on `ranks` ranks: the binary itself for one, under [`mpirun`] for more.
pub fn meltpoint_on(ranks: usize) -> Command {
    if ranks > 1 {
        let mut c = mpirun(ranks);
        c.arg(bin());
        c
    } else {
        Command::new(bin())
    }
}

/// Held while an `mpirun` job runs: the tests of one binary run on parallel threads, and two
/// MPI jobs whose ranks busy-wait would oversubscribe the cores many times over.
static MPI_JOB: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Run `cmd` to completion, killing it after `limit`; panics on a timeout. `mpirun` jobs of
/// one test binary run one at a time.
pub fn run_limited(mut cmd: Command, limit: Duration) -> Output {
    let _one_mpi_job =
        (cmd.get_program() == "mpirun").then(|| MPI_JOB.lock().unwrap_or_else(|e| e.into_inner()));
    cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).stdin(Stdio::null());
    if cmd.get_program() == "mpirun" {
        scrub_singleton_env(&mut cmd);
    }
    let child = cmd.spawn().expect("spawn");
    let pid = child.id();
    let start = Instant::now();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    loop {
        if let Ok(out) = rx.try_recv() {
            return out.expect("wait");
        }
        if start.elapsed() > limit {
            let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
            panic!("command timed out after {limit:?}: {cmd:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Remove from `cmd` the variables an MPI singleton puts into this process's environment
/// (`MPI_Init` without mpirun: `OMPI_MCA_ess=singleton`, `OMPI_MCA_orte_*`, `PMIX_*`, …).
/// An `mpirun` that inherits them exits at once with status 1 and prints nothing; a test
/// binary whose in-process MPI check initializes while another of its tests spawns `mpirun`
/// hits exactly that. Variables the command sets itself, and the user's other `OMPI_MCA_*`
/// choices, are kept. Call just before spawning.
pub fn scrub_singleton_env(cmd: &mut Command) {
    let own: Vec<std::ffi::OsString> = cmd.get_envs().map(|(k, _)| k.to_owned()).collect();
    for (k, _) in std::env::vars_os() {
        let Some(name) = k.to_str() else { continue };
        let singleton = name.starts_with("PMIX_")
            || name.starts_with("ORTE_")
            || name.starts_with("OMPI_MCA_orte_")
            || matches!(name, "OMPI_MCA_ess" | "OMPI_MCA_pmix" | "OMPI_COMMAND" | "OMPI_APP_CTX_NUM_PROCS");
        if singleton && !own.contains(&k) {
            cmd.env_remove(&k);
        }
    }
}

/// stdout and stderr as text.
pub fn text(o: &Output) -> (String, String) {
    (String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned())
}

/// Raw little-endian bytes of `dataset` in the HDF5 `file` (via `h5dump -b LE`).
pub fn h5_bytes(file: &Path, dataset: &str) -> Vec<u8> {
    let tmp = file.with_extension(format!("{}.bin", dataset.replace('/', "_")));
    let o = Command::new("h5dump")
        .arg("-d")
        .arg(dataset)
        .args(["-b", "LE", "-o"])
        .arg(&tmp)
        .arg(file)
        .output()
        .expect("h5dump (hdf5-tools)");
    assert!(
        o.status.success(),
        "h5dump {dataset} {}: {}",
        file.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    let b = std::fs::read(&tmp).expect("h5dump output");
    let _ = std::fs::remove_file(&tmp);
    b
}

/// An f64 dataset.
pub fn h5_f64(file: &Path, dataset: &str) -> Vec<f64> {
    h5_bytes(file, dataset).chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()
}

/// A u64 dataset.
pub fn h5_u64(file: &Path, dataset: &str) -> Vec<u64> {
    h5_bytes(file, dataset).chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().unwrap())).collect()
}

/// `values` of `file` keyed by the global ids in `gids` (rank layouts differ in row order).
pub fn by_gid(file: &Path, gids: &str, values: &str) -> std::collections::BTreeMap<u64, f64> {
    let g = h5_u64(file, gids);
    let v = h5_f64(file, values);
    assert_eq!(g.len(), v.len(), "{gids} vs {values} in {}", file.display());
    let m: std::collections::BTreeMap<u64, f64> = g.into_iter().zip(v).collect();
    m
}

/// The run's summary.json.
pub fn summary_of(dir: &Path) -> serde_json::Value {
    let t = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&t).expect("summary json")
}

/// Largest relative difference of two id-keyed fields (relative to the largest magnitude);
/// panics if their id sets differ.
pub fn field_difference(
    a: &std::collections::BTreeMap<u64, f64>,
    b: &std::collections::BTreeMap<u64, f64>,
) -> f64 {
    assert!(a.keys().eq(b.keys()), "the runs hold different ids ({} vs {})", a.len(), b.len());
    let scale = a.values().fold(0.0f64, |m, v| m.max(v.abs())).max(f64::MIN_POSITIVE);
    a.iter().map(|(k, v)| (v - b[k]).abs()).fold(0.0, f64::max) / scale
}

/// Largest relative difference of the QoIs and energy totals of two runs (every QoI of `a`
/// must be in `b`; PETSc bookkeeping entries are skipped). A QoI that is itself a relative
/// error (`*relative_error*`: a difference of nearly equal numbers, 1e-15 against 2e-15 on
/// two rank counts) is compared absolutely, and the energy totals relative to the largest of
/// them (a scene without heating has input 0 and a loss at round-off).
pub fn summary_difference(a: &Path, b: &Path) -> (f64, String) {
    let (sa, sb) = (summary_of(a), summary_of(b));
    let mut worst = (0.0f64, String::new());
    let qa = sa["qoi"].as_object().expect("qoi");
    for (k, v) in qa {
        if k.starts_with("petsc_") {
            continue;
        }
        let x = v.as_f64().unwrap();
        let y = sb["qoi"][k].as_f64().unwrap_or_else(|| panic!("qoi {k} missing in {}", b.display()));
        let scale = if k.contains("relative_error") { 1.0 } else { x.abs().max(f64::MIN_POSITIVE) };
        let d = (x - y).abs() / scale;
        if d > worst.0 || (x != y && worst.1.is_empty()) {
            worst = (d, format!("qoi.{k}: {x:e} vs {y:e}"));
        }
    }
    let keys = ["input_J", "stored_J", "boundary_loss_J"];
    let scale =
        keys.iter().map(|k| sa["energy"][k].as_f64().unwrap().abs()).fold(f64::MIN_POSITIVE, f64::max);
    for k in keys {
        let x = sa["energy"][k].as_f64().unwrap();
        let y = sb["energy"][k].as_f64().unwrap();
        let d = (x - y).abs() / scale;
        if d > worst.0 {
            worst = (d, format!("energy.{k}: {x:e} vs {y:e}"));
        }
    }
    assert_eq!(sa["steps"], sb["steps"], "step counts differ");
    worst
}

/// The error function to ~1e-15: the Taylor series below 2.5, the continued fraction of erfc
/// (Lentz) above (Abramowitz–Stegun 7.1.26 is too coarse for convergence tests).
pub fn erf(x: f64) -> f64 {
    // Abramowitz–Stegun 7.1.26 is too coarse for convergence tests: use the series/continued
    // fraction split, accurate to ~1e-15.
    if x < 0.0 {
        return -erf(-x);
    }
    if x < 2.5 {
        let mut sum = x;
        let mut term = x;
        let mut n = 0.0;
        loop {
            n += 1.0;
            term *= -x * x / n;
            let add = term / (2.0 * n + 1.0);
            sum += add;
            if add.abs() <= 1e-17 * sum.abs() || n > 300.0 {
                break;
            }
        }
        2.0 / std::f64::consts::PI.sqrt() * sum
    } else {
        // erfc continued fraction (Lentz)
        let mut f = x;
        let mut c = x;
        let mut d = 0.0;
        for k in 1..200 {
            let a = k as f64 / 2.0;
            d = x + a * d;
            d = 1.0 / d;
            c = x + a / c;
            let delta = c * d;
            f *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        1.0 - (-x * x).exp() / (f * std::f64::consts::PI.sqrt())
    }
}
