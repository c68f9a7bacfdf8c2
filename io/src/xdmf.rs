//! XDMF 3 + HDF5 time series of point clouds for ParaView.
//!
//! Each output step writes one HDF5 file `<name>_<step:06>.h5` collectively, with one group
//! per grid (`nodes/positions`, `nodes/temperature`, `points/positions`, ...). Rank 0 then
//! rewrites `<name>.xdmf` (temporary file + rename): a temporal collection whose members are
//! spatial collections of `Polyvertex` grids. The list of steps is mirrored in
//! `<name>.xdmf.json` so that a restarted run can [`XdmfSeries::resume`] the series.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use mpi::collective::SystemOperation;
use mpi::traits::*;
use serde::{Deserialize, Serialize};

use crate::element::ElementKind;
use crate::error::{IoError, Result};
use crate::file::ParFile;

/// Borrowed data of one point array on this rank.
#[derive(Clone, Copy, Debug)]
pub enum ArrayData<'a> {
    /// Floating-point values.
    F64(&'a [f64]),
    /// Unsigned integers (ids).
    U64(&'a [u64]),
    /// Signed integers.
    I64(&'a [i64]),
    /// Bytes (flags, phase).
    U8(&'a [u8]),
}

impl ArrayData<'_> {
    fn len(&self) -> usize {
        match self {
            ArrayData::F64(d) => d.len(),
            ArrayData::U64(d) => d.len(),
            ArrayData::I64(d) => d.len(),
            ArrayData::U8(d) => d.len(),
        }
    }
    fn kind(&self) -> ElementKind {
        match self {
            ArrayData::F64(_) => ElementKind::F64,
            ArrayData::U64(_) => ElementKind::U64,
            ArrayData::I64(_) => ElementKind::I64,
            ArrayData::U8(_) => ElementKind::U8,
        }
    }
}

/// One named per-point array: `width` values per point (1 scalar, 3 vector, 9 tensor).
#[derive(Clone, Copy, Debug)]
pub struct PointArray<'a> {
    /// Array name (becomes the dataset name and the ParaView array name).
    pub name: &'a str,
    /// Values per point.
    pub width: usize,
    /// This rank's values, point-major.
    pub data: ArrayData<'a>,
}

/// One point cloud (e.g. `nodes` or `points`) on this rank.
#[derive(Clone, Debug)]
pub struct PointGrid<'a> {
    /// Grid name (group name in the HDF5 file, block name in ParaView).
    pub name: &'a str,
    /// This rank's positions, `3 × n` (x, y, z per point).
    pub positions: &'a [f64],
    /// Per-point arrays, each with `n` points.
    pub arrays: Vec<PointArray<'a>>,
}

/// Description of one stored array, as referenced from the XDMF file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct XdmfArray {
    /// Array name.
    pub name: String,
    /// Values per point.
    pub width: u64,
    /// Element type.
    pub kind: ElementKind,
}

/// Description of one stored grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct XdmfGrid {
    /// Grid name.
    pub name: String,
    /// Global number of points.
    pub points: u64,
    /// Point arrays.
    pub arrays: Vec<XdmfArray>,
}

/// Description of one output step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct XdmfStep {
    /// Step index.
    pub step: u64,
    /// Simulated time.
    pub time: f64,
    /// HDF5 file name, relative to the XDMF file.
    pub h5_file: String,
    /// Grids of this step.
    pub grids: Vec<XdmfGrid>,
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn attribute_type(width: u64) -> &'static str {
    match width {
        1 => "Scalar",
        3 => "Vector",
        6 => "Tensor6",
        9 => "Tensor",
        _ => "Matrix",
    }
}

fn data_item(out: &mut String, indent: &str, dims: &str, kind: ElementKind, reference: &str) {
    let (number_type, precision) = kind.xdmf_number_type();
    let _ = writeln!(
        out,
        "{indent}<DataItem Dimensions=\"{dims}\" NumberType=\"{number_type}\" Precision=\"{precision}\" Format=\"HDF\">{}</DataItem>",
        xml_escape(reference)
    );
}

/// The XDMF 3 document for `steps` (pure). Grids with no points are left out (ParaView
/// rejects zero-sized data items); a step with no grid at all still gives its time.
pub fn xdmf_document(steps: &[XdmfStep]) -> String {
    let mut out = String::new();
    out.push_str("<?xml version=\"1.0\" ?>\n");
    out.push_str("<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>\n");
    out.push_str("<Xdmf Version=\"3.0\" xmlns:xi=\"http://www.w3.org/2001/XInclude\">\n");
    out.push_str("  <Domain>\n");
    out.push_str("    <Grid Name=\"TimeSeries\" GridType=\"Collection\" CollectionType=\"Temporal\">\n");
    for s in steps {
        let _ = writeln!(
            out,
            "      <Grid Name=\"step_{:06}\" GridType=\"Collection\" CollectionType=\"Spatial\">",
            s.step
        );
        let _ = writeln!(out, "        <Time Value=\"{:e}\"/>", s.time);
        for g in s.grids.iter().filter(|g| g.points > 0) {
            let n = g.points;
            let base = format!("{}:/{}", s.h5_file, g.name);
            let _ = writeln!(out, "        <Grid Name=\"{}\" GridType=\"Uniform\">", xml_escape(&g.name));
            // With an explicit connectivity every reader (also "Xdmf3 Reader") makes one
            // vertex cell per point; without it some build no cells at all.
            let _ = writeln!(
                out,
                "          <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"{n}\" NodesPerElement=\"1\">"
            );
            data_item(
                &mut out,
                "            ",
                &format!("{n}"),
                ElementKind::I64,
                &format!("{base}/connectivity"),
            );
            out.push_str("          </Topology>\n");
            out.push_str("          <Geometry GeometryType=\"XYZ\">\n");
            data_item(
                &mut out,
                "            ",
                &format!("{n} 3"),
                ElementKind::F64,
                &format!("{base}/positions"),
            );
            out.push_str("          </Geometry>\n");
            for a in &g.arrays {
                let _ = writeln!(
                    out,
                    "          <Attribute Name=\"{}\" AttributeType=\"{}\" Center=\"Node\">",
                    xml_escape(&a.name),
                    attribute_type(a.width)
                );
                let dims = if a.width == 1 { format!("{n}") } else { format!("{n} {}", a.width) };
                data_item(&mut out, "            ", &dims, a.kind, &format!("{base}/{}", a.name));
                out.push_str("          </Attribute>\n");
            }
            out.push_str("        </Grid>\n");
        }
        out.push_str("      </Grid>\n");
    }
    out.push_str("    </Grid>\n");
    out.push_str("  </Domain>\n");
    out.push_str("</Xdmf>\n");
    out
}

/// A time series of point-cloud outputs in one directory.
#[derive(Clone, Debug)]
pub struct XdmfSeries {
    dir: PathBuf,
    name: String,
    steps: Vec<XdmfStep>,
}

impl XdmfSeries {
    /// A new, empty series `<dir>/<name>.xdmf`.
    pub fn new(dir: impl Into<PathBuf>, name: &str) -> Self {
        Self { dir: dir.into(), name: name.to_string(), steps: Vec::new() }
    }

    /// Continues a series after a restart from `restart_step`: reloads `<name>.xdmf.json`
    /// (if present) and drops steps after `restart_step`. Every rank may call it.
    pub fn resume(dir: impl Into<PathBuf>, name: &str, restart_step: u64) -> Result<Self> {
        let mut me = Self::new(dir, name);
        let idx = me.index_path();
        match std::fs::read_to_string(&idx) {
            Ok(text) => {
                let steps: Vec<XdmfStep> = serde_json::from_str(&text).map_err(|e| IoError::Corrupt {
                    path: idx.clone(),
                    dataset: "/".into(),
                    detail: e.to_string(),
                })?;
                me.steps = steps.into_iter().filter(|s| s.step <= restart_step).collect();
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(IoError::fs("read", &idx, e)),
        }
        Ok(me)
    }

    /// Path of the XDMF file.
    pub fn xdmf_path(&self) -> PathBuf {
        self.dir.join(format!("{}.xdmf", self.name))
    }

    fn index_path(&self) -> PathBuf {
        self.dir.join(format!("{}.xdmf.json", self.name))
    }

    /// HDF5 file name of a step.
    pub fn h5_file_name(&self, step: u64) -> String {
        format!("{}_{step:06}.h5", self.name)
    }

    /// The steps written so far.
    pub fn steps(&self) -> &[XdmfStep] {
        &self.steps
    }

    /// Writes one output step collectively and updates the XDMF file (rank 0). Returns the
    /// HDF5 file's path. Every rank passes the same grids and array names in the same order.
    pub fn write_step<C: Communicator>(
        &mut self,
        comm: &C,
        step: u64,
        time: f64,
        grids: &[PointGrid<'_>],
    ) -> Result<PathBuf> {
        let made = if comm.rank() == 0 {
            std::fs::create_dir_all(&self.dir).map_err(|e| IoError::fs("create_dir_all", &self.dir, e))
        } else {
            Ok(())
        };
        let h5_name = self.h5_file_name(step);
        let h5_path = self.dir.join(&h5_name);
        agree_root(comm, "create output directory", made)?;
        let check = grids
            .iter()
            .find(|g| {
                let n = g.positions.len() / 3;
                g.positions.len() % 3 != 0
                    || g.arrays.iter().any(|a| a.width == 0 || a.data.len() != n * a.width)
            })
            .map_or(Ok(()), |g| {
                Err(IoError::invalid(g.name, "positions not 3×n or an array not width×n on this rank"))
            });
        crate::file::agree_all(comm, "write_step", check)?;
        let mut file = ParFile::create(comm, &h5_path)?;
        let mut described = Vec::with_capacity(grids.len());
        for g in grids {
            let n = g.positions.len() / 3;
            file.write_column(&format!("{}/positions", g.name), 3, g.positions)?;
            // Global row numbers of this rank's points: the Polyvertex connectivity.
            let mut counts = vec![0u64; comm.size() as usize];
            comm.all_gather_into(&(n as u64), &mut counts[..]);
            let first: u64 = counts[..comm.rank() as usize].iter().sum();
            let conn: Vec<i64> = (0..n as u64).map(|i| (first + i) as i64).collect();
            file.write_column(&format!("{}/connectivity", g.name), 1, &conn)?;
            let mut arrays = Vec::with_capacity(g.arrays.len());
            for a in &g.arrays {
                let ds = format!("{}/{}", g.name, a.name);
                match a.data {
                    ArrayData::F64(d) => file.write_column(&ds, a.width, d)?,
                    ArrayData::U64(d) => file.write_column(&ds, a.width, d)?,
                    ArrayData::I64(d) => file.write_column(&ds, a.width, d)?,
                    ArrayData::U8(d) => file.write_column(&ds, a.width, d)?,
                }
                arrays.push(XdmfArray {
                    name: a.name.to_string(),
                    width: a.width as u64,
                    kind: a.data.kind(),
                });
            }
            let local = n as u64;
            let mut points = 0u64;
            comm.all_reduce_into(&local, &mut points, SystemOperation::sum());
            described.push(XdmfGrid { name: g.name.to_string(), points, arrays });
        }
        file.set_attr("/", "step", &crate::file::AttrValue::U64(step))?;
        file.set_attr("/", "time", &crate::file::AttrValue::F64(time))?;
        file.close()?;
        self.steps.retain(|s| s.step != step);
        self.steps.push(XdmfStep { step, time, h5_file: h5_name, grids: described });
        self.steps.sort_by_key(|s| s.step);
        let written = if comm.rank() == 0 { self.write_xml() } else { Ok(()) };
        agree_root(comm, "write XDMF", written)?;
        Ok(h5_path)
    }

    fn write_xml(&self) -> Result<()> {
        let xml = xdmf_document(&self.steps);
        atomic_write(&self.xdmf_path(), xml.as_bytes())?;
        let json = serde_json::to_string_pretty(&self.steps)
            .map_err(|e| IoError::invalid("xdmf index", e.to_string()))?;
        atomic_write(&self.index_path(), json.as_bytes())
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub(crate) fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(|e| IoError::fs("write", &tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| IoError::fs("rename", &tmp, e))
}

fn agree_root<C: Communicator>(comm: &C, op: &str, local: Result<()>) -> Result<()> {
    let mut flag: u8 = u8::from(local.is_err());
    comm.process_at_rank(0).broadcast_into(&mut flag);
    match local {
        Err(e) => Err(e),
        Ok(()) if flag != 0 => Err(IoError::Mpi { op: op.into(), detail: "failed on rank 0".into() }),
        Ok(()) => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<XdmfStep> {
        vec![
            XdmfStep {
                step: 10,
                time: 1.0e-6,
                h5_file: "field_000010.h5".into(),
                grids: vec![
                    XdmfGrid {
                        name: "nodes".into(),
                        points: 5,
                        arrays: vec![
                            XdmfArray { name: "temperature".into(), width: 1, kind: ElementKind::F64 },
                            XdmfArray { name: "velocity".into(), width: 3, kind: ElementKind::F64 },
                            XdmfArray { name: "id".into(), width: 1, kind: ElementKind::U64 },
                        ],
                    },
                    XdmfGrid { name: "points".into(), points: 0, arrays: vec![] },
                ],
            },
            XdmfStep {
                step: 20,
                time: 2.5e-6,
                h5_file: "field_000020.h5".into(),
                grids: vec![XdmfGrid { name: "points".into(), points: 2, arrays: vec![] }],
            },
        ]
    }

    #[test]
    fn document_references_every_dataset_with_shapes() {
        let doc = xdmf_document(&sample());
        let expect = [
            "<Grid Name=\"TimeSeries\" GridType=\"Collection\" CollectionType=\"Temporal\">",
            "<Grid Name=\"step_000010\" GridType=\"Collection\" CollectionType=\"Spatial\">",
            "<Time Value=\"1e-6\"/>",
            "<Time Value=\"2.5e-6\"/>",
            "<Topology TopologyType=\"Polyvertex\" NumberOfElements=\"5\" NodesPerElement=\"1\">",
            "<DataItem Dimensions=\"5\" NumberType=\"Int\" Precision=\"8\" Format=\"HDF\">field_000010.h5:/nodes/connectivity</DataItem>",
            "<Geometry GeometryType=\"XYZ\">",
            "<DataItem Dimensions=\"5 3\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">field_000010.h5:/nodes/positions</DataItem>",
            "<Attribute Name=\"temperature\" AttributeType=\"Scalar\" Center=\"Node\">",
            "<DataItem Dimensions=\"5\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">field_000010.h5:/nodes/temperature</DataItem>",
            "<Attribute Name=\"velocity\" AttributeType=\"Vector\" Center=\"Node\">",
            "<DataItem Dimensions=\"5 3\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">field_000010.h5:/nodes/velocity</DataItem>",
            "<DataItem Dimensions=\"5\" NumberType=\"UInt\" Precision=\"8\" Format=\"HDF\">field_000010.h5:/nodes/id</DataItem>",
            "<DataItem Dimensions=\"2 3\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">field_000020.h5:/points/positions</DataItem>",
        ];
        for e in expect {
            assert!(doc.contains(e), "missing {e}\n{doc}");
        }
        // The empty `points` grid of step 10 is left out; step 20 has exactly one grid.
        assert_eq!(doc.matches("GridType=\"Uniform\"").count(), 2);
        assert!(!doc.contains("field_000010.h5:/points"));
        // Balanced tags.
        assert_eq!(doc.matches("<Grid ").count(), doc.matches("</Grid>").count());
        assert_eq!(doc.matches("<Attribute ").count(), doc.matches("</Attribute>").count());
        assert_eq!(doc.matches("<Topology ").count(), doc.matches("</Topology>").count());
        assert!(doc.starts_with("<?xml"));
        assert!(doc.trim_end().ends_with("</Xdmf>"));
    }

    #[test]
    fn names_are_escaped() {
        let mut s = sample();
        s[0].grids[0].arrays[0].name = "a<b&\"c\"".into();
        let doc = xdmf_document(&s);
        assert!(doc.contains("Name=\"a&lt;b&amp;&quot;c&quot;\""));
    }

    #[test]
    fn attribute_types_follow_width() {
        assert_eq!(attribute_type(1), "Scalar");
        assert_eq!(attribute_type(3), "Vector");
        assert_eq!(attribute_type(6), "Tensor6");
        assert_eq!(attribute_type(9), "Tensor");
        assert_eq!(attribute_type(2), "Matrix");
    }

    #[test]
    fn index_json_round_trips() {
        let s = sample();
        let json = serde_json::to_string(&s).expect("serialize");
        let back: Vec<XdmfStep> = serde_json::from_str(&json).expect("deserialize");
        assert_eq!(back, s);
    }
}
