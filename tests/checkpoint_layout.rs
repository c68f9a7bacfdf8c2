//! The checkpoint layout documented in `io/README.md` is the one `h5dump` shows (issue #7).
//!
//! Four real checkpoints are written: `plate-track-ci` (no rays) on one rank and under
//! `mpirun -n 2`, `cube-rays-ci` stopped at step 1000, inside the irradiation, so that rays
//! are in flight and every `rays/` column exists, and the thermo-elastic
//! `tests/scenes/cube-free-laser.toml` with its mechanical columns. `h5dump -H` lists their groups, datasets and
//! attributes; the README's tables are parsed at test time, so editing either side alone makes
//! a test fail:
//!
//! - `io_file_layout_table_matches_the_checkpoints`: the "File layout" table of `ParFile`
//!   files: every dataset matches one of its rows (patterns: `<group>` and `<name>` stand for
//!   one path segment, `{a,b}` for alternatives) with a documented type and shape (`P` = the
//!   root attribute `writer_ranks`); every column has its chunk table and vice versa, with
//!   writer offsets and counts that tile the column; `_meltpoint_io` @ `columns` lists exactly
//!   the columns; every attribute is a scalar of a documented type.
//! - `root_attributes_table_matches_the_checkpoints`: the "Root attributes" table of the
//!   "Checkpoints" section: every documented attribute is there with its type, every root
//!   attribute of a checkpoint is documented, and strings carry the character set the File
//!   layout table names for attributes.
//! - `solver_groups_and_columns_are_documented`: the groups the solver adds (the sentence
//!   "The solver adds the groups `a/`, `b/` ...", plus any table of the "Checkpoints" section
//!   whose first column is `path`, `column` or `dataset`): every group and column of a
//!   checkpoint outside `_meltpoint_io/` is documented, and every documented group or column
//!   exists in at least one of the four checkpoints.

mod common;
use common::*;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

// ---------------------------------------------------------------------------------------------
// h5dump -H

#[derive(Debug, Clone, PartialEq)]
enum Space {
    Scalar,
    Simple(Vec<u64>),
}

#[derive(Debug, Clone)]
struct Object {
    /// `f64`, `u64`, `i64`, `u8`, `u32`, `string`, or the raw h5dump type.
    ty: String,
    /// `H5T_CSET_ASCII` / `H5T_CSET_UTF8` for strings.
    cset: Option<String>,
    space: Space,
}

#[derive(Debug, Default)]
struct Layout {
    /// Group paths without the leading `/` (the root is left out).
    groups: BTreeSet<String>,
    /// Dataset path (no leading `/`) → type and shape.
    datasets: BTreeMap<String, Object>,
    /// (object path, `""` for the root; attribute name) → type and shape.
    attrs: BTreeMap<(String, String), Object>,
}

fn type_name(raw: &str) -> String {
    match raw {
        "H5T_IEEE_F64LE" => "f64",
        "H5T_STD_U64LE" => "u64",
        "H5T_STD_I64LE" => "i64",
        "H5T_STD_U8LE" => "u8",
        "H5T_STD_U32LE" => "u32",
        "H5T_STRING" => "string",
        other => other,
    }
    .to_owned()
}

#[derive(Debug)]
enum Kind {
    Group,
    Dataset,
    Attribute,
    Other,
}

struct Frame {
    kind: Kind,
    name: String,
    ty: Option<String>,
    cset: Option<String>,
    space: Option<Space>,
}

fn parse_space(t: &str) -> Space {
    // `DATASPACE  SCALAR` or `DATASPACE  SIMPLE { ( 524, 3 ) / ( 524, 3 ) }`
    let rest = t.trim_start_matches("DATASPACE").trim();
    if rest.starts_with("SCALAR") {
        return Space::Scalar;
    }
    let inner = rest.split('(').nth(1).and_then(|s| s.split(')').next()).unwrap_or("");
    Space::Simple(inner.split(',').filter_map(|v| v.trim().parse().ok()).collect())
}

fn parse_h5dump(text: &str) -> Layout {
    let mut out = Layout::default();
    let mut stack: Vec<Frame> = Vec::new();
    let path_of = |stack: &[Frame]| -> String {
        stack
            .iter()
            .filter(|f| matches!(f.kind, Kind::Group | Kind::Dataset))
            .map(|f| f.name.as_str())
            .filter(|n| *n != "/")
            .collect::<Vec<_>>()
            .join("/")
    };
    for line in text.lines() {
        let t = line.trim();
        let header =
            [("GROUP \"", Kind::Group), ("DATASET \"", Kind::Dataset), ("ATTRIBUTE \"", Kind::Attribute)]
                .into_iter()
                .find_map(|(p, k)| {
                    t.strip_prefix(p).and_then(|r| r.strip_suffix("\" {")).map(|name| (k, name.to_owned()))
                });
        if let Some((kind, name)) = header {
            stack.push(Frame { kind, name, ty: None, cset: None, space: None });
            if matches!(stack.last().unwrap().kind, Kind::Group) {
                let p = path_of(&stack);
                if !p.is_empty() {
                    out.groups.insert(p);
                }
            }
            continue;
        }
        if let Some(rest) = t.strip_prefix("DATATYPE") {
            let raw = rest.trim().trim_end_matches('{').trim();
            if let Some(f) = stack.last_mut() {
                f.ty = Some(type_name(raw));
            }
            if t.ends_with('{') {
                stack.push(Frame {
                    kind: Kind::Other,
                    name: "DATATYPE".into(),
                    ty: None,
                    cset: None,
                    space: None,
                });
            }
            continue;
        }
        if let Some(rest) = t.strip_prefix("CSET ") {
            let cset = rest.trim().trim_end_matches(';').to_owned();
            // The string type's frame is on top; the object it belongs to is right below.
            if let Some(f) =
                stack.iter_mut().rev().find(|f| matches!(f.kind, Kind::Dataset | Kind::Attribute))
            {
                f.cset = Some(cset);
            }
            continue;
        }
        if t.starts_with("DATASPACE") {
            if let Some(f) = stack.last_mut() {
                f.space = Some(parse_space(t));
            }
            continue;
        }
        if t == "}" {
            let f = stack.pop().expect("unbalanced h5dump output");
            let obj = || Object {
                ty: f.ty.clone().unwrap_or_default(),
                cset: f.cset.clone(),
                space: f.space.clone().unwrap_or(Space::Scalar),
            };
            match f.kind {
                Kind::Dataset => {
                    let p = path_of(&stack);
                    let full = if p.is_empty() { f.name.clone() } else { format!("{p}/{}", f.name) };
                    out.datasets.insert(full, obj());
                }
                Kind::Attribute => {
                    out.attrs.insert((path_of(&stack), f.name.clone()), obj());
                }
                _ => {}
            }
            continue;
        }
        if t.ends_with('{') {
            stack.push(Frame { kind: Kind::Other, name: t.to_owned(), ty: None, cset: None, space: None });
        }
    }
    assert!(stack.is_empty(), "unbalanced h5dump output");
    out
}

fn h5dump(args: &[&str], file: &Path) -> String {
    let o =
        Command::new("h5dump").args(args).arg(file).output().expect("h5dump (hdf5-tools) is not installed");
    assert!(o.status.success(), "h5dump {args:?} {}: {}", file.display(), String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The value of a scalar string attribute (`h5dump -a`), lines trimmed.
fn string_attr(file: &Path, path: &str) -> String {
    let t = h5dump(&["-a", path], file);
    let start = t.find("(0): \"").unwrap_or_else(|| panic!("no value of {path} in:\n{t}")) + 6;
    let end = t.rfind('"').unwrap();
    t[start..end].lines().map(str::trim).collect::<Vec<_>>().join("\n")
}

fn u64_attr(file: &Path, path: &str) -> u64 {
    let t = h5dump(&["-a", path], file);
    t.lines()
        .find_map(|l| l.trim().strip_prefix("(0): ").and_then(|v| v.trim().parse().ok()))
        .unwrap_or_else(|| panic!("no u64 value of {path} in:\n{t}"))
}

fn u64_dataset(file: &Path, dataset: &str) -> Vec<u64> {
    let tmp =
        std::env::temp_dir().join(format!("layout-{}-{}.bin", std::process::id(), dataset.replace('/', "_")));
    h5dump(&["-d", dataset, "-b", "LE", "-o", tmp.to_str().unwrap()], file);
    let b = std::fs::read(&tmp).unwrap();
    let _ = std::fs::remove_file(&tmp);
    b.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().unwrap())).collect()
}

// ---------------------------------------------------------------------------------------------
// io/README.md

/// The `## ` sections of a Markdown file: (title, body).
fn sections(md: &str) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = Vec::new();
    for line in md.lines() {
        if let Some(t) = line.strip_prefix("## ") {
            out.push((t.trim().to_owned(), String::new()));
        } else if let Some(s) = out.last_mut() {
            s.1.push_str(line);
            s.1.push('\n');
        }
    }
    out
}

fn section<'a>(secs: &'a [(String, String)], prefix: &str) -> &'a str {
    &secs
        .iter()
        .find(|(t, _)| t.starts_with(prefix))
        .unwrap_or_else(|| panic!("io/README.md has no section `## {prefix}...`"))
        .1
}

struct Table {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

fn tables(body: &str) -> Vec<Table> {
    let mut out = Vec::new();
    let mut cur: Vec<Vec<String>> = Vec::new();
    let flush = |cur: &mut Vec<Vec<String>>, out: &mut Vec<Table>| {
        if cur.len() >= 2 {
            let header = cur[0].clone();
            let rows = cur[2..].to_vec();
            out.push(Table { header, rows });
        }
        cur.clear();
    };
    for line in body.lines() {
        let t = line.trim();
        if t.starts_with('|') {
            let cells: Vec<String> = t.trim_matches('|').split('|').map(|c| c.trim().to_owned()).collect();
            cur.push(cells);
        } else {
            flush(&mut cur, &mut out);
        }
    }
    flush(&mut cur, &mut out);
    out
}

/// The `code spans` of a cell or line.
fn backticked(s: &str) -> Vec<String> {
    s.split('`').skip(1).step_by(2).map(str::to_owned).collect()
}

/// The type words (`f64`, `u64`, `i64`, `u8`, `u32`, `string`, `text`) a cell names.
fn type_words(s: &str) -> BTreeSet<String> {
    s.split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|w| ["f64", "u64", "i64", "u8", "u32", "string", "text"].contains(w))
        .map(str::to_owned)
        .collect()
}

/// `rays/{position,direction}` → `rays/position`, `rays/direction`.
fn expand_braces(p: &str) -> Vec<String> {
    match (p.find('{'), p.find('}')) {
        (Some(a), Some(b)) if a < b => p[a + 1..b]
            .split(',')
            .flat_map(|alt| expand_braces(&format!("{}{}{}", &p[..a], alt.trim(), &p[b + 1..])))
            .collect(),
        _ => vec![p.to_owned()],
    }
}

/// Segment-wise match; `<anything>` matches one segment.
fn matches_pattern(pattern: &str, path: &str) -> bool {
    let (a, b): (Vec<&str>, Vec<&str>) = (pattern.split('/').collect(), path.split('/').collect());
    a.len() == b.len() && a.iter().zip(&b).all(|(p, s)| (p.starts_with('<') && p.ends_with('>')) || p == s)
}

/// A dataset row of a layout table.
#[derive(Debug)]
struct DatasetDoc {
    pattern: String,
    types: BTreeSet<String>,
    /// Shape alternatives, e.g. `[rows]`, `[rows, width]`, `[P, 3]` (dimension words).
    shapes: Vec<Vec<String>>,
}

impl DatasetDoc {
    fn shape_ok(&self, dims: &[u64], writer_ranks: u64) -> bool {
        self.shapes.is_empty()
            || self.shapes.iter().any(|s| {
                s.len() == dims.len()
                    && s.iter().zip(dims).all(|(w, &d)| match w.as_str() {
                        "P" => d == writer_ranks,
                        w => w.parse::<u64>().map_or(true, |n| n == d),
                    })
            })
    }
}

/// `[rows]` or `[rows, width]` code spans of a cell.
fn shapes(cell: &str) -> Vec<Vec<String>> {
    backticked(cell)
        .iter()
        .filter_map(|c| {
            let a = c.find('[')?;
            let b = c.find(']')?;
            Some(c[a + 1..b].split(',').map(|w| w.trim().to_owned()).collect())
        })
        .collect()
}

/// An attribute row of a layout table: `object` @ `name` (`None`: "any object", "attribute").
struct AttrDoc {
    object: Option<String>,
    name: Option<String>,
    types: BTreeSet<String>,
    /// The type cell as written.
    text: String,
}

struct Readme {
    /// Dataset rows of the "File layout" table.
    file_datasets: Vec<DatasetDoc>,
    /// Attribute rows of the "File layout" table.
    file_attrs: Vec<AttrDoc>,
    /// The "Root attributes" table: name → (types, description).
    root_attrs: BTreeMap<String, BTreeSet<String>>,
    /// Root attributes whose meaning starts with "thermo-elastic runs only": required in the
    /// thermo-elastic checkpoint alone.
    mechanics_attrs: BTreeSet<String>,
    /// Groups the Checkpoints section says the solver adds.
    solver_groups: BTreeSet<String>,
    /// Solver column rows of the Checkpoints section (a table whose first header cell is
    /// `path`, `column` or `dataset`).
    solver_datasets: Vec<DatasetDoc>,
}

fn readme() -> Readme {
    let md = std::fs::read_to_string(root().join("io/README.md")).expect("io/README.md");
    let secs = sections(&md);
    let layout = section(&secs, "File layout");
    let t = tables(layout)
        .into_iter()
        .find(|t| t.header.first().is_some_and(|h| h == "path"))
        .expect("the File layout section has no `| path | ... |` table");
    let mut file_datasets = Vec::new();
    let mut file_attrs = Vec::new();
    for r in &t.rows {
        let (path, ty) = (&r[0], r.get(1).cloned().unwrap_or_default());
        if let Some((obj, name)) = path.split_once('@') {
            let o = backticked(obj).into_iter().next();
            let n = backticked(name).into_iter().next();
            file_attrs.push(AttrDoc { object: o, name: n, types: type_words(&ty), text: ty.clone() });
        } else {
            for p in backticked(path).iter().flat_map(|p| expand_braces(p)) {
                file_datasets.push(DatasetDoc { pattern: p, types: type_words(&ty), shapes: shapes(&ty) });
            }
        }
    }

    let chk = section(&secs, "Checkpoints");
    let mut root_attrs = BTreeMap::new();
    let mut mechanics_attrs = BTreeSet::new();
    let mut solver_datasets = Vec::new();
    for t in tables(chk) {
        let h0 = t.header.first().map(|h| h.to_lowercase()).unwrap_or_default();
        if h0 == "attribute" {
            for r in &t.rows {
                for n in backticked(&r[0]) {
                    if r.get(2).is_some_and(|m| {
                        m.starts_with("thermo-elastic runs only")
                            || m.starts_with("thermo-mechanical runs only")
                    }) {
                        mechanics_attrs.insert(n.clone());
                    }
                    root_attrs.insert(n, type_words(r.get(1).map_or("", |s| s.as_str())));
                }
            }
        } else if ["path", "column", "dataset"].contains(&h0.as_str()) {
            for r in &t.rows {
                let ty = r.get(1).cloned().unwrap_or_default();
                for p in backticked(&r[0]).iter().flat_map(|p| expand_braces(p)) {
                    solver_datasets.push(DatasetDoc {
                        pattern: p,
                        types: type_words(&ty),
                        shapes: shapes(&ty),
                    });
                }
            }
        }
    }
    assert!(!root_attrs.is_empty(), "the Checkpoints section has no `| attribute | type | ... |` table");
    // "The solver adds the groups `nodes/`, `points/`, `rays/` and `partition/` with its own
    // columns." (the sentence may wrap over lines)
    let flat = chk.replace('\n', " ");
    let mut solver_groups: BTreeSet<String> = flat
        .split(". ")
        .filter(|s| s.contains("solver adds"))
        .flat_map(backticked)
        .filter_map(|g| g.strip_suffix('/').map(str::to_owned))
        .collect();
    for d in &solver_datasets {
        solver_groups.insert(d.pattern.split('/').next().unwrap().to_owned());
    }
    Readme { file_datasets, file_attrs, root_attrs, mechanics_attrs, solver_groups, solver_datasets }
}

// ---------------------------------------------------------------------------------------------
// The checkpoints

struct Checkpoint {
    what: &'static str,
    file: PathBuf,
    layout: Layout,
}

fn run(args: &[&str], ranks: usize) {
    let mut c = meltpoint_on(ranks);
    c.current_dir(root()).arg("run").args(args);
    let o = run_limited(c, Duration::from_secs(300));
    let (so, se) = text(&o);
    assert_eq!(o.status.code(), Some(0), "meltpoint run {args:?}:\n{so}\n{se}");
}

fn checkpoints() -> &'static [Checkpoint] {
    static CHK: OnceLock<Vec<Checkpoint>> = OnceLock::new();
    CHK.get_or_init(|| {
        let dir = scratch("checkpoint-layout");
        let one = dir.join("plate");
        run(
            &["jobs/scenes/plate-track-ci.toml", "--out", one.to_str().unwrap(), "--set", "time.end_s=1e-4"],
            1,
        );
        let two = dir.join("plate-2");
        run(
            &["jobs/scenes/plate-track-ci.toml", "--out", two.to_str().unwrap(), "--set", "time.end_s=1e-4"],
            2,
        );
        // cube-rays-ci irradiates until 2e-5 s (dt 1e-8 s): at step 1000 rays are in flight.
        let rays = dir.join("rays");
        run(
            &[
                "jobs/scenes/cube-rays-ci.toml",
                "--out",
                rays.to_str().unwrap(),
                "--set",
                "time.end_s=1e-5",
                "--set",
                "output.checkpoint_every_steps=1000",
            ],
            1,
        );
        // A thermo-elastic run checkpointed after motion: the mechanical columns.
        let tm = dir.join("tm");
        run(&["tests/scenes/cube-free-laser.toml", "--out", tm.to_str().unwrap()], 1);
        // `physics.mechanics = "full"`: the constitutive history columns.
        let full = dir.join("full");
        run(
            &[
                "jobs/scenes/bar-heat-cool-ci.toml",
                "--out",
                full.to_str().unwrap(),
                "--set",
                "time.end_s=1.5e-5",
            ],
            1,
        );
        [
            ("thermo-elastic cube-free-laser (moved cloud)", tm.join("checkpoints/latest.h5")),
            ("full mechanics bar-heat-cool-ci", full.join("checkpoints/latest.h5")),
            ("plate-track-ci, 1 rank", one.join("checkpoints/latest.h5")),
            ("plate-track-ci, mpirun -n 2", two.join("checkpoints/latest.h5")),
            ("cube-rays-ci at step 1000 (rays in flight)", rays.join("checkpoints/chk_001000.h5")),
        ]
        .into_iter()
        .map(|(what, file)| {
            assert!(file.exists(), "{what}: no checkpoint {}", file.display());
            let layout = parse_h5dump(&h5dump(&["-H"], &file));
            assert!(!layout.datasets.is_empty(), "{what}: h5dump shows no dataset");
            Checkpoint { what, file, layout }
        })
        .collect()
    })
}

fn report(problems: &[String]) {
    assert!(
        problems.is_empty(),
        "io/README.md and the checkpoints written by meltpoint disagree ({} problems):\n  - {}",
        problems.len(),
        problems.join("\n  - ")
    );
}

const CHUNKS: &str = "_meltpoint_io/chunks/";

fn is_column(path: &str) -> bool {
    !path.starts_with("_meltpoint_io/")
}

// ---------------------------------------------------------------------------------------------
// The tests

#[test]
fn io_file_layout_table_matches_the_checkpoints() {
    let doc = readme();
    assert!(
        doc.file_datasets.iter().any(|d| d.pattern.starts_with(CHUNKS)),
        "the File layout table no longer documents the chunk tables under `{CHUNKS}`"
    );
    let mut problems = Vec::new();
    for c in checkpoints() {
        let l = &c.layout;
        let p = u64_attr(&c.file, "/writer_ranks");
        for (path, obj) in &l.datasets {
            let Space::Simple(dims) = &obj.space else {
                problems.push(format!("{}: dataset `{path}` is scalar", c.what));
                continue;
            };
            let rows: Vec<&DatasetDoc> =
                doc.file_datasets.iter().filter(|d| matches_pattern(&d.pattern, path)).collect();
            // The most specific row (longest pattern) documents it.
            let Some(d) = rows.iter().max_by_key(|d| d.pattern.len()) else {
                problems
                    .push(format!("{}: dataset `{path}` matches no row of the File layout table", c.what));
                continue;
            };
            if !d.types.is_empty() && !d.types.contains(&obj.ty) {
                problems.push(format!(
                    "{}: `{path}` is {}, the table says {:?} (row `{}`)",
                    c.what, obj.ty, d.types, d.pattern
                ));
            }
            if !d.shape_ok(dims, p) {
                problems.push(format!(
                    "{}: `{path}` has shape {dims:?}, the table says {:?} (P = {p})",
                    c.what, d.shapes
                ));
            }
        }
        let columns: BTreeSet<&String> = l.datasets.keys().filter(|k| is_column(k)).collect();
        let chunk_tables: BTreeSet<String> =
            l.datasets.keys().filter_map(|k| k.strip_prefix(CHUNKS).map(str::to_owned)).collect();
        for col in &columns {
            if !chunk_tables.contains(col.as_str()) {
                problems.push(format!("{}: column `{col}` has no chunk table `{CHUNKS}{col}`", c.what));
                continue;
            }
            // The writer chunks tile the column: offsets ascending from 0, counts summing to rows.
            let t = u64_dataset(&c.file, &format!("/{CHUNKS}{col}"));
            let Space::Simple(dims) = &l.datasets[col.as_str()].space else { continue };
            let mut next = 0;
            for r in t.chunks_exact(3) {
                if r[0] != next {
                    problems.push(format!(
                        "{}: chunk table of `{col}`: offset {} where {next} was expected",
                        c.what, r[0]
                    ));
                }
                next = r[0] + r[1];
            }
            if next != dims[0] {
                problems
                    .push(format!("{}: chunk table of `{col}` covers {next} rows of {}", c.what, dims[0]));
            }
        }
        for t in &chunk_tables {
            if !columns.contains(t) {
                problems.push(format!("{}: chunk table `{CHUNKS}{t}` of no column", c.what));
            }
        }
        // Attribute rows naming an object and an attribute (`_meltpoint_io` @ `columns`).
        for d in &doc.file_attrs {
            let (Some(o), Some(n), types) = (d.object.clone(), d.name.clone(), &d.types) else { continue };
            match l.attrs.get(&(o.clone(), n.clone())) {
                None => problems.push(format!("{}: documented attribute `{o}` @ `{n}` is missing", c.what)),
                Some(a) if !types.is_empty() && !types.contains(&a.ty) => {
                    problems.push(format!("{}: `{o}` @ `{n}` is {}, documented {types:?}", c.what, a.ty))
                }
                Some(_) => {}
            }
        }
        if l.attrs.contains_key(&("_meltpoint_io".into(), "columns".into())) {
            let listed: BTreeSet<String> =
                string_attr(&c.file, "/_meltpoint_io/columns").lines().map(str::to_owned).collect();
            let actual: BTreeSet<String> = columns.iter().map(|s| s.to_string()).collect();
            if listed != actual {
                problems.push(format!(
                    "{}: `_meltpoint_io` @ `columns` lists {listed:?}, the file holds the columns {actual:?}",
                    c.what
                ));
            }
        }
        // "any object @ attribute": every attribute is a scalar of one of the documented types.
        if let Some(AttrDoc { types, .. }) = doc.file_attrs.iter().find(|a| a.object.is_none()) {
            for ((o, n), a) in &l.attrs {
                if a.space != Space::Scalar {
                    problems.push(format!("{}: attribute `/{o}` @ `{n}` is not a scalar", c.what));
                }
                if !types.contains(&a.ty) {
                    problems.push(format!(
                        "{}: attribute `/{o}` @ `{n}` is {}, documented {types:?}",
                        c.what, a.ty
                    ));
                }
            }
        }
    }
    report(&problems);
}

#[test]
fn root_attributes_table_matches_the_checkpoints() {
    let doc = readme();
    // The string character set the File layout table names ("fixed-length UTF-8 string").
    // The string character set the File layout table names: "ASCII" (H5T_CSET_ASCII) wins
    // over "UTF-8" (H5T_CSET_UTF8) when a row names both; none named, none checked.
    let cset = doc.file_attrs.iter().find_map(|a| {
        if a.text.contains("ASCII") {
            Some(("ASCII", "H5T_CSET_ASCII"))
        } else if a.text.contains("UTF-8") {
            Some(("UTF-8", "H5T_CSET_UTF8"))
        } else {
            None
        }
    });
    let mut problems = Vec::new();
    for c in checkpoints() {
        let root: BTreeMap<&String, &Object> =
            c.layout.attrs.iter().filter(|((o, _), _)| o.is_empty()).map(|((_, n), a)| (n, a)).collect();
        for (name, types) in &doc.root_attrs {
            let mechanical = c.what.starts_with("thermo-elastic") || c.what.starts_with("full mechanics");
            let optional = doc.mechanics_attrs.contains(name) && !mechanical;
            match root.get(name) {
                None if optional => {}
                None => problems.push(format!("{}: documented root attribute `{name}` is missing", c.what)),
                Some(a) if !types.is_empty() && !types.contains(&a.ty) => problems
                    .push(format!("{}: root attribute `{name}` is {}, documented {types:?}", c.what, a.ty)),
                Some(_) => {}
            }
        }
        for (name, a) in &root {
            if !doc.root_attrs.contains_key(*name) {
                problems.push(format!(
                    "{}: root attribute `{name}` ({}) is not in the Root attributes table",
                    c.what, a.ty
                ));
            }
            if let Some((said, want)) =
                cset.filter(|(_, want)| a.ty == "string" && a.cset.as_deref() != Some(*want))
            {
                problems.push(format!(
                    "{}: string attribute `{name}` has character set {}, the File layout table says {said} ({want})",
                    c.what,
                    a.cset.as_deref().unwrap_or("?")
                ));
            }
        }
    }
    report(&problems);
}

#[test]
fn solver_groups_and_columns_are_documented() {
    let doc = readme();
    let mut problems = Vec::new();
    let mut seen_groups = BTreeSet::new();
    let mut seen_rows = BTreeSet::new();
    for c in checkpoints() {
        for g in c.layout.groups.iter().filter(|g| is_column(g) && !g.starts_with("_meltpoint_io")) {
            let top = g.split('/').next().unwrap().to_owned();
            seen_groups.insert(top.clone());
            if !doc.solver_groups.contains(&top) {
                problems.push(format!(
                    "{}: group `{top}/` is not among the groups io/README.md says the solver adds {:?}",
                    c.what, doc.solver_groups
                ));
            }
        }
        if doc.solver_datasets.is_empty() {
            continue;
        }
        for (path, obj) in c.layout.datasets.iter().filter(|(k, _)| is_column(k)) {
            match doc.solver_datasets.iter().find(|d| matches_pattern(&d.pattern, path)) {
                None => problems
                    .push(format!("{}: column `{path}` is in no table of the Checkpoints section", c.what)),
                Some(d) => {
                    seen_rows.insert(d.pattern.clone());
                    // A text blob is a u8 column (`write_text`).
                    let text = obj.ty == "u8" && (d.types.contains("string") || d.types.contains("text"));
                    let ok = d.types.is_empty() || d.types.contains(&obj.ty) || text;
                    if !ok {
                        problems
                            .push(format!("{}: `{path}` is {}, documented {:?}", c.what, obj.ty, d.types));
                    }
                    if let Space::Simple(dims) = &obj.space {
                        if !d.shape_ok(dims, u64_attr(&c.file, "/writer_ranks")) {
                            problems.push(format!(
                                "{}: `{path}` has shape {dims:?}, documented {:?}",
                                c.what, d.shapes
                            ));
                        }
                    }
                }
            }
        }
    }
    for g in &doc.solver_groups {
        if !seen_groups.contains(g) {
            problems.push(format!(
                "io/README.md says the solver adds the group `{g}/`, but none of the checkpoints ({}) has it",
                checkpoints().iter().map(|c| c.what).collect::<Vec<_>>().join("; ")
            ));
        }
    }
    for d in &doc.solver_datasets {
        if !seen_rows.contains(&d.pattern) {
            problems.push(format!("documented column `{}` is in none of the checkpoints", d.pattern));
        }
    }
    report(&problems);
}

/// The h5dump parser on a fixed excerpt (so that a parser bug cannot hide a layout change).
#[test]
fn h5dump_header_parser() {
    let t = r#"HDF5 "x.h5" {
GROUP "/" {
   ATTRIBUTE "scene" {
      DATATYPE  H5T_STRING {
         STRSIZE 639;
         STRPAD H5T_STR_NULLTERM;
         CSET H5T_CSET_ASCII;
         CTYPE H5T_C_S1;
      }
      DATASPACE  SCALAR
   }
   ATTRIBUTE "step" {
      DATATYPE  H5T_STD_U64LE
      DATASPACE  SCALAR
   }
   GROUP "_meltpoint_io" {
      GROUP "chunks" {
         GROUP "nodes" {
            DATASET "temperature" {
               DATATYPE  H5T_STD_U64LE
               DATASPACE  SIMPLE { ( 2, 3 ) / ( 2, 3 ) }
            }
         }
      }
   }
   GROUP "nodes" {
      DATASET "temperature" {
         DATATYPE  H5T_IEEE_F64LE
         DATASPACE  SIMPLE { ( 524 ) / ( 524 ) }
         ATTRIBUTE "unit" {
            DATATYPE  H5T_STD_U32LE
            DATASPACE  SCALAR
         }
      }
   }
}
}"#;
    let l = parse_h5dump(t);
    assert_eq!(
        l.groups.iter().map(String::as_str).collect::<Vec<_>>(),
        ["_meltpoint_io", "_meltpoint_io/chunks", "_meltpoint_io/chunks/nodes", "nodes"]
    );
    assert_eq!(l.datasets["nodes/temperature"].space, Space::Simple(vec![524]));
    assert_eq!(l.datasets["nodes/temperature"].ty, "f64");
    assert_eq!(l.datasets["_meltpoint_io/chunks/nodes/temperature"].space, Space::Simple(vec![2, 3]));
    let scene = &l.attrs[&(String::new(), "scene".to_owned())];
    assert_eq!((scene.ty.as_str(), scene.cset.as_deref()), ("string", Some("H5T_CSET_ASCII")));
    assert_eq!(l.attrs[&("nodes/temperature".to_owned(), "unit".to_owned())].ty, "u32");
    assert!(matches_pattern("<group>/<name>", "nodes/temperature"));
    assert!(!matches_pattern("<group>/<name>", "_meltpoint_io/chunks/nodes/temperature"));
    assert_eq!(expand_braces("rays/{position,direction}"), ["rays/position", "rays/direction"]);
}
