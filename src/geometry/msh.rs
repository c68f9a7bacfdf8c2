//! Import of gmsh `.msh` version 4 ASCII meshes: nodes and 4-node tetrahedra (element type 4).
//! Other element types (points, lines, triangles, …) are skipped; nodes not used by any
//! tetrahedron are dropped; tetrahedra are oriented positively.

use std::collections::HashMap;

use super::{GeometryError, TetMesh};

/// Reads a gmsh `.msh` v4 ASCII file (see [`parse_msh4`]).
pub fn read_msh4(path: &std::path::Path) -> Result<TetMesh, GeometryError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| GeometryError::Io { path: path.display().to_string(), source })?;
    parse_msh4(&text)
}

struct Lines<'a> {
    it: std::iter::Enumerate<std::str::Lines<'a>>,
    line: usize,
}

impl<'a> Lines<'a> {
    fn next(&mut self) -> Result<&'a str, GeometryError> {
        loop {
            match self.it.next() {
                Some((i, l)) => {
                    self.line = i + 1;
                    let t = l.trim();
                    if !t.is_empty() {
                        return Ok(t);
                    }
                }
                None => return Err(self.err("unexpected end of file")),
            }
        }
    }
    fn err(&self, reason: impl Into<String>) -> GeometryError {
        GeometryError::MshParse { line: self.line, reason: reason.into() }
    }
    fn numbers<T: std::str::FromStr>(&mut self, min: usize) -> Result<Vec<T>, GeometryError> {
        let l = self.next()?;
        let v: Result<Vec<T>, _> = l.split_whitespace().map(str::parse).collect();
        let v = v.map_err(|_| self.err(format!("expected numbers, found `{l}`")))?;
        if v.len() < min {
            return Err(self.err(format!("expected at least {min} numbers, found {}", v.len())));
        }
        Ok(v)
    }
    fn expect(&mut self, tag: &str) -> Result<(), GeometryError> {
        let l = self.next()?;
        if l != tag {
            return Err(self.err(format!("expected `{tag}`, found `{l}`")));
        }
        Ok(())
    }
}

/// Parses the text of a gmsh `.msh` v4 (4.0 or 4.1) ASCII file into a [`TetMesh`].
pub fn parse_msh4(text: &str) -> Result<TetMesh, GeometryError> {
    let mut lines = Lines { it: text.lines().enumerate(), line: 0 };
    let mut have_format = false;
    let mut nodes: HashMap<u64, [f64; 3]> = HashMap::new();
    let mut tets_by_tag: Vec<[u64; 4]> = Vec::new();
    let mut have_nodes = false;
    while let Some((i, l)) = lines.it.next() {
        lines.line = i + 1;
        let l = l.trim();
        if l.is_empty() {
            continue;
        }
        match l {
            "$MeshFormat" => {
                let f = lines.next()?;
                let w: Vec<&str> = f.split_whitespace().collect();
                if w.len() < 3 {
                    return Err(lines.err("`$MeshFormat` needs `version file-type data-size`"));
                }
                let version: f64 = w[0].parse().map_err(|_| lines.err("bad format version"))?;
                if !(4.0..5.0).contains(&version) {
                    return Err(lines.err(format!("msh version {version} unsupported (need 4.x)")));
                }
                if w[1] != "0" {
                    return Err(lines.err("binary msh unsupported (need ASCII, file-type 0)"));
                }
                lines.expect("$EndMeshFormat")?;
                have_format = true;
            }
            "$Nodes" => {
                if !have_format {
                    return Err(lines.err("`$Nodes` before `$MeshFormat`"));
                }
                let h: Vec<u64> = lines.numbers(4)?;
                let (blocks, total) = (h[0], h[1]);
                for _ in 0..blocks {
                    let b: Vec<u64> = lines.numbers(4)?;
                    let (parametric, count) = (b[2] != 0, b[3] as usize);
                    let mut tags = Vec::with_capacity(count);
                    for _ in 0..count {
                        let t: Vec<u64> = lines.numbers(1)?;
                        tags.push(t[0]);
                    }
                    for tag in tags {
                        let c: Vec<f64> = lines.numbers(3)?;
                        if parametric && c.len() < 4 {
                            return Err(lines.err("parametric node without parameters"));
                        }
                        if c[..3].iter().any(|x| !x.is_finite()) {
                            return Err(lines.err("non-finite node coordinate"));
                        }
                        if nodes.insert(tag, [c[0], c[1], c[2]]).is_some() {
                            return Err(lines.err(format!("duplicate node tag {tag}")));
                        }
                    }
                }
                if nodes.len() as u64 != total {
                    return Err(lines.err(format!("header announces {total} nodes, read {}", nodes.len())));
                }
                lines.expect("$EndNodes")?;
                have_nodes = true;
            }
            "$Elements" => {
                if !have_nodes {
                    return Err(lines.err("`$Elements` before `$Nodes`"));
                }
                let h: Vec<u64> = lines.numbers(4)?;
                for _ in 0..h[0] {
                    let b: Vec<u64> = lines.numbers(4)?;
                    let (etype, count) = (b[2], b[3]);
                    for _ in 0..count {
                        let e: Vec<u64> = lines.numbers(2)?;
                        if etype == 4 {
                            if e.len() != 5 {
                                return Err(
                                    lines.err(format!("4-node tetrahedron with {} node tags", e.len() - 1))
                                );
                            }
                            tets_by_tag.push([e[1], e[2], e[3], e[4]]);
                        }
                    }
                }
                lines.expect("$EndElements")?;
            }
            s if s.starts_with('$') && !s.starts_with("$End") => {
                // skip unknown sections ($Entities, $PhysicalNames, $PartitionedEntities, …)
                let end = format!("$End{}", &s[1..]);
                loop {
                    if lines.next()? == end {
                        break;
                    }
                }
            }
            other => return Err(lines.err(format!("unexpected line `{other}`"))),
        }
    }
    if !have_format {
        return Err(GeometryError::MshParse { line: lines.line, reason: "no `$MeshFormat` section".into() });
    }
    if tets_by_tag.is_empty() {
        return Err(GeometryError::MshParse {
            line: lines.line,
            reason: "no 4-node tetrahedra (type 4)".into(),
        });
    }
    // Keep the nodes used by tetrahedra, numbered by ascending gmsh tag (deterministic).
    let mut used: Vec<u64> = tets_by_tag.iter().flatten().copied().collect();
    used.sort_unstable();
    used.dedup();
    let mut index: HashMap<u64, u32> = HashMap::with_capacity(used.len());
    let mut verts = Vec::with_capacity(used.len());
    for (i, tag) in used.iter().enumerate() {
        let p = nodes.get(tag).ok_or_else(|| GeometryError::MshParse {
            line: lines.line,
            reason: format!("element references unknown node tag {tag}"),
        })?;
        index.insert(*tag, i as u32);
        verts.push(*p);
    }
    let tets = tets_by_tag.iter().map(|t| t.map(|tag| index[&tag])).collect();
    TetMesh::new(verts, tets).map_err(|e| GeometryError::MshParse { line: lines.line, reason: e.to_string() })
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) const TWO_TETS: &str = "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Entities\n0 0 0 1\n1 0 0 0 1 1 1 0 0\n$EndEntities\n$Nodes\n1 5 1 5\n3 1 0 5\n1\n2\n3\n4\n5\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n1 1 1\n$EndNodes\n$Elements\n2 3 1 3\n2 1 2 1\n1 1 2 3\n3 1 4 2\n2 1 2 3 4\n3 2 3 4 5\n$EndElements\n";

    #[test]
    fn parses_two_tets() {
        let m = parse_msh4(TWO_TETS).unwrap();
        assert_eq!(m.n_vertices(), 5);
        assert_eq!(m.n_tets(), 2);
        assert!((m.tet_volume(0) - 1.0 / 6.0).abs() < 1e-15);
        assert!((m.tet_volume(1) - 1.0 / 3.0).abs() < 1e-15);
    }

    #[test]
    fn errors_name_the_line() {
        let bad = TWO_TETS.replace("0 1 0\n", "0 x 0\n");
        match parse_msh4(&bad) {
            Err(GeometryError::MshParse { line, reason }) => {
                assert_eq!(line, 18, "{reason}");
                assert!(reason.contains("expected numbers"));
            }
            other => panic!("{other:?}"),
        }
        let v2 = TWO_TETS.replace("4.1 0 8", "2.2 0 8");
        assert!(matches!(parse_msh4(&v2), Err(GeometryError::MshParse { line: 2, .. })));
        let dangling = TWO_TETS.replace("3 2 3 4 5", "3 2 3 4 9");
        assert!(parse_msh4(&dangling).unwrap_err().to_string().contains("unknown node tag 9"));
        assert!(parse_msh4("").is_err());
        let truncated = &TWO_TETS[..TWO_TETS.len() - 30];
        assert!(parse_msh4(truncated).is_err());
    }
}
