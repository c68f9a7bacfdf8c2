//! Quantity-of-interest time series as CSV: header once, one row per call, rank 0 only.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{IoError, Result};

/// A CSV table of named `f64` columns. On ranks other than the root it does nothing.
#[derive(Debug)]
pub struct QoiTable {
    path: PathBuf,
    columns: Vec<String>,
    file: Option<File>,
}

/// The CSV header line for `columns` (pure).
pub fn csv_header(columns: &[&str]) -> String {
    columns.join(",")
}

/// One CSV row: values in Rust's shortest round-trip form, so they parse back exactly (pure).
pub fn csv_row(values: &[f64]) -> String {
    values.iter().map(|v| format!("{v:e}")).collect::<Vec<_>>().join(",")
}

impl QoiTable {
    /// Creates (truncates) the table and writes the header; `is_root` is `rank == 0`.
    pub fn create(is_root: bool, path: impl AsRef<Path>, columns: &[&str]) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        check_names(columns)?;
        let file = if is_root {
            let mut f = File::create(&path).map_err(|e| IoError::fs("create", &path, e))?;
            writeln!(f, "{}", csv_header(columns)).map_err(|e| IoError::fs("write", &path, e))?;
            Some(f)
        } else {
            None
        };
        Ok(Self { path, columns: columns.iter().map(|c| c.to_string()).collect(), file })
    }

    /// Opens an existing table to append rows after a restart; its header must equal
    /// `columns`. Rows with a `step` (first column) greater than `restart_step` are dropped.
    pub fn append(
        is_root: bool,
        path: impl AsRef<Path>,
        columns: &[&str],
        restart_step: Option<f64>,
    ) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        check_names(columns)?;
        if !is_root {
            return Ok(Self { path, columns: columns.iter().map(|c| c.to_string()).collect(), file: None });
        }
        let text = std::fs::read_to_string(&path).map_err(|e| IoError::fs("read", &path, e))?;
        let mut lines = text.lines();
        let header = lines.next().unwrap_or("");
        if header != csv_header(columns) {
            return Err(IoError::Corrupt {
                path,
                dataset: "header".into(),
                detail: format!("found `{header}`, expected `{}`", csv_header(columns)),
            });
        }
        let kept: Vec<&str> = lines
            .filter(|l| match (restart_step, l.split(',').next()) {
                (Some(limit), Some(first)) => first.parse::<f64>().is_ok_and(|s| s <= limit),
                _ => true,
            })
            .collect();
        let mut body = String::from(header);
        body.push('\n');
        for l in kept {
            body.push_str(l);
            body.push('\n');
        }
        crate::xdmf::atomic_write(&path, body.as_bytes())?;
        let file = OpenOptions::new().append(true).open(&path).map_err(|e| IoError::fs("open", &path, e))?;
        Ok(Self { path, columns: columns.iter().map(|c| c.to_string()).collect(), file: Some(file) })
    }

    /// Appends one row (flushed); `values.len()` must equal the column count.
    pub fn row(&mut self, values: &[f64]) -> Result<()> {
        if values.len() != self.columns.len() {
            return Err(IoError::invalid(
                self.path.display().to_string(),
                format!("{} values for {} columns", values.len(), self.columns.len()),
            ));
        }
        if let Some(f) = self.file.as_mut() {
            writeln!(f, "{}", csv_row(values)).map_err(|e| IoError::fs("write", &self.path, e))?;
            f.flush().map_err(|e| IoError::fs("flush", &self.path, e))?;
        }
        Ok(())
    }

    /// The table's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

fn check_names(columns: &[&str]) -> Result<()> {
    match columns.iter().find(|c| c.is_empty() || c.contains([',', '\n', '"'])) {
        Some(c) => Err(IoError::invalid("QoiTable", format!("bad column name `{c}`"))),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("meltpoint-io-qoi-{}-{name}", std::process::id()));
        let _ = std::fs::create_dir_all(&d);
        d.join("qoi.csv")
    }

    #[test]
    fn rows_parse_back_exactly() {
        let vals = [1.0, 0.1 + 0.2, -3.5e-300, 1e300];
        let row = csv_row(&vals);
        let back: Vec<f64> = row.split(',').map(|s| s.parse().expect("parse")).collect();
        assert_eq!(back, vals);
    }

    #[test]
    fn header_once_rows_appended_and_restart_truncates() {
        let p = tmp("a");
        let mut t = QoiTable::create(true, &p, &["step", "t_max"]).expect("create");
        t.row(&[1.0, 300.0]).expect("row");
        t.row(&[2.0, 310.5]).expect("row");
        t.row(&[3.0, 320.0]).expect("row");
        assert!(t.row(&[1.0]).is_err());
        drop(t);
        let text = std::fs::read_to_string(&p).expect("read");
        assert_eq!(text, "step,t_max\n1e0,3e2\n2e0,3.105e2\n3e0,3.2e2\n");
        let mut t = QoiTable::append(true, &p, &["step", "t_max"], Some(2.0)).expect("append");
        t.row(&[3.0, 999.0]).expect("row");
        drop(t);
        let text = std::fs::read_to_string(&p).expect("read");
        assert_eq!(text, "step,t_max\n1e0,3e2\n2e0,3.105e2\n3e0,9.99e2\n");
        assert!(QoiTable::append(true, &p, &["step", "other"], None).is_err());
        let _ = std::fs::remove_dir_all(p.parent().expect("dir"));
    }

    #[test]
    fn non_root_writes_nothing() {
        let p = tmp("b");
        let _ = std::fs::remove_file(&p);
        let mut t = QoiTable::create(false, &p, &["a"]).expect("create");
        t.row(&[1.0]).expect("row");
        assert!(!p.exists());
        assert!(QoiTable::create(true, &p, &["a,b"]).is_err());
        let _ = std::fs::remove_dir_all(p.parent().expect("dir"));
    }
}
