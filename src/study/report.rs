//! study.csv (one row per case) and study.json (cases, Richardson, references), and the
//! table printed at the end.

use std::path::Path;

use serde_json::{json, Value};

use super::analysis::{resolve, Analysis};
use super::runner::{CaseResult, Plan};
use super::spec::{format_value, Case, Study};
use super::StudyError;

/// Quote a CSV field when needed (RFC 4180).
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

fn num(v: Option<f64>) -> String {
    v.map(|x| format!("{x:?}")).unwrap_or_default()
}

fn summary_num(r: &CaseResult, path: &str) -> Option<f64> {
    r.summary.as_ref().and_then(|s| resolve(s, path))
}

/// Whether the study has error columns (some knob refines, or exact values are given).
fn has_errors(study: &Study) -> bool {
    study.knobs.iter().any(|k| k.refinement) || study.exact.iter().any(Option::is_some)
}

/// The header of study.csv.
pub fn csv_header(study: &Study) -> Vec<String> {
    let mut h = vec!["case".to_owned(), "status".to_owned()];
    h.extend(study.knobs.iter().map(|k| k.key.clone()));
    for q in &study.qoi {
        h.push(q.clone());
        if has_errors(study) {
            h.push(format!("{q}.error"));
        }
    }
    if study.accuracy.is_some() {
        h.push("accuracy.error".to_owned());
    }
    h.extend(
        ["wall_s", "elapsed_s", "peak_rss_bytes", "steps", "nodes", "points", "message"].map(String::from),
    );
    h
}

/// Write study.csv: one row per case, knob values, QoIs (and their errors), costs, status.
pub fn write_csv(
    path: &Path,
    study: &Study,
    cases: &[Case],
    results: &[CaseResult],
    an: &Analysis,
) -> Result<(), StudyError> {
    let mut out = String::new();
    out.push_str(&csv_header(study).iter().map(|s| csv_field(s)).collect::<Vec<_>>().join(","));
    out.push('\n');
    for (ci, (c, r)) in cases.iter().zip(results).enumerate() {
        let mut row = vec![c.index.to_string(), r.status.name().to_owned()];
        row.extend(c.values.iter().map(format_value));
        for qi in 0..study.qoi.len() {
            row.push(num(an.values[ci][qi]));
            if has_errors(study) {
                row.push(num(an.error[ci][qi]));
            }
        }
        if study.accuracy.is_some() {
            row.push(num(an.accuracy[ci]));
        }
        row.push(num(summary_num(r, "wall_s")));
        row.push(format!("{:.3}", r.elapsed_s));
        for p in ["peak_rss_bytes", "steps", "counts.nodes", "counts.points"] {
            row.push(summary_num(r, p).map(|x| format!("{}", x as u64)).unwrap_or_default());
        }
        row.push(r.message.clone());
        out.push_str(&row.iter().map(|s| csv_field(s)).collect::<Vec<_>>().join(","));
        out.push('\n');
    }
    std::fs::write(path, out).map_err(|e| StudyError::io(path, e))
}

fn toml_to_json(v: &toml::Value) -> Value {
    serde_json::to_value(v).unwrap_or(Value::Null)
}

/// Write study.json: the study (text and resolved knobs), every case with its command,
/// status, QoIs, costs, reference and error, and the Richardson estimates.
pub fn write_json(
    path: &Path,
    study: &Study,
    plan: &Plan,
    cases: &[Case],
    results: &[CaseResult],
    an: &Analysis,
) -> Result<(), StudyError> {
    let knobs: Vec<Value> = study
        .knobs
        .iter()
        .map(|k| {
            json!({
                "key": k.key,
                "values": k.values.iter().map(toml_to_json).collect::<Vec<_>>(),
                "refinement": k.refinement,
                "size": k.refinement.then(|| k.size.name()),
                "expected_order": k.expected_order,
            })
        })
        .collect();
    let case_rows: Vec<Value> = cases
        .iter()
        .zip(results)
        .enumerate()
        .map(|(ci, (c, r))| {
            let knob_values: serde_json::Map<String, Value> =
                study.knobs.iter().zip(&c.values).map(|(k, v)| (k.key.clone(), toml_to_json(v))).collect();
            let qoi: serde_json::Map<String, Value> = study
                .qoi
                .iter()
                .enumerate()
                .map(|(qi, q)| {
                    let reference = an.reference[ci][qi];
                    (
                        q.clone(),
                        json!({
                            "value": an.values[ci][qi],
                            "reference": reference.map(|x| x.0),
                            "reference_kind": reference.map(|x| x.1),
                            "error": an.error[ci][qi],
                        }),
                    )
                })
                .collect();
            json!({
                "case": c.index,
                "dir": r.dir.display().to_string(),
                "status": r.status,
                "message": r.message,
                "exit_code": r.exit_code,
                "knobs": knob_values,
                "overrides": plan.overrides(c),
                "command": plan.command_line(c),
                "qoi": qoi,
                "accuracy_error": an.accuracy[ci],
                "wall_s": summary_num(r, "wall_s"),
                "elapsed_s": r.elapsed_s,
                "peak_rss_bytes": summary_num(r, "peak_rss_bytes"),
                "steps": summary_num(r, "steps"),
                "nodes": summary_num(r, "counts.nodes"),
                "points": summary_num(r, "counts.points"),
                "stderr_tail": (!r.is_ok()).then(|| r.stderr_tail.clone()),
            })
        })
        .collect();
    let doc = json!({
        "study_file": study.source.display().to_string(),
        "study_text": study.text,
        "title": study.title,
        "base": study.base.display().to_string(),
        "ranks": study.ranks,
        "mode": study.mode,
        "timeout_s": study.timeout_s,
        "set": study.set,
        "qoi": study.qoi,
        "knobs": knobs,
        "cases": case_rows,
        "richardson": an.richardson,
        "exact": study.qoi.iter().zip(&study.exact).filter_map(|(q, e)| Some((q.clone(), json!((*e)?)))).collect::<serde_json::Map<String, Value>>(),
        "accuracy": study.accuracy.as_ref().map(|a| json!({
            "qoi": a.qoi.iter().map(|&i| study.qoi[i].clone()).collect::<Vec<_>>(),
            "scale": a.scale,
            "targets": a.targets,
        })),
        "cheapest": an.cheapest,
    });
    let text = serde_json::to_string_pretty(&doc).map_err(|e| StudyError::io(path, e.into()))?;
    std::fs::write(path, text + "\n").map_err(|e| StudyError::io(path, e))
}

/// Print the Richardson estimates and the cheapest case per accuracy target.
pub fn print_summary(an: &Analysis) {
    if !an.cheapest.is_empty() {
        println!("Cheapest case per accuracy target (pooled error over [accuracy].qoi / scale):");
        for c in &an.cheapest {
            match (c.case, c.wall_s, c.error) {
                (Some(i), Some(w), Some(e)) => println!(
                    "  {:>6.2} %: case {i}, {w:.2} s, error {:.3} % — {}",
                    100.0 * c.target,
                    100.0 * e,
                    c.knobs.join(" ")
                ),
                _ => println!("  {:>6.2} %: no case reaches it", 100.0 * c.target),
            }
        }
    }
    if an.richardson.is_empty() {
        return;
    }
    println!("Richardson (finest three sizes of each refinement knob):");
    for row in &an.richardson {
        let group = if row.group.is_empty() { String::new() } else { format!(" [{}]", row.group.join(" ")) };
        let Some(est) = row.sequence.finest else {
            println!("  {} along {}{group}: fewer than 3 successful cases", row.qoi, row.knob);
            continue;
        };
        let order = est.order.map(|p| format!("{p:.3}")).unwrap_or_else(|| "-".into());
        let expected = row
            .expected_order
            .map(|e| {
                format!(
                    " (expected {e}, |p - expected| = {})",
                    est.order.map(|p| format!("{:.3}", (p - e).abs())).unwrap_or("-".into())
                )
            })
            .unwrap_or_default();
        let ext = est.extrapolated.map(|q| format!("{q:.9e}")).unwrap_or_else(|| "-".into());
        let conv = serde_json::to_value(est.convergence)
            .ok()
            .and_then(|v| v.as_str().map(str::to_owned))
            .unwrap_or_default();
        println!("  {} along {}{group}: {conv}, order p = {order}{expected}, q* = {ext}", row.qoi, row.knob);
    }
}

#[cfg(test)]
mod tests {
    use super::csv_field;

    #[test]
    fn csv_quoting() {
        assert_eq!(csv_field("a"), "a");
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"x\""), "\"say \"\"x\"\"\"");
    }
}
