//! Material data (table 8.1, (8.1)–(8.6)).

/// Built-in material data files: (name, TOML text).
pub const LIBRARY: &[(&str, &str)] = &[("ss316l", include_str!("../../data/materials/ss316l.toml"))];
