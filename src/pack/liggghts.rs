#![allow(non_snake_case)] // units are part of field names: ke_stop_J
//! The LIGGGHTS engine: a powder layer settled under gravity by the real DEM binary.
//!
//! meltpoint draws the diameters (seeded, exactly the distribution asked for, no radius
//! classes) and places the particles on a loose, non-overlapping lattice above the plate
//! ([`initial_positions`]), writes them as a LIGGGHTS data file (`atom_style granular`:
//! id, type, diameter, density, x, y, z) and an input script ([`input_script`]): Hertz normal
//! contacts with tangential history (Coulomb friction) and optional constant directional
//! torque rolling friction, a plate (`zplane`) and four side walls (`xplane`, `yplane`) as
//! granular walls of the same material, gravity, `nve/sphere` integration with a time step
//! of a fraction of the Rayleigh time of the smallest particle, a free fall of the initial
//! bed height, then runs of `check_steps` until the kinetic energy is small (or the time
//! limit). The final positions are dumped with 17 significant digits and read back. LIGGGHTS
//! in serial is deterministic: the same seed gives the same bed bitwise.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use super::spec::LiggghtsSpec;
use super::PackError;
use crate::geometry::random::{streams, uniform};
use crate::geometry::Particle;

/// The box the particles are settled in.
#[derive(Debug, Clone, Copy)]
pub struct Container {
    pub region_min: [f64; 2],
    pub region_max: [f64; 2],
    pub plate_z: f64,
}

/// Loose start: particles in index order along x rows (gap `gap` between neighbours), rows
/// stacked in y, layers in z, each band as high as its largest particle plus `gap`; a seeded
/// jitter of up to `gap/4` in y and z breaks the lattice symmetry. No two particles, and no
/// particle and a wall, are closer than `gap/2`.
pub fn initial_positions(diameters: &[f64], c: &Container, gap: f64, seed: u64) -> Vec<[f64; 3]> {
    let lx = c.region_max[0] - c.region_min[0];
    let ly = c.region_max[1] - c.region_min[1];
    // rows along x
    let mut rows: Vec<Vec<usize>> = vec![Vec::new()];
    let mut used = gap;
    for (i, &d) in diameters.iter().enumerate() {
        if used + d + gap > lx && !rows.last().unwrap().is_empty() {
            rows.push(Vec::new());
            used = gap;
        }
        rows.last_mut().unwrap().push(i);
        used += d + gap;
    }
    let row_h: Vec<f64> = rows.iter().map(|r| r.iter().map(|&i| diameters[i]).fold(0.0, f64::max)).collect();
    let mut pos = vec![[0.0; 3]; diameters.len()];
    let (mut y, mut z, mut layer_h) = (c.region_min[1] + gap, c.plate_z + gap, 0.0f64);
    for (row, &h) in rows.iter().zip(&row_h) {
        if y + h + gap > c.region_min[1] + ly && layer_h > 0.0 {
            y = c.region_min[1] + gap;
            z += layer_h + gap;
            layer_h = 0.0;
        }
        let mut x = c.region_min[0] + gap;
        for &i in row {
            let d = diameters[i];
            let jy = 0.25 * gap * (2.0 * uniform(seed, streams::DEM_START, 2 * i as u64) - 1.0);
            let jz = 0.25 * gap * uniform(seed, streams::DEM_START, 2 * i as u64 + 1);
            pos[i] = [x + 0.5 * d, y + 0.5 * h + jy, z + 0.5 * d + jz];
            x += d + gap;
        }
        y += h + gap;
        layer_h = layer_h.max(h);
    }
    pos
}

/// Rayleigh time `π r √(ρ/G) / (0.1631 ν + 0.8766)` of a sphere of radius `r`, `G = E / (2(1 + ν))`
/// (the critical time step of a Hertzian DEM, Li, Xu & Thornton 2005).
pub fn rayleigh_time(r: f64, e: f64, nu: f64, rho: f64) -> f64 {
    let g = e / (2.0 * (1.0 + nu));
    std::f64::consts::PI * r * (rho / g).sqrt() / (0.1631 * nu + 0.8766)
}

/// The run parameters the script is written with (reported in `packing.json`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct DemPlan {
    pub timestep_s: f64,
    pub free_fall_steps: u64,
    pub check_steps: u64,
    pub max_checks: u64,
    pub ke_stop_J: f64,
}

/// The plan for `diameters` at `positions` (see [`LiggghtsSpec`]).
pub fn plan(diameters: &[f64], positions: &[[f64; 3]], d50: f64, c: &Container, l: &LiggghtsSpec) -> DemPlan {
    let d_min = diameters.iter().copied().fold(f64::INFINITY, f64::min);
    let dt = l.rayleigh_fraction
        * rayleigh_time(0.5 * d_min, l.youngs_modulus_Pa, l.poisson_ratio, l.density_kg_m3);
    let top = positions.iter().zip(diameters).map(|(p, d)| p[2] + 0.5 * d).fold(c.plate_z, f64::max);
    let t_fall = (2.0 * (top - c.plate_z) / l.gravity_m_s2).sqrt();
    let free_fall_steps = (t_fall / dt).ceil() as u64;
    let total = (l.max_time_s / dt).ceil() as u64;
    let max_checks = total.saturating_sub(free_fall_steps).div_ceil(l.check_steps).max(1);
    let m50 = l.density_kg_m3 * std::f64::consts::PI / 6.0 * d50.powi(3);
    let ke_stop_J = l.ke_fraction * diameters.len() as f64 * m50 * l.gravity_m_s2 * d50;
    DemPlan { timestep_s: dt, free_fall_steps, check_steps: l.check_steps, max_checks, ke_stop_J }
}

/// The LIGGGHTS data file of the start configuration.
pub fn data_file(diameters: &[f64], positions: &[[f64; 3]], c: &Container, l: &LiggghtsSpec) -> String {
    let d_max = diameters.iter().copied().fold(0.0, f64::max);
    let top = positions.iter().zip(diameters).map(|(p, d)| p[2] + 0.5 * d).fold(c.plate_z, f64::max);
    let mut s = format!(
        "LIGGGHTS data file written by meltpoint pack\n\n{} atoms\n1 atom types\n\n{:e} {:e} xlo xhi\n{:e} {:e} ylo yhi\n{:e} {:e} zlo zhi\n\nAtoms\n\n",
        diameters.len(),
        c.region_min[0] - d_max,
        c.region_max[0] + d_max,
        c.region_min[1] - d_max,
        c.region_max[1] + d_max,
        c.plate_z - d_max,
        top + 2.0 * d_max
    );
    for (i, (p, d)) in positions.iter().zip(diameters).enumerate() {
        s.push_str(&format!("{} 1 {:e} {:e} {:e} {:e} {:e}\n", i + 1, d, l.density_kg_m3, p[0], p[1], p[2]));
    }
    s
}

/// The LIGGGHTS input script (see the module documentation).
pub fn input_script(c: &Container, d_min: f64, l: &LiggghtsSpec, p: &DemPlan, seed: u64) -> String {
    let rolling = if l.rolling_friction > 0.0 { " rolling_friction cdt" } else { "" };
    let model = format!("model hertz tangential history{rolling}");
    let mut s = format!(
        "# meltpoint pack: LIGGGHTS settling of a powder layer (seed {seed}); written by meltpoint, do not edit\n\
         atom_style granular\n\
         atom_modify map array\n\
         boundary f f f\n\
         newton off\n\
         communicate single vel yes\n\
         units si\n\
         read_data data.pack\n\
         neighbor {skin:e} bin\n\
         neigh_modify delay 0\n\
         fix m1 all property/global youngsModulus peratomtype {e:e}\n\
         fix m2 all property/global poissonsRatio peratomtype {nu}\n\
         fix m3 all property/global coefficientRestitution peratomtypepair 1 {rest}\n\
         fix m4 all property/global coefficientFriction peratomtypepair 1 {mu}\n",
        skin = 0.25 * d_min,
        e = l.youngs_modulus_Pa,
        nu = l.poisson_ratio,
        rest = l.restitution,
        mu = l.friction,
    );
    if l.rolling_friction > 0.0 {
        s.push_str(&format!(
            "fix m5 all property/global coefficientRollingFriction peratomtypepair 1 {}\n",
            l.rolling_friction
        ));
    }
    s.push_str(&format!("pair_style gran {model}\npair_coeff * *\ntimestep {:e}\n", p.timestep_s));
    s.push_str(&format!("fix gravi all gravity {} vector 0.0 0.0 -1.0\n", l.gravity_m_s2));
    let walls = [
        ("plate", "zplane", c.plate_z),
        ("wx0", "xplane", c.region_min[0]),
        ("wx1", "xplane", c.region_max[0]),
        ("wy0", "yplane", c.region_min[1]),
        ("wy1", "yplane", c.region_max[1]),
    ];
    for (name, prim, at) in walls {
        s.push_str(&format!("fix {name} all wall/gran {model} primitive type 1 {prim} {at:e}\n"));
    }
    s.push_str(&format!(
        "fix integr all nve/sphere\n\
         variable ke equal ke\n\
         variable t equal step\n\
         thermo_style custom step atoms ke\n\
         thermo {check}\n\
         thermo_modify lost error norm no\n\
         run {fall}\n\
         variable chk loop {max_checks}\n\
         label settle\n\
         run {check}\n\
         if \"${{ke}} < {ke_stop:e}\" then \"jump SELF settled\"\n\
         next chk\n\
         jump SELF settle\n\
         print \"MELTPOINT_UNSETTLED step ${{t}} ke ${{ke}}\"\n\
         jump SELF write\n\
         label settled\n\
         print \"MELTPOINT_SETTLED step ${{t}} ke ${{ke}}\"\n\
         label write\n\
         dump final all custom 1 final.dump id x y z radius\n\
         dump_modify final sort id format \"%d %.17g %.17g %.17g %.17g\"\n\
         run 0\n",
        check = p.check_steps,
        fall = p.free_fall_steps,
        max_checks = p.max_checks,
        ke_stop = p.ke_stop_J,
    ));
    s
}

/// What a LIGGGHTS run ended with.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DemOutcome {
    /// Whether the kinetic energy fell below the threshold before the time limit.
    pub settled: bool,
    /// Steps run.
    pub steps: u64,
    /// Simulated time (s).
    pub time_s: f64,
    /// Final translational kinetic energy (J).
    pub kinetic_energy_J: f64,
    /// Wall-clock time of the LIGGGHTS process (s).
    pub wall_s: f64,
    /// The LIGGGHTS version line.
    pub version: String,
}

/// Read a `dump custom ... id x y z radius` file: particles in id order.
pub fn read_dump(path: &Path) -> Result<Vec<Particle>, PackError> {
    let bad = |reason: String| PackError::Dump { path: path.to_path_buf(), reason };
    let text = std::fs::read_to_string(path).map_err(|e| PackError::io(path, e))?;
    let (_, atoms) = text.split_once("ITEM: ATOMS").ok_or_else(|| bad("no ITEM: ATOMS section".into()))?;
    let mut lines = atoms.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split_whitespace().collect();
    if header != ["id", "x", "y", "z", "radius"] {
        return Err(bad(format!("columns {header:?}, expected id x y z radius")));
    }
    let mut out: Vec<(u64, Particle)> = Vec::new();
    for (n, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let f: Vec<&str> = line.split_whitespace().collect();
        let num = |k: usize| -> Result<f64, PackError> {
            f.get(k)
                .and_then(|v| v.parse::<f64>().ok())
                .ok_or_else(|| bad(format!("atom line {}: `{line}`", n + 1)))
        };
        let id = num(0)? as u64;
        let p = Particle { center: [num(1)?, num(2)?, num(3)?], radius: num(4)? };
        if !(p.radius > 0.0 && p.center.iter().all(|x| x.is_finite())) {
            return Err(bad(format!("atom {id}: not a finite sphere")));
        }
        out.push((id, p));
    }
    out.sort_by_key(|(id, _)| *id);
    Ok(out.into_iter().map(|(_, p)| p).collect())
}

/// Write the start configuration and the script into `dir`, run `l.binary` there on one
/// process, and read the settled particles back (same order and radii as `diameters`).
pub fn run(
    diameters: &[f64],
    positions: &[[f64; 3]],
    d50: f64,
    c: &Container,
    l: &LiggghtsSpec,
    seed: u64,
    dir: &Path,
) -> Result<(Vec<Particle>, DemOutcome, DemPlan), PackError> {
    std::fs::create_dir_all(dir).map_err(|e| PackError::io(dir, e))?;
    let d_min = diameters.iter().copied().fold(f64::INFINITY, f64::min);
    let p = plan(diameters, positions, d50, c, l);
    let write = |name: &str, text: &str| {
        let f = dir.join(name);
        std::fs::write(&f, text).map_err(|e| PackError::io(&f, e))
    };
    write("data.pack", &data_file(diameters, positions, c, l))?;
    write("in.pack", &input_script(c, d_min, l, &p, seed))?;
    let dump = dir.join("final.dump");
    let _ = std::fs::remove_file(&dump);
    let stdout_path = dir.join("stdout.txt");
    let stdout = std::fs::File::create(&stdout_path).map_err(|e| PackError::io(&stdout_path, e))?;
    let stderr_path = dir.join("stderr.txt");
    let stderr = std::fs::File::create(&stderr_path).map_err(|e| PackError::io(&stderr_path, e))?;
    let t0 = Instant::now();
    let mut child = Command::new(&l.binary)
        .args(["-in", "in.pack", "-log", "log.liggghts", "-echo", "none"])
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .spawn()
        .map_err(|e| PackError::LiggghtsMissing { binary: l.binary.clone(), reason: e.to_string() })?;
    let status = loop {
        if let Some(st) = child.try_wait().map_err(|e| PackError::io(dir, e))? {
            break st;
        }
        if t0.elapsed() > Duration::from_secs_f64(l.timeout_s) {
            let _ = child.kill();
            let _ = child.wait();
            return Err(PackError::LiggghtsFailed {
                dir: dir.to_path_buf(),
                reason: format!("timed out after liggghts.timeout_s = {} s", l.timeout_s),
                tail: tail(&stdout_path),
            });
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let wall_s = t0.elapsed().as_secs_f64();
    let err_text = std::fs::read_to_string(&stderr_path).unwrap_or_default();
    let out_text = std::fs::read_to_string(&stdout_path).unwrap_or_default();
    if !status.success() || out_text.contains("ERROR") {
        let mut t = tail(&stdout_path);
        if !err_text.trim().is_empty() {
            t.push_str("\nstderr: ");
            t.push_str(err_text.trim());
        }
        return Err(PackError::LiggghtsFailed {
            dir: dir.to_path_buf(),
            reason: format!("exit status {status}"),
            tail: t,
        });
    }
    let marker = out_text
        .lines()
        .rev()
        .find(|s| s.starts_with("MELTPOINT_SETTLED") || s.starts_with("MELTPOINT_UNSETTLED"))
        .ok_or_else(|| PackError::LiggghtsFailed {
            dir: dir.to_path_buf(),
            reason: "no settling line in its output".into(),
            tail: tail(&stdout_path),
        })?;
    let f: Vec<&str> = marker.split_whitespace().collect();
    let steps = f.get(2).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0) as u64;
    let ke = f.get(4).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN);
    let version = out_text.lines().find(|s| s.starts_with("LIGGGHTS")).unwrap_or("").trim().to_owned();
    let particles = read_dump(&dump)?;
    if particles.len() != diameters.len() {
        return Err(PackError::Dump {
            path: dump,
            reason: format!("{} particles, {} were inserted", particles.len(), diameters.len()),
        });
    }
    let outcome = DemOutcome {
        settled: f[0] == "MELTPOINT_SETTLED",
        steps,
        time_s: steps as f64 * p.timestep_s,
        kinetic_energy_J: ke,
        wall_s,
        version,
    };
    Ok((particles, outcome, p))
}

/// The last lines of a file (for error messages).
fn tail(path: &PathBuf) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(8)..].join("\n")
}
