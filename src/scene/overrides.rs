//! `--set key.path=value` overrides, applied to the TOML tree before validation.

use super::SceneError;

/// Apply one `key.path=value` override. The value is parsed as a TOML value (`1e-6`,
/// `[0, 0, 1]`, `true`, `"text"`); a bare word is taken as a string. Numeric path segments
/// index arrays of tables (`geometry.sphere.1.radius_m`). Missing tables are created.
pub fn apply_override(root: &mut toml::Value, spec: &str) -> Result<(), SceneError> {
    let (path, raw) = spec
        .split_once('=')
        .ok_or_else(|| SceneError::new("--set", format!("`{spec}` is not of the form key.path=value")))?;
    let path = path.trim();
    if path.is_empty() || path.split('.').any(str::is_empty) {
        return Err(SceneError::new("--set", format!("`{spec}` has an empty key")));
    }
    let value = parse_value(raw.trim());
    let segs: Vec<&str> = path.split('.').collect();
    let mut cur = root;
    for (i, seg) in segs.iter().enumerate() {
        let last = i + 1 == segs.len();
        let here = segs[..=i].join(".");
        cur = match cur {
            toml::Value::Table(t) => {
                if last {
                    t.insert((*seg).to_owned(), value);
                    return Ok(());
                }
                t.entry((*seg).to_owned()).or_insert_with(|| toml::Value::Table(Default::default()))
            }
            toml::Value::Array(a) => {
                let idx: usize = seg
                    .parse()
                    .map_err(|_| SceneError::new(here.clone(), "is an array: index it with a number"))?;
                let len = a.len();
                let slot = a.get_mut(idx).ok_or_else(|| {
                    SceneError::new(here.clone(), format!("index {idx} out of range (array has {len})"))
                })?;
                if last {
                    *slot = value;
                    return Ok(());
                }
                slot
            }
            _ => return Err(SceneError::new(here, "is a value, not a table: cannot set a key below it")),
        };
    }
    Ok(())
}

fn parse_value(raw: &str) -> toml::Value {
    format!("v = {raw}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_owned()))
}
