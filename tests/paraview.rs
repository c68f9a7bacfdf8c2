//! ParaView reads the field output (issue #7).
//!
//! A small scene (`plate-track-ci`: a Gaussian track over a bare plate, a hot spot on a cool
//! plate, no temperature undershoot) writes fields every 10 steps; the largest nodal
//! temperature of the last field file is read independently with `h5dump`, and
//! `tests/paraview/check_fields.py` runs in ParaView's `pvpython` under Xvfb: it opens the
//! series, checks the temperature arrays of both clouds at every step and the last step's
//! maximum against the h5dump value (1e-6 relative), and renders a PNG. This test then checks
//! the PNG's signature and IHDR header, its size, and decodes it (python3, stdlib zlib only) to
//! make sure it is not one flat colour. A wrong expected maximum must make the script fail.
//!
//! Needs `pvpython` (python3-paraview), `xvfb-run` (xvfb, xauth) and `h5dump` (hdf5-tools), all
//! installed by `jobs/setup-debian.sh`.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

const SCENE: &str = "jobs/scenes/plate-track-ci.toml";
const SCRIPT: &str = "tests/paraview/check_fields.py";

fn have(tool: &str) -> bool {
    Command::new("sh").args(["-c", &format!("command -v {tool}")]).output().is_ok_and(|o| o.status.success())
}

fn require_tools() {
    for t in ["pvpython", "xvfb-run", "h5dump", "python3"] {
        assert!(have(t), "`{t}` is not installed: run `bash jobs/setup-debian.sh`");
    }
}

/// The newest `field_NNNNNN.h5` in `dir` and its step.
fn last_field_file(dir: &Path) -> (u64, PathBuf) {
    std::fs::read_dir(dir)
        .expect("fields dir")
        .filter_map(|e| {
            let p = e.ok()?.path();
            let n = p.file_name()?.to_str()?.to_owned();
            let step = n.strip_prefix("field_")?.strip_suffix(".h5")?.parse().ok()?;
            Some((step, p))
        })
        .max()
        .expect("no field_*.h5 written")
}

/// Held while an `xvfb-run -a` runs: two at once can pick the same display number (the tests
/// of this file run on parallel threads; CI saw "bad X server connection. DISPLAY=:99").
static XVFB: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// `xvfb-run -a` starting its display search at a number no earlier call of this process
/// used: a display released a moment ago can still have its socket while the server shuts
/// down, and a new server on it fails ("bad X server connection", seen in CI).
fn xvfb_run() -> Command {
    static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let k = NEXT.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let n = 100 + (std::process::id() % 400) * 8 + k;
    let mut c = Command::new("xvfb-run");
    c.args(["-a", "-n", &n.to_string()]);
    c
}

fn pvpython_check(xdmf: &Path, png: &Path, expected: f64) -> (Option<i32>, String, String) {
    pvpython_check_attempt(xdmf, png, expected, 1)
}

fn pvpython_check_attempt(
    xdmf: &Path,
    png: &Path,
    expected: f64,
    attempt: u32,
) -> (Option<i32>, String, String) {
    let _x = XVFB.lock().unwrap_or_else(|e| e.into_inner());
    let mut c = xvfb_run();
    c.current_dir(root()).arg("pvpython").arg(root().join(SCRIPT)).arg(xdmf).arg(png);
    // `{:?}` is Rust's shortest round-trip form: the script parses back the same f64.
    c.arg(format!("{expected:?}"));
    let o = run_limited(c, Duration::from_secs(180));
    let (so, se) = text(&o);
    // Xvfb under load sometimes refuses pvpython's render window ("bad X server
    // connection"): that is the display, not the output under test; try a fresh server.
    if o.status.code() != Some(0) && se.contains("bad X server connection") && attempt < 3 {
        eprintln!("note: Xvfb refused the connection (attempt {attempt}); retrying on a new display");
        drop(_x);
        return pvpython_check_attempt(xdmf, png, expected, attempt + 1);
    }
    (o.status.code(), so, se)
}

/// Width, height, bit depth and colour type from the IHDR chunk, which must come first.
fn png_header(bytes: &[u8]) -> (u32, u32, u8, u8) {
    assert!(bytes.len() > 33, "PNG of {} bytes", bytes.len());
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "not a PNG signature");
    assert_eq!(u32::from_be_bytes(bytes[8..12].try_into().unwrap()), 13, "IHDR length");
    assert_eq!(&bytes[12..16], b"IHDR", "first chunk is not IHDR");
    let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    (w, h, bytes[24], bytes[25])
}

/// Decodes an 8-bit RGB/RGBA PNG with python3's zlib and prints `colours drawn_fraction`
/// (distinct RGB values; fraction of pixels that differ from the top-left one).
const DECODE: &str = r#"
import sys, zlib, struct
b = open(sys.argv[1], 'rb').read()
pos, idat, w = 8, b'', 0
while pos < len(b):
    n, = struct.unpack('>I', b[pos:pos+4]); t = b[pos+4:pos+8]; d = b[pos+8:pos+8+n]; pos += 12 + n
    if t == b'IHDR':
        w, h, depth, ct = struct.unpack('>IIBB', d[:10])
    elif t == b'IDAT':
        idat += d
assert depth == 8 and ct in (2, 6), (depth, ct)
bpp = 3 if ct == 2 else 4
raw = zlib.decompress(idat); stride = w * bpp
prev = bytearray(stride); rows = []
for y in range(h):
    f = raw[y*(stride+1)]; line = bytearray(raw[y*(stride+1)+1:(y+1)*(stride+1)])
    for i in range(stride):
        a = line[i-bpp] if i >= bpp else 0; up = prev[i]; c = prev[i-bpp] if i >= bpp else 0
        if f == 1: line[i] = (line[i] + a) & 255
        elif f == 2: line[i] = (line[i] + up) & 255
        elif f == 3: line[i] = (line[i] + (a + up) // 2) & 255
        elif f == 4:
            p = a + up - c; pa, pb, pc = abs(p-a), abs(p-up), abs(p-c)
            line[i] = (line[i] + (a if pa <= pb and pa <= pc else up if pb <= pc else c)) & 255
    rows.append(bytes(line)); prev = line
px = [r[i:i+3] for r in rows for i in range(0, stride, bpp)]
bg = px[0]
print(len(set(px)), sum(1 for p in px if p != bg) / len(px))
"#;

#[test]
fn paraview_reads_the_field_series_and_renders_the_temperature() {
    require_tools();
    let out = scratch("paraview");
    let run = out.join("run");
    let mut c = Command::new(bin());
    c.current_dir(root()).args(["run", SCENE, "--out"]).arg(&run).args([
        "--set",
        "time.end_s=2e-4",
        "--set",
        "output.fields_every_steps=5",
    ]);
    let o = run_limited(c, Duration::from_secs(300));
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{so}\n{se}");

    let fields = run.join("fields");
    let xdmf = fields.join("field.xdmf");
    assert!(xdmf.is_file());
    let (step, last) = last_field_file(&fields);
    assert_eq!(step, 20, "the last field file is the last step (2e-4 s / 1e-5 s)");
    let theta = h5_f64(&last, "/nodes/temperature");
    assert!(!theta.is_empty());
    let max = theta.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!(max.is_finite() && max > 1000.0, "the track heats the plate: max {max} K");
    // The summary's max_temperature_K is a running maximum over all steps.
    let sum: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    let running = sum["qoi"]["max_temperature_K"].as_f64().expect("qoi.max_temperature_K");
    assert!(running >= max, "running max {running} K below the last step's {max} K");

    let png = out.join("temperature.png");
    let (code, so, se) = pvpython_check(&xdmf, &png, max);
    assert_eq!(code, Some(0), "check_fields.py failed:\n{so}\n{se}");
    assert!(so.contains("check_fields: OK"), "{so}\n{se}");
    println!("{}", so.trim());

    let bytes = std::fs::read(&png).expect("the script wrote no PNG");
    let (w, h, depth, colour) = png_header(&bytes);
    assert_eq!((w, h), (1000, 700), "PNG size");
    assert_eq!(depth, 8, "bit depth");
    assert!(colour == 2 || colour == 6, "colour type {colour} (want RGB or RGBA)");
    assert!(bytes.len() > 20_000, "PNG of only {} bytes", bytes.len());
    let d = Command::new("python3").args(["-c", DECODE]).arg(&png).output().expect("python3");
    assert!(d.status.success(), "PNG decode: {}", String::from_utf8_lossy(&d.stderr));
    let t = String::from_utf8_lossy(&d.stdout);
    let mut it = t.split_whitespace();
    let colours: usize = it.next().and_then(|v| v.parse().ok()).expect("colour count");
    let drawn: f64 = it.next().and_then(|v| v.parse().ok()).expect("drawn fraction");
    println!("PNG: {} bytes, {colours} colours, {:.1} % of the pixels drawn", bytes.len(), 100.0 * drawn);
    assert!(colours > 100, "{colours} distinct colours: the picture is (nearly) flat");
    assert!(drawn > 0.02, "only {:.2} % of the pixels differ from the background", 100.0 * drawn);

    // The check is not vacuous: a maximum off by 1e-5 (relative) is reported as a failure.
    let (code, so, se) = pvpython_check(&xdmf, &out.join("wrong.png"), max * (1.0 + 1e-5));
    assert_eq!(code, Some(1), "a wrong expected maximum must fail:\n{so}\n{se}");
    assert!(se.contains("check_fields: FAIL: last step"), "{se}");
}

/// The ray series (`output.rays = true`, issue #5): cube-rays-ci writes `fields/rays.xdmf` at
/// every field step, with the rays in flight (none once the laser is off and the last rays
/// have left). `tests/paraview/check_rays.py` opens it with ParaView's XDMF Reader and checks
/// the ray count of every step against the HDF5 files, the arrays, unit directions and
/// positive energies, and that the empty steps load. The ray state is the same on every rank
/// and rank 0 writes it: the files of a 2-rank run hold the same rays, bitwise. A wrong count
/// must make the script fail.
#[test]
fn paraview_reads_the_ray_series() {
    require_tools();
    let out = scratch("paraview-rays");
    let args = |dir: &Path| -> Vec<std::ffi::OsString> {
        let mut v: Vec<std::ffi::OsString> =
            ["run", "jobs/scenes/cube-rays-ci.toml", "--out"].iter().map(Into::into).collect();
        v.push(dir.into());
        for s in ["output.rays=true", "output.fields_every_steps=500"] {
            v.push("--set".into());
            v.push(s.into());
        }
        v
    };
    let one = out.join("one");
    let mut c = meltpoint_on(1);
    c.current_dir(root()).args(args(&one));
    let o = run_limited(c, Duration::from_secs(300));
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    let two = out.join("two");
    let mut c = meltpoint_on(2);
    c.current_dir(root()).args(args(&two));
    let o = run_limited(c, Duration::from_secs(300));
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));

    let fields = one.join("fields");
    let mut counts = Vec::new();
    for step in (500..=4000).step_by(500) {
        let f = fields.join(format!("rays_{step:06}.h5"));
        let x = h5_f64(&f, "/rays/positions");
        let e = h5_f64(&f, "/rays/energy_J");
        assert_eq!(x.len(), 3 * e.len(), "{}", f.display());
        counts.push(e.len());
        let f2 = two.join("fields").join(format!("rays_{step:06}.h5"));
        for ds in ["/rays/positions", "/rays/energy_J", "/rays/direction", "/rays/level", "/rays/index"] {
            assert_eq!(h5_bytes(&f, ds), h5_bytes(&f2, ds), "{ds} at step {step}: 1 vs 2 ranks");
        }
    }
    // Rays in flight while the laser is on (to 2e-5 s = step 2000), none at the end.
    assert!(counts[..4].iter().all(|&n| n > 0) && *counts.last().unwrap() == 0, "{counts:?}");
    let list = |c: &[usize]| c.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(",");
    let check = |counts: &str| {
        let _x = XVFB.lock().unwrap_or_else(|e| e.into_inner());
        let mut c = xvfb_run();
        c.current_dir(root()).args(["pvpython", "tests/paraview/check_rays.py"]);
        c.arg(fields.join("rays.xdmf")).arg(counts);
        let o = run_limited(c, Duration::from_secs(180));
        (o.status.code(), text(&o))
    };
    let (code, (so, se)) = check(&list(&counts));
    assert_eq!(code, Some(0), "check_rays.py failed:\n{so}\n{se}");
    println!("{}", so.trim());
    let mut wrong = counts.clone();
    wrong[0] += 1;
    let (code, (so, se)) = check(&list(&wrong));
    assert_eq!(code, Some(1), "a wrong ray count must fail:\n{so}\n{se}");
    assert!(se.contains("check_rays: FAIL"), "{se}");
}
