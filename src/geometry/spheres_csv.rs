//! Sphere lists as CSV: the hand-over from `meltpoint pack` to a scene's
//! `geometry.spheres_file`. One header line `x_m,y_m,z_m,radius_m`, one sphere per line,
//! numbers in the shortest form that reads back to the same `f64`; `#` lines are comments.

use std::path::Path;

use super::{GeometryError, Particle};

/// The header line.
pub const SPHERES_CSV_HEADER: &str = "x_m,y_m,z_m,radius_m";

/// Write `particles` to `path`.
pub fn write_spheres_csv(path: &Path, particles: &[Particle]) -> Result<(), GeometryError> {
    let mut s = String::with_capacity(80 * (particles.len() + 1));
    s.push_str(SPHERES_CSV_HEADER);
    s.push('\n');
    for p in particles {
        s.push_str(&format!("{:e},{:e},{:e},{:e}\n", p.center[0], p.center[1], p.center[2], p.radius));
    }
    std::fs::write(path, s).map_err(|source| GeometryError::Io { path: path.display().to_string(), source })
}

/// Parse sphere CSV text (`what` names it in errors).
pub fn parse_spheres_csv(text: &str) -> Result<Vec<Particle>, GeometryError> {
    let bad = |line: usize, reason: String| GeometryError::SpheresCsv { line, reason };
    let mut out = Vec::new();
    let mut header = false;
    for (n, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if !header {
            if line.replace(' ', "") != SPHERES_CSV_HEADER {
                return Err(bad(n + 1, format!("expected the header `{SPHERES_CSV_HEADER}`, got `{line}`")));
            }
            header = true;
            continue;
        }
        let f: Result<Vec<f64>, _> = line.split(',').map(|v| v.trim().parse::<f64>()).collect();
        match f {
            Ok(v) if v.len() == 4 && v.iter().all(|x| x.is_finite()) && v[3] > 0.0 => {
                out.push(Particle { center: [v[0], v[1], v[2]], radius: v[3] })
            }
            _ => return Err(bad(n + 1, format!("expected 4 finite numbers with radius > 0, got `{line}`"))),
        }
    }
    if out.is_empty() {
        return Err(bad(0, "no spheres".into()));
    }
    Ok(out)
}

/// Read a sphere CSV file.
pub fn read_spheres_csv(path: &Path) -> Result<Vec<Particle>, GeometryError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| GeometryError::Io { path: path.display().to_string(), source })?;
    parse_spheres_csv(&text).map_err(|e| match e {
        GeometryError::SpheresCsv { line, reason } => {
            GeometryError::SpheresCsv { line, reason: format!("{}: {reason}", path.display()) }
        }
        other => other,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_exact() {
        let ps = vec![
            Particle { center: [1.0 / 3.0, 2e-5, -7.25e-6], radius: 1.5e-5 + 1e-21 },
            Particle { center: [0.0, 1e-300, 5.0], radius: 0.1 },
        ];
        let dir = std::env::temp_dir().join(format!("meltpoint-spheres-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("s.csv");
        write_spheres_csv(&f, &ps).unwrap();
        assert_eq!(read_spheres_csv(&f).unwrap(), ps);
        let e = parse_spheres_csv("x_m,y_m,z_m,radius_m\n1,2,3\n").unwrap_err();
        assert!(e.to_string().contains("line 2"), "{e}");
        assert!(parse_spheres_csv("x,y\n").unwrap_err().to_string().contains("header"));
    }
}
