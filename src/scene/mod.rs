//! Scene files: TOML, parsed with serde, every table `deny_unknown_fields`, every value
//! validated with its unit in the message.
//!
//! Loading is `text → toml::Value → --set overrides → typed Scene → validate()`, so an
//! override is checked exactly like a value in the file.

mod overrides;
mod schema;
mod validate;

pub use overrides::apply_override;
pub use schema::*;

use std::path::Path;

/// A scene that could not be loaded: the dotted key path and why. Printed as
/// `error: <path>: <reason>`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{path}: {reason}")]
pub struct SceneError {
    /// Dotted key path, e.g. `laser.power_W`; `<file>` for errors about the file itself.
    pub path: String,
    /// What is wrong, with units.
    pub reason: String,
}

impl SceneError {
    /// An error at `path`.
    pub fn new(path: impl Into<String>, reason: impl Into<String>) -> Self {
        Self { path: path.into(), reason: reason.into() }
    }
}

/// A scene with its source text and the overrides applied, as stored in outputs.
#[derive(Debug, Clone)]
pub struct LoadedScene {
    /// The typed, validated scene.
    pub scene: Scene,
    /// The scene as resolved after overrides, as TOML text (stored in summaries/checkpoints).
    pub resolved_toml: String,
    /// Where it came from.
    pub source: String,
}

/// Read, override and validate a scene file.
pub fn load(path: &Path, overrides: &[String]) -> Result<LoadedScene, SceneError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| SceneError::new("<file>", format!("cannot read {}: {e}", path.display())))?;
    let mut loaded = parse(&text, overrides)?;
    loaded.source = path.display().to_string();
    Ok(loaded)
}

/// Parse scene text, apply `key.path=value` overrides, deserialize and validate.
pub fn parse(text: &str, overrides: &[String]) -> Result<LoadedScene, SceneError> {
    let mut value: toml::Value = text
        .parse::<toml::Table>()
        .map(toml::Value::Table)
        .map_err(|e| SceneError::new("<file>", format!("invalid TOML: {}", e.message().trim())))?;
    for o in overrides {
        apply_override(&mut value, o)?;
    }
    let resolved_toml = toml::to_string(&value).map_err(|e| SceneError::new("<file>", e.to_string()))?;
    let scene: Scene = serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        serde_error_to_scene(&path, &inner.to_string(), "missing required section")
    })?;
    scene.validate()?;
    Ok(LoadedScene { scene, resolved_toml, source: String::new() })
}

/// Turn a serde message into a key path and reason: unknown and missing fields name the key.
/// `missing_top` is the reason for a missing top-level key (scenes call it a section). Shared
/// by scene and study files.
pub(crate) fn serde_error_to_scene(path: &str, msg: &str, missing_top: &str) -> SceneError {
    // serde_path_to_error writes `a.b[0].c`; scene paths are `a.b.0.c`, as `--set` takes them.
    let base = if path == "." { String::new() } else { path.replace('[', ".").replace(']', "") };
    let join = |k: &str| if base.is_empty() { k.to_owned() } else { format!("{base}.{k}") };
    let quoted = |m: &str| m.split('`').nth(1).map(str::to_owned);
    if let Some(rest) = msg.strip_prefix("unknown field") {
        if let Some(k) = quoted(rest) {
            let expected = rest.split_once(", expected").map(|(_, e)| e.trim()).unwrap_or("");
            // The path already ends at the unknown key.
            let p = if base.ends_with(&k) { base.clone() } else { join(&k) };
            return SceneError::new(p, format!("unknown key (expected {expected})"));
        }
    }
    if let Some(rest) = msg.strip_prefix("missing field") {
        if let Some(k) = quoted(rest) {
            let what = if base.is_empty() { missing_top } else { "missing required key" };
            return SceneError::new(join(&k), what);
        }
    }
    SceneError::new(if base.is_empty() { "<file>".into() } else { base }, msg.to_owned())
}

#[cfg(test)]
mod tests;
