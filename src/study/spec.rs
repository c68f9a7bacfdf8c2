//! Study files: which scene, which knobs, which quantities. TOML, every table
//! `deny_unknown_fields`, every value validated; errors name the key as `knob.0.values`.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::StudyError;

/// Default per-case timeout.
pub const DEFAULT_TIMEOUT_S: f64 = 1800.0;

/// A study file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyFile {
    /// Scene every case starts from, relative to the study file.
    pub base: PathBuf,
    /// Free text shown in outputs and plot titles.
    #[serde(default)]
    pub title: Option<String>,
    /// MPI ranks per case (`mpirun -n ranks` when > 1).
    #[serde(default = "one")]
    pub ranks: u32,
    /// Quantities recorded per case: dotted paths into summary.json; a path not found at the
    /// top level is looked up under `qoi.` (`max_temperature_K` = `qoi.max_temperature_K`).
    pub qoi: Vec<String>,
    /// Overrides applied to every case before the knob values (`--set` semantics).
    #[serde(default)]
    pub set: Vec<String>,
    /// How several knobs combine.
    #[serde(default)]
    pub mode: Mode,
    /// Wall-clock limit of one case, in seconds.
    #[serde(default = "default_timeout")]
    pub timeout_s: f64,
    /// The knobs swept.
    pub knob: Vec<KnobFile>,
    /// Exact values of some QoIs (`exact = { probe_a_temperature_K = 1234.5 }`, keys as in
    /// `qoi`): each case's error of such a QoI is |q − exact| instead of the Richardson or
    /// finest-case reference.
    #[serde(default)]
    pub exact: std::collections::BTreeMap<String, f64>,
    /// One accuracy figure per case and the cheapest case for each target (`[accuracy]`).
    #[serde(default)]
    pub accuracy: Option<AccuracyFile>,
}

/// `[accuracy]`: e = sqrt(mean over `qoi` of error²) / `scale` per case, and for each of
/// `targets` the case of least wall time with e ≤ target — the cheapest settings for that
/// accuracy (issue #15 item 5: 5 %, 2 %, 1 % on the peer problem).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AccuracyFile {
    /// The QoIs whose errors are pooled (default: every QoI with an `exact` value).
    #[serde(default)]
    pub qoi: Option<Vec<String>>,
    /// The error unit (e.g. the exact peak rise, for a relative rms).
    pub scale: f64,
    /// Relative accuracy targets, e.g. `[0.05, 0.02, 0.01]`.
    pub targets: Vec<f64>,
}

/// A validated `[accuracy]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Accuracy {
    /// Indices into the study's QoIs.
    pub qoi: Vec<usize>,
    /// The error unit.
    pub scale: f64,
    /// Targets, as given.
    pub targets: Vec<f64>,
}

fn one() -> u32 {
    1
}

fn default_timeout() -> f64 {
    DEFAULT_TIMEOUT_S
}

/// How several knobs combine into cases.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Every combination (first knob varies slowest).
    #[default]
    Factorial,
    /// The i-th values of all knobs together (all knobs have the same count).
    Zip,
}

/// One knob as written: explicit `values`, or `start`/`ratio`/`count`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KnobFile {
    /// Scene key, as `--set` takes it (`time.dt_s`, `geometry.sphere.0.radius_m`).
    pub key: String,
    /// The values, in the order run.
    #[serde(default)]
    pub values: Option<Vec<toml::Value>>,
    /// First value of a geometric progression.
    #[serde(default)]
    pub start: Option<toml::Value>,
    /// Ratio of a geometric progression.
    #[serde(default)]
    pub ratio: Option<f64>,
    /// Length of a geometric progression.
    #[serde(default)]
    pub count: Option<usize>,
    /// A discretization knob: Richardson extrapolation applies along it.
    #[serde(default)]
    pub refinement: bool,
    /// How a value maps to a discretization size (refinement knobs only).
    #[serde(default)]
    pub size: Option<SizeMap>,
    /// The order the method should show along this knob, reported beside the observed one.
    #[serde(default)]
    pub expected_order: Option<f64>,
}

/// How a knob value maps to the discretization size h of Richardson extrapolation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
pub enum SizeMap {
    /// The value is a length: h = value.
    #[default]
    #[serde(rename = "h")]
    Length,
    /// The value is a time step: h = value.
    #[serde(rename = "dt")]
    TimeStep,
    /// The value is a count (nodes, rays, points per length): h = 1/value.
    #[serde(rename = "1/n")]
    InverseCount,
}

impl SizeMap {
    /// The size of a knob value.
    pub fn size(self, value: f64) -> f64 {
        match self {
            SizeMap::Length | SizeMap::TimeStep => value,
            SizeMap::InverseCount => 1.0 / value,
        }
    }

    /// As written in study files.
    pub fn name(self) -> &'static str {
        match self {
            SizeMap::Length => "h",
            SizeMap::TimeStep => "dt",
            SizeMap::InverseCount => "1/n",
        }
    }
}

/// A validated knob.
#[derive(Debug, Clone, PartialEq)]
pub struct Knob {
    /// Scene key.
    pub key: String,
    /// Its values, in run order.
    pub values: Vec<toml::Value>,
    /// Richardson applies along it.
    pub refinement: bool,
    /// Value → size (meaningful for refinement knobs).
    pub size: SizeMap,
    /// Expected order, if given.
    pub expected_order: Option<f64>,
}

impl Knob {
    /// The values as numbers, if all are numeric.
    pub fn numeric(&self) -> Option<Vec<f64>> {
        self.values.iter().map(as_f64).collect()
    }
}

/// A validated study.
#[derive(Debug, Clone)]
pub struct Study {
    /// The study file.
    pub source: PathBuf,
    /// Its text, stored in study.json.
    pub text: String,
    /// The base scene, resolved against the study file's folder.
    pub base: PathBuf,
    /// Title.
    pub title: String,
    /// Ranks per case.
    pub ranks: u32,
    /// QoI paths.
    pub qoi: Vec<String>,
    /// Fixed overrides.
    pub set: Vec<String>,
    /// Combination mode.
    pub mode: Mode,
    /// Per-case timeout.
    pub timeout_s: f64,
    /// Knobs.
    pub knobs: Vec<Knob>,
    /// `exact[qoi]`: the exact value of each QoI, if the study gives one.
    pub exact: Vec<Option<f64>>,
    /// The accuracy figure and its targets, if asked for.
    pub accuracy: Option<Accuracy>,
}

/// One case: the knob values (one per knob, in knob order).
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// 1-based case number.
    pub index: usize,
    /// Value of each knob.
    pub values: Vec<toml::Value>,
}

impl Case {
    /// The `key=value` overrides of this case's knobs.
    pub fn overrides(&self, knobs: &[Knob]) -> Vec<String> {
        knobs.iter().zip(&self.values).map(|(k, v)| format!("{}={}", k.key, format_value(v))).collect()
    }
}

/// A TOML value as a number (integers and floats).
pub fn as_f64(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

/// A knob value as `--set` and the outputs write it: shortest round-trip floats (`5e-6`),
/// strings bare when they are words, TOML otherwise.
pub fn format_value(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(f) => format!("{f:?}"),
        toml::Value::String(s)
            if !s.is_empty() && s.chars().all(|c| c.is_alphanumeric() || "_-".contains(c)) =>
        {
            s.clone()
        }
        other => other.to_string(),
    }
}

/// Round a generated value to 12 significant digits, so `1e-5·0.7²` is `4.9e-6`.
fn tidy(x: f64) -> f64 {
    format!("{x:.11e}").parse().unwrap_or(x)
}

/// Read and validate a study file.
pub fn load(path: &Path) -> Result<Study, StudyError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| StudyError::input("<file>", format!("cannot read {}: {e}", path.display())))?;
    parse(&text, path)
}

/// Parse and validate study text; `path` locates `base`.
pub fn parse(text: &str, path: &Path) -> Result<Study, StudyError> {
    let value: toml::Value = text
        .parse::<toml::Table>()
        .map(toml::Value::Table)
        .map_err(|e| StudyError::input("<file>", format!("invalid TOML: {}", e.message().trim())))?;
    let file: StudyFile = serde_path_to_error::deserialize(value).map_err(|e| {
        let p = e.path().to_string();
        serde_message(&p, &e.into_inner().to_string())
    })?;
    validate(file, text, path)
}

/// Turn a serde message into a key path and reason, exactly as scenes do.
fn serde_message(path: &str, msg: &str) -> StudyError {
    let e = crate::scene::serde_error_to_scene(path, msg, "missing required key");
    StudyError::input(e.path, e.reason)
}

fn validate(f: StudyFile, text: &str, path: &Path) -> Result<Study, StudyError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let base = if f.base.is_absolute() { f.base.clone() } else { dir.join(&f.base) };
    if !base.is_file() {
        return Err(StudyError::input("base", format!("{} is not a file", base.display())));
    }
    if f.ranks == 0 {
        return Err(StudyError::input("ranks", "must be at least 1"));
    }
    if !(f.timeout_s > 0.0) || !f.timeout_s.is_finite() {
        return Err(StudyError::input(
            "timeout_s",
            format!("{} s: must be a positive number of seconds", f.timeout_s),
        ));
    }
    if f.qoi.is_empty() {
        return Err(StudyError::input("qoi", "name at least one quantity (a dotted path into summary.json)"));
    }
    for (i, q) in f.qoi.iter().enumerate() {
        if q.is_empty() || q.split('.').any(str::is_empty) {
            return Err(StudyError::input(format!("qoi.{i}"), format!("`{q}` is not a dotted path")));
        }
        if f.qoi[..i].contains(q) {
            return Err(StudyError::input(format!("qoi.{i}"), format!("`{q}` is listed twice")));
        }
    }
    for (i, s) in f.set.iter().enumerate() {
        check_override(s).map_err(|r| StudyError::input(format!("set.{i}"), r))?;
    }
    if f.knob.is_empty() {
        return Err(StudyError::input("knob", "give at least one [[knob]]"));
    }
    let mut knobs = Vec::with_capacity(f.knob.len());
    for (i, k) in f.knob.into_iter().enumerate() {
        let knob = validate_knob(k, &format!("knob.{i}"))?;
        if knobs.iter().any(|o: &Knob| o.key == knob.key) {
            return Err(StudyError::input(format!("knob.{i}.key"), format!("`{}` is swept twice", knob.key)));
        }
        knobs.push(knob);
    }
    if f.mode == Mode::Zip {
        let n = knobs[0].values.len();
        if let Some(i) = knobs.iter().position(|k| k.values.len() != n) {
            return Err(StudyError::input(
                format!("knob.{i}"),
                format!(
                    "mode = \"zip\" needs the same number of values in every knob ({} here, {n} in knob.0)",
                    knobs[i].values.len()
                ),
            ));
        }
    }
    for (k, v) in &f.exact {
        if !f.qoi.contains(k) {
            return Err(StudyError::input(
                format!("exact.{k}"),
                format!("`{k}` is not one of the study's qoi ({})", f.qoi.join(", ")),
            ));
        }
        if !v.is_finite() {
            return Err(StudyError::input(format!("exact.{k}"), format!("must be a finite number, got {v}")));
        }
    }
    let exact: Vec<Option<f64>> = f.qoi.iter().map(|q| f.exact.get(q).copied()).collect();
    let accuracy = match f.accuracy {
        None => None,
        Some(a) => {
            let names =
                a.qoi.unwrap_or_else(|| f.qoi.iter().filter(|q| f.exact.contains_key(*q)).cloned().collect());
            if names.is_empty() {
                return Err(StudyError::input(
                    "accuracy.qoi",
                    "no QoI to pool: give `exact` values or `accuracy.qoi`",
                ));
            }
            let mut idx = Vec::with_capacity(names.len());
            for (i, n) in names.iter().enumerate() {
                match f.qoi.iter().position(|q| q == n) {
                    Some(j) => idx.push(j),
                    None => {
                        return Err(StudyError::input(
                            format!("accuracy.qoi.{i}"),
                            format!("`{n}` is not one of the study's qoi"),
                        ))
                    }
                }
            }
            if !(a.scale > 0.0 && a.scale.is_finite()) {
                return Err(StudyError::input(
                    "accuracy.scale",
                    format!("must be a positive number, got {}", a.scale),
                ));
            }
            if a.targets.is_empty() {
                return Err(StudyError::input(
                    "accuracy.targets",
                    "give at least one target, e.g. [0.05, 0.02, 0.01]",
                ));
            }
            if let Some(i) = a.targets.iter().position(|t| !(*t > 0.0 && t.is_finite())) {
                return Err(StudyError::input(
                    format!("accuracy.targets.{i}"),
                    format!("must be a positive number, got {}", a.targets[i]),
                ));
            }
            Some(Accuracy { qoi: idx, scale: a.scale, targets: a.targets })
        }
    };
    let title = f.title.unwrap_or_else(|| {
        path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "study".into())
    });
    Ok(Study {
        source: path.to_path_buf(),
        text: text.to_owned(),
        base,
        title,
        ranks: f.ranks,
        qoi: f.qoi,
        set: f.set,
        mode: f.mode,
        timeout_s: f.timeout_s,
        knobs,
        exact,
        accuracy,
    })
}

/// `key.path=value` with a non-empty dotted key.
fn check_override(s: &str) -> Result<(), String> {
    let (k, _) = s.split_once('=').ok_or_else(|| format!("`{s}` is not of the form key.path=value"))?;
    let k = k.trim();
    if k.is_empty() || k.split('.').any(str::is_empty) {
        return Err(format!("`{s}` has an empty key"));
    }
    Ok(())
}

fn validate_knob(k: KnobFile, at: &str) -> Result<Knob, StudyError> {
    let key = k.key.trim().to_owned();
    if key.is_empty() || key.split('.').any(str::is_empty) || key.contains('=') {
        return Err(StudyError::input(format!("{at}.key"), format!("`{}` is not a dotted scene key", k.key)));
    }
    let progression = k.start.is_some() || k.ratio.is_some() || k.count.is_some();
    let values = match (k.values, progression) {
        (Some(_), true) => {
            return Err(StudyError::input(at, "give either `values` or `start`/`ratio`/`count`, not both"));
        }
        (None, false) => return Err(StudyError::input(at, "give `values` or `start`, `ratio` and `count`")),
        (Some(v), false) => v,
        (None, true) => progression_values(k.start, k.ratio, k.count, at)?,
    };
    if values.is_empty() {
        return Err(StudyError::input(format!("{at}.values"), "is empty"));
    }
    for (i, v) in values.iter().enumerate() {
        if let Some(x) = as_f64(v) {
            if !x.is_finite() {
                return Err(StudyError::input(format!("{at}.values.{i}"), "must be finite"));
            }
        }
        if values[..i].contains(v) {
            return Err(StudyError::input(
                format!("{at}.values.{i}"),
                format!("{} is listed twice", format_value(v)),
            ));
        }
    }
    let size = k.size.unwrap_or_default();
    if k.size.is_some() && !k.refinement {
        return Err(StudyError::input(
            format!("{at}.size"),
            "only refinement knobs map to a size (set refinement = true)",
        ));
    }
    if let Some(p) = k.expected_order {
        if !k.refinement {
            return Err(StudyError::input(
                format!("{at}.expected_order"),
                "only refinement knobs have an order",
            ));
        }
        if !(p > 0.0) || !p.is_finite() {
            return Err(StudyError::input(format!("{at}.expected_order"), "must be a positive number"));
        }
    }
    if k.refinement {
        for (i, v) in values.iter().enumerate() {
            match as_f64(v) {
                Some(x) if x > 0.0 => {}
                _ => {
                    return Err(StudyError::input(
                        format!("{at}.values.{i}"),
                        format!("{}: a refinement knob takes positive numbers", format_value(v)),
                    ))
                }
            }
        }
    }
    Ok(Knob { key, values, refinement: k.refinement, size, expected_order: k.expected_order })
}

fn progression_values(
    start: Option<toml::Value>,
    ratio: Option<f64>,
    count: Option<usize>,
    at: &str,
) -> Result<Vec<toml::Value>, StudyError> {
    let start = start
        .ok_or_else(|| StudyError::input(format!("{at}.start"), "missing (needed with ratio and count)"))?;
    let ratio = ratio
        .ok_or_else(|| StudyError::input(format!("{at}.ratio"), "missing (needed with start and count)"))?;
    let count = count
        .ok_or_else(|| StudyError::input(format!("{at}.count"), "missing (needed with start and ratio)"))?;
    let integer = matches!(start, toml::Value::Integer(_));
    let s = as_f64(&start).ok_or_else(|| StudyError::input(format!("{at}.start"), "must be a number"))?;
    if !(ratio > 0.0) || ratio == 1.0 || !ratio.is_finite() {
        return Err(StudyError::input(format!("{at}.ratio"), format!("{ratio}: must be positive and not 1")));
    }
    if count == 0 {
        return Err(StudyError::input(format!("{at}.count"), "must be at least 1"));
    }
    let mut out = Vec::with_capacity(count);
    for i in 0..count {
        let x = s * ratio.powi(i as i32);
        out.push(if integer { toml::Value::Integer(x.round() as i64) } else { toml::Value::Float(tidy(x)) });
    }
    Ok(out)
}

/// Expand the knobs into cases: factorial (first knob slowest) or zip.
pub fn cases(study: &Study) -> Vec<Case> {
    let knobs = &study.knobs;
    match study.mode {
        Mode::Zip => (0..knobs[0].values.len())
            .map(|i| Case { index: i + 1, values: knobs.iter().map(|k| k.values[i].clone()).collect() })
            .collect(),
        Mode::Factorial => {
            let mut combos: Vec<Vec<toml::Value>> = vec![Vec::new()];
            for k in knobs {
                combos = combos
                    .into_iter()
                    .flat_map(|c| {
                        k.values.iter().map(move |v| {
                            let mut c = c.clone();
                            c.push(v.clone());
                            c
                        })
                    })
                    .collect();
            }
            combos.into_iter().enumerate().map(|(i, values)| Case { index: i + 1, values }).collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("jobs/studies/x.toml")
    }

    fn err(text: &str) -> String {
        parse(text, &dir()).unwrap_err().to_string()
    }

    const HEAD: &str = "base = \"../scenes/cube-uniform-ci.toml\"\nqoi = [\"max_temperature_K\"]\n";

    #[test]
    fn progression_and_factorial() {
        let s = parse(
            &format!(
                "{HEAD}[[knob]]\nkey = \"time.dt_s\"\nstart = 1e-5\nratio = 0.7\ncount = 3\nrefinement = true\n\
                 [[knob]]\nkey = \"physics.capacity\"\nvalues = [\"enthalpy\", \"seed\"]\n"
            ),
            &dir(),
        )
        .unwrap();
        let v = s.knobs[0].numeric().unwrap();
        assert_eq!(v, vec![1e-5, 7e-6, 4.9e-6]);
        let c = cases(&s);
        assert_eq!(c.len(), 6);
        assert_eq!(c[1].overrides(&s.knobs), vec!["time.dt_s=1e-5", "physics.capacity=seed"]);
        assert_eq!(c[5].index, 6);
    }

    #[test]
    fn integer_progression_stays_integer() {
        let s = parse(
            &format!("{HEAD}[[knob]]\nkey = \"rays.per_level\"\nstart = 100\nratio = 2\ncount = 3\n"),
            &dir(),
        )
        .unwrap();
        assert_eq!(cases(&s)[2].overrides(&s.knobs), vec!["rays.per_level=400"]);
    }

    #[test]
    fn zip_needs_equal_lengths() {
        let text = format!(
            "{HEAD}mode = \"zip\"\n[[knob]]\nkey = \"a.b\"\nvalues = [1, 2]\n[[knob]]\nkey = \"c.d\"\nvalues = [1]\n"
        );
        assert!(err(&text).starts_with("knob.1: mode = \"zip\""), "{}", err(&text));
    }

    #[test]
    fn errors_name_the_key() {
        let k = "[[knob]]\nkey = \"time.dt_s\"\nvalues = [1e-8]\n";
        assert_eq!(err(&format!("{HEAD}colour = 1\n{k}")).split(':').next(), Some("colour"));
        assert!(err(&format!("{HEAD}[[knob]]\nkey = \"a\"\nvalue = [1]\n"))
            .starts_with("knob.0.value: unknown key"));
        assert!(err(&format!("qoi = [\"x\"]\n{k}")).starts_with("base: missing required key"));
        assert!(err(&format!("base = \"nope.toml\"\nqoi = [\"x\"]\n{k}")).starts_with("base: "));
        assert!(err(&format!("{HEAD}ranks = 0\n{k}")).starts_with("ranks: "));
        assert!(err(&format!("{HEAD}timeout_s = -1\n{k}")).starts_with("timeout_s: "));
        assert!(err(&format!("{HEAD}set = [\"nokey\"]\n{k}")).starts_with("set.0: "));
        assert!(err(HEAD).starts_with("knob: missing required key"));
        assert!(err(&format!("{HEAD}[[knob]]\nkey = \"a.b\"\n")).starts_with("knob.0: give `values`"));
        assert!(err(&format!("{HEAD}[[knob]]\nkey = \"a.b\"\nvalues = [1, 1]\n"))
            .starts_with("knob.0.values.1: "));
        assert!(err(&format!("{HEAD}[[knob]]\nkey = \"a.b\"\nvalues = [\"x\"]\nrefinement = true\n"))
            .starts_with("knob.0.values.0: "));
        assert!(err(&format!("{HEAD}[[knob]]\nkey = \"a.b\"\nstart = 1.0\nratio = 1.0\ncount = 2\n"))
            .starts_with("knob.0.ratio: "));
        assert!(err(&format!("{HEAD}[[knob]]\nkey = \"a.b\"\nvalues = [1]\nsize = \"h\"\n"))
            .starts_with("knob.0.size: "));
        assert!(err(&format!(
            "{HEAD}[[knob]]\nkey = \"a.b\"\nvalues = [1]\nrefinement = true\nsize = \"q\"\n"
        ))
        .starts_with("knob.0.size: "));
        let no_qoi = format!("base = \"../scenes/cube-uniform-ci.toml\"\nqoi = []\n{k}");
        assert!(err(&no_qoi).starts_with("qoi: name at least one"), "{}", err(&no_qoi));
    }

    #[test]
    fn size_maps() {
        assert_eq!(SizeMap::InverseCount.size(4.0), 0.25);
        assert_eq!(SizeMap::TimeStep.size(4.0), 4.0);
    }
}
